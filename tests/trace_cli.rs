//! The `trace` subcommand end to end: good runs write parseable files, bad input is a one-line
//! error with a non-zero exit code.

mod common;
use common::{bin, fails_with_one_line, run_ok};
use std::path::PathBuf;
use std::process::Command;

/// The path of file `name` in this suite's scratch directory (under cargo's
/// `CARGO_TARGET_TMPDIR`), which the first call of the process empties.
fn scratch(name: &str) -> PathBuf {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| common::scratch("trace-test", "files")).join(name)
}

#[test]
fn greedy_trace_writes_header_and_one_line_per_slot() {
    let (out, svg) = (scratch("g.jsonl"), scratch("g.svg"));
    let status = bin()
        .args(["trace", "--policy", "greedy", "--seed", "5", "--steps", "20", "--out"])
        .arg(&out)
        .arg("--svg")
        .arg(&svg)
        .status()
        .unwrap();
    assert!(status.success());
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 21);
    assert_eq!(lines[0]["users"].as_array().unwrap().len(), 100);
    assert_eq!(lines[0]["stations"].as_array().unwrap().len(), 4);
    for (t, line) in lines[1..].iter().enumerate() {
        assert_eq!(line["slot"].as_u64(), Some(t as u64));
        for key in [
            "uav_positions",
            "speeds_mps",
            "energies_j",
            "charging",
            "grounded",
            "links",
            "throughput_bits",
            "slot_bits",
            "slot_energy_j",
            "reward",
            "reward_parts",
            "kpis",
        ] {
            assert!(line.get(key).is_some(), "slot {t} lacks {key}");
        }
    }
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
}

#[test]
fn patrol_trace_circles_the_stations() {
    let out = scratch("p.jsonl");
    let output = bin()
        .args(["trace", "--policy", "patrol", "--seed", "2", "--steps", "30", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(String::from_utf8_lossy(&output.stdout).starts_with("patrol seed 2: 30 slots"));
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 31);
    assert_eq!(lines[0]["policy"], "patrol");
    // By the last slot every UAV flies its 150 m circle around station k mod M.
    let stations = lines[0]["stations"].as_array().unwrap();
    let last = lines[30]["uav_positions"].as_array().unwrap();
    for (k, q) in last.iter().enumerate() {
        let s = &stations[k % stations.len()];
        let d =
            (q[0].as_f64().unwrap() - s[0].as_f64().unwrap()).hypot(q[1].as_f64().unwrap() - s[1].as_f64().unwrap());
        assert!((d - 150.0).abs() < 3.0, "UAV {k} is {d} m from its station");
    }
}

#[test]
fn bad_input_is_a_one_line_error() {
    let out = scratch("bad.jsonl");
    let out = out.to_str().unwrap();
    let bad_field = scratch("bad_field.json");
    std::fs::write(&bad_field, r#"{"coverage_radius_m": -1}"#).unwrap();
    let malformed = scratch("malformed.json");
    std::fs::write(&malformed, "{not json").unwrap();
    fails_with_one_line(&["trace", "--policy", "nope", "--out", out]);
    fails_with_one_line(&["trace", "--config", "/nonexistent/c.json", "--out", out]);
    fails_with_one_line(&["trace", "--config", bad_field.to_str().unwrap(), "--out", out]);
    fails_with_one_line(&["trace", "--config", malformed.to_str().unwrap(), "--out", out]);
    fails_with_one_line(&["trace", "--out", "/nonexistent/dir/t.jsonl"]);
    fails_with_one_line(&["trace", "--svg", "/nonexistent/dir/t.svg"]);
    fails_with_one_line(&["trace"]);
    // clap's own errors keep their tip and the pointer to --help, on the one line.
    let err = fails_with_one_line(&["trace", "--polcy", "greedy", "--out", out]);
    assert!(err.contains("tip: a similar argument exists: '--policy'") && err.contains("--help"), "{err}");
    let err = fails_with_one_line(&["trian"]);
    assert!(err.contains("'train'") && err.contains("--help"), "{err}");
    let err = fails_with_one_line(&["trace", "--scenario", "k9n1", "--out", out]);
    assert!(err.contains("k4n100-wall"), "the known scenarios are listed: {err}");
    fails_with_one_line(&["trace", "--scenario", "k4n100", "--config", bad_field.to_str().unwrap(), "--out", out]);
}

#[test]
fn a_checkpoint_is_traced_with_its_mean_or_sampled_actions_on_its_own_scenario() {
    // A two-episode smoke training run of 2 UAVs, 10 users, 6-slot episodes.
    let dir = scratch("ckpt");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("scenario.json");
    std::fs::write(&scenario, r#"{"num_uavs": 2, "num_users": 10, "episode_slots": 6, "image_cells": 16}"#).unwrap();
    let run = dir.join("run");
    let status = bin()
        .args(["train", "--model", "gcn-ppo", "--preset", "smoke", "--episodes", "2", "--quiet", "--config"])
        .arg(&scenario)
        .arg("--out")
        .arg(&run)
        .status()
        .unwrap();
    assert!(status.success());
    let ckpt = run.join("checkpoint.json");
    let trace = |extra: &[&str], name: &str| {
        let out = dir.join(name);
        let status =
            bin().args(["trace", "--seed", "3", "--checkpoint"]).arg(&ckpt).args(extra).arg("--out").arg(&out).status();
        assert!(status.unwrap().success(), "{extra:?}");
        let text = std::fs::read_to_string(&out).unwrap();
        text.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()).collect::<Vec<_>>()
    };
    let (mean, again, sampled) = (trace(&[], "m.jsonl"), trace(&[], "m2.jsonl"), trace(&["--sampled"], "s.jsonl"));
    // The checkpoint's own scenario: 2 UAVs, 10 users, 6 slots after the header.
    assert_eq!(mean.len(), 7);
    assert_eq!(mean[0]["users"].as_array().unwrap().len(), 10);
    assert_eq!(mean[1]["uav_positions"].as_array().unwrap().len(), 2);
    assert_eq!(mean, again, "the mean action is deterministic");
    assert_eq!(mean[0]["policy"], "gcn-ppo");
    assert_ne!(mean[1..], sampled[1..], "sampled actions differ from the mean");
    // A scenario with another K is refused in one line.
    let other = dir.join("k3.json");
    std::fs::write(&other, r#"{"num_uavs": 3, "image_cells": 16}"#).unwrap();
    let out = bin()
        .args(["trace", "--checkpoint"])
        .arg(&ckpt)
        .arg("--config")
        .arg(&other)
        .arg("--out")
        .arg(dir.join("x.jsonl"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("2 UAVs") && err.lines().count() == 1, "{err}");
    assert!(!dir.join("x.jsonl").exists());
    // Images of another size are refused, saying how to give ones the network reads.
    let big = dir.join("big.json");
    std::fs::write(&big, r#"{"num_uavs": 2, "num_users": 10}"#).unwrap();
    let err = fails_with_one_line(&[
        "trace",
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--config",
        big.to_str().unwrap(),
        "--out",
        dir.join("x.jsonl").to_str().unwrap(),
    ]);
    assert!(err.contains(r#""image_cells": 16"#), "{err}");
}

/// The JSON the HTML page embeds in its `trace-data` element.
fn embedded_data(page: &str) -> serde_json::Value {
    let open = r#"<script type="application/json" id="trace-data">"#;
    let start = page.find(open).expect("data element") + open.len();
    let end = start + page[start..].find("</script>").expect("end of data element");
    serde_json::from_str(&page[start..end]).expect("embedded JSON parses")
}

/// A 20-slot greedy episode written as JSON lines and as an HTML page; returns both paths.
fn greedy_html(name: &str) -> (PathBuf, PathBuf) {
    let (out, page) = (scratch(&format!("{name}.jsonl")), scratch(&format!("{name}.html")));
    let (o, p) = (out.to_str().unwrap(), page.to_str().unwrap());
    run_ok(&["trace", "--policy", "greedy", "--seed", "3", "--steps", "20", "--force", "--out", o, "--html", p]);
    (out, page)
}

#[test]
fn the_html_page_embeds_the_same_episode_as_the_json_lines_and_needs_no_network() {
    let (out, page) = greedy_html("same");
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let page = std::fs::read_to_string(&page).unwrap();
    for outside in ["http://", "https://", " src=", " href="] {
        assert!(!page.contains(outside), "the page refers to something outside it: {outside}");
    }
    let data = embedded_data(&page);
    let header = &lines[0];
    for key in ["policy", "seed", "users", "stations", "uav_start"] {
        assert_eq!(data[key], header[key], "{key}");
    }
    assert_eq!(data["area_side_m"], header["config"]["area_side_m"]);
    assert_eq!(data["battery_capacity_j"], header["config"]["battery_capacity_j"]);
    let slots = data["slots"].as_array().unwrap();
    assert_eq!(slots.len(), 20);
    for (slot, line) in slots.iter().zip(&lines[1..]) {
        for key in
            ["uav_positions", "speeds_mps", "energies_j", "charging", "grounded", "throughput_bits", "reward", "kpis"]
        {
            assert_eq!(slot[key], line[key], "slot {}: {key}", line["slot"]);
        }
        let pairs: Vec<serde_json::Value> =
            line["links"].as_array().unwrap().iter().map(|l| serde_json::json!([l["uav"], l["user"]])).collect();
        assert_eq!(slot["links"].as_array().unwrap(), &pairs, "slot {}: links", line["slot"]);
    }
}

/// Headless Chromium, when it is on PATH: `None` where it is not.
fn chromium() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|d| d.join("chromium")).find(|p| p.is_file())
}

/// Runs headless Chromium on `url` with `args`; returns its stdout.
fn run_chromium(chromium: &PathBuf, args: &[String], url: &str) -> String {
    let profile = scratch(&format!("chromium-profile-{}", args.len()));
    let out = Command::new(chromium)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(url)
        .output()
        .unwrap();
    assert!(out.status.success(), "chromium: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn the_html_page_plays_in_a_real_browser() {
    let Some(chromium) = chromium() else {
        eprintln!("chromium is not on PATH: the browser check is skipped (the embedded data is checked above)");
        return;
    };
    let (out, page) = greedy_html("browser");
    let last: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&out).unwrap().lines().last().unwrap()).unwrap();
    let composite = last["kpis"]["composite"].as_f64().unwrap();
    let url = format!("file://{}", page.canonicalize().unwrap().display());
    // Every slot drawn once by the page's own script, which then reports the last composite.
    let dom = run_chromium(&chromium, &["--dump-dom".into()], &format!("{url}#selftest"));
    assert!(dom.contains(&format!("selftest ok: 20 slots, composite {composite:.4}")), "{dom}");
    // Opened at a slot, it shows that slot and its KPIs.
    let dom = run_chromium(&chromium, &["--dump-dom".into()], &format!("{url}#slot=9"));
    assert!(dom.contains("slot 10 of 20"), "{dom}");
    // And it renders: a screenshot of the page at that slot.
    let png = scratch("browser.png");
    let _ = std::fs::remove_file(&png);
    run_chromium(
        &chromium,
        &[format!("--screenshot={}", png.display()), "--window-size=1280,1100".into()],
        &format!("{url}#slot=9"),
    );
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 20_000, "screenshot of {} bytes", bytes.len());
}

#[test]
fn a_zone_scenario_is_traced_with_its_zones_counted_and_drawn() {
    let config = scratch("zones.json");
    std::fs::write(
        &config,
        r#"{"no_fly_zones": [{"rect": {"min": [480, 0], "max": [520, 700]}}, {"circle": {"centre": [250, 500], "radius": 60}}]}"#,
    )
    .unwrap();
    let draw = |name: &str, config: Option<&PathBuf>| {
        let (out, svg, page) =
            (scratch(&format!("{name}.jsonl")), scratch(&format!("{name}.svg")), scratch(&format!("{name}.html")));
        let mut args: Vec<String> = ["trace", "--policy", "patrol", "--seed", "1", "--steps", "60", "--force"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        for (flag, path) in [("--out", &out), ("--svg", &svg), ("--html", &page)] {
            args.extend([flag.to_owned(), path.to_str().unwrap().to_owned()]);
        }
        if let Some(c) = config {
            args.extend(["--config".to_owned(), c.to_str().unwrap().to_owned()]);
        }
        run_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
        let read = |p: &PathBuf| std::fs::read_to_string(p).unwrap();
        (read(&out), read(&svg), read(&page))
    };
    let (zoned, zoned_svg, zoned_page) = draw("zoned", Some(&config));
    // The built-in zone scenario by name.
    let wall = scratch("wall.jsonl");
    run_ok(&["trace", "--scenario", "k4n100-wall", "--steps", "2", "--force", "--out", wall.to_str().unwrap()]);
    let header: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&wall).unwrap().lines().next().unwrap()).unwrap();
    assert_eq!(header["config"]["no_fly_zones"].as_array().map(Vec::len), Some(2));
    let (free, free_svg, free_page) = draw("free", None);
    let lines: Vec<serde_json::Value> = zoned.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let zones = &lines[0]["config"]["no_fly_zones"];
    assert_eq!(zones.as_array().map(Vec::len), Some(2));
    // Patrol plans no paths: a UAV that starts on the far side of the wall from its station
    // flies into the wall, and each such move is counted.
    let blocked: u64 = lines[1..].iter().filter_map(|l| l["violations"]["zone"].as_u64()).sum();
    assert!(blocked > 0, "no move was blocked");
    assert!(!free.contains("\"zone\""), "a zone-free trace names no zone count");
    // The rect and the disc are drawn: one more <rect> and one more <polygon> than without zones.
    let count = |svg: &str, tag: &str| svg.matches(tag).count();
    assert_eq!(count(&zoned_svg, "<rect") - count(&free_svg, "<rect"), 1);
    assert_eq!(count(&zoned_svg, "<polygon") - count(&free_svg, "<polygon"), 1);
    assert_eq!(&embedded_data(&zoned_page)["no_fly_zones"], zones);
    assert!(embedded_data(&free_page).get("no_fly_zones").is_none());

    // An evaluation counts each episode's blocked moves, and says nothing of zones without them.
    let eval = |scenario: &str| {
        let out = scratch(&format!("eval-{scenario}"));
        let _ = std::fs::remove_dir_all(&out);
        let o = out.to_str().unwrap();
        run_ok(&["eval", "--policy", "patrol", "--scenario", scenario, "--episodes", "2", "--out", o]);
        std::fs::read_to_string(out.join("eval.json")).unwrap()
    };
    let walled: serde_json::Value = serde_json::from_str(&eval("k4n100-wall")).unwrap();
    let blocked: u64 =
        walled["episodes"].as_array().unwrap().iter().filter_map(|e| e["zone_blocked_moves"].as_u64()).sum();
    assert!(blocked > 0, "{walled}");
    assert!(!eval("k4n100").contains("zone"));
}

/// The slot lines of a JSON-lines trace (the header, which names the policy, left out).
fn slot_lines(path: &PathBuf) -> Vec<String> {
    std::fs::read_to_string(path).unwrap().lines().skip(1).map(str::to_owned).collect()
}

#[test]
fn replayed_actions_give_the_recorded_episode_bit_for_bit() {
    use mmdegat::env::{Env, Policy, RandomPolicy, ScenarioConfig};
    // The random policy's own draws for seed 3, computed here and written out as a recording.
    let env = Env::new(ScenarioConfig::default()).unwrap();
    let obs = env.observation();
    let mut random = RandomPolicy::new(3);
    let rows: Vec<Vec<f64>> = (0..25).map(|_| random.act(&env, &obs)).collect();
    let flat = scratch("actions_flat.json");
    std::fs::write(&flat, serde_json::to_string(&rows).unwrap()).unwrap();
    let pairs: Vec<Vec<[f64; 2]>> = rows.iter().map(|r| r.chunks(2).map(|p| [p[0], p[1]]).collect()).collect();
    let paired = scratch("actions_pairs.json");
    std::fs::write(&paired, serde_json::to_string(&pairs).unwrap()).unwrap();

    let (original, replayed, replayed_pairs) = (scratch("r.jsonl"), scratch("rep.jsonl"), scratch("rep2.jsonl"));
    run_ok(&["trace", "--policy", "random", "--seed", "3", "--steps", "25", "--out", original.to_str().unwrap()]);
    let out =
        run_ok(&["trace", "--actions", flat.to_str().unwrap(), "--seed", "3", "--out", replayed.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("replay seed 3: 25 slots"));
    run_ok(&["trace", "--actions", paired.to_str().unwrap(), "--seed", "3", "--out", replayed_pairs.to_str().unwrap()]);
    assert_eq!(slot_lines(&original), slot_lines(&replayed));
    assert_eq!(slot_lines(&original), slot_lines(&replayed_pairs));

    // Bad recordings are one-line errors naming what is wrong.
    let out = scratch("bad_replay.jsonl");
    let out = out.to_str().unwrap();
    let short_row = scratch("short_row.json");
    std::fs::write(&short_row, "[[0.1, 0.2, 0.3]]").unwrap();
    let err = fails_with_one_line(&["trace", "--actions", short_row.to_str().unwrap(), "--out", out]);
    assert!(err.contains("row 0 has 3 numbers") && err.contains("need 8"), "{err}");
    let too_long = scratch("too_long.json");
    std::fs::write(&too_long, serde_json::to_string(&vec![vec![0.0; 8]; 501]).unwrap()).unwrap();
    let err = fails_with_one_line(&["trace", "--actions", too_long.to_str().unwrap(), "--out", out]);
    assert!(err.contains("501 rows"), "{err}");
    let not_numbers = scratch("not_numbers.json");
    std::fs::write(&not_numbers, r#"[[0, 0, 0, 0, 0, 0, 0, 0], ["a"]]"#).unwrap();
    fails_with_one_line(&["trace", "--actions", not_numbers.to_str().unwrap(), "--out", out]);
    let err = fails_with_one_line(&["trace", "--actions", flat.to_str().unwrap(), "--steps", "26", "--out", out]);
    assert!(err.contains("25 rows"), "{err}");
    fails_with_one_line(&["trace", "--actions", flat.to_str().unwrap(), "--policy", "greedy", "--out", out]);
}
