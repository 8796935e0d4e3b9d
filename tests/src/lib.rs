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

/// `quadsim SUB`: the front command with its subcommand (`sim`, `log`, `replay`, `run`, ...).
pub fn quadsim(sub: &str) -> Command {
    let mut c = Command::new(bin("quadsim"));
    c.arg(sub);
    c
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

/// The machine-wide lock of the real-time tests: every test that launches a run holds it for the
/// run's whole length, in every test binary (a `flock` on `target/realtime-tests.lock`), so that
/// no two real-time loops share the machine's CPUs and measure each other instead of the code.
/// `QUADSIM_RT_LOCK=PATH` names another lock file, so that test runs of several checkouts (git
/// worktrees) on one machine take the same lock. Released when dropped.
pub struct MachineLock {
    _file: std::fs::File,
}

/// Takes the [`MachineLock`], waiting for the run that holds it.
pub fn machine_lock() -> MachineLock {
    use std::os::fd::AsRawFd;
    let path = match std::env::var_os("QUADSIM_RT_LOCK") {
        Some(path) => std::path::PathBuf::from(path),
        None => {
            let dir = root().join("target");
            std::fs::create_dir_all(&dir).expect("create target/");
            dir.join("realtime-tests.lock")
        }
    };
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    loop {
        // SAFETY: flock on a file descriptor this function owns.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX) };
        if rc == 0 {
            return MachineLock { _file: file };
        }
        let err = std::io::Error::last_os_error();
        assert!(
            err.kind() == std::io::ErrorKind::Interrupted,
            "flock {}: {err}",
            path.display()
        );
    }
}

/// Runs `./launch.sh --no-build` with `args` under the [`MachineLock`]; returns its output.
pub fn launch(args: &[&str]) -> Output {
    let _lock = machine_lock();
    launch_unlocked(args)
}

/// Runs `./launch.sh --no-build` with `args` without the [`MachineLock`] (for a caller that holds it).
pub fn launch_unlocked(args: &[&str]) -> Output {
    Command::new(root().join("launch.sh"))
        .arg("--no-build")
        .args(args)
        .current_dir(root())
        .output()
        .expect("launch.sh runs")
}

/// Runs launch.sh with `args`, writing into `out` under the iceoryx2 prefix `prefix`, under the
/// [`MachineLock`].
pub fn launch_into(out: &Path, prefix: &str, args: &[&str]) -> Output {
    let _lock = machine_lock();
    launch_into_unlocked(out, prefix, args)
}

/// [`launch_into`] without the [`MachineLock`]: for the tests that run two launches at once on
/// purpose (they hold the lock themselves, around both).
pub fn launch_into_unlocked(out: &Path, prefix: &str, args: &[&str]) -> Output {
    let out = out.to_str().expect("test folders have UTF-8 paths");
    let mut all = args.to_vec();
    all.extend(["--out", out, "--prefix", prefix]);
    launch_unlocked(&all)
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
    sim::run_to_csv(&scenario, &mut out).expect("in-process run");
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

/// Asserts that the process `o` exited with `code` and that its stderr names `needle`.
#[track_caller]
pub fn assert_exit_naming(o: &Output, code: i32, needle: &str) {
    assert_eq!(o.status.code(), Some(code), "{}", describe(o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains(needle),
        "stderr does not name {needle:?}: {}",
        describe(o)
    );
}

/// Pid of the running process whose command line matches `pattern` (pgrep -f), waiting up to 15 s.
pub fn wait_pid(pattern: &str) -> u32 {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(15);
    loop {
        let o = Command::new("pgrep")
            .args(["-f", pattern])
            .output()
            .expect("pgrep runs");
        if let Some(pid) = String::from_utf8_lossy(&o.stdout)
            .lines()
            .next()
            .and_then(|l| l.trim().parse().ok())
        {
            return pid;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no process matches {pattern}"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// Sends `sig` (e.g. "-KILL") to `pid`.
pub fn signal(pid: u32, sig: &str) {
    let s = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .expect("kill runs");
    assert!(s.success(), "kill {sig} {pid}");
}

/// One reading of a process's resident memory, KiB, from /proc/PID/status: the total
/// (`VmRSS`) and what it is made of, `RssAnon` (heap and stacks), `RssFile` (binary and
/// libraries) and `RssShmem` (shared-memory segments).
pub fn rss_kib_of(pid: u32) -> Option<[u64; 4]> {
    runtime::realtime::status_kib(Some(pid), ["VmRSS:", "RssAnon:", "RssFile:", "RssShmem:"])
}

/// A small deterministic generator for test choices (splitmix64).
pub struct Rng(pub u64);

impl Rng {
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Rows of a trajectory.csv as numbers.
pub fn csv_rows(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect()
}

/// Position error |p - p_ref| of a trajectory row.
pub fn position_error(row: &[f64]) -> f64 {
    ((row[1] - row[7]).powi(2) + (row[2] - row[8]).powi(2) + (row[3] - row[9]).powi(2)).sqrt()
}

/// Writes a scenario file into `dir` and returns its path.
pub fn scenario_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write scenario");
    p
}

/// Runs `./launch.sh --no-build --out OUT --prefix PREFIX ARGS...` in a thread (for tests that act
/// on the run while it flies); join the handle for its output.
pub fn launch_in_background(
    out: &Path,
    prefix: &str,
    args: &[&str],
) -> std::thread::JoinHandle<Output> {
    let mut all: Vec<String> = args.iter().map(|a| a.to_string()).collect();
    all.extend([
        "--out".to_string(),
        out.display().to_string(),
        "--prefix".to_string(),
        prefix.to_string(),
    ]);
    // The lock is taken here, before the run starts, so that a test that waits for the run's
    // processes does not count the time another test's run holds the machine.
    let lock = machine_lock();
    std::thread::spawn(move || {
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        let o = launch_unlocked(&refs);
        drop(lock);
        o
    })
}

/// Waits up to `within` for `child` to exit (killing it and failing the test after): its exit
/// code and what it wrote on stderr (piped).
pub fn wait_exit(
    child: &mut std::process::Child,
    within: std::time::Duration,
) -> (Option<i32>, String) {
    let deadline = std::time::Instant::now() + within;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            use std::io::Read;
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut err)
                .unwrap();
            return (status.code(), err);
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            panic!("the process did not exit within {within:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}
