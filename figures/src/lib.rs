//! PNG figures of a flight, after Section 5 of the paper (Figs. 5, 7 and 8) plus tracking errors
//! and loop latency.
//!
//! [`render_all`] writes, into one folder:
//!
//! | file                      | content                                                         |
//! |---------------------------|-----------------------------------------------------------------|
//! | `fig5_path_xy.png`        | Fig. 5: reference path (dashed), flown path (solid), trees      |
//! | `fig7_z_psi.png`          | Fig. 7: (a) z and z_ref, (b) psi and psi_ref against t          |
//! | `fig8_x_y.png`            | Fig. 8: (a) x and x_ref, (b) y and y_ref against t              |
//! | `tracking_errors.png`     | e = p - p_ref, e_psi: whole run, last 80 % zoomed, abs on log y |
//! | `latency_percentiles.png` | HdrHistogram-style percentile plot (only with latency curves)   |
//!
//! [`render_rgb`] draws one of them into memory instead.
//!
//! As in the paper, measured quantities are solid lines and references dashed.
//!
//! Text is drawn with DejaVu Sans, embedded from `figures/assets/DejaVuSans.ttf` (license
//! next to it) and registered with plotters' `ab_glyph` backend as the `"sans-serif"` family, so
//! rendering needs no system fonts.
//!
//! Robustness: every series is decimated to at most [`MAX_POINTS_PER_SERIES`] points (a
//! min/max-preserving decimation, so a 1-hour run renders as fast as a 40 s one and keeps its
//! peaks); non-finite samples (and absurd magnitudes beyond 1e100) are skipped and split the line;
//! axis ranges never degenerate. Empty input is not an error: an empty `rows` slice renders the
//! figures with empty axes, an empty `latencies` slice skips the latency figure.

use plotters::coord::ranged1d::{KeyPointHint, NoDefaultFormatting, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontStyle;
use shared_types::trajectory::Row;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Fig. 5 of the paper: the x-y plane.
pub const FIG5_PATH_XY: &str = "fig5_path_xy.png";
/// Fig. 7 of the paper: altitude and yaw.
pub const FIG7_Z_PSI: &str = "fig7_z_psi.png";
/// Fig. 8 of the paper: longitudinal and lateral motion.
pub const FIG8_X_Y: &str = "fig8_x_y.png";
/// Tracking errors against time.
pub const TRACKING_ERRORS: &str = "tracking_errors.png";
/// Latency percentiles (written only when [`FigureData::latencies`] is non-empty).
pub const LATENCY_PERCENTILES: &str = "latency_percentiles.png";

/// Pixel size (width, height) of every figure but [`TRACKING_ERRORS`].
pub const SIZE: (u32, u32) = (1200, 800);
/// Pixel size of [`TRACKING_ERRORS`]: three stacked panels.
pub const TRACKING_ERRORS_SIZE: (u32, u32) = (1200, 1050);

/// Every figure [`render_all`] can write, in the order it writes them, with its pixel size.
pub const FIGURES: [(&str, (u32, u32)); 5] = [
    (FIG5_PATH_XY, SIZE),
    (FIG7_Z_PSI, SIZE),
    (FIG8_X_Y, SIZE),
    (TRACKING_ERRORS, TRACKING_ERRORS_SIZE),
    (LATENCY_PERCENTILES, SIZE),
];

/// Upper bound on the points drawn per series (per line of a figure).
pub const MAX_POINTS_PER_SERIES: usize = 6 * BUCKETS;

pub use flightlog::read::Tree;

pub mod estimation;
pub mod fleet;
pub mod scale;

/// One latency distribution: (percentile p in [0, 1), latency in us) points, p ascending.
#[derive(Debug, Clone, PartialEq)]
pub struct LatencyCurve {
    /// Legend entry.
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// Everything the figures show.
#[derive(Debug, Clone, Copy)]
pub struct FigureData<'a> {
    /// The flight, one row per tick (see [`crate::trajectory`]).
    pub rows: &'a [Row],
    /// Trees drawn in Fig. 5.
    pub trees: &'a [Tree],
    /// Dense reference path in the x-y plane, m; empty: the rows' (x_ref, y_ref) are used.
    pub path: &'a [[f64; 2]],
    /// Latency curves; empty: no latency figure.
    pub latencies: &'a [LatencyCurve],
    /// Shown in every figure's caption (e.g. the run's name).
    pub title: &'a str,
}

/// A drawing error, boxed (plotters' errors are generic over the backend).
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Errors of [`render_all`] and [`render_rgb`] (whose `path` is the figure's file name).
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    #[error("rendering {path}: the embedded font assets/DejaVuSans.ttf is not a valid font")]
    Font { path: PathBuf },
    #[error("creating the figure folder {path}: {source}")]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("rendering {path}: {source}")]
    Render {
        path: PathBuf,
        #[source]
        source: BoxError,
    },
    /// A file written next to the figures (a CSV table) could not be written.
    #[error("writing {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

/// Renders every figure into `out_dir` (created if missing) and returns the files written, in the
/// order of [`FIGURES`]. The latency figure is written only when `data.latencies` is non-empty.
pub fn render_all(out_dir: &Path, data: &FigureData) -> Result<Vec<PathBuf>, FigureError> {
    std::fs::create_dir_all(out_dir).map_err(|source| FigureError::CreateDir {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    for (name, size) in FIGURES {
        let Some(draw) = drawer(name, data) else {
            continue;
        };
        let path = out_dir.join(name);
        write_png(&path, size, |root| draw(root, data))?;
        written.push(path);
    }
    Ok(written)
}

/// Draws one figure of `size` pixels with `draw` (on a white background) into the PNG `path`;
/// a figure that fails half-way is removed rather than left half drawn.
pub fn write_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area) -> Result<(), BoxError>,
) -> Result<(), FigureError> {
    if !register_font() {
        return Err(FigureError::Font {
            path: path.to_path_buf(),
        });
    }
    let root = BitMapBackend::new(path, size).into_drawing_area();
    let result = root
        .fill(&WHITE)
        .map_err(BoxError::from)
        .and_then(|()| draw(&root))
        .and_then(|()| Ok(root.present()?));
    // Dropping the backend saves whatever was drawn: on failure, remove that partial file.
    drop(root);
    result.map_err(|source| {
        let _ = std::fs::remove_file(path);
        FigureError::Render {
            path: path.to_path_buf(),
            source,
        }
    })
}

/// A figure rendered in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// (width, height), pixels.
    pub size: (u32, u32),
    /// 8-bit RGB, row after row from the top, 3 bytes a pixel.
    pub pixels: Vec<u8>,
}

/// Renders the figure `name` (one of [`FIGURES`]) into memory instead of a file: exactly what
/// [`render_all`] would encode. `None` for an unknown name, or the latency figure without curves.
pub fn render_rgb(name: &str, data: &FigureData) -> Result<Option<RgbImage>, FigureError> {
    let Some(&(_, size)) = FIGURES.iter().find(|(n, _)| *n == name) else {
        return Ok(None);
    };
    let Some(draw) = drawer(name, data) else {
        return Ok(None);
    };
    if !register_font() {
        return Err(FigureError::Font { path: name.into() });
    }
    let mut pixels = vec![0u8; size.0 as usize * size.1 as usize * 3];
    let result = {
        let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
        paint(&root, data, draw).and_then(|()| Ok(root.present()?))
    };
    match result {
        Ok(()) => Ok(Some(RgbImage { size, pixels })),
        Err(source) => Err(FigureError::Render {
            path: name.into(),
            source,
        }),
    }
}

/// Draws one figure on a drawing area.
type Draw = fn(&Area, &FigureData) -> Result<(), BoxError>;

/// The drawing function of figure `name`, if it is drawn for this data.
fn drawer(name: &str, data: &FigureData) -> Option<Draw> {
    match name {
        FIG5_PATH_XY => Some(fig5_path_xy),
        FIG7_Z_PSI => Some(fig7_z_psi),
        FIG8_X_Y => Some(fig8_x_y),
        TRACKING_ERRORS => Some(tracking_errors),
        LATENCY_PERCENTILES if !data.latencies.is_empty() => Some(latency_percentiles),
        _ => None,
    }
}

fn paint(root: &Area, data: &FigureData, draw: Draw) -> Result<(), BoxError> {
    root.fill(&WHITE)?;
    draw(root, data)
}

// ---------------------------------------------------------------------------------------------
// Font, colours, sizes.

/// The family every text uses (also plotters' default family, so its defaults find the font).
const FONT: &str = "sans-serif";
const FONT_TTF: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the embedded font once; false when the bytes are not a font.
pub fn register_font() -> bool {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    *REGISTERED
        .get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, FONT_TTF).is_ok())
}

const CAPTION_PX: u32 = 26;
pub const STRIP_TEXT_PX: u32 = 19;
pub const AXIS_DESC_PX: u32 = 19;
pub const TICK_PX: u32 = 16;
/// Height of the strip above each panel holding its label and legend, per legend row.
const STRIP_ROW_PX: u32 = 30;
/// Left edge of the plotting area inside a panel: chart margin plus y label area.
const CHART_MARGIN_LEFT: u32 = 12;
const Y_LABEL_AREA: u32 = 95;
const X_LABEL_AREA: u32 = 55;

// Matplotlib's "tab10" colours: distinguishable, also in greyscale order.
pub const BLUE: RGBColor = RGBColor(31, 119, 180);
pub const ORANGE: RGBColor = RGBColor(255, 127, 14);
pub const GREEN: RGBColor = RGBColor(44, 160, 44);
pub const RED: RGBColor = RGBColor(214, 39, 40);
pub const PURPLE: RGBColor = RGBColor(148, 103, 189);
pub const GREY: RGBColor = RGBColor(90, 90, 90);
pub const TREE_FILL: RGBColor = RGBColor(60, 150, 60);
pub const TREE_EDGE: RGBColor = RGBColor(20, 90, 20);

/// How a line is stroked.
#[derive(Clone, Copy)]
pub struct Pen {
    pub colour: RGBColor,
    pub width: u32,
    pub dashed: bool,
}

/// Measured quantities: solid.
const MEASURED: Pen = Pen {
    colour: BLUE,
    width: 4,
    dashed: false,
};
/// References: dashed, drawn over the measured line so both stay visible where they coincide.
pub const REFERENCE: Pen = Pen {
    colour: BLACK,
    width: 2,
    dashed: true,
};
const DASH_PX: i32 = 9;
const GAP_PX: i32 = 8;

pub type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

pub fn text_style(px: u32) -> TextStyle<'static> {
    (FONT, px).into_font().color(&BLACK)
}

// ---------------------------------------------------------------------------------------------
// Data preparation: decimation, non-finite samples, axis ranges.

/// Decimation buckets per series; each keeps at most 6 samples.
const BUCKETS: usize = 1000;
/// Magnitudes beyond this are treated like NaN (a diverged run would otherwise flatten the plot
/// and risk overflowing the axis arithmetic).
const USABLE: f64 = 1e100;

pub fn usable(v: f64) -> bool {
    v.is_finite() && v.abs() < USABLE
}

/// The polylines of `n` samples `sample(i) = (x, y)`: split where a sample is not usable, and
/// decimated: the samples are cut into [`BUCKETS`] runs of consecutive indices, each of which
/// keeps its first and last sample and those with the smallest and largest x and y (in index
/// order). The envelope, peaks and end points survive, so fast transients stay visible.
fn polylines(n: usize, sample: impl Fn(usize) -> (f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let stride = n.div_ceil(BUCKETS).max(1);
    let mut lines = Vec::new();
    let mut line = Vec::new();
    let mut bucket = Extremes::default();
    for i in 0..n {
        if i.is_multiple_of(stride) {
            bucket.flush(&mut line);
        }
        let (x, y) = sample(i);
        if usable(x) && usable(y) {
            bucket.add(i, (x, y));
        } else {
            bucket.flush(&mut line);
            if !line.is_empty() {
                lines.push(std::mem::take(&mut line));
            }
        }
    }
    bucket.flush(&mut line);
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// The kept samples of one decimation bucket: first, last, min x, max x, min y, max y
/// (index, point).
#[derive(Debug, Clone, Copy)]
pub struct Bucket(pub [(u64, (f64, f64)); 6]);

impl Bucket {
    pub fn new(i: u64, p: (f64, f64)) -> Self {
        Self([(i, p); 6])
    }

    pub fn add(&mut self, i: u64, p: (f64, f64)) {
        let k = &mut self.0;
        k[1] = (i, p);
        if p.0 < k[2].1 .0 {
            k[2] = (i, p);
        }
        if p.0 > k[3].1 .0 {
            k[3] = (i, p);
        }
        if p.1 < k[4].1 .1 {
            k[4] = (i, p);
        }
        if p.1 > k[5].1 .1 {
            k[5] = (i, p);
        }
    }

    /// This bucket followed by `next`.
    pub fn merge(self, next: &Bucket) -> Bucket {
        let mut m = self;
        m.0[1] = next.0[1];
        for j in [2, 4] {
            let c = j / 2 - 1; // 0: x, 1: y
            let pick = |p: &(u64, (f64, f64))| if c == 0 { p.1 .0 } else { p.1 .1 };
            if pick(&next.0[j]) < pick(&m.0[j]) {
                m.0[j] = next.0[j];
            }
            if pick(&next.0[j + 1]) > pick(&m.0[j + 1]) {
                m.0[j + 1] = next.0[j + 1];
            }
        }
        m
    }

    /// The kept points in sample order, each once.
    pub fn points(self, out: &mut Vec<(f64, f64)>) {
        let mut k = self.0;
        k.sort_unstable_by_key(|&(i, _)| i);
        let mut previous = None;
        for (i, p) in k {
            if previous != Some(i) {
                out.push(p);
                previous = Some(i);
            }
        }
    }
}

/// The bucket being filled, if any.
#[derive(Default)]
struct Extremes {
    picks: Option<Bucket>,
}

impl Extremes {
    fn add(&mut self, i: usize, p: (f64, f64)) {
        match &mut self.picks {
            Some(b) => b.add(i as u64, p),
            None => self.picks = Some(Bucket::new(i as u64, p)),
        }
    }

    fn flush(&mut self, out: &mut Vec<(f64, f64)>) {
        if let Some(b) = self.picks.take() {
            b.points(out);
        }
    }
}

/// The smallest interval holding some values (empty: lo > hi).
#[derive(Clone, Copy, Debug)]
pub struct Extent {
    pub lo: f64,
    pub hi: f64,
}

impl Extent {
    pub const EMPTY: Extent = Extent {
        lo: f64::INFINITY,
        hi: f64::NEG_INFINITY,
    };

    pub fn include(&mut self, v: f64) {
        if usable(v) {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    pub fn is_empty(&self) -> bool {
        self.lo > self.hi
    }

    /// The extent plus `pad` of its span on both sides; `empty` when it holds nothing; a
    /// single value v becomes v +- 5 % (or +- 1 for v = 0).
    pub fn padded(self, pad: f64, empty: Range<f64>) -> Range<f64> {
        if self.is_empty() {
            return empty;
        }
        let span = self.hi - self.lo;
        if span <= 1e-12 * self.lo.abs().max(self.hi.abs()) || span == 0.0 {
            let mid = 0.5 * (self.lo + self.hi);
            let half = if mid == 0.0 { 1.0 } else { 0.05 * mid.abs() };
            return mid - half..mid + half;
        }
        self.lo - pad * span..self.hi + pad * span
    }

    /// For a log axis: positive values only, widened by `factor` on both sides.
    pub fn log_range(self, factor: f64, empty: Range<f64>) -> Range<f64> {
        if self.is_empty() || self.lo <= 0.0 {
            return empty;
        }
        if self.hi <= self.lo * 1.000_001 {
            return self.lo / 10.0..self.hi * 10.0;
        }
        self.lo / factor..self.hi * factor
    }
}

/// The x and y extents of some polylines.
pub fn extents<'a>(lines: impl IntoIterator<Item = &'a Vec<(f64, f64)>>) -> (Extent, Extent) {
    let (mut x, mut y) = (Extent::EMPTY, Extent::EMPTY);
    for &(px, py) in lines.into_iter().flatten() {
        x.include(px);
        y.include(py);
    }
    (x, y)
}

/// psi - psi_ref wrapped to (-pi, pi].
fn angle_error(psi: f64, psi_ref: f64) -> f64 {
    let d = psi - psi_ref;
    d.sin().atan2(d.cos())
}

/// The tracking error of channel `ch` (0: x, 1: y, 2: z, 3: psi) in `row`.
fn tracking_error(row: &Row, ch: usize) -> f64 {
    if ch < 3 {
        row.position[ch] - row.reference[ch]
    } else {
        angle_error(row.euler[2], row.reference[3])
    }
}

/// A named polyline set with its pen.
pub struct Series {
    name: String,
    lines: Vec<Vec<(f64, f64)>>,
    pen: Pen,
}

impl Pen {
    pub const fn solid(colour: RGBColor, width: u32) -> Self {
        Self {
            colour,
            width,
            dashed: false,
        }
    }

    pub const fn dashed(colour: RGBColor, width: u32) -> Self {
        Self {
            colour,
            width,
            dashed: true,
        }
    }
}

impl Series {
    /// `n` samples `sample(i) = (x, y)` (split where not usable, decimated as every series).
    pub fn of_points(name: &str, n: usize, pen: Pen, sample: impl Fn(usize) -> (f64, f64)) -> Self {
        Self {
            name: name.to_string(),
            lines: polylines(n, sample),
            pen,
        }
    }

    /// `value(row)` against t.
    fn of_rows(name: &str, rows: &[Row], pen: Pen, value: impl Fn(&Row) -> f64) -> Self {
        Self {
            name: name.to_string(),
            lines: polylines(rows.len(), |i| (rows[i].t, value(&rows[i]))),
            pen,
        }
    }
}

/// The time axis of the rows (0..1 s when empty).
fn time_range(rows: &[Row]) -> Range<f64> {
    time_extent(rows.iter().map(|r| r.t))
}

/// The time axis of some times (0..1 s when empty).
pub fn time_extent(times: impl Iterator<Item = f64>) -> Range<f64> {
    let mut t = Extent::EMPTY;
    for x in times {
        t.include(x);
    }
    if t.is_empty() {
        0.0..1.0
    } else if t.hi > t.lo {
        t.lo..t.hi
    } else {
        t.padded(0.0, 0.0..1.0)
    }
}

// ---------------------------------------------------------------------------------------------
// Drawing helpers.

/// Strokes polylines on a chart with any f64 coordinates.
pub fn draw_lines<X, Y>(
    chart: &mut ChartContext<'_, BitMapBackend<'_>, Cartesian2d<X, Y>>,
    lines: &[Vec<(f64, f64)>],
    pen: Pen,
) -> Result<(), BoxError>
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let style = pen.colour.stroke_width(pen.width);
    for line in lines {
        if pen.dashed {
            chart.draw_series(DashedLineSeries::new(
                line.iter().copied(),
                DASH_PX,
                GAP_PX,
                style,
            ))?;
        } else {
            chart.draw_series(LineSeries::new(line.iter().copied(), style))?;
        }
    }
    Ok(())
}

/// A legend entry's sample.
#[derive(Clone, Copy)]
pub enum Swatch {
    Line(Pen),
    Fill(RGBColor),
}

/// Height of a panel's label-and-legend strip for these entries (they wrap over rows).
fn strip_height(area: &Area, label: &str, entries: &[(String, Swatch)]) -> Result<u32, BoxError> {
    Ok(layout_strip(area, label, entries)?.1 * STRIP_ROW_PX + 6)
}

/// Positions (x, row) of the label and entries in a strip as wide as `area`, and the row count.
/// The label starts at the plotting area's left edge; entries follow it, wrapping as needed.
#[allow(clippy::type_complexity)]
fn layout_strip(
    area: &Area,
    label: &str,
    entries: &[(String, Swatch)],
) -> Result<(Vec<(i32, u32)>, u32), BoxError> {
    const SWATCH_W: i32 = 44;
    const SWATCH_GAP: i32 = 8;
    const ENTRY_GAP: i32 = 30;
    let style = text_style(STRIP_TEXT_PX);
    let left = (CHART_MARGIN_LEFT + Y_LABEL_AREA) as i32;
    let right = area.dim_in_pixel().0 as i32 - 20;
    let mut places = Vec::with_capacity(entries.len() + 1);
    let (w, _) = area.estimate_text_size(label, &style)?;
    places.push((left, 0));
    let mut x = left + w as i32 + if label.is_empty() { 0 } else { 2 * ENTRY_GAP };
    let mut row = 0;
    for (name, _) in entries {
        let (w, _) = area.estimate_text_size(name, &style)?;
        let width = SWATCH_W + SWATCH_GAP + w as i32;
        if x + width > right && x > left {
            row += 1;
            x = left;
        }
        places.push((x, row));
        x += width + ENTRY_GAP;
    }
    Ok((places, row + 1))
}

/// Draws a panel's label and its legend entries into the strip `area`.
fn draw_strip(area: &Area, label: &str, entries: &[(String, Swatch)]) -> Result<(), BoxError> {
    let (places, _) = layout_strip(area, label, entries)?;
    let style = text_style(STRIP_TEXT_PX).pos(Pos::new(HPos::Left, VPos::Center));
    let centre = |row: u32| (row * STRIP_ROW_PX + STRIP_ROW_PX / 2 + 3) as i32;
    let (x, row) = places[0];
    area.draw(&Text::new(
        label.to_string(),
        (x, centre(row)),
        style.clone(),
    ))?;
    for ((name, swatch), &(x, row)) in entries.iter().zip(&places[1..]) {
        let y = centre(row);
        match *swatch {
            Swatch::Line(pen) => {
                let style = pen.colour.stroke_width(pen.width + 1);
                let points = vec![(x, y), (x + 44, y)];
                if pen.dashed {
                    area.draw(&DashedPathElement::new(points, DASH_PX, GAP_PX, style))?;
                } else {
                    area.draw(&PathElement::new(points, style))?;
                }
            }
            Swatch::Fill(colour) => {
                area.draw(&Rectangle::new(
                    [(x + 6, y - 8), (x + 38, y + 8)],
                    colour.filled(),
                ))?;
                area.draw(&Rectangle::new(
                    [(x + 6, y - 8), (x + 38, y + 8)],
                    TREE_EDGE,
                ))?;
            }
        }
        area.draw(&Text::new(name.clone(), (x + 52, y), style.clone()))?;
    }
    Ok(())
}

/// Splits a panel into its strip (label and legend) and the chart area below, and draws the strip.
pub fn panel_with_strip<'a>(
    panel: &Area<'a>,
    label: &str,
    entries: &[(String, Swatch)],
) -> Result<Area<'a>, BoxError> {
    let h = strip_height(panel, label, entries)?;
    let (strip, chart) = panel.split_vertically(h);
    draw_strip(&strip, label, entries)?;
    Ok(chart)
}

/// The chart layout shared by all panels.
pub fn chart_builder<'a, 'b>(area: &'a Area<'b>) -> ChartBuilder<'a, 'b, BitMapBackend<'b>> {
    let mut b = ChartBuilder::on(area);
    b.margin_left(CHART_MARGIN_LEFT)
        .margin_right(30)
        .margin_top(8)
        .margin_bottom(6)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA);
    b
}

/// Draws the figure caption and returns the area below it.
pub fn captioned<'a>(root: &Area<'a>, caption: &str) -> Result<Area<'a>, BoxError> {
    let below = root.titled(caption, text_style(CAPTION_PX))?;
    Ok(below.margin(4, 0, 0, 0))
}

pub fn caption(figure: &str, title: &str) -> String {
    if title.is_empty() {
        figure.to_string()
    } else {
        format!("{figure} \u{2014} {title}")
    }
}

/// Tick labels per axis (plotters picks "nice" values, at most this many).
pub const TICKS: usize = 11;

/// Tick labels for a linear axis over `range`: the same number of decimals on every tick, as
/// many as the tick spacing needs; scientific notation for tiny or huge magnitudes; never "-0".
pub fn tick_labels(range: &Range<f64>) -> impl Fn(&f64) -> String {
    let ticks = RangedCoordf64::from(range.clone()).key_points(TICKS);
    let span = (range.end - range.start).abs();
    let step = ticks
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::INFINITY, f64::min);
    let step = if step.is_finite() && step > 0.0 {
        step
    } else {
        span.max(f64::MIN_POSITIVE)
    };
    let max_abs = ticks.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let scientific = max_abs >= 1e5 || (max_abs > 0.0 && max_abs < 1e-3);
    let digits = if scientific {
        // Significant digits after the first that tell neighbouring ticks apart.
        ((max_abs / step).log10().ceil().max(0.0) as usize).min(8)
    } else {
        // The fewest decimals that represent every tick exactly (to 1e-3 of a step).
        let mut d = ((-step.log10()).ceil().max(0.0) as usize).min(10);
        while d < 10
            && ticks.iter().any(|&t| {
                let scale = 10f64.powi(d as i32);
                ((t * scale).round() / scale - t).abs() > 1e-3 * step
            })
        {
            d += 1;
        }
        d
    };
    move |v: &f64| {
        // Ticks at zero come out as tiny residues (and -0.0) from the tick arithmetic.
        let v = if v.abs() < 1e-6 * step { 0.0 } else { *v };
        if scientific && v == 0.0 {
            "0".to_string()
        } else if scientific {
            format!("{v:.digits$e}")
        } else {
            format!("{v:.digits$}")
        }
    }
}

/// Grid and axis styling shared by all panels.
macro_rules! styled_mesh {
    ($chart:expr, $x_desc:expr, $y_desc:expr) => {
        $chart
            .configure_mesh()
            .x_desc($x_desc)
            .y_desc($y_desc)
            .x_labels(TICKS)
            .y_labels(TICKS)
            .max_light_lines(4)
            .label_style(text_style(TICK_PX))
            .axis_desc_style(text_style(AXIS_DESC_PX))
            .bold_line_style(RGBColor(210, 210, 210))
            .light_line_style(RGBColor(238, 238, 238))
            .axis_style(GREY)
    };
}
pub(crate) use styled_mesh;

/// One time panel: label and legend strip, then the series against t with a linear y axis.
pub fn time_panel(
    panel: &Area,
    label: &str,
    y_desc: &str,
    t: Range<f64>,
    series: &[Series],
) -> Result<(), BoxError> {
    let entries: Vec<_> = series
        .iter()
        .map(|s| (s.name.clone(), Swatch::Line(s.pen)))
        .collect();
    let area = panel_with_strip(panel, label, &entries)?;
    let (_, y) = extents(series.iter().flat_map(|s| &s.lines));
    let y = y.padded(0.06, -1.0..1.0);
    let (t_labels, y_labels) = (tick_labels(&t), tick_labels(&y));
    let mut chart = chart_builder(&area).build_cartesian_2d(t, y)?;
    styled_mesh!(chart, "t [s]", y_desc)
        .x_label_formatter(&t_labels)
        .y_label_formatter(&y_labels)
        .draw()?;
    for s in series {
        draw_lines(&mut chart, &s.lines, s.pen)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The figures.

/// Widest stretch between the axes' metres-per-pixel that Fig. 5 corrects to equal scaling;
/// beyond it (a long run: a strip of hundreds of metres) each axis is scaled on its own.
const MAX_ASPECT_CORRECTION: f64 = 6.0;

/// Widens one of the ranges so both axes have the same metres per pixel on a `w` x `h` plot.
pub fn equal_scaling(x: Range<f64>, y: Range<f64>, (w, h): (u32, u32)) -> (Range<f64>, Range<f64>) {
    let (w, h) = (f64::from(w.max(1)), f64::from(h.max(1)));
    let ux = (x.end - x.start) / w;
    let uy = (y.end - y.start) / h;
    let stretch = ux.max(uy) / ux.min(uy);
    if stretch.is_nan() || stretch > MAX_ASPECT_CORRECTION {
        return (x, y);
    }
    let u = ux.max(uy);
    let centred = |r: Range<f64>, span: f64| {
        let mid = 0.5 * (r.start + r.end);
        mid - 0.5 * span..mid + 0.5 * span
    };
    (centred(x, u * w), centred(y, u * h))
}

/// The trees' footprints as (lower-left, upper-right) corners, usable numbers only.
pub fn footprints(trees: &[Tree]) -> Vec<[(f64, f64); 2]> {
    trees
        .iter()
        .filter(|t| t.centre.iter().chain(&t.size).all(|&v| usable(v)))
        .map(|t| {
            let [cx, cy] = t.centre;
            let [sx, sy] = t.size.map(|s| 0.5 * s.abs());
            [(cx - sx, cy - sy), (cx + sx, cy + sy)]
        })
        .collect()
}

/// An x-y map at equal scale over the lines' extents `x`, `y` and the tree footprints, its mesh
/// and the trees drawn: Fig. 5's chart, for one vehicle or a fleet.
pub fn xy_map<'a, 'b>(
    area: &'a Area<'b>,
    mut x: Extent,
    mut y: Extent,
    trees: &[[(f64, f64); 2]],
) -> Result<
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    BoxError,
> {
    for &[(x0, y0), (x1, y1)] in trees {
        x.include(x0);
        x.include(x1);
        y.include(y0);
        y.include(y1);
    }
    let (x, y) = (x.padded(0.03, 0.0..1.0), y.padded(0.08, -1.0..1.0));
    // The plotting area's size does not depend on the ranges: measure it on a throwaway chart.
    let plot_px = chart_builder(area)
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)?
        .plotting_area()
        .dim_in_pixel();
    let (x, y) = equal_scaling(x, y, plot_px);
    let (x_labels, y_labels) = (tick_labels(&x), tick_labels(&y));
    let mut chart = chart_builder(area).build_cartesian_2d(x, y)?;
    styled_mesh!(chart, "x [m]", "y [m]")
        .x_label_formatter(&x_labels)
        .y_label_formatter(&y_labels)
        .draw()?;
    chart.draw_series(
        trees
            .iter()
            .map(|&corners| Rectangle::new(corners, TREE_FILL.mix(0.85).filled())),
    )?;
    chart.draw_series(
        trees
            .iter()
            .map(|&corners| Rectangle::new(corners, TREE_EDGE.stroke_width(1))),
    )?;
    Ok(chart)
}

/// Fig. 5: the reference path (dashed), the flown path (solid) and the trees in the x-y plane.
fn fig5_path_xy(root: &Area, data: &FigureData) -> Result<(), BoxError> {
    let rows = data.rows;
    let reference = if data.path.is_empty() {
        polylines(rows.len(), |i| (rows[i].reference[0], rows[i].reference[1]))
    } else {
        polylines(data.path.len(), |i| (data.path[i][0], data.path[i][1]))
    };
    let flown = polylines(rows.len(), |i| (rows[i].position[0], rows[i].position[1]));
    let trees = footprints(data.trees);

    let area = captioned(
        root,
        &caption(
            "Fig. 5: reference path p_ref and flown path in the x-y plane",
            data.title,
        ),
    )?;
    let entries = [
        (
            "reference path (x_ref, y_ref)".to_string(),
            Swatch::Line(REFERENCE),
        ),
        ("flown path (x, y)".to_string(), Swatch::Line(MEASURED)),
        ("trees (footprints)".to_string(), Swatch::Fill(TREE_FILL)),
    ];
    let area = panel_with_strip(&area, "", &entries)?;

    let (x, y) = extents(reference.iter().chain(&flown));
    let mut chart = xy_map(&area, x, y, &trees)?;
    draw_lines(&mut chart, &flown, MEASURED)?;
    draw_lines(&mut chart, &reference, REFERENCE)?;
    Ok(())
}

/// Fig. 7: (a) z(t) and z_ref(t); (b) psi(t) and psi_ref(t).
fn fig7_z_psi(root: &Area, data: &FigureData) -> Result<(), BoxError> {
    let rows = data.rows;
    let area = captioned(
        root,
        &caption("Fig. 7: altitude and yaw against time", data.title),
    )?;
    let panels = area.split_evenly((2, 1));
    let t = time_range(rows);
    time_panel(
        &panels[0],
        "(a) altitude",
        "z [m]",
        t.clone(),
        &[
            Series::of_rows("z(t)", rows, MEASURED, |r| r.position[2]),
            Series::of_rows("z_ref(t)", rows, REFERENCE, |r| r.reference[2]),
        ],
    )?;
    time_panel(
        &panels[1],
        "(b) yaw",
        "\u{3c8} [rad]",
        t,
        &[
            Series::of_rows("\u{3c8}(t)", rows, MEASURED, |r| r.euler[2]),
            Series::of_rows("\u{3c8}_ref(t)", rows, REFERENCE, |r| r.reference[3]),
        ],
    )
}

/// Fig. 8: (a) x(t) and x_ref(t); (b) y(t) and y_ref(t).
fn fig8_x_y(root: &Area, data: &FigureData) -> Result<(), BoxError> {
    let rows = data.rows;
    let area = captioned(
        root,
        &caption(
            "Fig. 8: longitudinal and lateral motion against time",
            data.title,
        ),
    )?;
    let panels = area.split_evenly((2, 1));
    let t = time_range(rows);
    time_panel(
        &panels[0],
        "(a) longitudinal motion",
        "x [m]",
        t.clone(),
        &[
            Series::of_rows("x(t)", rows, MEASURED, |r| r.position[0]),
            Series::of_rows("x_ref(t)", rows, REFERENCE, |r| r.reference[0]),
        ],
    )?;
    time_panel(
        &panels[1],
        "(b) lateral motion",
        "y [m]",
        t,
        &[
            Series::of_rows("y(t)", rows, MEASURED, |r| r.position[1]),
            Series::of_rows("y_ref(t)", rows, REFERENCE, |r| r.reference[1]),
        ],
    )
}

/// Fraction of the run, from its start, that the zoom panel leaves out.
const ZOOM_SKIP: f64 = 0.2;

/// Tracking errors: (a) the whole run, (b) the last 80 % with its own y scale (the steady state),
/// (c) |e| on a log scale (both at once, every channel visible whatever its size).
fn tracking_errors(root: &Area, data: &FigureData) -> Result<(), BoxError> {
    const NAMES: [&str; 4] = ["e_x", "e_y", "e_z", "e_\u{3c8}"];
    const COLOURS: [RGBColor; 4] = [BLUE, ORANGE, GREEN, RED];
    let pen = |ch: usize| Pen {
        colour: COLOURS[ch],
        width: 2,
        dashed: false,
    };
    // The four errors of `rows`, skipping rows before `from`: plotters clamps points outside the
    // axes onto the border, and an unsorted or NaN time column could leave some in a tail slice.
    let errors = |rows: &[Row], from: f64| -> Vec<Series> {
        (0..4)
            .map(|ch| {
                Series::of_rows(NAMES[ch], rows, pen(ch), |r| {
                    if r.t < from {
                        f64::NAN
                    } else {
                        tracking_error(r, ch)
                    }
                })
            })
            .collect()
    };
    let rows = data.rows;
    let area = captioned(
        root,
        &caption(
            "Tracking errors e = p \u{2212} p_ref, e_\u{3c8} = \u{3c8} \u{2212} \u{3c8}_ref",
            data.title,
        ),
    )?;
    let panels = area.split_evenly((3, 1));
    let y_desc = "e [m], e_\u{3c8} [rad]";

    // (a) Whole run.
    let t = time_range(rows);
    time_panel(
        &panels[0],
        "(a) whole run",
        y_desc,
        t.clone(),
        &errors(rows, t.start),
    )?;

    // (b) The last 80 % of the time, decimated afresh for full resolution, y autoscaled.
    let t_cut = t.start + ZOOM_SKIP * (t.end - t.start);
    let tail = &rows[rows.partition_point(|r| r.t < t_cut)..];
    time_panel(
        &panels[1],
        "(b) zoom: last 80 % of the run",
        y_desc,
        t_cut..t.end,
        &errors(tail, t_cut),
    )?;

    // (c) |e| on a log axis. Exact zeros cannot be shown: they (and anything smaller than the
    // floor) are drawn at the floor, the bottom of the axis.
    let abs: Vec<Series> = (0..4)
        .map(|ch| Series::of_rows(NAMES[ch], rows, pen(ch), |r| tracking_error(r, ch).abs()))
        .collect();
    let mut e = Extent::EMPTY;
    for &(_, v) in abs.iter().flat_map(|s| &s.lines).flatten() {
        if v > 0.0 {
            e.include(v);
        }
    }
    let range = e.log_range(2.0, 1e-12..1.0);
    let floor = range.start;
    let entries: Vec<_> = abs
        .iter()
        .map(|s| (format!("|{}|", s.name), Swatch::Line(s.pen)))
        .collect();
    let chart_area = panel_with_strip(&panels[2], "(c) |e|, log scale", &entries)?;
    let t_labels = tick_labels(&t);
    let mut chart = chart_builder(&chart_area).build_cartesian_2d(t, range.log_scale())?;
    styled_mesh!(chart, "t [s]", "|e| [m], |e_\u{3c8}| [rad]")
        .x_label_formatter(&t_labels)
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()?;
    for s in &abs {
        let clamped: Vec<Vec<(f64, f64)>> = s
            .lines
            .iter()
            .map(|l| l.iter().map(|&(t, v)| (t, v.max(floor))).collect())
            .collect();
        draw_lines(&mut chart, &clamped, s.pen)?;
    }
    Ok(())
}

/// x coordinate of percentile p on the percentile plot: log10(1 / (1 - p)).
fn percentile_x(p: f64) -> f64 {
    -(1.0 - p).log10()
}

/// Label of the percentile at x = log10(1 / (1 - p)): 50 %, 90 %, 99 %, 99.9 %, ...
fn percentile_label(x: f64) -> String {
    let nines = x.round();
    if (x - percentile_x(0.5)).abs() < 1e-9 {
        "50%".to_string()
    } else if nines < 0.5 {
        "0%".to_string()
    } else if nines < 2.5 {
        format!("{}%", 100 - 10i64.pow(2 - nines as u32))
    } else {
        format!("99.{}%", "9".repeat(nines as usize - 2))
    }
}

/// The x axis of the percentile plot: x = log10(1 / (1 - p)) from 0 to `nines`, linear in x,
/// with ticks (labelled as percentiles) at 0 %, 50 % and every whole number of nines.
struct PercentileAxis {
    nines: f64,
    /// Right end of the axis, a little beyond the last tick so its label fits.
    end: f64,
}

impl Ranged for PercentileAxis {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;

    fn map(&self, x: &f64, limit: (i32, i32)) -> i32 {
        let fraction = (x / self.end).clamp(-1.0, 2.0);
        limit.0 + (fraction * f64::from(limit.1 - limit.0)).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            // Light grid lines at 80 %, 95 %, 98 % and their counterparts in every decade.
            let max = self.nines as u32;
            (0..max)
                .flat_map(|k| {
                    [0.8, 0.95, 0.98].map(|p| percentile_x(1.0 - (1.0 - p) * 0.1f64.powi(k as i32)))
                })
                .filter(|&x| x < self.nines)
                .collect()
        } else {
            let mut ticks = vec![0.0, percentile_x(0.5)];
            ticks.extend((1..=self.nines as u32).map(f64::from));
            ticks
        }
    }

    fn range(&self) -> Range<f64> {
        0.0..self.end
    }
}

impl ValueFormatter<f64> for PercentileAxis {
    fn format(x: &f64) -> String {
        percentile_label(*x)
    }
}

/// A latency in microseconds for a tick label.
fn format_us(v: f64) -> String {
    if v >= 10.0 {
        format!("{v:.0}")
    } else if v >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Curve colours of the latency plot, in legend order (repeated, alternately dashed).
const CURVE_COLOURS: [RGBColor; 5] = [BLUE, ORANGE, GREEN, RED, PURPLE];

/// The classic HdrHistogram percentile plot: latency against log10(1 / (1 - p)).
fn latency_percentiles(root: &Area, data: &FigureData) -> Result<(), BoxError> {
    let series: Vec<Series> = data
        .latencies
        .iter()
        .enumerate()
        .map(|(k, c)| Series {
            name: c.name.clone(),
            lines: polylines(c.points.len(), |i| {
                let (p, v) = c.points[i];
                if (0.0..1.0).contains(&p) && v > 0.0 {
                    (percentile_x(p), v)
                } else {
                    (f64::NAN, f64::NAN)
                }
            }),
            // Beyond five curves the colours repeat: the second round is dashed, and so on.
            pen: Pen {
                colour: CURVE_COLOURS[k % CURVE_COLOURS.len()],
                width: 2,
                dashed: (k / CURVE_COLOURS.len()) % 2 == 1,
            },
        })
        .collect();
    let area = captioned(
        root,
        &caption("Latency by percentile (HdrHistogram style)", data.title),
    )?;
    let entries: Vec<_> = series
        .iter()
        .map(|s| (s.name.clone(), Swatch::Line(s.pen)))
        .collect();
    let area = panel_with_strip(&area, "", &entries)?;

    let (x, y) = extents(series.iter().flat_map(|s| &s.lines));
    // Whole "nines" on the x axis: at least up to 99 %, at most 16 (p < 1 in f64: 1 - p >= 2^-53).
    let nines = if x.is_empty() {
        2.0
    } else {
        // (x.hi is 5.000000000000001 for p = 0.99999.)
        (x.hi - 1e-9).ceil().clamp(2.0, 16.0)
    };
    let x_axis = PercentileAxis {
        nines,
        end: nines + 0.15,
    };
    let y_axis = y.log_range(1.25, 1.0..1000.0).log_scale();
    let mut chart = chart_builder(&area).build_cartesian_2d(x_axis, y_axis)?;
    styled_mesh!(chart, "percentile", "latency [\u{b5}s]")
        .y_label_formatter(&|v| format_us(*v))
        .draw()?;
    for s in &series {
        draw_lines(&mut chart, &s.lines, s.pen)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_extremes_and_bounds_the_count() {
        let n = 1_000_000;
        let lines = polylines(n, |i| {
            let t = i as f64 * 1e-3;
            (t, if i == 123_457 { 50.0 } else { t.sin() })
        });
        assert_eq!(lines.len(), 1);
        let line = &lines[0];
        assert!(line.len() <= MAX_POINTS_PER_SERIES);
        assert!(line.iter().any(|&(_, y)| y == 50.0), "the spike survives");
        assert_eq!(line[0], (0.0, 0.0));
        assert_eq!(line.last().unwrap().0, (n - 1) as f64 * 1e-3);
        assert!(line.windows(2).all(|w| w[0].0 < w[1].0), "index order");
    }

    #[test]
    fn non_finite_samples_split_lines() {
        let ys = [1.0, 2.0, f64::NAN, 3.0, f64::INFINITY, 4.0, 5.0, 1e300];
        let lines = polylines(ys.len(), |i| (i as f64, ys[i]));
        assert_eq!(
            lines,
            vec![
                vec![(0.0, 1.0), (1.0, 2.0)],
                vec![(3.0, 3.0)],
                vec![(5.0, 4.0), (6.0, 5.0)]
            ]
        );
        assert!(polylines(0, |_| (0.0, 0.0)).is_empty());
    }

    #[test]
    fn ranges_never_degenerate() {
        let mut e = Extent::EMPTY;
        assert_eq!(e.padded(0.1, -1.0..1.0), -1.0..1.0);
        e.include(0.0);
        assert_eq!(e.padded(0.1, -1.0..1.0), -1.0..1.0);
        let mut e = Extent::EMPTY;
        e.include(2.0);
        assert_eq!(e.padded(0.1, -1.0..1.0), 1.9..2.1);
        e.include(f64::NAN);
        e.include(4.0);
        let r = e.padded(0.5, -1.0..1.0);
        assert_eq!(r, 1.0..5.0);
        assert_eq!(Extent::EMPTY.log_range(2.0, 1.0..10.0), 1.0..10.0);
    }

    #[test]
    fn percentile_labels() {
        assert_eq!(percentile_label(0.0), "0%");
        assert_eq!(percentile_label(percentile_x(0.5)), "50%");
        assert_eq!(percentile_label(1.0), "90%");
        assert_eq!(percentile_label(2.0), "99%");
        assert_eq!(percentile_label(3.0), "99.9%");
        assert_eq!(percentile_label(5.0), "99.999%");
        assert!((percentile_x(0.999) - 3.0).abs() < 1e-9);
    }

    #[test]
    fn equal_scaling_widens_the_short_axis() {
        let (x, y) = equal_scaling(0.0..20.0, -5.0..5.0, (1000, 1000));
        assert_eq!(x, 0.0..20.0);
        assert_eq!(y, -10.0..10.0);
        // Too elongated: left alone.
        let (x, y) = equal_scaling(0.0..2000.0, -5.0..5.0, (1000, 1000));
        assert_eq!((x, y), (0.0..2000.0, -5.0..5.0));
    }

    #[test]
    fn tick_labels_have_the_decimals_the_ticks_need() {
        let f = tick_labels(&(0.0..40.0));
        assert_eq!(
            (f(&0.0), f(&5.0), f(&35.0)),
            ("0".into(), "5".into(), "35".into())
        );
        let f = tick_labels(&(-1.05..0.05));
        assert_eq!((f(&-0.1), f(&-1e-17)), ("-0.1".into(), "0.0".into()));
        let f = tick_labels(&(-0.0185..0.0012));
        assert_eq!(f(&-0.016), "-0.016");
        let f = tick_labels(&(-3e-7..2e-7));
        assert_eq!(f(&-2e-7), "-2.0e-7");
        let f = tick_labels(&(0.0..2.5e6));
        assert_eq!(f(&2e6), "2.0e6");
    }

    #[test]
    fn yaw_error_wraps() {
        assert!((angle_error(3.1, -3.1) - (6.2 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
        assert_eq!(angle_error(0.25, 0.0), 0.25);
    }
}
