//! Helpers shared by the CLI integration tests (each test crate uses its own subset of them).
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `mmdegat` binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mmdegat"))
}

/// A fresh, empty scratch directory for test `name` of suite `suite`, under cargo's
/// `CARGO_TARGET_TMPDIR` (inside `target/`, which `cargo clean` empties), so a test run leaves
/// nothing in the system temp directory. The path is the same in every run and is emptied
/// first, so runs do not pile up (two `cargo test` runs of one suite at once would share it).
pub fn scratch(suite: &str, name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("mmdegat-{suite}-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `mmdegat args` and returns its output, failing the test (with both streams) on a
/// non-zero exit.
pub fn run_ok<S: AsRef<OsStr> + std::fmt::Debug>(args: &[S]) -> Output {
    let out = bin().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?} failed: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `mmdegat args`, expects a non-zero exit with one `error: ` line (no panic) on stderr,
/// and returns that line.
pub fn fails_with_one_line(args: &[&str]) -> String {
    let out = bin().args(args).output().unwrap();
    assert!(!out.status.success(), "{args:?} succeeded");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    assert!(err.starts_with("error: ") && !err.contains("panicked"), "{args:?}: {err}");
    err
}

/// Every file of `dir` (not recursive), by name, with its bytes: two snapshots are equal exactly
/// when no file was added, removed or changed.
pub fn snapshot(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap())
        })
        .collect()
}
