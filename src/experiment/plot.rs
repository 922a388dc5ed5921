//! Learning curves as SVG with plotters: one line per series (the mean), a shaded band (its
//! spread), and optional horizontal reference lines (a baseline's mean evaluation reward).

use std::path::Path;

use plotters::prelude::*;

use super::report::CurvePoint;
use super::{io_err, ExpError, Result};

/// Colours of the series, in order.
const COLOURS: [RGBColor; 6] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// One curve: its legend name and points (mean and band per episode).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// Points by episode.
    pub points: Vec<CurvePoint>,
}

/// One training run's curve: the mean accumulated reward over actors per episode, shaded
/// between the actors' minimum and maximum.
pub fn run_curve(points: &[CurvePoint], path: &Path, title: &str) -> Result<()> {
    let series = [Series { name: "mean over actors (band: min-max)".into(), points: points.to_vec() }];
    curves(&series, &[], path, title)
}

/// Draws `series` (lines with shaded bands) and `references` (dashed horizontal lines).
pub fn curves(series: &[Series], references: &[(String, f64)], path: &Path, title: &str) -> Result<()> {
    let svg_err = |e: String| ExpError::Svg { path: path.display().to_string(), message: e };
    // plotters reports a failed write only when the backend drops: check writability first.
    std::fs::File::create(path).map_err(io_err(path))?;
    let all = series.iter().flat_map(|s| s.points.iter());
    let x_max = all.clone().map(|p| p.episode).max().unwrap_or(1).max(1) as f64;
    let mut y_lo = all.clone().map(|p| p.min).fold(f64::INFINITY, f64::min);
    let mut y_hi = all.map(|p| p.max).fold(f64::NEG_INFINITY, f64::max);
    for (_, y) in references {
        (y_lo, y_hi) = (y_lo.min(*y), y_hi.max(*y));
    }
    if !(y_lo.is_finite() && y_hi.is_finite()) {
        (y_lo, y_hi) = (0.0, 1.0);
    }
    let pad = ((y_hi - y_lo) * 0.05).max(1e-6);
    let root = SVGBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| svg_err(e.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(1.0..x_max, (y_lo - pad)..(y_hi + pad))
        .map_err(|e| svg_err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("episode (per actor)")
        .y_desc("accumulated reward")
        .draw()
        .map_err(|e| svg_err(e.to_string()))?;
    for (i, s) in series.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let band: Vec<(f64, f64)> = s
            .points
            .iter()
            .map(|p| (p.episode as f64, p.max))
            .chain(s.points.iter().rev().map(|p| (p.episode as f64, p.min)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15).filled())))
            .map_err(|e| svg_err(e.to_string()))?;
        chart
            .draw_series(LineSeries::new(s.points.iter().map(|p| (p.episode as f64, p.mean)), colour.stroke_width(2)))
            .map_err(|e| svg_err(e.to_string()))?
            .label(s.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
    }
    for (j, (name, y)) in references.iter().enumerate() {
        let colour = COLOURS[(series.len() + j) % COLOURS.len()];
        let dashes: Vec<(f64, f64)> = (0..40)
            .map(|k| 1.0 + (x_max - 1.0) * k as f64 / 40.0)
            .collect::<Vec<_>>()
            .chunks(2)
            .flat_map(|c| c.iter().map(|&x| (x, *y)).collect::<Vec<_>>())
            .collect();
        for pair in dashes.chunks(2) {
            chart
                .draw_series(LineSeries::new(pair.to_vec(), colour.stroke_width(2)))
                .map_err(|e| svg_err(e.to_string()))?;
        }
        chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
            .map_err(|e| svg_err(e.to_string()))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 8, y)], colour.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| svg_err(e.to_string()))?;
    root.present().map_err(|e| svg_err(e.to_string()))
}
