//! `mmdegat reproduce`: build a preset's grid of jobs, write it as a plan (job lists and a
//! Slurm script), and, unless only the plan was asked for, run every job here and report.
//!
//! The local runner parses each job line with the same parser as the command line and runs it
//! with paths taken relative to the plan directory; finished jobs are skipped and interrupted
//! training runs resumed (the lines carry `--resume`), so an interrupted `reproduce` continues
//! where it stopped. SIGINT or SIGTERM stops it after the training update in flight (or the
//! evaluation in flight), checkpoint written, and it exits 130 or 143 (see [`super::train::run`]).

use std::path::{Path, PathBuf};

use clap::Parser;

use crate::experiment::interrupt;
use crate::experiment::layout::{EVAL, MANIFEST};
use crate::experiment::plan::{self, hms, RUNS};
use crate::experiment::presets::{parse_scenario, ReproPreset};
use crate::experiment::{report, ExpError};

use super::{Cli, CliError, Command};

/// Arguments of `mmdegat reproduce`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReproduceArgs {
    /// quick (minutes), study (about an hour a scenario), paper (Table II) or smoke (seconds, for tests).
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// Run everything into this directory (plan, runs/, REPORT.md); default `results/PRESET`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Only write the plan (job lists, Slurm script) into this directory and print the estimate.
    #[arg(long)]
    pub plan: Option<PathBuf>,
    /// Rayon threads per job.
    #[arg(long, default_value_t = 2, value_parser = super::thread_count)]
    pub threads: usize,
    /// Replace a different plan and re-run every job from scratch.
    #[arg(long)]
    pub force: bool,
    /// Only these of the preset's scenarios (comma-separated, e.g. `k4n100`); default all. The
    /// Fig. 3 single-environment run belongs to the first of them.
    #[arg(long, value_delimiter = ',')]
    pub scenarios: Vec<String>,
}

/// Runs one job line of a plan, relative to `base`. Returns false when it was already done.
fn run_line(line: &str, base: &Path, force: bool) -> Result<bool, CliError> {
    let cli = Cli::try_parse_from(line.split_whitespace())
        .map_err(|e| ExpError::Usage(format!("bad job line `{line}`: {}", e.kind())))?;
    match cli.command {
        Command::Train(mut a) => {
            let out = base.join(a.out.take().unwrap_or_default());
            if !force && out.join(MANIFEST).exists() {
                return Ok(false);
            }
            // The line's --resume continues an interrupted run (or starts one); --force starts over.
            a.config = a.config.map(|c| base.join(c));
            a.resume &= !force;
            a.force = force;
            a.out = Some(out);
            super::train::run(&a)?;
        }
        Command::Eval(mut a) => {
            let out = base.join(a.out.take().unwrap_or_default());
            if !force && out.join(EVAL).exists() {
                return Ok(false);
            }
            a.checkpoint = a.checkpoint.map(|c| base.join(c));
            a.config = a.config.map(|c| base.join(c));
            a.out = Some(out);
            a.force = force;
            super::eval::run(&a)?;
        }
        _ => return Err(ExpError::Usage(format!("job line `{line}` is neither train nor eval")).into()),
    }
    Ok(true)
}

/// Runs `mmdegat reproduce`.
pub fn run(args: &ReproduceArgs) -> Result<(), CliError> {
    let preset: ReproPreset = args.preset.parse()?;
    let mut spec = preset.spec();
    if !args.scenarios.is_empty() {
        let wanted = args.scenarios.iter().map(|s| parse_scenario(s)).collect::<Result<Vec<_>, _>>()?;
        if let Some(w) = wanted.iter().find(|w| !spec.scenarios.contains(w)) {
            return Err(ExpError::Usage(format!("preset {} has no scenario {}", preset.name(), w.name())).into());
        }
        spec.scenarios.retain(|s| wanted.contains(s));
    }
    let dir = match (&args.out, &args.plan) {
        (Some(d), None) | (None, Some(d)) => d.clone(),
        (None, None) => PathBuf::from("results").join(preset.name()),
        (Some(_), Some(_)) => {
            return Err(ExpError::Usage("give exactly one of --out DIR (run) or --plan DIR (plan only)".into()).into())
        }
    };
    let grid = plan::build(&spec, args.threads);
    println!(
        "preset {}: {} scenarios x {} seeds, {} training runs and {} evaluations; estimated wall time on 2 cores: {}",
        preset.name(),
        spec.scenarios.len(),
        spec.seeds.len(),
        grid.train.len(),
        grid.eval.len(),
        hms(grid.estimate_s)
    );
    plan::write(&grid, &dir, args.force)?;
    if args.plan.is_some() {
        println!("plan written to {}: run `bash slurm.sh` there, then see REPORT.md", dir.display());
        return Ok(());
    }
    let total = grid.train.len() + grid.eval.len();
    interrupt::install();
    // What continues an interrupted reproduction: the same command (finished jobs are skipped).
    let resume = "the same `mmdegat reproduce` command".to_owned();
    for (i, line) in grid.train.iter().chain(&grid.eval).enumerate() {
        if let Some(signal) = interrupt::pending() {
            let stopped = format!("stopped by {} before job {}/{total}", signal.name(), i + 1);
            return Err(CliError::Interrupted { signal, stopped, resume });
        }
        eprintln!("[{}/{total}] {line}", i + 1);
        match run_line(line, &dir, args.force) {
            Ok(true) => {}
            Ok(false) => eprintln!("  already done, skipped"),
            Err(CliError::Interrupted { signal, stopped, .. }) => {
                return Err(CliError::Interrupted { signal, stopped, resume })
            }
            Err(e) => return Err(e),
        }
    }
    let outcome = report::report(&[dir.join(RUNS)], &dir)?;
    for note in &outcome.notes {
        eprintln!("note: {note}");
    }
    println!("{}", dir.join(report::REPORT).display());
    for r in &outcome.rows {
        println!(
            "  {} {:<10} composite {} (paper {})",
            r.label(),
            r.method,
            r.composite.display(3),
            r.paper.map_or("—".to_owned(), |p| format!("{:.3}", p[2]))
        );
    }
    Ok(())
}
