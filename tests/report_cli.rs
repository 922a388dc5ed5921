//! `mmdegat report` and `mmdegat eval --out` end to end on tiny scenarios: scenarios are told
//! apart by their full config (two altitudes are two tables), a result found twice is one seed
//! (with a note) and two different results under one key are refused naming both files, CIs of
//! fewer than 3 seeds are flagged and not compared with the paper, a checkpoint's evaluations
//! are named by scenario (a K mismatch is one clear line), and every training run gets a
//! diagnostics picture with one panel per logged metric.

mod common;
use common::{bin, fails_with_one_line, run_ok, scratch, snapshot};
use std::path::Path;
use std::process::Output;

use serde_json::Value;
use sha2::Digest;

/// This suite's prefix for scratch directories.
const SUITE: &str = "report-test";

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A K-UAV, 10-user scenario with 6-slot episodes, a 16x16 image and `extra` JSON fields.
fn scenario(dir: &Path, name: &str, uavs: usize, extra: &str) -> String {
    let path = dir.join(name);
    let json = format!(r#"{{"num_uavs": {uavs}, "num_users": 10, "episode_slots": 6, "image_cells": 16{extra}}}"#);
    std::fs::write(&path, json).unwrap();
    path.display().to_string()
}

/// Greedy on `config` (a file) or `--scenario NAME`, run seed `seed`, into `out`.
fn greedy(source: (&str, &str), seed: &str, episodes: &str, out: &Path) {
    let out = out.display().to_string();
    run_ok(&["eval", "--policy", "greedy", source.0, source.1, "--seed", seed, "--episodes", episodes, "--out", &out]);
}

/// The hash the report should show for the scenario an evaluation file records: the first 8
/// hex digits of the SHA-256 of its config as compact JSON with sorted keys (serde_json's
/// `Value` sorts object keys), computed here from the file alone.
fn hash_of_recorded_scenario(eval: &Path) -> String {
    let e: Value = serde_json::from_str(&read(eval)).unwrap();
    let canonical = serde_json::to_string(&e["manifest"]["scenario"]).unwrap();
    assert!(canonical.starts_with("{\"air_density_kg_m3\":"), "keys sorted: {canonical}");
    let sha: String = sha2::Sha256::digest(canonical.as_bytes()).iter().map(|b| format!("{b:02x}")).collect();
    sha[..8].to_owned()
}

fn report(runs: &Path, out: &Path) -> Output {
    run_ok(&["report", &runs.display().to_string(), "--out", &out.display().to_string()])
}

#[test]
fn two_altitudes_are_two_tables_and_a_repeated_evaluation_is_one_seed_with_a_note() {
    let dir = scratch(SUITE, "altitudes");
    let (high, low) = (scenario(&dir, "high.json", 2, ""), scenario(&dir, "low.json", 2, r#", "uav_altitude_m": 60"#));
    let runs = dir.join("runs");
    greedy(("--config", &high), "1", "2", &runs.join("high/seed1"));
    greedy(("--config", &low), "1", "2", &runs.join("low/seed1"));
    // The same evaluation again, in another directory: the same results.
    greedy(("--config", &high), "1", "2", &runs.join("high-again/seed1"));
    let (h_high, h_low) = (
        hash_of_recorded_scenario(&runs.join("high/seed1/eval.json")),
        hash_of_recorded_scenario(&runs.join("low/seed1/eval.json")),
    );
    assert_ne!(h_high, h_low);

    let out = dir.join("report");
    let stderr = text(&report(&runs, &out).stderr);
    let first = runs.join("high/seed1/eval.json").display().to_string();
    let again = runs.join("high-again/seed1/eval.json").display().to_string();
    let note = stderr.lines().find(|l| l.starts_with("note: ")).unwrap_or_else(|| panic!("no note: {stderr}"));
    assert!(note.contains(&again) && note.contains(&first) && note.contains("counted once"), "{note}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");

    let md = read(&out.join("REPORT.md"));
    for hash in [&h_high, &h_low] {
        let heading = format!("### k2n10 ({hash}) (2 UAVs, 10 users;");
        let at = md.find(&heading).unwrap_or_else(|| panic!("no `{heading}` in {md}"));
        let table = &md[at..];
        let table = &table[..table[4..].find("\n### ").map_or(table.len(), |i| i + 4)];
        let greedy_rows: Vec<&str> = table.lines().filter(|l| l.starts_with("| Greedy |")).collect();
        assert_eq!(greedy_rows.len(), 1, "{table}");
        assert!(greedy_rows[0].starts_with("| Greedy | 1 |"), "one seed, not two: {}", greedy_rows[0]);
    }
    assert!(md.contains("`uav_altitude_m` 100.0") && md.contains("`uav_altitude_m` 60.0"), "{md}");
    let csv = read(&out.join("per_seed.csv"));
    let hashes: Vec<&str> = csv.lines().skip(1).map(|l| l.rsplit(',').next().unwrap()).collect();
    let mut expected = vec![h_high.as_str(), h_low.as_str()];
    expected.sort();
    let mut got = hashes.clone();
    got.sort();
    assert_eq!(got, expected, "{csv}");
}

#[test]
fn two_different_results_under_one_key_are_refused_naming_both_files() {
    let dir = scratch(SUITE, "conflict");
    let config = scenario(&dir, "s.json", 2, "");
    let runs = dir.join("runs");
    // Same policy, scenario and run seed, but 2 and 3 episodes: different numbers.
    greedy(("--config", &config), "1", "2", &runs.join("a"));
    greedy(("--config", &config), "1", "3", &runs.join("b"));
    let out = dir.join("report");
    let err = fails_with_one_line(&["report", &runs.display().to_string(), "--out", &out.display().to_string()]);
    for file in [runs.join("a/eval.json"), runs.join("b/eval.json")] {
        assert!(err.contains(&file.display().to_string()), "{err}");
    }
    assert!(err.contains("different results") && err.contains("greedy"), "{err}");
    assert!(!out.join("REPORT.md").exists(), "a refused report writes nothing");
}

#[test]
fn fewer_than_three_seeds_are_flagged_and_not_counted_against_the_paper() {
    let dir = scratch(SUITE, "seeds");
    let runs = dir.join("runs");
    for seed in ["1", "2"] {
        greedy(("--scenario", "k4n100"), seed, "1", &runs.join(format!("seed{seed}")));
    }
    let out = dir.join("report");
    report(&runs, &out);
    let md = read(&out.join("REPORT.md"));
    assert!(md.contains("| Greedy | 2 |"), "{md}");
    assert!(md.contains("**Too few seeds for a CI to mean much**"), "{md}");
    assert!(!md.contains("inside our 95% CI"), "no count with 2 seeds: {md}");
    assert!(md.contains("No CI comparison with the paper"), "{md}");

    greedy(("--scenario", "k4n100"), "3", "1", &runs.join("seed3"));
    report(&runs, &out);
    let md = read(&out.join("REPORT.md"));
    assert!(md.contains("| Greedy | 3 |"), "{md}");
    assert!(!md.contains("Too few seeds"), "{md}");
    // Greedy's three KPIs are the paper's only cells here.
    let line = md.lines().find(|l| l.contains("inside our 95% CI in")).unwrap_or_else(|| panic!("{md}"));
    assert!(line.contains(" of 3 cells with at least 3 seeds"), "{line}");
}

/// Trains a tiny `model` run of 3 episodes per actor (2 actors) on `config` into `out`.
fn train(config: &str, model: &str, out: &Path) {
    let out = out.display().to_string();
    let args =
        ["train", "--model", model, "--config", config, "--tiny", "--episodes", "3", "--actors", "2", "--seed", "1"];
    run_ok(&[&args[..], &["--quiet", "--out", &out]].concat());
}

#[test]
fn a_checkpoint_is_evaluated_per_scenario_and_refused_on_another_k() {
    let dir = scratch(SUITE, "checkpoint");
    let (own, low, three) = (
        scenario(&dir, "own.json", 2, ""),
        scenario(&dir, "low.json", 2, r#", "uav_altitude_m": 60"#),
        scenario(&dir, "three.json", 3, ""),
    );
    let runs = dir.join("runs");
    let run = runs.join("mm-degat/seed1");
    train(&own, "mm-degat", &run);
    let (ckpt, out) = (run.join("checkpoint.json").display().to_string(), run.display().to_string());
    run_ok(&["eval", "--checkpoint", &ckpt, "--episodes", "2", "--out", &out]);
    run_ok(&["eval", "--checkpoint", &ckpt, "--config", &low, "--episodes", "2", "--out", &out]);
    assert!(run.join("eval.json").exists(), "the checkpoint's own scenario keeps eval.json");
    let others: Vec<String> = snapshot(&run).into_keys().filter(|n| n.starts_with("eval_")).collect();
    assert_eq!(others.len(), 1, "{others:?}");
    let h_low = hash_of_recorded_scenario(&run.join(&others[0]));
    assert_eq!(others[0], format!("eval_k2n10_{h_low}.json"));

    // Evaluating again is refused, pointing at --force or another --out (eval has no --resume).
    let before = snapshot(&run);
    let err = fails_with_one_line(&["eval", "--checkpoint", &ckpt, "--episodes", "2", "--out", &out]);
    assert!(
        err.contains("already holds eval.json") && err.contains("--force") && err.contains("another --out"),
        "{err}"
    );
    assert!(!err.contains("--resume"), "{err}");
    // A scenario of another K: one line naming both, before anything runs or is written.
    let err = fails_with_one_line(&["eval", "--checkpoint", &ckpt, "--config", &three, "--out", &out]);
    assert!(err.contains("checkpoint was trained for K=2 UAVs, scenario has K=3"), "{err}");
    assert!(err.contains(&ckpt), "{err}");
    // A scenario of other images: refused, saying which image size the network reads.
    let big = dir.join("big.json");
    std::fs::write(&big, r#"{"num_uavs": 2, "num_users": 10, "episode_slots": 6, "image_cells": 32}"#).unwrap();
    let err = fails_with_one_line(&["eval", "--checkpoint", &ckpt, "--config", big.to_str().unwrap(), "--out", &out]);
    assert!(err.contains("16x16 images") && err.contains(r#""image_cells": 16"#), "{err}");
    assert!(snapshot(&run) == before, "a refused eval changed the run directory");

    // The report finds both evaluations, as two scenarios; verify re-runs both.
    let report_dir = dir.join("report");
    report(&runs, &report_dir);
    let md = read(&report_dir.join("REPORT.md"));
    let h_own = hash_of_recorded_scenario(&run.join("eval.json"));
    for hash in [&h_own, &h_low] {
        let heading = format!("### k2n10 ({hash})");
        let table = &md[md.find(&heading).unwrap_or_else(|| panic!("no `{heading}` in {md}"))..];
        assert!(table.lines().any(|l| l.starts_with("| MM-DEGAT | 1 |")), "{table}");
    }
    let verified = text(&run_ok(&["verify", &out, "--threads", "1"]).stdout);
    assert_eq!(verified.trim_end(), format!("ok {out}"), "{verified}");
    let changed = run.join(&others[0]);
    let original = read(&changed);
    std::fs::write(&changed, original.replacen("\"seed\": 1,", "\"seed\": 2,", 1)).unwrap();
    let stdout = text(&bin().args(["verify", &out, "--threads", "1"]).output().unwrap().stdout);
    assert!(stdout.starts_with(&format!("DIFFERS {out}: {}", others[0])), "{stdout}");
}

/// Checks that `svg` is one well-formed `<svg>` element: every tag closed, in order.
fn assert_well_formed_svg(svg: &str) {
    let mut open: Vec<&str> = Vec::new();
    let mut rest = svg;
    while let Some(start) = rest.find('<') {
        let end = rest[start..].find('>').map(|e| start + e).expect("an unclosed tag");
        let tag = &rest[start + 1..end];
        let name = tag.trim_start_matches('/').split(|c: char| c.is_whitespace() || c == '/').next().unwrap();
        if let Some(closing) = tag.strip_prefix('/') {
            assert_eq!(open.pop(), Some(closing.trim()), "misnested </{closing}>");
        } else if !tag.ends_with('/') && !tag.starts_with('?') && !tag.starts_with('!') {
            if open.is_empty() {
                assert_eq!(name, "svg", "the root is not <svg>");
            }
            open.push(name);
        }
        rest = &rest[end + 1..];
    }
    assert!(open.is_empty(), "unclosed: {open:?}");
}

/// The contents of every `<text>` element of `svg` whose attributes contain `attr`.
fn texts<'a>(svg: &'a str, attr: &str) -> Vec<&'a str> {
    svg.split("<text")
        .skip(1)
        .filter(|t| t[..t.find('>').unwrap()].contains(attr))
        .map(|t| {
            let body = &t[t.find('>').unwrap() + 1..];
            body[..body.find("</text>").unwrap()].trim()
        })
        .collect()
}

#[test]
fn each_training_run_gets_a_diagnostics_picture_with_one_panel_per_logged_metric() {
    let dir = scratch(SUITE, "diagnostics");
    let config = scenario(&dir, "s.json", 2, "");
    let runs = dir.join("runs");
    for model in ["mm-degat", "cnn-ppo"] {
        let run = runs.join(model);
        train(&config, model, &run);
        let ckpt = run.join("checkpoint.json").display().to_string();
        run_ok(&["eval", "--checkpoint", &ckpt, "--episodes", "1", "--out", &run.display().to_string()]);
    }
    let out = dir.join("report");
    report(&runs, &out);
    let md = read(&out.join("REPORT.md"));
    let metrics = ["policy loss", "value loss", "approx KL", "entropy", "explained variance"];
    for (model, shown, gate) in [("mm-degat", "MM-DEGAT", true), ("cnn-ppo", "CNN-PPO", false)] {
        let file = format!("diagnostics_k2n10_{model}_s1.svg");
        assert!(md.contains(&format!("[seed 1]({file})")), "REPORT.md does not link {file}: {md}");
        let svg = read(&out.join(&file));
        assert_well_formed_svg(&svg);
        let all = texts(&svg, "");
        for metric in metrics.iter().chain(gate.then_some(&"fusion gate")) {
            assert_eq!(all.iter().filter(|t| *t == metric).count(), 1, "{file}: one `{metric}` panel: {all:?}");
        }
        // Every panel has an x axis labelled `update`: as many as there are metrics.
        let panels = all.iter().filter(|t| **t == "update").count();
        assert_eq!(panels, metrics.len() + usize::from(gate), "{file}: {all:?}");
        assert_eq!(all.contains(&"graph weight"), gate, "{file}");
        if !gate {
            assert!(md.contains(&format!("fusion gate ({shown}, 1 of its runs)")), "{md}");
        }
        // The x ticks (centred below each axis) count updates: whole numbers, printed as such.
        let ticks: Vec<&str> =
            texts(&svg, "text-anchor=\"middle\"").into_iter().filter(|t| t.parse::<f64>().is_ok()).collect();
        assert!(!ticks.is_empty() && ticks.iter().all(|t| t.parse::<u64>().is_ok()), "{file}: {ticks:?}");
        // The run's own curve names its scenario and seed.
        let hash = hash_of_recorded_scenario(&runs.join(model).join("eval.json"));
        let curve = read(&runs.join(model).join("curve.svg"));
        let title = format!("{model} training on k2n10 ({hash}), seed 1");
        assert!(texts(&curve, "").contains(&title.as_str()), "{model}: no title `{title}`");
    }
    // One seed per method: the legend says so in the singular.
    let curves = read(&out.join("curves_k2n10.svg"));
    assert!(curves.contains("MM-DEGAT (1 seed)") && !curves.contains("1 seeds"), "{curves}");
}

#[test]
fn test_and_validation_evaluations_lie_side_by_side_and_never_share_a_table() {
    let dir = scratch(SUITE, "splits");
    let config = scenario(&dir, "s.json", 2, "");
    let runs = dir.join("runs");
    let out = runs.join("greedy").display().to_string();
    let args = |split: &'static str| -> Vec<String> {
        ["eval", "--policy", "greedy", "--config", config.as_str(), "--seed", "2", "--episodes", "2", "--split", split]
            .into_iter()
            .map(str::to_owned)
            .chain(["--out".to_owned(), out.clone()])
            .collect()
    };
    let eval = |split: &'static str| run_ok(&args(split));
    eval("validation");
    eval("test");
    // Each split writes its own file, records its split and meets its own layouts.
    let validation: Value = serde_json::from_str(&read(&runs.join("greedy/eval.json"))).unwrap();
    let test: Value = serde_json::from_str(&read(&runs.join("greedy/eval_test.json"))).unwrap();
    assert_eq!((validation["split"].as_str(), test["split"].as_str()), (Some("validation"), Some("test")));
    let seeds = |v: &Value| {
        v["manifest"]["episode_seeds"].as_array().unwrap().iter().map(|s| s.as_u64().unwrap()).collect::<Vec<_>>()
    };
    assert_eq!(seeds(&validation), [1_002_000, 1_002_001]);
    assert_eq!(seeds(&test), [3_100_002_000, 3_100_002_001]);
    // A second evaluation of the same split is refused, as before.
    let again = args("test");
    let err = fails_with_one_line(&again.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(err.contains("already holds eval_test.json"), "{err}");

    // The two splits never share a table: the report asks which, and says which it shows.
    let runs_arg = runs.display().to_string();
    let report_dir = dir.join("report").display().to_string();
    let err = fails_with_one_line(&["report", &runs_arg, "--out", &report_dir]);
    assert!(err.contains("validation and test splits") && err.contains("--split"), "{err}");
    run_ok(&["report", &runs_arg, "--out", &report_dir, "--split", "test"]);
    let md = read(&dir.join("report/REPORT.md"));
    assert!(md.contains("**Split: test.**") && md.contains("never used to choose a setting"), "{md}");
    assert!(md.contains("| Greedy | 1 |"), "one seed, the test one only: {md}");
    assert!(!md.contains("fixed before any run"), "{md}");
    // verify re-runs each evaluation on its own split's layouts, the test one included.
    run_ok(&["verify", &out]);
    let file = runs.join("greedy/eval_test.json");
    let honest = read(&file);
    let at = honest.find("\"reward\": ").unwrap() + "\"reward\": ".len();
    let forged = format!("{}9{}", &honest[..at], &honest[at..]);
    std::fs::write(&file, forged).unwrap();
    let out_run = bin().args(["verify", &out]).output().unwrap();
    assert!(!out_run.status.success() && text(&out_run.stdout).contains("eval_test.json"), "{}", text(&out_run.stdout));
    std::fs::write(&file, honest).unwrap();

    // Hand-given seeds are validation layouts, and the test range is refused under that name.
    let err =
        fails_with_one_line(&["eval", "--policy", "greedy", "--config", &config, "--seeds", "9000001,3100002000"]);
    assert!(err.contains("3100002000") && err.contains("--split test"), "{err}");
    let err = fails_with_one_line(&["eval", "--policy", "greedy", "--config", &config, "--split", "holdout"]);
    assert!(err.contains("split") && err.contains("holdout"), "{err}");
}
