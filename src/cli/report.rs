//! `mmdegat report`: aggregate finished run directories (from anywhere) into REPORT.md,
//! per_seed.csv, summary.json, learning-curve and training-diagnostics SVGs. A result found
//! twice (the same evaluation in two directories) is counted once, with a note on stderr.

use std::path::PathBuf;

use crate::experiment::report;
use crate::experiment::split::Split;

use super::CliError;

/// Arguments of `mmdegat report`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReportArgs {
    /// Directories to search (recursively) for evaluations (eval.json, eval_*.json) and finished
    /// training runs.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where to write the report (default: the first directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Tabulate the evaluations of this split (validation or test); needed only when the
    /// directories hold both, which never share a table.
    #[arg(long)]
    pub split: Option<Split>,
}

/// Runs `mmdegat report`.
pub fn run(args: &ReportArgs) -> Result<(), CliError> {
    let out = args.out.clone().or_else(|| args.dirs.first().cloned()).unwrap_or_default();
    let outcome = report::report(&args.dirs, &out, args.split)?;
    for note in &outcome.notes {
        eprintln!("note: {note}");
    }
    for f in &outcome.files {
        println!("{}", out.join(f).display());
    }
    Ok(())
}
