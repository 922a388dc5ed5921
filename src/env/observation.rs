//! The multi-modal observation of Section IV-A, as specified in docs/ARCHITECTURE.md "Observations": a
//! 2-channel image and a graph. Both are plain arrays so that `env` knows nothing of the networks.
//!
//! # Image layout
//! [`Image::data`] holds `2 * S * S` values (S = `image_cells`, 64 by default), channel-major then
//! row-major: the value of channel `c` at row `r`, column `col` is `data[c * S * S + r * S + col]`.
//! Row `r` covers y in [r L/S, (r+1) L/S) and column `col` covers x in [col L/S, (col+1) L/S); a
//! cell's value is taken at its centre.
//! - Channel 0, user map: sum over users of w_j exp(-|c - p_j|^2 / (2 sigma^2)), sigma 30 m, with
//!   priority w_j = 1 - Theta_j / max_i Theta_i (all 1 before anyone is served). Each Gaussian is cut
//!   off beyond 3 sigma along each axis (a square window); it is separable, so each user's per-axis
//!   weights are computed once per episode (users are static) and a step only multiplies them in.
//! - Channel 1, entity map: stations 0.5 and UAVs 1.0 (grounded ones included), each split bilinearly over the 4 nearest cell
//!   centres (clamped at the border, so the mass is preserved). A cell whose centre lies inside a
//!   no-fly zone ([`super::zones`]; none in the paper's scenarios) holds -1 ([`ZONE_MARK`]) plus
//!   whatever mass falls on it: a UAV flying along a wall, or a station beside one, adds its mass
//!   to the -1, so no mass is lost and the zone-free map is the image plus the mask. The station
//!   and zone layer is static and precomputed. The graph does not see zones (as in the paper).
//!
//! # Graph layout
//! Nodes: UAVs `0..K`, users `K..K+N`, stations `K+N..K+N+M`. Features, 8 per node:
//! `[is_uav, is_user, is_station, x/L, y/L, f1, f2, f3]` with UAV `f = [h / 100 m, E/E_max, C_k]`,
//! user `f = [Theta_j / Theta_ref, 0, 0]` (Theta_ref = max(mean Theta, 1 Mbit)), station `f = 0`.
//! With `uav_velocity_features` (not in the paper) every node has 2 more, `[vx, vy]`: a UAV's last
//! move as a fraction of the longest one, `(dx, dy) / (V_max dt_m)`, and zeros for users and
//! stations. [`node_features`] gives the count; rows are stored flat in [`Graph::node_features`].
//! Edges (`src[e] -> dst[e]`): first one self-loop per node, in node order; then, per UAV in order,
//! both directions (UAV -> user, user -> UAV) for each user within R_cov (3-D distance, the
//! association range of eq. 7), then both directions for each station within R_cg (horizontal, the
//! charging range). Edge features, eq. (22) scaled by L: `[(x_dst - x_src)/L, (y_dst - y_src)/L,
//! d/L]`, d the horizontal distance; zeros on self-loops.
//!
//! With `zone_graph` (not in the paper, whose graph is blind to zones) the no-fly zones follow as
//! nodes `K+N+M..K+N+M+Z`, features `[0, 0, 0, cx/L, cy/L, half_w/L, half_h/L, is_disc]` (a disc's
//! half extents are its radius; zeros for the velocity features), each with its self-loop, and
//! per UAV, after its station edges, both directions to each zone whose nearest point lies within
//! [`zone_edge_range_m`]; such an edge's features take the zone's nearest point to the UAV as the
//! zone's position, so they point at the wall, not at its centre.

use super::config::ScenarioConfig;
use super::zones::Zone;

/// The range of a UAV-zone edge of the `zone_graph`, m: two moves at full speed,
/// `2 V_max dt_m` (400 m by default), the zones a UAV could reach within two slots.
pub fn zone_edge_range_m(config: &ScenarioConfig) -> f64 {
    2.0 * config.max_speed_mps * config.movement_duration_s
}

/// Number of features per graph node in the paper's observation.
pub const NODE_FEATURES: usize = 8;
/// Number of features `uav_velocity_features` adds to every node.
pub const VELOCITY_FEATURES: usize = 2;

/// Number of features per graph node under `config`: [`NODE_FEATURES`], plus
/// [`VELOCITY_FEATURES`] with `uav_velocity_features`.
pub fn node_features(config: &ScenarioConfig) -> usize {
    NODE_FEATURES + if config.uav_velocity_features { VELOCITY_FEATURES } else { 0 }
}
/// Number of features per graph edge.
pub const EDGE_FEATURES: usize = 3;
/// Number of image channels.
pub const IMAGE_CHANNELS: usize = 2;
/// Channel 1's base value on a cell whose centre lies in a no-fly zone (the paper's -1).
pub const ZONE_MARK: f32 = -1.0;

/// The 2 x S x S image observation; see the module docs for the layout.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Side S in cells.
    pub cells: usize,
    /// `2 * S * S` values, channel-major, then row (y) major, then column (x).
    pub data: Vec<f32>,
}

impl Image {
    /// An all-zero image of side `cells`.
    pub fn zeros(cells: usize) -> Self {
        Self { cells, data: vec![0.0; IMAGE_CHANNELS * cells * cells] }
    }

    /// The value of `channel` at (`row`, `col`).
    pub fn at(&self, channel: usize, row: usize, col: usize) -> f32 {
        self.data[(channel * self.cells + row) * self.cells + col]
    }
}

/// The graph observation; see the module docs for node order, features and edge order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Graph {
    /// Number of UAV nodes K (nodes `0..K`).
    pub num_uavs: usize,
    /// Number of user nodes N (nodes `K..K+N`).
    pub num_users: usize,
    /// Number of station nodes M (nodes `K+N..K+N+M`).
    pub num_stations: usize,
    /// Number of zone nodes Z (nodes `K+N+M..K+N+M+Z`): the no-fly zones with `zone_graph`, else 0.
    pub num_zones: usize,
    /// Features per node ([`node_features`] of the scenario).
    pub node_dim: usize,
    /// The node feature rows, `node_dim` values per node, node after node.
    pub node_features: Vec<f32>,
    /// Source node of each directed edge.
    pub src: Vec<usize>,
    /// Destination node of each directed edge.
    pub dst: Vec<usize>,
    /// One 3-d feature vector per edge.
    pub edge_features: Vec<[f32; EDGE_FEATURES]>,
}

impl Graph {
    /// Total number of nodes K + N + M + Z.
    pub fn num_nodes(&self) -> usize {
        self.num_uavs + self.num_users + self.num_stations + self.num_zones
    }

    /// The feature row of node `i`.
    pub fn node(&self, i: usize) -> &[f32] {
        &self.node_features[i * self.node_dim..(i + 1) * self.node_dim]
    }

    /// Number of directed edges, self-loops included.
    pub fn num_edges(&self) -> usize {
        self.src.len()
    }
}

/// One observation I(t), G(t).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// The 2-channel image.
    pub image: Image,
    /// The graph.
    pub graph: Graph,
}

/// The dynamic state an observation is built from.
#[derive(Debug, Clone, Copy)]
pub struct ObsState<'a> {
    /// UAV positions (x, y), m.
    pub uavs: &'a [[f64; 2]],
    /// UAV battery energies, J.
    pub energies_j: &'a [f64],
    /// UAV charging flags C_k.
    pub charging: &'a [bool],
    /// Users' accumulated throughput Theta_j, bit.
    pub throughput_bits: &'a [f64],
    /// UAVs' last moves `(dx, dy) / (V_max dt_m)`, read only with `uav_velocity_features`.
    pub velocities: &'a [[f64; 2]],
}

/// Builds observations for one episode's static layout, with everything static precomputed.
#[derive(Debug, Clone)]
pub struct ObservationBuilder {
    cells: usize,
    cell_m: f64,
    side_m: f64,
    altitude_m: f64,
    capacity_j: f64,
    coverage_horizontal_sq: f64,
    charging_sq: f64,
    throughput_floor: f64,
    /// Features per node ([`node_features`]).
    node_dim: usize,
    velocity: bool,
    users: Vec<[f64; 2]>,
    stations: Vec<[f64; 2]>,
    /// The zones the graph sees: the no-fly zones with `zone_graph`, else none.
    graph_zones: Vec<Zone>,
    /// Squared range of a UAV-zone edge, m^2 ([`zone_edge_range_m`]).
    zone_range_sq: f64,
    /// Window width (cells) of the per-user Gaussian stamps.
    window: usize,
    /// Per user: first column, number of columns, first row, number of rows of its stamp.
    stamp_span: Vec<[usize; 4]>,
    /// Per user: `window` column weights, then `window` row weights.
    stamp_weights: Vec<f32>,
    /// Channel 1 with only the zones marked and the stations splatted.
    station_layer: Vec<f32>,
}

/// The bilinear weights of a point at coordinate `x` (m) over cell centres: (first cell, second
/// cell, weight of the first). Indices are clamped to the grid.
fn bilinear(x: f64, cell_m: f64, cells: usize) -> (usize, usize, f32) {
    let f = x / cell_m - 0.5;
    let i0 = f.floor();
    let t = f - i0;
    let clamp = |i: f64| i.clamp(0.0, (cells - 1) as f64) as usize;
    (clamp(i0), clamp(i0 + 1.0), (1.0 - t) as f32)
}

/// Adds `value` at position `p` to the `cells` x `cells` layer, split over the 4 nearest centres.
fn splat(layer: &mut [f32], cells: usize, cell_m: f64, p: [f64; 2], value: f32) {
    let (c0, c1, wc) = bilinear(p[0], cell_m, cells);
    let (r0, r1, wr) = bilinear(p[1], cell_m, cells);
    layer[r0 * cells + c0] += value * wr * wc;
    layer[r0 * cells + c1] += value * wr * (1.0 - wc);
    layer[r1 * cells + c0] += value * (1.0 - wr) * wc;
    layer[r1 * cells + c1] += value * (1.0 - wr) * (1.0 - wc);
}

impl ObservationBuilder {
    /// Precomputes the user stamps and the station layer for `users` under `config`.
    pub fn new(config: &ScenarioConfig, users: &[[f64; 2]]) -> Self {
        let cells = config.image_cells;
        let side_m = config.area_side_m;
        let cell_m = side_m / cells as f64;
        let sigma = config.image_user_sigma_m;
        let cutoff = 3.0 * sigma;
        // A 3-sigma window never spans more than the grid, however wide sigma is.
        let window = ((2.0 * cutoff / cell_m).ceil() as usize + 2).min(cells);
        let mut stamp_span = Vec::with_capacity(users.len());
        let mut stamp_weights = Vec::with_capacity(users.len() * 2 * window);
        for p in users {
            let mut span = [0usize; 4];
            for axis in 0..2 {
                let lo = ((p[axis] - cutoff) / cell_m - 0.5).ceil().max(0.0) as usize;
                let hi = (((p[axis] + cutoff) / cell_m - 0.5).floor() as isize).clamp(-1, cells as isize - 1);
                let count = (hi + 1 - lo as isize).clamp(0, window as isize) as usize;
                span[2 * axis] = lo;
                span[2 * axis + 1] = count;
                for i in 0..window {
                    let w = if i < count {
                        let centre = ((lo + i) as f64 + 0.5) * cell_m;
                        let d = centre - p[axis];
                        (-d * d / (2.0 * sigma * sigma)).exp() as f32
                    } else {
                        0.0
                    };
                    stamp_weights.push(w);
                }
            }
            stamp_span.push(span);
        }
        // Zone cells start at -1 and the masses add to it, so channel 1 plus the zone mask is
        // exactly the zone-free entity map (every mass kept, wherever it falls).
        let mut station_layer = vec![0.0; cells * cells];
        if !config.no_fly_zones.is_empty() {
            for (i, v) in station_layer.iter_mut().enumerate() {
                let centre = [((i % cells) as f64 + 0.5) * cell_m, ((i / cells) as f64 + 0.5) * cell_m];
                if super::zones::inside_any(&config.no_fly_zones, centre) {
                    *v = ZONE_MARK;
                }
            }
        }
        for s in &config.stations {
            splat(&mut station_layer, cells, cell_m, *s, 0.5);
        }
        Self {
            cells,
            cell_m,
            side_m,
            altitude_m: config.uav_altitude_m,
            capacity_j: config.battery_capacity_j,
            coverage_horizontal_sq: config.footprint_sq_m2(),
            charging_sq: config.charging_radius_m.powi(2),
            throughput_floor: config.throughput_ref_floor_bits,
            node_dim: node_features(config),
            velocity: config.uav_velocity_features,
            users: users.to_vec(),
            stations: config.stations.clone(),
            graph_zones: if config.zone_graph { config.no_fly_zones.clone() } else { Vec::new() },
            zone_range_sq: zone_edge_range_m(config).powi(2),
            window,
            stamp_span,
            stamp_weights,
            station_layer,
        }
    }

    /// Builds a fresh observation of `state`.
    pub fn build(&self, state: &ObsState<'_>) -> Observation {
        let mut image = Image::zeros(self.cells);
        self.render_image(state, &mut image);
        let mut graph = Graph::default();
        self.build_graph(state, &mut graph);
        Observation { image, graph }
    }

    /// Renders the image of `state` into `image`, reusing its buffer.
    pub fn render_image(&self, state: &ObsState<'_>, image: &mut Image) {
        let s2 = self.cells * self.cells;
        image.cells = self.cells;
        image.data.clear();
        image.data.resize(IMAGE_CHANNELS * s2, 0.0);
        let (users_map, entity_map) = image.data.split_at_mut(s2);

        let max_theta = state.throughput_bits.iter().copied().fold(0.0, f64::max);
        for (j, span) in self.stamp_span.iter().enumerate() {
            let priority = if max_theta > 0.0 { (1.0 - state.throughput_bits[j] / max_theta) as f32 } else { 1.0 };
            if priority <= 0.0 {
                continue;
            }
            let [col0, ncols, row0, nrows] = *span;
            let weights = &self.stamp_weights[j * 2 * self.window..(j + 1) * 2 * self.window];
            let (wx, wy) = weights.split_at(self.window);
            for (r, &wr) in wy[..nrows].iter().enumerate() {
                let a = priority * wr;
                let start = (row0 + r) * self.cells + col0;
                for (v, &wc) in users_map[start..start + ncols].iter_mut().zip(&wx[..ncols]) {
                    *v += a * wc;
                }
            }
        }

        entity_map.copy_from_slice(&self.station_layer);
        for q in state.uavs {
            splat(entity_map, self.cells, self.cell_m, *q, 1.0);
        }
    }

    /// Builds the graph of `state` into `graph`, reusing its buffers.
    pub fn build_graph(&self, state: &ObsState<'_>, graph: &mut Graph) {
        let (k, n, m, z) = (state.uavs.len(), self.users.len(), self.stations.len(), self.graph_zones.len());
        let l = self.side_m;
        graph.num_uavs = k;
        graph.num_users = n;
        graph.num_stations = m;
        graph.num_zones = z;
        graph.node_dim = self.node_dim;
        graph.node_features.clear();
        graph.src.clear();
        graph.dst.clear();
        graph.edge_features.clear();

        let velocity = self.velocity;
        let mut push = |row: [f32; NODE_FEATURES], v: [f64; 2]| {
            graph.node_features.extend_from_slice(&row);
            if velocity {
                graph.node_features.extend([v[0] as f32, v[1] as f32]);
            }
        };
        for (i, q) in state.uavs.iter().enumerate() {
            let v = if velocity { state.velocities[i] } else { [0.0; 2] };
            push(
                [
                    1.0,
                    0.0,
                    0.0,
                    (q[0] / l) as f32,
                    (q[1] / l) as f32,
                    (self.altitude_m / 100.0) as f32,
                    (state.energies_j[i] / self.capacity_j) as f32,
                    if state.charging[i] { 1.0 } else { 0.0 },
                ],
                v,
            );
        }
        let mean_theta = state.throughput_bits.iter().sum::<f64>() / n.max(1) as f64;
        let theta_ref = mean_theta.max(self.throughput_floor);
        for (p, &theta) in self.users.iter().zip(state.throughput_bits) {
            push([0.0, 1.0, 0.0, (p[0] / l) as f32, (p[1] / l) as f32, (theta / theta_ref) as f32, 0.0, 0.0], [0.0; 2]);
        }
        for s in &self.stations {
            push([0.0, 0.0, 1.0, (s[0] / l) as f32, (s[1] / l) as f32, 0.0, 0.0, 0.0], [0.0; 2]);
        }
        for zone in &self.graph_zones {
            let f = zone.features(l).map(|v| v as f32);
            push([0.0, 0.0, 0.0, f[0], f[1], f[2], f[3], f[4]], [0.0; 2]);
        }

        for i in 0..k + n + m + z {
            graph.src.push(i);
            graph.dst.push(i);
            graph.edge_features.push([0.0; EDGE_FEATURES]);
        }
        for (a, q) in state.uavs.iter().enumerate() {
            for (j, p) in self.users.iter().enumerate() {
                self.push_pair(graph, a, k + j, *q, *p, self.coverage_horizontal_sq);
            }
            for (c, s) in self.stations.iter().enumerate() {
                self.push_pair(graph, a, k + n + c, *q, *s, self.charging_sq);
            }
            for (i, zone) in self.graph_zones.iter().enumerate() {
                self.push_pair(graph, a, k + n + m + i, *q, zone.nearest_point(*q), self.zone_range_sq);
            }
        }
    }

    /// Adds both directed edges between nodes `a` (at `pa`) and `b` (at `pb`) when their squared
    /// horizontal distance is at most `max_sq`.
    fn push_pair(&self, graph: &mut Graph, a: usize, b: usize, pa: [f64; 2], pb: [f64; 2], max_sq: f64) {
        let (dx, dy) = (pb[0] - pa[0], pb[1] - pa[1]);
        let d_sq = dx * dx + dy * dy;
        if d_sq > max_sq {
            return;
        }
        let l = self.side_m;
        let d = (d_sq.sqrt() / l) as f32;
        let (fx, fy) = ((dx / l) as f32, (dy / l) as f32);
        graph.src.extend([a, b]);
        graph.dst.extend([b, a]);
        graph.edge_features.extend([[fx, fy, d], [-fx, -fy, d]]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn point() -> impl Strategy<Value = [f64; 2]> {
        (0.0f64..1000.0, 0.0f64..1000.0).prop_map(|(x, y)| [x, y])
    }

    /// The direct formula of channel 0 at one cell, without windows or precomputation.
    fn user_map_direct(users: &[[f64; 2]], theta: &[f64], row: usize, col: usize) -> f64 {
        let cell = 1000.0 / 64.0;
        let (cx, cy) = ((col as f64 + 0.5) * cell, (row as f64 + 0.5) * cell);
        let max = theta.iter().copied().fold(0.0, f64::max);
        users
            .iter()
            .zip(theta)
            .map(|(p, &t)| {
                let w = if max > 0.0 { 1.0 - t / max } else { 1.0 };
                let (dx, dy) = (cx - p[0], cy - p[1]);
                if dx.abs() <= 90.0 && dy.abs() <= 90.0 {
                    w * (-(dx * dx + dy * dy) / (2.0 * 30.0 * 30.0)).exp()
                } else {
                    0.0
                }
            })
            .sum()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn graph_edges_are_exactly_the_distance_rules(
            uavs in prop::collection::vec(point(), 1..6),
            users in prop::collection::vec(point(), 1..80),
        ) {
            let c = ScenarioConfig::default();
            let b = ObservationBuilder::new(&c, &users);
            let k = uavs.len();
            let energies = vec![c.battery_capacity_j; k];
            let charging = vec![false; k];
            let theta = vec![0.0; users.len()];
            let velocities = vec![[0.0; 2]; k];
            let state = ObsState { uavs: &uavs, energies_j: &energies, charging: &charging, throughput_bits: &theta, velocities: &velocities };
            let g = b.build(&state).graph;
            let nodes = k + users.len() + c.stations.len();
            prop_assert_eq!(g.num_nodes(), nodes);
            let pos = |i: usize| if i < k { uavs[i] } else if i < k + users.len() { users[i - k] } else { c.stations[i - k - users.len()] };
            let rule = |a: usize, b: usize| -> bool {
                let (lo, hi) = (a.min(b), a.max(b));
                if lo >= k || hi < k { return false; }
                let (p, q) = (pos(lo), pos(hi));
                let dh = (p[0] - q[0]).hypot(p[1] - q[1]);
                if hi < k + users.len() { (dh * dh + 100.0 * 100.0).sqrt() <= 350.0 } else { dh <= 80.0 }
            };
            let mut seen = std::collections::HashSet::new();
            for e in 0..g.num_edges() {
                let (s, d) = (g.src[e], g.dst[e]);
                prop_assert!(seen.insert((s, d)), "duplicate edge {} -> {}", s, d);
                if s == d {
                    prop_assert_eq!(g.edge_features[e], [0.0; 3]);
                } else {
                    prop_assert!(rule(s, d), "edge {} -> {} breaks its distance rule", s, d);
                    let (ps, pd) = (pos(s), pos(d));
                    prop_assert!((g.edge_features[e][0] as f64 - (pd[0] - ps[0]) / 1000.0).abs() < 1e-6);
                    prop_assert!((g.edge_features[e][1] as f64 - (pd[1] - ps[1]) / 1000.0).abs() < 1e-6);
                }
            }
            for a in 0..nodes {
                prop_assert!(seen.contains(&(a, a)), "node {} lacks its self-loop", a);
                for b in 0..nodes {
                    if a != b && rule(a, b) {
                        prop_assert!(seen.contains(&(a, b)), "missing edge {} -> {}", a, b);
                    }
                }
            }
        }

        #[test]
        fn image_matches_the_direct_formula(
            uavs in prop::collection::vec(point(), 1..5),
            users in prop::collection::vec(point(), 1..40),
            served in prop::collection::vec(0.0f64..1e8, 40),
            row in 0usize..64, col in 0usize..64,
        ) {
            let c = ScenarioConfig::default();
            let b = ObservationBuilder::new(&c, &users);
            let theta = &served[..users.len()];
            let energies = vec![1.0; uavs.len()];
            let charging = vec![false; uavs.len()];
            let velocities = vec![[0.0; 2]; uavs.len()];
            let state = ObsState { uavs: &uavs, energies_j: &energies, charging: &charging, throughput_bits: theta, velocities: &velocities };
            let img = b.build(&state).image;
            prop_assert_eq!(img.data.len(), 2 * 64 * 64);
            let want = user_map_direct(&users, theta, row, col);
            prop_assert!((img.at(0, row, col) as f64 - want).abs() < 1e-4 * (1.0 + want));
            // Entity map mass: 0.5 per station, 1 per UAV.
            let mass: f64 = img.data[64 * 64..].iter().map(|&v| v as f64).sum();
            prop_assert!((mass - (2.0 + uavs.len() as f64)).abs() < 1e-3);
        }
    }

    #[test]
    fn graph_features_follow_the_layout() {
        let c = ScenarioConfig::default();
        let users = [[400.0, 400.0], [10.0, 990.0]];
        let b = ObservationBuilder::new(&c, &users);
        let uavs = [[250.0, 250.0]];
        let velocities = [[0.5, -0.25]];
        let state = ObsState {
            uavs: &uavs,
            energies_j: &[250e3],
            charging: &[true],
            throughput_bits: &[4e6, 0.0],
            velocities: &velocities,
        };
        let g = b.build(&state).graph;
        assert_eq!((g.num_nodes(), g.node_dim, g.node_features.len()), (7, 8, 7 * 8));
        assert_eq!(g.node(0), [1.0, 0.0, 0.0, 0.25, 0.25, 1.0, 0.5, 1.0]);
        // Theta_ref = max(mean 2 Mbit, 1 Mbit) = 2 Mbit.
        assert_eq!(g.node(1), [0.0, 1.0, 0.0, 0.4, 0.4, 2.0, 0.0, 0.0]);
        assert_eq!(g.node(3), [0.0, 0.0, 1.0, 0.25, 0.25, 0.0, 0.0, 0.0]);
        // Self-loops (1 + 2 + 4), UAV-user 0 both ways, UAV-station 0 both ways.
        assert_eq!(g.num_edges(), 7 + 2 + 2);

        // With the velocity features every row gains [vx, vy]: the UAV's move, zeros elsewhere;
        // the paper's 8 come first and are unchanged.
        let cv = ScenarioConfig { uav_velocity_features: true, ..c.clone() };
        let gv = ObservationBuilder::new(&cv, &users).build(&state).graph;
        assert_eq!((gv.node_dim, node_features(&cv), node_features(&c)), (10, 10, 8));
        assert_eq!(gv.node(0), [1.0, 0.0, 0.0, 0.25, 0.25, 1.0, 0.5, 1.0, 0.5, -0.25]);
        for i in 1..gv.num_nodes() {
            assert_eq!(&gv.node(i)[..8], g.node(i));
            assert_eq!(&gv.node(i)[8..], [0.0, 0.0]);
        }
        assert_eq!((gv.src.clone(), gv.dst.clone(), gv.edge_features.clone()), (g.src, g.dst, g.edge_features));
    }
}
