//! The reproduction grid as jobs: every training run and evaluation of a preset as one
//! `mmdegat train ...` / `mmdegat eval ...` command line, paths relative to the plan directory.
//!
//! ```text
//! PresetSpec --build--> Plan { configs/*.json, train_jobs.txt, eval_jobs.txt }
//!   --write--> plan directory (+ slurm.sh, job.sbatch, estimate)
//!   --reproduce (local, in order) or sbatch (array jobs)--> runs/<scenario>/<method>/seed<S>/
//!   --mmdegat report runs--> REPORT.md
//! ```
//!
//! The local `reproduce` parses and runs exactly these lines, so both paths write the same files.
//! Training lines carry `--resume`, so a job that runs again (a Slurm requeue, a restart after
//! a crash or a signal) continues its run instead of failing on the run directory.

use std::fmt::Write as _;
use std::path::Path;

use crate::env::ScenarioConfig;
use crate::nn::ModelKind;
use crate::rl::TrainConfig;

use super::presets::{ablation_variants, PresetSpec, TABLE_ORDER};
use super::split::Split;
use super::{io_err, to_json, write_atomic, ExpError, Result};

/// The training job list.
pub const TRAIN_JOBS: &str = "train_jobs.txt";
/// The evaluation job list (runs after every training job).
pub const EVAL_JOBS: &str = "eval_jobs.txt";
/// Submits the arrays to Slurm.
pub const SLURM: &str = "slurm.sh";
/// The array job body.
pub const SBATCH: &str = "job.sbatch";
/// Where the runs go, relative to the plan directory.
pub const RUNS: &str = "runs";

/// Measured training seconds per environment step (every actor's step counted, rollout and
/// update together; K = 4, N = 100, 4 actors): the small network on 16x16 images at the learning
/// presets' PPO settings, and the spec network on 64x64 images at Table II's (`paper`).
///
/// The small network's figures are from `mmdegat reproduce` on a 2-core AMD EPYC (Zen 5, with
/// AVX-512), 2026-12-20, as 2-core seconds: a run with 2 threads takes this per step, and two
/// 1-thread runs side by side (`--jobs 2 --threads 1`) take twice as long each, so either way
/// the wall time is about the sum over the jobs. `quick` (50-slot segments, minibatches of 16)
/// and `study` (whole episodes, minibatches of 64) both do 10 sample-gradients per step and ran
/// at the same rate (MM-DEGAT 0.62 ms a step with 2 threads in `quick`, 1.25 ms with 1 thread
/// beside another job in `study`). The spec network's were measured earlier, on an AVX-512
/// EPYC; the project's earlier Zen 1 EPYC (no AVX-512) ran the small network about 2.8 times
/// slower than the Zen 5 (MM-DEGAT 1.72 ms a step).
fn train_seconds_per_step(kind: ModelKind, tiny: bool) -> f64 {
    match (kind, tiny) {
        (ModelKind::MmDegat, true) => 0.000_62,
        (ModelKind::CnnPpo, true) => 0.000_10,
        (ModelKind::DegatPpo, true) => 0.000_50,
        (ModelKind::GcnPpo, true) => 0.000_13,
        (ModelKind::MmDegat, false) => 0.001_3,
        (ModelKind::CnnPpo, false) => 0.000_7,
        (ModelKind::DegatPpo, false) => 0.000_7,
        (ModelKind::GcnPpo, false) => 0.000_5,
    }
}

/// A single actor runs its policy on batches of one: a step costs this much more. Measured on
/// MM-DEGAT on the Zen 5 EPYC: 1.45 in `quick` (11.2 s for 12 500 steps against 31.0 s for
/// 50 000, 2 threads) and 1.0 in `study` (147 s for 120 000 steps against 601 s for 480 000,
/// 1 thread beside another job); this is between the two.
const SINGLE_ACTOR_FACTOR: f64 = 1.2;

/// How much slower a step is than with K = 4, N = 100: `((K + N) / 104)^0.6`, fitted to
/// MM-DEGAT and DEGAT-PPO timings at N = 150 (1.24x and 1.30x measured).
fn size_factor(scenario: &ScenarioConfig) -> f64 {
    ((scenario.num_uavs + scenario.num_users) as f64 / 104.0).powf(0.6)
}

/// Measured evaluation seconds per step: a network's inference and the env (`None`: Greedy).
fn eval_seconds_per_step(learned: Option<ModelKind>, tiny: bool) -> f64 {
    match (learned, tiny) {
        (None, _) => 0.000_02,
        (Some(_), true) => 0.000_05,
        (Some(_), false) => 0.000_4,
    }
}

/// A preset's jobs.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Training configs, by file name under `configs/`.
    pub train_configs: Vec<(String, TrainConfig)>,
    /// Scenario configs for the rule-based evaluations (Greedy, random, patrol), by file name
    /// under `configs/`.
    pub scenario_configs: Vec<(String, ScenarioConfig)>,
    /// `mmdegat train ...` lines.
    pub train: Vec<String>,
    /// `mmdegat eval ...` lines.
    pub eval: Vec<String>,
    /// Estimated wall-clock seconds on 2 cores: one 2-thread job at a time or two 1-thread jobs
    /// side by side (the per-step figures are measured that way; see this module's source).
    pub estimate_s: f64,
}

/// The variant name of DEGAT-PPO trained on the zone-aware graph in a scenario with no-fly zones.
pub const ZONE_GRAPH_VARIANT: &str = "zone-graph";

/// Builds the grid of `spec` with `threads` threads per job, its evaluations on `split`.
pub fn build(spec: &PresetSpec, threads: usize, split: Split) -> Plan {
    // Validation lines carry no flag (the default), so plans written before splits existed
    // remain the same plan.
    let split_flag = match split {
        Split::Validation => String::new(),
        other => format!(" --split {other}"),
    };
    let mut plan = Plan {
        train_configs: Vec::new(),
        scenario_configs: Vec::new(),
        train: Vec::new(),
        eval: Vec::new(),
        estimate_s: 0.0,
    };
    for (i, &scenario) in spec.scenarios.iter().enumerate() {
        let sname = scenario.name();
        let sfile = format!("{sname}-scenario.json");
        plan.scenario_configs.push((sfile.clone(), spec.scenario(scenario)));
        for &seed in &spec.seeds {
            let kinds: &[ModelKind] = if spec.ablation { &[ModelKind::MmDegat] } else { &TABLE_ORDER };
            let mut runs: Vec<(String, TrainConfig, bool)> = kinds
                .iter()
                .map(|&kind| (kind.name().to_owned(), spec.train_config(kind, scenario, seed, spec.actors), true))
                .collect();
            if spec.ablation {
                let base = spec.train_config(ModelKind::MmDegat, scenario, seed, spec.actors);
                for c in ablation_variants(&base) {
                    let label = format!("mm-degat-{}", c.variant.as_deref().unwrap_or_default());
                    runs.push((label, c, true));
                }
            }
            // A scenario with no-fly zones also trains DEGAT-PPO on the zone-aware graph
            // (`scenario.zone_graph`): the same layouts and physics, the graph told where the zones
            // are, so the report can tell the information from the architecture.
            if !spec.ablation && !spec.scenario(scenario).no_fly_zones.is_empty() {
                let mut c = spec.train_config(ModelKind::DegatPpo, scenario, seed, spec.actors);
                c.scenario.zone_graph = true;
                c.variant = Some(ZONE_GRAPH_VARIANT.into());
                runs.push((format!("degat-ppo-{ZONE_GRAPH_VARIANT}"), c, true));
            }
            if i == 0 && spec.single_env_comparison {
                runs.push(("mm-degat-single".into(), spec.train_config(ModelKind::MmDegat, scenario, seed, 1), false));
            }
            for (label, config, evaluate) in runs {
                let file = format!("{sname}-{label}-s{seed}.json");
                let out = format!("{RUNS}/{sname}/{label}/seed{seed}");
                let steps = (config.episodes * config.ppo.actors * config.scenario.episode_slots) as f64;
                let single = if config.ppo.actors == 1 { SINGLE_ACTOR_FACTOR } else { 1.0 };
                plan.estimate_s += steps
                    * train_seconds_per_step(config.model.kind, spec.tiny)
                    * single
                    * size_factor(&config.scenario);
                // `--resume`: a job run again (requeued, restarted) continues its run, or starts
                // it when there is nothing to continue. No `--quiet`: without a terminal the
                // job logs a progress line every tenth of the run.
                plan.train
                    .push(format!("mmdegat train --config configs/{file} --out {out} --threads {threads} --resume"));
                if evaluate {
                    plan.eval.push(format!(
                        "mmdegat eval --checkpoint {out}/checkpoint.json --episodes {}{split_flag} --out {out} --threads {threads}",
                        spec.eval_episodes
                    ));
                    // Twice: with the mean action and with sampled actions.
                    plan.estimate_s += 2.0
                        * (spec.eval_episodes * config.scenario.episode_slots) as f64
                        * eval_seconds_per_step(Some(config.model.kind), spec.tiny);
                }
                plan.train_configs.push((file, config));
            }
            // Greedy (the paper's baseline), and two reference points that are not in the paper:
            // uniform random actions and the hand-written patrol policy (references, not ceilings).
            let rules: &[&str] = if spec.ablation { &[] } else { &["greedy", "random", "patrol"] };
            for rule in rules {
                plan.eval.push(format!(
                    "mmdegat eval --policy {rule} --config configs/{sfile} --seed {seed} --episodes {}{split_flag} --out {RUNS}/{sname}/{rule}/seed{seed} --threads {threads}",
                    spec.eval_episodes
                ));
                plan.estimate_s += (spec.eval_episodes * spec.scenario(scenario).episode_slots) as f64
                    * eval_seconds_per_step(None, spec.tiny);
            }
        }
    }
    plan
}

/// Human-readable duration.
pub fn hms(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    format!("{}h {:02}m {:02}s", s / 3600, (s / 60) % 60, s % 60)
}

fn text_lines(lines: &[String]) -> String {
    lines.iter().map(|l| format!("{l}\n")).collect()
}

/// The Slurm array body: runs line `$SLURM_ARRAY_TASK_ID` of the job list given as `$1`.
///
/// `exec` makes mmdegat the batch shell, so Slurm's SIGTERM (preemption, requeue) reaches it: a
/// training job writes its checkpoint and exits 143, and run again (`--requeue`) it resumes.
/// `--signal=B:TERM@300` sends that SIGTERM 5 minutes before the time limit too, so that the
/// update in flight can finish before the SIGKILL that follows the limit. `--open-mode=append`
/// keeps the log of the earlier attempts.
fn sbatch() -> String {
    "#!/usr/bin/env bash\n\
     #SBATCH --cpus-per-task=2\n\
     #SBATCH --time=48:00:00\n\
     #SBATCH --requeue\n\
     #SBATCH --signal=B:TERM@300\n\
     #SBATCH --open-mode=append\n\
     # Runs line SLURM_ARRAY_TASK_ID of the job list $1, from the plan directory.\n\
     set -euo pipefail\n\
     line=$(sed -n \"${SLURM_ARRAY_TASK_ID}p\" \"$1\")\n\
     exec ${MMDEGAT:-mmdegat} ${line#mmdegat }\n"
        .to_owned()
}

/// Submits training, then evaluation (after all training succeeds), then the report.
fn slurm(plan: &Plan) -> String {
    let mut s = String::from(
        "#!/usr/bin/env bash\n\
         # Submit the plan to Slurm from the plan directory: `bash slurm.sh`.\n\
         # Set MMDEGAT to the binary's path if `mmdegat` is not on PATH on the nodes.\n\
         set -euo pipefail\n\
         cd \"$(dirname \"$0\")\"\n",
    );
    let _ = writeln!(s, "train=$(sbatch --parsable --array=1-{} {SBATCH} {TRAIN_JOBS})", plan.train.len());
    let _ = writeln!(
        s,
        "eval=$(sbatch --parsable --dependency=afterok:$train --array=1-{} {SBATCH} {EVAL_JOBS})",
        plan.eval.len()
    );
    let _ = writeln!(s, "sbatch --dependency=afterok:$eval --wrap \"${{MMDEGAT:-mmdegat}} report {RUNS} --out .\"");
    s
}

/// Whether two job lists hold the same jobs: equal line by line once the flags that change how
/// a job runs but not what it writes are dropped. Plans written before the lines were
/// requeue-safe had `--quiet` and no `--resume`; such a plan is the same plan, rewritten. The
/// evaluations' `--split` is dropped too: each split writes its own files
/// ([`super::layout::eval_file`]), so one plan's runs can be evaluated on both.
fn same_jobs(a: &str, b: &str) -> bool {
    let jobs = |text: &str| -> Vec<Vec<String>> {
        text.lines()
            .map(|l| {
                let mut words = Vec::new();
                let mut it = l.split_whitespace();
                while let Some(w) = it.next() {
                    match w {
                        "--resume" | "--quiet" => {}
                        "--split" => {
                            it.next();
                        }
                        _ => words.push(w.to_owned()),
                    }
                }
                words
            })
            .collect()
    };
    jobs(a) == jobs(b)
}

/// Writes the plan into `dir`: configs, job lists, Slurm scripts. Refuses to replace a
/// different plan already there unless `force`.
pub fn write(plan: &Plan, dir: &Path, force: bool) -> Result<()> {
    let train = text_lines(&plan.train);
    let existing = dir.join(TRAIN_JOBS);
    if existing.exists() && !force {
        let old = std::fs::read_to_string(&existing).map_err(io_err(&existing))?;
        let old_eval = std::fs::read_to_string(dir.join(EVAL_JOBS)).unwrap_or_default();
        if !same_jobs(&old, &train) || !same_jobs(&old_eval, &text_lines(&plan.eval)) {
            return Err(ExpError::Occupied(dir.display().to_string(), format!("a different plan in {TRAIN_JOBS}")));
        }
    }
    let configs = dir.join("configs");
    std::fs::create_dir_all(&configs).map_err(io_err(&configs))?;
    for (file, config) in &plan.train_configs {
        write_atomic(&configs.join(file), to_json(config)?.as_bytes())?;
    }
    for (file, config) in &plan.scenario_configs {
        write_atomic(&configs.join(file), to_json(config)?.as_bytes())?;
    }
    write_atomic(&dir.join(TRAIN_JOBS), train.as_bytes())?;
    write_atomic(&dir.join(EVAL_JOBS), text_lines(&plan.eval).as_bytes())?;
    write_atomic(&dir.join(SBATCH), sbatch().as_bytes())?;
    write_atomic(&dir.join(SLURM), slurm(plan).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::presets::ReproPreset;

    #[test]
    fn a_zone_scenario_adds_degat_ppo_on_the_zone_graph_and_a_zone_free_one_does_not() {
        let mut spec = ReproPreset::Study.spec();
        let free = build(&spec, 1, Split::Test);
        assert!(free.train_configs.iter().all(|(_, c)| c.variant.is_none() && !c.scenario.zone_graph));
        spec.scenarios = vec![crate::env::Preset::K4N100Wall];
        let zoned = build(&spec, 1, Split::Test);
        let graph: Vec<&TrainConfig> =
            zoned.train_configs.iter().map(|(_, c)| c).filter(|c| c.scenario.zone_graph).collect();
        assert_eq!(graph.len(), spec.seeds.len());
        for c in graph {
            assert_eq!((c.model.kind, c.method_label().as_str()), (ModelKind::DegatPpo, "degat-ppo/zone-graph"));
            // The same scenario as the blind runs of its seed but for the flag, so one table.
            let blind = zoned
                .train_configs
                .iter()
                .find(|(_, b)| b.seed == c.seed && b.model.kind == ModelKind::DegatPpo && b.variant.is_none())
                .unwrap();
            assert_eq!(crate::env::ScenarioConfig { zone_graph: false, ..c.scenario.clone() }, blind.1.scenario);
            let hash = crate::experiment::presets::scenario_hash;
            assert_eq!(hash(&c.scenario).unwrap(), hash(&blind.1.scenario).unwrap());
        }
        assert!(zoned.train.iter().any(|l| l.contains("runs/k4n100-wall/degat-ppo-zone-graph/seed1 ")));
    }

    #[test]
    fn the_ablation_plan_trains_mm_degat_and_each_departure_undone() {
        let plan = build(&ReproPreset::Ablation.spec(), 1, Split::Test);
        // k4n100, 3 seeds, the preset's run and 10 variants each; no rule-based evaluation.
        assert_eq!((plan.train.len(), plan.eval.len()), (33, 33));
        assert!(plan.eval.iter().all(|l| l.contains("--checkpoint")));
        let s1: Vec<&TrainConfig> = plan.train_configs.iter().filter(|(_, c)| c.seed == 1).map(|(_, c)| c).collect();
        let base = s1.iter().find(|c| c.variant.is_none()).unwrap();
        assert_eq!(base.model.kind, ModelKind::MmDegat);
        for c in s1.iter().filter(|c| c.variant.is_some()) {
            let departures = |x: &TrainConfig| crate::experiment::paper::departures(x).len();
            // Every row undoes a departure but the frozen-gate probe, which adds one.
            if c.variant.as_deref() == Some("frozen-gate") {
                assert_eq!(departures(c), departures(base) + 1);
            } else {
                assert!(departures(c) < departures(base), "{:?} undoes a departure", c.variant);
            }
            let name = c.variant.clone().unwrap_or_default();
            assert!(plan.train.iter().any(|l| l.contains(&format!("runs/k4n100/mm-degat-{name}/seed1 "))), "{name}");
        }
        let literal = s1.iter().find(|c| c.variant.as_deref() == Some("paper-literal")).unwrap();
        assert_eq!(
            crate::experiment::paper::departures(literal).iter().filter(|(k, _, _)| k.starts_with("ppo.")).count(),
            0
        );
        assert_eq!(literal.episodes, base.episodes, "the study's budget");
    }

    #[test]
    fn test_split_plans_evaluate_on_test_and_are_the_same_plan_as_validation_ones() {
        let spec = ReproPreset::Smoke.spec();
        let (v, t) = (build(&spec, 1, Split::Validation), build(&spec, 1, Split::Test));
        assert_eq!(v.train, t.train);
        assert!(v.eval.iter().all(|l| !l.contains("--split")), "validation lines keep their old text");
        assert!(t.eval.iter().all(|l| l.contains(" --split test ")), "{:?}", t.eval);
        // One plan's runs may be evaluated on both splits (each writes its own files) ...
        assert!(same_jobs(&text_lines(&v.eval), &text_lines(&t.eval)));
        // ... but another evaluation count is another plan.
        let fewer = PresetSpec { eval_episodes: 1, ..spec.clone() };
        assert!(!same_jobs(&text_lines(&v.eval), &text_lines(&build(&fewer, 1, Split::Test).eval)));
    }
}
