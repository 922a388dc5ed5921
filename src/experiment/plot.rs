//! Pictures as SVG with plotters.
//!
//! - [`curves`]: learning curves, one line per series (the mean), a shaded band (its spread), and
//!   optional horizontal reference lines (a baseline's mean evaluation reward).
//! - [`small_multiples`]: one small chart per [`Panel`] in a grid, each on its own y scale: the
//!   training diagnostics (losses, KL, entropy, explained variance, fusion gate) of one run.
//!
//! Both have an integer x axis (episodes, updates), labelled `20`, never `20.0`.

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

/// One chart of [`small_multiples`]: a title and its lines, each a legend name and (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// The chart's title (the metric).
    pub title: String,
    /// Legend name and points of each line; a lone line gets no legend.
    pub lines: Vec<(String, Vec<(f64, f64)>)>,
}

/// Draws the series legend every picture of the crate uses (a framed, nearly opaque white box)
/// at `position` of `chart`.
pub fn draw_legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> std::result::Result<(), String>
where
    DB: DrawingBackend + 'a,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(position)
        .draw()
        .map_err(|e| e.to_string())
}

/// A tick label of an integer axis: `20`, not `20.0`. `integer_ticks` keeps the ticks on whole
/// numbers; any other value keeps its decimals rather than being rounded to a wrong label.
pub fn integer_label(x: &f64) -> String {
    if x.fract() == 0.0 && x.abs() < 1e15 {
        format!("{}", *x as i64)
    } else {
        x.to_string()
    }
}

/// The most tick labels an integer axis from 1 to `x_max` (at least 2) may have: one per whole
/// number up to 10. plotters steps its ticks by 1, 2 or 5 times a power of ten and takes the finest
/// step that gives at most this many, so no step below 1 (and no tick between two integers) fits.
fn integer_ticks(x_max: f64) -> usize {
    (x_max.floor() as usize).clamp(2, 10)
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
    let x_max = all.clone().map(|p| p.episode).max().unwrap_or(2).max(2) as f64;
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
        .x_labels(integer_ticks(x_max))
        .x_label_formatter(&integer_label)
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
    draw_legend(&mut chart, SeriesLabelPosition::LowerRight).map_err(svg_err)?;
    root.present().map_err(|e| svg_err(e.to_string()))
}

/// Draws `panels` as a grid of small charts, three a row, under `title`; each panel has its own
/// y range and an integer x axis labelled `x_desc`. Non-finite points are left out (a metric that
/// is undefined in some update, such as the explained variance of constant returns).
pub fn small_multiples(panels: &[Panel], path: &Path, title: &str, x_desc: &str) -> Result<()> {
    let svg_err = |e: String| ExpError::Svg { path: path.display().to_string(), message: e };
    std::fs::File::create(path).map_err(io_err(path))?;
    let cols = panels.len().clamp(1, 3);
    let rows = panels.len().div_ceil(cols).max(1);
    let root = SVGBackend::new(path, (330 * cols as u32, 40 + 260 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| svg_err(e.to_string()))?;
    let root = root.titled(title, ("sans-serif", 18)).map_err(|e| svg_err(e.to_string()))?;
    for (panel, area) in panels.iter().zip(root.split_evenly((rows, cols))) {
        let finite = |pts: &[(f64, f64)]| -> Vec<(f64, f64)> {
            pts.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect()
        };
        let lines: Vec<(String, Vec<(f64, f64)>)> =
            panel.lines.iter().map(|(name, pts)| (name.clone(), finite(pts))).collect();
        let all = lines.iter().flat_map(|(_, pts)| pts.iter());
        let x_max = all.clone().map(|p| p.0).fold(2.0, f64::max);
        let mut y_lo = all.clone().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let mut y_hi = all.map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        if !(y_lo.is_finite() && y_hi.is_finite()) {
            (y_lo, y_hi) = (0.0, 1.0);
        }
        let pad = ((y_hi - y_lo) * 0.05).max(1e-9 + y_hi.abs() * 1e-6);
        let mut chart = ChartBuilder::on(&area)
            .caption(&panel.title, ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(56)
            .build_cartesian_2d(1.0..x_max, (y_lo - pad)..(y_hi + pad))
            .map_err(|e| svg_err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_labels(integer_ticks(x_max))
            .x_label_formatter(&integer_label)
            .y_labels(5)
            .x_desc(x_desc)
            .draw()
            .map_err(|e| svg_err(e.to_string()))?;
        for (i, (name, pts)) in lines.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                .map_err(|e| svg_err(e.to_string()))?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
        }
        if lines.len() > 1 {
            draw_legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(svg_err)?;
        }
    }
    root.present().map_err(|e| svg_err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_axes_are_labelled_without_decimals() {
        assert_eq!(integer_label(&20.0), "20");
        assert_eq!(integer_label(&-3.0), "-3");
        assert_eq!(integer_label(&2.5), "2.5");
        // One tick per whole number at most, and never more than plotters' usual ten.
        assert_eq!(integer_ticks(2.0), 2);
        assert_eq!(integer_ticks(6.7), 6);
        assert_eq!(integer_ticks(250.0), 10);
    }
}
