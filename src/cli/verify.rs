//! `mmdegat verify`: re-run finished runs from their manifests and compare every recorded hash
//! (see [`crate::experiment::verify`]). One line per target on stdout, `ok DIR` or
//! `DIFFERS DIR: FILE recorded HASH got HASH (where)`; notes about other versions on stderr
//! first; a non-zero exit when anything differs.

use std::path::PathBuf;

use crate::experiment::layout::MANIFEST;
use crate::experiment::verify::{self, Options, Target, Verdict};

use super::CliError;

/// Arguments of `mmdegat verify`.
#[derive(Debug, Clone, clap::Args)]
pub struct VerifyArgs {
    /// Training run directories, evaluation directories or `reproduce` outputs, searched
    /// recursively; a REPORT.md beside a runs/ directory is rebuilt and compared too.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Rayon threads for the re-runs (default: each run's recorded count; results do not
    /// depend on it).
    #[arg(long, value_parser = super::thread_count)]
    pub threads: Option<usize>,
    /// Re-run each training only up to its last recorded checkpoint hash at or before update N
    /// (hashes are recorded at every power of two and at the last update).
    #[arg(long, value_parser = update_count)]
    pub max_updates: Option<u64>,
}

/// Parses `--max-updates`: a prefix of no updates checks nothing.
fn update_count(s: &str) -> Result<u64, String> {
    match s.parse::<u64>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// Runs `mmdegat verify`.
pub fn run(args: &VerifyArgs) -> Result<(), CliError> {
    let search = verify::find(&args.dirs)?;
    let targets = search.targets;
    if let Some(n) = args.max_updates {
        verify::check_prefixes(&targets, n)?;
    }
    for note in verify::notes(&targets) {
        eprintln!("note: {note}");
    }
    for dir in &search.unfinished {
        eprintln!("note: {}: an unfinished training run (no {}), not verified", dir.display(), MANIFEST);
    }
    // The re-runs' progress bars on a terminal; without one their plain progress lines, which
    // name a temporary directory, would only clutter a log of `ok`/`DIFFERS` lines.
    let progress = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let options = Options { threads: args.threads, max_updates: args.max_updates, progress };
    let mut differing = 0;
    for target in &targets {
        match verify::verify(target, &options)? {
            Verdict::Ok(None) => println!("ok {target}"),
            Verdict::Ok(Some(what)) => println!("ok {target} ({what})"),
            Verdict::Differs(d) => {
                differing += 1;
                println!("DIFFERS {target}: {d}");
                // A report is compared with the one its runs/ directory rebuilds, whose text names
                // the directories it read; this is the command that writes the same bytes.
                if let Target::Report { dir } = target {
                    let d = dir.display();
                    eprintln!("note: {d}'s report is compared with `mmdegat report {d}/runs --out {d}`'s");
                }
            }
        }
    }
    match differing {
        0 => Ok(()),
        n => Err(CliError::Differs { differing: n, total: targets.len() }),
    }
}
