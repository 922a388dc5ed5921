//! The kernel switches (`MMDEGAT_NO_AVX512`, `MMDEGAT_PORTABLE`): a short training run as a
//! subprocess with each gives the same checkpoint and CSV bytes as with the CPU's best kernels,
//! and the manifest records the lowered instruction set, so the switches were read. On a CPU
//! without AVX-512 the first switch changes nothing; the second always leaves the AVX2 path
//! where the CPU has it.

use std::path::Path;
use std::process::Command;

const SWITCHES: [&str; 2] = ["MMDEGAT_NO_AVX512", "MMDEGAT_PORTABLE"];

/// A tiny training run into `out` (3 updates), with `switch` set to 1 and the other unset.
fn train(out: &Path, switch: Option<&str>) {
    let scenario = out.with_extension("scenario.json");
    std::fs::write(&scenario, r#"{"num_uavs": 2, "num_users": 10, "episode_slots": 6, "image_cells": 16}"#).unwrap();
    let mut c = Command::new(env!("CARGO_BIN_EXE_mmdegat"));
    for s in SWITCHES {
        c.env_remove(s);
    }
    if let Some(s) = switch {
        c.env(s, "1");
    }
    c.args(["train", "--model", "mm-degat", "--tiny", "--actors", "2", "--seed", "4", "--episodes", "3", "--quiet"])
        .arg("--config")
        .arg(&scenario)
        .arg("--out")
        .arg(out);
    let o = c.output().unwrap();
    assert!(o.status.success(), "{switch:?}: {}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn the_kernel_switches_change_no_bit_of_a_training() {
    // Under cargo's CARGO_TARGET_TMPDIR, emptied first: nothing is left in the system temp dir.
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("mmdegat-kernel-switches");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut isas = Vec::new();
    let mut files: Vec<Vec<Vec<u8>>> = Vec::new();
    for switch in [None, Some(SWITCHES[0]), Some(SWITCHES[1])] {
        let run = dir.join(switch.unwrap_or("default"));
        train(&run, switch);
        let manifest: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("manifest.json")).unwrap()).unwrap();
        isas.push(manifest["isa"].as_str().unwrap().to_owned());
        let names = ["checkpoint.json", "metrics.csv", "episodes.csv", "checkpoint_hashes.csv"];
        files.push(names.iter().map(|f| std::fs::read(run.join(f)).unwrap()).collect());
    }
    // The switches were read: they lower the recorded instruction set.
    assert!(["avx512", "avx2", "portable"].contains(&isas[0].as_str()), "{isas:?}");
    assert_ne!(isas[1], "avx512", "{isas:?}");
    assert_eq!(isas[2], "portable", "{isas:?}");
    for (i, f) in files.iter().enumerate().skip(1) {
        assert!(f == &files[0], "the {} kernels changed the training's files ({isas:?})", isas[i]);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
