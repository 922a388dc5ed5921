//! Draws a recorded episode with plotters' SVG backend: users coloured by accumulated throughput,
//! UAV paths, stations with their charging range, and each UAV's final coverage footprint. The
//! legend sits in a column right of the map, so that it covers no user.

use std::path::Path;

use plotters::prelude::*;

use crate::env::trace::Trace;
use crate::env::Zone;

use super::CliError;

/// Distinct colours for the UAV paths.
const UAV_COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// Throughput fraction `t` in [0, 1] to a colour from light grey (nothing) to dark red (most).
fn heat(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(mix(200.0, 165.0), mix(200.0, 0.0), mix(200.0, 38.0))
}

/// A circle of radius `r` around `c` as a closed polyline in data coordinates.
fn circle(c: [f64; 2], r: f64) -> Vec<(f64, f64)> {
    (0..=96)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / 96.0;
            (c[0] + r * a.cos(), c[1] + r * a.sin())
        })
        .collect()
}

/// Width of the legend column right of the map, px.
const LEGEND_WIDTH: u32 = 300;

/// The legend, one entry a line from the top of `area`: stations, users from grey to red, each
/// UAV's colour, and what the circles at the path ends are.
fn draw_side_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    num_uavs: usize,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let font = ("sans-serif", 14).into_font();
    let text = |s: &str, y: i32| Text::new(s.to_owned(), (34, y - 7), font.clone());
    let mut y = 60;
    area.draw(&TriangleMarker::new((16, y), 6, BLACK.filled()))?;
    area.draw(&text("station, circle: R_cg", y))?;
    y += 24;
    for (i, frac) in [0.0, 0.5, 1.0].into_iter().enumerate() {
        area.draw(&Circle::new((8 + 8 * i as i32, y), 4, heat(frac).filled()))?;
    }
    area.draw(&text("users: grey nothing,", y))?;
    y += 18;
    area.draw(&text("dark red most throughput", y))?;
    for k in 0..num_uavs {
        y += 24;
        let colour = UAV_COLOURS[k % UAV_COLOURS.len()];
        area.draw(&PathElement::new(vec![(4, y), (28, y)], colour.stroke_width(2)))?;
        area.draw(&text(&format!("UAV {k} path"), y))?;
    }
    y += 24;
    area.draw(&Circle::new((16, y), 6, BLACK.filled()))?;
    area.draw(&text("end of path, circle:", y))?;
    y += 18;
    area.draw(&text("coverage footprint", y))?;
    Ok(())
}

fn svg_error(path: &Path) -> impl Fn(String) -> CliError + '_ {
    move |message| CliError::Svg { path: path.display().to_string(), message }
}

/// Draws `trace` into the SVG file `path`.
pub fn draw_trace(trace: &Trace, path: &Path) -> Result<(), CliError> {
    let err = svg_error(path);
    // plotters only reports a failed write when the backend is dropped, so check writability first.
    std::fs::File::create(path).map_err(|source| CliError::Io { path: path.display().to_string(), source })?;
    let h = &trace.header;
    let l = h.config.area_side_m;
    let root = SVGBackend::new(path, (820 + LEGEND_WIDTH, 860)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let (map, side) = root.split_horizontally(820);
    let last = trace.slots.last();
    let caption = match last {
        Some(s) => format!(
            "{} seed {}: {} slots, fairness {:.3}, efficiency {:.3} (norm), composite {:.3}",
            h.policy,
            h.seed,
            trace.slots.len(),
            s.kpis.fairness,
            s.kpis.efficiency_norm,
            s.kpis.composite
        ),
        None => format!("{} seed {}: no slots", h.policy, h.seed),
    };
    let mut chart = ChartBuilder::on(&map)
        .caption(caption, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..l, 0.0..l)
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .disable_mesh()
        .draw()
        .map_err(|e| err(e.to_string()))?;

    // No-fly zones first, so everything else is drawn over them.
    let zone_colour = RGBColor(90, 90, 90).mix(0.45).filled();
    for z in &h.config.no_fly_zones {
        let drawn = match *z {
            Zone::Rect { min, max } => {
                chart.draw_series(std::iter::once(Rectangle::new([(min[0], min[1]), (max[0], max[1])], zone_colour)))
            }
            Zone::Circle { centre, radius } => {
                chart.draw_series(std::iter::once(Polygon::new(circle(centre, radius), zone_colour)))
            }
        };
        drawn.map_err(|e| err(e.to_string()))?;
    }
    for s in &h.stations {
        chart
            .draw_series(LineSeries::new(circle(*s, h.config.charging_radius_m), BLACK.mix(0.5)))
            .map_err(|e| err(e.to_string()))?;
    }
    chart
        .draw_series(h.stations.iter().map(|s| TriangleMarker::new((s[0], s[1]), 9, BLACK.filled())))
        .map_err(|e| err(e.to_string()))?;

    let zeros = vec![0.0; h.users.len()];
    let theta = last.map_or(&zeros, |s| &s.throughput_bits);
    let max_theta = theta.iter().copied().fold(0.0, f64::max);
    chart
        .draw_series(h.users.iter().zip(theta).map(|(p, &t)| {
            let frac = if max_theta > 0.0 { t / max_theta } else { 0.0 };
            Circle::new((p[0], p[1]), 4, heat(frac).filled())
        }))
        .map_err(|e| err(e.to_string()))?;

    let footprint = h.config.footprint_sq_m2().sqrt();
    for k in 0..h.config.num_uavs {
        let colour = UAV_COLOURS[k % UAV_COLOURS.len()];
        let path_points: Vec<(f64, f64)> = std::iter::once(h.uav_start[k])
            .chain(trace.slots.iter().map(|s| s.uav_positions[k]))
            .map(|q| (q[0], q[1]))
            .collect();
        chart
            .draw_series(LineSeries::new(path_points, colour.mix(0.7).stroke_width(1)))
            .map_err(|e| err(e.to_string()))?;
        let end = last.map_or(h.uav_start[k], |s| s.uav_positions[k]);
        chart.draw_series(LineSeries::new(circle(end, footprint), colour.mix(0.4))).map_err(|e| err(e.to_string()))?;
        chart
            .draw_series(std::iter::once(Circle::new((end[0], end[1]), 6, colour.filled())))
            .map_err(|e| err(e.to_string()))?;
    }
    draw_side_legend(&side, h.config.num_uavs).map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))
}
