//! The scenario configuration: every constant of the simulator, with its unit and its source.
//!
//! Defaults follow `docs/PARAMETERS.md` (Table I of the paper for what it fixes, the cited
//! references or our stated choices for the rest). A config is read from JSON; missing fields take their default, unknown
//! fields are an error, and [`ScenarioConfig::validate`] rejects physically meaningless values with a
//! [`ConfigError`] naming the offending field.
//!
//! Every float field has a documented range ([`FLOAT_FIELDS`]), and the quantities derived from
//! several fields (the hover power, a slot's most energy, the SNR and rate directly below a UAV,
//! the efficiency normaliser eps_max, an episode's most bits and energy) must come out finite and
//! positive, so that no finite config that passes validation can reach a NaN or infinite KPI or
//! reward (property-tested in `tests/hostile_input.rs`).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::channel::Channel;
use super::energy::Propulsion;
use super::kpi::max_efficiency;
use super::zones::Zone;

/// Why a configuration was rejected. Every variant that concerns one field names it.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A field holds a value outside its meaningful range.
    #[error("invalid config field `{field}`: {reason}")]
    Invalid {
        /// The field's JSON name (with an index for list entries, e.g. `stations[2]`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A quantity derived from several fields is not finite and positive: the fields are each in
    /// range, but their combination is not (e.g. a rate that rounds to 0 bit/s).
    #[error("the scenario's {quantity} is {value:e}, it must be finite and > 0; it follows from {inputs}")]
    Derived {
        /// The quantity, with its unit.
        quantity: &'static str,
        /// The fields it is computed from.
        inputs: &'static str,
        /// Its value.
        value: f64,
    },
    /// The JSON could not be parsed into a config; `field` is the path of the value to blame
    /// (`max_speed_mps`, `stations[2]`) when the parser could tell.
    #[error("malformed config{}: {message}", field.as_ref().map(|f| format!(" field `{f}`")).unwrap_or_default())]
    Parse {
        /// The path of the value that could not be read, when the error concerns one value.
        field: Option<String>,
        /// The parser's message, with the line and column.
        message: String,
    },
    /// An error in the config file `path`.
    #[error("{path}: {source}")]
    File {
        /// The file.
        path: String,
        /// What is wrong with it.
        source: Box<ConfigError>,
    },
    /// The config file could not be read.
    #[error("cannot read config {path}: {source}")]
    Io {
        /// The path that was given.
        path: String,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// Largest accepted image side, cells: bounds the observation's memory (2 x 1024^2 floats).
pub const MAX_IMAGE_CELLS: usize = 1024;

/// Most UAVs K (the paper uses 3 to 5): the action, the per-UAV heads and the UAV-UAV edges grow with it.
pub const MAX_UAVS: usize = 64;

/// Most ground users N (the paper uses 100 and 150): each is a graph node, and every UAV-user pair
/// is evaluated every slot.
pub const MAX_USERS: usize = 10_000;

/// Most charging stations M (the paper's layout has 4): each is a graph node, and the pairwise
/// spacing check is quadratic in M.
pub const MAX_STATIONS: usize = 256;

/// Most user hotspots (docs/PARAMETERS.md: 4).
pub const MAX_HOTSPOTS: usize = 1000;

/// Most subchannels per UAV N_s (docs/PARAMETERS.md: 10): the association allocates per subchannel.
pub const MAX_SUBCHANNELS: usize = 1024;

/// Most slots T_max of an episode (the paper uses 500): a trace and a whole-episode rollout hold
/// one record per slot.
pub const MAX_EPISODE_SLOTS: usize = 100_000;

/// One float field of [`ScenarioConfig`] and its accepted range, inclusive at both ends.
#[derive(Debug, Clone, Copy)]
pub struct FloatField {
    /// The field's JSON name.
    pub name: &'static str,
    /// The smallest accepted value.
    pub min: f64,
    /// The largest accepted value.
    pub max: f64,
    get: fn(&ScenarioConfig) -> f64,
}

impl FloatField {
    /// The field's value in `config`.
    pub fn value(&self, config: &ScenarioConfig) -> f64 {
        (self.get)(config)
    }
}

/// Every float field of [`ScenarioConfig`] with its accepted range (NaN and infinity are never
/// accepted). The ranges hold every physically meaningful value with a wide margin (the defaults
/// are Table I and docs/PARAMETERS.md) and keep every product and power the simulator forms far from
/// overflow and underflow; zero is allowed only where it means "none" (drag, charging, a weight).
/// Relations between fields are checked besides (R_cov > h, dt = dt_m + dt_s, the hotspot margin
/// at most L / 2, the stations' placement) and so are the derived quantities
/// ([`ConfigError::Derived`]).
pub const FLOAT_FIELDS: [FloatField; 38] = [
    FloatField { name: "area_side_m", min: 10.0, max: 1e5, get: |c| c.area_side_m },
    FloatField { name: "uav_altitude_m", min: 1.0, max: 1e4, get: |c| c.uav_altitude_m },
    FloatField { name: "coverage_radius_m", min: 1.0, max: 1e5, get: |c| c.coverage_radius_m },
    FloatField { name: "max_speed_mps", min: 0.1, max: 100.0, get: |c| c.max_speed_mps },
    FloatField { name: "charging_radius_m", min: 0.1, max: 1e5, get: |c| c.charging_radius_m },
    FloatField { name: "min_energy_fraction", min: 0.0, max: 1.0, get: |c| c.min_energy_fraction },
    FloatField { name: "slot_duration_s", min: 1e-3, max: 3600.0, get: |c| c.slot_duration_s },
    FloatField { name: "movement_duration_s", min: 1e-3, max: 3600.0, get: |c| c.movement_duration_s },
    FloatField { name: "service_duration_s", min: 1e-3, max: 3600.0, get: |c| c.service_duration_s },
    FloatField { name: "weight_fairness", min: 0.0, max: 1000.0, get: |c| c.weight_fairness },
    FloatField { name: "weight_efficiency", min: 0.0, max: 1000.0, get: |c| c.weight_efficiency },
    FloatField { name: "penalty_weight", min: -1000.0, max: 0.0, get: |c| c.penalty_weight },
    FloatField { name: "blade_profile_power_w", min: 1e-3, max: 1e6, get: |c| c.blade_profile_power_w },
    FloatField { name: "induced_power_w", min: 1e-3, max: 1e6, get: |c| c.induced_power_w },
    FloatField { name: "rotor_tip_speed_mps", min: 1.0, max: 1000.0, get: |c| c.rotor_tip_speed_mps },
    FloatField { name: "hover_induced_velocity_mps", min: 1e-3, max: 100.0, get: |c| c.hover_induced_velocity_mps },
    FloatField { name: "fuselage_drag_ratio", min: 0.0, max: 10.0, get: |c| c.fuselage_drag_ratio },
    FloatField { name: "air_density_kg_m3", min: 0.0, max: 10.0, get: |c| c.air_density_kg_m3 },
    FloatField { name: "rotor_solidity", min: 0.0, max: 1.0, get: |c| c.rotor_solidity },
    FloatField { name: "rotor_disc_area_m2", min: 0.0, max: 1000.0, get: |c| c.rotor_disc_area_m2 },
    FloatField { name: "los_a", min: 1e-3, max: 100.0, get: |c| c.los_a },
    FloatField { name: "los_b", min: 1e-3, max: 10.0, get: |c| c.los_b },
    FloatField { name: "path_loss_exponent_los", min: 1.0, max: 8.0, get: |c| c.path_loss_exponent_los },
    FloatField { name: "path_loss_exponent_nlos", min: 1.0, max: 8.0, get: |c| c.path_loss_exponent_nlos },
    FloatField { name: "carrier_frequency_hz", min: 1e6, max: 3e11, get: |c| c.carrier_frequency_hz },
    FloatField { name: "transmit_power_w", min: 1e-6, max: 1e4, get: |c| c.transmit_power_w },
    FloatField { name: "tx_antenna_gain", min: 1e-3, max: 1e3, get: |c| c.tx_antenna_gain },
    FloatField { name: "rx_antenna_gain", min: 1e-3, max: 1e3, get: |c| c.rx_antenna_gain },
    FloatField { name: "noise_psd_dbm_per_hz", min: -250.0, max: -100.0, get: |c| c.noise_psd_dbm_per_hz },
    FloatField { name: "subchannel_bandwidth_hz", min: 1.0, max: 1e10, get: |c| c.subchannel_bandwidth_hz },
    FloatField { name: "snr_gap_db", min: -50.0, max: 0.0, get: |c| c.snr_gap_db },
    FloatField { name: "battery_capacity_j", min: 1.0, max: 1e12, get: |c| c.battery_capacity_j },
    FloatField { name: "charging_power_at_altitude_w", min: 0.0, max: 1e9, get: |c| c.charging_power_at_altitude_w },
    FloatField { name: "image_user_sigma_m", min: 1e-3, max: 1e6, get: |c| c.image_user_sigma_m },
    FloatField { name: "throughput_ref_floor_bits", min: 1e-3, max: 1e18, get: |c| c.throughput_ref_floor_bits },
    FloatField { name: "hotspot_sigma_m", min: 1e-3, max: 1e6, get: |c| c.hotspot_sigma_m },
    FloatField { name: "hotspot_fraction", min: 0.0, max: 1.0, get: |c| c.hotspot_fraction },
    FloatField { name: "hotspot_margin_m", min: 0.0, max: 1e5, get: |c| c.hotspot_margin_m },
];

/// The reward's fairness term r_F(t), the paper's "instantaneous (per-timeslot) version" of
/// Jain's index (Section III-E), which it does not define further.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FairnessReward {
    /// `r_F(t) = T_max (J_t - J_{t-1})` with `J_0 = 0`: the slot's change of the index, scaled by
    /// the episode length. Its episode sum is `T_max J_T`, so the return tracks the reported
    /// fairness at the end of the episode (the KPI of Tables III-IV), on the same per-slot scale as
    /// r_E. The default: with it the critic fits and the learned agents beat random (docs/EXPERIMENTS.md).
    #[default]
    Increment,
    /// `r_F(t) = J_t`, the running index after slot t: the literal reading. Its sum rewards being
    /// fair early and often rather than at the end, and it is kept for the ablation.
    Running,
}

/// Which slot "without UAV k" each UAV's difference reward subtracts (`env::kpi::uav_reward_parts`;
/// not in the paper, used by the per-UAV critic).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DifferenceReward {
    /// The other UAVs keep the links they had: the users k served go unserved. Two UAVs over the
    /// same users each earn credit for the half they serve, although either alone would serve
    /// them all. The default.
    #[default]
    KeepLinks,
    /// The association is solved again without k: the users k served go to the other UAVs in
    /// range that have a free subchannel, as the slot would have gone without k. A UAV that only
    /// duplicates another's service earns no throughput credit and pays for its energy.
    Reassociate,
}

/// Serde's test for leaving the default difference reward out of the JSON.
fn is_keep_links(d: &DifferenceReward) -> bool {
    *d == DifferenceReward::KeepLinks
}

/// Serde's test for leaving a false flag out of the JSON.
fn is_false(flag: &bool) -> bool {
    !*flag
}

/// All constants of one scenario. Field names carry their unit; each doc comment names its source.
/// [`FLOAT_FIELDS`] gives the accepted range of each float field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScenarioConfig {
    /// Side L of the square area, m. Paper, Table I: 1000 m.
    pub area_side_m: f64,
    /// Number of UAVs K. Paper, Section V-B: 4 (3, 4, 5 in Table III).
    pub num_uavs: usize,
    /// Number of ground users N. Paper, Section V-B: 100 (100, 150 in Table IV).
    pub num_users: usize,
    /// Charging station positions (x, y), m; M = its length. docs/PARAMETERS.md: the four quarter points.
    pub stations: Vec<[f64; 2]>,
    /// No-fly zones (rectangles and discs, m) that UAVs may not fly into; see [`super::zones`].
    /// Not in the paper's scenarios (its image has a value for them). Empty by default and then
    /// left out of the JSON, so every config written before zones existed keeps its bytes.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub no_fly_zones: Vec<Zone>,
    /// Whether the graph also gets one node per no-fly zone, with edges to the UAVs near it (see
    /// [`super::observation`]). The paper's graph is blind to zones (false, the default, left out
    /// of the JSON); the flag lets an experiment tell the information from the architecture.
    #[serde(skip_serializing_if = "is_false")]
    pub zone_graph: bool,
    /// UAV flight altitude h (all UAVs), m. docs/PARAMETERS.md: 100 m.
    pub uav_altitude_m: f64,
    /// Coverage range R_cov, 3-D UAV-user distance of eq. (7), m. Paper, Table I: 350 m.
    pub coverage_radius_m: f64,
    /// Maximum speed V_max of eq. (16), m/s. Paper, Table I: 20 m/s.
    pub max_speed_mps: f64,
    /// Charging range R_cg, horizontal UAV-station distance, m. Paper, Table I: 80 m.
    pub charging_radius_m: f64,
    /// Minimum battery E_min of eq. (15) as a fraction of E_max. Paper, Table I: 0.2.
    pub min_energy_fraction: f64,
    /// Slot duration dt, s. Paper, Table I: 20 s. Must equal movement plus service duration.
    pub slot_duration_s: f64,
    /// Movement phase dt_m, s. Paper, Table I: 10 s.
    pub movement_duration_s: f64,
    /// Service phase dt_s, s. Paper, Table I: 10 s.
    pub service_duration_s: f64,
    /// Episode length T_max, slots. Paper, Table I: 500.
    pub episode_slots: usize,
    /// Fairness weight w_F of eq. (14) and of the reward. Paper: 0.5.
    pub weight_fairness: f64,
    /// Efficiency weight w_E of eq. (14) and of the reward. Paper: 0.5.
    pub weight_efficiency: f64,
    /// Penalty weight w_p per constraint violation (negative). docs/PARAMETERS.md: -0.1.
    pub penalty_weight: f64,
    /// Which "instantaneous version" of Jain's index the reward's r_F is: `increment` (default,
    /// our reading) or `running` (the literal one). See [`FairnessReward`].
    pub fairness_reward: FairnessReward,
    /// Whether each UAV's graph node also carries its last move, `(dx, dy) / (V_max dt_m)`: the
    /// displacement of the slot's movement phase (shortened where the border clips it; zero at the
    /// start and for a grounded UAV), each component in [-1, 1]. Not in the paper, whose UAV
    /// features are `[x, y, h, E/E_max, C_k]` (false, the default); the `study` and `smoke`
    /// presets set it, because with it a deterministic (mean-action) policy can keep moving
    /// instead of parking (docs/EXPERIMENTS.md, "Interpretations of the paper"). Left out of the JSON when false, so a
    /// config without it, written before the field existed, keeps its bytes and its hash.
    #[serde(skip_serializing_if = "is_false")]
    pub uav_velocity_features: bool,
    /// Which counterfactual each UAV's own (difference) reward subtracts: `keep-links` (the
    /// default) or `reassociate`. See [`DifferenceReward`]. Not in the paper; left out of the
    /// JSON at the default, so configs written before the field existed keep their bytes.
    #[serde(skip_serializing_if = "is_keep_links")]
    pub difference_reward: DifferenceReward,
    /// Blade profile power P0 of eq. (8), W. Zeng et al. 2019: 79.86 W.
    pub blade_profile_power_w: f64,
    /// Induced power in hover P_I of eq. (8), W. Zeng et al. 2019: 88.63 W.
    pub induced_power_w: f64,
    /// Rotor blade tip speed U_tip, m/s. Zeng et al. 2019: 120 m/s.
    pub rotor_tip_speed_mps: f64,
    /// Mean rotor induced velocity in hover v0, m/s. Zeng et al. 2019: 4.03 m/s.
    pub hover_induced_velocity_mps: f64,
    /// Fuselage drag ratio d0 (dimensionless). Zeng et al. 2019: 0.6.
    pub fuselage_drag_ratio: f64,
    /// Air density rho, kg/m^3. Zeng et al. 2019: 1.225.
    pub air_density_kg_m3: f64,
    /// Rotor solidity s (dimensionless). Zeng et al. 2019: 0.05.
    pub rotor_solidity: f64,
    /// Rotor disc area A, m^2. Zeng et al. 2019: 0.503 m^2.
    pub rotor_disc_area_m2: f64,
    /// LoS sigmoid constant a of eq. (1). Al-Hourani et al. 2014, urban: 9.61.
    pub los_a: f64,
    /// LoS sigmoid constant b of eq. (1), 1/degree. Al-Hourani et al. 2014, urban: 0.16.
    pub los_b: f64,
    /// Path-loss exponent alpha_LoS of eq. (2). docs/PARAMETERS.md: 2.0.
    pub path_loss_exponent_los: f64,
    /// Path-loss exponent alpha_NLoS of eq. (2). docs/PARAMETERS.md: 3.5.
    pub path_loss_exponent_nlos: f64,
    /// Carrier frequency, Hz; gives the reference gain beta0 = (c / f / 4 pi)^2. docs/PARAMETERS.md: 2 GHz.
    pub carrier_frequency_hz: f64,
    /// Total UAV transmit power P_tx of eq. (3), W, split evenly over the subchannels. docs/PARAMETERS.md: 1 W.
    pub transmit_power_w: f64,
    /// Subchannels per UAV N_s. docs/PARAMETERS.md: 10.
    pub num_subchannels: usize,
    /// Transmit antenna gain G_t (linear). docs/PARAMETERS.md: 1.
    pub tx_antenna_gain: f64,
    /// Receive antenna gain G_r (linear). docs/PARAMETERS.md: 1.
    pub rx_antenna_gain: f64,
    /// Noise power spectral density N0, dBm/Hz. docs/PARAMETERS.md: -174 dBm/Hz.
    pub noise_psd_dbm_per_hz: f64,
    /// Subchannel bandwidth B_m, Hz. docs/PARAMETERS.md: 1 MHz.
    pub subchannel_bandwidth_hz: f64,
    /// SNR gap gamma of eq. (4), dB. docs/PARAMETERS.md: -8.2 dB (factor 0.151).
    pub snr_gap_db: f64,
    /// Battery capacity E_max, J. docs/PARAMETERS.md: 500 kJ.
    pub battery_capacity_j: f64,
    /// Calibrated received charging power directly above a station (distance h), W: the product
    /// P_c G_c G_k^RX eta (lambda / 4 pi)^2 / h^2 of eq. (12). docs/PARAMETERS.md: 5 kW.
    pub charging_power_at_altitude_w: f64,
    /// Image observation side, cells (each cell is L / side wide). docs/ARCHITECTURE.md: 64.
    pub image_cells: usize,
    /// Standard deviation of a user's Gaussian in the image's user map, m. docs/ARCHITECTURE.md: 30 m.
    pub image_user_sigma_m: f64,
    /// Floor of the user-throughput reference Theta_ref in the graph features, bit. docs/ARCHITECTURE.md: 1 Mbit.
    pub throughput_ref_floor_bits: f64,
    /// Number of Gaussian user hotspots. docs/PARAMETERS.md: 4.
    pub hotspot_count: usize,
    /// Standard deviation of a hotspot, m. docs/PARAMETERS.md: 60 m.
    pub hotspot_sigma_m: f64,
    /// Fraction of users drawn from the hotspots (the rest uniform). docs/PARAMETERS.md: 0.7.
    pub hotspot_fraction: f64,
    /// Hotspot centres are drawn uniformly at least this far from the area's border, m. This crate's
    /// choice (docs/PARAMETERS.md): 100 m, so hotspots are not cut by the border.
    pub hotspot_margin_m: f64,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            area_side_m: 1000.0,
            num_uavs: 4,
            num_users: 100,
            stations: vec![[250.0, 250.0], [750.0, 250.0], [250.0, 750.0], [750.0, 750.0]],
            no_fly_zones: Vec::new(),
            zone_graph: false,
            uav_altitude_m: 100.0,
            coverage_radius_m: 350.0,
            max_speed_mps: 20.0,
            charging_radius_m: 80.0,
            min_energy_fraction: 0.2,
            slot_duration_s: 20.0,
            movement_duration_s: 10.0,
            service_duration_s: 10.0,
            episode_slots: 500,
            weight_fairness: 0.5,
            weight_efficiency: 0.5,
            penalty_weight: -0.1,
            fairness_reward: FairnessReward::Increment,
            uav_velocity_features: false,
            difference_reward: DifferenceReward::KeepLinks,
            blade_profile_power_w: 79.86,
            induced_power_w: 88.63,
            rotor_tip_speed_mps: 120.0,
            hover_induced_velocity_mps: 4.03,
            fuselage_drag_ratio: 0.6,
            air_density_kg_m3: 1.225,
            rotor_solidity: 0.05,
            rotor_disc_area_m2: 0.503,
            los_a: 9.61,
            los_b: 0.16,
            path_loss_exponent_los: 2.0,
            path_loss_exponent_nlos: 3.5,
            carrier_frequency_hz: 2.0e9,
            transmit_power_w: 1.0,
            num_subchannels: 10,
            tx_antenna_gain: 1.0,
            rx_antenna_gain: 1.0,
            noise_psd_dbm_per_hz: -174.0,
            subchannel_bandwidth_hz: 1.0e6,
            snr_gap_db: -8.2,
            battery_capacity_j: 500.0e3,
            charging_power_at_altitude_w: 5.0e3,
            image_cells: 64,
            image_user_sigma_m: 30.0,
            throughput_ref_floor_bits: 1.0e6,
            hotspot_count: 4,
            hotspot_sigma_m: 60.0,
            hotspot_fraction: 0.7,
            hotspot_margin_m: 100.0,
        }
    }
}

/// The paper's evaluated scenarios (Tables III and IV; all other constants are the defaults) and
/// three of ours with no-fly zones, built from k4n100 (docs/scenarios/).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// K = 3 UAVs, N = 100 users (Table III).
    K3N100,
    /// K = 4 UAVs, N = 100 users (Tables III and IV; the default).
    K4N100,
    /// K = 5 UAVs, N = 100 users (Table III).
    K5N100,
    /// K = 4 UAVs, N = 150 users (Table IV).
    K4N150,
    /// k4n100 with a wall across the area at x = 480-520 m, open only at y = 450-550 m: the
    /// stations of the left half and of the right half are one gap apart. Not in the paper.
    K4N100Wall,
    /// k4n100 with nine scattered blocks (five rectangles, four discs) over 17% of the area,
    /// each at least 100 m from a station. Not in the paper.
    K4N100Blocks,
    /// k4n100-wall with the wall 100 m thick (x = 450-550 m) and the same gap: on a 16 x 16
    /// image (62.5 m cells, the `study` preset's) the thin wall covers no cell centre, so the
    /// image cannot show it; this one covers two columns of cells, with the gap two cells
    /// open. Not in the paper.
    K4N100WideWall,
}

impl Preset {
    /// The paper's four scenarios, in table order.
    pub const ALL: [Preset; 4] = [Preset::K3N100, Preset::K4N100, Preset::K5N100, Preset::K4N150];
    /// Our scenarios with no-fly zones (not in the paper).
    pub const ZONED: [Preset; 3] = [Preset::K4N100Wall, Preset::K4N100Blocks, Preset::K4N100WideWall];

    /// Every scenario preset: the paper's, then the zoned ones.
    pub fn every() -> impl Iterator<Item = Preset> {
        Self::ALL.into_iter().chain(Self::ZONED)
    }

    /// A short name such as `k4n100`.
    pub fn name(self) -> &'static str {
        match self {
            Preset::K3N100 => "k3n100",
            Preset::K4N100 => "k4n100",
            Preset::K5N100 => "k5n100",
            Preset::K4N150 => "k4n150",
            Preset::K4N100Wall => "k4n100-wall",
            Preset::K4N100Blocks => "k4n100-blocks",
            Preset::K4N100WideWall => "k4n100-wide-wall",
        }
    }

    /// The preset's configuration.
    pub fn config(self) -> ScenarioConfig {
        let (k, n) = match self {
            Preset::K3N100 => (3, 100),
            Preset::K4N100 | Preset::K4N100Wall | Preset::K4N100Blocks | Preset::K4N100WideWall => (4, 100),
            Preset::K5N100 => (5, 100),
            Preset::K4N150 => (4, 150),
        };
        let rect = |min: [f64; 2], max: [f64; 2]| Zone::Rect { min, max };
        let disc = |centre: [f64; 2], radius: f64| Zone::Circle { centre, radius };
        let no_fly_zones = match self {
            Preset::K4N100Wall => vec![rect([480.0, 0.0], [520.0, 450.0]), rect([480.0, 550.0], [520.0, 1000.0])],
            Preset::K4N100WideWall => {
                vec![rect([450.0, 0.0], [550.0, 450.0]), rect([450.0, 550.0], [550.0, 1000.0])]
            }
            Preset::K4N100Blocks => vec![
                rect([400.0, 380.0], [600.0, 620.0]),
                rect([80.0, 420.0], [180.0, 580.0]),
                rect([820.0, 420.0], [920.0, 580.0]),
                rect([420.0, 60.0], [580.0, 160.0]),
                rect([420.0, 840.0], [580.0, 940.0]),
                disc([120.0, 120.0], 70.0),
                disc([880.0, 120.0], 70.0),
                disc([120.0, 880.0], 70.0),
                disc([880.0, 880.0], 70.0),
            ],
            _ => Vec::new(),
        };
        ScenarioConfig { num_uavs: k, num_users: n, no_fly_zones, ..ScenarioConfig::default() }
    }
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid { field: field.into(), reason: reason.into() }
}

/// A number as a person writes it: plain for moderate magnitudes, `1e-6` or `1.7e308` otherwise.
fn number(x: f64) -> String {
    if x == 0.0 || (1e-3..=1e5).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// Checks that a count lies in `1..=max`: the upper bounds keep a user's config from asking for
/// more memory than the process can allocate, which would abort it instead of giving an error.
fn count(field: &str, value: usize, max: usize) -> Result<(), ConfigError> {
    if value == 0 {
        Err(invalid(field, "must be at least 1"))
    } else if value > max {
        Err(invalid(field, format!("must be at most {max} (got {value})")))
    } else {
        Ok(())
    }
}

/// The error of the first value that is not finite and positive, as a [`ConfigError::Derived`].
fn derived(checks: &[(&'static str, &'static str, f64)]) -> Result<(), ConfigError> {
    match checks.iter().find(|(_, _, v)| !(v.is_finite() && *v > 0.0)) {
        Some(&(quantity, inputs, value)) => Err(ConfigError::Derived { quantity, inputs, value }),
        None => Ok(()),
    }
}

impl ConfigError {
    /// The error with its field named from the enclosing object, e.g. `scenario.num_uavs` for a
    /// scenario inside a training config.
    pub fn within(self, parent: &str) -> Self {
        match self {
            ConfigError::Invalid { field, reason } => {
                ConfigError::Invalid { field: format!("{parent}.{field}"), reason }
            }
            ConfigError::Parse { field: Some(field), message } => {
                ConfigError::Parse { field: Some(format!("{parent}.{field}")), message }
            }
            other => other,
        }
    }
}

impl ScenarioConfig {
    /// Squared radius of a UAV's coverage footprint on the ground, m^2: the horizontal distances
    /// d with d^2 + h^2 <= R_cov^2 (eq. 7's 3-D range at altitude h). Positive in a validated
    /// config, which has R_cov > h.
    pub fn footprint_sq_m2(&self) -> f64 {
        self.coverage_radius_m.powi(2) - self.uav_altitude_m.powi(2)
    }

    /// Parses a JSON object; missing fields take their default. The result is validated.
    ///
    /// A value of the wrong type or sign (e.g. `"num_users": -3`) and an unknown field are
    /// errors naming the field's path (`serde_path_to_error`) and the line and column.
    pub fn from_json_str(json: &str) -> Result<Self, ConfigError> {
        // serde would also read a struct from a list of its fields in order; a config names them.
        if !json.trim_start().starts_with('{') {
            return Err(ConfigError::Parse { field: None, message: "expected a JSON object".into() });
        }
        let de = &mut serde_json::Deserializer::from_str(json);
        let config: Self = serde_path_to_error::deserialize(&mut *de).map_err(|e| {
            let path = e.path().to_string();
            // A syntax error has no field to blame, only the line and column.
            let field = (e.inner().is_data() && path != ".").then_some(path);
            ConfigError::Parse { field, message: e.into_inner().to_string() }
        })?;
        // Text after the object is an error, as `serde_json::from_str` has it.
        de.end().map_err(|e| ConfigError::Parse { field: None, message: e.to_string() })?;
        config.validate()?;
        Ok(config)
    }

    /// Reads and validates a JSON config file; every error names the file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Io { path: path.display().to_string(), source })?;
        Self::from_json_str(&text)
            .map_err(|e| ConfigError::File { path: path.display().to_string(), source: Box::new(e) })
    }

    /// Rejects values without physical meaning, naming the first offending field.
    ///
    /// Every float field must lie in its range of [`FLOAT_FIELDS`]. Beyond that: the slot must be
    /// exactly the movement plus the service phase; R_cov must exceed the altitude (otherwise
    /// nobody can ever be covered); every station must lie in the area, and stations must be at
    /// least 2 R_cg apart so that charging zones are disjoint (a UAV charges from exactly one
    /// station). The last rule bounds how many stations fit.
    ///
    /// Sizes have upper bounds so that a config never asks for more memory than the process can
    /// allocate: K <= [`MAX_UAVS`], N <= [`MAX_USERS`], M <= [`MAX_STATIONS`], hotspots <=
    /// [`MAX_HOTSPOTS`], N_s <= [`MAX_SUBCHANNELS`], T_max <= [`MAX_EPISODE_SLOTS`], image side <=
    /// [`MAX_IMAGE_CELLS`].
    ///
    /// Last, the derived quantities must be finite and positive ([`ConfigError::Derived`]).
    pub fn validate(&self) -> Result<(), ConfigError> {
        for f in &FLOAT_FIELDS {
            let v = f.value(self);
            if !(f.min..=f.max).contains(&v) {
                let range = format!("[{}, {}]", number(f.min), number(f.max));
                return Err(invalid(f.name, format!("must lie in {range} (got {})", number(v))));
            }
        }
        count("num_uavs", self.num_uavs, MAX_UAVS)?;
        count("num_users", self.num_users, MAX_USERS)?;
        count("episode_slots", self.episode_slots, MAX_EPISODE_SLOTS)?;
        count("num_subchannels", self.num_subchannels, MAX_SUBCHANNELS)?;
        count("image_cells", self.image_cells, MAX_IMAGE_CELLS)?;
        count("hotspot_count", self.hotspot_count, MAX_HOTSPOTS)?;
        if self.coverage_radius_m <= self.uav_altitude_m {
            return Err(invalid(
                "coverage_radius_m",
                format!("must exceed uav_altitude_m = {} (got {})", self.uav_altitude_m, self.coverage_radius_m),
            ));
        }
        let phases = self.movement_duration_s + self.service_duration_s;
        if (phases - self.slot_duration_s).abs() > 1e-9 * self.slot_duration_s {
            return Err(invalid(
                "slot_duration_s",
                format!("must equal movement_duration_s + service_duration_s = {phases}"),
            ));
        }
        if 2.0 * self.hotspot_margin_m > self.area_side_m {
            return Err(invalid(
                "hotspot_margin_m",
                format!("must be at most area_side_m / 2 = {}", self.area_side_m / 2.0),
            ));
        }
        self.validate_stations()?;
        super::zones::validate(&self.no_fly_zones, self.area_side_m, &self.stations)?;
        self.validate_derived()
    }

    /// The quantities the simulator derives from several fields, each finite and positive.
    ///
    /// The per-field ranges keep most of them so on their own; what they cannot rule out is a
    /// combination whose SNR is so low that the rate directly below a UAV rounds to 0 bit/s,
    /// which would make eps_max 0 and the normalised efficiency 0 / 0. The bounds on an
    /// episode's bits and energy keep Jain's index (a sum of squares) and the totals finite.
    fn validate_derived(&self) -> Result<(), ConfigError> {
        let channel = Channel::new(self);
        let propulsion = Propulsion::new(self);
        let hover_w = propulsion.hover_power_w();
        // A bound of P(v) on [0, V_max]: each term of eq. (8) at its largest there (the induced
        // term falls with speed from P_I, the others rise).
        let v = self.max_speed_mps;
        let parasite = 0.5 * self.fuselage_drag_ratio * self.air_density_kg_m3 * self.rotor_solidity;
        let peak_w = self.blade_profile_power_w * (1.0 + 3.0 * v * v / self.rotor_tip_speed_mps.powi(2))
            + self.induced_power_w
            + parasite * self.rotor_disc_area_m2 * v * v * v;
        let slot_energy_j = peak_w * self.movement_duration_s + hover_w * self.service_duration_s;
        let snr = channel.snr(0.0);
        let rate_bps = channel.rate_bps(snr);
        let eps_max = max_efficiency(self, &channel, &propulsion);
        let slots = self.episode_slots as f64;
        let uavs = self.num_uavs as f64;
        // Every link's rate is at most R(0) (SNR falls with distance) and a UAV serves at most
        // N_s users a slot.
        let episode_bits = uavs * self.num_subchannels as f64 * rate_bps * self.service_duration_s * slots;
        let jain_sum_sq = episode_bits * episode_bits * self.num_users as f64;
        // A subnormal eps_max would divide into an infinite normalised efficiency.
        let eps_max = if eps_max.is_normal() { eps_max } else { 0.0 };
        const POWER: &str = "blade_profile_power_w, induced_power_w, rotor_tip_speed_mps, \
                             hover_induced_velocity_mps, the drag fields and max_speed_mps";
        const LINK: &str = "transmit_power_w, num_subchannels, the antenna gains, carrier_frequency_hz, \
                            noise_psd_dbm_per_hz, subchannel_bandwidth_hz, uav_altitude_m, the path-loss fields \
                            and snr_gap_db";
        derived(&[
            ("hover power P(0) in W", "blade_profile_power_w and induced_power_w", hover_w),
            ("most energy of a slot in J", POWER, slot_energy_j),
            ("most energy of an episode in J", "a slot's, num_uavs and episode_slots", uavs * slot_energy_j * slots),
            ("SNR directly below a UAV", LINK, snr),
            ("rate directly below a UAV R(0) in bit/s", LINK, rate_bps),
            ("efficiency normaliser eps_max in bit/J", "R(0), num_subchannels, the durations and P(0)", eps_max),
            (
                "most bits of an episode squared times N (Jain's index)",
                "R(0), num_uavs, num_users, num_subchannels, service_duration_s and episode_slots",
                jain_sum_sq,
            ),
        ])
    }

    fn validate_stations(&self) -> Result<(), ConfigError> {
        if self.stations.is_empty() {
            return Err(invalid("stations", "at least one station is required"));
        }
        if self.stations.len() > MAX_STATIONS {
            return Err(invalid(
                "stations",
                format!("must hold at most {MAX_STATIONS} stations (got {})", self.stations.len()),
            ));
        }
        for (i, s) in self.stations.iter().enumerate() {
            let inside = s.iter().all(|c| c.is_finite() && (0.0..=self.area_side_m).contains(c));
            if !inside {
                return Err(invalid(
                    format!("stations[{i}]"),
                    format!("must lie in [0, area_side_m = {}]^2 (got {:?})", self.area_side_m, s),
                ));
            }
        }
        let min_gap = 2.0 * self.charging_radius_m;
        for i in 0..self.stations.len() {
            for j in i + 1..self.stations.len() {
                let (a, b) = (self.stations[i], self.stations[j]);
                let d = (a[0] - b[0]).hypot(a[1] - b[1]);
                if d < min_gap {
                    return Err(invalid(
                        format!("stations[{j}]"),
                        format!(
                            "is {d:.1} m from stations[{i}]; stations must be at least \
                             2 * charging_radius_m = {min_gap} m apart, so no more than fit"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Number of charging stations M.
    pub fn num_stations(&self) -> usize {
        self.stations.len()
    }

    /// Minimum battery E_min of eq. (15), J.
    pub fn min_energy_j(&self) -> f64 {
        self.min_energy_fraction * self.battery_capacity_j
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(err: ConfigError) -> Option<String> {
        match err {
            ConfigError::Invalid { field, .. } => Some(field),
            ConfigError::Parse { field, .. } => field,
            ConfigError::File { source, .. } => field_of(*source),
            ConfigError::Io { .. } | ConfigError::Derived { .. } => None,
        }
    }

    #[test]
    fn every_float_field_has_a_range_holding_its_default() {
        let default = ScenarioConfig::default();
        let json = serde_json::to_value(&default).unwrap();
        let floats: Vec<&str> =
            json.as_object().unwrap().iter().filter(|(_, v)| v.is_f64()).map(|(k, _)| k.as_str()).collect();
        let names: Vec<&str> = FLOAT_FIELDS.iter().map(|f| f.name).collect();
        assert_eq!(floats.len(), names.len(), "float fields {floats:?}, ranges {names:?}");
        for f in &FLOAT_FIELDS {
            // The getter reads the field it is named for.
            assert_eq!(json[f.name].as_f64(), Some(f.value(&default)), "{}", f.name);
            assert!(f.min <= f.value(&default) && f.value(&default) <= f.max, "{}", f.name);
        }
    }

    #[test]
    fn a_rate_that_rounds_to_zero_is_refused_though_every_field_is_in_range() {
        // The weakest link the ranges allow: SNR about 1e-50 directly below, gap -50 dB.
        let c = ScenarioConfig {
            uav_altitude_m: 1e4,
            coverage_radius_m: 2e4,
            path_loss_exponent_los: 8.0,
            path_loss_exponent_nlos: 8.0,
            transmit_power_w: 1e-6,
            tx_antenna_gain: 1e-3,
            rx_antenna_gain: 1e-3,
            carrier_frequency_hz: 3e11,
            noise_psd_dbm_per_hz: -100.0,
            subchannel_bandwidth_hz: 1e10,
            snr_gap_db: -50.0,
            ..ScenarioConfig::default()
        };
        let msg = c.validate().unwrap_err().to_string();
        assert!(msg.contains("rate directly below a UAV") && msg.contains("snr_gap_db"), "{msg}");
        // The same geometry with the default link budget delivers bits.
        let c = ScenarioConfig { uav_altitude_m: 1e4, coverage_radius_m: 2e4, ..ScenarioConfig::default() };
        c.validate().unwrap();
    }

    #[test]
    fn finite_but_absurd_physics_names_the_field_and_its_range() {
        let cases: [(&str, f64); 8] = [
            ("blade_profile_power_w", 1.7e308),
            ("snr_gap_db", 1e300),
            ("path_loss_exponent_nlos", 0.0),
            ("path_loss_exponent_los", -2.0),
            ("tx_antenna_gain", 1e200),
            ("rx_antenna_gain", 0.0),
            ("noise_psd_dbm_per_hz", 400.0),
            ("air_density_kg_m3", -1.0),
        ];
        for (field, value) in cases {
            let err = ScenarioConfig::from_json_str(&format!(r#"{{"{field}": {value:e}}}"#)).unwrap_err();
            let msg = err.to_string();
            assert!(msg.contains("must lie in ["), "{field}: {msg}");
            assert_eq!(field_of(err).as_deref(), Some(field));
        }
    }

    #[test]
    fn defaults_and_presets_are_valid() {
        assert!(ScenarioConfig::default().validate().is_ok());
        for p in Preset::every() {
            assert!(p.config().validate().is_ok(), "{}", p.name());
        }
        assert_eq!(Preset::K4N100.config(), ScenarioConfig::default());
    }

    #[test]
    fn the_zone_scenarios_are_k4n100_with_their_zones_and_as_docs_scenarios_writes_them() {
        use super::super::zones::free_fraction;
        let wall = Preset::K4N100Wall.config();
        assert_eq!(ScenarioConfig { no_fly_zones: Vec::new(), ..wall.clone() }, ScenarioConfig::default());
        // The gap: a straight crossing at y = 500 is free, at y = 300 it is blocked.
        let cross = |y: f64| super::super::zones::blocked_move(&wall.no_fly_zones, [300.0, y], [700.0, y]).1;
        assert!(!cross(500.0) && cross(300.0) && cross(800.0));
        let blocks = Preset::K4N100Blocks.config();
        let covered = 1.0 - free_fraction(&blocks.no_fly_zones, blocks.area_side_m);
        assert!((0.15..=0.25).contains(&covered), "blocks cover {covered}");
        for s in &blocks.stations {
            let clear = blocks.no_fly_zones.iter().all(|z| z.push_out(*s, 100.0) == *s);
            assert!(clear, "a block lies within 100 m of station {s:?}");
        }
        // On the study preset's 16 x 16 image (62.5 m cells) the 40 m wall covers no cell centre;
        // the 100 m one covers two columns (centres 468.75 and 531.25 m) and leaves the gap open.
        use super::super::zones::unseen_in_image;
        assert_eq!(unseen_in_image(&wall.no_fly_zones, 1000.0, 16), [0, 1]);
        assert!(unseen_in_image(&wall.no_fly_zones, 1000.0, 64).is_empty());
        let wide = Preset::K4N100WideWall.config();
        assert!(unseen_in_image(&wide.no_fly_zones, 1000.0, 16).is_empty());
        assert!(unseen_in_image(&blocks.no_fly_zones, 1000.0, 16).is_empty());
        let wide_cross = |y: f64| super::super::zones::blocked_move(&wide.no_fly_zones, [300.0, y], [700.0, y]).1;
        assert!(!wide_cross(500.0) && wide_cross(300.0) && wide_cross(800.0));
        // docs/scenarios/ holds each one as a file `trace --config` and `eval --config` read.
        for p in Preset::ZONED {
            let path = format!("{}/docs/scenarios/{}.json", env!("CARGO_MANIFEST_DIR"), p.name());
            let from_file = ScenarioConfig::from_file(&path).unwrap();
            assert_eq!(from_file, p.config(), "{path}");
        }
    }

    #[test]
    fn json_round_trip_and_partial_json() {
        let c = ScenarioConfig::default();
        let text = serde_json::to_string(&c).unwrap();
        assert_eq!(ScenarioConfig::from_json_str(&text).unwrap(), c);
        let partial = ScenarioConfig::from_json_str(r#"{"num_users": 150}"#).unwrap();
        assert_eq!(partial, Preset::K4N150.config());
    }

    #[test]
    fn the_velocity_flag_is_written_only_when_set() {
        // A config from before the field existed must serialise to the same bytes (and hash).
        let off = serde_json::to_string(&ScenarioConfig::default()).unwrap();
        assert!(!off.contains("uav_velocity_features"), "{off}");
        let on = ScenarioConfig { uav_velocity_features: true, ..ScenarioConfig::default() };
        let text = serde_json::to_string(&on).unwrap();
        assert!(text.contains("\"uav_velocity_features\":true"), "{text}");
        assert_eq!(ScenarioConfig::from_json_str(&text).unwrap(), on);
        // The same for the difference reward's counterfactual.
        assert!(!off.contains("difference_reward"), "{off}");
        let re = ScenarioConfig { difference_reward: DifferenceReward::Reassociate, ..ScenarioConfig::default() };
        let text = serde_json::to_string(&re).unwrap();
        assert!(text.contains("\"difference_reward\":\"reassociate\""), "{text}");
        assert_eq!(ScenarioConfig::from_json_str(&text).unwrap(), re);
    }

    #[test]
    fn each_invalid_json_field_is_named() {
        let cases = [
            (r#"{"num_users": -3}"#, "num_users"),
            (r#"{"num_uavs": 0}"#, "num_uavs"),
            (r#"{"area_side_m": -1.0}"#, "area_side_m"),
            (r#"{"coverage_radius_m": 0.0}"#, "coverage_radius_m"),
            (r#"{"coverage_radius_m": -5.0}"#, "coverage_radius_m"),
            (r#"{"max_speed_mps": "fast"}"#, "max_speed_mps"),
            (r#"{"no_such_field": 1}"#, "no_such_field"),
            (r#"{"stations": [[100.0, 100.0], [120.0, 100.0]]}"#, "stations[1]"),
            (r#"{"stations": [[1100.0, 100.0]]}"#, "stations[0]"),
            (r#"{"stations": []}"#, "stations"),
            (r#"{"movement_duration_s": 15.0}"#, "slot_duration_s"),
            (r#"{"min_energy_fraction": 1.5}"#, "min_energy_fraction"),
            (r#"{"penalty_weight": 0.3}"#, "penalty_weight"),
            (r#"{"image_cells": 100000}"#, "image_cells"),
        ];
        for (json, field) in cases {
            let err = ScenarioConfig::from_json_str(json).unwrap_err();
            let msg = err.to_string();
            assert!(msg.contains(field), "{json}: message `{msg}` lacks `{field}`");
            assert_eq!(field_of(err).as_deref(), Some(field), "{json}");
        }
    }

    #[test]
    fn too_many_stations_do_not_fit() {
        // 2 R_cg = 160 m apart at least: a 7 x 7 grid with 150 m pitch cannot be placed.
        let stations = (0..49).map(|i| [50.0 + 150.0 * (i % 7) as f64, 50.0 + 150.0 * (i / 7) as f64]).collect();
        let c = ScenarioConfig { stations, ..ScenarioConfig::default() };
        assert!(field_of(c.validate().unwrap_err()).unwrap().starts_with("stations["));
    }

    #[test]
    fn nan_and_infinity_are_rejected_by_validate() {
        let c = ScenarioConfig { uav_altitude_m: f64::NAN, ..ScenarioConfig::default() };
        assert_eq!(field_of(c.validate().unwrap_err()).as_deref(), Some("uav_altitude_m"));
        let c = ScenarioConfig { snr_gap_db: f64::INFINITY, ..ScenarioConfig::default() };
        assert_eq!(field_of(c.validate().unwrap_err()).as_deref(), Some("snr_gap_db"));
        let c = ScenarioConfig { stations: vec![[f64::NAN, 10.0]], ..ScenarioConfig::default() };
        assert_eq!(field_of(c.validate().unwrap_err()).as_deref(), Some("stations[0]"));
    }

    #[test]
    fn malformed_json_and_missing_file_are_errors() {
        assert!(matches!(ScenarioConfig::from_json_str("{not json"), Err(ConfigError::Parse { field: None, .. })));
        assert!(matches!(ScenarioConfig::from_json_str("[1, 2]"), Err(ConfigError::Parse { field: None, .. })));
        assert!(matches!(ScenarioConfig::from_file("/nonexistent/dir/config.json"), Err(ConfigError::Io { .. })));
    }
}
