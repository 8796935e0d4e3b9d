//! Helpers for the cross-process tests: where the release binaries are, unique run prefixes,
//! running `launch.sh` and reading a run's reports.
//!
//! The binaries are built by the test command itself (`cargo build --release --bins` before
//! `cargo test --release`); a missing binary fails with that instruction.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// target/release of the workspace (or of CARGO_TARGET_DIR).
pub fn bin_dir() -> PathBuf {
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root().join("target"), PathBuf::from);
    target.join("release")
}

/// Path of a release binary; panics with the command that builds it when it is missing.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "{} is missing: build the binaries first with `cargo build --release --bins` (the README's test command does)",
        p.display()
    );
    p
}

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// A run prefix no other test or run uses.
pub fn unique_prefix(tag: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    format!("t{}{}{}_", std::process::id(), tag, n)
}

/// A fresh empty folder under target/test-runs.
pub fn fresh_dir(name: &str) -> PathBuf {
    let d =
        root()
            .join("target")
            .join("test-runs")
            .join(format!("{}-{}", name, std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create test folder");
    d
}

/// Runs `./launch.sh --no-build` with `args`; returns its output.
pub fn launch(args: &[&str]) -> Output {
    Command::new(root().join("launch.sh"))
        .arg("--no-build")
        .args(args)
        .current_dir(root())
        .output()
        .expect("launch.sh runs")
}

/// Reads `<dir>/<name>.json`.
pub fn report(dir: &Path, name: &str) -> Value {
    let p = dir.join(format!("{name}.json"));
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A JSON number as u64 (panics with the key when absent).
pub fn num(v: &Value, key: &str) -> u64 {
    v.pointer(key)
        .and_then(Value::as_u64)
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

/// Writes the in-process reference trajectory (the library's closed loop) for `duration` s.
pub fn in_process_csv(duration: f64) -> Vec<u8> {
    let mut scenario = shared_types::config::Scenario::paper();
    scenario.run.duration = duration;
    let mut out = Vec::new();
    plant::scenario::run_to_csv(&scenario, &mut out).expect("in-process run");
    out
}

/// Text of an Output for assertion messages.
pub fn describe(o: &Output) -> String {
    format!(
        "status {:?}\n--- stdout\n{}\n--- stderr\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}
