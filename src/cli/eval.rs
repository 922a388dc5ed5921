//! `mmdegat eval`: evaluate a checkpoint or a rule-based policy over evaluation episodes and
//! print Fairness, Efficiency (normalised) and Composite as mean ± 95% CI (Student t). With
//! `--out DIR` it writes the result beside the checkpoint's run or into a directory of its own,
//! named by scenario ([`crate::experiment::layout::eval_file`]).

use std::path::PathBuf;

use crate::env::ScenarioConfig;
use crate::experiment::evaluation::{self, EvalJob, EvalResult, EvalSummary, PolicyChoice};
use crate::experiment::presets::{parse_scenario, scenario_label};
use crate::experiment::split::Split;
use crate::experiment::ExpError;

use super::CliError;

/// Arguments of `mmdegat eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// A training checkpoint (checkpoint.json) to evaluate, with its mean action and with sampled
    /// actions on the same layouts.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// A rule-based policy instead: greedy, random or patrol (patrol is a hand-written reference,
    /// not a method of the paper).
    #[arg(long)]
    pub policy: Option<String>,
    /// A scenario preset (default: the checkpoint's scenario, or k4n100).
    #[arg(long)]
    pub scenario: Option<String>,
    /// A ScenarioConfig JSON file instead of --scenario.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Evaluation episodes (seeds derived from the run seed and the split).
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Which layouts: validation (for every decision) or test (for final tables only; never
    /// choose a setting by its numbers). docs/USAGE.md, "Splits".
    #[arg(long, default_value = "validation")]
    pub split: Split,
    /// Explicit episode seeds, comma-separated (overrides --episodes); validation layouts, which
    /// must lie outside the test range.
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
    /// The run seed the evaluation belongs to (default: the checkpoint's, or 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Rayon threads (episodes run in parallel; results do not depend on it).
    #[arg(long, default_value_t = 2, value_parser = super::thread_count)]
    pub threads: usize,
    /// Write the evaluation into DIR: eval.json for a rule-based policy or a checkpoint on its
    /// own scenario, `eval_<scenario>_<hash>.json` for a checkpoint on another scenario.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Overwrite an existing evaluation file of the same name.
    #[arg(long)]
    pub force: bool,
    /// Print the result as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

fn job(args: &EvalArgs) -> Result<EvalJob, CliError> {
    let policy = match (&args.checkpoint, &args.policy) {
        (Some(c), None) => PolicyChoice::Checkpoint(c.clone()),
        (None, Some(p)) => PolicyChoice::rule(p)?,
        _ => {
            return Err(ExpError::Usage(
                "give exactly one of --checkpoint FILE or --policy greedy|random|patrol".into(),
            )
            .into())
        }
    };
    let scenario = match (&args.scenario, &args.config) {
        (Some(_), Some(_)) => return Err(ExpError::Usage("give --scenario or --config, not both".into()).into()),
        (Some(name), None) => Some(parse_scenario(name)?.config()),
        (None, Some(path)) => Some(ScenarioConfig::from_file(path)?),
        (None, None) => None,
    };
    Ok(EvalJob {
        policy,
        scenario,
        seeds: args.seeds.clone(),
        episodes: args.episodes,
        split: args.split,
        seed: args.seed,
        threads: args.threads,
        out: args.out.clone(),
        force: args.force,
    })
}

/// The result as a plain-text table: one column for a rule-based policy, the mean-action and
/// sampled-action columns side by side for a learned one.
pub fn table(r: &EvalResult) -> String {
    let s = &r.summary;
    type Cell = fn(&EvalSummary) -> String;
    let rows: [(&str, Cell); 4] = [
        ("Fairness  ", |s| s.fairness.display(4)),
        ("Efficiency", |s| s.efficiency.display(4)),
        ("Composite ", |s| s.composite.display(4)),
        ("Reward    ", |s| s.reward.display(3)),
    ];
    // The scenario's hash tells it from others of its size, as the report does.
    let scenario =
        r.manifest.scenario.as_ref().and_then(|s| scenario_label(s).ok()).unwrap_or_else(|| r.scenario.clone());
    let mut out = format!(
        "{} on {} (run seed {}, {} episodes, {} split), mean ± 95% CI:\n",
        r.method,
        scenario,
        r.seed,
        r.episodes.len(),
        r.split
    );
    match &r.sampled {
        None => rows.iter().for_each(|(name, f)| out += &format!("  {name}  {}\n", f(s))),
        Some(sampled) => {
            out += &format!("  {:<10}  {:<22}  {}\n", "", "mean action", "sampled action");
            for (name, f) in &rows {
                out += &format!("  {name}  {:<22}  {}\n", f(s), f(&sampled.summary));
            }
        }
    }
    out
}

/// Runs `mmdegat eval`.
pub fn run(args: &EvalArgs) -> Result<(), CliError> {
    let result = evaluation::eval(&job(args)?)?;
    if args.json {
        let text = serde_json::to_string_pretty(&result).map_err(CliError::Json)?;
        println!("{text}");
    } else {
        print!("{}", table(&result));
    }
    Ok(())
}
