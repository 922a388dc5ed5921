//! Aggregates finished run directories into `REPORT.md`, `per_seed.csv`, `summary.json`,
//! learning-curve SVGs and one training-diagnostics SVG per training run.
//!
//! ```text
//! every eval.json / eval_*.json under the inputs --> keyed by (scenario, method, seed), where
//!     the scenario is its name and the hash of its full config (k4n100 (3fa2c1d0)) --> repeats
//!     with the same results counted once (a note), repeats that differ refused --> one row per
//!     key = the mean over its evaluation episodes --> per_seed.csv --> mean ± 95% CI over seeds
//!     --> the tables (CIs of fewer than 3 seeds flagged and not compared with the paper)
//! every finished training run (manifest.json + episodes.csv + metrics.csv) --> keyed by
//!     (scenario, method, actors, seed), repeats merged or refused alike --> mean reward over
//!     actors per episode --> per scenario and method, mean and min-max band over seeds -->
//!     curves_*.svg and the "did it learn?" table; MM-DEGAT with 1 actor against N actors -->
//!     fig3_*.svg; each run's per-update losses, KL, entropy, explained variance and fusion gate
//!     --> diagnostics_*.svg
//! ```
//!
//! Three stages, one file each: `discover.rs` finds the run files under the inputs, keeps one
//! split and merges repeats; `aggregate.rs` turns what was found into pure data (the per-seed
//! rows, the table rows with their CIs, the learning verdicts, the paired scores for
//! [`super::claims`]), tested without files; `render.rs` writes that data as Markdown and SVG.
//!
//! The paper's numbers ([`super::paper`]) sit in their own columns beside ours. Under each table
//! is the `mmdegat verify` command that re-checks the runs behind it ([`super::verify`]). Runs
//! are sorted by scenario, method and seed, no time is written, and the only paths are those
//! commands' directories, relative to the report's own directory when the runs lie under it
//! (as `reproduce` puts them), so the same run files give the same report bytes wherever the
//! tree lies. Pictures are named by the scenario's readable name, with its hash appended only
//! when two scenarios of the report share the name.

mod aggregate;
mod discover;
mod render;

use std::path::{Path, PathBuf};

use super::split::Split;
use super::{io_err, to_json, write_atomic, Result};

pub use aggregate::{Row, PER_SEED_COLUMNS};
pub use discover::{read_episode_curve, CurvePoint};

/// The report's Markdown file.
pub const REPORT: &str = "REPORT.md";
/// One row per scenario, method and seed.
pub const PER_SEED: &str = "per_seed.csv";
/// The aggregated table as JSON.
pub const SUMMARY: &str = "summary.json";

/// The fewest seeds whose 95% CI the report takes at face value. With 2 seeds the interval is
/// t_{0.975,1} / 2 = 6.35 times the gap between them wide on either side: it says little, and
/// the report neither counts the paper's value "inside" it nor leaves it unflagged.
pub const MIN_SEEDS_FOR_CI: usize = 3;

/// What `report` wrote.
#[derive(Debug, Clone)]
pub struct ReportOutcome {
    /// The table rows.
    pub rows: Vec<Row>,
    /// Files written, relative to the output directory.
    pub files: Vec<String>,
    /// One line per repeated evaluation or training run that was counted once (same results
    /// found twice), for the caller to print.
    pub notes: Vec<String>,
}

/// Aggregates every run under `inputs` into `out`, the evaluations of `split` (`None`: the one
/// split the inputs hold; inputs holding both are refused).
pub fn report(inputs: &[PathBuf], out: &Path, split: Option<Split>) -> Result<ReportOutcome> {
    build(inputs, out, out, split)
}

/// Aggregates every run under `inputs` into `out`, naming directories in the verify commands as
/// a report in `shown_from` would: `mmdegat verify` rebuilds a report elsewhere to compare it.
pub fn build(inputs: &[PathBuf], out: &Path, shown_from: &Path, split: Option<Split>) -> Result<ReportOutcome> {
    // 1. Discover: every run under the inputs, one split, repeats merged.
    let found = discover::discover(inputs, split)?;
    // 2. Aggregate: pure data, the per-seed rows and the table rows.
    let per_seed = aggregate::per_seed_csv(&found.evals);
    let rows = aggregate::table_rows(&found.evals);
    // 3. Render: the files, in this order.
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    let mut files = Vec::new();
    write_atomic(&out.join(PER_SEED), per_seed.as_bytes())?;
    files.push(PER_SEED.to_owned());
    write_atomic(&out.join(SUMMARY), to_json(&rows)?.as_bytes())?;
    files.push(SUMMARY.to_owned());
    let stems = render::file_stems(&found);
    let pictures = render::draw_curves(&found, &stems, out)?;
    files.extend(pictures.iter().map(|(_, f)| f.clone()));
    let diagnostics = render::draw_diagnostics(&found, &stems, out)?;
    files.extend(diagnostics.iter().map(|d| d.file.clone()));
    let places = render::Places { inputs: inputs.to_vec(), base: shown_from.canonicalize().ok() };
    let md = render::markdown(&found, &rows, &pictures, &diagnostics, &places);
    write_atomic(&out.join(REPORT), md.as_bytes())?;
    files.push(REPORT.to_owned());
    Ok(ReportOutcome { rows, files, notes: found.notes })
}
