//! A table of the report: written once as CSV beside the figures and once as Markdown in
//! the report, from the same formatted cells, so the two cannot disagree ([`super::check`]
//! checks it on the written files).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A table with a header and rows of formatted cells.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// File stem of the CSV (`NAME.csv`).
    pub name: String,
    /// Column names.
    pub header: Vec<String>,
    /// Rows (each as long as the header).
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// An empty table.
    pub fn new(name: &str, header: &[&str]) -> Self {
        Self {
            name: name.into(),
            header: header.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Adds a row.
    pub fn row(&mut self, cells: Vec<String>) {
        debug_assert_eq!(cells.len(), self.header.len(), "{}", self.name);
        self.rows.push(cells);
    }

    /// The CSV text (cells with a comma or quote are quoted).
    pub fn csv(&self) -> String {
        let cell = |c: &String| {
            if c.contains([',', '"', '\n']) {
                format!("\"{}\"", c.replace('"', "\"\""))
            } else {
                c.clone()
            }
        };
        let mut s = String::new();
        for r in std::iter::once(&self.header).chain(&self.rows) {
            let _ = writeln!(s, "{}", r.iter().map(cell).collect::<Vec<_>>().join(","));
        }
        s
    }

    /// Writes `DIR/NAME.csv`.
    pub fn write(&self, dir: &Path) -> std::io::Result<PathBuf> {
        let path = dir.join(format!("{}.csv", self.name));
        std::fs::write(&path, self.csv())?;
        Ok(path)
    }

    /// The Markdown table, preceded by a link to its CSV.
    pub fn markdown(&self) -> String {
        let esc = |c: &String| c.replace('|', "\\|");
        let mut s = format!("[{0}.csv]({0}.csv)\n\n", self.name);
        let _ = writeln!(
            s,
            "| {} |",
            self.header.iter().map(esc).collect::<Vec<_>>().join(" | ")
        );
        let _ = writeln!(s, "|{}", " --- |".repeat(self.header.len()));
        for r in &self.rows {
            let _ = writeln!(
                s,
                "| {} |",
                r.iter().map(esc).collect::<Vec<_>>().join(" | ")
            );
        }
        s
    }
}

/// A number with `digits` decimals; "-" when not finite.
pub fn num(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "-".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_and_markdown_carry_the_same_cells() {
        let mut t = Table::new("t", &["what", "x"]);
        t.row(vec!["a, b".into(), num(0.123456, 3)]);
        t.row(vec!["c|d".into(), num(f64::NAN, 2)]);
        assert_eq!(t.csv(), "what,x\n\"a, b\",0.123\nc|d,-\n");
        assert_eq!(
            t.markdown(),
            "[t.csv](t.csv)\n\n| what | x |\n| --- | --- |\n| a, b | 0.123 |\n| c\\|d | - |\n"
        );
    }
}
