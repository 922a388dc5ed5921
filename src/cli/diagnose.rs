//! `mmdegat diagnose`: what pulls on each branch of a checkpoint's network. For the update after
//! the checkpoint it prints, per parameter group, the gradient norms of the policy (clipped
//! surrogate) and value terms of the PPO loss, and with `--against OLDER` how far each group moved
//! since an older checkpoint of the same run ([`crate::rl::diagnose`]). Nothing is written.

use std::path::PathBuf;

use crate::experiment::run::load_checkpoint;
use crate::experiment::{pool, ExpError};
use crate::rl::diagnose::{diagnose, distance_moved};

use super::CliError;

/// Arguments of `mmdegat diagnose`.
#[derive(Debug, Clone, clap::Args)]
pub struct DiagnoseArgs {
    /// The training checkpoint to look into.
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// An older checkpoint of the same network: also print how far each group moved since.
    #[arg(long)]
    pub against: Option<PathBuf>,
    /// Rayon threads (results do not depend on it).
    #[arg(long, default_value_t = 2, value_parser = super::thread_count)]
    pub threads: usize,
}

/// Runs `mmdegat diagnose`.
pub fn run(args: &DiagnoseArgs) -> Result<(), CliError> {
    let mut loaded = load_checkpoint(&args.checkpoint)?;
    let moved = match &args.against {
        Some(path) => {
            let older = load_checkpoint(path)?;
            let moved = distance_moved(older.trainer.model(), loaded.trainer.model()).map_err(ExpError::Nn)?;
            Some((older.trainer.updates_done(), moved))
        }
        None => None,
    };
    let d = pool(args.threads)?.install(|| diagnose(&mut loaded.trainer)).map_err(ExpError::Train)?;
    println!(
        "{}: {} after update {}, the next update's data in {} minibatches",
        args.checkpoint.display(),
        loaded.config.model.kind.name(),
        d.update,
        d.minibatches
    );
    if let Some([g, i]) = d.gate {
        println!("fusion gate: graph {g:.3}, image {i:.3}");
    }
    println!("gradient norms: |mean over minibatches| and mean |minibatch|, policy and value terms");
    let moved_head = moved.as_ref().map_or(String::new(), |(u, _)| format!("  moved since {u}"));
    println!(
        "{:<14} {:>8}  {:>11} {:>11}  {:>11} {:>11}{moved_head}",
        "group", "params", "policy", "value", "policy mb", "value mb"
    );
    for g in &d.groups {
        let moved = moved
            .as_ref()
            .and_then(|(_, m)| m.iter().find(|(n, _)| *n == g.group))
            .map_or(String::new(), |(_, x)| format!("  {x:>14.4}"));
        println!(
            "{:<14} {:>8}  {:>11.3e} {:>11.3e}  {:>11.3e} {:>11.3e}{moved}",
            g.group, g.params, g.policy_mean, g.value_mean, g.policy_minibatch, g.value_minibatch
        );
    }
    Ok(())
}
