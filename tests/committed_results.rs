//! The reproductions committed under `results/` (the test-split study of issue 33, and beside it
//! the ablation and the no-fly-zone runs once they are committed) stay consistent with
//! themselves and with this code, without re-running anything:
//! - every file a run's `manifest.json` hashes (checkpoint, config, CSVs) still has that
//!   SHA-256, so what is committed is what was trained;
//! - the report rebuilt from the committed `runs/` by this build equals the committed REPORT.md,
//!   per_seed.csv, summary.json and pictures byte for byte (the check `mmdegat verify` makes of
//!   a report), so a change to the report's code or prose has to come with the regenerated
//!   reports, and `mmdegat verify results/study` keeps passing on a fresh clone.
//!
//! Re-running the trainings and evaluations and comparing their hashes is `mmdegat verify`'s
//! job (docs/USAGE.md, "Verify"); it takes hours for the study, so the suite does not do it.

mod common;
use common::scratch;
use std::path::{Path, PathBuf};

use mmdegat::experiment::report;
use sha2::{Digest, Sha256};

/// This suite's prefix for scratch directories.
const SUITE: &str = "committed-results";

/// The committed reproductions that exist in this checkout (the study always: it is the verdict).
fn committed() -> Vec<PathBuf> {
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("results");
    ["study", "ablation", "zones"]
        .iter()
        .map(|name| results.join(name))
        .filter(|dir| dir.join("REPORT.md").is_file())
        .collect()
}

fn sha256_hex(path: &Path) -> String {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Every `manifest.json` under `dir`, recursively.
fn manifests(dir: &Path, found: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            manifests(&path, found);
        } else if path.file_name().is_some_and(|n| n == "manifest.json") {
            found.push(path);
        }
    }
}

#[test]
fn the_test_split_study_is_committed() {
    let dirs = committed();
    assert!(
        dirs.iter().any(|d| d.ends_with("study")),
        "results/study/REPORT.md is missing: the verdict's runs are part of the repository"
    );
    let report = std::fs::read_to_string(dirs[0].join("REPORT.md")).unwrap();
    assert!(report.contains("**Split: test.**"), "the committed study must be the test-split one");
}

#[test]
fn every_committed_run_file_has_its_manifest_hash() {
    let mut checked = 0;
    for dir in committed() {
        let mut found = Vec::new();
        manifests(&dir.join("runs"), &mut found);
        assert!(!found.is_empty(), "{}: no run manifests", dir.display());
        for manifest in found {
            let run = manifest.parent().unwrap();
            let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
            let hashes = json["sha256"].as_array().unwrap_or_else(|| panic!("{}: no sha256", manifest.display()));
            for pair in hashes {
                let (file, want) = (pair[0].as_str().unwrap(), pair[1].as_str().unwrap());
                assert_eq!(sha256_hex(&run.join(file)), want, "{}", run.join(file).display());
                checked += 1;
            }
        }
    }
    assert!(checked > 0, "no hashed file was checked");
}

#[test]
fn every_committed_report_rebuilds_to_its_bytes() {
    for dir in committed() {
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        let out = scratch(SUITE, &name);
        let outcome = report::build(&[dir.join("runs")], &out, &dir, None).unwrap();
        assert!(outcome.files.iter().any(|f| f == "REPORT.md"));
        for file in &outcome.files {
            let (committed, rebuilt) = (std::fs::read(dir.join(file)), std::fs::read(out.join(file)));
            assert!(
                committed.as_ref().ok() == rebuilt.as_ref().ok(),
                "results/{name}/{file} differs from the report this build makes of results/{name}/runs: \
                 regenerate it with `mmdegat report results/{name}/runs --out results/{name}`"
            );
        }
    }
}
