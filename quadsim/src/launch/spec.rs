//! What the supervisor starts: a process's role, its argv (kept as `OsString`s, never joined
//! into one string), where its standard error goes and how it is restarted; and how a run ends.

use std::ffi::OsString;
use std::fmt;
use std::path::PathBuf;

/// A process of a run, by the job it does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    Planner,
    Recorder,
    /// This host's bridge (the plant's host).
    Bridge,
    /// The other host's bridge, started here through the host command.
    RemoteBridge,
    Estimator,
    Controller,
    Plant,
}

impl Role {
    /// The name in readiness lines, log files and `summary.json` (`planner`, `remote-bridge`).
    pub fn name(self) -> &'static str {
        match self {
            Role::Planner => "planner",
            Role::Recorder => "recorder",
            Role::Bridge => "bridge",
            Role::RemoteBridge => "remote-bridge",
            Role::Estimator => "estimator",
            Role::Controller => "controller",
            Role::Plant => "plant",
        }
    }

    /// The readiness line a process of this role writes when it is up.
    pub fn ready_line(self) -> String {
        match self {
            Role::Bridge | Role::RemoteBridge => "bridge ready".to_string(),
            r => format!("{} ready", r.name()),
        }
    }

    /// A bridge's exit status 3 means frames lost on the link.
    pub fn is_bridge(self) -> bool {
        matches!(self, Role::Bridge | Role::RemoteBridge)
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where a process's standard error goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stderr {
    /// Into its log file only.
    Log,
    /// Into its log file and to this terminal (the plant's status line and messages).
    LogAndTerminal,
}

/// One process to start.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessSpec {
    pub role: Role,
    /// How messages name it (`planner-proc`, `controller (python3 se3.py)`).
    pub label: String,
    /// The command line, host command prefix included; `--ready-file FIFO` is appended when
    /// `ready_file` is set.
    pub argv: Vec<OsString>,
    /// Whether the process takes `--ready-file` (every quadsim process here does).
    pub ready_file: bool,
    /// Its log file (`<out>/<role>.log`).
    pub log: PathBuf,
    pub stderr: Stderr,
    /// How many times it is restarted when it dies in flight (0: never).
    pub restarts: u32,
    /// The command line of a restart (the planner's drops `--exclusive`); `argv` when None.
    pub restart_argv: Option<Vec<OsString>>,
}

impl ProcessSpec {
    /// The spec of a restart: the same process with its restart command line.
    pub fn restart(&self) -> ProcessSpec {
        let mut s = self.clone();
        if let Some(argv) = &self.restart_argv {
            s.argv = argv.clone();
        }
        s
    }
}

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    Exited(i32),
    Signaled(i32),
}

impl Ended {
    /// The status as a shell reports it: the exit code, or 128 + the signal.
    pub fn code(self) -> i32 {
        match self {
            Ended::Exited(c) => c,
            Ended::Signaled(s) => 128 + s,
        }
    }

    pub fn success(self) -> bool {
        self == Ended::Exited(0)
    }

    /// Ended by SIGTERM (as the supervisor stops a process): status 143.
    pub fn terminated(self) -> bool {
        self.code() == 128 + libc::SIGTERM
    }
}

impl fmt::Display for Ended {
    /// `exit status 1`, `killed by signal 9 (SIGKILL)`: the words of `summary.json`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Ended::Exited(c) => write!(f, "exit status {c}"),
            Ended::Signaled(s) => write!(f, "killed by signal {s} (SIG{})", signal_name(s)),
        }
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGHUP => "HUP",
        libc::SIGINT => "INT",
        libc::SIGQUIT => "QUIT",
        libc::SIGILL => "ILL",
        libc::SIGABRT => "ABRT",
        libc::SIGBUS => "BUS",
        libc::SIGFPE => "FPE",
        libc::SIGKILL => "KILL",
        libc::SIGSEGV => "SEGV",
        libc::SIGPIPE => "PIPE",
        libc::SIGALRM => "ALRM",
        libc::SIGTERM => "TERM",
        libc::SIGUSR1 => "USR1",
        libc::SIGUSR2 => "USR2",
        _ => "?",
    }
}

/// The exit status of `quadsim run` (and of `launch.sh`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum RunStatus {
    /// The run completed and every log is whole.
    Completed,
    /// A process failed or died (`summary.json` names it and how it ended).
    Failed,
    /// A bad option or scenario.
    BadOption,
    /// The run completed but a log lost samples, or a bridge lost frames on the link.
    LogLoss,
    /// Stopped by a signal (the partial run is kept).
    Stopped,
}

impl RunStatus {
    pub fn code(self) -> i32 {
        match self {
            RunStatus::Completed => 0,
            RunStatus::Failed => 1,
            RunStatus::BadOption => 2,
            RunStatus::LogLoss => 3,
            RunStatus::Stopped => 130,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endings_read_as_a_shell_reports_them() {
        assert_eq!(Ended::Signaled(9).code(), 137);
        assert_eq!(
            Ended::Signaled(9).to_string(),
            "killed by signal 9 (SIGKILL)"
        );
        assert_eq!(Ended::Exited(3).to_string(), "exit status 3");
        assert!(Ended::Signaled(15).terminated());
        assert_eq!(RunStatus::Stopped.code(), 130);
    }
}
