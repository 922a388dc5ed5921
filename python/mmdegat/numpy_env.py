"""A plain-NumPy reference implementation of the mmdegat simulator (the crate's ``src/env/``).

One environment of the multi-UAV coverage problem of the paper's Section III, with the observations
of Section IV-A, written so that a student can read the physics, and so that it agrees with the
Rust simulator (``env::Env``) to floating-point rounding: the same formulas, evaluated in the same
order where the order changes the rounding. It needs NumPy only.

It is also the speed baseline a compiled binding is measured against, so it is vectorised NumPy,
not a loop per user: the one Python loop of a default step is the greedy association walk of
eqs. (5)-(7), which is sequential by nature (``difference_reward = "reassociate"`` repeats it once
per UAV, and ``exact_image=True`` adds a loop over users).

One slot (``NumpyCoverageEnv.step``), as in ``src/env/mod.rs``::

    action (K, 2) --movement, eqs. 16-17--> positions --charging check--> C_k
      --association, eqs. 5-7 (channel, eqs. 1-4)--> links, rates --> throughput Theta_j
      --energy, eqs. 8-13--> batteries, grounding --> KPIs, eqs. 18-21 --> reward (r_E, r_F, r_p)
      --> observation (image + graph)

Physics is float64 throughout, observations are float32, as in Rust. Not covered: scenario
generation (the Rust side draws users and UAV starts from ChaCha8 streams; here the layout is
given, e.g. from the header of a ``mmdegat trace`` file) and no-fly zones (not in the paper;
refused by the constructor).

Where a sum's order matters (Rust folds left to right, NumPy's ``sum`` is pairwise), this module
uses ``_sequential_sum``, so sums of floats round exactly as Rust's do; Rust does not fuse
multiply-adds, and neither does elementwise NumPy. The transcendental functions (exp, log, log2,
arctan2, hypot) come from the C library on both sides when NumPy has no SIMD kernel of its own
for them (as on a CPU without AVX-512, where a whole trace agreed bit for bit); NumPy's AVX-512
kernels may differ from the C library by an ulp or so, far inside the tests' tolerance. The
discrete outcomes (links, charging, grounding, border clips) depend only on +, -, *, /, sqrt,
hypot (the C library's on both sides) and comparisons, so they do not drift.

Timing: the image's user map is one small matrix product (S x N times N x S). A multithreaded
BLAS (OpenBLAS by default) may split it over threads, which on a busy machine made k4n150 steps
three times slower; time this module with ``OPENBLAS_NUM_THREADS=1`` (or threadpoolctl), as a
single-threaded binding runs.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_CONFIG",
    "PRESETS",
    "NumpyCoverageEnv",
    "preset_config",
    "jain_index",
    "max_efficiency",
]

#: Speed of light in vacuum, m/s (``env::channel::SPEED_OF_LIGHT_MPS``).
SPEED_OF_LIGHT_MPS = 299_792_458.0

#: Features per graph node in the paper's observation (``observation::NODE_FEATURES``).
NODE_FEATURES = 8
#: Features ``uav_velocity_features`` adds to every node.
VELOCITY_FEATURES = 2
#: Features per graph edge.
EDGE_FEATURES = 3

#: ``ScenarioConfig::default()`` (the k4n100 preset) under its JSON names; see docs/PARAMETERS.md
#: for each value's source. ``no_fly_zones``, ``zone_graph``, ``uav_velocity_features`` and
#: ``difference_reward`` are left out of the Rust JSON at their defaults; they are listed here.
DEFAULT_CONFIG: dict[str, Any] = {
    "area_side_m": 1000.0,
    "num_uavs": 4,
    "num_users": 100,
    "stations": [[250.0, 250.0], [750.0, 250.0], [250.0, 750.0], [750.0, 750.0]],
    "no_fly_zones": [],
    "zone_graph": False,
    "uav_altitude_m": 100.0,
    "coverage_radius_m": 350.0,
    "max_speed_mps": 20.0,
    "charging_radius_m": 80.0,
    "min_energy_fraction": 0.2,
    "slot_duration_s": 20.0,
    "movement_duration_s": 10.0,
    "service_duration_s": 10.0,
    "episode_slots": 500,
    "weight_fairness": 0.5,
    "weight_efficiency": 0.5,
    "penalty_weight": -0.1,
    "fairness_reward": "increment",
    "uav_velocity_features": False,
    "difference_reward": "keep-links",
    "blade_profile_power_w": 79.86,
    "induced_power_w": 88.63,
    "rotor_tip_speed_mps": 120.0,
    "hover_induced_velocity_mps": 4.03,
    "fuselage_drag_ratio": 0.6,
    "air_density_kg_m3": 1.225,
    "rotor_solidity": 0.05,
    "rotor_disc_area_m2": 0.503,
    "los_a": 9.61,
    "los_b": 0.16,
    "path_loss_exponent_los": 2.0,
    "path_loss_exponent_nlos": 3.5,
    "carrier_frequency_hz": 2.0e9,
    "transmit_power_w": 1.0,
    "num_subchannels": 10,
    "tx_antenna_gain": 1.0,
    "rx_antenna_gain": 1.0,
    "noise_psd_dbm_per_hz": -174.0,
    "subchannel_bandwidth_hz": 1.0e6,
    "snr_gap_db": -8.2,
    "battery_capacity_j": 500.0e3,
    "charging_power_at_altitude_w": 5.0e3,
    "image_cells": 64,
    "image_user_sigma_m": 30.0,
    "throughput_ref_floor_bits": 1.0e6,
    "hotspot_count": 4,
    "hotspot_sigma_m": 60.0,
    "hotspot_fraction": 0.7,
    "hotspot_margin_m": 100.0,
}

#: The paper's scenarios (Tables III and IV, ``env::Preset::ALL``): the defaults with K and N changed.
PRESETS: dict[str, dict[str, int]] = {
    "k3n100": {"num_uavs": 3, "num_users": 100},
    "k4n100": {"num_uavs": 4, "num_users": 100},
    "k5n100": {"num_uavs": 5, "num_users": 100},
    "k4n150": {"num_uavs": 4, "num_users": 150},
}

_FAIRNESS_REWARDS = ("increment", "running")
_DIFFERENCE_REWARDS = ("keep-links", "reassociate")


def preset_config(name: str) -> dict[str, Any]:
    """The full config of preset ``name`` (``k3n100``, ``k4n100``, ``k5n100`` or ``k4n150``)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; the NumPy reference knows {sorted(PRESETS)}")
    config = copy.deepcopy(DEFAULT_CONFIG)
    config.update(PRESETS[name])
    return config


def _sequential_sum(values) -> np.ndarray | float:
    """The sum of ``values`` along the last axis, added left to right like Rust's ``iter().sum()``.

    ``np.sum`` adds pairwise, which rounds differently; a running sum (``np.cumsum``) adds in
    order, and its last element is the left-to-right sum. An empty axis sums to 0.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.shape[-1] == 0:
        total = np.zeros(values.shape[:-1])
    else:
        total = np.cumsum(values, axis=-1)[..., -1]
    return float(total) if total.ndim == 0 else total


def db_to_linear(db: float) -> float:
    """Decibels to a linear power ratio, 10^(dB / 10)."""
    return 10.0 ** (db / 10.0)


def efficiency(bits, energy_j):
    """Eq. (18): delivered bits over propulsion energy, bit/J; 0 where no energy was spent."""
    if isinstance(bits, float) and isinstance(energy_j, float):
        return bits / energy_j if energy_j > 0.0 else 0.0
    bits = np.asarray(bits, dtype=np.float64)
    energy_j = np.asarray(energy_j, dtype=np.float64)
    spent = energy_j > 0.0
    out = np.divide(bits, energy_j, out=np.zeros(np.broadcast(bits, energy_j).shape), where=spent)
    return float(out) if out.ndim == 0 else out


def jain_index(throughput) -> np.ndarray | float:
    """Eq. (20): Jain's index (sum Theta)^2 / (N sum Theta^2) over the last axis; 0 when nobody
    has been served (docs/PARAMETERS.md). Sums are left to right, as ``kpi::jain_index`` folds."""
    theta = np.asarray(throughput, dtype=np.float64)
    n = float(theta.shape[-1])
    total = np.asarray(_sequential_sum(theta))
    total_sq = np.asarray(_sequential_sum(theta * theta))
    served = total_sq > 0.0
    out = np.divide(total * total, n * total_sq, out=np.zeros(total.shape), where=served)
    return float(out) if out.ndim == 0 else out


class Channel:
    """The air-to-ground channel, eqs. (1)-(4) (``env::channel::Channel``).

    All UAVs fly at one altitude h, so every quantity is a function of the horizontal UAV-user
    distance d_h alone, and the SNR falls strictly with it.
    """

    def __init__(self, c: dict[str, Any]):
        wavelength = SPEED_OF_LIGHT_MPS / c["carrier_frequency_hz"]
        w = wavelength / (4.0 * math.pi)
        beta0 = w * w  # free-space gain at 1 m, (lambda / 4 pi)^2
        noise_w_per_hz = db_to_linear(c["noise_psd_dbm_per_hz"]) * 1e-3
        p_sub = c["transmit_power_w"] / float(c["num_subchannels"])  # P_tx split over N_s
        self.altitude_m = c["uav_altitude_m"]
        self.los_a = c["los_a"]
        self.los_b = c["los_b"]
        self.alpha_los = c["path_loss_exponent_los"]
        self.alpha_nlos = c["path_loss_exponent_nlos"]
        # beta0 P_tx,m G_t G_r / (N0 B_m): the SNR of eq. (3) before the distance term d^-alpha.
        self.snr_numerator = (
            p_sub * c["tx_antenna_gain"] * c["rx_antenna_gain"] * beta0
            / (noise_w_per_hz * c["subchannel_bandwidth_hz"])
        )
        self.gap = db_to_linear(c["snr_gap_db"])
        self.bandwidth_hz = c["subchannel_bandwidth_hz"]

    def snr(self, horizontal_m):
        """Eqs. (1)-(3): the linear SNR omega at horizontal distance ``horizontal_m`` (m).

        theta = arctan(h / d_h); P_LoS = 1 / (1 + a exp(-b (180/pi theta - a))) (eq. 1);
        alpha = P_LoS alpha_LoS + (1 - P_LoS) alpha_NLoS (eq. 2);
        omega = P_tx,m G_t G_r beta0 d^-alpha / (N0 B_m), d the 3-D distance (eq. 3), with
        d^-alpha evaluated as exp(-alpha/2 ln d^2).
        """
        d_h = np.asarray(horizontal_m, dtype=np.float64)
        h = self.altitude_m
        elevation_deg = np.arctan2(h, d_h) * (180.0 / math.pi)
        p_los = 1.0 / (1.0 + self.los_a * np.exp(-self.los_b * (elevation_deg - self.los_a)))
        alpha = p_los * self.alpha_los + (1.0 - p_los) * self.alpha_nlos
        d3_sq = d_h * d_h + h * h
        return self.snr_numerator * np.exp(-0.5 * alpha * np.log(d3_sq))

    def rate_bps(self, snr):
        """Eq. (4): R = B_m log2(1 + gamma omega), bit/s, gamma the SNR gap."""
        return self.bandwidth_hz * np.log2(1.0 + self.gap * np.asarray(snr, dtype=np.float64))


class Propulsion:
    """Rotary-wing propulsion power, eq. (8) corrected as in Zeng et al. 2019 (``env::energy``)."""

    def __init__(self, c: dict[str, Any]):
        self.p0 = c["blade_profile_power_w"]
        self.p_i = c["induced_power_w"]
        u_tip = c["rotor_tip_speed_mps"]
        v0 = c["hover_induced_velocity_mps"]
        self.u_tip_sq = u_tip * u_tip
        self.v0_sq = v0 * v0
        # 1/2 d0 rho s A, the parasite-power coefficient.
        self.parasite = (
            0.5 * c["fuselage_drag_ratio"] * c["air_density_kg_m3"] * c["rotor_solidity"] * c["rotor_disc_area_m2"]
        )

    def power_w(self, v):
        """Eq. (8): P(v) = P0 (1 + 3 v^2 / U_tip^2) + P_I sqrt(sqrt(1 + v^4 / (4 v0^4)) - v^2 / (2 v0^2))
        + 1/2 d0 rho s A v^3, W, at speed ``v`` (m/s).

        The paper prints the induced term without the inner square root (docs/PARAMETERS.md).
        The inner difference sqrt(1 + x^2) - x, x = v^2 / (2 v0^2), is evaluated as
        1 / (sqrt(1 + x^2) + x), which does not cancel at high speed.
        """
        v = np.asarray(v, dtype=np.float64)
        v_sq = v * v
        x = v_sq / (2.0 * self.v0_sq)
        induced = np.sqrt(1.0 / (np.sqrt(1.0 + x * x) + x))
        return self.p0 * (1.0 + 3.0 * v_sq / self.u_tip_sq) + self.p_i * induced + self.parasite * v_sq * v

    def hover_power_w(self) -> float:
        """Hover power P(0) = P0 + P_I, W (eq. 10)."""
        return self.p0 + self.p_i

    def slot_energy_j(self, v, dt_m: float, dt_s: float):
        """Eqs. (9)-(11): E_cs = P(v) dt_m + P(0) dt_s, J: flight at speed v, then hover."""
        return self.power_w(v) * dt_m + self.hover_power_w() * dt_s


def max_efficiency(config: dict[str, Any]) -> float:
    """The normaliser eps_max of eq. (19), bit/J (``kpi::max_efficiency``): one UAV hovering and
    using all N_s subchannels at the rate directly below it, N_s R(0) dt_s / (P(0) dt)."""
    c = _full_config(config)
    channel = Channel(c)
    rate0 = float(channel.rate_bps(channel.snr(0.0)))
    return (
        float(c["num_subchannels"]) * rate0 * c["service_duration_s"]
        / (Propulsion(c).hover_power_w() * c["slot_duration_s"])
    )


def _full_config(config: dict[str, Any]) -> dict[str, Any]:
    """``config`` with missing fields set to their default; unknown fields are an error (as in Rust)."""
    unknown = sorted(set(config) - set(DEFAULT_CONFIG))
    if unknown:
        raise ValueError(f"unknown config fields {unknown}")
    c = copy.deepcopy(DEFAULT_CONFIG)
    c.update(copy.deepcopy(config))
    return c


class _Links:
    """One slot's associations, in assignment order (``association::Link``, as arrays)."""

    __slots__ = ("uav", "subchannel", "user", "snr", "rate_bps")

    def __init__(self, uav, subchannel, user, snr, rate_bps):
        self.uav = uav
        self.subchannel = subchannel
        self.user = user
        self.snr = snr
        self.rate_bps = rate_bps

    def records(self) -> list[tuple[int, int, int, float, float]]:
        """The links as ``(uav, subchannel, user, snr, rate_bps)`` tuples of Python numbers."""
        return list(
            zip(
                self.uav.tolist(),
                self.subchannel.tolist(),
                self.user.tolist(),
                self.snr.tolist(),
                self.rate_bps.tolist(),
            )
        )


class NumpyCoverageEnv:
    """One multi-UAV coverage environment (``env::Env``) on a given layout.

    ``config`` is a scenario config as JSON-decoded dict (a trace header's ``"config"``; missing
    fields take the defaults of ``DEFAULT_CONFIG``). ``users`` (N, 2), ``stations`` (M, 2; None:
    the config's) and ``uav_start`` (K, 2) are the layout, in metres.

    With ``exact_image=True`` the image's user map is accumulated user by user in float32, in
    the order ``observation.rs`` uses, which is meant to reproduce the Rust image bit for bit; the
    default forms it as one float64 matrix product rounded to float32 once (faster; within float32
    rounding of the Rust values, about 1e-6 relative). Everything else does not depend on it.

    ``reset()`` returns the first observation; ``step(action)`` returns ``(obs, reward, info)``.
    State after a step: ``uav_positions`` (K, 2), ``energies_j`` (K,), ``charging`` (K,),
    ``grounded`` (K,), ``throughput_bits`` (N,), ``velocities`` (K, 2), ``slot``.
    """

    def __init__(self, config: dict[str, Any], users, stations=None, uav_start=None, *, exact_image: bool = False):
        c = _full_config(config)
        if c["no_fly_zones"]:
            raise ValueError(
                "the NumPy reference covers zone-free scenarios only (no_fly_zones must be empty); "
                "no-fly zones are not in the paper, use the Rust simulator for them"
            )
        if c["fairness_reward"] not in _FAIRNESS_REWARDS:
            raise ValueError(f"fairness_reward must be one of {_FAIRNESS_REWARDS}, got {c['fairness_reward']!r}")
        if c["difference_reward"] not in _DIFFERENCE_REWARDS:
            raise ValueError(
                f"difference_reward must be one of {_DIFFERENCE_REWARDS}, got {c['difference_reward']!r}"
            )
        for field in ("num_uavs", "num_users", "num_subchannels", "episode_slots", "image_cells"):
            if int(c[field]) < 1:
                raise ValueError(f"{field} must be at least 1, got {c[field]}")
        if c["coverage_radius_m"] <= c["uav_altitude_m"]:
            raise ValueError("coverage_radius_m must exceed uav_altitude_m")
        self.config = c
        self.exact_image = exact_image
        k, n = int(c["num_uavs"]), int(c["num_users"])
        self.num_uavs, self.num_users = k, n

        self.users = np.array(users, dtype=np.float64).reshape(-1, 2)
        config_stations = np.array(c["stations"], dtype=np.float64).reshape(-1, 2)
        self.stations = config_stations if stations is None else np.array(stations, dtype=np.float64).reshape(-1, 2)
        if uav_start is None:
            raise ValueError("uav_start (K, 2) is required: the NumPy reference does not draw layouts")
        self.uav_start = np.array(uav_start, dtype=np.float64).reshape(-1, 2)
        if self.users.shape != (n, 2):
            raise ValueError(f"users must have shape ({n}, 2), got {self.users.shape}")
        if self.uav_start.shape != (k, 2):
            raise ValueError(f"uav_start must have shape ({k}, 2), got {self.uav_start.shape}")
        if self.stations.shape != config_stations.shape or not np.array_equal(self.stations, config_stations):
            raise ValueError("stations must be the config's stations (the Rust scenario copies them)")
        self.num_stations = len(self.stations)

        # Constants, named as in the paper.
        self.side_m = float(c["area_side_m"])
        self.altitude_m = float(c["uav_altitude_m"])
        self.max_speed_mps = float(c["max_speed_mps"])
        self.dt_m = float(c["movement_duration_s"])
        self.dt_s = float(c["service_duration_s"])
        self.capacity_j = float(c["battery_capacity_j"])
        self.min_energy_j = c["min_energy_fraction"] * c["battery_capacity_j"]  # E_min of eq. (15)
        self.num_subchannels = int(c["num_subchannels"])
        r_cov, h, r_cg = c["coverage_radius_m"], c["uav_altitude_m"], c["charging_radius_m"]
        # Eq. (7): a user is in range when d_h^2 + h^2 <= R_cov^2, i.e. d_h^2 <= R_cov^2 - h^2.
        self.footprint_sq = r_cov * r_cov - h * h
        self.charging_radius_sq = r_cg * r_cg
        self.charging_power_w = float(c["charging_power_at_altitude_w"])
        self.altitude_sq = h * h

        self.channel = Channel(c)
        self.propulsion = Propulsion(c)
        self.eps_max = max_efficiency(c)
        self._precompute_observation()
        self.reset()

    @classmethod
    def from_trace_header(cls, header: dict[str, Any], **kwargs) -> "NumpyCoverageEnv":
        """The environment of a ``mmdegat trace`` header (its config and layout)."""
        return cls(header["config"], header["users"], header["stations"], header["uav_start"], **kwargs)

    # ------------------------------------------------------------------ episode

    def reset(self) -> dict[str, Any]:
        """Starts the episode (``Env::reset``): UAVs at their start positions with full batteries,
        nobody charging or grounded, all throughput and totals cleared. Returns the observation."""
        k = self.num_uavs
        self.uav_positions = self.uav_start.copy()
        self.energies_j = np.full(k, self.capacity_j)
        self.charging = np.zeros(k, dtype=bool)
        self.grounded = np.zeros(k, dtype=bool)
        self.velocities = np.zeros((k, 2))
        self.throughput_bits = np.zeros(self.num_users)
        self.last_jain = 0.0  # J_{t-1}, 0 before the first slot
        self.slot = 0
        self.total_bits = 0.0
        self.total_energy_j = 0.0
        return self.observation()

    @property
    def done(self) -> bool:
        """Whether the episode has reached T_max slots."""
        return self.slot >= self.config["episode_slots"]

    def _parse_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)
        k = self.num_uavs
        if a.shape not in ((k, 2), (2 * k,)):
            raise ValueError(f"action must have shape ({k}, 2) or ({2 * k},), got {a.shape}")
        a = a.reshape(k, 2)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action holds a NaN or infinite entry: {a.ravel().tolist()}")
        return a

    def step(self, action):
        """Advances one slot (``Env::step``); returns ``(obs, reward, info)``.

        ``action`` is (K, 2) or (2K,): UAV k's x and y velocity, each clipped to [-1, 1] and scaled
        by V_max. A wrong shape, a NaN or infinite entry, or a step after T_max raises and leaves
        the environment unchanged.
        """
        if self.done:
            raise RuntimeError("the episode is over (T_max slots reached); call reset")
        action = self._parse_action(action)
        c = self.config
        flying = ~self.grounded  # grounded UAVs (battery 0) do nothing

        # Movement phase, eqs. (16)-(17).
        speeds, boundary = self._move(action, flying)

        # Charging check C_k: within R_cg (horizontal) of the nearest station, after the move.
        station_sq = self._nearest_station_sq(self.uav_positions)
        self.charging = flying & (station_sq <= self.charging_radius_sq)
        # Service phase: charging and grounded UAVs serve nobody.
        active = flying & ~self.charging
        throughput_before = self.throughput_bits.copy()
        links = self._associate(self.uav_positions, active)
        link_bits = links.rate_bps * self.dt_s  # R dt_s per link
        self.throughput_bits[links.user] += link_bits  # a user has at most one link (eq. 5)
        slot_bits = _sequential_sum(link_bits)

        # Energy, eqs. (9)-(13).
        uav_energy_j = np.where(flying, self.propulsion.slot_energy_j(speeds, self.dt_m, self.dt_s), 0.0)
        # Eq. (12), calibrated: P_cg(d) = P_cg0 (h / d)^2, d^2 = d_h^2 + h^2, received during dt_s.
        received_w = self.charging_power_w * self.altitude_sq / (station_sq + self.altitude_sq)
        charged_j = np.where(self.charging, received_w * self.dt_s, 0.0)
        # Eq. (13) with both bounds: E(t+1) = max(0, min(E_max, E(t) - E_cs + E_cg)).
        updated = np.maximum(np.minimum(self.energies_j - uav_energy_j + charged_j, self.capacity_j), 0.0)
        self.energies_j = np.where(flying, updated, self.energies_j)
        slot_energy_j = _sequential_sum(uav_energy_j)
        newly_grounded = flying & (self.energies_j <= 0.0)
        self.grounded = self.grounded | newly_grounded
        self.charging = self.charging & ~newly_grounded
        self.total_bits += slot_bits
        self.total_energy_j += slot_energy_j

        # Constraint violations, counted per UAV (r_p is their sum).
        below_min = self.energies_j < self.min_energy_j
        violations = {
            "below_min_energy": int(below_min.sum()),
            "boundary": int(boundary.sum()),
            "grounded": int(self.grounded.sum()),
        }

        # Reward parts of Section III-E.
        jain = jain_index(self.throughput_bits)
        if c["fairness_reward"] == "running":
            fairness, fairness_scale = jain, 1.0  # r_F = J_t
        else:
            t_max = float(c["episode_slots"])
            fairness, fairness_scale = t_max * (jain - self.last_jain), t_max  # r_F = T_max (J_t - J_{t-1})
        self.last_jain = jain
        parts = {
            "efficiency": efficiency(slot_bits, slot_energy_j) / self.eps_max,
            "fairness": fairness,
            "penalty": float(violations["below_min_energy"] + violations["boundary"] + violations["grounded"]),
        }
        reward = self._weighted(parts["efficiency"], parts["fairness"], parts["penalty"])

        own_violations = below_min.astype(np.int64) + boundary + self.grounded
        uav_parts = self._uav_reward_parts(
            links, link_bits, active, throughput_before, uav_energy_j, own_violations, jain, fairness_scale
        )
        uav_rewards = self._weighted(uav_parts["efficiency"], uav_parts["fairness"], uav_parts["penalty"])

        info = {
            "slot": self.slot,
            "speeds_mps": speeds,
            "boundary_clipped": boundary,
            "links": links.records(),
            "slot_bits": slot_bits,
            "slot_energy_j": slot_energy_j,
            "violations": violations,
            "kpis": self.kpis(jain),
            "reward_parts": parts,
            "uav_reward_parts": [
                {"efficiency": e, "fairness": f, "penalty": p}
                for e, f, p in zip(
                    uav_parts["efficiency"].tolist(), uav_parts["fairness"].tolist(), uav_parts["penalty"].tolist()
                )
            ],
            "uav_rewards": uav_rewards,
        }
        self.slot += 1
        info["done"] = self.done
        return self.observation(), float(reward), info

    def _weighted(self, eff, fair, penalty):
        """r = w_E r_E + w_F r_F + w_p r_p (``RewardParts::total``)."""
        c = self.config
        return c["weight_efficiency"] * eff + c["weight_fairness"] * fair + c["penalty_weight"] * penalty

    def _move(self, action: np.ndarray, flying: np.ndarray):
        """Eqs. (16)-(17): moves every flying UAV; returns (speeds m/s, clipped at the border?).

        Each action component is clipped to [-1, 1] and scaled by V_max; the velocity is norm-clipped
        to V_max, flown for dt_m, and the position clipped to [0, L]^2. The speed is the actual
        displacement over dt_m (what propulsion is charged for).
        """
        v_max, dt_m = self.max_speed_mps, self.dt_m
        velocity = np.clip(action, -1.0, 1.0) * v_max
        norm = np.hypot(velocity[:, 0], velocity[:, 1])
        # V_max / max(|v|, V_max) is exactly 1 when |v| <= V_max, so only faster moves are scaled.
        velocity = velocity * (v_max / np.maximum(norm, v_max))[:, None]
        start = self.uav_positions
        target = start + velocity * dt_m
        inside = np.clip(target, 0.0, self.side_m)
        new = np.where(flying[:, None], inside, start)
        moved = new - start
        self.uav_positions = new
        # The observation's velocity features: the move over the longest one, (dx, dy) / (V_max dt_m).
        self.velocities = moved / (v_max * dt_m)
        speeds = np.where(flying, np.minimum(np.hypot(moved[:, 0], moved[:, 1]) / dt_m, v_max), 0.0)
        boundary = flying & np.any(inside != target, axis=1)
        return speeds, boundary

    def _nearest_station_sq(self, uavs: np.ndarray) -> np.ndarray:
        """Squared horizontal distance from each UAV to its nearest station, m^2."""
        d = self.stations[None, :, :] - uavs[:, None, :]
        return (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]).min(axis=1)

    def _associate(self, uavs: np.ndarray, active: np.ndarray) -> _Links:
        """User association under eqs. (5)-(7) (``association::Associator::associate``).

        Every pair of an active UAV and a user within R_cov (3-D, eq. 7) is ranked by SNR, best
        first, ties by (UAV index, user index); since the SNR falls strictly with the horizontal
        distance, that is ascending squared distance. The list is walked once: a pair is assigned
        when its user is still unserved (eq. 5) and its UAV has a free subchannel (eq. 6), the
        UAV's next one. A user whose best UAV is full thereby falls to its next-best (backfilling).
        The channel is evaluated only for the assigned pairs.
        """
        dx = self.users[None, :, 0] - uavs[:, None, 0]
        dy = self.users[None, :, 1] - uavs[:, None, 1]
        d_sq = dx * dx + dy * dy  # (K, N)
        in_range = (d_sq <= self.footprint_sq) & active[:, None]
        cand_uav, cand_user = np.nonzero(in_range)  # in (UAV, user) order
        cand_d_sq = d_sq[cand_uav, cand_user]
        order = np.argsort(cand_d_sq, kind="stable")  # stable: ties stay in (UAV, user) order

        num_sub = self.num_subchannels
        capacity = int(active.sum()) * num_sub
        served = [False] * self.num_users
        used = [0] * self.num_uavs
        picked, subchannels = [], []
        for idx, k, j in zip(order.tolist(), cand_uav[order].tolist(), cand_user[order].tolist()):
            if len(picked) == capacity:
                break
            if served[j] or used[k] == num_sub:
                continue
            picked.append(idx)
            subchannels.append(used[k])
            served[j] = True
            used[k] += 1

        picked = np.array(picked, dtype=np.int64)
        snr = self.channel.snr(np.sqrt(cand_d_sq[picked]))
        return _Links(
            uav=cand_uav[picked],
            subchannel=np.array(subchannels, dtype=np.int64),
            user=cand_user[picked],
            snr=snr,
            rate_bps=self.channel.rate_bps(snr),
        )

    def _uav_reward_parts(self, links, link_bits, active, before, uav_energy_j, own_violations, jain, fairness_scale):
        """Each UAV's difference reward parts (``kpi::uav_reward_parts``; not in the paper)::

            r_F,k = s (J(Theta) - J(Theta_-k))     s = T_max for the increment, 1 for the running index
            r_E,k = eff(b, e) / eps_max - eff(b_-k, e - e_k) / eps_max
            r_p,k = UAV k's own violations

        Theta_-k is the throughput before the slot plus what the slot delivers without k: the other
        UAVs' links as they were (``keep-links``), or the association solved again without k
        (``reassociate``). b_-k is those deliveries' bits, e_k UAV k's propulsion energy. ``jain``
        is J(Theta) after the slot.
        """
        k_count = self.num_uavs
        slot_bits = _sequential_sum(link_bits)
        slot_energy = _sequential_sum(uav_energy_j)
        r_e = efficiency(slot_bits, slot_energy) / self.eps_max
        without = np.repeat(before[None, :], k_count, axis=0)  # Theta_-k, row k
        if self.config["difference_reward"] == "keep-links":
            # Without k, the others keep their links: k's own links deliver 0 (x + 0.0 == x).
            others = links.uav[None, :] != np.arange(k_count)[:, None]  # (K, links)
            other_bits = np.where(others, link_bits[None, :], 0.0)
            without[:, links.user] += other_bits
            others_bits = _sequential_sum(other_bits)
        else:
            others_bits = np.zeros(k_count)
            for k in range(k_count):
                all_but_k = active.copy()
                all_but_k[k] = False
                re = self._associate(self.uav_positions, all_but_k)
                re_bits = re.rate_bps * self.dt_s
                without[k, re.user] += re_bits
                others_bits[k] = _sequential_sum(re_bits)
        fairness = fairness_scale * (jain - jain_index(without))
        not_k = np.arange(k_count)[None, :] != np.arange(k_count)[:, None]
        others_energy = _sequential_sum(np.where(not_k, uav_energy_j[None, :], 0.0))
        r_e_without = efficiency(others_bits, others_energy) / self.eps_max
        return {
            "efficiency": r_e - r_e_without,
            "fairness": np.asarray(fairness, dtype=np.float64).reshape(k_count),
            "penalty": own_violations.astype(np.float64),
        }

    def kpis(self, fairness: float | None = None) -> dict[str, float]:
        """The episode's running KPIs (``Kpis::compute``): eqs. (18)-(21) and the composite of eq. (14).
        ``fairness``, when given, is Jain's index of the current throughput, already computed."""
        c = self.config
        eff = efficiency(self.total_bits, self.total_energy_j)
        norm = eff / self.eps_max
        if fairness is None:
            fairness = jain_index(self.throughput_bits)
        return {
            "efficiency_bit_per_j": eff,
            "efficiency_norm": norm,
            "fairness": fairness,
            "composite": c["weight_fairness"] * fairness + c["weight_efficiency"] * norm,
        }

    # ------------------------------------------------------------ observation

    def _precompute_observation(self) -> None:
        """The static parts of the observation (``ObservationBuilder::new``): each user's Gaussian
        stamp weights per axis, the stations' layer of channel 1, and the static node rows."""
        c = self.config
        cells = int(c["image_cells"])
        cell_m = self.side_m / cells
        sigma = float(c["image_user_sigma_m"])
        cutoff = 3.0 * sigma
        self.cells, self.cell_m = cells, cell_m
        # A 3-sigma window never spans more than the grid.
        window = min(math.ceil(2.0 * cutoff / cell_m) + 2, cells)
        centres = (np.arange(cells) + 0.5) * cell_m
        weights, spans = [], []
        for axis in range(2):
            p = self.users[:, axis]
            # The cells whose centre lies within 3 sigma of the user along this axis.
            lo = np.maximum(np.ceil((p - cutoff) / cell_m - 0.5), 0.0)
            hi = np.clip(np.floor((p + cutoff) / cell_m - 0.5), -1.0, cells - 1.0)
            count = np.clip(hi + 1.0 - lo, 0.0, float(window))
            cell = np.arange(cells)[None, :]
            in_window = (cell >= lo[:, None]) & (cell < (lo + count)[:, None])
            d = centres[None, :] - p[:, None]
            w = np.exp(-d * d / (2.0 * sigma * sigma)).astype(np.float32)
            weights.append(np.where(in_window, w, np.float32(0.0)))
            spans.append(np.stack([lo, lo + count], axis=1).astype(np.int64))
        # (N, S) float32: user j's weight per column (x) and per row (y); zero outside its window.
        self._stamp_x, self._stamp_y = weights
        self._stamp_x64 = self._stamp_x.astype(np.float64)
        self._stamp_y64 = self._stamp_y.astype(np.float64)
        # Per user: first and end column, first and end row of its window.
        self._stamp_span = np.concatenate(spans, axis=1).tolist()

        station_layer = np.zeros(cells * cells, dtype=np.float32)
        index, value = self._splat_terms(self.stations, 0.5)
        np.add.at(station_layer, index, value)
        self._station_layer = station_layer

        k, n, m = self.num_uavs, self.num_users, self.num_stations
        self.node_dim = NODE_FEATURES + (VELOCITY_FEATURES if c["uav_velocity_features"] else 0)
        x = np.zeros((k + n + m, self.node_dim), dtype=np.float32)
        x[:k, 0] = 1.0
        x[:k, 5] = np.float32(self.altitude_m / 100.0)
        x[k : k + n, 1] = 1.0
        x[k : k + n, 3:5] = (self.users / self.side_m).astype(np.float32)
        x[k + n :, 2] = 1.0
        x[k + n :, 3:5] = (self.stations / self.side_m).astype(np.float32)
        self._node_template = x
        # Graph edges' possible targets: the users, then the stations; range per target.
        self._targets = np.concatenate([self.users, self.stations])
        self._target_range_sq = np.concatenate(
            [np.full(n, self.footprint_sq), np.full(m, self.charging_radius_sq)]
        )
        self._self_loops = np.arange(k + n + m, dtype=np.int64)

    def _bilinear(self, x: np.ndarray):
        """Bilinear weights of coordinates ``x`` (m) over the cell centres: (first cell, second cell,
        float32 weight of the first), indices clamped to the grid (``observation::bilinear``)."""
        f = x / self.cell_m - 0.5
        i0 = np.floor(f)
        t = f - i0
        last = float(self.cells - 1)
        first = np.clip(i0, 0.0, last).astype(np.int64)
        second = np.clip(i0 + 1.0, 0.0, last).astype(np.int64)
        return first, second, (1.0 - t).astype(np.float32)

    def _splat_terms(self, points: np.ndarray, value: float):
        """Flat cell indices and float32 masses that split ``value`` at each of ``points`` over its
        4 nearest cell centres, point by point, in ``observation::splat``'s order."""
        c0, c1, wc = self._bilinear(points[:, 0])
        r0, r1, wr = self._bilinear(points[:, 1])
        s = self.cells
        v, one = np.float32(value), np.float32(1.0)
        index = np.stack([r0 * s + c0, r0 * s + c1, r1 * s + c0, r1 * s + c1], axis=1).ravel()
        mass = np.stack(
            [v * wr * wc, v * wr * (one - wc), v * (one - wr) * wc, v * (one - wr) * (one - wc)], axis=1
        ).ravel()
        return index, mass

    def observation(self) -> dict[str, Any]:
        """The observation of the current state: ``{"image": (2, S, S) float32, "graph": {"x": (nodes,
        F) float32, "edge_index": (2, E) int64 (row 0 source, row 1 destination), "edge_attr": (E, 3)
        float32}}``, as ``observation.rs`` builds it."""
        return {"image": self._image(), "graph": self._graph()}

    def _priorities(self) -> np.ndarray:
        """Users' image weights w_j = 1 - Theta_j / max_i Theta_i (all 1 before anyone is served), float32."""
        theta = self.throughput_bits
        max_theta = max(float(theta.max()), 0.0)
        if max_theta > 0.0:
            return (1.0 - theta / max_theta).astype(np.float32)
        return np.ones(self.num_users, dtype=np.float32)

    def _image(self) -> np.ndarray:
        """The 2 x S x S image (docs/ARCHITECTURE.md "Observations"); row r covers y, column x.

        Channel 0, the user map: sum_j w_j exp(-|c - p_j|^2 / (2 sigma^2)) at each cell centre c,
        cut off beyond 3 sigma along each axis; the Gaussian is separable, so the map is
        sum_j w_j wy_j wx_j^T, one matrix product of the per-axis stamps.
        Channel 1, the entity map: stations 0.5 and UAVs 1.0 (grounded ones too), each split
        bilinearly over its 4 nearest cell centres (clamped at the border, so no mass is lost).
        """
        s = self.cells
        priority = self._priorities()
        if self.exact_image:
            user_map = self._user_map_sequential(priority)
        else:
            user_map = ((self._stamp_y64 * priority.astype(np.float64)[:, None]).T @ self._stamp_x64).astype(
                np.float32
            )
        entity = self._station_layer.copy()
        index, mass = self._splat_terms(self.uav_positions, 1.0)
        np.add.at(entity, index, mass)  # unbuffered: in order, like the Rust loop
        return np.stack([user_map, entity.reshape(s, s)])

    def _user_map_sequential(self, priority: np.ndarray) -> np.ndarray:
        """Channel 0 accumulated user after user in float32: ``(w_j wy) wx`` added to each cell of
        the user's window, as ``ObservationBuilder::render_image`` does."""
        s = self.cells
        user_map = np.zeros((s, s), dtype=np.float32)
        for j, (c0, c1, r0, r1) in enumerate(self._stamp_span):
            if priority[j] <= 0.0 or c0 >= c1 or r0 >= r1:
                continue
            a = priority[j] * self._stamp_y[j, r0:r1]
            user_map[r0:r1, c0:c1] += a[:, None] * self._stamp_x[j, None, c0:c1]
        return user_map

    def _graph(self) -> dict[str, np.ndarray]:
        """The graph (docs/ARCHITECTURE.md "Observations").

        Nodes: UAVs 0..K ``[1, 0, 0, x/L, y/L, h/100 m, E/E_max, C_k]``, users K..K+N
        ``[0, 1, 0, x/L, y/L, Theta_j/Theta_ref, 0, 0]`` (Theta_ref = max(mean Theta, floor)),
        stations K+N..K+N+M ``[0, 0, 1, x/L, y/L, 0, 0, 0]``; with ``uav_velocity_features`` two
        more, a UAV's last move ``(dx, dy) / (V_max dt_m)`` and zeros for the others.
        Edges: one self-loop per node in node order, then per UAV both directions (UAV -> node,
        node -> UAV) to each user within R_cov (3-D) and then each station within R_cg
        (horizontal). Edge features (eq. 22 over L): ``[(x_dst - x_src)/L, (y_dst - y_src)/L, d/L]``,
        d horizontal; zeros on self-loops.
        """
        k, n = self.num_uavs, self.num_users
        side = self.side_m
        q = self.uav_positions
        x = self._node_template.copy()
        x[:k, 3:5] = (q / side).astype(np.float32)
        x[:k, 6] = (self.energies_j / self.capacity_j).astype(np.float32)
        x[:k, 7] = self.charging.astype(np.float32)
        theta = self.throughput_bits
        theta_ref = max(_sequential_sum(theta) / float(max(n, 1)), float(self.config["throughput_ref_floor_bits"]))
        x[k : k + n, 5] = (theta / theta_ref).astype(np.float32)
        if self.node_dim > NODE_FEATURES:
            x[:k, NODE_FEATURES:] = self.velocities.astype(np.float32)

        # UAV -> target pairs within range, UAV by UAV, users before stations (row-major order).
        dx = self._targets[None, :, 0] - q[:, None, 0]
        dy = self._targets[None, :, 1] - q[:, None, 1]
        d_sq = dx * dx + dy * dy
        uav, target = np.nonzero(d_sq <= self._target_range_sq[None, :])
        node = target + k
        fx = (dx[uav, target] / side).astype(np.float32)
        fy = (dy[uav, target] / side).astype(np.float32)
        fd = (np.sqrt(d_sq[uav, target]) / side).astype(np.float32)
        # Each pair gives two edges in a row: UAV -> node, then node -> UAV (features negated).
        src = np.concatenate([self._self_loops, np.stack([uav, node], axis=1).ravel()])
        dst = np.concatenate([self._self_loops, np.stack([node, uav], axis=1).ravel()])
        pair_attr = np.stack([np.stack([fx, fy, fd], axis=1), np.stack([-fx, -fy, fd], axis=1)], axis=1)
        edge_attr = np.concatenate(
            [np.zeros((len(self._self_loops), EDGE_FEATURES), dtype=np.float32), pair_attr.reshape(-1, EDGE_FEATURES)]
        )
        edge_index = np.stack([src, dst]).astype(np.int64)
        return {"x": x, "edge_index": edge_index, "edge_attr": edge_attr}
