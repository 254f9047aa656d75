//! Progress of long work (training, replays of large recordings, identification on many
//! files, the ablation, the paper's report): a bar on stderr when it is a terminal (feature
//! `progress`, [indicatif]), plain lines at most every [`LINE_PERIOD`] otherwise (a log, CI),
//! so a redirected run still shows it is alive without filling the log with bar redraws.
//!
//! Work that ends within one period prints nothing when not on a terminal.

use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Shortest interval between two plain progress lines.
pub const LINE_PERIOD: Duration = Duration::from_secs(5);

/// Where plain progress lines go (shared, so tests can read what was written).
pub type LineSink = Arc<Mutex<dyn Write + Send>>;

enum Sink {
    #[cfg(feature = "progress")]
    Bar(indicatif::ProgressBar),
    Lines {
        out: LineSink,
        period: Duration,
        last: Instant,
        printed: bool,
    },
    Hidden,
}

/// A progress indicator: `total` units of work, `label` saying what they are.
pub struct Progress {
    sink: Sink,
    label: String,
    unit: &'static str,
    total: u64,
    pos: u64,
    message: String,
    started: Instant,
}

impl Progress {
    /// On stderr: a bar on a terminal (with the `progress` feature), plain lines otherwise.
    pub fn new(label: impl Into<String>, total: u64, unit: &'static str) -> Self {
        let label = label.into();
        #[cfg(feature = "progress")]
        if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            let bar = indicatif::ProgressBar::new(total);
            let style = indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed}, {eta} left)",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> ");
            bar.set_style(style);
            bar.set_prefix(label.clone());
            return Self::with_sink(Sink::Bar(bar), label, total, unit);
        }
        Self::lines(
            label,
            total,
            unit,
            Arc::new(Mutex::new(std::io::stderr())),
            LINE_PERIOD,
        )
    }

    /// Plain lines to `out`, at most one per `period` (and one at the end if any was).
    pub fn lines(
        label: impl Into<String>,
        total: u64,
        unit: &'static str,
        out: LineSink,
        period: Duration,
    ) -> Self {
        let sink = Sink::Lines {
            out,
            period,
            last: Instant::now(),
            printed: false,
        };
        Self::with_sink(sink, label.into(), total, unit)
    }

    /// Shows nothing (work too small to report, or a caller with its own report).
    pub fn hidden() -> Self {
        Self::with_sink(Sink::Hidden, String::new(), 0, "")
    }

    fn with_sink(sink: Sink, label: String, total: u64, unit: &'static str) -> Self {
        Self {
            sink,
            label,
            unit,
            total,
            pos: 0,
            message: String::new(),
            started: Instant::now(),
        }
    }

    /// The units done so far.
    pub fn position(&self) -> u64 {
        self.pos
    }

    /// Changes the total (work whose size is known only once it started).
    pub fn set_total(&mut self, total: u64) {
        self.total = total;
        #[cfg(feature = "progress")]
        if let Sink::Bar(b) = &self.sink {
            b.set_length(total);
        }
    }

    /// Sets the units done.
    pub fn set(&mut self, pos: u64) {
        self.pos = pos;
        #[cfg(feature = "progress")]
        if let Sink::Bar(b) = &self.sink {
            b.set_position(self.pos);
        }
        self.maybe_line();
    }

    /// Adds `n` units done.
    pub fn inc(&mut self, n: u64) {
        self.set(self.pos + n);
    }

    /// What is being done now (shown after the count).
    pub fn set_message(&mut self, message: impl Into<String>) {
        self.message = message.into();
        #[cfg(feature = "progress")]
        if let Sink::Bar(b) = &self.sink {
            b.set_message(self.message.clone());
        }
    }

    /// Prints a line of output without garbling the bar.
    pub fn println(&self, line: &str) {
        match &self.sink {
            #[cfg(feature = "progress")]
            Sink::Bar(b) => b.println(line),
            Sink::Lines { out, .. } => {
                if let Ok(mut o) = out.lock() {
                    let _ = writeln!(o, "{line}");
                }
            }
            Sink::Hidden => {}
        }
    }

    fn line(&self) -> String {
        let pct = if self.total > 0 {
            format!(" ({:.0} %)", 100.0 * self.pos as f64 / self.total as f64)
        } else {
            String::new()
        };
        let msg = if self.message.is_empty() {
            String::new()
        } else {
            format!(", {}", self.message)
        };
        format!(
            "{}: {}/{} {}{pct}{msg}, {:.0} s",
            self.label,
            self.pos,
            self.total,
            self.unit,
            self.started.elapsed().as_secs_f64()
        )
    }

    fn maybe_line(&mut self) {
        let line = match &self.sink {
            Sink::Lines { period, last, .. } if last.elapsed() >= *period => self.line(),
            _ => return,
        };
        if let Sink::Lines {
            out, last, printed, ..
        } = &mut self.sink
        {
            if let Ok(mut o) = out.lock() {
                let _ = writeln!(o, "{line}");
            }
            *last = Instant::now();
            *printed = true;
        }
    }

    /// Ends the bar (a last plain line if earlier ones were printed or the work took at
    /// least a period).
    pub fn finish(self) {
        match &self.sink {
            #[cfg(feature = "progress")]
            Sink::Bar(b) => b.finish_and_clear(),
            Sink::Lines {
                out,
                period,
                printed,
                ..
            } => {
                if *printed || self.started.elapsed() >= *period {
                    if let Ok(mut o) = out.lock() {
                        let _ = writeln!(o, "{} done", self.line());
                    }
                }
            }
            Sink::Hidden => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sink() -> (Arc<Mutex<Vec<u8>>>, LineSink) {
        let buf = Arc::new(Mutex::new(Vec::new()));
        (buf.clone(), buf)
    }

    fn text(b: &Arc<Mutex<Vec<u8>>>) -> String {
        String::from_utf8(b.lock().unwrap().clone()).unwrap()
    }

    #[test]
    fn plain_lines_at_most_once_per_period() {
        let (buf, out) = sink();
        let mut p = Progress::lines("replay", 10, "records", out, Duration::from_secs(3600));
        for _ in 0..10 {
            p.inc(1);
        }
        p.println("a result");
        assert_eq!(p.position(), 10);
        p.finish();
        // No period elapsed: only the printed result, no progress line.
        assert_eq!(text(&buf), "a result\n");
    }

    #[test]
    fn plain_lines_say_what_how_far_and_when() {
        let (buf, out) = sink();
        let mut p = Progress::lines("training", 4, "epochs", out, Duration::ZERO);
        p.set_message("loss 0.5");
        p.inc(1);
        p.set_total(8);
        p.set(4);
        p.finish();
        let t = text(&buf);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 3, "{t}");
        assert!(
            lines[0].starts_with("training: 1/4 epochs (25 %), loss 0.5, "),
            "{t}"
        );
        assert!(
            lines[1].starts_with("training: 4/8 epochs (50 %), loss 0.5, "),
            "{t}"
        );
        assert!(lines[2].ends_with(" s done"), "{t}");
    }

    #[test]
    fn hidden_prints_nothing_and_counts() {
        let mut p = Progress::hidden();
        p.set_total(3);
        p.inc(2);
        assert_eq!(p.position(), 2);
        p.println("x");
        p.finish();
    }
}
