//! How a training run is started, stopped and continued from the command line: SIGINT/SIGTERM
//! stop it with a checkpoint and a distinct exit code, `--resume` continues it bit-identically,
//! starts it when there is nothing to continue (requeue-safe planned jobs) and changes its
//! length, progress lines appear without a terminal, and a preset's training sizes apply on top
//! of a scenario file.

mod common;
use common::{bin, run_ok, scratch, snapshot};
use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output};

/// This suite's prefix for scratch directories.
const SUITE: &str = "run-control";

/// Runs `args`; expects exit code 1 with one `error: ` line containing `needle`.
fn fails_naming<S: AsRef<OsStr> + std::fmt::Debug>(args: &[S], needle: &str) {
    let out = bin().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    assert!(err.starts_with("error: ") && err.contains(needle), "{args:?}: `{}` lacks `{needle}`", err.trim_end());
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A 2-UAV, 10-user scenario with 6-slot episodes and the small network's 16x16 image.
fn scenario_file(dir: &Path) -> String {
    let path = dir.join("scenario.json");
    std::fs::write(&path, r#"{"num_uavs": 2, "num_users": 10, "episode_slots": 6, "image_cells": 16}"#).unwrap();
    path.display().to_string()
}

/// The arguments of a small run of `episodes` episodes (one update each) into `out`, then
/// `extra`: the default (Table II) PPO settings, which have no schedule over the run's length.
fn small_run(scenario: &str, episodes: &str, out: &Path, extra: &[&str]) -> Vec<String> {
    let args = ["train", "--config", scenario, "--tiny", "--model", "gcn-ppo", "--actors", "2", "--episodes", episodes];
    let out = ["--out", out.to_str().unwrap()];
    args.iter().chain(&out).chain(extra).map(|s| s.to_string()).collect()
}

/// The files a finished run writes that are a function of its config and seed.
const RESULT_FILES: [&str; 7] = [
    "config.json",
    "metrics.csv",
    "episodes.csv",
    "checkpoint.json",
    "checkpoint_hashes.csv",
    "curve.svg",
    "manifest.json",
];

/// The update of the checkpoint in `dir`.
#[cfg(unix)]
fn checkpoint_update(dir: &Path) -> u64 {
    let state: serde_json::Value = serde_json::from_slice(&read(&dir.join("checkpoint.json"))).unwrap();
    state["update"].as_u64().unwrap()
}

/// Rows of `metrics.csv` in `dir` (0 while it is missing).
#[cfg(unix)]
fn metrics_rows(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("metrics.csv")).map_or(0, |t| t.lines().count().saturating_sub(1))
}

/// Starts `args`, waits until the run in `dir` has done an update more than `after`, sends
/// `signal` (`INT` or `TERM`) and returns what the process printed and its exit status.
#[cfg(unix)]
fn interrupt<S: AsRef<OsStr>>(args: &[S], dir: &Path, after: usize, signal: &str) -> Output {
    use std::process::Stdio;
    use std::time::{Duration, Instant};
    let child = bin().args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let start = Instant::now();
    while metrics_rows(dir) <= after {
        assert!(start.elapsed() < Duration::from_secs(60), "no update after {after} within a minute");
        std::thread::sleep(Duration::from_millis(5));
    }
    let kill = Command::new("kill").args([&format!("-{signal}"), &child.id().to_string()]).status().unwrap();
    assert!(kill.success());
    child.wait_with_output().unwrap()
}

#[cfg(unix)]
#[test]
fn a_signal_stops_the_run_with_a_checkpoint_and_resume_gives_the_uninterrupted_bytes() {
    let dir = scratch(SUITE, "signal");
    let scenario = scenario_file(&dir);
    let (full, part) = (dir.join("full"), dir.join("part"));
    // Long enough (a few seconds) that the signals arrive well before the end.
    let episodes = "300";
    run_ok(&small_run(&scenario, episodes, &full, &["--quiet"]));
    let args = small_run(&scenario, episodes, &part, &["--quiet", "--checkpoint-every", "1000"]);
    let out = interrupt(&args, &part, 0, "INT");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "SIGINT exits 130: {err}");
    assert!(err.contains("stopped by SIGINT") && err.contains("--resume"), "{err}");
    // The checkpoint was written at the stop, not at the cadence (1000), and the CSVs end there.
    let stopped = checkpoint_update(&part);
    assert!((1..300).contains(&stopped), "stopped at update {stopped}");
    assert_eq!(metrics_rows(&part), stopped as usize, "the CSVs are cut at the checkpoint");
    assert!(!part.join("manifest.json").exists(), "an interrupted run has no manifest");
    // Resumed, and stopped again by SIGTERM.
    let resume = ["train", "--resume", "--quiet", "--checkpoint-every", "1000", "--out", part.to_str().unwrap()];
    let out = interrupt(&resume, &part, stopped as usize, "TERM");
    assert_eq!(out.status.code(), Some(143), "SIGTERM exits 143: {}", String::from_utf8_lossy(&out.stderr));
    let again = checkpoint_update(&part);
    assert!(again > stopped && again < 300, "stopped at update {again} after {stopped}");
    run_ok(&resume);
    for f in RESULT_FILES {
        assert!(read(&full.join(f)) == read(&part.join(f)), "{f} differs from the uninterrupted run's");
    }
}

#[test]
fn resume_without_a_checkpoint_starts_fresh_and_refuses_another_config() {
    let dir = scratch(SUITE, "fresh");
    let scenario = scenario_file(&dir);
    let (plain, fresh) = (dir.join("plain"), dir.join("fresh"));
    run_ok(&small_run(&scenario, "3", &plain, &["--quiet"]));
    // No directory at all: --resume starts the run, and says so.
    let args = small_run(&scenario, "3", &fresh, &["--quiet", "--resume"]);
    let out = run_ok(&args);
    assert!(String::from_utf8_lossy(&out.stderr).contains("starting a fresh run"));
    for f in RESULT_FILES {
        assert!(read(&plain.join(f)) == read(&fresh.join(f)), "{f} differs from a plain run's");
    }
    // What a run killed before its first checkpoint leaves: its config and some rows.
    let killed = dir.join("killed");
    std::fs::create_dir_all(&killed).unwrap();
    std::fs::write(killed.join("config.json"), read(&plain.join("config.json"))).unwrap();
    std::fs::write(killed.join("metrics.csv"), "update,env_steps\n1,12\n").unwrap();
    let args = small_run(&scenario, "3", &killed, &["--quiet", "--resume"]);
    run_ok(&args);
    for f in RESULT_FILES {
        assert!(read(&plain.join(f)) == read(&killed.join(f)), "{f} differs after a start over leftovers");
    }
    // A recorded run of another config is refused, with or without a checkpoint.
    let other = small_run(&scenario, "3", &plain, &["--quiet", "--resume", "--seed", "9"]);
    let before = snapshot(&plain);
    fails_naming(&other, "seed: recorded 1, given 9");
    assert!(snapshot(&plain) == before, "a refused resume changed the run");
    std::fs::remove_file(killed.join("checkpoint.json")).unwrap();
    let other = small_run(&scenario, "3", &killed, &["--quiet", "--resume", "--mode", "paper"]);
    fails_naming(&other, "ppo.mode: recorded \"sync\", given \"paper\"");
    // A bare --resume of a finished run rewrites its files as they were.
    run_ok(&["train", "--resume", "--quiet", "--out", fresh.to_str().unwrap()]);
    for f in RESULT_FILES {
        assert!(read(&plain.join(f)) == read(&fresh.join(f)), "{f} changed on resuming a finished run");
    }
}

#[test]
fn planned_training_lines_are_requeue_safe() {
    let dir = scratch(SUITE, "requeue");
    run_ok(&["reproduce", "--preset", "smoke", "--plan", dir.to_str().unwrap()]);
    let jobs = String::from_utf8(read(&dir.join("train_jobs.txt"))).unwrap();
    assert!(jobs.lines().all(|l| l.ends_with(" --resume")), "{jobs}");
    let line: Vec<&str> = jobs.lines().next().unwrap().split_whitespace().skip(1).collect();
    let run_dir = dir.join(line[line.iter().position(|a| *a == "--out").unwrap() + 1]);
    let job = || bin().args(&line).current_dir(&dir).output().unwrap();
    let first = job();
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let finished = snapshot(&run_dir);
    // Requeued after it finished: nothing changes.
    let again = job();
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    assert!(snapshot(&run_dir) == finished, "re-running a finished job changed its files");
    // Stopped early, then run again: the files of the uninterrupted job.
    std::fs::remove_dir_all(&run_dir).unwrap();
    let stopped = bin().args(&line).args(["--max-updates", "1"]).current_dir(&dir).output().unwrap();
    assert!(stopped.status.success());
    assert!(!run_dir.join("manifest.json").exists());
    assert!(job().status.success());
    let mut resumed = snapshot(&run_dir);
    let mut finished = finished;
    // Wall-clock seconds are the one file that is not reproducible.
    resumed.remove("timing.csv");
    finished.remove("timing.csv");
    assert!(resumed == finished, "a requeued job's files differ from an uninterrupted job's");
    // A plan written before the lines carried --resume (they had --quiet) is the same plan.
    let old = jobs.replace(" --resume", " --quiet");
    std::fs::write(dir.join("train_jobs.txt"), old).unwrap();
    run_ok(&["reproduce", "--preset", "smoke", "--plan", dir.to_str().unwrap()]);
    assert_eq!(String::from_utf8(read(&dir.join("train_jobs.txt"))).unwrap(), jobs, "the old plan was rewritten");
    let sbatch = String::from_utf8(read(&dir.join("job.sbatch"))).unwrap();
    assert!(sbatch.contains("#SBATCH --requeue") && sbatch.contains("exec "), "{sbatch}");
}

#[test]
fn extending_a_finished_run_gives_the_files_of_a_longer_run() {
    let dir = scratch(SUITE, "extend");
    let scenario = scenario_file(&dir);
    let (long, extended) = (dir.join("long"), dir.join("extended"));
    run_ok(&small_run(&scenario, "5", &long, &["--quiet"]));
    run_ok(&small_run(&scenario, "3", &extended, &["--quiet"]));
    let three = snapshot(&extended);
    // Shorter than the updates done: refused, nothing changed.
    fails_naming(&["train", "--resume", "--episodes", "2", "--out", extended.to_str().unwrap()], "3 updates are done");
    assert!(snapshot(&extended) == three);
    run_ok(&["train", "--resume", "--episodes", "5", "--quiet", "--out", extended.to_str().unwrap()]);
    for f in ["config.json", "metrics.csv", "episodes.csv", "checkpoint.json", "curve.svg"] {
        assert!(read(&long.join(f)) == read(&extended.join(f)), "{f} differs from the 5-episode run's");
    }
    // The hashes of the checkpoints before the extension recorded 3 episodes: dropped; the
    // later ones (update 4 and the last, 5) are the longer run's.
    let hashes = |d: &Path| String::from_utf8(read(&d.join("checkpoint_hashes.csv"))).unwrap();
    let long_rows: Vec<String> =
        hashes(&long).lines().filter(|l| l.starts_with("4,") || l.starts_with("5,")).map(String::from).collect();
    assert_eq!(hashes(&extended).lines().skip(1).map(String::from).collect::<Vec<_>>(), long_rows);
    // And the extended run verifies: the re-run's hashes from the extension on match.
    let out = run_ok(&["verify", extended.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("ok "), "{}", String::from_utf8_lossy(&out.stdout));
    // A schedule over the run (the quick preset decays the log-std) makes a longer run another
    // run: refused.
    let quick = dir.join("quick");
    let args =
        ["train", "--preset", "quick", "--config", &scenario, "--actors", "1", "--episodes", "1", "--quiet", "--out"];
    run_ok(&[&args[..], &[quick.to_str().unwrap()]].concat());
    let before = snapshot(&quick);
    fails_naming(&["train", "--resume", "--episodes", "2", "--out", quick.to_str().unwrap()], "ppo.final_log_std");
    assert!(snapshot(&quick) == before, "a refused extension changed the run");
}

#[test]
fn without_a_terminal_progress_comes_as_plain_lines() {
    let dir = scratch(SUITE, "progress");
    let scenario = scenario_file(&dir);
    let run = dir.join("run");
    // stderr is a pipe here: 20 updates give a line every 2 updates.
    let out = run_ok(&small_run(&scenario, "20", &run, &[]));
    let err = String::from_utf8_lossy(&out.stderr);
    for u in (2..=20).step_by(2) {
        let line = format!("update {u}/20 ({}%), episode {u}/20 per actor, mean reward ", u * 5);
        assert!(err.contains(&line), "no `{line}` in:\n{err}");
    }
    assert!(err.lines().filter(|l| l.contains(" update ")).all(|l| l.ends_with(" env steps/s")), "{err}");
    let quiet = run_ok(&small_run(&scenario, "20", &dir.join("quiet"), &["--quiet"]));
    assert!(!String::from_utf8_lossy(&quiet.stderr).contains("update "), "--quiet prints no progress");
}

#[test]
fn a_preset_sizes_a_scenario_file_that_leaves_them_out() {
    let dir = scratch(SUITE, "preset");
    let file = dir.join("my_scenario.json");
    std::fs::write(&file, r#"{"num_uavs": 3, "num_users": 30}"#).unwrap();
    let run = dir.join("run");
    let (file_s, run_s) = (file.to_str().unwrap(), run.to_str().unwrap());
    let out = run_ok(&[
        "train",
        "--preset",
        "quick",
        "--config",
        file_s,
        "--episodes",
        "1",
        "--max-updates",
        "1",
        "--out",
        run_s,
    ]);
    let config: serde_json::Value = serde_json::from_slice(&read(&run.join("config.json"))).unwrap();
    // The file's fields, the quick preset's sizes (16x16 image, 50 slots), the defaults' rest.
    assert_eq!(config["scenario"]["num_uavs"], 3);
    assert_eq!(config["scenario"]["num_users"], 30);
    assert_eq!(config["scenario"]["image_cells"], 16);
    assert_eq!(config["scenario"]["episode_slots"], 50);
    assert_eq!(config["scenario"]["area_side_m"], 1000.0);
    assert_eq!(config["model"]["num_uavs"], 3);
    assert_eq!(config["model"]["cnn"]["image_size"], 16);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("scenario.num_uavs, scenario.num_users from ") && err.contains("from preset quick"), "{err}");
    // A field the file sets wins over the preset's.
    std::fs::write(&file, r#"{"num_uavs": 3, "num_users": 30, "episode_slots": 10}"#).unwrap();
    let args = [
        "train",
        "--preset",
        "quick",
        "--config",
        file_s,
        "--episodes",
        "1",
        "--max-updates",
        "1",
        "--quiet",
        "--force",
    ];
    run_ok(&[&args[..], &["--out", run_s]].concat());
    let config: serde_json::Value = serde_json::from_slice(&read(&run.join("config.json"))).unwrap();
    assert_eq!(config["scenario"]["episode_slots"], 10);
    assert_eq!(config["scenario"]["image_cells"], 16);
    // A full training config without model.num_uavs takes the scenario's.
    let mut full = config.clone();
    full["model"].as_object_mut().unwrap().remove("num_uavs");
    let full_file = dir.join("full.json");
    std::fs::write(&full_file, full.to_string()).unwrap();
    let full_run = dir.join("full-run");
    run_ok(&[
        "train",
        "--config",
        full_file.to_str().unwrap(),
        "--max-updates",
        "1",
        "--quiet",
        "--out",
        full_run.to_str().unwrap(),
    ]);
    assert!(read(&full_run.join("config.json")) == read(&run.join("config.json")));
    // One that names another number is refused.
    full["model"]["num_uavs"] = serde_json::json!(2);
    std::fs::write(&full_file, full.to_string()).unwrap();
    let bad = dir.join("bad").display().to_string();
    fails_naming(
        &["train", "--config", full_file.to_str().unwrap(), "--out", &bad],
        "model.num_uavs is 2 but scenario.num_uavs is 3",
    );
}

#[test]
fn the_study_gate_init_belongs_to_mm_degat_alone() {
    let dir = scratch(SUITE, "gate");
    let file = dir.join("scenario.json");
    std::fs::write(&file, r#"{"num_uavs": 2, "num_users": 10, "episode_slots": 4}"#).unwrap();
    let run = dir.join("run");
    let one = ["--episodes", "1", "--actors", "1", "--max-updates", "1", "--quiet", "--out"];
    run_ok(
        &[&["train", "--preset", "study", "--config", file.to_str().unwrap()][..], &one, &[run.to_str().unwrap()]]
            .concat(),
    );
    let config: serde_json::Value = serde_json::from_slice(&read(&run.join("config.json"))).unwrap();
    assert_eq!(config["model"]["gate_init"], "graph");
    // The same full config under another --model: the gate init goes back to random, and says why.
    let full_file = dir.join("full.json");
    std::fs::write(&full_file, config.to_string()).unwrap();
    let other = dir.join("other");
    let out = run_ok(&[
        "train",
        "--config",
        full_file.to_str().unwrap(),
        "--model",
        "gcn-ppo",
        "--max-updates",
        "1",
        "--out",
        other.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("model.gate_init from --model"), "{err}");
    let config: serde_json::Value = serde_json::from_slice(&read(&other.join("config.json"))).unwrap();
    assert_eq!((&config["model"]["kind"], &config["model"]["gate_init"]), (&"gcn-ppo".into(), &"random".into()));
    // A file that asks a baseline for the graph init is refused, naming the field.
    let mut bad = config.clone();
    bad["model"]["gate_init"] = "graph".into();
    std::fs::write(&full_file, bad.to_string()).unwrap();
    let out = dir.join("bad").display().to_string();
    fails_naming(&["train", "--config", full_file.to_str().unwrap(), "--out", &out], "model.gate_init");
}
