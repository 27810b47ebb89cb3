//! SVG figures of a run's report (plotters, SVG backend; no font files needed).
//!
//! One function per figure; each takes plain series so it can be tested and reused.
//! Axes are labelled with the quantity and its unit; log scales where the paper uses
//! them (spectrum and structure functions log–log, PDFs with a log ordinate).

use plotters::prelude::*;
use std::path::Path;

/// A named curve: points, and whether to draw it as markers instead of a line.
pub struct Curve {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub markers: bool,
    /// Vertical error bars (half-widths), one per point, when known.
    pub errors: Option<Vec<f64>>,
    /// A text beside each point, when given.
    pub labels: Option<Vec<String>>,
}

impl Curve {
    pub fn line(label: &str, points: Vec<(f64, f64)>) -> Curve {
        Curve {
            label: label.into(),
            points,
            markers: false,
            errors: None,
            labels: None,
        }
    }
    pub fn markers(label: &str, points: Vec<(f64, f64)>) -> Curve {
        Curve {
            label: label.into(),
            points,
            markers: true,
            errors: None,
            labels: None,
        }
    }
}

/// One panel: title, axis labels, log axes, curves.
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub log_y: bool,
    pub curves: Vec<Curve>,
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

fn range(vals: impl Iterator<Item = f64>, log: bool) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals {
        if v.is_finite() && (!log || v > 0.0) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if lo > hi {
        return None;
    }
    if log {
        let (a, b) = (lo.log10(), hi.log10());
        let pad = ((b - a) * 0.05).max(0.05);
        Some((10f64.powf(a - pad), 10f64.powf(b + pad)))
    } else {
        let scale = hi.abs().max(lo.abs());
        if hi - lo <= 1e-9 * scale || scale == 0.0 {
            // A constant series (a fixed Δt): an axis of ±50% around it (±1 around 0),
            // not a window of rounding noise.
            let half = if scale > 0.0 { 0.5 * scale } else { 1.0 };
            return Some((lo - half, hi + half));
        }
        let pad = ((hi - lo) * 0.05).max(scale * 1e-3);
        Some((lo - pad, hi + pad))
    }
}

/// Tick labels: at most 4 significant digits, scientific outside [1e-3, 1e4).
pub fn tick(v: &f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        return "0".into();
    }
    if (1e-3..1e4).contains(&a) {
        let digits = (3 - a.log10().floor() as i32).clamp(0, 6) as usize;
        let s = format!("{v:.digits$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        let s = format!("{v:.1e}");
        s.replace(".0e", "e")
    }
}

/// One axis as drawn: linear in the plotted coordinate, which is log10 of the value
/// on a log axis, with its labelled ticks and its light grid lines.
#[derive(Debug)]
pub struct Axis {
    pub log: bool,
    /// The plotted range (log10 units on a log axis).
    pub lo: f64,
    pub hi: f64,
    /// Labelled ticks and light grid lines, in plotted units.
    pub ticks: Vec<f64>,
    pub light: Vec<f64>,
}

impl Axis {
    /// The axis over `range` (in values), log or linear.
    pub fn new(range: (f64, f64), log: bool) -> Axis {
        if log {
            log_axis(range.0.log10(), range.1.log10())
        } else {
            let ticks = linear_ticks(range.0, range.1, 6);
            let light = linear_ticks(range.0, range.1, 5 * ticks.len().max(1));
            Axis {
                log: false,
                lo: range.0,
                hi: range.1,
                ticks,
                light,
            }
        }
    }

    /// The plotted coordinate of a value.
    pub fn to_plot(&self, v: f64) -> f64 {
        if self.log {
            v.log10()
        } else {
            v
        }
    }

    /// The label of a tick at plotted coordinate `c`.
    pub fn label(&self, c: f64) -> String {
        if self.log {
            tick(&10f64.powf(c))
        } else {
            tick(&c)
        }
    }
}

/// The axis as a plotters coordinate: linear over [lo, hi] with our ticks as its key
/// points (labelled) and light points (grid).
struct Ticked<'a>(&'a Axis);

impl plotters::coord::ranged1d::Ranged for Ticked<'_> {
    type FormatOption = plotters::coord::ranged1d::DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let a = self.0;
        let frac = (v - a.lo) / (a.hi - a.lo);
        limit.0 + (frac * (limit.1 - limit.0) as f64).round() as i32
    }

    fn key_points<H: plotters::coord::ranged1d::KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.0.light.clone()
        } else {
            self.0.ticks.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.0.lo..self.0.hi
    }
}

/// Ticks at multiples of a 1-2-5 step, about `target` of them in [lo, hi].
fn linear_ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    let raw = (hi - lo) / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|&s| s >= 0.7 * raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// A log axis from 10^a to 10^b: labelled decades (every few on a long axis), with
/// 2 and 5 labelled too when the axis spans at most two decades, and the 1–9
/// multiples of each decade as light lines. Less than a decade with no 1-2-5 point
/// inside gets every multiple labelled.
fn log_axis(a: f64, b: f64) -> Axis {
    let (k0, k1) = (a.floor() as i32, b.ceil() as i32);
    let inside = |v: f64| v >= a - 1e-12 && v <= b + 1e-12;
    let at = |m: f64, k: i32| (m * 10f64.powi(k)).log10();
    let decades = b - a;
    let every = ((decades / 8.0).ceil() as i32).max(1);
    let mut ticks = Vec::new();
    let mut light = Vec::new();
    for k in k0..=k1 {
        if inside(k as f64) && k.rem_euclid(every) == 0 {
            ticks.push(k as f64);
        }
        for m in 2..=9 {
            let c = at(m as f64, k);
            if inside(c) {
                // The 2…9 multiples as grid lines on axes of up to four decades only
                // (beyond, they merge into grey bands).
                if decades <= 4.0 {
                    light.push(c);
                }
                if decades <= 2.0 && (m == 2 || m == 5) {
                    ticks.push(c);
                }
            }
        }
        if inside(k as f64) {
            light.push(k as f64);
        }
    }
    if ticks.len() < 2 {
        ticks = (k0..=k1)
            .flat_map(|k| (1..=9).map(move |m| at(m as f64, k)))
            .filter(|&c| inside(c))
            .collect();
    }
    if ticks.len() < 2 {
        // Within one decade between two multiples: linear ticks of the values.
        let lin = linear_ticks(10f64.powf(a), 10f64.powf(b), 4);
        ticks = lin
            .into_iter()
            .filter(|&v| v > 0.0)
            .map(f64::log10)
            .collect();
    }
    ticks.sort_by(f64::total_cmp);
    ticks.dedup_by(|x, y| (*x - *y).abs() < 1e-12);
    Axis {
        log: true,
        lo: a,
        hi: b,
        ticks,
        light,
    }
}

/// The parts of the polyline `pts` inside [x0, x1] × [y0, y1], each segment cut at the
/// border (Liang–Barsky), so a model curve that falls far below the data (a Gaussian's
/// tails on a log axis) ends at the frame instead of stretching the axis.
pub fn clip(pts: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> Vec<Vec<(f64, f64)>> {
    let mut pieces: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut open = false;
    for w in pts.windows(2) {
        let ((ax, ay), (bx, by)) = (w[0], w[1]);
        let (dx, dy) = (bx - ax, by - ay);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let mut visible = true;
        for (p, q) in [
            (-dx, ax - x.0),
            (dx, x.1 - ax),
            (-dy, ay - y.0),
            (dy, y.1 - ay),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    visible = false;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
        if !visible || t0 > t1 {
            open = false;
            continue;
        }
        let s = (ax + t0 * dx, ay + t0 * dy);
        let e = (ax + t1 * dx, ay + t1 * dy);
        if !open || t0 > 0.0 {
            pieces.push(vec![s]);
        }
        pieces.last_mut().expect("a piece is open").push(e);
        open = t1 >= 1.0;
    }
    if pts.len() == 1 {
        let (px, py) = pts[0];
        if px >= x.0 && px <= x.1 && py >= y.0 && py <= y.1 {
            pieces.push(vec![pts[0]]);
        }
    }
    pieces
}

/// Width in pixels of the legend column at the right of each panel.
const LEGEND_WIDTH: i32 = 170;

/// The legend in its own column: a swatch and the label of each curve, top down.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    curves: &[Curve],
) -> Result<(), String> {
    let font = ("sans-serif", 12).into_font();
    for (i, c) in curves.iter().enumerate() {
        let col = PALETTE[i % PALETTE.len()];
        let y = 48 + 20 * i as i32;
        if c.markers {
            area.draw(&Circle::new((14, y), 3, col.filled()))
                .map_err(plot_err)?;
        } else {
            area.draw(&PathElement::new(
                vec![(4, y), (24, y)],
                col.stroke_width(2),
            ))
            .map_err(plot_err)?;
        }
        area.draw(&Text::new(c.label.clone(), (30, y - 6), font.clone()))
            .map_err(plot_err)?;
    }
    Ok(())
}

fn plot_err(e: impl std::fmt::Display) -> String {
    format!("plotting: {e}")
}

/// The points that set a panel's axes: the data (marker curves) when there are any,
/// so that a model line (a Gaussian's tails on a log axis) is clipped to the data's
/// frame instead of stretching it; every curve otherwise.
fn ranging_points(p: &Panel) -> Vec<(f64, f64)> {
    let shown = |&(x, y): &(f64, f64)| {
        x.is_finite() && y.is_finite() && (!p.log_x || x > 0.0) && (!p.log_y || y > 0.0)
    };
    let has_data = p
        .curves
        .iter()
        .any(|c| c.markers && c.points.iter().any(shown));
    let mut out = Vec::new();
    for c in p.curves.iter().filter(|c| c.markers || !has_data) {
        out.extend(c.points.iter().copied().filter(shown));
        // The error bars are part of the data.
        for (&(x, y), &e) in c.points.iter().zip(c.errors.iter().flatten()) {
            if e.is_finite() {
                out.extend([(x, y - e), (x, y + e)].into_iter().filter(shown));
            }
        }
    }
    out
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
) -> Result<(), String> {
    let p = panel;
    let shown = |x: f64, y: f64| {
        x.is_finite() && y.is_finite() && (!p.log_x || x > 0.0) && (!p.log_y || y > 0.0)
    };
    let visible = |c: &Curve| -> Vec<(f64, f64)> {
        c.points
            .iter()
            .copied()
            .filter(|&(x, y)| shown(x, y))
            .collect()
    };
    let ranging = ranging_points(p);
    let Some(xr) = range(ranging.iter().map(|q| q.0), p.log_x) else {
        area.titled(&format!("{} (no data yet)", p.title), ("sans-serif", 18))
            .map_err(plot_err)?;
        return Ok(());
    };
    let yr = range(ranging.iter().map(|q| q.1), p.log_y).expect("x range implies y range");
    let (ax, ay) = (Axis::new(xr, p.log_x), Axis::new(yr, p.log_y));
    let to_plot = |(x, y): (f64, f64)| (ax.to_plot(x), ay.to_plot(y));
    let inside = |(x, y): (f64, f64)| x >= ax.lo && x <= ax.hi && y >= ay.lo && y <= ay.hi;
    // The legend beside the plot, never over the data.
    let (w, _) = area.dim_in_pixel();
    let (plot_area, legend_area) = area.split_horizontally(w as i32 - LEGEND_WIDTH);
    let legend_area = &legend_area;
    let mut b = ChartBuilder::on(&plot_area);
    b.caption(&p.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(80);
    let mut chart = b
        .build_cartesian_2d(Ticked(&ax), Ticked(&ay))
        .map_err(plot_err)?;
    let x_fmt = |c: &f64| ax.label(*c);
    let y_fmt = |c: &f64| ay.label(*c);
    chart
        .configure_mesh()
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .draw()
        .map_err(plot_err)?;
    for (i, c) in p.curves.iter().enumerate() {
        let col = PALETTE[i % PALETTE.len()];
        let pts: Vec<(f64, f64)> = visible(c).into_iter().map(to_plot).collect();
        if c.markers {
            chart
                .draw_series(
                    pts.iter()
                        .copied()
                        .filter(|&q| inside(q))
                        .map(|q| Circle::new(q, 3, col.filled())),
                )
                .map_err(plot_err)?;
        } else {
            let pieces = clip(&pts, (ax.lo, ax.hi), (ay.lo, ay.hi));
            let series = pieces
                .into_iter()
                .map(|piece| PathElement::new(piece, col.stroke_width(2)));
            chart.draw_series(series).map_err(plot_err)?;
        }
        if let Some(labels) = &c.labels {
            let texts: Vec<_> = c
                .points
                .iter()
                .zip(labels)
                .filter(|((x, y), _)| shown(*x, *y) && inside(to_plot((*x, *y))))
                .map(|(&q, l)| {
                    EmptyElement::at(to_plot(q))
                        + Text::new(l.clone(), (6, -12), ("sans-serif", 11).into_font())
                })
                .collect();
            chart.draw_series(texts).map_err(plot_err)?;
        }
        if let Some(err) = &c.errors {
            let bars: Vec<_> = c
                .points
                .iter()
                .zip(err)
                .filter(|((x, y), e)| {
                    shown(*x, *y) && e.is_finite() && (!p.log_y || *y - **e > 0.0)
                })
                .flat_map(|(&(x, y), &e)| {
                    let bar = [to_plot((x, y - e)), to_plot((x, y + e))];
                    clip(&bar, (ax.lo, ax.hi), (ay.lo, ay.hi))
                })
                .map(|piece| PathElement::new(piece, col))
                .collect();
            chart.draw_series(bars).map_err(plot_err)?;
        }
    }
    draw_legend(legend_area, &p.curves)?;
    Ok(())
}

/// Writes panels stacked vertically into one SVG file.
pub fn write_svg(path: &Path, panels: &[Panel]) -> Result<(), String> {
    let h = 420 * panels.len() as u32;
    let root = SVGBackend::new(path, (900, h)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let areas = root.split_evenly((panels.len(), 1));
    for (a, p) in areas.iter().zip(panels) {
        draw_panel(a, p)?;
    }
    root.present().map_err(plot_err)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(a: &Axis) -> Vec<String> {
        a.ticks.iter().map(|&c| a.label(c)).collect()
    }

    /// Regression: lags from 0.046 to 0.19 τ_η fell back to a linear axis (a log axis
    /// over less than a decade drew no labels); now 1-2-5 ticks on a log axis.
    #[test]
    fn a_log_axis_under_a_decade_labels_its_1_2_5_points() {
        let a = Axis::new((0.046, 0.19), true);
        assert!(a.log);
        assert_eq!(labels(&a), ["0.05", "0.1"]);
        // No 1…9 multiple inside: linear ticks of the values, placed logarithmically.
        let a = Axis::new((0.11, 0.19), true);
        assert_eq!(labels(&a), ["0.12", "0.14", "0.16", "0.18"]);
    }

    #[test]
    fn a_long_log_axis_labels_decades_and_thins_them_past_eight() {
        let a = Axis::new((1e-10, 1e-2), true);
        assert_eq!(labels(&a).len(), 9, "{:?}", labels(&a));
        assert!(
            a.light.iter().all(|c| (c - c.round()).abs() < 1e-12),
            "decade grid only"
        );
        let a = Axis::new((1e-30, 1.0), true);
        let l = labels(&a);
        assert!(l.len() <= 11 && l.contains(&"1".to_string()), "{l:?}");
        let a = Axis::new((1.0, 100.0), true);
        assert_eq!(labels(&a), ["1", "2", "5", "10", "20", "50", "100"]);
    }

    #[test]
    fn linear_ticks_are_multiples_of_a_1_2_5_step() {
        let l = |lo, hi, n| -> Vec<String> { linear_ticks(lo, hi, n).iter().map(tick).collect() };
        assert_eq!(l(0.0, 1.0, 5), ["0", "0.2", "0.4", "0.6", "0.8", "1"]);
        assert_eq!(
            l(-17.0, 17.0, 6),
            ["-15", "-10", "-5", "0", "5", "10", "15"]
        );
        assert_eq!(
            l(0.0095, 0.0305, 6),
            ["0.01", "0.015", "0.02", "0.025", "0.03"]
        );
    }

    #[test]
    fn clipping_cuts_segments_at_the_frame_and_splits_reentering_lines() {
        // A line dropping out of the bottom at y = 0 and coming back.
        let pts = [(0.0, 1.0), (1.0, -1.0), (2.0, -1.0), (3.0, 1.0)];
        let pieces = clip(&pts, (0.0, 3.0), (0.0, 2.0));
        assert_eq!(pieces.len(), 2, "{pieces:?}");
        assert_eq!(pieces[0], vec![(0.0, 1.0), (0.5, 0.0)]);
        assert_eq!(pieces[1], vec![(2.5, 0.0), (3.0, 1.0)]);
        assert!(clip(&[(5.0, 5.0), (6.0, 6.0)], (0.0, 1.0), (0.0, 1.0)).is_empty());
    }

    /// Regression: the Gaussian beside the acceleration PDF reached 1e-60 and the
    /// data were squeezed into the top tenth of the panel.
    #[test]
    fn data_markers_set_the_axes_and_model_lines_do_not() {
        let panel = Panel {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            log_x: false,
            log_y: true,
            curves: vec![
                Curve::markers("data", vec![(0.0, 0.4), (5.0, 1e-4)]),
                Curve::line("model", vec![(0.0, 0.4), (20.0, 1e-60)]),
            ],
        };
        let pts = ranging_points(&panel);
        let lo = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        assert_eq!(lo, 1e-4);
        assert!(pts.iter().all(|p| p.0 <= 5.0));
        // Error bars widen the frame.
        let mut panel = panel;
        panel.curves[0].errors = Some(vec![0.5, 0.5e-4]);
        let pts = ranging_points(&panel);
        let lo = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let hi = pts.iter().map(|p| p.1).fold(0.0, f64::max);
        assert_eq!((lo, hi), (0.5e-4, 0.9));
    }

    /// Regression: a constant Δt drew an axis of 0.00999–0.01001 (ticks of rounding).
    #[test]
    fn a_constant_series_gets_an_axis_wider_than_its_rounding() {
        let (a, b) = range([0.01, 0.01, 0.01].into_iter(), false).unwrap();
        assert!(a <= 0.005 + 1e-15 && b >= 0.015 - 1e-15, "{a} {b}");
        let (a, b) = range([0.0, 0.0].into_iter(), false).unwrap();
        assert_eq!((a, b), (-1.0, 1.0));
        // A varying series keeps a 5% margin.
        let (a, b) = range([1.0, 2.0].into_iter(), false).unwrap();
        assert!((a - 0.95).abs() < 1e-12 && (b - 2.05).abs() < 1e-12);
    }
}
