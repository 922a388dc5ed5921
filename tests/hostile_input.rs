//! Hostile input: configs and flags a user got wrong, checkpoints that do not fit, and two
//! processes on one run directory. Each must give exit code 1 and a single `error: ...` line
//! naming the field, file or directory (never a panic, an allocation abort or a NaN result), and
//! must change no file.

mod common;
use common::{bin, run_ok, scratch, snapshot};
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};

use mmdegat::env::config::FLOAT_FIELDS;
use mmdegat::env::{ConfigError, Env, Greedy, Patrol, Policy, ScenarioConfig};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use serde_json::{json, Value};

/// This suite's prefix for scratch directories.
const SUITE: &str = "hostile-test";

/// Runs `args` in `dir`; expects exit code 1 and one `error: ` line on stderr that contains
/// `needle`, and returns that line.
fn fails_naming(dir: &Path, args: &[&str], needle: &str) -> String {
    one_line_error(&bin().args(args).current_dir(dir).output().unwrap(), &format!("{args:?}"), needle)
}

/// Checks that `out` is exit code 1 with one `error: ` line containing `needle`; returns it.
fn one_line_error(out: &Output, what: &str, needle: &str) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{what}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{what}: {err}");
    assert!(err.starts_with("error: "), "{what}: {err}");
    assert!(!err.contains("panicked"), "{what}: {err}");
    assert!(err.contains(needle), "{what}: `{}` lacks `{needle}`", err.trim_end());
    err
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
    let dir = scratch(SUITE, "train");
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
        // Each size within its bound, but 256 actors x 500 steps of 1024x1024 images is about
        // 2 TiB of rollout: refused before anything is allocated.
        (
            json!({
                "scenario": {"num_uavs": 2, "num_users": 10, "episode_slots": 500, "image_cells": 1024},
                "model": train_config("gcn-ppo")["model"],
                "ppo": {"actors": 256},
                "seed": 1, "episodes": 1, "fixed_scenario_seed": null
            }),
            "GiB of observations",
        ),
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
    let dir = scratch(SUITE, "flags");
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
    let dir = scratch(SUITE, "trace");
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
    // The HTML page is refused and replaced the same way.
    let html = dir.join("t.html");
    std::fs::write(&html, "keep me three").unwrap();
    let h = html.display().to_string();
    fails_naming(&dir, &["trace", "--steps", "2", "--html", &h], &h);
    assert_eq!(std::fs::read_to_string(&html).unwrap(), "keep me three");
    run_ok(&["trace", "--steps", "2", "--html", &h, "--force"]);
    assert!(std::fs::read_to_string(&html).unwrap().starts_with("<!DOCTYPE html>"));
}

#[test]
fn a_closed_output_pipe_ends_the_program_quietly_instead_of_a_panic() {
    // `mmdegat reproduce ... | head -1`: the reader is gone before the program prints.
    let dir = scratch(SUITE, "pipe");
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

/// The file `name` in `dir` holding `config`; its path as a string.
fn config_file(dir: &Path, name: &str, config: &Value) -> String {
    let path = dir.join(name);
    std::fs::write(&path, serde_json::to_string_pretty(config).unwrap()).unwrap();
    path.display().to_string()
}

#[test]
fn finite_but_absurd_physics_is_refused_naming_the_field() {
    let dir = scratch(SUITE, "physics");
    // Each of these used to run and report a NaN KPI with exit code 0.
    let cases: [(&str, f64); 18] = [
        ("blade_profile_power_w", 1.7e308),
        ("induced_power_w", 1e300),
        ("snr_gap_db", 1e300),
        ("snr_gap_db", -1e300),
        ("path_loss_exponent_los", 0.0),
        ("path_loss_exponent_nlos", 1e10),
        ("tx_antenna_gain", 1e300),
        ("rx_antenna_gain", 0.0),
        ("noise_psd_dbm_per_hz", 1e10),
        ("carrier_frequency_hz", 1e-300),
        ("transmit_power_w", -1.0),
        ("rotor_tip_speed_mps", 1e-300),
        ("hover_induced_velocity_mps", 0.0),
        ("los_b", 1e300),
        ("battery_capacity_j", 1e300),
        ("weight_fairness", 1e308),
        ("subchannel_bandwidth_hz", 1e300),
        ("air_density_kg_m3", -1.0),
    ];
    let (run, trace) = (dir.join("run"), dir.join("t.jsonl"));
    let (run_s, trace_s) = (run.display().to_string(), trace.display().to_string());
    for (i, (field, value)) in cases.into_iter().enumerate() {
        // Inside a training config, the field is named by its path there.
        let file = config_file(&dir, &format!("train{i}.json"), &with("mm-degat", &["scenario", field], json!(value)));
        let needle = format!("`scenario.{field}`: must lie in [");
        fails_naming(&dir, &["train", "--config", &file, "--out", &run_s, "--quiet"], &needle);
        // In a scenario file, by its name, after the file's.
        let scenario = Value::Object([(field.to_owned(), json!(value))].into_iter().collect());
        let file = config_file(&dir, &format!("scenario{i}.json"), &scenario);
        let needle = format!("{file}: invalid config field `{field}`: must lie in [");
        fails_naming(&dir, &["trace", "--config", &file, "--steps", "2", "--out", &trace_s], &needle);
    }
    // Every field in range, but a link so weak that the rate below a UAV rounds to 0 bit/s:
    // eps_max would be 0 and the normalised efficiency 0 / 0.
    let weak = json!({
        "uav_altitude_m": 1e4, "coverage_radius_m": 2e4, "path_loss_exponent_los": 8.0,
        "path_loss_exponent_nlos": 8.0, "transmit_power_w": 1e-6, "tx_antenna_gain": 1e-3,
        "rx_antenna_gain": 1e-3, "carrier_frequency_hz": 3e11, "noise_psd_dbm_per_hz": -100.0,
        "subchannel_bandwidth_hz": 1e10, "snr_gap_db": -50.0
    });
    let file = config_file(&dir, "weak.json", &weak);
    fails_naming(&dir, &["trace", "--config", &file, "--steps", "2", "--out", &trace_s], "rate directly below a UAV");
    fails_naming(&dir, &["eval", "--policy", "greedy", "--config", &file], "rate directly below a UAV");
    assert!(!run.exists() && !trace.exists(), "a refused command wrote output");
}

/// Absurd values for any float field: huge, tiny, zero, negative.
const ABSURD: [f64; 10] = [f64::MAX, -f64::MAX, 1.7e308, 1e300, -1e300, 1e-300, 5e-324, 0.0, -1.0, 1e20];

/// A value in `[min, max]`: log-uniform when the range is positive, so that every decade is met,
/// and now and then an end of the range.
fn in_range(min: f64, max: f64) -> BoxedStrategy<f64> {
    let inner = if min > 0.0 {
        (min.ln()..=max.ln()).prop_map(move |x| x.exp().clamp(min, max)).boxed()
    } else {
        (min..=max).boxed()
    };
    prop_oneof![8 => inner, 1 => Just(min), 1 => Just(max)].boxed()
}

prop_compose! {
    /// A scenario config as JSON, and whether it holds absurd values: every float field drawn in
    /// its documented range and the relations between fields kept (dt = dt_m + dt_s, R_cov > h,
    /// the hotspot margin at most L / 2, one station in the area), small sizes so that an episode
    /// is quick, then up to two float fields replaced by an absurd value.
    fn scenario_json()(
        floats in FLOAT_FIELDS.iter().map(|f| in_range(f.min, f.max)).collect::<Vec<_>>(),
        slot in in_range(2e-3, 3600.0),
        movement_fraction in 0.01f64..0.99,
        coverage_over_altitude in 1.01f64..10.0,
        margin_fraction in 0.0f64..=1.0,
        station in (0.0f64..=1.0, 0.0f64..=1.0),
        sizes in (1usize..=4, 1usize..=20, 1usize..=4, 1usize..=8, 1usize..=16, 1usize..=4),
        running in any::<bool>(),
        absurd in prop::collection::vec((0..FLOAT_FIELDS.len(), prop::sample::select(ABSURD.to_vec())), 0..=2),
    ) -> (Value, bool) {
        let mut c = serde_json::Map::new();
        for (f, v) in FLOAT_FIELDS.iter().zip(floats) {
            c.insert(f.name.into(), json!(v));
        }
        let get = |c: &serde_json::Map<String, Value>, k: &str| c[k].as_f64().unwrap();
        // Both phases at least their 1 ms minimum, adding up to the slot.
        let movement = 1e-3 + movement_fraction * (slot - 2e-3);
        c.insert("slot_duration_s".into(), json!(slot));
        c.insert("movement_duration_s".into(), json!(movement));
        c.insert("service_duration_s".into(), json!(slot - movement));
        let coverage = (get(&c, "uav_altitude_m") * coverage_over_altitude).min(1e5);
        c.insert("coverage_radius_m".into(), json!(coverage));
        let side = get(&c, "area_side_m");
        c.insert("hotspot_margin_m".into(), json!(margin_fraction * (side / 2.0)));
        c.insert("stations".into(), json!([[station.0 * side, station.1 * side]]));
        let (k, n, slots, subchannels, cells, hotspots) = sizes;
        c.insert("num_uavs".into(), json!(k));
        c.insert("num_users".into(), json!(n));
        c.insert("episode_slots".into(), json!(slots));
        c.insert("num_subchannels".into(), json!(subchannels));
        c.insert("image_cells".into(), json!(cells));
        c.insert("hotspot_count".into(), json!(hotspots));
        c.insert("fairness_reward".into(), json!(if running { "running" } else { "increment" }));
        for &(i, v) in &absurd {
            c.insert(FLOAT_FIELDS[i].name.into(), json!(v));
        }
        (Value::Object(c), !absurd.is_empty())
    }
}

/// Fails unless every number a step reports, and its observation, is finite.
fn check_step(r: &mmdegat::env::StepResult) -> Result<(), TestCaseError> {
    let k = r.info.kpis;
    let numbers = [
        r.reward,
        r.parts.efficiency,
        r.parts.fairness,
        r.parts.penalty,
        r.info.slot_bits,
        r.info.slot_energy_j,
        k.efficiency_bit_per_j,
        k.efficiency_norm,
        k.fairness,
        k.composite,
    ];
    prop_assert!(numbers.iter().all(|x| x.is_finite()), "slot {}: {numbers:?}", r.info.slot);
    prop_assert!((0.0..=1.0 + 1e-9).contains(&k.fairness), "Jain's index {}", k.fairness);
    prop_assert!(k.efficiency_norm >= 0.0, "normalised efficiency {}", k.efficiency_norm);
    prop_assert!(r.obs.image.data.iter().all(|x| x.is_finite()), "image");
    prop_assert!(r.obs.graph.node_features.iter().all(|x| x.is_finite()), "node features");
    prop_assert!(r.obs.graph.edge_features.iter().flatten().all(|x| x.is_finite()), "edge features");
    Ok(())
}

/// Up to 3 slots of `config` with random actions (beyond the [-1, 1] clip too), then with
/// Greedy and with Patrol, each step checked.
fn run_short_episodes(config: ScenarioConfig, seed: u64) -> Result<(), TestCaseError> {
    let mut env = Env::new(config).map_err(|e| TestCaseError::fail(format!("a validated config was refused: {e}")))?;
    let k = env.config().num_uavs;
    let slots = env.config().episode_slots.min(3);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    env.reset(seed);
    for _ in 0..slots {
        let action: Vec<f64> = (0..2 * k).map(|_| rng.random_range(-2.0..2.0)).collect();
        check_step(&env.step(&action).map_err(|e| TestCaseError::fail(e.to_string()))?)?;
    }
    let rules: [Box<dyn Policy>; 2] = [Box::new(Greedy::new()), Box::new(Patrol::new())];
    for mut policy in rules {
        let mut obs = env.reset(seed);
        policy.reset(&env);
        for _ in 0..slots {
            let action = policy.act(&env, &obs);
            let step = env.step(&action).map_err(|e| TestCaseError::fail(format!("{}: {e}", policy.name())))?;
            check_step(&step)?;
            obs = step.obs;
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Any scenario that passes validation runs with finite KPIs, rewards and observations; one
    /// whose fields are all in range and consistent is refused only for a derived quantity.
    #[test]
    fn every_scenario_that_passes_validation_gives_finite_kpis_and_rewards(
        (json, absurd) in scenario_json(),
        seed in any::<u64>(),
    ) {
        match ScenarioConfig::from_json_str(&json.to_string()) {
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(!msg.contains('\n'), "{msg}");
                if !absurd {
                    prop_assert!(matches!(e, ConfigError::Derived { .. }), "in range, yet refused: {msg}");
                }
            }
            Ok(config) => run_short_episodes(config, seed)?,
        }
    }
}

#[test]
fn type_errors_and_unknown_fields_name_their_path_line_and_column() {
    let dir = scratch(SUITE, "paths");
    let run = dir.join("run").display().to_string();
    // (the changed value in a valid training config, its path, what the message says of it)
    let cases: [(&[&str], Value, &str); 5] = [
        (&["ppo", "learning_rate"], json!("NaN"), r#"invalid type: string "NaN", expected f64"#),
        (&["model", "cnn", "channels"], json!([4, "eight", 8]), r#"invalid type: string "eight", expected usize"#),
        (&["scenario", "num_users"], json!(-3), "invalid value: integer `-3`, expected usize"),
        (&["ppo", "learning_rat"], json!(0.1), "unknown field `learning_rat`"),
        (&["scenario", "stations"], json!([[1.0, 2.0], [3.0, null]]), "invalid type: null, expected f64"),
    ];
    for (i, (path, value, message)) in cases.into_iter().enumerate() {
        let config = with("mm-degat", path, value);
        let file = config_file(&dir, &format!("train{i}.json"), &config);
        let text = std::fs::read_to_string(&file).unwrap();
        // The line of the changed value, counted here from the file itself.
        let key = format!("\"{}\"", path.last().unwrap());
        let line = text.lines().position(|l| l.contains(&key)).unwrap() + 1;
        let field = match path.join(".").as_str() {
            "model.cnn.channels" => "model.cnn.channels[1]".to_owned(),
            "scenario.stations" => "scenario.stations[1][1]".to_owned(),
            p => p.to_owned(),
        };
        let err = fails_naming(&dir, &["train", "--config", &file, "--out", &run], &format!("{file}: "));
        assert!(err.contains(&format!("{field}: {message}")), "{err}");
        // A list spans several lines: its element sits on the list's line or below.
        let at = err.rsplit("at line ").next().unwrap();
        let got: usize = at.split(' ').next().unwrap().parse().unwrap();
        assert!(got >= line && got < line + 12, "{err}: line {got}, the value is on line {line} or just below");
    }
    // A scenario file read by train, eval and trace.
    let file = config_file(&dir, "scenario.json", &json!({"num_users": 10, "max_speed_mps": "fast"}));
    let needle =
        format!("{file}: malformed config field `max_speed_mps`: invalid type: string \"fast\", expected f64 at line");
    fails_naming(&dir, &["train", "--config", &file, "--out", &run], &needle);
    fails_naming(&dir, &["eval", "--policy", "greedy", "--config", &file], &needle);
    fails_naming(&dir, &["trace", "--config", &file, "--out", "t.jsonl"], &needle);
    let file = config_file(&dir, "unknown.json", &json!({"num_users": 10, "num_uav": 3}));
    fails_naming(&dir, &["trace", "--config", &file, "--out", "t.jsonl"], "`num_uav`: unknown field `num_uav`");
    assert!(!dir.join("run").exists() && !dir.join("t.jsonl").exists());
}

/// A finished 2-update run of the small network in `dir/run`: 2-slot episodes, 2 actors.
fn finished_run(dir: &Path, kind: &str, episodes: u64) -> PathBuf {
    let mut config = with(kind, &["scenario", "episode_slots"], json!(2));
    config["episodes"] = json!(episodes);
    let file = config_file(dir, "config.json", &config);
    let run = dir.join("run");
    run_ok(&["train", "--config", &file, "--out", &run.display().to_string(), "--quiet"]);
    run
}

#[test]
fn a_failed_resume_changes_no_file_of_the_run() {
    let dir = scratch(SUITE, "resume");
    let run = finished_run(&dir, "mm-degat", 2);
    let original = snapshot(&run);
    assert!(original.contains_key("manifest.json") && original.contains_key("curve.svg"));
    let ckpt = run.join("checkpoint.json");
    let good: Value = serde_json::from_slice(&original["checkpoint.json"]).unwrap();
    type Breaker = fn(&mut Value);
    let cases: [(&str, Breaker); 12] = [
        ("has shape", |c| {
            c["network"]["params"][1]["data"].as_array_mut().unwrap().pop();
        }),
        ("checkpoint is for", |c| c["config"]["model"]["kind"] = json!("degat-ppo")),
        ("checkpoint is for", |c| {
            c["config"]["scenario"]["num_uavs"] = json!(3);
            c["config"]["model"]["num_uavs"] = json!(3);
        }),
        ("network.params[0].data[0]: invalid type: null, expected f32", |c| {
            c["network"]["params"][0]["data"][0] = Value::Null
        }),
        ("value 0 is inf, it must be finite", |c| c["network"]["params"][0]["data"][0] = json!(1e39)),
        // Every weight finite, the forward pass not: refused before the run's files are touched.
        ("the forward pass overflows", |c| {
            for p in c["network"]["params"].as_array_mut().unwrap() {
                for v in p["data"].as_array_mut().unwrap() {
                    *v = json!(3e38);
                }
            }
        }),
        ("adam.v: value 0 is -1.0, it must be finite and >= 0", |c| {
            c["network"]["adam"]["v"][0]["data"][0] = json!(-1.0)
        }),
        ("`scenario.episode_slots`: must be at least 1", |c| c["config"]["scenario"]["episode_slots"] = json!(0)),
        ("1 actor states for 2 actors", |c| {
            c["actors"].as_array_mut().unwrap().pop();
        }),
        ("env steps after", |c| c["env_steps"] = json!(7)),
        ("malformed checkpoint: config.ppo.epochs: invalid type: string", |c| {
            c["config"]["ppo"]["epochs"] = json!("3")
        }),
        ("malformed checkpoint: extra: unknown field `extra`", |c| c["extra"] = json!(1)),
    ];
    let out = run.display().to_string();
    let ckpt_s = ckpt.display().to_string();
    for (needle, break_it) in cases {
        let mut bad = good.clone();
        break_it(&mut bad);
        std::fs::write(&ckpt, serde_json::to_vec(&bad).unwrap()).unwrap();
        let before = snapshot(&run);
        let err = fails_naming(&dir, &["train", "--resume", "--out", &out, "--quiet"], needle);
        assert!(err.starts_with(&format!("error: {ckpt_s}: ")), "{err}");
        assert!(snapshot(&run) == before, "`{needle}`: the failed resume changed a file of the run");
    }
    // eval and trace name the file too.
    let mut bad = good.clone();
    bad["network"]["params"][0]["data"][0] = Value::Null;
    std::fs::write(&ckpt, serde_json::to_vec(&bad).unwrap()).unwrap();
    for args in [vec!["eval", "--checkpoint", &ckpt_s], vec!["trace", "--checkpoint", &ckpt_s, "--out", "t.jsonl"]] {
        let err = fails_naming(&dir, &args, &format!("{ckpt_s}: malformed checkpoint: network.params[0].data[0]"));
        assert!(!err.contains("<memory>"), "{err}");
    }
    // The unbroken checkpoint resumes: the refusals above were the breakages'.
    std::fs::write(&ckpt, &original["checkpoint.json"]).unwrap();
    run_ok(&["train", "--resume", "--out", &out, "--quiet"]);
    assert!(snapshot(&run) == original, "resuming a finished run rewrites its files as they were");
}

/// Waits until `cond` holds, for at most a minute.
fn wait_for(what: &str, cond: impl Fn() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(start.elapsed() < Duration::from_secs(60), "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn one_process_writes_a_run_directory_and_a_killed_ones_lock_does_not_block_resume() {
    let dir = scratch(SUITE, "lock");
    let mut config = with("gcn-ppo", &["scenario", "episode_slots"], json!(2));
    // Far more updates than the test waits for: the run is killed.
    config["episodes"] = json!(1_000_000);
    let file = config_file(&dir, "config.json", &config);
    let run = dir.join("run");
    let out = run.display().to_string();
    let mut first = bin()
        .args(["train", "--config", &file, "--out", &out, "--quiet", "--checkpoint-every", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = first.id();
    let lock = run.join("mmdegat.lock");
    wait_for("the first run's lock and checkpoint", || {
        std::fs::read_to_string(&lock).is_ok_and(|s| s.trim() == pid.to_string())
            && run.join("checkpoint.json").exists()
    });
    let busy = format!("{out} is in use by another mmdegat process (pid {pid})");
    fails_naming(&dir, &["train", "--resume", "--out", &out, "--quiet"], &busy);
    fails_naming(&dir, &["train", "--config", &file, "--out", &out, "--force", "--quiet"], &busy);
    fails_naming(&dir, &["train", "--config", &file, "--out", &out, "--quiet"], "already holds a run");
    assert!(run.join("config.json").exists(), "--force cleared a run another process is writing");
    first.kill().unwrap();
    first.wait().unwrap();
    // The killed process's pid is still in the file, but its lock went with it.
    assert_eq!(std::fs::read_to_string(&lock).unwrap().trim(), pid.to_string());
    run_ok(&["train", "--resume", "--out", &out, "--quiet", "--max-updates", "2"]);
    let state: Value = serde_json::from_slice(&std::fs::read(run.join("checkpoint.json")).unwrap()).unwrap();
    let updates = state["update"].as_u64().unwrap() as usize;
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 1 + updates, "one metrics row per update");
    let rows: Vec<usize> = metrics.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect();
    assert_eq!(rows, (1..=updates).collect::<Vec<_>>(), "rows in update order, none twice");
}

#[test]
fn of_three_runs_started_at_once_on_one_directory_exactly_one_writes_it() {
    let dir = scratch(SUITE, "three");
    let mut config = with("gcn-ppo", &["scenario", "episode_slots"], json!(2));
    config["episodes"] = json!(3);
    let file = config_file(&dir, "config.json", &config);
    let out = dir.join("run").display().to_string();
    let children: Vec<_> = (0..3)
        .map(|_| {
            bin()
                .args(["train", "--config", &file, "--out", &out, "--quiet"])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let outputs: Vec<Output> = children.into_iter().map(|c| c.wait_with_output().unwrap()).collect();
    assert_eq!(outputs.iter().filter(|o| o.status.success()).count(), 1, "exactly one run succeeds");
    for o in outputs.iter().filter(|o| !o.status.success()) {
        let err = String::from_utf8_lossy(&o.stderr);
        let refused = err.contains("is in use by another mmdegat process") || err.contains("already holds a run");
        assert!(refused, "{err}");
        one_line_error(o, "a second writer", "error: ");
    }
    let read = |f: &str| std::fs::read_to_string(dir.join("run").join(f)).unwrap();
    // 3 episodes of 2 slots per actor, one update each; 2 actors finish an episode per update.
    assert_eq!(read("metrics.csv").lines().count(), 1 + 3);
    assert_eq!(read("episodes.csv").lines().count(), 1 + 6);
}

#[test]
fn the_rollout_memory_bound_is_exact_when_every_uav_links_everything() {
    // Ranges wide enough that every UAV is linked to every user and every station: the largest
    // graph, the case observation_bytes bounds.
    let config = ScenarioConfig {
        num_uavs: 3,
        num_users: 20,
        image_cells: 16,
        coverage_radius_m: 5000.0,
        // Stations must lie 2 charging radii apart, so one station, in range of the whole area.
        stations: vec![[500.0, 500.0]],
        charging_radius_m: 2000.0,
        ..ScenarioConfig::default()
    };
    let mut env = Env::new(config.clone()).unwrap();
    let obs = env.reset(1);
    let g = &obs.graph;
    let (k, others) = (3, 20 + config.stations.len());
    assert_eq!(g.num_edges(), (k + others) + 2 * k * others, "not every pair is linked");
    let held = obs.image.data.len() * 4
        + g.node_features.len() * std::mem::size_of::<f32>()
        + g.num_edges() * (std::mem::size_of::<[f32; 3]>() + 2 * std::mem::size_of::<usize>());
    assert_eq!(mmdegat::rl::observation_bytes(&config), held as u64);
    // Fewer links hold less: the default ranges on the same users.
    let mut small =
        Env::new(ScenarioConfig { image_cells: 16, num_uavs: 3, num_users: 20, ..Default::default() }).unwrap();
    assert!(small.reset(1).graph.num_edges() < g.num_edges());
}
