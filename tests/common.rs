//! Helpers shared by the integration tests: run the real `twip` binary as a user would.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn twip() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_twip"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c.env_remove("RUST_LOG");
    c
}

/// A scratch directory unique to this test process and name.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("twip-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

pub fn text(o: &Output) -> String {
    format!(
        "status {}\n--- stdout\n{}\n--- stderr\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// Runs `twip launch FILE --summary-json ... ARGS` and returns (output, summary).
pub fn launch(file: &Path, args: &[&str], dir: &Path, tag: &str) -> (Output, serde_json::Value) {
    let json = dir.join(format!("{tag}.json"));
    let out = twip()
        .arg("launch")
        .arg(file)
        .arg("--quiet")
        .arg("--summary-json")
        .arg(&json)
        .args(args)
        .output()
        .unwrap();
    let summary = std::fs::read_to_string(&json)
        .map(|t| serde_json::from_str(&t).unwrap())
        .unwrap_or_else(|e| panic!("no summary ({e}):\n{}", text(&out)));
    (out, summary)
}
