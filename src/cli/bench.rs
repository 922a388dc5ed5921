//! `mmdegat bench`: times one network on the synthetic workload of the PyTorch reference
//! (`bench/torch_reference.py`) and prints one JSON line.
//!
//! Workload: `batch` random states ([`crate::nn::synthetic`]), an f32 model of the spec's
//! sizes with the paper's joint actor head ([`ModelConfig::reference`]), as in the PyTorch
//! reference. Per rep: a forward pass on an inference tape (`forward_ms`), then a train step
//! (`train_step_ms`): forward on a recording tape, loss
//! `-(logp(action) * advantage).mean() + 0.5 (value^2).mean()` with random actions and
//! advantages, backward, global gradient clipping at 250, one Adam step (lr 1e-4). Three
//! warm-up reps are dropped; the medians of the rest are reported. Everything runs inside a
//! rayon pool of `--threads` threads. The line ends with `cpu_steal_pct`, the share of the
//! machine's CPU time the hypervisor stole during the timed reps ([`super::cpu_steal`]), so a
//! figure from a contended virtual machine can be told from a slow one.
//!
//! With `--profile`, a further `--reps` reps run with the tape's op profiler on
//! ([`crate::autodiff::profile`]) and per-op tables go to stderr; the JSON line is unaffected.
//!
//! With `--training`, it instead runs `--updates` full PPO updates of `--actors` actors on the
//! default scenario and reports training throughput in env steps per second, split into rollout
//! inference, env stepping and the update. The settings are Table II's (whole 500-slot episodes,
//! 3 epochs, minibatches of 64, the spec network) unless `--preset` names a reproduction preset,
//! whose training settings (scenario, network, PPO) are then used (`study`: 50-step segments,
//! 10 epochs, minibatches of 16, the small network). Its line also ends with `cpu_steal_pct`, over
//! all the updates.

use std::time::Instant;

use crate::autodiff::Tape;
use crate::nn::synthetic::{bench_loss, workload, Scene};
use crate::nn::{clip_grad_norm, ActorCritic, Adam, ModelConfig, ModelKind, Result};

use super::{cpu_steal, CliError};

/// Options of `mmdegat bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The network: mm-degat, cnn-ppo, degat-ppo or gcn-ppo.
    #[arg(long)]
    pub model: ModelKind,
    /// States per batch.
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Threads of the rayon pool the benchmark runs in.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Timed repetitions (after 3 warm-up ones).
    #[arg(long, default_value_t = 30)]
    pub reps: usize,
    /// Seed of the weights and the workload.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Measure full training throughput instead (see the module docs).
    #[arg(long)]
    pub training: bool,
    /// With --training: parallel actors.
    #[arg(long, default_value_t = 15)]
    pub actors: usize,
    /// With --training: updates to run.
    #[arg(long, default_value_t = 1)]
    pub updates: usize,
    /// With --training: the settings of this reproduction preset (quick, study, paper) on the
    /// k4n100 scenario instead of Table II's.
    #[arg(long)]
    pub preset: Option<String>,
    /// After the timed reps, run as many profiled ones and print a per-op time table (to stderr)
    /// for the forward pass and for the train step.
    #[arg(long)]
    pub profile: bool,
}

/// Runs `--updates` PPO updates and prints throughput and its split as one JSON line.
fn training(args: &Args) -> std::result::Result<String, CliError> {
    use crate::experiment::presets::ReproPreset;
    use crate::rl::{PpoConfig, TrainConfig, Trainer};
    let cfg = match &args.preset {
        Some(name) => {
            let spec = name.parse::<ReproPreset>().map_err(|e| CliError::Invalid(e.to_string()))?.spec();
            let mut cfg = spec.train_config(args.model, crate::env::Preset::K4N100, args.seed, args.actors);
            cfg.episodes = args.updates;
            cfg
        }
        None => {
            let scenario = crate::env::ScenarioConfig::default();
            let model = ModelConfig { num_uavs: scenario.num_uavs, ..ModelConfig::spec(args.model) };
            let ppo = PpoConfig { actors: args.actors, ..PpoConfig::default() };
            TrainConfig {
                scenario,
                model,
                ppo,
                seed: args.seed,
                episodes: args.updates,
                fixed_scenario_seed: None,
                variant: None,
            }
        }
    };
    let mut trainer = Trainer::new(cfg).map_err(|e| CliError::Invalid(e.to_string()))?;
    let (mut inference, mut env, mut update, mut steps) = (0.0, 0.0, 0.0, 0u64);
    let steal_start = cpu_steal::Sample::now();
    for _ in 0..args.updates {
        let r = trainer.update().map_err(|e| CliError::Invalid(e.to_string()))?;
        let t = trainer.last_timing();
        (inference, env, update) = (inference + t.inference_s, env + t.env_s, update + t.update_s);
        steps = r.env_steps;
    }
    let steal = steal_start.zip(cpu_steal::Sample::now()).and_then(|(a, b)| a.steal_share(b));
    let total = inference + env + update;
    Ok(format!(
        "{{\"model\":\"{}\",\"preset\":\"{}\",\"actors\":{},\"threads\":{},\"updates\":{},\"env_steps\":{steps},\
         \"env_steps_per_s\":{:.1},\"inference_s\":{inference:.2},\"env_s\":{env:.2},\"update_s\":{update:.2},\"cpu_steal_pct\":{}}}",
        args.model,
        args.preset.as_deref().unwrap_or("table-ii"),
        args.actors,
        args.threads,
        args.updates,
        steps as f64 / total,
        steal_pct(steal)
    ))
}

const WARMUP: usize = 3;

/// A steal share as the JSON value of `cpu_steal_pct`: a percentage with one decimal, or `null`
/// where the machine does not report steal time.
fn steal_pct(share: Option<f64>) -> String {
    share.map_or_else(|| "null".to_string(), |s| format!("{:.1}", 100.0 * s))
}

/// The median of `xs` (which is not empty).
fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        0.5 * (xs[n / 2 - 1] + xs[n / 2])
    }
}

/// What [`time`] measured.
struct Timing {
    forward_ms: f64,
    train_step_ms: f64,
    params: usize,
    edges: usize,
    /// The share of CPU time the hypervisor stole during the timed reps ([`cpu_steal`]).
    steal: Option<f64>,
    /// With `--profile`: the op tables of the forward pass and of the train step.
    profile: Option<(String, String)>,
}

/// Rows of each `--profile` table.
const PROFILE_ROWS: usize = 25;

/// Medians of (forward, train step) in milliseconds, the parameter count and the edge count;
/// with `--profile`, a further `reps` profiled reps (not part of the medians) and their tables.
fn time(args: &Args) -> Result<Timing> {
    let mut model = ActorCritic::<f32>::new(ModelConfig::reference(args.model), args.seed)?;
    let w = workload::<f32>(&Scene::SPEC, 64, args.batch, args.seed)?;
    let mut adam = Adam::new(model.params(), 1e-4);
    let mut inf = Tape::inference();
    let pi = model.bind(&mut inf);
    let mut tape = Tape::new();
    let pt = model.bind(&mut tape);
    let (mut fw, mut step) = (Vec::new(), Vec::new());
    let profiled = if args.profile { args.reps } else { 0 };
    let (mut steal_start, mut steal_end) = (None, None);
    for rep in 0..WARMUP + args.reps + profiled {
        if rep == WARMUP {
            steal_start = cpu_steal::Sample::now();
        }
        if rep == WARMUP + args.reps {
            inf.set_profiling(true);
            tape.set_profiling(true);
        }
        let t0 = Instant::now();
        inf.truncate(pi.len());
        model.forward(&mut inf, &pi, &w.obs)?;
        let t1 = Instant::now();
        tape.truncate(pt.len());
        let l = bench_loss(&model, &mut tape, &pt, &w)?;
        tape.backward(l)?;
        let mut grads = pt.grads(&tape);
        clip_grad_norm(&mut grads, 250.0);
        adam.step(model.params_mut(), &grads)?;
        pt.load(&mut tape, model.params())?;
        let t2 = Instant::now();
        // The rollout copy sees the new weights too (outside the timed regions, as a rollout
        // worker would receive them once per update, not once per forward).
        pi.load(&mut inf, model.params())?;
        if (WARMUP..WARMUP + args.reps).contains(&rep) {
            fw.push((t1 - t0).as_secs_f64() * 1e3);
            step.push((t2 - t1).as_secs_f64() * 1e3);
        }
        if rep + 1 == WARMUP + args.reps {
            steal_end = cpu_steal::Sample::now();
        }
    }
    let passes = u32::try_from(profiled).unwrap_or(u32::MAX);
    let profile = match (inf.profile(), tape.profile()) {
        (Some(f), Some(t)) => Some((f.table(passes, PROFILE_ROWS), t.table(passes, PROFILE_ROWS))),
        _ => None,
    };
    Ok(Timing {
        forward_ms: median(fw),
        train_step_ms: median(step),
        params: model.num_params(),
        edges: w.obs.graphs.num_edges(),
        steal: steal_start.zip(steal_end).and_then(|(a, b)| a.steal_share(b)),
        profile,
    })
}

/// Runs the benchmark and prints its JSON line.
pub fn run(args: &Args) -> std::result::Result<(), CliError> {
    let sizes = [
        ("--batch", args.batch),
        ("--threads", args.threads),
        ("--reps", args.reps),
        ("--actors", args.actors),
        ("--updates", args.updates),
    ];
    for (name, v) in sizes {
        if v == 0 {
            return Err(CliError::Invalid(format!("{name} must be at least 1")));
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| CliError::Invalid(format!("cannot start {} threads: {e}", args.threads)))?;
    if args.training {
        println!("{}", pool.install(|| training(args))?);
        return Ok(());
    }
    let Timing { forward_ms, train_step_ms, params, edges, steal, profile } = pool.install(|| time(args))?;
    // Written by hand to keep the documented key order.
    let line = format!(
        "{{\"model\":\"{}\",\"batch\":{},\"threads\":{},\"params\":{params},\"edges\":{edges},\
         \"forward_ms\":{forward_ms:.3},\"train_step_ms\":{train_step_ms:.3},\"cpu_steal_pct\":{}}}",
        args.model,
        args.batch,
        args.threads,
        steal_pct(steal)
    );
    println!("{line}");
    if let Some((forward, step)) = profile {
        eprintln!("forward pass (inference tape), {} profiled reps:\n{forward}", args.reps);
        eprintln!("train step (forward + backward on a recording tape):\n{step}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_lengths() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 2.5);
    }
}
