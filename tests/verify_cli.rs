//! `mmdegat verify` end to end: a reproduction verifies (with the default kernels and with the
//! portable ones), and every kind of change (a CSV byte, a checkpoint byte, the config, the
//! recorded config, an evaluation, the report) is named with both hashes; `--max-updates` checks
//! a prefix against the recorded checkpoint hashes; bad input is a one-line error.

mod common;
use common::fails_with_one_line;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use sha2::Digest;

const SWITCHES: [&str; 2] = ["MMDEGAT_NO_AVX512", "MMDEGAT_PORTABLE"];

/// The binary, with neither kernel switch inherited from the caller's environment.
fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_mmdegat"));
    for s in SWITCHES {
        c.env_remove(s);
    }
    c
}

fn scratch(name: &str) -> PathBuf {
    common::scratch("verify-test", name)
}

fn text(out: &[u8]) -> String {
    String::from_utf8_lossy(out).into_owned()
}

fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{cmd:?} failed: {}{}", text(&out.stdout), text(&out.stderr));
    out
}

fn sha(bytes: &[u8]) -> String {
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The hash the manifest in `run` recorded for `file`.
fn recorded(run: &Path, file: &str) -> String {
    let m = json(&run.join("manifest.json"));
    let entry = m["sha256"].as_array().unwrap().iter().find(|e| e[0] == file).unwrap().clone();
    entry[1].as_str().unwrap().to_owned()
}

/// Runs `verify args`, expects a failure, and returns stdout's DIFFERS lines.
fn verify_fails(args: &[&str]) -> Vec<String> {
    let out = bin().arg("verify").args(args).output().unwrap();
    let (stdout, stderr) = (text(&out.stdout), text(&out.stderr));
    assert!(!out.status.success(), "verify {args:?} passed: {stdout}");
    let last = stderr.trim_end().lines().last().unwrap_or_default().to_owned();
    assert!(last.starts_with("error: ") && last.ends_with("verified differ"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    stdout.lines().filter(|l| l.starts_with("DIFFERS ")).map(str::to_owned).collect()
}

/// Replaces `path`'s bytes by `change(bytes)` until the guard is dropped.
struct Changed {
    path: PathBuf,
    original: Vec<u8>,
}

impl Changed {
    fn new(path: PathBuf, change: impl FnOnce(&mut Vec<u8>)) -> Changed {
        let original = std::fs::read(&path).unwrap();
        let mut bytes = original.clone();
        change(&mut bytes);
        assert_ne!(bytes, original, "{}: the change changed nothing", path.display());
        std::fs::write(&path, &bytes).unwrap();
        Changed { path, original }
    }

    fn bytes(&self) -> Vec<u8> {
        std::fs::read(&self.path).unwrap()
    }
}

impl Drop for Changed {
    fn drop(&mut self) {
        std::fs::write(&self.path, &self.original).unwrap();
    }
}

/// Changes the last decimal digit before byte `at(len)` (to another digit), so JSON stays JSON.
fn bump_digit(bytes: &mut [u8], at: fn(usize) -> usize) {
    let i = (0..at(bytes.len())).rev().find(|&i| bytes[i].is_ascii_digit()).unwrap();
    bytes[i] = if bytes[i] == b'9' { b'0' } else { bytes[i] + 1 };
}

#[test]
fn a_reproduction_verifies_and_every_change_is_named_with_both_hashes() {
    let dir = scratch("repro");
    let out = dir.join("smoke");
    let out_s = out.display().to_string();
    run_ok(bin().args(["reproduce", "--preset", "smoke", "--out", &out_s]));

    // Everything verifies: one line per run directory and one for the report.
    let ok = run_ok(bin().args(["verify", &out_s, "--threads", "1"]));
    let stdout = text(&ok.stdout);
    let runs = walk_runs(&out.join("runs"));
    assert_eq!(runs.len(), 16, "{runs:?}");
    for r in &runs {
        assert!(stdout.lines().any(|l| l == format!("ok {}", r.display())), "no ok line for {}: {stdout}", r.display());
    }
    assert!(stdout.lines().any(|l| l == format!("ok {out_s} (report)")), "{stdout}");
    assert_eq!(stdout.lines().count(), runs.len() + 1, "{stdout}");

    // The report says how to verify each table.
    let md = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(md.contains("`mmdegat verify .`, run in this report's directory"), "{md}");
    assert!(md.contains("Verify this table: `mmdegat verify runs/k3n100`."), "{md}");
    assert!(md.contains("Verify these training runs: `mmdegat verify runs/k3n100`."), "{md}");

    // The portable kernels verify what the default kernels wrote, and say that they differ.
    let made_with = json(&out.join("runs/k3n100/mm-degat/seed1/manifest.json"))["isa"].as_str().unwrap().to_owned();
    let portable = run_ok(bin().args(["verify", &out_s]).env("MMDEGAT_PORTABLE", "1"));
    assert_eq!(text(&portable.stdout), stdout);
    if made_with != "portable" {
        let note = format!("to verify: ran with the {made_with} kernels; this binary runs the portable kernels");
        assert!(text(&portable.stderr).contains(&note), "{}", text(&portable.stderr));
    }

    let run = out.join("runs/k3n100/mm-degat/seed1");
    let run_s = run.display().to_string();
    let line = |file: &str, recorded: &str, got: &str, source: &str| {
        format!("DIFFERS {run_s}: {file} recorded {recorded} got {got} ({source})")
    };

    // A manifest from another crate version is said to be so before anything runs, and still
    // verifies (the version is provenance, not a result).
    {
        let _m = Changed::new(run.join("manifest.json"), |b| {
            let mut m: Value = serde_json::from_slice(b).unwrap();
            m["crate_version"] = Value::from("0.0.0-older");
            *b = serde_json::to_vec_pretty(&m).unwrap();
        });
        let out = run_ok(bin().args(["verify", &run_s]));
        let stderr = text(&out.stderr);
        let note = "note: 1 of 1 to verify: written by mmdegat 0.0.0-older at ";
        assert!(stderr.starts_with(note), "{stderr}");
        assert!(stderr.contains(&format!("; this binary is mmdegat {} at ", env!("CARGO_PKG_VERSION"))), "{stderr}");
        assert_eq!(text(&out.stdout), format!("ok {run_s}\n"));
    }
    // One byte of a CSV: named among the whole reproduction's lines, every other line ok.
    {
        let metrics = Changed::new(run.join("metrics.csv"), |b| bump_digit(b, |n| n));
        let differs = verify_fails(&[&out_s]);
        let want =
            line("metrics.csv", &recorded(&run, "metrics.csv"), &sha(&metrics.bytes()), "the file in the directory");
        assert_eq!(differs, [want]);
    }
    // One byte of the checkpoint.
    {
        let checkpoint = Changed::new(run.join("checkpoint.json"), |b| bump_digit(b, |n| n / 2));
        let got = sha(&checkpoint.bytes());
        assert_eq!(
            verify_fails(&[&run_s]),
            [line("checkpoint.json", &recorded(&run, "checkpoint.json"), &got, "the file in the directory")]
        );
    }
    // The config, edited.
    {
        let config = Changed::new(run.join("config.json"), |b| {
            *b = String::from_utf8(b.clone())
                .unwrap()
                .replace("\"learning_rate\": 0.001", "\"learning_rate\": 0.002")
                .into();
        });
        let got = sha(&config.bytes());
        assert_eq!(
            verify_fails(&[&run_s]),
            [line("config.json", &recorded(&run, "config.json"), &got, "the file in the directory")]
        );
    }
    // The config the manifest records, edited: every file in the directory still matches its
    // hash, and only the re-run shows the change.
    {
        let _manifest = Changed::new(run.join("manifest.json"), |b| {
            let mut m: Value = serde_json::from_slice(b).unwrap();
            m["train_config"]["ppo"]["learning_rate"] = serde_json::json!(0.002);
            *b = serde_json::to_vec_pretty(&m).unwrap();
        });
        let differs = verify_fails(&[&run_s]);
        assert_eq!(differs.len(), 1);
        let prefix = format!("DIFFERS {run_s}: checkpoint.json recorded {} got ", recorded(&run, "checkpoint.json"));
        assert!(differs[0].starts_with(&prefix) && differs[0].ends_with(" (re-run)"), "{differs:?}");
    }
    // One byte of an evaluation's results: the re-run evaluation differs from it.
    {
        let greedy = out.join("runs/k3n100/greedy/seed1");
        // A digit of the results (the summary), not of the inputs the file also records: a bumped
        // digit of its manifest's scenario (a station coordinate, say) would be re-run as given
        // and agree, wherever the middle of the file falls (it moves with the manifest's length,
        // which has no git commit outside a checkout).
        let eval = Changed::new(greedy.join("eval.json"), |b| {
            let summary = b.windows(10).position(|w| w == b"\"summary\":").unwrap();
            let digit = summary + b[summary..].iter().position(u8::is_ascii_digit).unwrap();
            b[digit] = if b[digit] == b'9' { b'0' } else { b[digit] + 1 };
        });
        let differs = verify_fails(&[&greedy.display().to_string()]);
        assert_eq!(differs.len(), 1);
        let prefix = format!("DIFFERS {}: eval.json recorded {} got ", greedy.display(), sha(&eval.bytes()));
        assert!(differs[0].starts_with(&prefix) && differs[0].ends_with(" (re-run)"), "{differs:?}");
    }
    // One byte of the report: rebuilt from the runs, it differs.
    {
        let report = Changed::new(out.join("REPORT.md"), |b| bump_digit(b, |n| n / 2));
        let differs = verify_fails(&[&out_s]);
        assert_eq!(differs.len(), 1, "{differs:?}");
        let prefix = format!("DIFFERS {out_s} (report): REPORT.md recorded {} got ", sha(&report.bytes()));
        assert!(differs[0].starts_with(&prefix) && differs[0].ends_with(" (rebuilt)"), "{differs:?}");
        // It names the command that rebuilds the report as verify does.
        let stderr = text(&bin().args(["verify", &out_s]).output().unwrap().stderr);
        assert!(stderr.contains(&format!("`mmdegat report {out_s}/runs --out {out_s}`")), "{stderr}");
    }
    // Everything restored, everything verifies again.
    run_ok(bin().args(["verify", &out_s]));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The run directories under `dir` (with a manifest.json or an eval.json), sorted.
fn walk_runs(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        if d.join("manifest.json").exists() || d.join("eval.json").exists() {
            found.push(d.clone());
        }
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            }
        }
    }
    found.sort();
    found
}

/// A tiny training of `updates` updates (6-slot episodes, one update per episode).
fn train(out: &Path, updates: &str, extra: &[&str]) -> Command {
    let dir = out.parent().unwrap();
    let scenario = dir.join("scenario.json");
    std::fs::write(&scenario, r#"{"num_uavs": 2, "num_users": 10, "episode_slots": 6, "image_cells": 16}"#).unwrap();
    let mut c = bin();
    c.args(["train", "--model", "mm-degat", "--tiny", "--actors", "2", "--seed", "4", "--quiet", "--config"])
        .arg(&scenario)
        .args(["--episodes", updates, "--out"])
        .arg(out)
        .args(extra);
    c
}

#[test]
fn max_updates_re_runs_a_prefix_against_the_recorded_checkpoint_hashes() {
    let dir = scratch("prefix");
    let run = dir.join("run");
    let run_s = run.display().to_string();
    run_ok(&mut train(&run, "5", &[]));
    let manifest = json(&run.join("manifest.json"));
    let points: Vec<u64> =
        manifest["checkpoint_sha256_at"].as_array().unwrap().iter().map(|p| p[0].as_u64().unwrap()).collect();
    assert_eq!(points, [1, 2, 4, 5], "every power of two and the last update");
    let at = |u: u64| manifest["checkpoint_sha256_at"][points.iter().position(|&p| p == u).unwrap()][1].clone();
    assert_eq!(at(5), Value::from(recorded(&run, "checkpoint.json")));
    // The hash at 4 is the checkpoint of a run stopped after 4 updates.
    let stopped = dir.join("stopped");
    run_ok(&mut train(&stopped, "5", &["--max-updates", "4"]));
    assert_eq!(at(4), Value::from(sha(&std::fs::read(stopped.join("checkpoint.json")).unwrap())));

    let out = run_ok(bin().args(["verify", &run_s, "--max-updates", "3"]));
    assert_eq!(text(&out.stdout), format!("ok {run_s} (training re-run to update 2 of 5)\n"));
    // At or past the last update it is the whole run.
    let out = run_ok(bin().args(["verify", &run_s, "--max-updates", "99"]));
    assert_eq!(text(&out.stdout), format!("ok {run_s}\n"));

    // A recorded prefix hash that the re-run does not give is named.
    let fake = "0".repeat(64);
    {
        let _m = Changed::new(run.join("manifest.json"), |b| {
            let mut m: Value = serde_json::from_slice(b).unwrap();
            m["checkpoint_sha256_at"][1][1] = Value::from(fake.clone());
            *b = serde_json::to_vec_pretty(&m).unwrap();
        });
        let got = at(2);
        let want = format!(
            "DIFFERS {run_s}: checkpoint.json after update 2 recorded {fake} got {} (re-run)",
            got.as_str().unwrap()
        );
        assert_eq!(verify_fails(&[&run_s, "--max-updates", "2"]), [want]);
        // The full verification does not read the prefix hashes.
        run_ok(bin().args(["verify", &run_s]));
    }
    // A manifest from before the hashes were recorded still verifies in full, and a prefix of
    // it is refused before anything runs.
    {
        let _m = Changed::new(run.join("manifest.json"), |b| {
            let mut m: Value = serde_json::from_slice(b).unwrap();
            m.as_object_mut().unwrap().remove("checkpoint_sha256_at");
            *b = serde_json::to_vec_pretty(&m).unwrap();
        });
        run_ok(bin().args(["verify", &run_s]));
        let err = fails_with_one_line(&["verify", &run_s, "--max-updates", "3"]);
        assert!(err.contains("--max-updates 3") && err.contains("records no checkpoint hash"), "{err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_verify_input_is_a_one_line_error() {
    let dir = scratch("bad");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let broken = dir.join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::write(broken.join("manifest.json"), "{ not json").unwrap();
    let (empty, broken, missing) =
        (empty.display().to_string(), broken.display().to_string(), dir.join("missing").display().to_string());
    for (args, needle) in [
        (vec!["verify", &empty], "nothing to verify"),
        (vec!["verify", &missing], "not a directory"),
        (vec!["verify", &broken], "malformed manifest"),
        (vec!["verify", &empty, "--threads", "0"], "--threads"),
        (vec!["verify", &empty, "--max-updates", "0"], "--max-updates"),
        (vec!["verify"], "required"),
    ] {
        let err = fails_with_one_line(&args);
        assert!(err.contains(needle), "{args:?}: `{err}` lacks `{needle}`");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// With rollout segments shorter than the episode (here 2 updates per 6-slot episode) a
/// checkpoint only exists between episodes: the hash points, `--max-updates` and the cadence all
/// fall on episode boundaries, and a stopped and resumed run ends with the uninterrupted bytes.
#[test]
fn rollout_segments_shorter_than_an_episode_checkpoint_on_episode_boundaries() {
    let dir = scratch("segments");
    let first = dir.join("first");
    run_ok(&mut train(&first, "1", &[]));
    let mut config = json(&first.join("config.json"));
    config["ppo"]["rollout_steps"] = Value::from(3);
    config["episodes"] = Value::from(5);
    let config_path = dir.join("segments.json");
    std::fs::write(&config_path, serde_json::to_vec_pretty(&config).unwrap()).unwrap();
    let segments = |out: &Path, extra: &[&str]| {
        let mut c = bin();
        c.args(["train", "--quiet", "--checkpoint-every", "3", "--config"]).arg(&config_path).arg("--out").arg(out);
        c.args(extra);
        c
    };

    let run = dir.join("run");
    let run_s = run.display().to_string();
    run_ok(&mut segments(&run, &[]));
    let manifest = json(&run.join("manifest.json"));
    let points: Vec<u64> =
        manifest["checkpoint_sha256_at"].as_array().unwrap().iter().map(|p| p[0].as_u64().unwrap()).collect();
    assert_eq!(points, [2, 4, 8, 10], "after 1, 2 and 4 episodes, and the last update");
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 1 + 10, "10 updates of 3 slots each");

    // Asked to stop after 3 updates, the run goes on to the boundary at 4.
    let stopped = dir.join("stopped");
    run_ok(&mut segments(&stopped, &["--max-updates", "3"]));
    let at4 = manifest["checkpoint_sha256_at"][1][1].as_str().unwrap().to_owned();
    assert_eq!(sha(&std::fs::read(stopped.join("checkpoint.json")).unwrap()), at4);
    run_ok(bin().args(["train", "--quiet", "--checkpoint-every", "3", "--resume", "--out"]).arg(&stopped));
    for f in ["checkpoint.json", "metrics.csv", "episodes.csv", "checkpoint_hashes.csv"] {
        assert_eq!(std::fs::read(stopped.join(f)).unwrap(), std::fs::read(run.join(f)).unwrap(), "{f}");
    }
    let out = run_ok(bin().args(["verify", &run_s, "--max-updates", "5"]));
    assert_eq!(text(&out.stdout), format!("ok {run_s} (training re-run to update 4 of 10)\n"));
    std::fs::remove_dir_all(&dir).unwrap();
}
