//! The map as an RGB picture, for Gymnasium's `render_mode="rgb_array"` (and so for
//! `gymnasium.wrappers.RecordVideo`): the elements of the CLI's trace drawing (`mmdegat trace
//! --svg`) in its colours, drawn straight into pixels, without the legend and the paths.
//!
//! Drawn in order: white area; no-fly zones grey; each station's charging range as a green ring
//! and the station as a green square; users as dots from light grey (nothing received yet) to dark
//! red (the most); each UAV's coverage footprint as a ring and the UAV as a disc in its colour
//! (grey once grounded, with a black rim while charging). y points up, as in the SVG.

use mmdegat::env::Env;

/// The SVG's colours for the UAVs, in order.
const UAV_COLOURS: [[u8; 3]; 6] =
    [[31, 119, 180], [214, 39, 40], [44, 160, 44], [148, 103, 189], [255, 127, 14], [23, 190, 207]];
const STATION: [u8; 3] = [0, 128, 0];
const ZONE: [u8; 3] = [180, 180, 180];
const GROUNDED: [u8; 3] = [120, 120, 120];

/// Throughput fraction `t` in [0, 1] to the SVG's heat colour, light grey to dark red.
fn heat(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    [mix(200.0, 165.0), mix(200.0, 0.0), mix(200.0, 38.0)]
}

/// A square RGB canvas in metres.
struct Canvas {
    side: usize,
    /// Pixels per metre.
    scale: f64,
    pixels: Vec<u8>,
}

impl Canvas {
    fn new(side: usize, area_m: f64) -> Self {
        Self { side, scale: side as f64 / area_m, pixels: vec![255; side * side * 3] }
    }

    /// The centre of pixel (row, col) in metres.
    fn metres(&self, row: usize, col: usize) -> [f64; 2] {
        [(col as f64 + 0.5) / self.scale, (self.side as f64 - row as f64 - 0.5) / self.scale]
    }

    /// Paints every pixel whose centre `inside` accepts, within the box `lo..hi` (metres).
    fn fill(&mut self, lo: [f64; 2], hi: [f64; 2], colour: [u8; 3], inside: impl Fn([f64; 2]) -> bool) {
        let s = self.side as f64;
        let col = |x: f64| (x * self.scale).floor().clamp(0.0, s - 1.0) as usize;
        let row = |y: f64| (s - y * self.scale).floor().clamp(0.0, s - 1.0) as usize;
        for r in row(hi[1])..=row(lo[1]) {
            for c in col(lo[0])..=col(hi[0]) {
                if inside(self.metres(r, c)) {
                    let i = (r * self.side + c) * 3;
                    self.pixels[i..i + 3].copy_from_slice(&colour);
                }
            }
        }
    }

    /// A disc of `radius_px` pixels (at least one) around `centre`.
    fn disc(&mut self, centre: [f64; 2], radius_px: f64, colour: [u8; 3]) {
        let r = radius_px.max(0.75) / self.scale;
        let (lo, hi) = ([centre[0] - r, centre[1] - r], [centre[0] + r, centre[1] + r]);
        self.fill(lo, hi, colour, |p| (p[0] - centre[0]).hypot(p[1] - centre[1]) <= r);
    }

    /// A ring of radius `radius_m` around `centre`, about one pixel wide.
    fn ring(&mut self, centre: [f64; 2], radius_m: f64, colour: [u8; 3]) {
        let half = 0.6 / self.scale;
        let r = radius_m + half;
        let (lo, hi) = ([centre[0] - r, centre[1] - r], [centre[0] + r, centre[1] + r]);
        self.fill(lo, hi, colour, |p| ((p[0] - centre[0]).hypot(p[1] - centre[1]) - radius_m).abs() <= half);
    }
}

/// The current state of `env` drawn on a `side` x `side` canvas: `side * side * 3` bytes, row 0 at
/// the top (y = L).
pub fn draw(env: &Env, side: usize) -> Vec<u8> {
    let config = env.config();
    let area = config.area_side_m;
    let mut canvas = Canvas::new(side, area);
    for zone in &config.no_fly_zones {
        canvas.fill([0.0, 0.0], [area, area], ZONE, |p| zone.contains(p));
    }
    let marker_px = (side as f64 / 160.0).max(1.0);
    for &s in &env.scenario().stations {
        canvas.ring(s, config.charging_radius_m, STATION);
        let h = 2.0 * marker_px / canvas.scale;
        canvas.fill([s[0] - h, s[1] - h], [s[0] + h, s[1] + h], STATION, |_| true);
    }
    let most = env.throughput_bits().iter().copied().fold(0.0, f64::max);
    for (j, &u) in env.scenario().users.iter().enumerate() {
        let t = if most > 0.0 { env.throughput_bits()[j] / most } else { 0.0 };
        canvas.disc(u, marker_px, heat(t));
    }
    let footprint = config.footprint_sq_m2().sqrt();
    for (k, &q) in env.uav_positions().iter().enumerate() {
        let colour = if env.grounded()[k] { GROUNDED } else { UAV_COLOURS[k % UAV_COLOURS.len()] };
        canvas.ring(q, footprint, colour);
        if env.charging()[k] {
            canvas.disc(q, 3.0 * marker_px, [0, 0, 0]);
        }
        canvas.disc(q, 2.4 * marker_px, colour);
    }
    canvas.pixels
}
