//! The experiments CLI end to end on tiny configs: train -> checkpoint -> eval -> report,
//! bit-identical resume, the plan of the paper preset, and bad input (one-line errors, non-zero
//! exit, nothing overwritten).

mod common;
use common::{bin, fails_with_one_line, run_ok, scratch, snapshot};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

use sha2::Digest;

/// This suite's prefix for scratch directories.
const SUITE: &str = "exp-test";

/// A 2-UAV, 10-user scenario with 6-slot episodes and the small network's 16x16 image.
fn scenario_file(dir: &Path) -> String {
    let path = dir.join("scenario.json");
    std::fs::write(&path, r#"{"num_uavs": 2, "num_users": 10, "episode_slots": 6, "image_cells": 16}"#).unwrap();
    path.display().to_string()
}

fn train(scenario: &str, model: &str, seed: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--model",
        model,
        "--config",
        scenario,
        "--tiny",
        "--episodes",
        "3",
        "--actors",
        "2",
        "--seed",
        seed,
        "--quiet",
        "--out",
    ];
    let out = out.display().to_string();
    args.push(&out);
    args.extend_from_slice(extra);
    run_ok(&args)
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// t_{0.975, 1} from a printed Student-t table (independent of the code under test).
const T975_DF1: f64 = 12.706;

#[test]
fn train_checkpoint_eval_report_end_to_end() {
    let dir = scratch(SUITE, "e2e");
    let scenario = scenario_file(&dir);
    let runs = dir.join("runs");
    for model in ["mm-degat", "gcn-ppo"] {
        for seed in ["1", "2"] {
            let run = runs.join(model).join(format!("seed{seed}"));
            train(&scenario, model, seed, &run, &[]);
            for f in ["config.json", "metrics.csv", "episodes.csv", "checkpoint.json", "curve.svg", "manifest.json"] {
                assert!(run.join(f).exists(), "{model} {seed}: no {f}");
            }
            // 3 episodes of 6 slots per actor = 3 updates; 2 actors finish one episode each.
            let metrics = read(&run.join("metrics.csv"));
            assert_eq!(metrics.lines().count(), 1 + 3, "{metrics}");
            assert_eq!(read(&run.join("episodes.csv")).lines().count(), 1 + 6);
            let manifest: serde_json::Value = serde_json::from_str(&read(&run.join("manifest.json"))).unwrap();
            let ckpt = std::fs::read(run.join("checkpoint.json")).unwrap();
            let sha: String = sha2::Sha256::digest(&ckpt).iter().map(|b| format!("{b:02x}")).collect();
            let recorded = manifest["sha256"].as_array().unwrap().iter().find(|e| e[0] == "checkpoint.json").unwrap();
            assert_eq!(recorded[1].as_str(), Some(sha.as_str()), "manifest hash is not the checkpoint's");
            assert_eq!(manifest["train_config"]["seed"].as_u64(), Some(seed.parse().unwrap()));
            assert_eq!(manifest["crate_version"].as_str(), Some(env!("CARGO_PKG_VERSION")));
            let ckpt_path = run.join("checkpoint.json").display().to_string();
            let out = run.display().to_string();
            run_ok(&["eval", "--checkpoint", &ckpt_path, "--episodes", "3", "--out", &out]);
        }
    }
    for seed in ["1", "2"] {
        let out = runs.join("greedy").join(format!("seed{seed}")).display().to_string();
        let stdout = run_ok(&[
            "eval",
            "--policy",
            "greedy",
            "--config",
            &scenario,
            "--seed",
            seed,
            "--episodes",
            "3",
            "--out",
            &out,
        ])
        .stdout;
        assert!(String::from_utf8(stdout).unwrap().contains("Composite"));
    }

    // eval.json's summary is the mean of its episodes, on the layouts it names.
    let e: serde_json::Value = serde_json::from_str(&read(&runs.join("mm-degat/seed1/eval.json"))).unwrap();
    let eps = e["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 3);
    let mean = eps.iter().map(|x| x["kpis"]["composite"].as_f64().unwrap()).sum::<f64>() / 3.0;
    assert!((e["summary"]["composite"]["mean"].as_f64().unwrap() - mean).abs() < 1e-12);
    let greedy: serde_json::Value = serde_json::from_str(&read(&runs.join("greedy/seed1/eval.json"))).unwrap();
    assert_eq!(greedy["episodes"][0]["seed"], e["episodes"][0]["seed"], "methods of one seed share layouts");

    let report_dir = dir.join("report");
    let report_arg = report_dir.display().to_string();
    run_ok(&["report", &runs.display().to_string(), "--out", &report_arg]);
    let md = read(&report_dir.join("REPORT.md"));
    let csv = read(&report_dir.join("per_seed.csv"));
    // Runs outside the report's directory are named as given in its verify commands.
    assert!(md.contains(&format!("**Verifying it.** `mmdegat verify {}` re-runs", runs.display())), "{md}");

    // Recompute the table from the per-seed CSV.
    let mut per: BTreeMap<String, Vec<[f64; 3]>> = BTreeMap::new();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let v = |i: usize| f[i].parse::<f64>().unwrap();
        per.entry(f[1].to_owned()).or_default().push([v(4), v(5), v(6)]);
    }
    assert_eq!(per.len(), 3, "{csv}");
    let names = [("mm-degat", "MM-DEGAT"), ("gcn-ppo", "GCN-PPO"), ("greedy", "Greedy")];
    for (method, shown) in names {
        let xs = &per[method];
        assert_eq!(xs.len(), 2);
        let row = md.lines().find(|l| l.starts_with(&format!("| {shown} | 2 |"))).unwrap_or_else(|| panic!("{md}"));
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        for (j, digits) in [(0, 3), (1, 4), (2, 3)] {
            let (a, b) = (xs[0][j], xs[1][j]);
            let m = (a + b) / 2.0;
            let s = ((a - m).powi(2) + (b - m).powi(2)).sqrt();
            let ci = T975_DF1 * s / 2f64.sqrt();
            assert_eq!(cells[3 + j], format!("{m:.digits$} ± {ci:.digits$}"), "{method} column {j}: {row}");
        }
        // The learned methods' sampled-action composite (last CSV column); none for Greedy.
        let sampled: Vec<f64> = csv
            .lines()
            .filter(|l| l.split(',').nth(1) == Some(method))
            .filter_map(|l| l.split(',').nth(10).and_then(|x| x.parse().ok()))
            .collect();
        if method == "greedy" {
            assert!(sampled.is_empty());
            assert_eq!(cells[6], "—");
        } else {
            assert_eq!(sampled.len(), 2);
            let m = (sampled[0] + sampled[1]) / 2.0;
            let ci = T975_DF1 * ((sampled[0] - m).powi(2) + (sampled[1] - m).powi(2)).sqrt() / 2f64.sqrt();
            assert_eq!(cells[6], format!("{m:.3} ± {ci:.3}"), "{method} sampled: {row}");
        }
        assert_eq!(cells[7..10], ["—", "—", "—"], "no paper numbers for 2 UAVs / 10 users");
    }
    assert!(md.contains("smaller budget than Table II"));
    for f in ["curves_k2n10.svg", "summary.json"] {
        assert!(report_dir.join(f).exists(), "no {f}");
    }
    // Same runs, same report bytes.
    let again = dir.join("report2");
    run_ok(&["report", &runs.display().to_string(), "--out", &again.display().to_string()]);
    for f in ["REPORT.md", "per_seed.csv", "summary.json", "curves_k2n10.svg"] {
        assert_eq!(read(&report_dir.join(f)), read(&again.join(f)), "{f} differs between two reports");
    }
}

#[test]
fn patrol_is_evaluated_and_reported_as_a_reference_not_a_paper_row() {
    let dir = scratch(SUITE, "patrol");
    let scenario = scenario_file(&dir);
    let runs = dir.join("runs");
    for rule in ["greedy", "random", "patrol"] {
        let out = runs.join(rule).join("seed1").display().to_string();
        run_ok(&["eval", "--policy", rule, "--config", &scenario, "--seed", "1", "--episodes", "3", "--out", &out]);
    }
    let e: serde_json::Value = serde_json::from_str(&read(&runs.join("patrol/seed1/eval.json"))).unwrap();
    assert_eq!(e["method"], "patrol");
    assert_eq!(e["episodes"].as_array().unwrap().len(), 3);
    let composite = e["summary"]["composite"]["mean"].as_f64().unwrap();
    assert!(composite > 0.0 && composite <= 1.0, "{composite}");
    let table = String::from_utf8(run_ok(&["eval", "--policy", "patrol", "--config", &scenario]).stdout).unwrap();
    assert!(table.starts_with("patrol on k2n10") && table.contains("Composite"), "{table}");

    // In the paper's own scenario too, patrol gets no paper numbers and sorts after random.
    let k4n100 = runs.join("patrol-k4n100").display().to_string();
    run_ok(&["eval", "--policy", "patrol", "--scenario", "k4n100", "--seeds", "1", "--out", &k4n100]);
    let report_dir = dir.join("report");
    run_ok(&["report", &runs.display().to_string(), "--out", &report_dir.display().to_string()]);
    let md = read(&report_dir.join("REPORT.md"));
    let shown = "| Patrol (hand-written reference, not in the paper) |";
    let rows: Vec<&str> = md.lines().filter(|l| l.starts_with(shown)).collect();
    assert_eq!(rows.len(), 2, "{md}");
    for row in rows {
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        assert_eq!(cells[6..9], ["—", "—", "—"], "patrol has no paper numbers: {row}");
    }
    // k4n100 comes first (table order), so look at the k2n10 table, where both references are.
    let k2n10 = &md[md.find("### k2n10").unwrap_or_else(|| panic!("{md}"))..];
    let position = |needle: &str| k2n10.find(needle).unwrap_or_else(|| panic!("no `{needle}` in {md}"));
    assert!(position("| Greedy |") < position("| Random (reference) |"));
    assert!(position("| Random (reference) |") < position(shown), "patrol sorts after random");
    assert!(md.contains("Reference policies (the paper has no such rows"), "{md}");
    let csv = read(&report_dir.join("per_seed.csv"));
    assert_eq!(csv.lines().filter(|l| l.contains(",patrol,")).count(), 2, "{csv}");
}

const RUN_FILES: [&str; 7] = [
    "config.json",
    "metrics.csv",
    "episodes.csv",
    "checkpoint.json",
    "checkpoint_hashes.csv",
    "curve.svg",
    "manifest.json",
];

#[test]
fn resume_gives_the_files_of_an_uninterrupted_run() {
    let dir = scratch(SUITE, "resume");
    let scenario = scenario_file(&dir);
    let (full, part) = (dir.join("full"), dir.join("part"));
    let every = ["--checkpoint-every", "1"];
    train(&scenario, "mm-degat", "7", &full, &every);
    let stopped = train(&scenario, "mm-degat", "7", &part, &["--checkpoint-every", "1", "--max-updates", "2"]);
    assert!(String::from_utf8_lossy(&stopped.stdout).contains("2/3 updates"));
    assert!(!part.join("manifest.json").exists(), "a stopped run has no manifest");
    // A crash after the checkpoint leaves rows of an update the checkpoint does not hold.
    for f in ["metrics.csv", "episodes.csv", "checkpoint_hashes.csv"] {
        let mut text = read(&part.join(f));
        text.push_str("3,999,garbage\n");
        std::fs::write(part.join(f), text).unwrap();
    }
    run_ok(&["train", "--resume", "--quiet", "--out", &part.display().to_string()]);
    for f in RUN_FILES {
        assert!(read(&full.join(f)) == read(&part.join(f)), "{f} differs after resume");
    }
    // The same config and seed give the same bytes; another seed does not.
    let again = dir.join("again");
    train(&scenario, "mm-degat", "7", &again, &every);
    for f in RUN_FILES {
        assert!(read(&full.join(f)) == read(&again.join(f)), "{f} differs between two runs");
    }
    // The thread count changes no result (only the manifest records it).
    let one = dir.join("one-thread");
    train(&scenario, "mm-degat", "7", &one, &["--checkpoint-every", "1", "--threads", "1"]);
    for f in RUN_FILES.iter().filter(|f| **f != "manifest.json") {
        assert!(read(&full.join(f)) == read(&one.join(f)), "{f} differs between 1 and 2 threads");
    }
    let other = dir.join("other");
    train(&scenario, "mm-degat", "8", &other, &every);
    assert_ne!(read(&full.join("metrics.csv")), read(&other.join("metrics.csv")));
}

#[test]
fn bad_input_is_a_one_line_error_and_overwrites_nothing() {
    let dir = scratch(SUITE, "errors");
    let scenario = scenario_file(&dir);
    let run = dir.join("run");
    train(&scenario, "cnn-ppo", "1", &run, &[]);
    let before = snapshot(&run);
    let out = run.display().to_string();
    let (bad_json, bad_field, missing) = (dir.join("bad.json"), dir.join("field.json"), dir.join("missing.json"));
    std::fs::write(&bad_json, "{ not json").unwrap();
    std::fs::write(&bad_field, r#"{"num_users": -3}"#).unwrap();
    let broken_ckpt = dir.join("broken-checkpoint.json");
    std::fs::write(&broken_ckpt, r#"{"config": 1}"#).unwrap();
    let (bad_json, bad_field, missing, broken_ckpt) = (
        bad_json.display().to_string(),
        bad_field.display().to_string(),
        missing.display().to_string(),
        broken_ckpt.display().to_string(),
    );
    let other = dir.join("other").display().to_string();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["train", "--model", "resnet", "--out", &other], "unknown model `resnet`"),
        (vec!["train", "--preset", "huge", "--out", &other], "unknown preset `huge`"),
        (vec!["reproduce", "--preset", "huge", "--out", &other], "unknown preset `huge`"),
        (vec!["train", "--scenario", "k9n9", "--out", &other], "unknown scenario"),
        (vec!["train", "--mode", "async", "--out", &other], "unknown mode"),
        (vec!["train", "--config", &bad_json, "--out", &other], "malformed"),
        (vec!["train", "--config", &bad_field, "--out", &other], "num_users"),
        (vec!["train", "--config", &missing, "--out", &other], "missing.json"),
        (vec!["eval", "--checkpoint", &broken_ckpt], "malformed checkpoint"),
        (vec!["eval", "--checkpoint", &missing], "missing.json"),
        (vec!["eval", "--policy", "smart"], "unknown policy"),
        // --resume with a config that is not the run's.
        (
            vec!["train", "--resume", "--config", &scenario, "--tiny", "--episodes", "1", "--out", &out],
            "holds a run of another config (model.kind: recorded \"cnn-ppo\", given \"mm-degat\"",
        ),
        (vec!["report", &other], "other"),
        (vec!["eval", "--policy", "greedy", "--seeds", "1,x"], "--seeds"),
        (vec!["train", "--no-such-flag"], "--no-such-flag"),
        // The run directory holds a run: refused without --force, for train and eval alike.
        (vec!["train", "--config", &scenario, "--tiny", "--episodes", "1", "--out", &out], "already holds a run"),
        (
            vec!["eval", "--policy", "greedy", "--config", &scenario, "--out", &out, "--episodes", "1"],
            "already holds a run",
        ),
    ];
    for (args, needle) in &cases {
        let err = fails_with_one_line(args);
        assert!(err.contains(needle), "{args:?}: `{err}` lacks `{needle}`");
    }
    let ckpt = run.join("checkpoint.json").display().to_string();
    run_ok(&["eval", "--checkpoint", &ckpt, "--out", &out, "--episodes", "1"]);
    let first_eval = read(&run.join("eval.json"));
    fails_with_one_line(&["eval", "--checkpoint", &ckpt, "--out", &out, "--episodes", "2"]);
    assert_eq!(read(&run.join("eval.json")), first_eval, "eval.json was overwritten");
    let mut after = snapshot(&run);
    after.remove("eval.json");
    assert!(after == before, "a refused command changed the run directory");
    // --force replaces the run.
    train(&scenario, "gcn-ppo", "1", &run, &["--force"]);
    assert!(read(&run.join("config.json")).contains("gcn-ppo"));
    assert!(!run.join("eval.json").exists(), "--force clears the previous run's files");
}

#[test]
fn the_paper_preset_plans_table_ii_and_estimates_its_time() {
    let dir = scratch(SUITE, "plan");
    let out = run_ok(&["reproduce", "--preset", "paper", "--plan", &dir.display().to_string()]);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(stdout.contains("estimated wall time on 2 cores"), "{stdout}");
    let train = read(&dir.join("train_jobs.txt"));
    let eval = read(&dir.join("eval_jobs.txt"));
    // 4 scenarios x 10 seeds x 4 learned models, plus 10 single-environment MM-DEGAT runs.
    assert_eq!(train.lines().count(), 4 * 10 * 4 + 10);
    // Every learned run is evaluated, and Greedy, random and patrol once per scenario and seed.
    assert_eq!(eval.lines().count(), 4 * 10 * 4 + 4 * 10 * 3);
    assert_eq!(eval.lines().filter(|l| l.contains("--policy patrol")).count(), 4 * 10);
    assert!(train.lines().all(|l| l.starts_with("mmdegat train --config configs/")));
    let first = train.lines().next().unwrap();
    let config_path = first.split_whitespace().nth(3).unwrap();
    let config: serde_json::Value = serde_json::from_str(&read(&dir.join(config_path))).unwrap();
    assert_eq!(config["episodes"], 2500);
    assert_eq!(config["ppo"]["actors"], 15);
    assert_eq!(config["ppo"]["learning_rate"], 1e-4);
    assert_eq!(config["ppo"]["minibatch_size"], 64);
    assert_eq!(config["scenario"]["episode_slots"], 500);
    assert_eq!(config["model"]["d_model"], 256);
    let slurm = read(&dir.join("slurm.sh"));
    assert!(slurm.contains(&format!("--array=1-{}", 4 * 10 * 4 + 10)));
    assert!(slurm.contains("afterok"));
    // A different plan in the same directory is refused.
    let err = fails_with_one_line(&["reproduce", "--preset", "study", "--plan", &dir.display().to_string()]);
    assert!(err.contains("different plan"), "{err}");
}

/// Every file under `dir`, by path relative to it.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn local_reproduce_and_the_planned_jobs_write_the_same_files() {
    let (local, planned) = (scratch(SUITE, "local"), scratch(SUITE, "planned"));
    run_ok(&["reproduce", "--preset", "smoke", "--out", &local.display().to_string()]);
    run_ok(&["reproduce", "--preset", "smoke", "--plan", &planned.display().to_string()]);
    // Run the job lists as a cluster would: one process per line, from the plan directory.
    let jobs = read(&planned.join("train_jobs.txt")) + &read(&planned.join("eval_jobs.txt"));
    for line in jobs.lines() {
        let args: Vec<&str> = line.split_whitespace().skip(1).collect();
        let out = bin().args(&args).current_dir(&planned).output().unwrap();
        assert!(out.status.success(), "{line}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let out = bin().args(["report", "runs", "--out", "."]).current_dir(&planned).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (a, b) = (tree(&local), tree(&planned));
    let names = |t: &BTreeMap<PathBuf, Vec<u8>>| t.keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b));
    assert!(a.contains_key(Path::new("REPORT.md")) && a.contains_key(Path::new("fig3_k3n100.svg")));
    for (path, bytes) in &a {
        if path.file_name().is_some_and(|n| n == "timing.csv") {
            continue;
        }
        assert!(bytes == &b[path], "{} differs between the local and the planned path", path.display());
    }
    // Jobs side by side (`--jobs 3`) write the same files as one after another.
    let side = scratch(SUITE, "side-by-side");
    run_ok(&["reproduce", "--preset", "smoke", "--jobs", "3", "--out", &side.display().to_string()]);
    let c = tree(&side);
    assert_eq!(names(&a), names(&c));
    for (path, bytes) in &a {
        if path.file_name().is_some_and(|n| n == "timing.csv") {
            continue;
        }
        assert!(bytes == &c[path], "{} differs between --jobs 1 and --jobs 3", path.display());
    }
    // Running it again skips every finished job and rewrites the same report.
    let again = run_ok(&["reproduce", "--preset", "smoke", "--out", &local.display().to_string()]);
    assert_eq!(String::from_utf8_lossy(&again.stderr).matches("already done, skipped").count(), jobs.lines().count());
    assert!(tree(&local) == a, "a second reproduce changed files");
}

#[test]
fn a_zone_scenario_reproduces_to_a_report_with_the_zone_graph_run_and_the_zone_section() {
    let out = scratch(SUITE, "zones");
    run_ok(&["reproduce", "--preset", "smoke", "--scenarios", "k4n100-wall", "--out", &out.display().to_string()]);
    let report = read(&out.join("REPORT.md"));
    assert!(report.contains("## No-fly zones: does the image help where the graph cannot see the walls?"), "{report}");
    assert!(report.contains("| mm-degat - degat-ppo/zone-graph |"), "{report}");
    // A variant's method name (`degat-ppo/zone-graph`) becomes a file name without its `/`.
    assert!(out.join("diagnostics_k4n100-wall_degat-ppo-zone-graph_s1.svg").is_file());
    assert!(report.contains("(diagnostics_k4n100-wall_degat-ppo-zone-graph_s1.svg)"), "{report}");
}

#[test]
fn a_scenario_file_takes_the_presets_difference_reward_unless_it_sets_one() {
    // `--max-updates 0` writes the run's config without training.
    let dir = scratch(SUITE, "preset-fields");
    let config_of = |file: &str, name: &str| {
        let path = dir.join(format!("{name}.json"));
        std::fs::write(&path, file).unwrap();
        let out = dir.join(name);
        let (path, out_s) = (path.display().to_string(), out.display().to_string());
        run_ok(&["train", "--preset", "study", "--config", &path, "--max-updates", "0", "--quiet", "--out", &out_s]);
        let text = std::fs::read_to_string(out.join("config.json")).unwrap();
        serde_json::from_str::<serde_json::Value>(&text).unwrap()["scenario"].clone()
    };
    let left_out = config_of(r#"{"num_uavs": 2, "num_users": 10}"#, "left-out");
    assert_eq!(left_out["difference_reward"], "reassociate", "{left_out}");
    assert_eq!(left_out["uav_velocity_features"], true, "{left_out}");
    let set = config_of(r#"{"num_uavs": 2, "num_users": 10, "difference_reward": "keep-links"}"#, "set");
    // The default is left out of the JSON.
    assert!(set.get("difference_reward").is_none(), "{set}");
}

#[test]
fn training_an_image_model_warns_of_a_zone_its_image_cannot_show() {
    // `--max-updates 0` resolves and writes the run's config without training.
    let dir = scratch(SUITE, "unseen-zones");
    let stderr = |scenario: &str, model: &str| {
        let out = dir.join(format!("{scenario}-{model}")).display().to_string();
        let o = run_ok(&[
            "train",
            "--preset",
            "study",
            "--scenario",
            scenario,
            "--model",
            model,
            "--max-updates",
            "0",
            "--quiet",
            "--out",
            &out,
        ]);
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    // The study preset's image is 16 x 16 (62.5 m cells): both halves of the 40 m wall fall
    // between cell centres; the 100 m wall and the blocks do not.
    let thin = stderr("k4n100-wall", "mm-degat");
    for i in 0..2 {
        let line = format!("warning: no_fly_zones[{i}] holds no cell centre of the 16x16 image");
        assert!(thin.contains(&line), "{thin}");
    }
    assert!(stderr("k4n100-wall", "cnn-ppo").contains("warning: no_fly_zones[0]"));
    assert!(!stderr("k4n100-wall", "degat-ppo").contains("warning"), "a graph-only model reads no image");
    assert!(!stderr("k4n100-wide-wall", "mm-degat").contains("warning"));
    assert!(!stderr("k4n100-blocks", "mm-degat").contains("warning"));
}
