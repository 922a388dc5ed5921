//! `mmdegat train`: resolve a training config from a preset, a scenario, a config file and
//! flags, then run it into a run directory (see [`crate::experiment::layout`] for the files).

use std::path::PathBuf;

use crate::env::{ConfigError, ScenarioConfig};
use crate::experiment::interrupt;
use crate::experiment::presets::{model_config, parse_model, parse_scenario, ReproPreset, TINY_IMAGE};
use crate::experiment::run::{self, Existing, TrainJob};
use crate::experiment::{parse_json, read_text, ExpError};
use crate::nn::{GateInit, ModelConfig, ModelKind};
use crate::rl::{DistMode, TrainConfig};

use super::CliError;

/// Arguments of `mmdegat train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// The network: mm-degat, cnn-ppo, degat-ppo or gcn-ppo (default mm-degat).
    #[arg(long)]
    pub model: Option<String>,
    /// A scenario preset: k3n100, k4n100 (default), k5n100 or k4n150, or one with no-fly zones
    /// (k4n100-wall, k4n100-blocks, k4n100-wide-wall).
    #[arg(long)]
    pub scenario: Option<String>,
    /// A JSON file holding either a full TrainConfig (keys `scenario`, `model`, `ppo`, `seed`,
    /// `episodes`, `fixed_scenario_seed`) or a ScenarioConfig (missing fields take defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Training sizes of a reproduction preset: quick, study or paper (default: paper = Table II).
    #[arg(long)]
    pub preset: Option<String>,
    /// The run seed (default 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Episodes per actor.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Parallel actors (environments).
    #[arg(long)]
    pub actors: Option<usize>,
    /// Distributed mode: sync (default) or paper (Alg. 2-3 with U = actors).
    #[arg(long)]
    pub mode: Option<String>,
    /// Episode length T_max in slots.
    #[arg(long)]
    pub slots: Option<usize>,
    /// Use the small network on a 16x16 image (for tests and smoke runs).
    #[arg(long, hide = true)]
    pub tiny: bool,
    /// Rayon threads (results do not depend on it).
    #[arg(long, default_value_t = 2, value_parser = super::thread_count)]
    pub threads: usize,
    /// The run directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the run in --out from its checkpoint (start it when there is none yet). Config
    /// flags must describe the recorded run; --episodes N changes its length to N episodes.
    #[arg(long)]
    pub resume: bool,
    /// Overwrite a previous run in --out.
    #[arg(long)]
    pub force: bool,
    /// Write the checkpoint every this many updates, at the next episode boundary (and at the end).
    #[arg(long, default_value_t = 10)]
    pub checkpoint_every: u64,
    /// Stop after this many updates of this invocation (counted from where --resume picks up,
    /// not from the run's start), or at the next episode boundary after them (checkpoint
    /// written); continue later with --resume.
    #[arg(long)]
    pub max_updates: Option<u64>,
    /// No progress (a bar on a terminal, otherwise a line every tenth of the run and every 30 s).
    #[arg(long)]
    pub quiet: bool,
    /// Plain progress lines even on a terminal (set by `reproduce --jobs`, not a flag).
    #[arg(skip)]
    pub progress_lines: bool,
}

fn parse_mode(s: &str) -> Result<DistMode, ExpError> {
    match s {
        "sync" => Ok(DistMode::Sync),
        "paper" => Ok(DistMode::Paper),
        other => Err(ExpError::Unknown { what: "mode", name: other.into(), expected: "sync, paper".into() }),
    }
}

/// What a `--config` file held.
enum ConfigFile {
    /// A full training config; `derived_uavs` when `model.num_uavs` was absent and taken from
    /// the scenario.
    Train { config: Box<TrainConfig>, derived_uavs: bool },
    /// A scenario config, with the fields the file sets (the others took their defaults).
    Scenario { config: Box<ScenarioConfig>, set: Vec<String> },
}

/// Reads `--config`: a full training config when it has a `scenario`, `model` or `ppo` key, a
/// scenario config otherwise. A value of the wrong type or an unknown field is named by its path
/// in the file, with the line and column.
///
/// A training config's `model.num_uavs` follows `scenario.num_uavs`: taken from it when the
/// file leaves it out (a mismatch is refused with the other checks, [`crate::rl::Trainer::new`]).
fn read_config_file(path: &std::path::Path) -> Result<ConfigFile, CliError> {
    let text = read_text(path)?;
    let malformed = |what, message: String| ExpError::Malformed { path: path.display().to_string(), what, message };
    let mut value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| malformed("config (not JSON)", e.to_string()))?;
    if value.get("scenario").is_some() || value.get("model").is_some() || value.get("ppo").is_some() {
        let uavs = value
            .pointer("/scenario/num_uavs")
            .cloned()
            .unwrap_or_else(|| serde_json::Value::from(ScenarioConfig::default().num_uavs));
        let derived_uavs = match value.get_mut("model").and_then(|m| m.as_object_mut()) {
            Some(model) if !model.contains_key("num_uavs") => {
                model.insert("num_uavs".into(), uavs);
                true
            }
            _ => false,
        };
        // Parsed from the text, not from `value`, so that errors keep their line and column; a
        // file given a derived field has none to keep for it and is parsed as changed.
        let bytes = if derived_uavs {
            serde_json::to_vec(&value).map_err(|e| malformed("training config", e.to_string()))?
        } else {
            text.into_bytes()
        };
        let config: TrainConfig = parse_json(&bytes).map_err(|m| malformed("training config", m))?;
        Ok(ConfigFile::Train { config: Box::new(config), derived_uavs })
    } else {
        let config = ScenarioConfig::from_json_str(&text)
            .map_err(|e| ConfigError::File { path: path.display().to_string(), source: Box::new(e) })?;
        // `from_json_str` accepted an object, so the keys are the fields the file sets.
        let set = value.as_object().map(|o| o.keys().cloned().collect()).unwrap_or_default();
        Ok(ConfigFile::Scenario { config: Box::new(config), set })
    }
}

/// Where each value of a resolved config came from, by field (`scenario.image_cells`, `ppo`, ...),
/// in the order they were set; a later source of a field replaces the earlier.
#[derive(Debug, Default)]
struct Sources(Vec<(String, String)>);

impl Sources {
    fn set(&mut self, field: &str, source: &str) {
        self.0.retain(|(f, _)| f != field);
        self.0.push((field.to_owned(), source.to_owned()));
    }

    /// One line: `config: a, b from X; c from Y; everything else default`.
    fn line(&self) -> String {
        let mut groups: Vec<(&str, Vec<&str>)> = Vec::new();
        for (field, source) in &self.0 {
            match groups.iter_mut().find(|(s, _)| s == source) {
                Some((_, fields)) => fields.push(field),
                None => groups.push((source, vec![field])),
            }
        }
        let parts: Vec<String> = groups.iter().map(|(s, f)| format!("{} from {s}", f.join(", "))).collect();
        format!("config: {}; everything else default", parts.join("; "))
    }
}

/// The training config the arguments describe.
///
/// A scenario config file takes the preset's training sizes (default: the paper preset) for the
/// fields it leaves out: fields the file sets win, those it leaves out take the preset's value
/// (`episode_slots`, `uav_velocity_features`, `difference_reward`, and `image_cells` for the
/// small network), the rest
/// the defaults. The network is the preset's, reading the scenario's image size and node
/// features. Flags override all of these.
pub fn resolve(args: &TrainArgs) -> Result<TrainConfig, CliError> {
    resolve_with_sources(args).map(|(config, _)| config)
}

/// [`resolve`], with the account of where each value came from.
fn resolve_with_sources(args: &TrainArgs) -> Result<(TrainConfig, Sources), CliError> {
    let preset = match &args.preset {
        Some(p) => p.parse::<ReproPreset>()?,
        None => ReproPreset::Paper,
    };
    let spec = preset.spec();
    let preset_source =
        if args.preset.is_some() { format!("preset {}", preset.name()) } else { "the default preset paper".into() };
    let kind = args.model.as_deref().map(parse_model).transpose()?;
    let file = args.config.as_deref().map(read_config_file).transpose()?;
    let file_source = args.config.as_deref().map(|p| p.display().to_string()).unwrap_or_default();
    if args.scenario.is_some() && args.config.is_some() {
        return Err(ExpError::Usage("give --scenario or --config, not both".into()).into());
    }
    let mut sources = Sources::default();
    let mut config = match file {
        Some(ConfigFile::Train { .. }) if args.preset.is_some() => {
            return Err(ExpError::Usage(
                "--preset sizes a run built from --scenario or a scenario config; a full training config already fixes them"
                    .into(),
            )
            .into())
        }
        Some(ConfigFile::Train { config, derived_uavs }) => {
            sources.set("every field", &file_source);
            if derived_uavs {
                sources.set("model.num_uavs", "scenario.num_uavs");
            }
            *config
        }
        other => {
            let kind = kind.unwrap_or(crate::nn::ModelKind::MmDegat);
            let scenario = match other {
                Some(ConfigFile::Scenario { config, set }) => {
                    let mut scenario = *config;
                    for field in &set {
                        sources.set(&format!("scenario.{field}"), &file_source);
                    }
                    let unset = |field: &str| !set.iter().any(|f| f == field);
                    if let (Some(slots), true) = (spec.episode_slots, unset("episode_slots")) {
                        scenario.episode_slots = slots;
                        sources.set("scenario.episode_slots", &preset_source);
                    }
                    if spec.tiny && unset("image_cells") {
                        scenario.image_cells = TINY_IMAGE;
                        sources.set("scenario.image_cells", &preset_source);
                    }
                    if unset("uav_velocity_features") {
                        scenario.uav_velocity_features = spec.velocity_features;
                        sources.set("scenario.uav_velocity_features", &preset_source);
                    }
                    if unset("difference_reward") {
                        scenario.difference_reward = spec.difference_reward;
                        sources.set("scenario.difference_reward", &preset_source);
                    }
                    scenario
                }
                _ => {
                    let name = args.scenario.as_deref().unwrap_or("k4n100");
                    let source = if args.scenario.is_some() { "--scenario" } else { "the default scenario" };
                    sources.set(&format!("scenario ({name})"), source);
                    if spec.episode_slots.is_some() {
                        sources.set("scenario.episode_slots", &preset_source);
                    }
                    if spec.tiny {
                        sources.set("scenario.image_cells", &preset_source);
                    }
                    sources.set("scenario.uav_velocity_features", &preset_source);
                    sources.set("scenario.difference_reward", &preset_source);
                    spec.scenario(parse_scenario(name)?)
                }
            };
            let mut model = spec.model_config(kind, &scenario);
            // The network reads the images the scenario renders, whatever size the file chose.
            model.cnn.image_size = scenario.image_cells;
            sources.set("model", &preset_source);
            sources.set("model.num_uavs", "scenario.num_uavs");
            sources.set("model.node_dim", "scenario.uav_velocity_features");
            sources.set("model.cnn.image_size", "scenario.image_cells");
            sources.set("ppo", &preset_source);
            sources.set("episodes", &preset_source);
            let ppo = spec.ppo_config(spec.actors);
            TrainConfig { scenario, model, ppo, seed: 1, episodes: spec.episodes, fixed_scenario_seed: None, variant: None }
        }
    };
    let flag = "flags";
    if let Some(k) = kind {
        config.model.kind = k;
        sources.set("model.kind", flag);
        // Only MM-DEGAT has a fusion gate: a config written for it keeps its other settings
        // under another --model, and its gate init goes back to the only one that kind has.
        if k != ModelKind::MmDegat && config.model.gate_init != GateInit::Random {
            config.model.gate_init = GateInit::Random;
            sources.set("model.gate_init", "--model (only mm-degat has a fusion gate)");
        }
    }
    if let Some(s) = args.seed {
        config.seed = s;
        sources.set("seed", flag);
    }
    if let Some(e) = args.episodes {
        config.episodes = e;
        sources.set("episodes", flag);
    }
    if let Some(a) = args.actors {
        config.ppo.actors = a;
        sources.set("ppo.actors", flag);
    }
    if let Some(m) = &args.mode {
        config.ppo.mode = parse_mode(m)?;
        sources.set("ppo.mode", flag);
    }
    if let Some(s) = args.slots {
        config.scenario.episode_slots = s;
        sources.set("scenario.episode_slots", flag);
    }
    if args.tiny {
        config.scenario.image_cells = TINY_IMAGE;
        let (critic_head, gate_init) = (config.model.critic_head, config.model.gate_init);
        config.model =
            ModelConfig { critic_head, gate_init, ..model_config(config.model.kind, &config.scenario, true) };
        sources.set("scenario.image_cells", "--tiny");
        sources.set("model", "--tiny");
    }
    if config.episodes == 0 {
        return Err(ExpError::Usage("--episodes must be at least 1".into()).into());
    }
    Ok((config, sources))
}

/// Runs `mmdegat train`.
///
/// SIGINT and SIGTERM stop it after the update in flight (at the next episode boundary), with
/// the checkpoint and CSVs written as `--max-updates` writes them; the error it then returns
/// says how to continue, and `main` exits 130 (SIGINT) or 143 (SIGTERM). A second signal ends
/// the process at once.
///
/// `--resume` continues the run in `--out` (see [`run::train`]): with config flags other than
/// `--episodes`, the run must have been started with that config; `--episodes N` changes its
/// length; with no checkpoint yet the run starts fresh.
pub fn run(args: &TrainArgs) -> Result<(), CliError> {
    let out = args.out.clone().ok_or_else(|| ExpError::Usage("give the run directory with --out DIR".into()))?;
    let config_flags = args.model.is_some()
        || args.scenario.is_some()
        || args.config.is_some()
        || args.preset.is_some()
        || args.seed.is_some()
        || args.actors.is_some()
        || args.mode.is_some()
        || args.slots.is_some()
        || args.tiny;
    if args.resume && args.force {
        return Err(ExpError::Usage("give --resume or --force, not both".into()).into());
    }
    let (config, sources) = resolve_with_sources(args)?;
    if config.model.kind.uses_image() {
        let s = &config.scenario;
        for i in crate::env::zones::unseen_in_image(&s.no_fly_zones, s.area_side_m, s.image_cells) {
            eprintln!(
                "warning: no_fly_zones[{i}] holds no cell centre of the {0}x{0} image, so the image does not show it \
                 (UAVs are still stopped at it)",
                s.image_cells
            );
        }
    }
    let existing = match (args.resume, args.force) {
        (true, _) => Existing::Resume { check_config: config_flags, episodes: args.episodes },
        (false, true) => Existing::Replace,
        (false, false) => Existing::Refuse,
    };
    let job = TrainJob {
        config,
        existing,
        out: out.clone(),
        threads: args.threads,
        checkpoint_every: args.checkpoint_every,
        max_updates: args.max_updates,
        progress: !args.quiet,
        bar: !args.progress_lines,
        start_note: Some(sources.line()),
    };
    interrupt::install();
    let o = run::train(&job)?;
    if let Some(signal) = o.interrupted {
        return Err(CliError::Interrupted {
            signal,
            stopped: format!(
                "{}: stopped by {} after {}/{} updates, checkpoint written",
                out.display(),
                signal.name(),
                o.updates,
                o.total_updates
            ),
            resume: format!("`mmdegat train --resume --out {}`", out.display()),
        });
    }
    let state = if o.finished { "finished" } else { "stopped (continue with --resume)" };
    println!(
        "{}: {state} after {}/{} updates, {:.1} env steps/s",
        out.display(),
        o.updates,
        o.total_updates,
        o.steps_per_s
    );
    Ok(())
}
