//! `mmdegat._core`: the simulator of the `mmdegat` crate, bound to Python with PyO3.
//!
//! This is the thin Rust half of the Python package; the Gymnasium, PettingZoo and vector
//! environments users see are written in Python on top of it (`python/mmdegat/`). Data flows:
//!
//! ```text
//! Python action (numpy, float32/64) --checked here--> Env::step (the crate's simulator, f64)
//!   --> Observation (f32 image + graph) --copied once--> numpy arrays (+ an info dict)
//! ```
//!
//! [`CoreEnv`] holds one [`Env`]; [`CoreVec`] holds N of them and steps them on its own rayon
//! pool with the GIL released. Every error of the crate becomes a `ValueError` carrying the CLI's
//! message, and a panic (a bug) becomes a `RuntimeError` instead of aborting the interpreter.

use std::panic::{catch_unwind, AssertUnwindSafe};

use mmdegat::env::observation::{node_features, EDGE_FEATURES};
use mmdegat::env::{Env, Observation, Preset, ScenarioConfig, StepResult};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

mod render;

/// A `ValueError` with the crate's message.
fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Runs `f`; a panic inside becomes a `RuntimeError` that says it is a bug.
fn guarded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or_else(|payload| {
        let message = payload
            .downcast_ref::<&str>()
            .map(|s| (*s).to_owned())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".to_owned());
        Err(PyRuntimeError::new_err(format!(
            "internal error in mmdegat (a bug; please report it; reset the environment before using it again): {message}"
        )))
    })
}

/// The names of the built-in scenarios (`k4n100`, ..., `k4n100-wall`).
#[pyfunction]
fn scenario_names() -> Vec<&'static str> {
    Preset::every().map(Preset::name).collect()
}

/// The full JSON config of the built-in scenario `name`.
#[pyfunction]
fn scenario_json(name: &str) -> PyResult<String> {
    let preset = Preset::every().find(|p| p.name() == name).ok_or_else(|| {
        let known: Vec<_> = Preset::every().map(Preset::name).collect();
        value_error(format!("unknown scenario `{name}` (expected one of {})", known.join(", ")))
    })?;
    serde_json::to_string(&preset.config()).map_err(value_error)
}

/// Parses and validates a JSON config (missing fields take the defaults) and returns it in full.
#[pyfunction]
fn config_json(json: &str) -> PyResult<String> {
    let config = ScenarioConfig::from_json_str(json).map_err(value_error)?;
    serde_json::to_string(&config).map_err(value_error)
}

/// Reads and validates a JSON config file and returns it in full; errors name the file.
#[pyfunction]
fn config_file_json(path: &str) -> PyResult<String> {
    let config = ScenarioConfig::from_file(path).map_err(value_error)?;
    serde_json::to_string(&config).map_err(value_error)
}

/// Panics on purpose: the test that a panic reaches Python as an exception calls it.
#[pyfunction]
fn _panic_for_test() -> PyResult<()> {
    guarded(|| panic!("the panic test's deliberate panic"))
}

/// Checks an action of `2 K` numbers for finiteness with the simulator's own message, so a batch
/// can be refused before any environment steps.
fn check_finite(action: &[f64]) -> Result<(), String> {
    match action.iter().position(|a| !a.is_finite()) {
        Some(index) => Err(format!("action[{index}] = {} is not finite", action[index])),
        None => Ok(()),
    }
}

/// The observation as `(image (2, S, S), nodes (n, F), edges (E, 3), edge_links (E, 2))`, the
/// graph in Gymnasium's `GraphInstance` order (links as `(src, dst)`). The image and the node
/// features move into numpy without a copy.
fn obs_tuple(py: Python<'_>, obs: Observation) -> PyResult<Bound<'_, PyAny>> {
    let g = obs.graph;
    let s = obs.image.cells;
    let image = Array3::from_shape_vec((2, s, s), obs.image.data).map_err(value_error)?.into_pyarray(py);
    let (n, dim) = (g.num_nodes(), g.node_dim);
    let nodes = Array2::from_shape_vec((n, dim), g.node_features).map_err(value_error)?.into_pyarray(py);
    let e = g.src.len();
    let edges: Vec<f32> = g.edge_features.iter().flatten().copied().collect();
    let edges = Array2::from_shape_vec((e, EDGE_FEATURES), edges).map_err(value_error)?.into_pyarray(py);
    let links: Vec<i64> = g.src.iter().zip(&g.dst).flat_map(|(&s, &d)| [s as i64, d as i64]).collect();
    let links = Array2::from_shape_vec((e, 2), links).map_err(value_error)?.into_pyarray(py);
    Ok((image, nodes, edges, links).into_pyobject(py)?.into_any())
}

/// The `info` dict of one step: running KPIs, violations and the reward's parts, team and per UAV.
fn step_info<'py>(py: Python<'py>, r: &StepResult) -> PyResult<Bound<'py, PyDict>> {
    let info = PyDict::new(py);
    let kpis = &r.info.kpis;
    info.set_item("slot", r.info.slot)?;
    info.set_item("fairness", kpis.fairness)?;
    info.set_item("efficiency", kpis.efficiency_norm)?;
    info.set_item("efficiency_bit_per_j", kpis.efficiency_bit_per_j)?;
    info.set_item("composite", kpis.composite)?;
    let v = &r.info.violations;
    let violations = PyDict::new(py);
    violations.set_item("below_min_energy", v.below_min_energy)?;
    violations.set_item("boundary", v.boundary)?;
    violations.set_item("grounded", v.grounded)?;
    violations.set_item("zone", v.zone)?;
    info.set_item("violations", violations)?;
    let parts = PyDict::new(py);
    parts.set_item("efficiency", r.parts.efficiency)?;
    parts.set_item("fairness", r.parts.fairness)?;
    parts.set_item("penalty", r.parts.penalty)?;
    info.set_item("reward_parts", parts)?;
    let uav_parts = PyDict::new(py);
    let column = |f: fn(&mmdegat::env::kpi::RewardParts) -> f64| r.uav_parts.iter().map(f).collect::<Vec<f64>>();
    uav_parts.set_item("efficiency", PyArray1::from_vec(py, column(|p| p.efficiency)))?;
    uav_parts.set_item("fairness", PyArray1::from_vec(py, column(|p| p.fairness)))?;
    uav_parts.set_item("penalty", PyArray1::from_vec(py, column(|p| p.penalty)))?;
    info.set_item("uav_reward_parts", uav_parts)?;
    info.set_item("uav_rewards", PyArray1::from_slice(py, &r.uav_rewards))?;
    info.set_item("speeds_mps", PyArray1::from_slice(py, &r.info.speeds_mps))?;
    info.set_item("slot_bits", r.info.slot_bits)?;
    info.set_item("slot_energy_j", r.info.slot_energy_j)?;
    Ok(info)
}

/// The state the trace records: UAV positions (K, 2), energies, charging and grounded flags,
/// accumulated throughput, the last slot's links (uav, subchannel, user, snr, rate), the layout (users, stations, UAV starts) and eps_max.
fn state_dict<'py>(py: Python<'py>, env: &Env) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let points = |p: &[[f64; 2]]| -> PyResult<Bound<'py, PyAny>> {
        let flat: Vec<f64> = p.iter().flatten().copied().collect();
        Ok(PyArray1::from_vec(py, flat).reshape([p.len(), 2])?.into_any())
    };
    d.set_item("slot", env.slot())?;
    d.set_item("seed", env.seed())?;
    d.set_item("uav_positions", points(env.uav_positions())?)?;
    d.set_item("energies_j", PyArray1::from_slice(py, env.energies_j()))?;
    d.set_item("charging", PyArray1::from_slice(py, env.charging()))?;
    d.set_item("grounded", PyArray1::from_slice(py, env.grounded()))?;
    d.set_item("throughput_bits", PyArray1::from_slice(py, env.throughput_bits()))?;
    let links = env.links();
    let link = PyDict::new(py);
    link.set_item("uav", PyArray1::from_vec(py, links.iter().map(|l| l.uav as i64).collect()))?;
    link.set_item("subchannel", PyArray1::from_vec(py, links.iter().map(|l| l.subchannel as i64).collect()))?;
    link.set_item("user", PyArray1::from_vec(py, links.iter().map(|l| l.user as i64).collect()))?;
    link.set_item("snr", PyArray1::from_vec(py, links.iter().map(|l| l.snr).collect()))?;
    link.set_item("rate_bps", PyArray1::from_vec(py, links.iter().map(|l| l.rate_bps).collect()))?;
    d.set_item("links", link)?;
    d.set_item("users", points(&env.scenario().users)?)?;
    d.set_item("stations", points(&env.scenario().stations)?)?;
    d.set_item("uav_start", points(&env.scenario().uav_start)?)?;
    d.set_item("eps_max_bit_per_j", env.eps_max())?;
    Ok(d)
}

/// Nodes of a scenario's graph: K UAVs, N users, M stations and, with `zone_graph`, one per zone.
fn num_nodes(config: &ScenarioConfig) -> usize {
    let zones = if config.zone_graph { config.no_fly_zones.len() } else { 0 };
    config.num_uavs + config.num_users + config.num_stations() + zones
}

/// One environment of the crate's simulator.
#[pyclass(module = "mmdegat._core")]
struct CoreEnv {
    env: Env,
}

#[pymethods]
impl CoreEnv {
    /// Builds the environment of a full, validated JSON config (see `config_json`).
    #[new]
    fn new(config_json: &str) -> PyResult<Self> {
        let config = ScenarioConfig::from_json_str(config_json).map_err(value_error)?;
        Ok(Self { env: Env::new(config).map_err(value_error)? })
    }

    /// The config as full JSON.
    fn config_json(&self) -> PyResult<String> {
        serde_json::to_string(self.env.config()).map_err(value_error)
    }

    /// Starts the episode of `seed` and returns its first observation.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyAny>> {
        let obs = guarded(|| Ok(self.env.reset(seed)))?;
        obs_tuple(py, obs)
    }

    /// Advances one slot with `action` (2 K float64 numbers): returns `(obs, reward, done, info)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Bound<'py, PyAny>, f64, bool, Bound<'py, PyDict>)> {
        let action = action.as_slice()?;
        let r = guarded(|| self.env.step(action).map_err(value_error))?;
        let info = step_info(py, &r)?;
        Ok((obs_tuple(py, r.obs)?, r.reward, r.done, info))
    }

    /// The current observation.
    fn observation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        obs_tuple(py, self.env.observation())
    }

    /// The state the trace records (see `state_dict`).
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        state_dict(py, &self.env)
    }

    /// The map drawn as an RGB picture, `(side, side, 3)` uint8.
    fn render<'py>(&self, py: Python<'py>, side: usize) -> PyResult<Bound<'py, PyAny>> {
        let side = side.clamp(16, 4096);
        let pixels = guarded(|| Ok(render::draw(&self.env, side)))?;
        Ok(PyArray1::from_vec(py, pixels).reshape([side, side, 3])?.into_any())
    }
}

/// What one environment of a [`CoreVec`] did in a call: stepped, or reset.
enum Outcome {
    Stepped(Box<StepResult>),
    Reset(Observation),
}

impl Outcome {
    fn obs(&self) -> &Observation {
        match self {
            Outcome::Stepped(r) => &r.obs,
            Outcome::Reset(obs) => obs,
        }
    }
}

/// N environments of one config stepped together on a thread pool of their own.
#[pyclass(module = "mmdegat._core")]
struct CoreVec {
    envs: Vec<Env>,
    pool: rayon::ThreadPool,
}

impl CoreVec {
    /// The rest of the batch (`step` adds `image (N, 2, S, S)` and `x`): the graphs' edges
    /// joined PyTorch-Geometric style (`edge_index (2, E)` with node ids offset by `i * nodes`,
    /// `edge_attr (E, 3)`, `batch`), `reward (N,)`, `uav_rewards (N, K)`, `done (N,)`, and the
    /// running KPIs and violation counts by name, each `(N,)`.
    fn batch<'py>(&self, py: Python<'py>, outcomes: &[Outcome]) -> PyResult<Bound<'py, PyDict>> {
        let n = outcomes.len();
        let nodes = outcomes[0].obs().graph.num_nodes();
        let edges: usize = outcomes.iter().map(|o| o.obs().graph.num_edges()).sum();
        let (mut src, mut dst) = (Vec::with_capacity(2 * edges), Vec::with_capacity(edges));
        let mut edge_attr: Vec<f32> = Vec::with_capacity(edges * EDGE_FEATURES);
        for (i, outcome) in outcomes.iter().enumerate() {
            let g = &outcome.obs().graph;
            let offset = (i * nodes) as i64;
            src.extend(g.src.iter().map(|&v| v as i64 + offset));
            dst.extend(g.dst.iter().map(|&v| v as i64 + offset));
            edge_attr.extend(g.edge_features.iter().flatten());
        }
        src.extend(dst);
        let k = self.envs[0].config().num_uavs;
        let batch: Vec<i64> = (0..n).flat_map(|i| std::iter::repeat_n(i as i64, nodes)).collect();
        let (mut reward, mut uav_rewards, mut done) = (vec![0.0; n], vec![0.0; n * k], vec![false; n]);
        let mut kpis = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        let mut violations = [vec![0_i64; n], vec![0_i64; n], vec![0_i64; n], vec![0_i64; n]];
        for (i, (outcome, env)) in outcomes.iter().zip(&self.envs).enumerate() {
            let kp = env.kpis();
            for (column, value) in
                kpis.iter_mut().zip([kp.fairness, kp.efficiency_norm, kp.efficiency_bit_per_j, kp.composite])
            {
                column[i] = value;
            }
            if let Outcome::Stepped(r) = outcome {
                reward[i] = r.reward;
                uav_rewards[k * i..k * (i + 1)].copy_from_slice(&r.uav_rewards);
                done[i] = r.done;
                let v = &r.info.violations;
                for (column, count) in violations.iter_mut().zip([v.below_min_energy, v.boundary, v.grounded, v.zone]) {
                    column[i] = count as i64;
                }
            }
        }
        let d = PyDict::new(py);
        d.set_item("edge_index", PyArray1::from_vec(py, src).reshape([2, edges])?)?;
        d.set_item("edge_attr", PyArray1::from_vec(py, edge_attr).reshape([edges, EDGE_FEATURES])?)?;
        d.set_item("batch", PyArray1::from_vec(py, batch))?;
        d.set_item("reward", PyArray1::from_vec(py, reward))?;
        d.set_item("uav_rewards", PyArray1::from_vec(py, uav_rewards).reshape([n, k])?)?;
        d.set_item("done", PyArray1::from_vec(py, done))?;
        let [fairness, efficiency, efficiency_bit_per_j, composite] = kpis;
        d.set_item("fairness", PyArray1::from_vec(py, fairness))?;
        d.set_item("efficiency", PyArray1::from_vec(py, efficiency))?;
        d.set_item("efficiency_bit_per_j", PyArray1::from_vec(py, efficiency_bit_per_j))?;
        d.set_item("composite", PyArray1::from_vec(py, composite))?;
        let [below_min_energy, boundary, grounded, zone] = violations;
        d.set_item("below_min_energy", PyArray1::from_vec(py, below_min_energy))?;
        d.set_item("boundary", PyArray1::from_vec(py, boundary))?;
        d.set_item("grounded", PyArray1::from_vec(py, grounded))?;
        d.set_item("zone", PyArray1::from_vec(py, zone))?;
        Ok(d)
    }
}

#[pymethods]
impl CoreVec {
    /// `num_envs` environments of one full JSON config, stepped on `num_threads` threads.
    #[new]
    fn new(config_json: &str, num_envs: usize, num_threads: usize) -> PyResult<Self> {
        if num_envs == 0 || num_envs > 4096 {
            return Err(value_error(format!("num_envs = {num_envs}; it must be 1 to 4096")));
        }
        if num_threads == 0 || num_threads > 256 {
            return Err(value_error(format!("num_threads = {num_threads}; it must be 1 to 256")));
        }
        let config = ScenarioConfig::from_json_str(config_json).map_err(value_error)?;
        let env = Env::new(config).map_err(value_error)?;
        let pool = rayon::ThreadPoolBuilder::new().num_threads(num_threads).build().map_err(value_error)?;
        Ok(Self { envs: vec![env; num_envs], pool })
    }

    /// Resets environment i to episode `seeds[i]`; returns the batch (see `step`).
    fn reset<'py>(&mut self, py: Python<'py>, seeds: Vec<u64>) -> PyResult<Bound<'py, PyDict>> {
        self.step(py, None, seeds.into_iter().map(Some).collect())
    }

    /// Steps every environment whose `reset_seeds[i]` is None with row i of `actions` (N x 2K
    /// float64, flat) and resets the others to their seed, all in parallel with the GIL released.
    /// Every action is checked first, so a bad one leaves all environments as they were.
    #[pyo3(signature = (actions, reset_seeds))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: Option<PyReadonlyArray1<'py, f64>>,
        reset_seeds: Vec<Option<u64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let n = self.envs.len();
        let width = 2 * self.envs[0].config().num_uavs;
        if reset_seeds.len() != n {
            return Err(value_error(format!("{} reset seeds for {n} environments", reset_seeds.len())));
        }
        let actions: &[f64] = match &actions {
            Some(a) => a.as_slice()?,
            None if reset_seeds.iter().all(Option::is_some) => &[],
            None => return Err(value_error("actions are needed for the environments that step")),
        };
        if !actions.is_empty() && actions.len() != n * width {
            return Err(value_error(format!(
                "actions hold {} numbers, expected {n} environments x {width}",
                actions.len()
            )));
        }
        for (i, seed) in reset_seeds.iter().enumerate() {
            if seed.is_none() {
                let row = &actions[i * width..(i + 1) * width];
                check_finite(row).map_err(|e| value_error(format!("environment {i}: {e}")))?;
                if self.envs[i].slot() >= self.envs[i].config().episode_slots {
                    return Err(value_error(format!(
                        "environment {i}: the episode is over (T_max slots reached); call reset"
                    )));
                }
            }
        }
        // The fixed-size parts of the batch (images and node features) are written by each
        // environment's own worker straight after its step, into its own part of one array
        // allocated here, so the copy runs in parallel with the steps and needs no second pass.
        let config = self.envs[0].config();
        let (s, nodes, dim) = (config.image_cells, num_nodes(config), node_features(config));
        let (image_len, x_len) = (2 * s * s, nodes * dim);
        // SAFETY: every element is written below before the arrays reach Python.
        let image = unsafe { PyArray1::<f32>::new(py, [n * image_len], false) };
        let x = unsafe { PyArray1::<f32>::new(py, [n * x_len], false) };
        // SAFETY: the arrays were just created here, so nothing else can see or alias them.
        let (image_s, x_s) = unsafe { (image.as_slice_mut()?, x.as_slice_mut()?) };
        let envs = &mut self.envs;
        let pool = &self.pool;
        let outcomes: Vec<PyResult<Outcome>> = py.detach(|| {
            pool.install(|| {
                envs.par_iter_mut()
                    .zip(reset_seeds.par_iter())
                    .zip(image_s.par_chunks_mut(image_len).zip(x_s.par_chunks_mut(x_len)))
                    .enumerate()
                    .map(|(i, ((env, seed), (img, xs)))| {
                        let outcome = guarded(|| match seed {
                            Some(s) => Ok(Outcome::Reset(env.reset(*s))),
                            None => env
                                .step(&actions[i * width..(i + 1) * width])
                                .map(|r| Outcome::Stepped(Box::new(r)))
                                .map_err(|e| value_error(format!("environment {i}: {e}"))),
                        })?;
                        img.copy_from_slice(&outcome.obs().image.data);
                        xs.copy_from_slice(&outcome.obs().graph.node_features);
                        Ok(outcome)
                    })
                    .collect()
            })
        });
        let outcomes = outcomes.into_iter().collect::<PyResult<Vec<_>>>()?;
        let d = self.batch(py, &outcomes)?;
        d.set_item("image", image.reshape([n, 2, s, s])?)?;
        d.set_item("x", x.reshape([n * nodes, dim])?)?;
        Ok(d)
    }

    /// The state of environment `i` (see `CoreEnv.state`).
    fn env_state<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        let env = self.envs.get(i).ok_or_else(|| value_error(format!("no environment {i}")))?;
        state_dict(py, env)
    }
}

/// The Rust core of the `mmdegat` Python package.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(scenario_names, m)?)?;
    m.add_function(wrap_pyfunction!(scenario_json, m)?)?;
    m.add_function(wrap_pyfunction!(config_json, m)?)?;
    m.add_function(wrap_pyfunction!(config_file_json, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    m.add_class::<CoreEnv>()?;
    m.add_class::<CoreVec>()?;
    Ok(())
}
