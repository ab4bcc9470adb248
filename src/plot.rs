//! Figures: panels of time series stacked vertically, written as SVG and PNG over plotters'
//! SVG and bitmap backends.
//!
//! Entry points: [`plot_panels`] (one SVG file holding one [`Panel`] per row, all sharing the x
//! range, each with a title, labelled axes and a legend beside the chart, and the same figure as
//! a PNG beside it) and [`plot_figure`] with [`FigureOptions`] (an x window, a logarithmic x
//! axis); [`render_svg`] and [`render_png`] give the bytes without writing. The paper's figures
//! draw ground truth dotted and estimates solid; [`LineStyle::Wide`] draws a truth as a wide
//! pale band that stays visible under an estimate drawn on top of it.
//!
//! Robustness: non-finite points are skipped (the line is broken there rather than joined across
//! the gap), a constant or empty series still gets a nonzero axis range, and series longer than
//! [`MAX_POINTS`] are decimated so that a 10 kHz log does not make a 10 MB SVG.
//!
//! Text: the SVG holds `<text>` elements; the PNG is rasterised with DejaVu Sans, embedded in the
//! binary (`assets/fonts/DejaVuSans.ttf`, its licence beside it), so that no system font or tool
//! is needed, glyph by glyph by the backend in `src/plot/raster.rs` (plotters' own bitmap text raises a
//! decimal point off the baseline and puts an accent beside its letter). A logarithmic axis is
//! ticked 1-2-5 in every decade.

mod raster;

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use thiserror::Error;

/// Series longer than this are decimated to at most this many points (every k-th point, plus the
/// last one), which keeps a panel of several series well below 1 MB.
pub const MAX_POINTS: usize = 4000;

/// A [`LineStyle::Wide`] band is decimated further, to about one point per 3 px of the chart: a
/// 7 px stroke through sub-pixel segments is polygonised with a spike at every joint, and its
/// edges come out hairy in the PNG. A truth drawn as a band is smooth at this spacing.
const WIDE_MAX_POINTS: usize = 300;

/// Width of the figure in pixels (chart and legend column).
const WIDTH: u32 = 1200;
/// Width of the legend column right of each chart, in pixels.
const LEGEND_WIDTH: u32 = 250;
/// Height of one panel in pixels.
const PANEL_HEIGHT: u32 = 320;
/// Height of the figure title band in pixels.
const TITLE_HEIGHT: u32 = 40;

/// The font of every text, embedded for the PNG (DejaVu Sans 2.37, Bitstream Vera licence:
/// `assets/fonts/LICENSE`).
const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// A qualitative palette (Tableau 10, first eight), distinguishable in print and for the common
/// colour-vision deficiencies; [`Series::color_index`] wraps around it.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Why a figure could not be written.
#[derive(Debug, Error)]
pub enum PlotError {
    /// [`plot_panels`] was given no panel.
    #[error("{}: nothing to plot (no panels)", path.display())]
    NoPanels {
        /// The output file.
        path: PathBuf,
    },
    /// A series has x and y of different lengths.
    #[error(
        "{}: panel '{panel}', series '{series}': x has {x_len} points but y has {y_len}",
        path.display()
    )]
    LengthMismatch {
        /// The output file.
        path: PathBuf,
        /// Title of the panel.
        panel: String,
        /// Label of the series.
        series: String,
        /// Length of `x`.
        x_len: usize,
        /// Length of `y`.
        y_len: usize,
    },
    /// plotters failed while drawing.
    #[error("{}: drawing failed: {reason}", path.display())]
    Draw {
        /// The output file.
        path: PathBuf,
        /// What plotters said.
        reason: String,
    },
    /// The figure could not be written.
    #[error("{}: cannot write: {source}", path.display())]
    Io {
        /// The output file.
        path: PathBuf,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// How a series' line is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LineStyle {
    /// A continuous line (estimates, in the paper's figures).
    #[default]
    Solid,
    /// Short dots (ground truth, in the paper's figures).
    Dotted,
    /// Dashes (references, e.g. a force set-point).
    Dashed,
    /// A wide, pale continuous band in the series' colour, drawn before (under) every other
    /// style: a ground truth that an estimate drawn on top of it cannot hide.
    Wide,
}

/// One curve: `y` against `x`, both in the units of the panel's axis labels.
#[derive(Debug, Clone)]
pub struct Series<'a> {
    /// Legend text.
    pub label: String,
    /// Abscissae (usually time in s).
    pub x: &'a [f64],
    /// Ordinates; must have the same length as `x`.
    pub y: &'a [f64],
    /// Line pattern.
    pub style: LineStyle,
    /// Index into a fixed 8-colour palette (wraps around), so a quantity keeps its colour across
    /// panels and figures (e.g. truth and estimate of `m2` both index 1).
    pub color_index: usize,
}

/// One chart of the figure.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// Caption above the chart.
    pub title: String,
    /// Y axis label, with units, e.g. `force (N)`.
    pub y_label: String,
    /// The curves, drawn in order (later on top).
    pub series: Vec<Series<'a>>,
}

/// Options of [`plot_figure`] beyond the panels.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FigureOptions {
    /// The x window shown (`None`: the finite extent of all series); each panel's y range
    /// then covers the points inside it only.
    pub x_range: Option<(f64, f64)>,
    /// A logarithmic x axis (points at x ≤ 0 are left out).
    pub x_log: bool,
}

/// The PNG written beside an SVG: the same path with the extension `png`.
pub fn png_path(svg: &Path) -> PathBuf {
    svg.with_extension("png")
}

/// Writes one figure with `panels` stacked vertically: the SVG at `path` and the same figure as
/// a PNG at [`png_path`]`(path)`.
///
/// Every panel shares the x range (the finite extent of all series of all panels) and the x label
/// `x_label`; its y range covers its own finite points with a 5 % margin. Each panel's legend
/// stands right of its chart, outside the data.
///
/// # Errors
///
/// - [`PlotError::NoPanels`] for an empty `panels`;
/// - [`PlotError::LengthMismatch`] when a series' `x` and `y` differ in length;
/// - [`PlotError::Draw`] if plotters fails, [`PlotError::Io`] if a file cannot be written
///   (e.g. its directory does not exist).
///
/// # Example
///
/// ```
/// use sensorless::plot::{plot_panels, png_path, LineStyle, Panel, Series};
///
/// let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
/// let f: Vec<f64> = t.iter().map(|t| (5.0 * t).sin()).collect();
/// let panel = Panel {
///     title: "Contact force".into(),
///     y_label: "force (N)".into(),
///     series: vec![Series { label: "true".into(), x: &t, y: &f, style: LineStyle::Wide, color_index: 0 }],
/// };
/// let path = std::env::temp_dir().join(format!("sensorless_doc_{}.svg", std::process::id()));
/// plot_panels(&path, "Fig. 8", "time (s)", &[panel]).unwrap();
/// assert!(std::fs::read_to_string(&path).unwrap().contains("Contact force"));
/// assert!(std::fs::read(png_path(&path)).unwrap().starts_with(b"\x89PNG"));
/// std::fs::remove_file(&path).unwrap();
/// std::fs::remove_file(png_path(&path)).unwrap();
/// ```
pub fn plot_panels(
    path: &Path,
    title: &str,
    x_label: &str,
    panels: &[Panel],
) -> Result<(), PlotError> {
    plot_figure(path, title, x_label, panels, &FigureOptions::default())
}

/// [`plot_panels`] with [`FigureOptions`].
///
/// # Errors
/// As [`plot_panels`].
pub fn plot_figure(
    path: &Path,
    title: &str,
    x_label: &str,
    panels: &[Panel],
    opts: &FigureOptions,
) -> Result<(), PlotError> {
    let svg = render_svg(path, title, x_label, panels, opts)?;
    let png = render_png(path, title, x_label, panels, opts)?;
    // Rendered in memory and written here: the backends' own file output reports I/O failures
    // only as a drawing error, without the path.
    let write = |p: &Path, bytes: &[u8]| {
        std::fs::write(p, bytes).map_err(|source| PlotError::Io {
            path: p.to_path_buf(),
            source,
        })
    };
    write(path, svg.as_bytes())?;
    write(&png_path(path), &png)
}

/// Checks the panels and computes the x range.
fn layout(path: &Path, panels: &[Panel], opts: &FigureOptions) -> Result<(f64, f64), PlotError> {
    if panels.is_empty() {
        return Err(PlotError::NoPanels {
            path: path.to_path_buf(),
        });
    }
    for panel in panels {
        for s in &panel.series {
            if s.x.len() != s.y.len() {
                return Err(PlotError::LengthMismatch {
                    path: path.to_path_buf(),
                    panel: panel.title.clone(),
                    series: s.label.clone(),
                    x_len: s.x.len(),
                    y_len: s.y.len(),
                });
            }
        }
    }
    if let Some(r) = opts.x_range {
        return Ok(r);
    }
    let xs = panels
        .iter()
        .flat_map(|p| &p.series)
        .flat_map(|s| s.x.iter().zip(s.y).filter(|(_, y)| y.is_finite()))
        .map(|(x, _)| *x)
        .filter(|x| !opts.x_log || *x > 0.0);
    if opts.x_log {
        let (lo, hi) = padded_range(xs.map(f64::ln), 0.0);
        Ok((lo.exp(), hi.exp()))
    } else {
        Ok(padded_range(xs, 0.0))
    }
}

fn size(panels: &[Panel]) -> (u32, u32) {
    (WIDTH, TITLE_HEIGHT + PANEL_HEIGHT * panels.len() as u32)
}

/// The figure as SVG text (`path` names it in errors).
///
/// # Errors
/// As [`plot_panels`], without [`PlotError::Io`].
pub fn render_svg(
    path: &Path,
    title: &str,
    x_label: &str,
    panels: &[Panel],
    opts: &FigureOptions,
) -> Result<String, PlotError> {
    let x_range = layout(path, panels, opts)?;
    register_font();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size(panels)).into_drawing_area();
        draw(root, title, x_label, x_range, opts.x_log, panels).map_err(|reason| {
            PlotError::Draw {
                path: path.to_path_buf(),
                reason,
            }
        })?;
    }
    Ok(svg)
}

/// The figure as PNG bytes (8-bit RGB; `path` names it in errors).
///
/// # Errors
/// As [`plot_panels`], without [`PlotError::Io`].
pub fn render_png(
    path: &Path,
    title: &str,
    x_label: &str,
    panels: &[Panel],
    opts: &FigureOptions,
) -> Result<Vec<u8>, PlotError> {
    let x_range = layout(path, panels, opts)?;
    register_font();
    let (w, h) = size(panels);
    let draw_err = |reason: String| PlotError::Draw {
        path: path.to_path_buf(),
        reason,
    };
    let mut pixels = vec![0u8; (w * h * 3) as usize];
    {
        let backend =
            raster::PngBackend::new(BitMapBackend::with_buffer(&mut pixels, (w, h)), FONT)
                .map_err(draw_err)?;
        let root = backend.into_drawing_area();
        draw(root, title, x_label, x_range, opts.x_log, panels).map_err(draw_err)?;
    }
    let mut png = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(|e| draw_err(e.to_string()))?;
        writer
            .write_image_data(&pixels)
            .map_err(|e| draw_err(e.to_string()))?;
    }
    Ok(png)
}

/// Registers the embedded font as `sans-serif` for plotters' text layout (once per process).
fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // the embedded file is a valid TrueType font: this cannot fail at run time
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Draws the whole figure; errors are plotters' messages.
fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    x_range: (f64, f64),
    x_log: bool,
    panels: &[Panel],
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(err)?;
    let body = root.titled(title, ("sans-serif", 24)).map_err(err)?;
    for (panel, area) in panels.iter().zip(body.split_evenly((panels.len(), 1))) {
        let (chart_area, legend_area) = area.split_horizontally(WIDTH - LEGEND_WIDTH);
        // a hair of slack: a log axis's ends come back through ln and exp, and the last
        // point must still count for the y range (a cutoff sweep's 80 Hz was cut off)
        let slack = 1e-9 * (x_range.1 - x_range.0).abs();
        let in_window = |x: f64| x >= x_range.0 - slack && x <= x_range.1 + slack;
        let y_range = padded_range(
            panel
                .series
                .iter()
                .flat_map(|s| s.x.iter().zip(s.y).filter(|(x, _)| in_window(**x)))
                .map(|(_, y)| *y),
            0.05,
        );
        if x_log {
            // plotters' log axis labels only the powers of ten and their multiples above the
            // first one (nothing below 10 on a 2-80 Hz axis): 1-2-5 ticks instead
            let (bold, light) = log_ticks(x_range);
            let x_axis = (x_range.0..x_range.1)
                .log_scale()
                .with_key_points(bold)
                .with_light_points(light);
            let mut chart = chart_builder(&chart_area, &panel.title)
                .build_cartesian_2d(x_axis, y_range.0..y_range.1)
                .map_err(err)?;
            mesh_and_series(&mut chart, panel, x_label, x_range, Some(&log_tick_label))
                .map_err(err)?;
        } else {
            let mut chart = chart_builder(&chart_area, &panel.title)
                .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)
                .map_err(err)?;
            mesh_and_series(&mut chart, panel, x_label, x_range, None).map_err(err)?;
        }
        draw_legend(&legend_area, panel).map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// A panel's chart builder: caption, margins, axis label areas.
fn chart_builder<'a, 'b, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: &'b str,
) -> ChartBuilder<'a, 'b, DB> {
    let mut b = ChartBuilder::on(area);
    b.caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70);
    b
}

/// The axes, grid and curves of one panel (Wide series first, so they lie under the others).
fn mesh_and_series<DB: DrawingBackend, X>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, plotters::coord::types::RangedCoordf64>>,
    panel: &Panel,
    x_label: &str,
    x_range: (f64, f64),
    x_format: Option<&dyn Fn(&f64) -> String>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    X: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
{
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(x_label)
        .y_desc(panel.y_label.as_str())
        .label_style(("sans-serif", 13))
        // One light line between bold ones: the default ten crowd a 300 px panel.
        .max_light_lines(1);
    if let Some(f) = x_format {
        mesh.x_label_formatter(f);
    }
    mesh.draw()?;
    let wide_first = panel
        .series
        .iter()
        .filter(|s| s.style == LineStyle::Wide)
        .chain(panel.series.iter().filter(|s| s.style != LineStyle::Wide));
    for s in wide_first {
        let cap = match s.style {
            LineStyle::Wide => WIDE_MAX_POINTS,
            _ => MAX_POINTS,
        };
        let runs = finite_runs(s.x, s.y, x_range, cap);
        for run in runs {
            match s.style {
                LineStyle::Solid => chart.draw_series(LineSeries::new(run, stroke(s)))?,
                // Dots: dash as long as the line is wide, so round-ish marks.
                LineStyle::Dotted => {
                    chart.draw_series(DashedLineSeries::new(run, 2, 4, stroke(s)))?
                }
                LineStyle::Dashed => {
                    chart.draw_series(DashedLineSeries::new(run, 8, 5, stroke(s)))?
                }
                LineStyle::Wide => chart.draw_series(LineSeries::new(run, stroke(s)))?,
            };
        }
    }
    Ok(())
}

/// Ticks of a logarithmic axis over `range` (both ends > 0): the 1-2-5 values of each decade
/// (labelled), and the other integer multiples (grid lines only).
fn log_ticks(range: (f64, f64)) -> (Vec<f64>, Vec<f64>) {
    let (mut bold, mut light) = (Vec::new(), Vec::new());
    if !(range.0 > 0.0 && range.1 > range.0 && range.1.is_finite()) {
        return (bold, light);
    }
    let (lo, hi) = (
        range.0.log10().floor() as i32,
        range.1.log10().ceil() as i32,
    );
    for d in lo..=hi {
        for m in 1..=9 {
            // m·10^d, rounded to the decimal it is meant to be (no 0.30000000000000004)
            let v: f64 = format!("{m}e{d}").parse().unwrap_or(f64::NAN);
            if v < range.0 * (1.0 - 1e-12) || v > range.1 * (1.0 + 1e-12) {
                continue;
            }
            match m {
                1 | 2 | 5 => bold.push(v),
                _ => light.push(v),
            }
        }
    }
    (bold, light)
}

/// A log-axis tick label: the value as written, without a trailing `.0` ("2", "50", "0.5").
fn log_tick_label(v: &f64) -> String {
    format!("{v}")
}

/// A series' pen: its palette colour, 2 px; a [`LineStyle::Wide`] band 7 px of the colour
/// mixed 55 % with white.
fn stroke(s: &Series) -> ShapeStyle {
    let c = PALETTE[s.color_index % PALETTE.len()];
    match s.style {
        LineStyle::Wide => {
            let pale = |v: u8| (f64::from(v) * 0.45 + 255.0 * 0.55).round() as u8;
            RGBColor(pale(c.0), pale(c.1), pale(c.2)).stroke_width(7)
        }
        _ => c.stroke_width(2),
    }
}

/// The legend of one panel in the column right of its chart: a sample of each line and its
/// label, top to bottom in the panel's order.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (x0, mut y) = (8i32, 40i32);
    let font = ("sans-serif", 13).into_font().color(&BLACK);
    for s in &panel.series {
        let pts = vec![(x0, y), (x0 + 28, y)];
        let (size, gap) = match s.style {
            LineStyle::Solid | LineStyle::Wide => (28, 0),
            LineStyle::Dotted => (2, 4),
            LineStyle::Dashed => (8, 5),
        };
        if gap == 0 {
            area.draw(&PathElement::new(pts, stroke(s)))?;
        } else {
            area.draw(&DashedPathElement::new(pts, size, gap, stroke(s)))?;
        }
        area.draw(&Text::new(s.label.clone(), (x0 + 36, y - 7), font.clone()))?;
        y += 22;
    }
    Ok(())
}

/// The points kept for drawing: every k-th index (k chosen so at most about `max_points`
/// remain in the window) plus the last, inside `window` (one point beyond each end, so a line
/// reaches the frame), split into runs of consecutive finite points.
fn finite_runs(
    x: &[f64],
    y: &[f64],
    window: (f64, f64),
    max_points: usize,
) -> Vec<Vec<(f64, f64)>> {
    let n = x.len().min(y.len());
    let first = x[..n].iter().position(|&v| v >= window.0).unwrap_or(n);
    let last_in = x[..n].iter().rposition(|&v| v <= window.1).unwrap_or(0);
    let (lo, hi) = (
        first.saturating_sub(1),
        (last_in + 1).min(n.saturating_sub(1)),
    );
    let mut runs = Vec::new();
    if n == 0 || lo > hi {
        return runs;
    }
    let stride = (hi - lo + 1).div_ceil(max_points).max(1);
    let mut run = Vec::new();
    for i in (lo..=hi).filter(|i| (i - lo) % stride == 0 || *i == hi) {
        let (xi, yi) = (x[i], y[i]);
        if xi.is_finite() && yi.is_finite() {
            run.push((xi, yi));
        } else if !run.is_empty() {
            runs.push(std::mem::take(&mut run));
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

/// `[min, max]` of the finite values, widened by `margin` × span on each side; a constant set gets
/// ±10 % of its magnitude (at least ±1), and an empty one `[0, 1]`.
fn padded_range(values: impl Iterator<Item = f64>, margin: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    // Also catches a span that overflowed to infinity, or is below f64 resolution at this scale.
    if !(span.is_finite() && span > 1e-12 * lo.abs().max(hi.abs())) {
        let half = (0.1 * lo.abs().max(hi.abs())).max(1.0);
        let mid = 0.5 * lo + 0.5 * hi;
        return (mid - half, mid + half);
    }
    (lo - margin * span, hi + margin * span)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_svg(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!(
            "sensorless_plot_{}_{}_{:?}.svg",
            name,
            std::process::id(),
            std::thread::current().id()
        ))
    }

    #[test]
    fn writes_svg_with_labels_and_styles() {
        let t: Vec<f64> = (0..500).map(|i| i as f64 * 0.01).collect();
        let truth: Vec<f64> = t.iter().map(|t| (2.0 * t).sin()).collect();
        let est: Vec<f64> = t.iter().map(|t| (2.0 * t).sin() + 0.05 * t).collect();
        let reference = vec![0.5; t.len()];
        let panels = [
            Panel {
                title: "Force x".into(),
                y_label: "f_x (N)".into(),
                series: vec![
                    Series {
                        label: "true f_x".into(),
                        x: &t,
                        y: &truth,
                        style: LineStyle::Dotted,
                        color_index: 0,
                    },
                    Series {
                        label: "estimated f_x".into(),
                        x: &t,
                        y: &est,
                        style: LineStyle::Solid,
                        color_index: 1,
                    },
                ],
            },
            Panel {
                title: "Reference & <set-point>".into(),
                y_label: "f_ref (N)".into(),
                series: vec![Series {
                    label: "f_ref".into(),
                    x: &t,
                    y: &reference,
                    style: LineStyle::Dashed,
                    color_index: 10,
                }],
            },
        ];
        let path = temp_svg("labels");
        plot_panels(&path, "Fig. 8: force estimate", "time (s)", &panels).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        std::fs::remove_file(png_path(&path)).unwrap();
        assert!(
            svg.starts_with("<svg") || svg.starts_with("<?xml"),
            "{}",
            &svg[..80]
        );
        assert!(svg.trim_end().ends_with("</svg>"));
        for label in [
            "Fig. 8: force estimate",
            "time (s)",
            "Force x",
            "f_x (N)",
            "true f_x",
            "estimated f_x",
            "f_ref (N)",
            // The SVG backend escapes markup in text.
            "Reference &amp; &lt;set-point&gt;",
        ] {
            assert!(svg.contains(label), "missing label {label:?}");
        }
        // The solid series is one polyline, the dotted and dashed ones many short ones (the
        // legend adds one sample line per series).
        let strokes = |c: RGBColor| {
            let stroke = format!("stroke=\"#{:02X}{:02X}{:02X}\"", c.0, c.1, c.2);
            svg.lines()
                .filter(|l| l.starts_with("<polyline") && l.contains(&stroke))
                .count()
        };
        assert_eq!(strokes(PALETTE[1]), 2);
        assert!(strokes(PALETTE[0]) > 100, "{} dots", strokes(PALETTE[0]));
        // color_index 10 wraps around to palette entry 2.
        assert!(strokes(PALETTE[2]) > 50, "{} dashes", strokes(PALETTE[2]));
    }

    #[test]
    fn nan_and_constant_input_do_not_panic() {
        let x = [0.0, 1.0, 2.0, f64::NAN, 4.0, 5.0];
        let y = [1.0, f64::NAN, 1.0, 1.0, f64::INFINITY, 1.0];
        let all_nan = [f64::NAN; 6];
        let panels = [
            Panel {
                title: "gappy constant".into(),
                y_label: "y (m)".into(),
                series: vec![Series {
                    label: "gappy".into(),
                    x: &x,
                    y: &y,
                    style: LineStyle::Solid,
                    color_index: 0,
                }],
            },
            Panel {
                title: "all missing".into(),
                y_label: "z (m)".into(),
                series: vec![Series {
                    label: "nothing".into(),
                    x: &x,
                    y: &all_nan,
                    style: LineStyle::Dotted,
                    color_index: 1,
                }],
            },
            Panel {
                title: "empty".into(),
                y_label: "w (m)".into(),
                series: vec![],
            },
        ];
        let path = temp_svg("nan");
        plot_panels(&path, "robustness", "t (s)", &panels).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        std::fs::remove_file(png_path(&path)).unwrap();
        assert!(svg.contains("gappy") && svg.contains("nothing"));
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
    }

    #[test]
    fn long_series_are_decimated_below_a_megabyte() {
        let n = 200_000;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 1e-4).collect();
        let a: Vec<f64> = t.iter().map(|t| (7.0 * t).sin() * 12.345).collect();
        let b: Vec<f64> = t.iter().map(|t| (3.0 * t).cos() * 6.789).collect();
        let panels = [Panel {
            title: "long".into(),
            y_label: "q (rad)".into(),
            series: vec![
                Series {
                    label: "a".into(),
                    x: &t,
                    y: &a,
                    style: LineStyle::Solid,
                    color_index: 0,
                },
                Series {
                    label: "b".into(),
                    x: &t,
                    y: &b,
                    style: LineStyle::Dotted,
                    color_index: 1,
                },
            ],
        }];
        let path = temp_svg("long");
        plot_panels(&path, "decimation", "t (s)", &panels).unwrap();
        let bytes = std::fs::metadata(&path).unwrap().len();
        std::fs::remove_file(&path).unwrap();
        std::fs::remove_file(png_path(&path)).unwrap();
        assert!(bytes < 1_000_000, "{bytes} bytes");
        let runs = finite_runs(&t, &a, (f64::NEG_INFINITY, f64::INFINITY), MAX_POINTS);
        assert_eq!(runs.len(), 1);
        assert!(runs[0].len() <= MAX_POINTS + 1, "{}", runs[0].len());
        // The last sample survives decimation, so the line reaches the end of the x range.
        assert_eq!(runs[0].last().unwrap().0, t[n - 1]);
    }

    #[test]
    fn log_axes_are_ticked_one_two_five_in_every_decade() {
        let (bold, light) = log_ticks((2.0, 80.0));
        assert_eq!(bold, [2.0, 5.0, 10.0, 20.0, 50.0]);
        assert_eq!(
            light,
            [3.0, 4.0, 6.0, 7.0, 8.0, 9.0, 30.0, 40.0, 60.0, 70.0, 80.0]
        );
        let labels: Vec<String> = bold.iter().map(log_tick_label).collect();
        assert_eq!(labels, ["2", "5", "10", "20", "50"]);
        let (bold, _) = log_ticks((0.03, 0.3));
        assert_eq!(bold, [0.05, 0.1, 0.2]);
        assert_eq!(log_tick_label(&bold[0]), "0.05");
        assert_eq!(log_ticks((0.0, 1.0)), (vec![], vec![]));
    }

    #[test]
    fn errors_name_the_problem() {
        let x = [0.0, 1.0];
        let y = [0.0];
        let panel = Panel {
            title: "p".into(),
            y_label: "y".into(),
            series: vec![Series {
                label: "short".into(),
                x: &x,
                y: &y,
                style: LineStyle::Solid,
                color_index: 0,
            }],
        };
        let path = temp_svg("err");
        let e = plot_panels(&path, "t", "x", &[panel]).unwrap_err();
        assert!(matches!(
            e,
            PlotError::LengthMismatch {
                x_len: 2,
                y_len: 1,
                ..
            }
        ));
        assert!(e.to_string().contains("short"));
        assert!(matches!(
            plot_panels(&path, "t", "x", &[]),
            Err(PlotError::NoPanels { .. })
        ));
        let missing_dir = std::env::temp_dir()
            .join(format!("sensorless_no_such_dir_{}", std::process::id()))
            .join("f.svg");
        let ok = Panel {
            title: "p".into(),
            y_label: "y".into(),
            series: vec![],
        };
        assert!(matches!(
            plot_panels(&missing_dir, "t", "x", &[ok]),
            Err(PlotError::Io { .. })
        ));
    }

    #[test]
    fn ranges_have_margin_and_survive_degenerate_input() {
        let (lo, hi) = padded_range([0.0, 10.0].into_iter(), 0.05);
        assert!((lo + 0.5).abs() < 1e-12 && (hi - 10.5).abs() < 1e-12);
        assert_eq!(padded_range([3.0, 3.0].into_iter(), 0.05), (2.0, 4.0));
        assert_eq!(padded_range([100.0].into_iter(), 0.05), (90.0, 110.0));
        assert_eq!(padded_range([f64::NAN].into_iter(), 0.05), (0.0, 1.0));
        let (lo, hi) = padded_range([-f64::MAX, f64::MAX].into_iter(), 0.05);
        assert!(lo.is_finite() && hi.is_finite() && lo < hi);
    }
}
