//! No-fly zones: regions of the area a UAV may not fly into (not in the paper's scenarios; its
//! image's channel 1 has a value for them, Section IV-A).
//!
//! ```text
//! ScenarioConfig.no_fly_zones --validate--> each zone finite, inside the area, of positive size,
//!                                           off every station's centre; enough free area left
//!   Scenario::generate: a UAV start that falls inside a zone is drawn again, same stream
//!   Env::step, movement phase: border clip (eq. 17), then blocked_move: the straight segment of
//!                              the move stops just short of the first zone it would enter
//!   ObservationBuilder: image channel 1 starts from -1 on every cell whose centre is in a zone
//! ```
//!
//! A zone is an *open* set: its border belongs to the free area, so a UAV may fly along a wall.
//! Zones block flight, not radio: a user on the ground may stand inside one and is served from
//! outside as anywhere else (the channel of eqs. 1-4 has no obstacles). docs/ARCHITECTURE.md,
//! "No-fly zones", gives the rules and their reasons.

use serde::{Deserialize, Serialize};

use super::config::ConfigError;

/// The most zones a scenario may hold: enough for walls and scattered blocks, few enough that
/// each move's check over all of them stays cheap.
pub const MAX_ZONES: usize = 32;

/// How far short of a zone a blocked move stops, m. Stopping exactly at the point of entry would
/// leave the UAV inside the zone or outside it by the rounding of one multiplication; 1 µm is
/// about 10^7 times that rounding at 1 km and far below anything the physics resolves.
pub const STOP_SHORT_M: f64 = 1e-6;

/// The least fraction of the area that must stay outside every zone, measured on a grid of
/// [`FREE_GRID`]^2 points: UAV starts are drawn there, and a scenario that is mostly wall is
/// almost surely a typo.
pub const MIN_FREE_FRACTION: f64 = 0.25;

/// Points per side of the grid the free fraction is measured on (and the fallback start of
/// [`draw_outside`] is taken from).
pub const FREE_GRID: usize = 100;

/// Draws of a UAV start before [`draw_outside`] takes the first free grid point instead. With at
/// least a quarter of the area free, 200 draws all inside zones happen with probability below
/// 0.75^200 = 1e-25.
pub const MAX_START_DRAWS: usize = 200;

/// One no-fly zone, in metres. In JSON it is spelled as serde spells an enum:
/// `{"rect": {"min": [480, 0], "max": [520, 700]}}` or
/// `{"circle": {"centre": [250, 500], "radius": 60}}`. (Polygons would be one more variant with
/// its own `contains` and `entry`.)
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Zone {
    /// The open axis-aligned rectangle `min < (x, y) < max`.
    Rect {
        /// Lower-left corner (x, y), m.
        min: [f64; 2],
        /// Upper-right corner (x, y), m.
        max: [f64; 2],
    },
    /// The open disc of `radius` around `centre`.
    Circle {
        /// Centre (x, y), m.
        centre: [f64; 2],
        /// Radius, m.
        radius: f64,
    },
}

impl Zone {
    /// Whether `p` lies strictly inside the zone (its border is free space).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        match *self {
            Zone::Rect { min, max } => (0..2).all(|a| min[a] < p[a] && p[a] < max[a]),
            Zone::Circle { centre, radius } => {
                (p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2) < radius * radius
            }
        }
    }

    /// The first parameter t in [0, 1) at which the segment `from + t (to - from)` enters the
    /// zone's interior, or `None` if no point of it does (touching the border does not count).
    ///
    /// Rectangle: the segment is inside on the open interval where it is inside both open slabs
    /// (Liang-Barsky clipping). Disc: `|from + t d - c|^2 < r^2` is a quadratic in t, inside
    /// between its two roots.
    pub fn entry(&self, from: [f64; 2], to: [f64; 2]) -> Option<f64> {
        let d = [to[0] - from[0], to[1] - from[1]];
        let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
        match *self {
            Zone::Rect { min, max } => {
                for a in 0..2 {
                    if d[a] == 0.0 {
                        if !(min[a] < from[a] && from[a] < max[a]) {
                            return None;
                        }
                    } else {
                        let (t1, t2) = ((min[a] - from[a]) / d[a], (max[a] - from[a]) / d[a]);
                        lo = lo.max(t1.min(t2));
                        hi = hi.min(t1.max(t2));
                    }
                }
            }
            Zone::Circle { centre, radius } => {
                let f = [from[0] - centre[0], from[1] - centre[1]];
                let a = d[0] * d[0] + d[1] * d[1];
                if a == 0.0 {
                    return self.contains(from).then_some(0.0);
                }
                let b = f[0] * d[0] + f[1] * d[1];
                let c = f[0] * f[0] + f[1] * f[1] - radius * radius;
                let disc = b * b - a * c;
                if disc <= 0.0 {
                    return None;
                }
                let root = disc.sqrt();
                lo = lo.max((-b - root) / a);
                hi = hi.min((-b + root) / a);
            }
        }
        (lo < hi).then_some(lo)
    }

    /// The point of the zone's closure nearest to `p` (`p` itself when inside): the clamp of `p`
    /// into a rectangle, the point of a disc's rim towards `p`.
    pub fn nearest_point(&self, p: [f64; 2]) -> [f64; 2] {
        match *self {
            Zone::Rect { min, max } => [p[0].clamp(min[0], max[0]), p[1].clamp(min[1], max[1])],
            Zone::Circle { centre, radius } => {
                let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
                let dist = dx.hypot(dy);
                if dist <= radius {
                    p
                } else {
                    [centre[0] + dx * radius / dist, centre[1] + dy * radius / dist]
                }
            }
        }
    }

    /// The zone's graph-node features after the node type (see [`super::observation`]): its
    /// centre and half extents over the area side `side`, and whether it is a disc,
    /// `[cx/L, cy/L, half_w/L, half_h/L, is_disc]`.
    pub fn features(&self, side: f64) -> [f64; 5] {
        match *self {
            Zone::Rect { min, max } => [
                (min[0] + max[0]) / 2.0 / side,
                (min[1] + max[1]) / 2.0 / side,
                (max[0] - min[0]) / 2.0 / side,
                (max[1] - min[1]) / 2.0 / side,
                0.0,
            ],
            Zone::Circle { centre, radius } => [centre[0] / side, centre[1] / side, radius / side, radius / side, 1.0],
        }
    }

    /// The nearest point to `p` that is outside the zone by at least `margin` m, when `p` is
    /// inside it or closer than `margin` to its interior along the way out; `p` itself otherwise.
    /// For a rectangle: out through the nearest side; for a disc: out along the radius (from the
    /// centre itself, towards +x).
    pub fn push_out(&self, p: [f64; 2], margin: f64) -> [f64; 2] {
        match *self {
            Zone::Rect { min, max } => {
                let grown =
                    Zone::Rect { min: [min[0] - margin, min[1] - margin], max: [max[0] + margin, max[1] + margin] };
                if !grown.contains(p) {
                    return p;
                }
                // The four ways out and how far each is; the shortest wins (ties: the first).
                let exits = [
                    (p[0] - (min[0] - margin), [min[0] - margin, p[1]]),
                    ((max[0] + margin) - p[0], [max[0] + margin, p[1]]),
                    (p[1] - (min[1] - margin), [p[0], min[1] - margin]),
                    ((max[1] + margin) - p[1], [p[0], max[1] + margin]),
                ];
                exits.iter().fold(exits[0], |best, &e| if e.0 < best.0 { e } else { best }).1
            }
            Zone::Circle { centre, radius } => {
                let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
                let dist = dx.hypot(dy);
                let out = radius + margin;
                if dist >= out {
                    return p;
                }
                let (ux, uy) = if dist > 0.0 { (dx / dist, dy / dist) } else { (1.0, 0.0) };
                [centre[0] + ux * out, centre[1] + uy * out]
            }
        }
    }

    /// Checks the zone as entry `index` of `no_fly_zones` in an area of side `side` m.
    fn validate(&self, index: usize, side: f64) -> Result<(), ConfigError> {
        let field = format!("no_fly_zones[{index}]");
        let fail = |reason: String| Err(ConfigError::Invalid { field: field.clone(), reason });
        let inside = |v: f64| v.is_finite() && (0.0..=side).contains(&v);
        match *self {
            Zone::Rect { min, max } => {
                if !min.iter().chain(&max).all(|&v| inside(v)) {
                    return fail(format!(
                        "a rect's corners must lie in [0, area_side_m = {side}]^2 (got min {min:?}, max {max:?})"
                    ));
                }
                if !(min[0] < max[0] && min[1] < max[1]) {
                    return fail(format!("a rect needs min < max on both axes (got min {min:?}, max {max:?})"));
                }
            }
            Zone::Circle { centre, radius } => {
                if !(radius.is_finite() && radius > 0.0) {
                    return fail(format!("a circle's radius must be finite and > 0 (got {radius})"));
                }
                if !centre.iter().all(|&c| inside(c - radius) && inside(c + radius)) {
                    return fail(format!(
                        "a circle must lie in [0, area_side_m = {side}]^2 (got centre {centre:?}, radius {radius})"
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Whether `p` lies inside any of `zones`.
pub fn inside_any(zones: &[Zone], p: [f64; 2]) -> bool {
    zones.iter().any(|z| z.contains(p))
}

/// The indices of the zones that hold no cell centre of a `cells` x `cells` image of a square
/// area of side `side_m`. Image channel 1 marks exactly the cells whose centres lie in a zone, so
/// it cannot show these (a 40 m wall on 62.5 m cells, say); the physics still stops UAVs at them.
pub fn unseen_in_image(zones: &[Zone], side_m: f64, cells: usize) -> Vec<usize> {
    let cell_m = side_m / cells as f64;
    let centre = |i: usize| (i as f64 + 0.5) * cell_m;
    let seen = |z: &Zone| (0..cells * cells).any(|i| z.contains([centre(i % cells), centre(i / cells)]));
    zones.iter().enumerate().filter(|(_, z)| !seen(z)).map(|(i, _)| i).collect()
}

/// The straight move from `from` (outside every zone) to `to`: `(to, false)` when its segment
/// enters no zone, else the point [`STOP_SHORT_M`] short of the first entry (or `from` when the
/// entry is closer than that) and `true`. However fast the move, it never passes a corner or a
/// thin zone: the whole segment is checked, not its end.
pub fn blocked_move(zones: &[Zone], from: [f64; 2], to: [f64; 2]) -> ([f64; 2], bool) {
    let Some(t) = zones.iter().filter_map(|z| z.entry(from, to)).reduce(f64::min) else {
        return (to, false);
    };
    let d = [to[0] - from[0], to[1] - from[1]];
    let length = d[0].hypot(d[1]);
    let t = (t - STOP_SHORT_M / length).max(0.0);
    let stop = [from[0] + t * d[0], from[1] + t * d[1]];
    // The margin is 10^7 times the rounding, so this only guards the invariant.
    (if inside_any(zones, stop) { from } else { stop }, true)
}

/// How far outside a zone the hand-written policies put a target that fell inside it, m.
pub const TARGET_MARGIN_M: f64 = 1.0;

/// `p` moved out of every zone it is in, by [`Zone::push_out`] with [`TARGET_MARGIN_M`], zone
/// after zone and again while one pass moved it into another (at most [`MAX_ZONES`] passes;
/// overlapping zones may need several). A point outside every zone is returned as it is.
pub fn push_outside(zones: &[Zone], p: [f64; 2]) -> [f64; 2] {
    let mut q = p;
    for _ in 0..MAX_ZONES {
        if !inside_any(zones, q) {
            break;
        }
        for z in zones {
            if z.contains(q) {
                q = z.push_out(q, TARGET_MARGIN_M);
            }
        }
    }
    q
}

/// A point drawn by `draw` that lies outside every zone: up to [`MAX_START_DRAWS`] draws, then
/// the first free point of the [`FREE_GRID`] grid over an area of side `side` (validation
/// guarantees free ones). Without zones the first draw is taken, so a zone-free scenario draws
/// exactly what it drew before zones existed.
pub fn draw_outside(zones: &[Zone], side: f64, mut draw: impl FnMut() -> [f64; 2]) -> [f64; 2] {
    for _ in 0..MAX_START_DRAWS {
        let p = draw();
        if !inside_any(zones, p) {
            return p;
        }
    }
    grid_points(side).find(|&p| !inside_any(zones, p)).unwrap_or([0.0, 0.0])
}

/// The [`FREE_GRID`]^2 cell centres of an area of side `side`, row by row.
fn grid_points(side: f64) -> impl Iterator<Item = [f64; 2]> {
    let step = side / FREE_GRID as f64;
    (0..FREE_GRID * FREE_GRID)
        .map(move |i| [((i % FREE_GRID) as f64 + 0.5) * step, ((i / FREE_GRID) as f64 + 0.5) * step])
}

/// The fraction of the [`FREE_GRID`] grid's points outside every zone.
pub fn free_fraction(zones: &[Zone], side: f64) -> f64 {
    grid_points(side).filter(|&p| !inside_any(zones, p)).count() as f64 / (FREE_GRID * FREE_GRID) as f64
}

/// Validates `zones` for an area of side `side` with charging `stations`: at most
/// [`MAX_ZONES`], each finite, inside the area and of positive size, none covering a station's
/// centre, and at least [`MIN_FREE_FRACTION`] of the area left free.
pub fn validate(zones: &[Zone], side: f64, stations: &[[f64; 2]]) -> Result<(), ConfigError> {
    let invalid = |field: String, reason: String| Err(ConfigError::Invalid { field, reason });
    if zones.len() > MAX_ZONES {
        return invalid("no_fly_zones".into(), format!("must hold at most {MAX_ZONES} zones (got {})", zones.len()));
    }
    for (i, z) in zones.iter().enumerate() {
        z.validate(i, side)?;
        if let Some(s) = stations.iter().position(|&s| z.contains(s)) {
            return invalid(
                format!("no_fly_zones[{i}]"),
                format!("covers the centre of stations[{s}] = {:?}; a station must be reachable", stations[s]),
            );
        }
    }
    let free = free_fraction(zones, side);
    if free < MIN_FREE_FRACTION {
        return invalid(
            "no_fly_zones".into(),
            format!(
                "the zones leave {:.0}% of the area free; at least {:.0}% must be, for the UAVs to start and fly",
                100.0 * free,
                100.0 * MIN_FREE_FRACTION
            ),
        );
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Whether the segment `a`-`b` meets the zone's open interior, by a test independent of
    /// [`Zone::entry`]: for a disc, the distance from the centre to the segment's closest point;
    /// for a rectangle, the separating-axis theorem on the x axis, the y axis and the segment's
    /// normal (two convex sets are disjoint iff their projections on one of these are).
    pub(crate) fn segment_meets(z: &Zone, a: [f64; 2], b: [f64; 2]) -> bool {
        match *z {
            Zone::Circle { centre, radius } => {
                let d = [b[0] - a[0], b[1] - a[1]];
                let f = [a[0] - centre[0], a[1] - centre[1]];
                let dd = d[0] * d[0] + d[1] * d[1];
                let t = if dd == 0.0 { 0.0 } else { (-(f[0] * d[0] + f[1] * d[1]) / dd).clamp(0.0, 1.0) };
                (f[0] + t * d[0]).powi(2) + (f[1] + t * d[1]).powi(2) < radius * radius
            }
            Zone::Rect { min, max } => {
                for axis in 0..2 {
                    let (lo, hi) = (a[axis].min(b[axis]), a[axis].max(b[axis]));
                    if hi <= min[axis] || lo >= max[axis] {
                        return false;
                    }
                }
                let n = [a[1] - b[1], b[0] - a[0]];
                let v = n[0] * a[0] + n[1] * a[1];
                let corners = [[min[0], min[1]], [max[0], min[1]], [min[0], max[1]], [max[0], max[1]]];
                let proj: Vec<f64> = corners.iter().map(|c| n[0] * c[0] + n[1] * c[1]).collect();
                let (pmin, pmax) =
                    proj.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &p| (l.min(p), h.max(p)));
                // A zero-length segment has n = 0: then the two axis tests decided.
                n == [0.0, 0.0] || (pmin < v && v < pmax)
            }
        }
    }

    fn zone() -> impl Strategy<Value = Zone> {
        prop_oneof![
            (0.0..900.0f64, 0.0..900.0f64, 0.5..300.0f64, 0.5..300.0f64)
                .prop_map(|(x, y, w, h)| Zone::Rect { min: [x, y], max: [(x + w).min(1000.0), (y + h).min(1000.0)] }),
            (100.0..900.0f64, 100.0..900.0f64, 0.5..100.0f64)
                .prop_map(|(x, y, r)| Zone::Circle { centre: [x, y], radius: r }),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn a_blocked_move_ends_outside_and_its_segment_meets_no_zone(
            zones in proptest::collection::vec(zone(), 1..6),
            from in (0.0..1000.0f64, 0.0..1000.0f64),
            to in (0.0..1000.0f64, 0.0..1000.0f64),
        ) {
            let from = [from.0, from.1];
            prop_assume!(!inside_any(&zones, from));
            let to = [to.0, to.1];
            let (end, blocked) = blocked_move(&zones, from, to);
            prop_assert!(!inside_any(&zones, end));
            for z in &zones {
                prop_assert!(!segment_meets(z, from, end), "{z:?}: {from:?} -> {end:?}");
            }
            // Blocked exactly when the full segment met a zone; an unblocked move arrives.
            let meets = zones.iter().any(|z| segment_meets(z, from, to));
            prop_assert_eq!(blocked, meets);
            if !blocked {
                prop_assert_eq!(end, to);
            }
        }

        #[test]
        fn a_shorter_move_in_the_same_direction_never_ends_further_along(
            zones in proptest::collection::vec(zone(), 1..6),
            from in (0.0..1000.0f64, 0.0..1000.0f64),
            dir in 0.0..std::f64::consts::TAU,
            long in 0.0..500.0f64,
            fraction in 0.0..=1.0f64,
        ) {
            let from = [from.0, from.1];
            prop_assume!(!inside_any(&zones, from));
            let at = |len: f64| [from[0] + len * dir.cos(), from[1] + len * dir.sin()];
            let dist = |p: [f64; 2]| (p[0] - from[0]).hypot(p[1] - from[1]);
            let (far, _) = blocked_move(&zones, from, at(long));
            let (near, _) = blocked_move(&zones, from, at(long * fraction));
            prop_assert!(dist(near) <= dist(far) + 1e-9, "{} > {}", dist(near), dist(far));
        }

        #[test]
        fn push_out_leaves_the_zone_by_the_margin(z in zone(), p in (0.0..1000.0f64, 0.0..1000.0f64)) {
            let p = [p.0, p.1];
            let q = z.push_out(p, 1.0);
            prop_assert!(!z.contains(q));
            if !z.contains(p) && q != p {
                // Only points within the margin move, and by at most the margin's diagonal.
                prop_assert!((q[0] - p[0]).hypot(q[1] - p[1]) <= 2f64.sqrt() + 1e-9);
            }
        }
    }

    #[test]
    fn a_fast_move_does_not_jump_a_thin_wall_or_a_corner() {
        let wall = [Zone::Rect { min: [499.0, 0.0], max: [501.0, 1000.0] }];
        let (end, blocked) = blocked_move(&wall, [400.0, 500.0], [600.0, 500.0]);
        assert!(blocked);
        assert!((end[0] - (499.0 - STOP_SHORT_M)).abs() < 1e-9 && end[1] == 500.0, "{end:?}");
        // Clipping a corner of a block: both ends outside, the segment through it.
        let block = [Zone::Rect { min: [100.0, 100.0], max: [200.0, 200.0] }];
        let (end, blocked) = blocked_move(&block, [90.0, 150.0], [150.0, 90.0]);
        assert!(blocked && end[0] < 100.0 && end[1] > 100.0, "{end:?}");
        // Along the wall's face: free.
        assert_eq!(blocked_move(&wall, [499.0, 10.0], [499.0, 900.0]), ([499.0, 900.0], false));
    }

    #[test]
    fn without_zones_a_start_is_the_first_draw() {
        let mut n = 0;
        let p = draw_outside(&[], 1000.0, || {
            n += 1;
            [n as f64, 0.0]
        });
        assert_eq!((p, n), ([1.0, 0.0], 1));
        let zones = [Zone::Circle { centre: [500.0, 500.0], radius: 100.0 }];
        let mut draws = vec![[500.0, 500.0], [510.0, 490.0], [10.0, 10.0]].into_iter();
        assert_eq!(draw_outside(&zones, 1000.0, || draws.next().unwrap_or([0.0, 0.0])), [10.0, 10.0]);
        assert_eq!(draw_outside(&zones, 1000.0, || [500.0, 500.0]), [5.0, 5.0]);
    }

    #[test]
    fn validation_names_the_zone_and_the_rule() {
        let stations = [[250.0, 250.0]];
        let err = |zones: &[Zone]| validate(zones, 1000.0, &stations).unwrap_err().to_string();
        assert!(err(&[Zone::Rect { min: [10.0, 10.0], max: [5.0, 20.0] }]).contains("no_fly_zones[0]"));
        assert!(err(&[
            Zone::Circle { centre: [900.0, 900.0], radius: 10.0 },
            Zone::Circle { centre: [990.0, 500.0], radius: 20.0 }
        ])
        .contains("no_fly_zones[1]"));
        assert!(err(&[Zone::Rect { min: [f64::NAN, 0.0], max: [5.0, 5.0] }]).contains("corners"));
        assert!(err(&[Zone::Circle { centre: [500.0, 500.0], radius: 0.0 }]).contains("radius"));
        assert!(err(&[Zone::Rect { min: [200.0, 200.0], max: [300.0, 300.0] }]).contains("stations[0]"));
        let walls = [
            Zone::Rect { min: [300.0, 0.0], max: [1000.0, 1000.0] },
            Zone::Rect { min: [0.0, 300.0], max: [300.0, 1000.0] },
        ];
        assert!(err(&walls).contains("leave 9% of the area free"), "{}", err(&walls));
        let many = vec![Zone::Circle { centre: [700.0, 700.0], radius: 1.0 }; MAX_ZONES + 1];
        assert!(err(&many).contains("at most"));
        assert!(validate(&[Zone::Rect { min: [480.0, 0.0], max: [520.0, 700.0] }], 1000.0, &stations).is_ok());
    }
}
