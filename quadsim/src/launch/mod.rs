//! `quadsim run`: everything `launch.sh` did in bash, in Rust. [`options`] parses,
//! [`plan`] decides placement and command lines (pure), [`supervise`] starts, watches and
//! restarts the processes through a [`supervise::Host`] (tested on a fake one), [`os`] is the
//! real host; the summary and the figures close the run.

pub mod options;
pub mod os;
pub mod plan;
pub mod spec;
pub mod supervise;

use options::RunArgs;
use spec::{Role, RunStatus};
use std::path::{Path, PathBuf};

const NAME: &str = "quadsim run";

fn say(line: &str) {
    eprintln!("{NAME}: {line}");
}

/// The local time as `YYYYmmdd-HHMMSS` (the default output folder's name).
fn local_stamp() -> String {
    // SAFETY: time, localtime_r and strftime with a valid buffer and format.
    unsafe {
        let t = libc::time(std::ptr::null_mut());
        let mut tm: libc::tm = std::mem::zeroed();
        libc::localtime_r(&t, &mut tm);
        let mut buf = [0u8; 32];
        let n = libc::strftime(
            buf.as_mut_ptr().cast(),
            buf.len(),
            c"%Y%m%d-%H%M%S".as_ptr(),
            &tm,
        );
        String::from_utf8_lossy(&buf[..n]).into_owned()
    }
}

/// Writes `summary.json` from the reports that exist, prints the one-screen summary and draws
/// the figures: 0, 3 when a log lost samples (unless allowed), 1 when the summary failed.
fn summarize(out: &Path, ended: &std::collections::BTreeMap<String, String>, a: &RunArgs) -> i32 {
    let s = match crate::summary::summarize(out, ended, a.allow_log_loss) {
        Ok(s) => s,
        Err(e) => {
            say(&format!("the summary failed: {e}"));
            return 1;
        }
    };
    let path = out.join("summary.json");
    let text = s.json_text().unwrap_or_default();
    if let Err(e) = std::fs::write(&path, text) {
        say(&format!("cannot write {}: {e}", path.display()));
        return 1;
    }
    print!("{}", s.text);
    let mut code = s.exit_code;
    let mcap = out.join("flight.mcap");
    if !a.no_record && mcap.metadata().is_ok_and(|m| m.len() > 0) {
        if let Err(e) = crate::cmd::log::plot(&mcap, &out.join("figures")) {
            say(&format!(
                "the figures failed: {}",
                runtime::cli::error_text(e.as_ref())
            ));
            code = 1;
        }
    }
    code
}

/// `quadsim run`: the exit status (see [`RunArgs`]).
pub fn main(mut a: RunArgs) -> i32 {
    let bad = |e: &dyn std::fmt::Display| {
        say(&format!("error: {e} (try --help)"));
        RunStatus::BadOption.code()
    };
    let mut scenario = match shared_types::config::Scenario::load_or_paper(a.config.as_deref()) {
        Ok(s) => s,
        Err(e) => return bad(&runtime::cli::error_text(&e)),
    };
    if let Some(n) = a.vehicles {
        scenario.fleet.vehicles = n;
    }
    if a.estimator {
        if let Err(e) = scenario.fly_on_estimate() {
            return bad(&e);
        }
    }
    a.runs_estimator = scenario.estimator.enabled;
    a.controller_on_estimate = scenario.estimator.feeds_controller();
    a.launch = scenario.launch.clone();
    let bin_dir = match std::env::current_exe() {
        Ok(p) => p.parent().map(Path::to_path_buf).unwrap_or_default(),
        Err(e) => {
            say(&format!("cannot find this binary's folder: {e}"));
            return 1;
        }
    };
    // SAFETY: plain queries of this process.
    let (root, tty) = unsafe { (libc::geteuid() == 0, libc::isatty(2) == 1) };
    let machine = plan::Machine {
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        root,
        tty,
        bin_dir,
    };
    let mode = if a.lockstep { "lockstep" } else { "realtime" };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("runs/{}-{mode}", local_stamp())));
    let p = match plan::plan(
        &a,
        &machine,
        scenario.fleet.vehicles,
        &out,
        plan::is_command,
    ) {
        Ok(p) => p,
        Err(e) => return bad(&e),
    };
    if a.list_binaries {
        for b in &p.binaries {
            if let Some(name) = b.file_name() {
                println!("needs {}", name.to_string_lossy());
            }
        }
        return RunStatus::Completed.code();
    }
    for b in &p.binaries {
        if !b.is_file() {
            say(&format!(
                "{} is missing: build it (cargo build --release, or ./launch.sh without --no-build)",
                b.display()
            ));
            return RunStatus::Failed.code();
        }
    }
    if let Err(e) = std::fs::create_dir_all(&out) {
        say(&format!("cannot create {}: {e}", out.display()));
        return RunStatus::Failed.code();
    }
    for n in &p.notes {
        say(n);
    }
    say(&p.headline);
    if let Some(addr) = a.live {
        say(&format!(
            "live view on ws://{addr} (open it in Foxglove; docs/LIVE.md)"
        ));
    }
    os::catch_signals();
    let mut host = match os::OsHost::new(&out, NAME) {
        Ok(h) => h,
        Err(e) => {
            say(&format!(
                "cannot make the readiness pipe in {}: {e}",
                out.display()
            ));
            return RunStatus::Failed.code();
        }
    };
    let policy = supervise::Policy {
        ready_timeout: std::time::Duration::from_secs_f64(
            a.ready_timeout.parse::<f64>().unwrap_or(120.0),
        ),
        ..supervise::Policy::default()
    };
    let outcome = supervise::Supervisor::new(&mut host, policy).run(p.steps);
    drop(host);
    if !outcome.flying {
        return RunStatus::Failed.code();
    }
    let mut status = outcome.status;
    match summarize(&out, &outcome.ended, &a) {
        0 => {}
        3 if status == RunStatus::Completed => status = RunStatus::LogLoss,
        3 => {}
        _ if status != RunStatus::Stopped => status = RunStatus::Failed,
        _ => {}
    }
    for (role, n) in &outcome.restarted {
        let label = match (role, &a.controller, &a.launch.controller.command) {
            (Role::Controller, Some(cmd), _) => format!("controller ({cmd})"),
            (Role::Controller, None, Some(words)) => format!("controller ({})", words.join(" ")),
            (r, _, _) => format!("{r}-proc"),
        };
        println!(
            "  {label} was restarted {n} time(s) in flight (logs: {}/{role}.*.log)",
            out.display()
        );
    }
    if status == RunStatus::Stopped {
        say(&format!(
            "stopped by signal; the partial run is in {}",
            out.display()
        ));
    }
    status.code()
}
