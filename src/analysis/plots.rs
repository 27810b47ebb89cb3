//! SVG figures of a run's report (plotters, SVG backend; no font files needed).
//!
//! One function per figure; each takes plain series so it can be tested and reused.
//! Axes are labelled with the quantity and its unit; log scales where the paper uses
//! them (spectrum and structure functions log–log, PDFs with a log ordinate).

use plotters::coord::types::RangedCoordf64;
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

fn plot_err(e: impl std::fmt::Display) -> String {
    format!("plotting: {e}")
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
) -> Result<(), String> {
    let p = panel;
    let visible = |c: &Curve| -> Vec<(f64, f64)> {
        c.points
            .iter()
            .copied()
            .filter(|&(x, y)| {
                x.is_finite() && y.is_finite() && (!p.log_x || x > 0.0) && (!p.log_y || y > 0.0)
            })
            .collect()
    };
    let all: Vec<(f64, f64)> = p.curves.iter().flat_map(visible).collect();
    // A log axis over less than a decade would carry no tick labels: linear then.
    let spans_decade = |v: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) = v.fold((f64::INFINITY, 0.0f64), |(a, b), x| (a.min(x), b.max(x)));
        hi >= 10.0 * lo
    };
    let p = &Panel {
        title: p.title.clone(),
        x_label: p.x_label.clone(),
        y_label: p.y_label.clone(),
        log_x: p.log_x && spans_decade(&mut all.iter().map(|q| q.0)),
        log_y: p.log_y && spans_decade(&mut all.iter().map(|q| q.1)),
        curves: Vec::new(),
    };
    let curves = &panel.curves;
    let Some(xr) = range(all.iter().map(|q| q.0), p.log_x) else {
        area.titled(&format!("{} (no data yet)", p.title), ("sans-serif", 18))
            .map_err(plot_err)?;
        return Ok(());
    };
    let yr = range(all.iter().map(|q| q.1), p.log_y).expect("x range implies y range");
    let mut b = ChartBuilder::on(area);
    b.caption(&p.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(80);
    macro_rules! finish {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(p.x_label.as_str())
                .y_desc(p.y_label.as_str())
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .draw()
                .map_err(plot_err)?;
            for (i, c) in curves.iter().enumerate() {
                let col = PALETTE[i % PALETTE.len()];
                let pts = visible(c);
                if c.markers {
                    chart
                        .draw_series(pts.iter().map(|&q| Circle::new(q, 3, col.filled())))
                        .map_err(plot_err)?
                        .label(c.label.as_str())
                        .legend(move |(x, y)| Circle::new((x + 10, y), 3, col.filled()));
                } else {
                    chart
                        .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                        .map_err(plot_err)?
                        .label(c.label.as_str())
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                        });
                }
                if let Some(labels) = &c.labels {
                    let texts: Vec<_> = c
                        .points
                        .iter()
                        .zip(labels)
                        .filter(|((x, y), _)| {
                            x.is_finite()
                                && y.is_finite()
                                && (!p.log_x || *x > 0.0)
                                && (!p.log_y || *y > 0.0)
                        })
                        .map(|(&q, l)| {
                            EmptyElement::at(q)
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
                            x.is_finite()
                                && e.is_finite()
                                && (!p.log_y || *y - **e > 0.0)
                                && (!p.log_x || *x > 0.0)
                        })
                        .map(|(&(x, y), &e)| PathElement::new(vec![(x, y - e), (x, y + e)], col))
                        .collect();
                    chart.draw_series(bars).map_err(plot_err)?;
                }
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(plot_err)?;
        }};
    }
    match (p.log_x, p.log_y) {
        (true, true) => finish!(b
            .build_cartesian_2d((xr.0..xr.1).log_scale(), (yr.0..yr.1).log_scale())
            .map_err(plot_err)?),
        (true, false) => finish!(b
            .build_cartesian_2d((xr.0..xr.1).log_scale(), yr.0..yr.1)
            .map_err(plot_err)?),
        (false, true) => finish!(b
            .build_cartesian_2d(xr.0..xr.1, (yr.0..yr.1).log_scale())
            .map_err(plot_err)?),
        (false, false) => {
            let chart: ChartContext<DB, Cartesian2d<RangedCoordf64, RangedCoordf64>> = b
                .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
                .map_err(plot_err)?;
            finish!(chart)
        }
    }
    Ok(())
}

/// Writes panels stacked vertically into one SVG file.
pub fn write_svg(path: &Path, panels: &[Panel]) -> Result<(), String> {
    let h = 420 * panels.len() as u32;
    let root = SVGBackend::new(path, (760, h)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let areas = root.split_evenly((panels.len(), 1));
    for (a, p) in areas.iter().zip(panels) {
        draw_panel(a, p)?;
    }
    root.present().map_err(plot_err)
}

#[cfg(test)]
mod tests {
    use super::range;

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
