//! `mmdegat reproduce`: build a preset's grid of jobs, write it as a plan (job lists and a
//! Slurm script), and, unless only the plan was asked for, run every job here and report.
//!
//! The local runner parses each job line with the same parser as the command line and runs it
//! with paths taken relative to the plan directory; finished jobs are skipped and interrupted
//! training runs resumed (the lines carry `--resume`), so an interrupted `reproduce` continues
//! where it stopped. SIGINT or SIGTERM stops it after the training update in flight (or the
//! evaluation in flight), checkpoint written, and it exits 130 or 143 (see [`super::train::run`]).
//!
//! With `--jobs N` the jobs of each phase (every training run, then every evaluation, which reads
//! the checkpoints) run N at a time, each on its own `--threads` pool. Jobs are independent and
//! every result is bit-identical for any thread count, so only the wall time changes: on a 2-core
//! machine two 1-thread runs side by side beat one 2-thread run after another. Errors are reported
//! in job order once the jobs in flight have finished.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

use clap::Parser;

use crate::env::Preset;
use crate::experiment::interrupt;
use crate::experiment::layout::{own_eval_file, MANIFEST};
use crate::experiment::plan::{self, hms, RUNS};
use crate::experiment::presets::{parse_scenario, ReproPreset};
use crate::experiment::split::Split;
use crate::experiment::{report, ExpError};

use super::{Cli, CliError, Command};

/// Arguments of `mmdegat reproduce`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReproduceArgs {
    /// quick (minutes), study (about an hour a scenario), paper (Table II), ablation (MM-DEGAT and its variants on k4n100) or smoke (seconds, for tests).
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
    /// Jobs run side by side, each with --threads threads (results do not depend on either);
    /// progress is then printed as plain lines.
    #[arg(long, default_value_t = 1, value_parser = super::thread_count)]
    pub jobs: usize,
    /// Replace a different plan and re-run every job from scratch.
    #[arg(long)]
    pub force: bool,
    /// Which layouts the evaluations use: validation (the default, for every decision) or test
    /// (final tables only; docs/USAGE.md, "Splits").
    #[arg(long, default_value = "validation")]
    pub split: Split,
    /// Only these of the preset's scenarios (comma-separated, e.g. `k4n100`), or the zoned ones
    /// (`k4n100-wall`, `k4n100-blocks`, `k4n100-wide-wall`, run with the preset's settings);
    /// default all. The Fig. 3 single-environment run belongs to the first of them.
    #[arg(long, value_delimiter = ',')]
    pub scenarios: Vec<String>,
}

/// Runs one job line of a plan, relative to `base`. Returns false when it was already done.
/// `lines` asks a training run for plain progress lines even on a terminal.
fn run_line(line: &str, base: &Path, force: bool, lines: bool) -> Result<bool, CliError> {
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
            a.progress_lines = lines;
            super::train::run(&a)?;
        }
        Command::Eval(mut a) => {
            let out = base.join(a.out.take().unwrap_or_default());
            // A plan's evaluations are a checkpoint's on its own scenario or a rule's: eval.json
            // on validation, eval_test.json on test.
            if !force && out.join(own_eval_file(a.split)).exists() {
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

/// Runs jobs `first..first + lines.len()` of the plan (of `total`), `jobs` at a time. A signal,
/// or a job's error, stops the start of further jobs; the jobs in flight finish (a training run
/// stops after its update in flight). The first error in job order is returned.
fn run_phase(lines: &[String], first: usize, total: usize, dir: &Path, args: &ReproduceArgs) -> Result<(), CliError> {
    let resume = || "the same `mmdegat reproduce` command".to_owned();
    let results: Mutex<Vec<Option<Result<bool, CliError>>>> = Mutex::new(lines.iter().map(|_| None).collect());
    let (next, stop) = (AtomicUsize::new(0), AtomicBool::new(false));
    let worker = || loop {
        if stop.load(Ordering::SeqCst) || interrupt::pending().is_some() {
            return;
        }
        let i = next.fetch_add(1, Ordering::SeqCst);
        let Some(line) = lines.get(i) else { return };
        eprintln!("[{}/{total}] {line}", first + i + 1);
        let r = run_line(line, dir, args.force, args.jobs > 1);
        match &r {
            Ok(false) => eprintln!("  [{}/{total}] already done, skipped", first + i + 1),
            Ok(true) => {}
            Err(_) => stop.store(true, Ordering::SeqCst),
        }
        results.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(r);
    };
    std::thread::scope(|scope| {
        for _ in 1..args.jobs.min(lines.len()) {
            scope.spawn(worker);
        }
        worker();
    });
    let results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    for (i, r) in results.into_iter().enumerate() {
        match r {
            Some(Ok(_)) => {}
            Some(Err(CliError::Interrupted { signal, stopped, .. })) => {
                return Err(CliError::Interrupted { signal, stopped, resume: resume() })
            }
            Some(Err(e)) => return Err(e),
            // Not started: a signal came, or another job failed (whose error comes first).
            None => {
                if let Some(signal) = interrupt::pending() {
                    let stopped = format!("stopped by {} before job {}/{total}", signal.name(), first + i + 1);
                    return Err(CliError::Interrupted { signal, stopped, resume: resume() });
                }
            }
        }
    }
    Ok(())
}

/// Runs `mmdegat reproduce`.
pub fn run(args: &ReproduceArgs) -> Result<(), CliError> {
    let preset: ReproPreset = args.preset.parse()?;
    let mut spec = preset.spec();
    if !args.scenarios.is_empty() {
        let wanted = args.scenarios.iter().map(|s| parse_scenario(s)).collect::<Result<Vec<_>, _>>()?;
        // The zoned scenarios belong to no preset's list: any preset runs them with its settings.
        if let Some(w) = wanted.iter().find(|w| !spec.scenarios.contains(w) && !Preset::ZONED.contains(w)) {
            return Err(ExpError::Usage(format!("preset {} has no scenario {}", preset.name(), w.name())).into());
        }
        spec.scenarios.retain(|s| wanted.contains(s));
        for w in wanted {
            if Preset::ZONED.contains(&w) && !spec.scenarios.contains(&w) {
                spec.scenarios.push(w);
            }
        }
    }
    let dir = match (&args.out, &args.plan) {
        (Some(d), None) | (None, Some(d)) => d.clone(),
        (None, None) => PathBuf::from("results").join(preset.name()),
        (Some(_), Some(_)) => {
            return Err(ExpError::Usage("give exactly one of --out DIR (run) or --plan DIR (plan only)".into()).into())
        }
    };
    let grid = plan::build(&spec, args.threads, args.split);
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
    // Every training run first, then the evaluations, which read the checkpoints.
    run_phase(&grid.train, 0, total, &dir, args)?;
    run_phase(&grid.eval, grid.train.len(), total, &dir, args)?;
    let outcome = report::report(&[dir.join(RUNS)], &dir, Some(args.split))?;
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
