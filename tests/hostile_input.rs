//! Hostile input: configs and flags a user got wrong. Each must give exit code 1 and a single
//! `error: ...` line naming the field or flag (never a panic or an allocation abort), and must
//! write nothing.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::{json, Value};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mmdegat"))
}

/// A fresh scratch directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mmdegat-hostile-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `args` in `dir`; expects exit code 1 and one `error: ` line on stderr that contains
/// `needle`.
fn fails_naming(dir: &Path, args: &[&str], needle: &str) {
    let out = bin().args(args).current_dir(dir).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    assert!(err.starts_with("error: "), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: `{}` lacks `{needle}`", err.trim_end());
}

/// A valid full training config of the small network: 2 UAVs, 10 users, 6-slot episodes.
fn train_config(kind: &str) -> Value {
    json!({
        "scenario": {"num_uavs": 2, "num_users": 10, "episode_slots": 6, "image_cells": 16},
        "model": {
            "kind": kind, "num_uavs": 2, "node_dim": 8, "edge_dim": 3, "graph_hidden": 16,
            "graph_heads": 2, "d_model": 32, "attn_heads": 2, "head_hidden": 32,
            "cnn": {"in_channels": 2, "image_size": 16, "channels": [4, 8, 8], "out_dim": 32}
        },
        "ppo": {"actors": 2, "minibatch_size": 4},
        "seed": 1,
        "episodes": 1,
        "fixed_scenario_seed": null
    })
}

/// `train_config(kind)` with the value at `path` (object keys) set to `value`.
fn with(kind: &str, path: &[&str], value: Value) -> Value {
    let mut config = train_config(kind);
    let (last, parents) = path.split_last().unwrap();
    let mut at = &mut config;
    for key in parents {
        at = &mut at[*key];
    }
    at[*last] = value;
    config
}

#[test]
fn bad_model_scenario_and_ppo_sizes_are_one_line_errors_and_write_nothing() {
    let dir = scratch("train");
    let big = json!(1_000_000_000_000u64);
    let cases: Vec<(Value, &str)> = vec![
        // ModelConfig: each of these used to panic or fail deep inside a layer.
        (with("mm-degat", &["model", "graph_heads"], json!(0)), "model.graph_heads"),
        (with("gcn-ppo", &["model", "graph_hidden"], json!(0)), "model.graph_hidden"),
        (with("mm-degat", &["model", "d_model"], json!(0)), "model.d_model"),
        (with("degat-ppo", &["model", "graph_heads"], json!(3)), "model.graph_hidden"),
        (with("mm-degat", &["model", "attn_heads"], json!(5)), "model.d_model"),
        (with("mm-degat", &["model", "attn_heads"], json!(1000)), "model.attn_heads"),
        (with("cnn-ppo", &["model", "head_hidden"], json!(0)), "model.head_hidden"),
        (with("mm-degat", &["model", "node_dim"], json!(0)), "model.node_dim"),
        (with("degat-ppo", &["model", "edge_dim"], json!(4)), "model.edge_dim"),
        (with("degat-ppo", &["model", "num_uavs"], json!(0)), "model.num_uavs"),
        (with("gcn-ppo", &["model", "graph_hidden"], big.clone()), "1..=4096"),
        (with("cnn-ppo", &["model", "cnn", "channels"], json!([4, 0, 8])), "model.cnn.channels[1]"),
        (with("cnn-ppo", &["model", "cnn", "image_size"], json!(0)), "model.cnn.image_size"),
        (with("cnn-ppo", &["model", "cnn", "in_channels"], json!(3)), "model.cnn.in_channels"),
        (with("mm-degat", &["model", "cnn", "out_dim"], json!(0)), "model.cnn.out_dim"),
        (with("mm-degat", &["model", "cnn", "out_dim"], json!(16)), "model.cnn.out_dim"),
        // Unknown fields inside `model` and `model.cnn`.
        (with("mm-degat", &["model", "graph_head"], json!(4)), "graph_head"),
        (with("mm-degat", &["model", "cnn", "kernel"], json!(3)), "kernel"),
        // Sizes that aborted the process on allocation.
        (with("mm-degat", &["scenario", "num_uavs"], big.clone()), "num_uavs"),
        (with("mm-degat", &["scenario", "num_users"], big.clone()), "num_users"),
        (with("mm-degat", &["scenario", "hotspot_count"], big.clone()), "hotspot_count"),
        (with("mm-degat", &["scenario", "num_subchannels"], big.clone()), "num_subchannels"),
        (with("mm-degat", &["scenario", "episode_slots"], big), "episode_slots"),
        (with("mm-degat", &["ppo", "actors"], json!(1_000_000)), "actors"),
    ];
    let run = dir.join("run");
    for (i, (config, needle)) in cases.iter().enumerate() {
        let file = dir.join(format!("config{i}.json"));
        std::fs::write(&file, config.to_string()).unwrap();
        let (file, out) = (file.display().to_string(), run.display().to_string());
        fails_naming(&dir, &["train", "--config", &file, "--out", &out, "--quiet"], needle);
        assert!(!run.exists(), "case {i} ({needle}) created the run directory");
    }
    // The limits are stated in the message.
    let file = dir.join("limit.json");
    std::fs::write(&file, with("mm-degat", &["scenario", "num_uavs"], json!(65)).to_string()).unwrap();
    fails_naming(&dir, &["train", "--config", &file.display().to_string(), "--out", "run"], "at most 64");
    // The unmodified config is valid: the errors above are the changed field's.
    let file = dir.join("valid.json");
    std::fs::write(&file, train_config("mm-degat").to_string()).unwrap();
    let out = bin()
        .args(["train", "--config", &file.display().to_string(), "--out", &run.display().to_string(), "--quiet"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn zero_threads_and_huge_trace_scenarios_are_refused() {
    let dir = scratch("flags");
    let huge = dir.join("huge.json");
    std::fs::write(&huge, r#"{"num_uavs": 1000000}"#).unwrap();
    let huge = huge.display().to_string();
    let cases: [(&[&str], &str); 5] = [
        (&["train", "--threads", "0", "--out", "run"], "--threads"),
        (&["eval", "--policy", "greedy", "--threads", "0", "--out", "run"], "--threads"),
        (&["reproduce", "--preset", "smoke", "--threads", "0", "--out", "run"], "--threads"),
        (&["bench", "--model", "gcn-ppo", "--threads", "0"], "--threads"),
        (&["trace", "--config", &huge, "--steps", "2", "--out", "t.jsonl"], "num_uavs"),
    ];
    for (args, needle) in cases {
        fails_naming(&dir, args, needle);
    }
    assert!(!dir.join("run").exists() && !dir.join("t.jsonl").exists(), "a refused command wrote output");
}

#[test]
fn trace_replaces_an_existing_file_only_with_force() {
    let dir = scratch("trace");
    let (out, svg) = (dir.join("t.jsonl"), dir.join("t.svg"));
    std::fs::write(&out, "keep me").unwrap();
    std::fs::write(&svg, "keep me too").unwrap();
    let fresh = dir.join("fresh.jsonl");
    let (o, s, f) = (out.display().to_string(), svg.display().to_string(), fresh.display().to_string());
    fails_naming(&dir, &["trace", "--steps", "2", "--out", &o], &o);
    fails_naming(&dir, &["trace", "--steps", "2", "--svg", &s], &s);
    // One existing file refuses the whole command: neither file is written.
    fails_naming(&dir, &["trace", "--steps", "2", "--out", &f, "--svg", &s], &s);
    assert!(!fresh.exists(), "the refused trace wrote --out");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "keep me");
    assert_eq!(std::fs::read_to_string(&svg).unwrap(), "keep me too");
    let ok = bin().args(["trace", "--steps", "2", "--out", &o, "--svg", &s, "--force"]).output().unwrap();
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    assert_eq!(std::fs::read_to_string(&out).unwrap().lines().count(), 3, "header and two slots");
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
}

#[test]
fn a_closed_output_pipe_ends_the_program_quietly_instead_of_a_panic() {
    // `mmdegat reproduce ... | head -1`: the reader is gone before the program prints.
    let dir = scratch("pipe");
    let plan = dir.join("plan").display().to_string();
    let mut child = bin()
        .args(["reproduce", "--preset", "paper", "--plan", &plan])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_ne!(out.status.code(), Some(101), "{err}");
}
