//! PNG charts (feature `plot`): stacked or gridded panels of lines, points, steps and 1-σ
//! bands, drawn with [plotters]' bitmap backend. Text is drawn with DejaVu Sans embedded in
//! the binary ([dejavu]), through plotters' `ab_glyph` font support: no fontconfig, no
//! system fonts, so a bare server or CI machine renders the same figures as a desktop.
//!
//! [`flight`] turns a recording (or a replay's CSV) into the time-series figures of
//! `whiskerd plot`; the paper's report (`hil report`) builds its figures from the same
//! [`Figure`].

pub mod flight;

use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
pub use plotters::style::RGBColor;
use std::path::{Path, PathBuf};

/// Errors while drawing a figure.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Drawing or encoding the PNG.
    #[error("{path}: drawing the figure: {message}")]
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// What the plotting library said.
        message: String,
    },
    /// The embedded font could not be registered.
    #[error("the embedded font could not be loaded")]
    Font,
}

/// Colours of the series, in the order the figures use them.
pub mod colors {
    use plotters::style::RGBColor;
    /// The estimate.
    pub const ESTIMATE: RGBColor = RGBColor(31, 119, 180);
    /// The truth (simulator) or the reference (paper).
    pub const TRUTH: RGBColor = RGBColor(20, 20, 20);
    /// A second estimate (e.g. the LSTM-fed filter).
    pub const SECOND: RGBColor = RGBColor(214, 39, 40);
    /// A third series (e.g. a fit).
    pub const THIRD: RGBColor = RGBColor(44, 160, 44);
    /// A fourth series.
    pub const FOURTH: RGBColor = RGBColor(255, 127, 14);
    /// A fifth series.
    pub const FIFTH: RGBColor = RGBColor(148, 103, 189);
    /// Cycle for many series.
    pub const CYCLE: [RGBColor; 6] = [ESTIMATE, SECOND, THIRD, FOURTH, FIFTH, TRUTH];
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Straight segments between points (broken at non-finite values).
    Line,
    /// A dot per point.
    Points,
    /// A staircase: each value held until the next point.
    Step,
}

/// One series of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text (empty: not in the legend).
    pub label: String,
    /// The points (x, y); non-finite values break a line.
    pub xy: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// How it is drawn.
    pub style: Style,
    /// A band (x, low, high) drawn shaded behind it, e.g. ±1 σ.
    pub band: Vec<(f64, f64, f64)>,
}

impl Series {
    /// A line.
    pub fn line(label: impl Into<String>, xy: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            label: label.into(),
            xy,
            color,
            style: Style::Line,
            band: Vec::new(),
        }
    }

    /// Dots.
    pub fn points(label: impl Into<String>, xy: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            style: Style::Points,
            ..Self::line(label, xy, color)
        }
    }

    /// A staircase.
    pub fn step(label: impl Into<String>, xy: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            style: Style::Step,
            ..Self::line(label, xy, color)
        }
    }

    /// The series with a ±`sd` band around each of its points.
    pub fn with_sd(mut self, sd: &[f64]) -> Self {
        self.band = self
            .xy
            .iter()
            .zip(sd)
            .map(|(&(x, y), &s)| (x, y - s, y + s))
            .collect();
        self
    }
}

/// One chart: axes, series, legend.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Caption above the chart.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// The series, drawn in order (later ones on top).
    pub series: Vec<Series>,
    /// Logarithmic y axis (non-positive values are left out).
    pub log_y: bool,
    /// Names of the integer y values (a categorical axis, e.g. health bits).
    pub y_names: Vec<String>,
    /// Fixed y range (default: the data's, padded).
    pub y_range: Option<(f64, f64)>,
}

impl Panel {
    /// A panel with a title and axis labels.
    pub fn new(title: impl Into<String>, x_label: &str, y_label: &str) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Self::default()
        }
    }

    /// Adds a series.
    pub fn with(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }
}

/// A figure: a title over panels in a grid, filled row by row.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Title.
    pub title: String,
    /// The panels.
    pub panels: Vec<Panel>,
    /// Panels per row.
    pub columns: usize,
    /// Size of one panel [px].
    pub panel_size: (u32, u32),
}

impl Figure {
    /// Panels stacked in one column.
    pub fn stacked(title: impl Into<String>, panels: Vec<Panel>) -> Self {
        Self {
            title: title.into(),
            panels,
            columns: 1,
            panel_size: (1100, 260),
        }
    }

    /// The image size [px].
    pub fn size(&self) -> (u32, u32) {
        let cols = self.columns.max(1);
        let rows = self.panels.len().div_ceil(cols).max(1);
        (
            self.panel_size.0 * cols as u32,
            self.panel_size.1 * rows as u32 + TITLE_HEIGHT,
        )
    }

    /// Draws the figure into a PNG file.
    pub fn save(&self, path: &Path) -> Result<(), PlotError> {
        let root = BitMapBackend::new(path, self.size()).into_drawing_area();
        self.draw(root).map_err(|message| PlotError::Draw {
            path: path.to_path_buf(),
            message,
        })
    }

    /// Draws the figure into an RGB buffer of [`Self::size`] (3 bytes per pixel).
    pub fn render(&self) -> Result<Vec<u8>, PlotError> {
        let (w, h) = self.size();
        let mut buf = vec![0u8; 3 * w as usize * h as usize];
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        self.draw(root).map_err(|message| PlotError::Draw {
            path: PathBuf::from("(memory)"),
            message,
        })?;
        Ok(buf)
    }

    fn draw<DB: DrawingBackend>(
        &self,
        root: DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), String> {
        register_font().map_err(|e| e.to_string())?;
        let cols = self.columns.max(1);
        let rows = self.panels.len().div_ceil(cols).max(1);
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (top, body) = root.split_vertically(TITLE_HEIGHT);
        top.draw_text(
            &self.title,
            &("sans-serif", 22).into_font().color(&BLACK),
            (12, 10),
        )
        .map_err(|e| e.to_string())?;
        let areas = body.split_evenly((rows, cols));
        for (area, panel) in areas.iter().zip(&self.panels) {
            draw_panel(area, panel)?;
        }
        root.present().map_err(|e| e.to_string())
    }
}

/// Height of the title strip [px].
const TITLE_HEIGHT: u32 = 40;

/// Registers the embedded font for every family name plotters asks for (once).
fn register_font() -> Result<(), PlotError> {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *ONCE.get_or_init(|| {
        ["sans-serif", "serif", "monospace"].iter().all(|name| {
            plotters::style::register_font(name, FontStyle::Normal, dejavu::sans::regular()).is_ok()
                && plotters::style::register_font(name, FontStyle::Bold, dejavu::sans::bold())
                    .is_ok()
        })
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// The padded range of finite values (a unit range around a constant).
fn range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return if log { (0.1, 10.0) } else { (-1.0, 1.0) };
    }
    if log {
        return (lo / 1.5, hi * 1.5);
    }
    if hi - lo < 1e-9 * (1.0 + lo.abs()) {
        return (
            lo - 0.5 * (1.0 + lo.abs() * 0.1),
            hi + 0.5 * (1.0 + hi.abs() * 0.1),
        );
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    p: &Panel,
) -> Result<(), String> {
    let xs = p
        .series
        .iter()
        .flat_map(|s| s.xy.iter().map(|v| v.0).chain(s.band.iter().map(|b| b.0)));
    let (x0, x1) = range(xs, false);
    let ys = p.series.iter().flat_map(|s| {
        s.xy.iter()
            .map(|v| v.1)
            .chain(s.band.iter().flat_map(|b| [b.1, b.2]))
    });
    let (y0, y1) = p.y_range.unwrap_or_else(|| range(ys, p.log_y));
    let mut b = ChartBuilder::on(area);
    b.caption(&p.title, ("sans-serif", 17))
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(if p.y_names.is_empty() { 64 } else { 150 });
    if p.log_y {
        let chart = b
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(|e| e.to_string())?;
        draw_series(chart, p)
    } else {
        let chart = b
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        draw_series(chart, p)
    }
}

/// Splits at non-finite points into runs of finite ones.
fn runs(xy: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![Vec::new()];
    for &(x, y) in xy {
        if x.is_finite() && y.is_finite() {
            out.last_mut().expect("non-empty").push((x, y));
        } else if !out.last().expect("non-empty").is_empty() {
            out.push(Vec::new());
        }
    }
    out.retain(|r| !r.is_empty());
    out
}

fn draw_series<'a, DB, Y>(
    mut chart: ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
    p: &Panel,
) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let names = p.y_names.clone();
    let name_of = move |y: &f64| {
        let k = y.round();
        if (y - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < names.len() {
            names[k as usize].clone()
        } else {
            String::new()
        }
    };
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .light_line_style(WHITE.mix(0.0));
    if !p.y_names.is_empty() {
        mesh.y_labels(4 * p.y_names.len() + 1)
            .y_label_formatter(&name_of);
    }
    mesh.draw().map_err(|e| e.to_string())?;
    let mut labelled = false;
    for s in &p.series {
        let color = s.color;
        for band in runs(
            &s.band
                .iter()
                .map(|b| {
                    (
                        b.0,
                        if b.1.is_finite() && b.2.is_finite() {
                            0.0
                        } else {
                            f64::NAN
                        },
                    )
                })
                .collect::<Vec<_>>(),
        ) {
            // The band's finite stretch: the upper edge forward, the lower edge back.
            let first = s.band.iter().position(|b| b.0 == band[0].0).unwrap_or(0);
            let seg = &s.band[first..first + band.len()];
            let mut poly: Vec<(f64, f64)> = seg.iter().map(|b| (b.0, b.2)).collect();
            poly.extend(seg.iter().rev().map(|b| (b.0, b.1)));
            chart
                .draw_series(std::iter::once(Polygon::new(
                    poly,
                    color.mix(0.18).filled(),
                )))
                .map_err(|e| e.to_string())?;
        }
        let mut first = true;
        let pieces: Vec<Vec<(f64, f64)>> = match s.style {
            Style::Line => runs(&s.xy),
            Style::Step => runs(&s.xy)
                .into_iter()
                .map(|r| {
                    let mut st = Vec::with_capacity(2 * r.len());
                    for (i, &(x, y)) in r.iter().enumerate() {
                        if i > 0 {
                            st.push((x, r[i - 1].1));
                        }
                        st.push((x, y));
                    }
                    st
                })
                .collect(),
            Style::Points => vec![s
                .xy
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect()],
        };
        for piece in pieces {
            let ann = if s.style == Style::Points {
                chart.draw_series(
                    piece
                        .into_iter()
                        .map(move |xy| Circle::new(xy, 2, color.mix(0.6).filled())),
                )
            } else {
                chart.draw_series(LineSeries::new(piece, color.stroke_width(2)))
            }
            .map_err(|e| e.to_string())?;
            if first && !s.label.is_empty() {
                ann.label(s.label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(3))
                });
                labelled = true;
            }
            first = false;
        }
    }
    if labelled {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_pad_and_survive_degenerate_data() {
        assert_eq!(range([0.0, 10.0].into_iter(), false), (-0.5, 10.5));
        let (a, b) = range([2.0, 2.0].into_iter(), false);
        assert!(a < 2.0 && b > 2.0);
        assert_eq!(range([f64::NAN].into_iter(), false), (-1.0, 1.0));
        let (a, b) = range([-1.0, 0.01, 1.0].into_iter(), true);
        assert!((a - 0.01 / 1.5).abs() < 1e-12 && (b - 1.5).abs() < 1e-12);
    }

    #[test]
    fn runs_break_at_gaps() {
        let r = runs(&[(0.0, 1.0), (1.0, f64::NAN), (2.0, 2.0), (3.0, 3.0)]);
        assert_eq!(r, vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]);
    }

    /// The figure renders text with the embedded font (no system font needed): the title
    /// strip of a figure with a title has dark pixels, that of one without a title none;
    /// and the PNG file is written.
    #[test]
    fn draws_text_and_png() {
        let xy: Vec<(f64, f64)> = (0..100)
            .map(|i| (i as f64, (i as f64 * 0.1).sin()))
            .collect();
        let panel = Panel::new("sine", "t [s]", "y")
            .with(Series::line("estimate", xy.clone(), colors::ESTIMATE).with_sd(&[0.1; 100]))
            .with(Series::points("truth", xy, colors::TRUTH));
        let dark_in_title = |title: &str| {
            let f = Figure::stacked(title, vec![panel.clone()]);
            let (w, _) = f.size();
            let buf = f.render().unwrap();
            buf[..3 * w as usize * TITLE_HEIGHT as usize]
                .chunks(3)
                .filter(|p| p.iter().all(|&c| c < 100))
                .count()
        };
        assert!(dark_in_title("A title in the embedded font") > 200);
        assert_eq!(dark_in_title(""), 0);
        let path = std::env::temp_dir().join(format!("whiskerd-plot-{}.png", std::process::id()));
        Figure::stacked("t", vec![panel]).save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(bytes.len() > 5000);
        let _ = std::fs::remove_file(&path);
    }
}
