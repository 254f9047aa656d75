//! Checks a written report against its own files, independently of the code that wrote it:
//! every figure the page shows exists and is a real PNG of a non-trivial size, every table
//! on the page equals its CSV cell by cell (numbers as numbers), and the numbers that are
//! computed from a data CSV beside them are recomputed from that CSV (the drag fits from
//! `drag_samples.csv`, the gust table from `gust_samples.csv`, the LSTM's kept epoch from
//! `lstm_loss.csv`). `hil report` runs it on what it wrote; CI runs `hil report --quick`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The PNG file signature.
pub const PNG_SIGNATURE: &[u8; 8] = b"\x89PNG\r\n\x1a\n";

/// Smallest figure file accepted [bytes]: a blank image of the report's sizes compresses to
/// a few kB, one with axes, text and data to tens.
pub const MIN_FIGURE_BYTES: u64 = 10_000;

/// Smallest figure accepted [px], each side.
pub const MIN_FIGURE_SIDE: u32 = 300;

/// What the check looked at.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CheckSummary {
    /// Figures checked.
    pub figures: usize,
    /// Tables compared with their CSV.
    pub tables: usize,
    /// Numbers compared (page against CSV, and recomputed from data CSVs).
    pub numbers: usize,
}

/// The problems found (every one, not only the first).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the report in {dir} is inconsistent:\n  {}", problems.join("\n  "))]
pub struct CheckError {
    /// The report's directory.
    pub dir: PathBuf,
    /// One line per problem.
    pub problems: Vec<String>,
}

/// A CSV file: header and rows of cells (quotes removed).
#[derive(Debug, Clone, PartialEq)]
pub struct Csv {
    /// Column names.
    pub header: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<String>>,
}

impl Csv {
    /// Parses CSV text (RFC 4180 quoting).
    pub fn parse(text: &str) -> Self {
        let mut records = Vec::new();
        let mut row = Vec::new();
        let mut cell = String::new();
        let mut quoted = false;
        let mut chars = text.chars().peekable();
        while let Some(c) = chars.next() {
            match (c, quoted) {
                ('"', true) if chars.peek() == Some(&'"') => {
                    cell.push('"');
                    chars.next();
                }
                ('"', _) => quoted = !quoted,
                (',', false) => row.push(std::mem::take(&mut cell)),
                ('\n', false) => {
                    row.push(std::mem::take(&mut cell));
                    records.push(std::mem::take(&mut row));
                }
                (c, _) => cell.push(c),
            }
        }
        if !cell.is_empty() || !row.is_empty() {
            row.push(cell);
            records.push(row);
        }
        let mut it = records.into_iter();
        Self {
            header: it.next().unwrap_or_default(),
            rows: it.collect(),
        }
    }

    /// The index of a column.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// A column's values as numbers (non-numbers as NaN); `None` without the column.
    pub fn numbers(&self, name: &str) -> Option<Vec<f64>> {
        let c = self.column(name)?;
        Some(
            self.rows
                .iter()
                .map(|r| r.get(c).and_then(|v| v.parse().ok()).unwrap_or(f64::NAN))
                .collect(),
        )
    }
}

/// A table of the page: the CSV it links to and its cells.
#[derive(Debug, Clone, PartialEq)]
struct PageTable {
    csv: String,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

/// The cells of a Markdown table row (`| a | b\|c |`).
fn md_cells(line: &str) -> Vec<String> {
    let inner = line.trim().trim_start_matches('|');
    let inner = inner.strip_suffix('|').unwrap_or(inner);
    let mut cells = vec![String::new()];
    let mut chars = inner.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\\' if chars.peek() == Some(&'|') => {
                cells.last_mut().expect("non-empty").push('|');
                chars.next();
            }
            '|' => cells.push(String::new()),
            c => cells.last_mut().expect("non-empty").push(c),
        }
    }
    cells.into_iter().map(|c| c.trim().to_string()).collect()
}

/// The page's figures (`![caption](FILE)`) and tables (a `[NAME.csv](NAME.csv)` line, a
/// blank line, then the Markdown table).
fn parse_page(md: &str) -> (Vec<String>, Vec<PageTable>) {
    let mut figures = Vec::new();
    let mut tables = Vec::new();
    let lines: Vec<&str> = md.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i].trim();
        if let Some(rest) = l.strip_prefix("![") {
            if let Some(file) = rest.split_once("](").and_then(|(_, f)| f.strip_suffix(')')) {
                figures.push(file.to_string());
            }
        } else if let Some((name, target)) = l
            .strip_prefix('[')
            .and_then(|r| r.strip_suffix(')'))
            .and_then(|r| r.split_once("]("))
        {
            if name == target && name.ends_with(".csv") {
                let mut j = i + 1;
                while j < lines.len() && lines[j].trim().is_empty() {
                    j += 1;
                }
                let mut block = Vec::new();
                while j < lines.len() && lines[j].trim_start().starts_with('|') {
                    block.push(lines[j]);
                    j += 1;
                }
                if block.len() >= 2 {
                    tables.push(PageTable {
                        csv: name.to_string(),
                        header: md_cells(block[0]),
                        rows: block[2..].iter().map(|l| md_cells(l)).collect(),
                    });
                }
                i = j;
                continue;
            }
        }
        i += 1;
    }
    (figures, tables)
}

/// Whether two cells say the same: equal text, or both numbers of equal value.
fn same_cell(a: &str, b: &str) -> bool {
    a == b || matches!((a.parse::<f64>(), b.parse::<f64>()), (Ok(x), Ok(y)) if x == y)
}

/// The width and height of a PNG (from its IHDR chunk).
pub fn png_size(bytes: &[u8]) -> Option<(u32, u32)> {
    if bytes.len() < 24 || &bytes[..8] != PNG_SIGNATURE || &bytes[12..16] != b"IHDR" {
        return None;
    }
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    Some((be(&bytes[16..20]), be(&bytes[20..24])))
}

struct Checker {
    dir: PathBuf,
    problems: Vec<String>,
    summary: CheckSummary,
    csvs: BTreeMap<String, Option<Csv>>,
}

impl Checker {
    fn csv(&mut self, name: &str) -> Option<Csv> {
        if !self.csvs.contains_key(name) {
            let c = std::fs::read_to_string(self.dir.join(name))
                .ok()
                .map(|t| Csv::parse(&t));
            self.csvs.insert(name.to_string(), c);
        }
        self.csvs[name].clone()
    }

    fn figure(&mut self, file: &str) {
        self.summary.figures += 1;
        let bytes = match std::fs::read(self.dir.join(file)) {
            Ok(b) => b,
            Err(e) => return self.problems.push(format!("figure {file}: {e}")),
        };
        match png_size(&bytes) {
            None => self.problems.push(format!("figure {file}: not a PNG")),
            Some((w, h)) if w < MIN_FIGURE_SIDE || h < MIN_FIGURE_SIDE => self
                .problems
                .push(format!("figure {file}: {w} × {h} px, too small")),
            Some(_) if (bytes.len() as u64) < MIN_FIGURE_BYTES => self.problems.push(format!(
                "figure {file}: {} bytes, less than {MIN_FIGURE_BYTES} (blank?)",
                bytes.len()
            )),
            Some(_) => {}
        }
    }

    fn table(&mut self, t: &PageTable) {
        self.summary.tables += 1;
        let Some(csv) = self.csv(&t.csv) else {
            return self.problems.push(format!("table {}: no such file", t.csv));
        };
        if csv.header != t.header {
            self.problems.push(format!(
                "table {}: header {:?} on the page, {:?} in the file",
                t.csv, t.header, csv.header
            ));
        }
        if csv.rows.len() != t.rows.len() {
            self.problems.push(format!(
                "table {}: {} rows on the page, {} in the file",
                t.csv,
                t.rows.len(),
                csv.rows.len()
            ));
        }
        for (i, (a, b)) in t.rows.iter().zip(&csv.rows).enumerate() {
            if a.len() != b.len() {
                self.problems.push(format!(
                    "table {} row {}: {} cells on the page, {} in the file",
                    t.csv,
                    i + 1,
                    a.len(),
                    b.len()
                ));
            }
            for (k, (x, y)) in a.iter().zip(b).enumerate() {
                if x.parse::<f64>().is_ok() {
                    self.summary.numbers += 1;
                }
                if !same_cell(x, y) {
                    let col = t.header.get(k).map_or("?", String::as_str);
                    self.problems.push(format!(
                        "table {} row {} `{col}`: `{x}` on the page, `{y}` in the file",
                        t.csv,
                        i + 1
                    ));
                }
            }
        }
    }

    /// `table`'s cell at (row whose first cells are `key`, `column`) as a number, against
    /// `value` rounded as the cell is (its count of decimals).
    fn recomputed(&mut self, table: &str, key: &[&str], column: &str, value: f64, what: &str) {
        let Some(csv) = self.csv(table) else {
            return self.problems.push(format!("{table}: missing"));
        };
        let Some(c) = csv.column(column) else {
            return self.problems.push(format!("{table}: no column `{column}`"));
        };
        let Some(row) = csv.rows.iter().find(|r| {
            key.iter()
                .enumerate()
                .all(|(i, k)| r.get(i).map(String::as_str) == Some(*k))
        }) else {
            return self.problems.push(format!("{table}: no row {key:?}"));
        };
        let cell = row.get(c).map_or("", String::as_str);
        self.summary.numbers += 1;
        let Ok(shown) = cell.parse::<f64>() else {
            return self.problems.push(format!(
                "{table} {key:?} `{column}`: `{cell}` is not a number ({what} gives {value})"
            ));
        };
        let decimals = cell.split_once('.').map_or(0, |(_, d)| d.len()) as i32;
        // Half a unit of the last shown digit, and a little for the data's own rounding.
        let tol = 0.5 * 10f64.powi(-decimals) * 1.02 + 1e-9;
        if (shown - value).abs() > tol {
            self.problems.push(format!(
                "{table} {key:?} `{column}`: {cell} on the page, {what} gives {value}"
            ));
        }
    }

    /// The isotropic drag fits (μ1 v + μ2 v², least squares) from the samples.
    fn drag(&mut self) {
        let Some(s) = self.csv("drag_samples.csv") else {
            return self.problems.push("drag_samples.csv: missing".into());
        };
        let flights: Vec<String> = {
            let mut f: Vec<String> = s.rows.iter().map(|r| r[0].clone()).collect();
            f.dedup();
            f
        };
        let (Some(v), Some(d)) = (s.numbers("speed [m/s]"), s.numbers("drag [N]")) else {
            return self
                .problems
                .push("drag_samples.csv: no speed or drag column".into());
        };
        for flight in flights {
            // Normal equations of y = a v + b v².
            let (mut s11, mut s12, mut s22, mut s1y, mut s2y) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for ((r, &v), &y) in s.rows.iter().zip(&v).zip(&d) {
                if r[0] != flight {
                    continue;
                }
                let (x1, x2) = (v, v * v);
                s11 += x1 * x1;
                s12 += x1 * x2;
                s22 += x2 * x2;
                s1y += x1 * y;
                s2y += x2 * y;
            }
            let det = s11 * s22 - s12 * s12;
            let mu1 = (s22 * s1y - s12 * s2y) / det;
            let mu2 = (s11 * s2y - s12 * s1y) / det;
            let model = self
                .csv("drag.csv")
                .and_then(|t| {
                    t.rows
                        .iter()
                        .find(|r| {
                            r[0] == flight && r[1].starts_with("isotropic") && !r[1].contains('+')
                        })
                        .map(|r| r[1].clone())
                })
                .unwrap_or_else(|| "isotropic".into());
            let what = "a least-squares fit of drag_samples.csv";
            self.recomputed("drag.csv", &[&flight, &model], "mu1", mu1, what);
            self.recomputed("drag.csv", &[&flight, &model], "mu2", mu2, what);
        }
    }

    /// The gust table from its samples.
    fn gust(&mut self) {
        let Some(s) = self.csv("gust_samples.csv") else {
            return self.problems.push("gust_samples.csv: missing".into());
        };
        let cols = [
            "along the line [m]",
            "|wind_h| [m/s]",
            "truth |wind_h| [m/s]",
            "wind n [m/s]",
            "wind e [m/s]",
            "truth wind n [m/s]",
            "truth wind e [m/s]",
        ];
        let Some(c) = cols
            .iter()
            .map(|n| s.numbers(n))
            .collect::<Option<Vec<_>>>()
        else {
            return self
                .problems
                .push("gust_samples.csv: a column is missing".into());
        };
        let peak = |y: &[f64]| {
            y.iter()
                .zip(&c[0])
                .fold((f64::NEG_INFINITY, f64::NAN), |m, (&y, &s)| {
                    if y > m.0 {
                        (y, s)
                    } else {
                        m
                    }
                })
        };
        let (pe, se) = peak(&c[1]);
        let (pt, st) = peak(&c[2]);
        let n = c[0].len() as f64;
        let rmse = (c[3]
            .iter()
            .zip(&c[4])
            .zip(c[5].iter().zip(&c[6]))
            .map(|((n_, e), (tn, te))| (n_ - tn).powi(2) + (e - te).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let outside: Vec<usize> = (0..c[0].len())
            .filter(|&i| (c[0][i] - st).abs() > 3.0)
            .collect();
        let mean_out =
            |y: &[f64]| outside.iter().map(|&i| y[i]).sum::<f64>() / outside.len().max(1) as f64;
        let what = "gust_samples.csv";
        let peak_row = ["peak |wind_h| [m/s]"];
        self.recomputed("gust.csv", &peak_row, "estimate", pe, what);
        self.recomputed("gust.csv", &peak_row, "truth", pt, what);
        let pos_row = ["peak position along the line [m]"];
        self.recomputed("gust.csv", &pos_row, "estimate", se, what);
        self.recomputed("gust.csv", &pos_row, "truth", st, what);
        let out_row = ["mean |wind_h| more than 3 m from the true peak [m/s]"];
        self.recomputed("gust.csv", &out_row, "estimate", mean_out(&c[1]), what);
        self.recomputed("gust.csv", &out_row, "truth", mean_out(&c[2]), what);
        let rmse_row = ["RMSE of the horizontal wind over the passes [m/s]"];
        self.recomputed("gust.csv", &rmse_row, "estimate", rmse, what);
        self.recomputed("gust.csv", &["estimates on the line"], "estimate", n, what);
    }

    /// The LSTM table's kept epoch and its losses from the loss history.
    fn lstm(&mut self) {
        let Some(s) = self.csv("lstm_loss.csv") else {
            return self.problems.push("lstm_loss.csv: missing".into());
        };
        let (Some(epoch), Some(train), Some(val)) = (
            s.numbers("epoch"),
            s.numbers("train loss"),
            s.numbers("validation loss"),
        ) else {
            return self
                .problems
                .push("lstm_loss.csv: a column is missing".into());
        };
        let what = "lstm_loss.csv";
        // The kept epoch has the lowest validation loss (the first of equal ones).
        let best = (0..val.len()).fold(None, |b: Option<usize>, i| match b {
            Some(j) if val[j] <= val[i] || val[i].is_nan() => Some(j),
            _ if val[i].is_nan() => b,
            _ => Some(i),
        });
        self.recomputed("lstm.csv", &["epochs"], "ours", epoch.len() as f64, what);
        if let Some(b) = best {
            self.recomputed("lstm.csv", &["kept epoch"], "ours", epoch[b], what);
            self.recomputed(
                "lstm.csv",
                &["kept epoch's validation loss"],
                "ours",
                val[b],
                what,
            );
        }
        if let Some(&last) = train.last() {
            self.recomputed("lstm.csv", &["final train loss"], "ours", last, what);
        }
    }
}

/// Checks the report in `dir` (its `report.md` and the files beside it).
pub fn check(dir: &Path) -> Result<CheckSummary, CheckError> {
    let mut c = Checker {
        dir: dir.to_path_buf(),
        problems: Vec::new(),
        summary: CheckSummary::default(),
        csvs: BTreeMap::new(),
    };
    match std::fs::read_to_string(dir.join("report.md")) {
        Ok(md) => {
            let (figures, tables) = parse_page(&md);
            if figures.is_empty() {
                c.problems.push("report.md shows no figure".into());
            }
            if tables.is_empty() {
                c.problems.push("report.md has no table".into());
            }
            for f in &figures {
                c.figure(f);
            }
            for t in &tables {
                c.table(t);
            }
            // The recomputations, for the tables the page has.
            let shown = |name: &str| tables.iter().any(|t| t.csv == name);
            if shown("drag.csv") {
                c.drag();
            }
            if shown("gust.csv") {
                c.gust();
            }
            if shown("lstm.csv") {
                c.lstm();
            }
        }
        Err(e) => c.problems.push(format!("report.md: {e}")),
    }
    if c.problems.is_empty() {
        Ok(c.summary)
    } else {
        Err(CheckError {
            dir: dir.to_path_buf(),
            problems: c.problems,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_and_markdown_cells_parse_with_their_quoting() {
        let c = Csv::parse("a,b\n\"x, \"\"y\"\"\",2.50\nz,\n");
        assert_eq!(c.header, ["a", "b"]);
        assert_eq!(c.rows, [vec!["x, \"y\"", "2.50"], vec!["z", ""]]);
        assert_eq!(md_cells("| a, b | c\\|d | 1.0 |"), ["a, b", "c|d", "1.0"]);
        assert!(same_cell("2.50", "2.5"));
        assert!(!same_cell("2.51", "2.5"));
        assert!(!same_cell("-", "0"));
        let png = [
            &PNG_SIGNATURE[..],
            &[0, 0, 0, 13],
            b"IHDR",
            &1100u32.to_be_bytes(),
            &300u32.to_be_bytes(),
        ]
        .concat();
        assert_eq!(png_size(&png), Some((1100, 300)));
        assert_eq!(png_size(&png[1..]), None);
    }

    /// A small report written with the report's own table and figure code: it passes; each
    /// corruption (a number changed in a CSV, a figure truncated or missing, a kept epoch
    /// that is not the lowest validation loss) is found and named.
    #[test]
    fn finds_every_kind_of_inconsistency() {
        use super::super::table::{num, Table};
        use whiskerd::plot::{colors, Figure, Panel, Series};
        let dir = std::env::temp_dir().join(format!("hil-report-check-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let xy: Vec<(f64, f64)> = (0..200)
            .map(|i| (i as f64, (i as f64 * 0.05).sin()))
            .collect();
        Figure::stacked(
            "a figure",
            vec![Panel::new("p", "t [s]", "y").with(Series::line("y", xy, colors::ESTIMATE))],
        )
        .save(&dir.join("fig.png"))
        .unwrap();
        let mut md = String::from("# r\n\n![a figure](fig.png)\n\n");
        let mut t = Table::new("t", &["what", "x [m/s]", "note"]);
        t.row(vec![
            "a | b".into(),
            num(0.125, 3),
            "text, with comma".into(),
        ]);
        t.row(vec!["c".into(), num(f64::NAN, 2), "-".into()]);
        md.push_str(&t.markdown());
        let mut loss = Table::new("lstm_loss", &["epoch", "train loss", "validation loss"]);
        for (e, tr, va) in [(1, 0.9, 0.8), (2, 0.5, 0.4), (3, 0.3, 0.45)] {
            loss.row(vec![e.to_string(), num(tr, 6), num(va, 6)]);
        }
        let mut lstm = Table::new("lstm", &["", "ours", "paper"]);
        for (k, v) in [
            ("epochs", "3"),
            ("kept epoch", "2"),
            ("final train loss", "0.3000"),
            ("kept epoch's validation loss", "0.4000"),
        ] {
            lstm.row(vec![k.into(), v.into(), "-".into()]);
        }
        md.push_str(&lstm.markdown());
        for table in [&t, &loss, &lstm] {
            table.write(&dir).unwrap();
        }
        std::fs::write(dir.join("report.md"), &md).unwrap();
        let ok = check(&dir).unwrap();
        assert_eq!(ok.figures, 1);
        assert_eq!(ok.tables, 2);
        // Page against CSV: 0.125 and the four LSTM numbers; recomputed: four.
        assert_eq!(ok.numbers, 1 + 4 + 4);

        let problems = |dir: &Path| check(dir).unwrap_err().problems;
        let t_csv = dir.join("t.csv");
        std::fs::write(&t_csv, t.csv().replace("0.125", "0.126")).unwrap();
        let p = problems(&dir);
        assert_eq!(
            p,
            ["table t.csv row 1 `x [m/s]`: `0.125` on the page, `0.126` in the file"]
        );
        // The same number written differently is the same number.
        std::fs::write(&t_csv, t.csv().replace("0.125", "0.1250")).unwrap();
        check(&dir).unwrap();
        t.write(&dir).unwrap();

        let png = std::fs::read(dir.join("fig.png")).unwrap();
        std::fs::write(dir.join("fig.png"), &png[..5000]).unwrap();
        let p = problems(&dir);
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(p[0].starts_with("figure fig.png: 5000 bytes"), "{p:?}");
        std::fs::write(dir.join("fig.png"), b"not a png, but long enough").unwrap();
        assert_eq!(problems(&dir), ["figure fig.png: not a PNG"]);
        std::fs::remove_file(dir.join("fig.png")).unwrap();
        assert!(problems(&dir)[0].starts_with("figure fig.png: "));
        std::fs::write(dir.join("fig.png"), &png).unwrap();
        check(&dir).unwrap();

        // A kept epoch that is not the one with the lowest validation loss.
        std::fs::write(
            dir.join("lstm.csv"),
            lstm.csv().replace("kept epoch,2", "kept epoch,3"),
        )
        .unwrap();
        std::fs::write(
            dir.join("report.md"),
            md.replace("| kept epoch | 2 |", "| kept epoch | 3 |"),
        )
        .unwrap();
        let p = problems(&dir);
        assert_eq!(
            p,
            ["lstm.csv [\"kept epoch\"] `ours`: 3 on the page, lstm_loss.csv gives 2"]
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
