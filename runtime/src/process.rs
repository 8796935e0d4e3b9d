//! What every quadsim process does around its loop, written once: the entry point (iceoryx2's
//! log level, the SIGINT/SIGTERM flag, one error line and exit status 1), going live (real-time
//! settings, their warnings, readiness), and the report written at exit (`<name>.json` with the
//! memory figures every report carries, plus the histograms).

use crate::cli::{error_text, write_outputs, CommonArgs};
use crate::histogram::Latency;
use crate::{ipc, realtime};
use serde::Serialize;
use shared_types::report;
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

/// The fields every report carries, for the process `role`, now.
pub fn process_fields(role: &str) -> report::Process {
    let (user, system) = cpu_seconds();
    report::Process {
        process: role.to_string(),
        rss_bytes: realtime::rss_bytes(),
        peak_rss_bytes: realtime::peak_rss_bytes(),
        cpu_user_s: Some(user),
        cpu_system_s: Some(system),
    }
}

/// Writes the report `<role>.json` into `out`: `fields` (one of the types of
/// [`shared_types::report`]) with the [`report::Process`] fields beside them, and one `.hgrm`
/// file per histogram.
pub fn write_report<T: Serialize>(
    out: &Path,
    role: &str,
    fields: T,
    hists: &[&Latency],
) -> anyhow::Result<()> {
    let report = report::Report {
        process: process_fields(role),
        fields,
    };
    // Through a JSON value: its keys are written in order, as every report's always were.
    let value = serde_json::to_value(&report)
        .map_err(|e| anyhow::anyhow!("{role}.json: cannot serialize the report: {e}"))?;
    write_outputs(out, role, &value, hists)
        .map_err(|e| anyhow::anyhow!("writing {role}.json into {}: {e}", out.display()))
}
