"""PyTorch + numpy reference of one PPO training loop at the `quick` preset's settings.

What it is: the training-throughput counterpart of `bench/torch_reference.py`. It runs full PPO
updates of the workload that `mmdegat bench --training --preset quick --model M --actors 4` times
(src/cli/bench.rs, `training`): the same environment, network sizes and PPO settings, written from
scratch in numpy (the simulator) and plain PyTorch (the network and the update; no
torch_geometric, the graph layers use index_add_ and scatter_reduce). It reproduces the workload,
not the random numbers: numpy's and torch's generators replace the crate's ChaCha8 streams.

Install:  pip install -r bench/requirements.txt   (torch >= 1.12, the CPU build, and numpy)
Run:      python bench/torch_training.py [--model mm-degat] [--actors 4] [--updates 5] [--warmup 1]
                                         [--threads 2] [--seed 0]
          python bench/torch_training.py --check     (the self-checks, listed at the end of this text)

It prints one JSON line on stdout, like the Rust one: model, preset, actors, threads, updates,
env_steps (of the timed updates), env_steps_per_s, inference_s, env_s, rollout_s (= inference_s +
env_s), update_s, other_s (see "Timing"), params and impl (the torch version). On stderr: the
parameter count, edges per graph, and per update the losses, approximate KL, clip fraction and
gradient norm (finite, or it stops) and the last episode's composite score. `--warmup` updates
(default 1) run first and are not timed. Compare with `mmdegat bench --training --preset quick
--model M --actors 4 --updates U --threads T` on the same machine (docs/PERFORMANCE.md, "Current figures").

What each part mirrors (the quick preset: `experiment::presets::ReproPreset::Quick` in
src/experiment/presets.rs, scenario k4n100 with `episode_slots` 50 and `image_cells` 16):
- Scenario constants: src/env/config.rs (`ScenarioConfig::default`): K = 4 UAVs, N = 100 users,
  M = 4 stations at the quarter points of a 1000 m square, h = 100 m, R_cov = 350 m (3-D),
  R_cg = 80 m, V_max = 20 m/s, dt = dt_m + dt_s = 10 + 10 s, E_max = 500 kJ, E_min = 0.2 E_max,
  w_E = w_F = 0.5, w_p = -0.1, fairness reward "increment", T_max = 50 (quick).
- Episode layout: src/env/scenario.rs: 4 hotspot centres uniform in [100, 900]^2, round(0.7 N)
  users each around a uniformly chosen hotspot (sigma 60 m, clipped to the area), the rest
  uniform; UAVs start uniform in the area with full batteries.
- Step: src/env/sim.rs (`Env::step`): each UAV's action clipped to [-1, 1], times V_max, the
  velocity norm-clipped to V_max, applied for dt_m, the position clipped to the area (a boundary
  violation when clipped); grounded UAVs do nothing; charging when within R_cg of a station;
  charging and grounded UAVs serve nobody; then energy, violations, KPIs, reward.
- Channel: src/env/channel.rs, eqs. (1)-(4): LoS sigmoid, mixed path-loss exponent, SNR per
  subchannel (1 W over 10 subchannels, 2 GHz, -174 dBm/Hz, 1 MHz), rate B log2(1 + gamma SNR),
  gamma = -8.2 dB.
- Association: src/env/association.rs: all in-range (UAV, user) pairs of active UAVs ranked by
  distance (= by SNR), ties by (UAV, user), walked once; a pair is taken when its user is unserved
  and its UAV has one of its 10 subchannels free (so a full UAV's users backfill to their next-best).
- Energy: src/env/energy.rs: Zeng et al.'s rotary-wing power (eq. 8 with the nested square root),
  E_cs = P(v) dt_m + P(0) dt_s, calibrated charging P_cg0 (h / d)^2 with P_cg0 = 5 kW, battery
  clipped to [0, E_max]; a UAV at 0 is grounded for good.
- KPIs and reward: src/env/kpi.rs: Jain's index (0 before anyone is served), efficiency over
  eps_max = N_s R(0) dt_s / (P(0) dt), r = w_E r_E + w_F T_max (J_t - J_{t-1}) + w_p r_p, with r_p
  the count of (UAVs below E_min) + (boundary clips) + (grounded UAVs).
- Observation: src/env/observation.rs: the 2 x 16 x 16 image (channel 0: per-user Gaussian stamps,
  sigma 30 m cut at 3 sigma per axis, weighted by priority 1 - Theta_j / max Theta; channel 1:
  stations 0.5 and UAVs 1.0 split bilinearly over the 4 nearest cell centres) and the graph (108
  nodes of 8 features; self-loops first, then per UAV both directions to every user within R_cov
  and every station within R_cg; edge features [dx/L, dy/L, d/L]).
- Network: `experiment::presets::tiny_model(kind, 4)` (src/experiment/presets.rs) built as
  src/nn/model.rs does: CNN (src/nn/conv.rs; 2->4 k5 s2 p2, 4->8 k3 s2 p1, 8->8 k3 s2 p1, ReLU,
  Linear 32->32, ReLU; 2x2 = 4 image tokens of 8), DEGAT x2 (src/nn/degat.rs, eq. 23, 16 wide,
  2 heads, ELU), attention pooling (src/nn/pool.rs) and a ReLU projection to 32, cross-attention
  both ways (src/nn/attention.rs, nn.MultiheadAttention semantics, 2 heads), gated fusion
  (src/nn/fusion.rs), GCN x2 and mean pooling for gcn-ppo (src/nn/gcn.rs), the per-UAV actor
  [UAV k's embedding || f_fused || one-hot k] -> 32 -> tanh -> 2, tanh-bounded mean, and the
  critic 32 -> 32 -> tanh -> 1 (src/nn/heads.rs); orthogonal initialisation with the crate's gains
  (src/nn/init.rs). Parameter counts equal the Rust models' (12905 / 4743 / 4619 / 3819 for
  mm-degat / cnn-ppo / degat-ppo / gcn-ppo, as in the quick runs' checkpoints).
- PPO: `experiment::presets::learning_ppo()` and src/rl/: 4 actors with one environment each,
  50-step rollouts (one quick episode) with one batched forward of all actors per step
  (rollout.rs), node features normalised by frozen running statistics, clipped to +-10, merged
  after the rollout, and rewards divided by the running std of each actor's discounted return,
  clipped to +-10 (normalize.rs), GAE gamma 0.99 lambda 0.95 bootstrapped at the truncation
  (gae.rs, update.rs), then 10 epochs in which every actor shuffles its own 50 steps into
  minibatches of 16 (16, 16, 16, 2), and at each minibatch index the gradient of the mean of the
  actors' PPO losses (clip 0.2, value coef 0.5, no entropy bonus, advantages normalised per
  actor minibatch with the population std) is clipped to a global norm of 0.5 and applied by one
  Adam step at lr 3e-4 (update.rs `sync_epochs`, ppo.rs). The log-std is not learned: it falls
  linearly from 0 at the first update to -1 at the last (trainer.rs `set_log_std`), here over
  warm-up + timed updates.

Timing, as src/rl/rollout.rs and update.rs count it: inference_s is every policy forward of the
rollout (building the batch, sampling, log-probabilities, the bootstrap values), env_s every
environment step with its observation and node normalisation, update_s the PPO epochs (minibatch
assembly, forward, backward, clipping, Adam). The Rust bench's rate is env_steps / (inference_s +
env_s + update_s), and so is this one's; what neither times (episode resets after the rollout,
reward scaling, the statistics merge, GAE) is reported here as other_s, outside the rate.

Known differences from the Rust implementation (the workload is the same; these are how):
- The actors' environments step one after another in this one process; the Rust sync mode steps
  them in parallel on its rayon threads, and computes the actors' minibatch gradients in parallel
  and averages them. Here one backward of the mean of the actors' minibatch losses on one batch of
  all their minibatches (4 x 16 states, then 4 x 2) gives that same averaged gradient. Threads are
  torch's intra-op threads (--threads); numpy runs single-threaded.
- Random numbers: numpy / torch generators instead of ChaCha8 with Box-Muller; the same
  distributions, different draws (so different layouts, actions and shuffles than the crate's).
- The Rust bench has no warm-up: it times all its --updates updates, the first included, and its
  log-std falls from 0 to -1 over them. Here --warmup updates run untimed first and the log-std
  falls over warm-up + timed updates; env_steps counts the timed updates only.
- The DEGAT layer applies its weight block-wise, z_ij = (W_i h_i + b) + W_j h_j + W_e e_ij, as the
  Rust does (each node multiplied once per layer), instead of on the concatenation per edge; the
  softmax over a node's incoming edges subtracts a detached maximum. The same function.
- Pooling reshapes to [B, 108, d] (every graph has K + N + M nodes) instead of indexing nodes by
  graph; the same function.
- The cross-attentions are nn.MultiheadAttention (projecting every token), where the Rust
  reassociates the products; the same function, more work here at these sizes.
- The 3-sigma image stamps and the association distances are computed densely with numpy (all
  users against all cells and UAVs); the association walk is a Python loop over the sorted
  in-range pairs. Same results as the Rust's windowed loops (checked by --check).
- The scheduled log-std is a parameter without gradient left out of Adam; the Rust keeps it in
  Adam with a zero gradient, which never moves it. Actions are not checked for NaN before a step.
- Orthogonal initialisation is torch's (QR), the Rust's Gram-Schmidt; the same distribution.
- The network computes in float32 as the Rust does; the environment in float64, observations
  stored in float32, as there.

Self-checks (--check): Jain's index (1 for equal throughputs, 0 before service, 1/N for one
user); the channel's, propulsion's and eps_max's reference values of the Rust tests; over an
episode of random actions, that the graph's edges are exactly the distance rules (self-loops
first, edge features), the entity map's mass, the user map against the direct formula, and the
association's constraints and backfilling; per model, the parameter count against the Rust
model's and the output shapes, a mean inside (-1, 1) and a gate that sums to 1.
"""
import argparse, json, math, sys, time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


# ----------------------------------------------------------------------------------------------
# Scenario (src/env/config.rs defaults; quick preset: episode_slots 50, image_cells 16)
# ----------------------------------------------------------------------------------------------

class Config:
    L = 1000.0
    K, N = 4, 100
    STATIONS = np.array([[250.0, 250.0], [750.0, 250.0], [250.0, 750.0], [750.0, 750.0]])
    H = 100.0
    R_COV = 350.0
    V_MAX = 20.0
    R_CG = 80.0
    E_MIN_FRAC = 0.2
    DT, DT_M, DT_S = 20.0, 10.0, 10.0
    T_MAX = 50                      # quick preset (Table I: 500)
    W_F, W_E, W_P = 0.5, 0.5, -0.1
    P0, PI_, U_TIP, V0 = 79.86, 88.63, 120.0, 4.03
    D0, RHO, SOLIDITY, DISC = 0.6, 1.225, 0.05, 0.503
    LOS_A, LOS_B, ALPHA_LOS, ALPHA_NLOS = 9.61, 0.16, 2.0, 3.5
    FC, P_TX, NS, G_T, G_R = 2.0e9, 1.0, 10, 1.0, 1.0
    N0_DBM_HZ, BW, GAP_DB = -174.0, 1.0e6, -8.2
    E_MAX = 500.0e3
    P_CG0 = 5.0e3
    CELLS = 16                      # quick preset (Table I / spec: 64)
    IMG_SIGMA = 30.0
    THETA_FLOOR = 1.0e6
    HOTSPOTS, HOT_SIGMA, HOT_FRAC, HOT_MARGIN = 4, 60.0, 0.7, 100.0


C = Config
M = len(C.STATIONS)
NODES = C.K + C.N + M
NODE_DIM, EDGE_DIM = 8, 3
FOOTPRINT_SQ = C.R_COV ** 2 - C.H ** 2          # horizontal range of eq. (7), m^2
CHARGE_SQ = C.R_CG ** 2
E_MIN = C.E_MIN_FRAC * C.E_MAX

# Channel constants (src/env/channel.rs `Channel::new`).
_WAVELENGTH = 299_792_458.0 / C.FC
_BETA0 = (_WAVELENGTH / (4.0 * math.pi)) ** 2
_NOISE_W_HZ = 10.0 ** (C.N0_DBM_HZ / 10.0) * 1e-3
SNR_NUM = (C.P_TX / C.NS) * C.G_T * C.G_R * _BETA0 / (_NOISE_W_HZ * C.BW)
GAP = 10.0 ** (C.GAP_DB / 10.0)


def snr(horizontal_m):
    """Eqs. (1)-(3): SNR at horizontal distance d (array), UAV at altitude h."""
    deg = np.degrees(np.arctan2(C.H, horizontal_m))
    p_los = 1.0 / (1.0 + C.LOS_A * np.exp(-C.LOS_B * (deg - C.LOS_A)))
    alpha = p_los * C.ALPHA_LOS + (1.0 - p_los) * C.ALPHA_NLOS
    return SNR_NUM * np.exp(-0.5 * alpha * np.log(horizontal_m * horizontal_m + C.H * C.H))


def rate_bps(s):
    """Eq. (4)."""
    return C.BW * np.log2(1.0 + GAP * s)


def power_w(v):
    """Eq. (8), corrected (src/env/energy.rs `Propulsion::power_w`)."""
    v_sq = v * v
    x = v_sq / (2.0 * C.V0 ** 2)
    induced = np.sqrt(1.0 / (np.sqrt(1.0 + x * x) + x))
    parasite = 0.5 * C.D0 * C.RHO * C.SOLIDITY * C.DISC
    return C.P0 * (1.0 + 3.0 * v_sq / C.U_TIP ** 2) + C.PI_ * induced + parasite * v_sq * v


HOVER_W = C.P0 + C.PI_
EPS_MAX = C.NS * float(rate_bps(snr(np.float64(0.0)))) * C.DT_S / (HOVER_W * C.DT)   # eq. (19)


def jain(theta):
    """Eq. (20); 0 when nobody has been served."""
    s, q = theta.sum(), (theta * theta).sum()
    return float(s * s / (len(theta) * q)) if q > 0 else 0.0


def bilinear(x, cell, cells):
    """Per coordinate: first cell, second cell, weight of the first (clamped), as observation.rs."""
    f = x / cell - 0.5
    i0 = np.floor(f)
    t = f - i0
    first = np.minimum(np.maximum(i0, 0), cells - 1).astype(np.int64)
    second = np.minimum(np.maximum(i0 + 1, 0), cells - 1).astype(np.int64)
    return first, second, 1.0 - t


def splat(layer, pts, value, cell, cells):
    """Adds `value` at each point, split over the 4 nearest cell centres (observation.rs `splat`)."""
    first, second, w = bilinear(pts, cell, cells)          # columns: x (cells), y (rows)
    c0, c1, wc, r0, r1, wr = first[:, 0], second[:, 0], w[:, 0], first[:, 1], second[:, 1], w[:, 1]
    idx = np.concatenate([r0 * cells + c0, r0 * cells + c1, r1 * cells + c0, r1 * cells + c1])
    w = value * np.concatenate([wr * wc, wr * (1 - wc), (1 - wr) * wc, (1 - wr) * (1 - wc)])
    layer += np.bincount(idx, w, minlength=cells * cells).reshape(cells, cells)


class Env:
    """One environment: src/env/sim.rs with scenario.rs, association.rs, energy.rs, kpi.rs, observation.rs."""

    def __init__(self):
        self.cell = C.L / C.CELLS
        self.centres = (np.arange(C.CELLS) + 0.5) * self.cell
        self.station_layer = np.zeros((C.CELLS, C.CELLS))
        splat(self.station_layer, C.STATIONS, 0.5, self.cell, C.CELLS)
        self.station_layer = self.station_layer.astype(np.float32)
        self.thresholds = np.concatenate([np.full(C.N, FOOTPRINT_SQ), np.full(M, CHARGE_SQ)])
        self.self_loops = np.arange(NODES)
        self.zeros_ea = np.zeros((NODES, EDGE_DIM), np.float32)

    # -- scenario.rs --
    def reset(self, seed):
        rng = np.random.default_rng([seed, 1])
        lo, hi = C.HOT_MARGIN, C.L - C.HOT_MARGIN
        hot = rng.uniform(lo, hi, size=(C.HOTSPOTS, 2))
        clustered = int(round(C.HOT_FRAC * C.N))
        pick = rng.integers(0, C.HOTSPOTS, size=clustered)
        near = np.clip(hot[pick] + C.HOT_SIGMA * rng.standard_normal((clustered, 2)), 0.0, C.L)
        uniform = rng.uniform(0.0, C.L, size=(C.N - clustered, 2))
        self.users = np.concatenate([near, uniform])
        self.targets = np.concatenate([self.users, C.STATIONS])        # users, then stations
        self.uavs = np.random.default_rng([seed, 2]).uniform(0.0, C.L, size=(C.K, 2))
        self.energy = np.full(C.K, C.E_MAX)
        self.charging = np.zeros(C.K, bool)
        self.grounded = np.zeros(C.K, bool)
        self.theta = np.zeros(C.N)
        self.last_jain = 0.0
        self.slot = 0
        self.total_bits = 0.0
        self.total_energy = 0.0
        # Observation builder's static part (observation.rs `ObservationBuilder::new`): each
        # user's Gaussian weights per axis, cut beyond 3 sigma (dense rows over the 16 cells).
        cutoff = 3.0 * C.IMG_SIGMA
        window = min(int(math.ceil(2 * cutoff / self.cell)) + 2, C.CELLS)
        idx = np.arange(C.CELLS)
        stamps = []
        for axis in range(2):
            p = self.users[:, axis:axis + 1]
            first = np.maximum(np.ceil((p - cutoff) / self.cell - 0.5), 0)
            last = np.minimum(np.floor((p + cutoff) / self.cell - 0.5), np.minimum(C.CELLS - 1, first + window - 1))
            d = self.centres[None, :] - p
            w = np.exp(-d * d / (2 * C.IMG_SIGMA ** 2)) * ((idx >= first) & (idx <= last))
            stamps.append(w.astype(np.float32))
        self.wx, self.wy = stamps
        nodes = np.zeros((NODES, NODE_DIM), np.float32)
        nodes[:C.K, 0] = 1
        nodes[:C.K, 5] = C.H / 100.0
        nodes[C.K:C.K + C.N, 1] = 1
        nodes[C.K:C.K + C.N, 3:5] = self.users / C.L
        nodes[C.K + C.N:, 2] = 1
        nodes[C.K + C.N:, 3:5] = C.STATIONS / C.L
        self.node_template = nodes
        return self.observation(self.sq_distances())

    def sq_distances(self):
        """Squared horizontal distances [K, N + M] from every UAV to every user and station."""
        d = self.targets[None, :, :] - self.uavs[:, None, :]
        return (d * d).sum(-1), d

    # -- association.rs --
    def associate(self, d2_users, active):
        k_idx, j_idx = np.nonzero((d2_users <= FOOTPRINT_SQ) & active[:, None])
        d2 = d2_users[k_idx, j_idx]
        order = np.lexsort((j_idx, k_idx, d2))        # by distance, then UAV, then user
        capacity = int(active.sum()) * C.NS
        served = bytearray(C.N)
        used = [0] * C.K
        links_k, links_j, links_d2 = [], [], []
        for kk, jj, dd in zip(k_idx[order].tolist(), j_idx[order].tolist(), d2[order].tolist()):
            if len(links_j) == capacity:
                break
            if served[jj] or used[kk] == C.NS:
                continue
            served[jj] = 1
            used[kk] += 1
            links_k.append(kk)
            links_j.append(jj)
            links_d2.append(dd)
        self.links = (np.array(links_k, np.int64), np.array(links_j, np.int64))
        return self.links[1], np.array(links_d2)

    # -- sim.rs `Env::step` --
    def step(self, action):
        assert self.slot < C.T_MAX, "episode over"
        a = np.asarray(action, np.float64).reshape(C.K, 2)
        alive = ~self.grounded
        # Movement phase, eqs. (16)-(17).
        v = np.clip(a, -1.0, 1.0) * C.V_MAX
        norm = np.hypot(v[:, 0], v[:, 1])
        v *= np.where(norm > C.V_MAX, C.V_MAX / np.maximum(norm, 1e-300), 1.0)[:, None]
        q = self.uavs
        target = q + v * C.DT_M
        nxt = np.clip(target, 0.0, C.L)
        step = nxt - q
        speeds = np.where(alive, np.minimum(np.hypot(step[:, 0], step[:, 1]) / C.DT_M, C.V_MAX), 0.0)
        clipped = alive & (nxt != target).any(1)
        self.uavs = np.where(alive[:, None], nxt, q)
        # Service phase: charging and grounded UAVs serve nobody.
        d2, diff = self.sq_distances()
        station_sq = d2[:, C.N:].min(1)
        self.charging = alive & (station_sq <= CHARGE_SQ)
        active = alive & ~self.charging
        users, link_d2 = self.associate(d2[:, :C.N], active)
        bits = rate_bps(snr(np.sqrt(link_d2))) * C.DT_S
        self.theta[users] += bits
        slot_bits = float(bits.sum())
        # Energy, eqs. (9)-(13).
        used = np.where(alive, power_w(speeds) * C.DT_M + HOVER_W * C.DT_S, 0.0)
        charged = np.where(self.charging, C.P_CG0 * C.H ** 2 / (station_sq + C.H ** 2) * C.DT_S, 0.0)
        self.energy = np.where(alive, np.clip(self.energy - used + charged, 0.0, C.E_MAX), self.energy)
        slot_energy = float(used.sum())
        out = alive & (self.energy <= 0.0)
        self.grounded |= out
        self.charging &= ~out
        self.total_bits += slot_bits
        self.total_energy += slot_energy
        # Violations, KPIs (kpi.rs) and the reward.
        penalty = int((self.energy < E_MIN).sum()) + int(clipped.sum()) + int(self.grounded.sum())
        j = jain(self.theta)
        fairness = C.T_MAX * (j - self.last_jain)
        self.last_jain = j
        efficiency = (slot_bits / slot_energy if slot_energy > 0 else 0.0) / EPS_MAX
        reward = C.W_E * efficiency + C.W_F * fairness + C.W_P * penalty
        self.kpis = self.compute_kpis(j)
        self.slot += 1
        return self.observation((d2, diff)), reward, (efficiency, fairness, penalty), self.slot >= C.T_MAX

    def compute_kpis(self, fairness):
        eff = self.total_bits / self.total_energy if self.total_energy > 0 else 0.0
        return {"efficiency_norm": eff / EPS_MAX, "fairness": fairness,
                "composite": C.W_F * fairness + C.W_E * eff / EPS_MAX}

    # -- observation.rs `ObservationBuilder::build` --
    def observation(self, dists):
        d2, diff = dists
        # Image, channel 0: priority-weighted user stamps; channel 1: stations and UAVs.
        mx = self.theta.max()
        prio = (1.0 - self.theta / mx).astype(np.float32) if mx > 0 else np.ones(C.N, np.float32)
        img = np.empty((2, C.CELLS, C.CELLS), np.float32)
        img[0] = (self.wy * prio[:, None]).T @ self.wx
        ent = self.station_layer.astype(np.float64)
        splat(ent, self.uavs, 1.0, self.cell, C.CELLS)
        img[1] = ent
        # Graph nodes.
        x = self.node_template.copy()
        x[:C.K, 3:5] = self.uavs / C.L
        x[:C.K, 6] = self.energy / C.E_MAX
        x[:C.K, 7] = self.charging
        x[C.K:C.K + C.N, 5] = self.theta / max(self.theta.mean(), C.THETA_FLOOR)
        # Edges: self-loops, then per UAV both directions to users within R_cov, stations within R_cg.
        k_idx, t_idx = np.nonzero(d2 <= self.thresholds[None, :])
        b_idx = C.K + t_idx
        dxy = diff[k_idx, t_idx] / C.L
        dist = np.sqrt(d2[k_idx, t_idx]) / C.L
        src = np.concatenate([self.self_loops, np.stack([k_idx, b_idx], 1).ravel()])
        dst = np.concatenate([self.self_loops, np.stack([b_idx, k_idx], 1).ravel()])
        fwd = np.concatenate([dxy, dist[:, None]], 1)
        bwd = np.concatenate([-dxy, dist[:, None]], 1)
        ea = np.concatenate([self.zeros_ea, np.stack([fwd, bwd], 1).reshape(-1, EDGE_DIM).astype(np.float32)])
        return {"img": img, "x": x, "src": src, "dst": dst, "ea": ea}


# ----------------------------------------------------------------------------------------------
# Normalisation (src/rl/normalize.rs)
# ----------------------------------------------------------------------------------------------

class RunningMeanStd:
    def __init__(self, dim):
        self.count, self.mean, self.var = 0.0, np.zeros(dim), np.ones(dim)

    def update(self, rows):
        if len(rows) == 0:
            return
        n = float(len(rows))
        mean, var = rows.mean(0), rows.var(0)
        total = self.count + n
        delta = mean - self.mean
        m2 = self.var * self.count + var * n + delta * delta * self.count * n / total
        self.mean = self.mean + delta * n / total
        self.var = m2 / total
        self.count = total

    def normalize(self, x, clip=10.0):
        return np.clip((x - self.mean) / np.sqrt(self.var + 1e-8), -clip, clip).astype(np.float32)


class RewardScaler:
    def __init__(self, gamma):
        self.gamma, self.ret, self.stats = gamma, 0.0, RunningMeanStd(1)

    def scale_rollout(self, rewards, ends):
        returns = np.empty(len(rewards))
        for t, (r, end) in enumerate(zip(rewards, ends)):
            self.ret = self.ret * self.gamma + r
            returns[t] = self.ret
            if end:
                self.ret = 0.0
        self.stats.update(returns[:, None])
        return np.clip(rewards / math.sqrt(self.stats.var[0] + 1e-8), -10.0, 10.0)


# ----------------------------------------------------------------------------------------------
# Network: experiment::presets::tiny_model(kind, 4) as src/nn/model.rs builds it
# ----------------------------------------------------------------------------------------------

GRAPH_HIDDEN, GRAPH_HEADS, D_MODEL, ATTN_HEADS, HEAD_HIDDEN = 16, 2, 32, 2, 32
CNN_CHANNELS, CNN_OUT = (4, 8, 8), 32
SQRT2 = math.sqrt(2.0)


def linear(d_in, d_out, gain, bias=True):
    lin = nn.Linear(d_in, d_out, bias=bias)
    nn.init.orthogonal_(lin.weight, gain)
    if bias:
        nn.init.zeros_(lin.bias)
    return lin


def segment_softmax(score, index, num):
    """Softmax of score [E, H] over the entries sharing an index (a detached max for stability)."""
    idx = index[:, None].expand_as(score)
    mx = score.new_full((num, score.shape[1]), -1e30).scatter_reduce_(0, idx, score.detach(), "amax")
    e = (score - mx[index]).exp()
    den = score.new_zeros(num, score.shape[1]).index_add_(0, index, e)
    return e / den[index]


class DEGATLayer(nn.Module):
    """Eq. 23 (src/nn/degat.rs): z_ij = W [h_i || h_j || e_ij] + b, score = a . LeakyReLU_0.2(z_ij)
    per head, softmax over i's incoming edges, h_i' = ELU(sum_j alpha_ij z_ij)."""

    def __init__(self, d_in, d_out, heads):
        super().__init__()
        self.d_in, self.heads, self.dh = d_in, heads, d_out // heads
        self.W = linear(2 * d_in + EDGE_DIM, d_out, SQRT2)
        self.a = nn.Parameter(torch.randn(heads, self.dh) * 0.1)

    def forward(self, h, src, dst, ea):
        w, d, n = self.W.weight, self.d_in, h.shape[0]
        zi = F.linear(h, w[:, :d], self.W.bias)          # receiver block (+ b)
        zj = F.linear(h, w[:, d:2 * d])                 # sender block
        z = (zi[dst] + zj[src] + F.linear(ea, w[:, 2 * d:])).view(-1, self.heads, self.dh)
        score = (F.leaky_relu(z, 0.2) * self.a).sum(-1)
        alpha = segment_softmax(score, dst, n)
        out = z.new_zeros(n, self.heads, self.dh).index_add_(0, dst, alpha.unsqueeze(-1) * z)
        return F.elu(out.view(n, -1))


class GCNLayer(nn.Module):
    """src/nn/gcn.rs: h_i' = ReLU(sum over edges j -> i of (W h_j + b) / sqrt(deg_j deg_i))."""

    def __init__(self, d_in, d_out):
        super().__init__()
        self.lin = linear(d_in, d_out, SQRT2)

    def forward(self, h, src, dst, norm):
        hw = self.lin(h)
        return F.relu(torch.zeros_like(hw).index_add_(0, dst, norm * hw[src]))


class AttnPool(nn.Module):
    """src/nn/pool.rs: alpha = softmax over a graph's nodes of w . tanh(P h + b); sum alpha h."""

    def __init__(self, d):
        super().__init__()
        self.proj, self.score = linear(d, d, 1.0), linear(d, 1, 1.0, bias=False)

    def forward(self, h, batch):
        hb = h.view(batch, NODES, -1)
        a = torch.softmax(self.score(torch.tanh(self.proj(hb))), dim=1)
        return (a * hb).sum(1)


class CNN(nn.Module):
    """src/nn/conv.rs with channels [4, 8, 8] on 16x16: maps 8, 4, 2; f_img and 4 tokens of 8."""

    def __init__(self):
        super().__init__()
        a, b, c = CNN_CHANNELS
        self.convs = nn.ModuleList([nn.Conv2d(2, a, 5, 2, 2), nn.Conv2d(a, b, 3, 2, 1), nn.Conv2d(b, c, 3, 2, 1)])
        for conv in self.convs:
            nn.init.orthogonal_(conv.weight, SQRT2)
            nn.init.zeros_(conv.bias)
        side = C.CELLS
        for k, s, p in [(5, 2, 2), (3, 2, 1), (3, 2, 1)]:
            side = (side + 2 * p - k) // s + 1
        self.fc = linear(c * side * side, CNN_OUT, SQRT2)

    def forward(self, img):
        x = img
        for conv in self.convs:
            x = F.relu(conv(x))
        return F.relu(self.fc(x.flatten(1))), x.flatten(2).transpose(1, 2)


def cross_attention(d, kdim, heads):
    """src/nn/attention.rs: nn.MultiheadAttention semantics, orthogonal (gain 1) weights, zero biases."""
    mha = nn.MultiheadAttention(d, heads, batch_first=True, kdim=kdim, vdim=kdim)
    for w in (mha.q_proj_weight, mha.k_proj_weight, mha.v_proj_weight, mha.out_proj.weight):
        nn.init.orthogonal_(w, 1.0)
    nn.init.zeros_(mha.in_proj_bias)
    nn.init.zeros_(mha.out_proj.bias)
    return mha


def mlp(d_in, d_out, out_gain):
    return nn.Sequential(linear(d_in, HEAD_HIDDEN, SQRT2), nn.Tanh(), linear(HEAD_HIDDEN, d_out, out_gain))


class Net(nn.Module):
    def __init__(self, kind):
        super().__init__()
        self.kind = kind
        if kind in ("mm-degat", "cnn-ppo"):
            self.cnn = CNN()
        if kind in ("mm-degat", "degat-ppo"):
            self.g1 = DEGATLayer(NODE_DIM, GRAPH_HIDDEN, GRAPH_HEADS)
            self.g2 = DEGATLayer(GRAPH_HIDDEN, GRAPH_HIDDEN, GRAPH_HEADS)
            self.pool = AttnPool(GRAPH_HIDDEN)
        if kind == "gcn-ppo":
            self.g1, self.g2 = GCNLayer(NODE_DIM, GRAPH_HIDDEN), GCNLayer(GRAPH_HIDDEN, GRAPH_HIDDEN)
        if kind != "cnn-ppo":
            self.gproj = linear(GRAPH_HIDDEN, D_MODEL, SQRT2)
        if kind == "mm-degat":
            self.xattn_g = cross_attention(D_MODEL, CNN_CHANNELS[2], ATTN_HEADS)   # f_graph -> image tokens
            self.xattn_i = cross_attention(D_MODEL, GRAPH_HIDDEN, ATTN_HEADS)      # f_img -> node tokens
            self.ln_g, self.ln_i = nn.LayerNorm(D_MODEL), nn.LayerNorm(D_MODEL)
            self.gate = linear(2 * D_MODEL, 2, 1.0)
        d_uav = NODE_DIM if kind == "cnn-ppo" else GRAPH_HIDDEN
        self.actor = mlp(d_uav + D_MODEL + C.K, 2, 0.01)       # per-UAV head with the one-hot index
        self.critic = mlp(D_MODEL, 1, 1.0)
        self.log_std = nn.Parameter(torch.zeros(2 * C.K), requires_grad=False)   # scheduled
        self._onehot = {}

    def forward(self, img, x, src, dst, ea, batch):
        kind, gate = self.kind, None
        if kind == "cnn-ppo":
            f, _ = self.cnn(img)
            nodes = x
        elif kind == "gcn-ppo":
            deg = x.new_zeros(x.shape[0]).index_add_(0, dst, x.new_ones(dst.shape[0]))
            norm = (deg[src] * deg[dst]).rsqrt().unsqueeze(1)
            nodes = self.g2(self.g1(x, src, dst, norm), src, dst, norm)
            f = F.relu(self.gproj(nodes.view(batch, NODES, -1).mean(1)))
        else:
            nodes = self.g2(self.g1(x, src, dst, ea), src, dst, ea)
            f_graph = F.relu(self.gproj(self.pool(nodes, batch)))
            if kind == "degat-ppo":
                f = f_graph
            else:
                f_img, img_tokens = self.cnn(img)
                node_tokens = nodes.view(batch, NODES, GRAPH_HIDDEN)
                enh_g = self.xattn_g(f_graph[:, None], img_tokens, img_tokens, need_weights=False)[0][:, 0]
                enh_i = self.xattn_i(f_img[:, None], node_tokens, node_tokens, need_weights=False)[0][:, 0]
                fg, fi = self.ln_g(f_graph + enh_g), self.ln_i(f_img + enh_i)
                gate = torch.softmax(self.gate(torch.cat([fg, fi], 1)), 1)
                f = gate[:, :1] * fg + gate[:, 1:] * fi
        uavs = nodes.view(batch, NODES, -1)[:, :C.K].reshape(batch * C.K, -1)
        if batch not in self._onehot:
            self._onehot[batch] = torch.eye(C.K).repeat(batch, 1)
        inp = torch.cat([uavs, f.repeat_interleave(C.K, 0), self._onehot[batch]], 1)
        mean = torch.tanh(self.actor(inp).view(batch, 2 * C.K))
        return mean, self.critic(f).squeeze(1), gate


def batch_obs(obs):
    """A list of observations as one batch: images stacked, graphs as a disjoint union (src/rl/obs.rs)."""
    img = torch.from_numpy(np.stack([o["img"] for o in obs]))
    x = torch.from_numpy(np.concatenate([o["x"] for o in obs]))
    src = torch.from_numpy(np.concatenate([o["src"] + b * NODES for b, o in enumerate(obs)]))
    dst = torch.from_numpy(np.concatenate([o["dst"] + b * NODES for b, o in enumerate(obs)]))
    ea = torch.from_numpy(np.concatenate([o["ea"] for o in obs]))
    return img, x, src, dst, ea, len(obs)


def log_prob(mean, log_std, actions):
    """src/nn/heads.rs `gaussian_log_prob`: sum_k -0.5 ((a - mu) / sigma)^2 - log sigma - 0.5 ln 2 pi."""
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)).sum(1)


# ----------------------------------------------------------------------------------------------
# PPO (experiment::presets::learning_ppo, src/rl/)
# ----------------------------------------------------------------------------------------------

class PPO:
    LR, EPOCHS, MINIBATCH, CLIP, GAMMA, LAMBDA = 3e-4, 10, 16, 0.2, 0.99, 0.95
    MAX_GRAD_NORM, VALUE_COEF, ENTROPY_COEF = 0.5, 0.5, 0.0
    ROLLOUT_STEPS = 50
    INIT_LOG_STD, FINAL_LOG_STD = 0.0, -1.0


class Actor:
    """src/rl/rollout.rs `Actor`: an environment, its streams, its reward scaler."""

    def __init__(self, i, seed):
        self.env = Env()
        self.episode_rng = np.random.default_rng([seed, i, 0])
        self.action_rng = np.random.default_rng([seed, i, 1])
        self.shuffle_rng = np.random.default_rng([seed, i, 2])
        self.scaler = RewardScaler(PPO.GAMMA)
        self.episodes = []
        self.start_episode()

    def start_episode(self):
        self.obs = self.env.reset(int(self.episode_rng.integers(0, 2 ** 63)))
        self.ep_reward = 0.0


class Trainer:
    def __init__(self, kind, actors, seed, total_updates):
        torch.manual_seed(seed)
        self.net = Net(kind)
        self.opt = torch.optim.Adam([p for p in self.net.parameters() if p.requires_grad], lr=PPO.LR, eps=1e-8)
        self.actors = [Actor(i, seed) for i in range(actors)]
        self.obs_norm = RunningMeanStd(NODE_DIM)
        self.total_updates, self.update = total_updates, 0
        self.steps = PPO.ROLLOUT_STEPS

    def set_log_std(self):
        frac = self.update / max(max(self.total_updates, 2) - 1, 1)
        value = PPO.INIT_LOG_STD + (PPO.FINAL_LOG_STD - PPO.INIT_LOG_STD) * min(frac, 1.0)
        self.net.log_std.data.fill_(value)

    def normalize(self, obs):
        raw = obs["x"].astype(np.float64)
        obs["x"] = self.obs_norm.normalize(raw)
        return raw

    @torch.inference_mode()
    def act(self):
        img, x, src, dst, ea, b = batch_obs([a.obs for a in self.actors])
        mean, value, _ = self.net(img, x, src, dst, ea, b)
        log_std = self.net.log_std
        std = torch.exp(log_std).double().numpy()
        mu = mean.double().numpy()
        acts = np.stack([(mu[i] + std * a.action_rng.standard_normal(2 * C.K)) for i, a in enumerate(self.actors)])
        acts = acts.astype(np.float32)
        lp = log_prob(mean, log_std, torch.from_numpy(acts))
        return acts, lp.numpy(), value.numpy()

    @torch.inference_mode()
    def values(self):
        img, x, src, dst, ea, b = batch_obs([a.obs for a in self.actors])
        return self.net(img, x, src, dst, ea, b)[1].numpy()

    def collect(self, timing):
        """Steps 1-3 of src/rl/update.rs: rollout, normalisation, GAE."""
        self.set_log_std()
        n = len(self.actors)
        raw = [[] for _ in range(n)]
        for a, r in zip(self.actors, raw):
            if a.env.slot == 0:
                r.append(self.normalize(a.obs))
        traj = [dict(obs=[], act=[], logp=[], val=[], rew=[], end=[]) for _ in range(n)]
        for _ in range(self.steps):
            t0 = time.perf_counter()
            acts, logps, vals = self.act()
            t1 = time.perf_counter()
            for i, a in enumerate(self.actors):
                obs, reward, _, done = a.env.step(np.clip(acts[i], -1.0, 1.0))
                raw[i].append(self.normalize(obs))
                tr = traj[i]
                tr["obs"].append(a.obs)
                tr["act"].append(acts[i])
                tr["logp"].append(logps[i])
                tr["val"].append(vals[i])
                tr["rew"].append(reward)
                tr["end"].append(done)
                a.ep_reward += reward
                a.obs = obs
                if done:
                    a.episodes.append((a.ep_reward, a.env.kpis))
            timing["env_s"] += time.perf_counter() - t1
            timing["inference_s"] += t1 - t0
        t0 = time.perf_counter()
        bootstrap = self.values()
        t1 = time.perf_counter()
        timing["inference_s"] += t1 - t0
        # Untimed in the Rust bench as well: resets, reward scaling, statistics, GAE.
        for a in self.actors:
            if a.env.slot >= C.T_MAX:
                a.start_episode()
        for a, tr in zip(self.actors, traj):
            tr["rew"] = a.scaler.scale_rollout(np.array(tr["rew"]), tr["end"])
        self.obs_norm.update(np.concatenate([np.concatenate(r) for r in raw]))
        for tr, v_last in zip(traj, bootstrap):
            v = np.array(tr["val"], np.float64)
            nxt = np.append(v[1:], v_last)
            ends = np.array(tr["end"])
            ends[-1] = True
            adv = np.zeros(len(v))
            carry = 0.0
            for t in reversed(range(len(v))):
                delta = tr["rew"][t] + PPO.GAMMA * nxt[t] - v[t]
                carry = delta + (0.0 if ends[t] else PPO.GAMMA * PPO.LAMBDA * carry)
                adv[t] = carry
            tr["adv"], tr["ret"] = adv, adv + v
        timing["other_s"] += time.perf_counter() - t1
        return traj

    def learn(self, traj, timing):
        """Step 4 of src/rl/update.rs in sync mode (`sync_epochs`)."""
        t_start = time.perf_counter()
        lengths = {len(tr["obs"]) for tr in traj}
        assert len(lengths) == 1, "every actor collects the same number of steps"
        steps = lengths.pop()
        data = []
        for tr in traj:
            data.append(dict(obs=tr["obs"], act=np.stack(tr["act"]), logp=np.array(tr["logp"], np.float32),
                             adv=tr["adv"], ret=np.array(tr["ret"], np.float32)))
        stats = dict(policy_loss=0.0, value_loss=0.0, approx_kl=0.0, clip_fraction=0.0, grad_norm=0.0, n=0)
        params = [p for p in self.net.parameters() if p.requires_grad]
        log_std = self.net.log_std.detach()
        for _ in range(PPO.EPOCHS):
            orders = [a.shuffle_rng.permutation(steps) for a in self.actors]
            for lo in range(0, steps, PPO.MINIBATCH):
                obs, act, old_lp, adv, ret = [], [], [], [], []
                for d, order in zip(data, orders):
                    idx = order[lo:lo + PPO.MINIBATCH]
                    obs += [d["obs"][i] for i in idx]
                    act.append(d["act"][idx])
                    old_lp.append(d["logp"][idx])
                    a = d["adv"][idx]
                    adv.append(((a - a.mean()) / (a.std() + 1e-8)).astype(np.float32))   # population std
                    ret.append(d["ret"][idx])
                groups, size = len(data), len(idx)
                img, x, src, dst, ea, b = batch_obs(obs)
                act, old_lp, adv, ret = (torch.from_numpy(np.concatenate(v)) for v in (act, old_lp, adv, ret))
                mean, value, _ = self.net(img, x, src, dst, ea, b)
                ratio = torch.exp(log_prob(mean, log_std, act) - old_lp)
                surrogate = torch.minimum(ratio * adv, ratio.clamp(1 - PPO.CLIP, 1 + PPO.CLIP) * adv)
                policy_loss = -surrogate.view(groups, size).mean(1)
                value_loss = 0.5 * ((value - ret) ** 2).view(groups, size).mean(1)
                entropy = log_std.sum() + 0.5 * log_std.numel() * math.log(2 * math.pi * math.e)
                # The mean over actors of each actor's minibatch loss: its gradient is the mean of
                # the actors' gradients that the Rust learner averages.
                loss = (policy_loss + PPO.VALUE_COEF * value_loss - PPO.ENTROPY_COEF * entropy).mean()
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                norm = torch.nn.utils.clip_grad_norm_(params, PPO.MAX_GRAD_NORM)
                self.opt.step()
                with torch.no_grad():
                    r = ratio.detach().double()
                    stats["policy_loss"] += policy_loss.detach().mean().item()
                    stats["value_loss"] += value_loss.detach().mean().item()
                    stats["approx_kl"] += ((r - 1) - r.log()).mean().item()
                    stats["clip_fraction"] += ((r - 1).abs() > PPO.CLIP).double().mean().item()
                    stats["grad_norm"] += float(norm)
                    stats["n"] += 1
        timing["update_s"] += time.perf_counter() - t_start
        self.update += 1
        n = stats.pop("n")
        return {k: v / n for k, v in stats.items()}


# ----------------------------------------------------------------------------------------------
# Self-checks (--check)
# ----------------------------------------------------------------------------------------------

RUST_PARAMS = {"mm-degat": 12905, "cnn-ppo": 4743, "degat-ppo": 4619, "gcn-ppo": 3819}


def self_check():
    ok = lambda cond, what: (print(("ok    " if cond else "FAIL  ") + what, file=sys.stderr), cond)[1]
    good = True
    good &= ok(abs(jain(np.full(100, 3.7e6)) - 1.0) < 1e-12, "Jain index of equal throughputs is 1")
    good &= ok(jain(np.zeros(5)) == 0.0 and abs(jain(np.array([3.0, 0, 0, 0])) - 0.25) < 1e-12,
               "Jain index 0 when nobody served, 1/N for one user (kpi.rs tests)")
    for d, db, mbps in [(0.0, 55.5, 15.72), (200.0, 34.8, 8.85), (335.0, 15.7, 2.74)]:
        s = snr(np.float64(d))
        good &= ok(abs(10 * math.log10(s) - db) < 0.1 and abs(rate_bps(s) / 1e6 - mbps) < 0.02,
                   f"channel at {d:.0f} m: {10 * math.log10(s):.2f} dB, {rate_bps(s) / 1e6:.3f} Mbit/s (channel.rs)")
    good &= ok(abs(power_w(0.0) - 168.49) < 0.01 and abs(power_w(10.0) - 126.03) < 0.05
               and abs(power_w(20.0) - 178.3) < 0.1, "propulsion power at 0, 10, 20 m/s (energy.rs)")
    good &= ok(abs(EPS_MAX / 1e3 - 467.0) < 1.0, f"eps_max = {EPS_MAX / 1e3:.1f} kbit/J (kpi.rs)")
    # An episode of random actions, checked step by step.
    env, rng = Env(), np.random.default_rng(0)
    obs = env.reset(7)
    edges, rewards, mass_ok, rule_ok, assoc_ok, img_ok = [], [], True, True, True, True
    for t in range(C.T_MAX):
        pos = np.concatenate([env.uavs, env.users, C.STATIONS])
        src, dst = obs["src"], obs["dst"]
        edges.append(len(src))
        # Every non-loop edge obeys its distance rule and every pair that obeys one is present.
        pairs = set(zip(src.tolist(), dst.tolist()))
        want = {(i, i) for i in range(NODES)}
        for k in range(C.K):
            for j in range(C.K, NODES):
                dh = np.hypot(*(pos[k] - pos[j]))
                if (j < C.K + C.N and dh * dh + C.H ** 2 <= C.R_COV ** 2 + 1e-9) or (j >= C.K + C.N and dh <= C.R_CG):
                    want |= {(k, j), (j, k)}
        rule_ok &= pairs == want and len(pairs) == len(src)
        e = (obs["src"] != obs["dst"])
        rel = (pos[dst[e]] - pos[src[e]]) / C.L
        rule_ok &= np.allclose(obs["ea"][e, :2], rel, atol=1e-6) and not obs["ea"][~e].any()
        rule_ok &= np.allclose(obs["ea"][e, 2], np.hypot(rel[:, 0], rel[:, 1]), atol=1e-6)
        rule_ok &= bool((src[:NODES] == np.arange(NODES)).all() and (dst[:NODES] == np.arange(NODES)).all())
        mass_ok &= abs(obs["img"][1].sum() - (0.5 * M + C.K)) < 1e-3
        # Channel 0 at a random cell against the direct formula of observation.rs's test.
        r, c = rng.integers(0, C.CELLS, 2)
        cy, cx = (r + 0.5) * env.cell, (c + 0.5) * env.cell
        mx = env.theta.max()
        w = 1 - env.theta / mx if mx > 0 else np.ones(C.N)
        dx, dy = cx - env.users[:, 0], cy - env.users[:, 1]
        direct = (w * np.exp(-(dx * dx + dy * dy) / (2 * C.IMG_SIGMA ** 2)) * ((abs(dx) <= 90) & (abs(dy) <= 90))).sum()
        img_ok &= abs(obs["img"][0, r, c] - direct) < 1e-4 * (1 + direct)
        action = rng.uniform(-1.5, 1.5, 2 * C.K)
        obs, reward, parts, done = env.step(action)
        rewards.append(reward)
        # Association: one link per user, at most N_s per UAV, in range, and no in-range user of
        # an active UAV with a free subchannel left unserved (backfilling).
        lk, lj = env.links
        d2, _ = env.sq_distances()
        active = ~env.grounded & ~env.charging
        in_range = (d2[:, :C.N] <= FOOTPRINT_SQ) & active[:, None]
        per_uav = np.bincount(lk, minlength=C.K)
        served = np.zeros(C.N, bool)
        served[lj] = True
        assoc_ok &= len(set(lj.tolist())) == len(lj) and bool((per_uav <= C.NS).all())
        assoc_ok &= bool(in_range[lk, lj].all()) and not per_uav[~active].any()
        for k in np.nonzero(active & (per_uav < C.NS))[0]:
            assoc_ok &= bool(served[in_range[k]].all())
        assert done == (t == C.T_MAX - 1)
    good &= ok(rule_ok, "graph edges are exactly the distance rules, self-loops first, edge features dx/L, dy/L")
    good &= ok(mass_ok, "entity map mass = 0.5 M + K every step")
    good &= ok(img_ok, "user map matches the direct Gaussian formula (3-sigma cut)")
    good &= ok(assoc_ok, "association: one link per user, at most N_s per UAV, in range, and backfilled "
               "(no in-range user unserved while that UAV has a free subchannel)")
    good &= ok(np.isfinite(rewards).all(), f"rewards finite; episode reward {sum(rewards):.2f}, composite "
               f"{env.kpis['composite']:.3f}, edges per graph {min(edges)}-{max(edges)} (mean {np.mean(edges):.0f})")
    for kind, want in RUST_PARAMS.items():
        torch.manual_seed(0)
        net = Net(kind)
        n = sum(p.numel() for p in net.parameters())
        good &= ok(n == want, f"{kind}: {n} parameters (the Rust tiny model's: {want})")
        img, x, src, dst, ea, b = batch_obs([obs, env.reset(3)])
        with torch.no_grad():
            mean, value, gate = net(img, x, src, dst, ea, b)
        good &= ok(mean.shape == (2, 2 * C.K) and bool((mean.abs() < 1).all()) and value.shape == (2,)
                   and (gate is None or torch.allclose(gate.sum(1), torch.ones(2))),
                   f"{kind}: mean [2, 8] inside (-1, 1), value [2]"
                   + (", gate rows sum to 1" if gate is not None else ""))
    print("all checks passed" if good else "SOME CHECKS FAILED", file=sys.stderr)
    return 0 if good else 1


# ----------------------------------------------------------------------------------------------

def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default="mm-degat", choices=list(RUST_PARAMS))
    ap.add_argument("--actors", type=int, default=4)
    ap.add_argument("--updates", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--check", action="store_true", help="run the self-checks and exit")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    if a.check:
        sys.exit(self_check())
    if min(a.actors, a.updates, a.threads) < 1 or a.warmup < 0:
        ap.error("--actors, --updates and --threads must be at least 1, --warmup at least 0")
    trainer = Trainer(a.model, a.actors, a.seed, a.warmup + a.updates)
    params = sum(p.numel() for p in trainer.net.parameters())
    print(f"torch {torch.__version__} numpy {np.__version__} model={a.model} params={params} "
          f"threads={a.threads} actors={a.actors} edges/graph={len(trainer.actors[0].obs['src'])} (first state)",
          file=sys.stderr)
    timing = dict(inference_s=0.0, env_s=0.0, update_s=0.0, other_s=0.0)
    for u in range(a.warmup + a.updates):
        timed = u >= a.warmup
        t = timing if timed else dict(inference_s=0.0, env_s=0.0, update_s=0.0, other_s=0.0)
        s = trainer.learn(trainer.collect(t), t)
        if not all(math.isfinite(v) for v in s.values()):
            sys.exit(f"update {u + 1}: non-finite statistics {s}")
        eps = [e for act in trainer.actors for e in act.episodes[-1:]]
        comp = np.mean([e[1]["composite"] for e in eps]) if eps else float("nan")
        print(f"update {u + 1}{'' if timed else ' (warm-up)'}: log_std {trainer.net.log_std[0].item():.3f} "
              f"policy_loss {s['policy_loss']:.4f} value_loss {s['value_loss']:.4f} approx_kl {s['approx_kl']:.5f} "
              f"clip_frac {s['clip_fraction']:.3f} grad_norm {s['grad_norm']:.3f} episode composite {comp:.3f}",
              file=sys.stderr)
    steps = a.updates * a.actors * PPO.ROLLOUT_STEPS
    total = timing["inference_s"] + timing["env_s"] + timing["update_s"]
    print(json.dumps({
        "model": a.model, "preset": "quick", "actors": a.actors, "threads": a.threads, "updates": a.updates,
        "env_steps": steps, "env_steps_per_s": round(steps / total, 1),
        "inference_s": round(timing["inference_s"], 3), "env_s": round(timing["env_s"], 3),
        "rollout_s": round(timing["inference_s"] + timing["env_s"], 3), "update_s": round(timing["update_s"], 3),
        "other_s": round(timing["other_s"], 3), "params": params, "impl": f"torch {torch.__version__}",
    }, separators=(",", ":")))


if __name__ == "__main__":
    main()
