//! What every quadsim process does around its loop, written once: the entry point (iceoryx2's
//! log level, the SIGINT/SIGTERM flag, one error line and exit status 1), going live (real-time
//! settings, their warnings, readiness), and the report written at exit (`<name>.json` with the
//! memory figures every report carries, plus the histograms).

use crate::cli::{error_text, write_outputs, CommonArgs};
use crate::histogram::Latency;
use crate::{ipc, realtime};
use std::path::Path;

/// Runs `run` as the process `name`: on an error prints `name: error: ...` (each cause once)
/// and exits with status 1.
pub fn main(name: &str, run: impl FnOnce() -> anyhow::Result<()>) {
    ipc::quiet_logs();
    ipc::install_termination_handler();
    if let Err(e) = run() {
        eprintln!("{name}: error: {}", error_text(e.as_ref()));
        std::process::exit(1);
    }
}

/// Applies the real-time settings of `common` to the calling (loop) thread, prints each refusal
/// as a warning, then tells the launch script this process is ready. Returns the warnings (for
/// the report).
pub fn go_live(name: &str, common: &CommonArgs) -> anyhow::Result<Vec<String>> {
    let warnings = realtime::apply(&common.rt_settings());
    for w in &warnings {
        eprintln!("{name}: warning: {w}");
    }
    let role = name
        .trim_end_matches("-proc")
        .trim_start_matches("quadsim-");
    ipc::signal_ready(common.ready_file.as_deref(), &format!("{role} ready"))
        .map_err(|e| anyhow::anyhow!("readiness file: {e}"))?;
    Ok(warnings)
}

/// Writes the report `<role>.json` into `out`: `fields` (a JSON object) with `process`,
/// `rss_bytes` and `peak_rss_bytes` added, and one `.hgrm` file per histogram.
/// CPU time this process used so far, user and system, s (getrusage).
pub fn cpu_seconds() -> (f64, f64) {
    // SAFETY: getrusage writes one rusage struct we own.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return (0.0, 0.0);
    }
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    (s(u.ru_utime), s(u.ru_stime))
}

pub fn write_report(
    out: &Path,
    role: &str,
    mut fields: serde_json::Value,
    hists: &[&Latency],
) -> anyhow::Result<()> {
    if let Some(map) = fields.as_object_mut() {
        map.insert("process".into(), role.into());
        map.insert("rss_bytes".into(), realtime::rss_bytes().into());
        map.insert("peak_rss_bytes".into(), realtime::peak_rss_bytes().into());
        let (user, system) = cpu_seconds();
        map.insert("cpu_user_s".into(), user.into());
        map.insert("cpu_system_s".into(), system.into());
    }
    write_outputs(out, role, &fields, hists)
        .map_err(|e| anyhow::anyhow!("writing {role}.json into {}: {e}", out.display()))
}
