//! `mmdegat trace`: run one episode with a rule-based policy, a trained checkpoint or recorded
//! actions (`--actions`, e.g. from the Python environment) and write it as JSON lines (first line the scenario, then one line per slot), draw it as an SVG picture,
//! and/or write an HTML page that plays it back ([`super::viewer`]).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::env::policy::{Greedy, Patrol, Policy, RandomPolicy, Replay};
use crate::env::trace::{record_episode, Trace};
use crate::env::ScenarioConfig;
use crate::experiment::presets::parse_scenario;
use crate::experiment::run::load_checkpoint;
use crate::rl::ActionMode;

use super::svg::draw_trace;
use super::viewer::write_html;
use super::CliError;

/// Arguments of `mmdegat trace`.
#[derive(Debug, clap::Args)]
pub struct TraceArgs {
    /// The policy: `greedy`, `random` (it draws from its own stream of the seed) or `patrol` (a
    /// hand-written reference, not a method of the paper).
    #[arg(long, default_value = "greedy")]
    pub policy: String,
    /// A training checkpoint to trace instead of `--policy` (its scenario, unless `--config`).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// A JSON file of actions to play back instead of `--policy`: an array with one row per slot,
    /// each row either 2K numbers (UAV k's x and y velocity at 2k and 2k+1) or K pairs. The
    /// episode runs for as many slots as there are rows (or `--steps`, if fewer).
    #[arg(long, conflicts_with_all = ["checkpoint", "policy"])]
    pub actions: Option<PathBuf>,
    /// With `--checkpoint`: act with sampled actions, as in training, instead of the mean.
    #[arg(long)]
    pub sampled: bool,
    /// The episode seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// A scenario preset (`k4n100`, `k4n150`, `k4n100-wall`, ...) instead of `--config`
    /// (default: the checkpoint's scenario, or k4n100).
    #[arg(long, conflicts_with = "config")]
    pub scenario: Option<String>,
    /// A JSON scenario config (missing fields take the defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Number of slots to simulate (default and maximum: the config's episode length).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Where to write the JSON-lines trace.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Where to draw the episode as SVG.
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// Where to write a self-contained HTML page that plays the episode back (open it in any
    /// browser; `#slot=N` at the end of its address opens slot N).
    #[arg(long)]
    pub html: Option<PathBuf>,
    /// Replace existing `--out`, `--svg` and `--html` files.
    #[arg(long)]
    pub force: bool,
}

/// Builds the policy named `name` for episode `seed`.
fn make_policy(name: &str, seed: u64) -> Result<Box<dyn Policy>, CliError> {
    match name {
        "greedy" => Ok(Box::new(Greedy::new())),
        "random" => Ok(Box::new(RandomPolicy::new(seed))),
        "patrol" => Ok(Box::new(Patrol::new())),
        other => Err(CliError::UnknownPolicy(other.to_owned())),
    }
}

/// One recorded slot of `--actions`: flat or as pairs.
#[derive(serde::Deserialize)]
#[serde(untagged)]
enum ActionRow {
    Flat(Vec<f64>),
    Pairs(Vec<[f64; 2]>),
}

/// Reads `--actions` and checks every row against the scenario's K UAVs and T_max slots.
fn read_actions(path: &Path, config: &ScenarioConfig) -> Result<Replay, CliError> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    let mut de = serde_json::Deserializer::from_str(&text);
    let rows: Vec<ActionRow> = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        CliError::Invalid(format!(
            "{}: at {}: expected an array of rows, each 2K numbers or K [x, y] pairs ({})",
            path.display(),
            e.path(),
            e.inner()
        ))
    })?;
    let expected = 2 * config.num_uavs;
    if rows.len() > config.episode_slots {
        return Err(CliError::Invalid(format!(
            "{}: {} rows of actions, but an episode has {} slots",
            path.display(),
            rows.len(),
            config.episode_slots
        )));
    }
    let actions = rows
        .into_iter()
        .enumerate()
        .map(|(t, row)| {
            let flat = match row {
                ActionRow::Flat(v) => v,
                ActionRow::Pairs(p) => p.into_iter().flatten().collect(),
            };
            if flat.len() == expected {
                Ok(flat)
            } else {
                Err(CliError::Invalid(format!(
                    "{}: row {t} has {} numbers; the scenario's {} UAVs need {expected}",
                    path.display(),
                    flat.len(),
                    config.num_uavs
                )))
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Replay::new(actions))
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> CliError + '_ {
    move |source| CliError::Io { path: path.display().to_string(), source }
}

/// Writes `trace` to `path`: the header, then one line per slot.
fn write_jsonl(trace: &Trace, path: &Path) -> Result<(), CliError> {
    let file = File::create(path).map_err(io_error(path))?;
    let mut w = BufWriter::new(file);
    serde_json::to_writer(&mut w, &trace.header).map_err(CliError::Json)?;
    writeln!(w).map_err(io_error(path))?;
    for slot in &trace.slots {
        serde_json::to_writer(&mut w, slot).map_err(CliError::Json)?;
        writeln!(w).map_err(io_error(path))?;
    }
    w.flush().map_err(io_error(path))
}

/// Runs `mmdegat trace`.
pub fn run(args: &TraceArgs) -> Result<(), CliError> {
    if args.out.is_none() && args.svg.is_none() && args.html.is_none() {
        return Err(CliError::NoOutput);
    }
    // Checked before the episode runs, so a refusal costs nothing and writes nothing.
    if !args.force {
        if let Some(path) = [&args.out, &args.svg, &args.html].into_iter().flatten().find(|p| p.exists()) {
            return Err(CliError::Exists(path.display().to_string()));
        }
    }
    let (mut policy, trained_on) = match &args.checkpoint {
        Some(path) => {
            let c = load_checkpoint(path)?;
            let mode = if args.sampled { ActionMode::Sampled } else { ActionMode::Mean };
            let learned = c.trainer.policy().with_mode(mode);
            (Box::new(learned) as Box<dyn Policy>, Some(c.config.scenario))
        }
        None if args.sampled => return Err(CliError::Usage("--sampled goes with --checkpoint".into())),
        None => (make_policy(&args.policy, args.seed)?, None),
    };
    let mut config = match (&args.scenario, &args.config, &trained_on) {
        (Some(name), _, _) => parse_scenario(name)?.config(),
        (None, Some(path), _) => ScenarioConfig::from_file(path)?,
        (None, None, Some(scenario)) => scenario.clone(),
        (None, None, None) => ScenarioConfig::default(),
    };
    if let Some(t) = &trained_on {
        // Which node features and nodes the observation carries belongs to the network, not the
        // layout.
        config.uav_velocity_features = t.uav_velocity_features;
        config.zone_graph = t.zone_graph;
    }
    if let Some(t) = &trained_on {
        if (t.num_uavs, t.image_cells) != (config.num_uavs, config.image_cells) {
            return Err(CliError::Usage(format!(
                "the checkpoint drives {} UAVs on {}-cell images; the scenario has {} UAVs and {}-cell images \
                 (a --config with \"image_cells\": {} gives it images it can read; the UAV count is fixed)",
                t.num_uavs, t.image_cells, config.num_uavs, config.image_cells, t.image_cells
            )));
        }
    }
    let steps = match &args.actions {
        Some(path) => {
            let replay = read_actions(path, &config)?;
            let steps = match args.steps {
                Some(s) if s > replay.len() => {
                    return Err(CliError::Usage(format!(
                        "--steps {s} but {} holds {} rows of actions",
                        path.display(),
                        replay.len()
                    )))
                }
                Some(s) => s,
                None => replay.len(),
            };
            policy = Box::new(replay);
            steps
        }
        None => args.steps.unwrap_or(config.episode_slots),
    };
    let trace = record_episode(config, policy.as_mut(), args.seed, steps)?;
    if let Some(path) = &args.out {
        write_jsonl(&trace, path)?;
    }
    if let Some(path) = &args.svg {
        draw_trace(&trace, path)?;
    }
    if let Some(path) = &args.html {
        write_html(&trace, path)?;
    }
    if let Some(last) = trace.slots.last() {
        println!(
            "{} seed {}: {} slots, fairness {:.4}, efficiency {:.1} bit/J (norm {:.4}), composite {:.4}",
            trace.header.policy,
            trace.header.seed,
            trace.slots.len(),
            last.kpis.fairness,
            last.kpis.efficiency_bit_per_j,
            last.kpis.efficiency_norm,
            last.kpis.composite
        );
    }
    Ok(())
}
