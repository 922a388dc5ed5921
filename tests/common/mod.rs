//! Helpers shared by the CLI integration tests.

use std::collections::BTreeMap;
use std::path::Path;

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
