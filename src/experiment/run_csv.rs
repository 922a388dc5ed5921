//! The CSV files of a training run: each one's columns, defined once, the rows the run writes,
//! and how they are read back.
//!
//! ```text
//! *_COLUMNS (one list of names per file) --header()--> the first line of the file
//!   UpdateReport, Timing, checkpoint hash --*_row()--> one cell per column, joined by commas,
//!       appended after each update (the row builders return one cell per column name: a column
//!       added to one side only does not compile)
//!   the file --CsvTable::read--> header and rows; readers (the report, the manifest's checkpoint
//!       hashes, verify, --resume's truncation) find each column by its name in the header, and
//!       a missing column is an error naming the file and the column
//! ```
//!
//! Every run CSV has the update number in its [`UPDATE`] column: `--resume` cuts each file back
//! to the checkpoint's update ([`csv_rows_up_to`]) and `verify --max-updates` compares the first
//! rows. No cell holds a comma (numbers, empty cells and hex hashes only), so a row is split on
//! commas without quoting.

use std::path::{Path, PathBuf};

use crate::rl::rollout::EpisodeReport;
use crate::rl::{Timing, UpdateReport};

use super::layout::{RunDir, CHECKPOINT_HASHES, EPISODES, METRICS, TIMING};
use super::{read_text, ExpError, Result};

/// The column of every run CSV that holds the update number (from 1).
pub const UPDATE: &str = "update";

/// The columns of `metrics.csv`, one row per PPO update: the losses and diagnostics of
/// [`UpdateReport`], then the number of episodes that finished during the update and their mean
/// reward and KPIs (empty when none finished). The fusion gate is MM-DEGAT's alone; the other
/// models leave its two cells empty.
pub const METRICS_COLUMNS: &[&str] = &[
    UPDATE,
    "env_steps",
    "learning_rate",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_fraction",
    "grad_norm",
    "explained_variance",
    "gate_graph",
    "gate_image",
    "epochs_run",
    "episodes",
    "mean_reward",
    "mean_fairness",
    "mean_efficiency_norm",
    "mean_composite",
];

/// The columns of `episodes.csv`, one row per finished training episode: the update it finished
/// in, which actor ran it, its number (from 0) and seed, the reward and its parts, and its KPIs.
pub const EPISODES_COLUMNS: &[&str] = &[
    UPDATE,
    "actor",
    "episode",
    "seed",
    "reward",
    "reward_efficiency",
    "reward_fairness",
    "penalty",
    "efficiency_bit_per_j",
    "efficiency_norm",
    "fairness",
    "composite",
];

/// The columns of `timing.csv`, one row per update: the wall-clock seconds of its parts
/// ([`Timing`]) and in all.
pub const TIMING_COLUMNS: &[&str] = &[UPDATE, "inference_s", "env_s", "update_s", "total_s"];

/// The columns of `checkpoint_hashes.csv`: the checkpoint's SHA-256 after the update, one row
/// per update [`super::run::is_hash_point`] picks.
pub const CHECKPOINT_HASHES_COLUMNS: &[&str] = &[UPDATE, "checkpoint_sha256"];

/// Every CSV of a run with its columns, in the order a fresh run writes their headers.
pub const RUN_CSVS: [(&str, &[&str]); 4] = [
    (METRICS, METRICS_COLUMNS),
    (EPISODES, EPISODES_COLUMNS),
    (TIMING, TIMING_COLUMNS),
    (CHECKPOINT_HASHES, CHECKPOINT_HASHES_COLUMNS),
];

/// The header line of a CSV with `columns`, without its newline.
pub fn header(columns: &[&str]) -> String {
    columns.join(",")
}

/// One CSV line of `cells`, with its newline.
fn row(cells: &[String]) -> String {
    let mut line = cells.join(",");
    line.push('\n');
    line
}

/// An optional number's cell: the number, or empty.
fn opt(v: Option<f64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

/// The cells of update `r`'s `metrics.csv` row, one per [`METRICS_COLUMNS`] name.
fn metrics_cells(r: &UpdateReport) -> [String; METRICS_COLUMNS.len()] {
    let n = r.episodes.len();
    let mean = |f: &dyn Fn(&EpisodeReport) -> f64| (n > 0).then(|| r.episodes.iter().map(f).sum::<f64>() / n as f64);
    [
        r.update.to_string(),
        r.env_steps.to_string(),
        r.learning_rate.to_string(),
        r.policy_loss.to_string(),
        r.value_loss.to_string(),
        r.entropy.to_string(),
        r.approx_kl.to_string(),
        r.clip_fraction.to_string(),
        r.grad_norm.to_string(),
        r.explained_variance.to_string(),
        opt(r.gate.map(|g| g[0])),
        opt(r.gate.map(|g| g[1])),
        r.epochs_run.to_string(),
        n.to_string(),
        opt(mean(&|e| e.reward)),
        opt(mean(&|e| e.kpis.fairness)),
        opt(mean(&|e| e.kpis.efficiency_norm)),
        opt(mean(&|e| e.kpis.composite)),
    ]
}

/// The cells of episode `e`'s `episodes.csv` row, which finished in `update`, one per
/// [`EPISODES_COLUMNS`] name.
fn episode_cells(update: u64, e: &EpisodeReport) -> [String; EPISODES_COLUMNS.len()] {
    [
        update.to_string(),
        e.actor.to_string(),
        e.episode.to_string(),
        e.seed.to_string(),
        e.reward.to_string(),
        e.reward_efficiency.to_string(),
        e.reward_fairness.to_string(),
        e.penalty.to_string(),
        e.kpis.efficiency_bit_per_j.to_string(),
        e.kpis.efficiency_norm.to_string(),
        e.kpis.fairness.to_string(),
        e.kpis.composite.to_string(),
    ]
}

/// The cells of update `update`'s `timing.csv` row, one per [`TIMING_COLUMNS`] name.
fn timing_cells(update: u64, t: &Timing) -> [String; TIMING_COLUMNS.len()] {
    [update.to_string(), t.inference_s.to_string(), t.env_s.to_string(), t.update_s.to_string(), t.total().to_string()]
}

/// The cells of a `checkpoint_hashes.csv` row, one per [`CHECKPOINT_HASHES_COLUMNS`] name.
fn checkpoint_hash_cells(update: u64, sha256: &str) -> [String; CHECKPOINT_HASHES_COLUMNS.len()] {
    [update.to_string(), sha256.to_owned()]
}

/// The `metrics.csv` line of update `r`.
pub(crate) fn metrics_row(r: &UpdateReport) -> String {
    row(&metrics_cells(r))
}

/// The `episodes.csv` lines of the episodes that finished during update `r` (none when none did).
pub(crate) fn episode_rows(r: &UpdateReport) -> String {
    r.episodes.iter().map(|e| row(&episode_cells(r.update, e))).collect()
}

/// The `timing.csv` line of update `update`, which took `t`.
pub(crate) fn timing_row(update: u64, t: &Timing) -> String {
    row(&timing_cells(update, t))
}

/// The `checkpoint_hashes.csv` line of the checkpoint after update `update`, which hashes to
/// `sha256`.
pub(crate) fn checkpoint_hash_row(update: u64, sha256: &str) -> String {
    row(&checkpoint_hash_cells(update, sha256))
}

/// Writes the header line of every CSV of [`RUN_CSVS`] into `dir`, each file atomically, in order.
pub(crate) fn write_headers(dir: &RunDir) -> Result<()> {
    for (file, columns) in RUN_CSVS {
        dir.write(file, format!("{}\n", header(columns)).as_bytes())?;
    }
    Ok(())
}

/// A CSV file read back: its header's column names and its rows' cells, split on commas.
/// Columns are looked up by name, and every error names the file and what it should hold.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvTable {
    /// The file, for errors.
    path: String,
    /// What the file should hold (`metrics CSV`, ...), for errors.
    what: &'static str,
    /// The column names of the first line.
    pub header: Vec<String>,
    /// The cells of each later line.
    pub rows: Vec<Vec<String>>,
}

impl CsvTable {
    /// Splits `text`, the contents of `path`, into its header and rows; `what` names what the file
    /// should hold in errors. An empty text has one nameless column and no rows.
    pub fn parse(text: &str, path: &Path, what: &'static str) -> Self {
        let split = |line: &str| line.split(',').map(str::to_owned).collect::<Vec<_>>();
        let mut lines = text.lines();
        let header = split(lines.next().unwrap_or_default());
        CsvTable { path: path.display().to_string(), what, header, rows: lines.map(split).collect() }
    }

    /// Reads the CSV file `path` ([`CsvTable::parse`]).
    pub fn read(path: &Path, what: &'static str) -> Result<Self> {
        Ok(Self::parse(&read_text(path)?, path, what))
    }

    /// The index of the column `name`, if the header has it.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// The index of the column `name`; an error naming the file and the column when the header
    /// lacks it.
    pub fn column(&self, name: &str) -> Result<usize> {
        self.find(name).ok_or_else(|| self.malformed(format!("no `{name}` column")))
    }

    /// The cell of `row` in `column`; an error when the row is too short to have one.
    pub fn cell<'a>(&self, row: &'a [String], column: usize) -> Result<&'a str> {
        row.get(column).map(String::as_str).ok_or_else(|| self.malformed(format!("row `{}` is short", row.join(","))))
    }

    /// The cell of `row` in `column` as a number; an error naming the cell and its column when it
    /// is not one.
    pub fn number<T: std::str::FromStr>(&self, row: &[String], column: usize) -> Result<T> {
        let cell = self.cell(row, column)?;
        let name = self.header.get(column).map_or("", String::as_str);
        cell.parse().map_err(|_| self.malformed(format!("`{cell}` in column {name} is not a number")))
    }

    /// The error that the file is malformed, saying why.
    pub fn malformed(&self, message: String) -> ExpError {
        ExpError::Malformed { path: self.path.clone(), what: self.what, message }
    }
}

/// `header` and the whole rows of `text` (after its header line) whose [`UPDATE`] cell passes
/// `keep`; `path` names the file in the error about a row without an update number. A last row
/// without its newline is dropped: a killed writer can leave one torn anywhere, even within its
/// update number.
fn rows_where(text: &str, header: &str, path: &Path, keep: impl Fn(u64) -> bool) -> Result<String> {
    let malformed =
        |message: String| ExpError::Malformed { path: path.display().to_string(), what: "run CSV", message };
    let mut out = format!("{header}\n");
    let mut whole_rows = text.split_inclusive('\n').filter_map(|l| l.strip_suffix('\n'));
    let Some(names) = whole_rows.next() else { return Ok(out) };
    let key = names.split(',').position(|n| n == UPDATE).ok_or_else(|| malformed(format!("no `{UPDATE}` column")))?;
    for line in whole_rows {
        match line.split(',').nth(key).and_then(|f| f.parse::<u64>().ok()) {
            Some(u) if keep(u) => {
                out.push_str(line);
                out.push('\n');
            }
            Some(_) => {}
            None => return Err(malformed(format!("row `{line}` has no update number"))),
        }
    }
    Ok(out)
}

/// `header` and the rows of `text` (after its header line) whose update is at most `update`;
/// `path` names the file in the error about a row without an update number. A last row without
/// its newline is dropped: a killed writer can leave one torn anywhere, even within its update
/// number.
pub fn csv_rows_up_to(text: &str, header: &str, update: u64, path: &Path) -> Result<String> {
    rows_where(text, header, path, |u| u <= update)
}

/// The header line and the rows of `text` whose update is at least `update` (a torn last row
/// dropped, as by [`csv_rows_up_to`]); `path` names the file in errors.
pub fn csv_rows_from(text: &str, update: u64, path: &Path) -> Result<String> {
    let header = text.lines().next().unwrap_or_default();
    rows_where(text, header, path, |u| u >= update)
}

/// The header of `columns` and the rows of the CSV `path` (empty when it is missing) whose
/// update is at most `update` ([`csv_rows_up_to`], torn last row dropped); nothing is written.
fn truncated_csv(path: &Path, columns: &[&str], update: u64) -> Result<String> {
    let text = if path.exists() { read_text(path)? } else { String::new() };
    csv_rows_up_to(&text, &header(columns), update, path)
}

/// Every CSV of the run in `dir` ([`RUN_CSVS`]), each with its contents cut back to `update`;
/// nothing is written.
pub(crate) fn cut_csvs(dir: &RunDir, update: u64) -> Result<Vec<(PathBuf, String)>> {
    RUN_CSVS
        .into_iter()
        .map(|(f, columns)| {
            let p = dir.file(f);
            truncated_csv(&p, columns, update).map(|text| (p, text))
        })
        .collect()
}

/// The rows of `checkpoint_hashes.csv` as (update, hash) pairs.
pub(crate) fn read_checkpoint_hashes(path: &Path) -> Result<Vec<(u64, String)>> {
    let table = CsvTable::read(path, "checkpoint hashes")?;
    let (update, hash) = (table.column(UPDATE)?, table.column("checkpoint_sha256")?);
    table
        .rows
        .iter()
        .map(|row| {
            let u = row.get(update).and_then(|u| u.parse::<u64>().ok());
            match (u, row.get(hash)) {
                (Some(u), Some(h)) if h.len() == 64 && row.len() == table.header.len() => Ok((u, h.clone())),
                _ => Err(table.malformed(format!(
                    "row `{}` is not `{}`",
                    row.join(","),
                    header(CHECKPOINT_HASHES_COLUMNS)
                ))),
            }
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::env::kpi::Kpis;

    /// A scratch directory named `name`, empty.
    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("mmdegat-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn episode(actor: usize, episode: usize, reward: f64) -> EpisodeReport {
        EpisodeReport {
            actor,
            episode,
            seed: 7 + actor as u64,
            reward,
            reward_efficiency: 0.25,
            reward_fairness: 0.5,
            penalty: 1.0,
            kpis: Kpis { efficiency_bit_per_j: 1234.5, efficiency_norm: 0.4, fairness: 0.8, composite: 0.6 },
        }
    }

    /// An update report with every optional value present and two finished episodes.
    fn update(update: u64) -> UpdateReport {
        UpdateReport {
            update,
            env_steps: 100 * update,
            learning_rate: 3e-4,
            policy_loss: -0.01,
            value_loss: 2.5,
            entropy: 1.5,
            approx_kl: 0.002,
            clip_fraction: 0.1,
            grad_norm: 0.75,
            explained_variance: 0.3,
            gate: Some([0.6, 0.4]),
            epochs_run: 4,
            episodes: vec![episode(0, update as usize - 1, -3.0), episode(1, update as usize - 1, -1.0)],
        }
    }

    /// The run CSVs with a header and two updates' rows, as a run writes them, in `dir`.
    pub(crate) fn write_run_csvs(dir: &Path) {
        let dir = RunDir::new(dir);
        write_headers(&dir).unwrap();
        for u in [1, 2] {
            let r = update(u);
            dir.append(METRICS, &metrics_row(&r)).unwrap();
            dir.append(EPISODES, &episode_rows(&r)).unwrap();
            let t = Timing { inference_s: 0.5, env_s: 0.25, update_s: 1.0 };
            dir.append(TIMING, &timing_row(u, &t)).unwrap();
            dir.append(CHECKPOINT_HASHES, &checkpoint_hash_row(u, &"ab".repeat(32))).unwrap();
        }
    }

    #[test]
    fn every_run_csv_is_written_and_read_by_its_one_list_of_columns() {
        let dir = scratch("run-csv-schema");
        write_run_csvs(&dir);
        for (file, columns) in RUN_CSVS {
            let path = dir.join(file);
            let table = CsvTable::read(&path, "run CSV").unwrap();
            assert_eq!(table.header, columns, "{file}: the header written is its columns");
            assert_eq!(table.rows.len(), if file == EPISODES { 4 } else { 2 }, "{file}");
            for row in &table.rows {
                assert_eq!(row.len(), columns.len(), "{file}: a row `{}` has a cell per column", row.join(","));
            }
            for (i, name) in columns.iter().enumerate() {
                assert_eq!(table.column(name).unwrap(), i, "{file}: column {name} is found by its name");
            }
            assert_eq!(columns[0], UPDATE, "{file}: the update comes first, as --resume's cut reads it");
            assert!(table.rows.iter().all(|r| r.iter().all(|c| !c.contains(','))), "{file}");
        }
        let metrics = CsvTable::read(&dir.join(METRICS), "metrics CSV").unwrap();
        let cell = |name: &str| metrics.rows[1][metrics.column(name).unwrap()].clone();
        assert_eq!(
            (cell("update"), cell("gate_image"), cell("episodes"), cell("mean_reward")),
            ("2".into(), "0.4".into(), "2".into(), "-2".into())
        );
        let err = metrics.column("kl").unwrap_err().to_string();
        assert!(err.contains("metrics.csv") && err.contains("no `kl` column"), "{err}");
        assert_eq!(
            read_checkpoint_hashes(&dir.join(CHECKPOINT_HASHES)).unwrap(),
            vec![(1, "ab".repeat(32)), (2, "ab".repeat(32))]
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_missing_value_leaves_its_cell_empty() {
        let r = UpdateReport { gate: None, episodes: Vec::new(), ..update(3) };
        let line = metrics_row(&r);
        let table = CsvTable::parse(&format!("{}\n{line}", header(METRICS_COLUMNS)), Path::new("m.csv"), "metrics CSV");
        let row = &table.rows[0];
        for name in
            ["gate_graph", "gate_image", "mean_reward", "mean_fairness", "mean_efficiency_norm", "mean_composite"]
        {
            assert_eq!(row[table.column(name).unwrap()], "", "{name}");
        }
        assert_eq!(row.len(), METRICS_COLUMNS.len());
        assert_eq!(episode_rows(&r), "");
    }

    #[test]
    fn truncation_keeps_the_header_and_rows_up_to_the_update() {
        let dir = scratch("truncate");
        let p = dir.join("m.csv");
        std::fs::write(&p, "update,x\n1,a\n2,b\n3,c\n").unwrap();
        assert_eq!(truncated_csv(&p, &["update", "x"], 2).unwrap(), "update,x\n1,a\n2,b\n");
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "update,x\n1,a\n2,b\n3,c\n", "nothing written");
        std::fs::write(&p, "update,x\n1,a\n2,b\n1").unwrap();
        assert_eq!(truncated_csv(&p, &["update", "x"], 2).unwrap(), "update,x\n1,a\n2,b\n", "a torn last row");
        std::fs::write(&p, "update,x\nnot-a-number,a\n").unwrap();
        assert!(truncated_csv(&p, &["update", "x"], 2).unwrap_err().to_string().contains("no update number"));
        assert_eq!(truncated_csv(&dir.join("none.csv"), &["update", "x"], 2).unwrap(), "update,x\n", "a missing file");
        let text = "x,update\na,1\nb,2\nc,3\n";
        assert_eq!(csv_rows_from(text, 2, &p).unwrap(), "x,update\nb,2\nc,3\n", "the update found by name");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
