//! The real [`Host`]: processes started with `std::process`, the readiness FIFO read by a
//! thread, SIGINT/SIGTERM caught into a flag, the logs in the output folder.

use super::spec::{Ended, ProcessSpec, Stderr};
use super::supervise::{ChildId, Host};
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Catches SIGINT and SIGTERM into a flag that the supervisor polls (the children get the
/// terminal's SIGINT themselves, and the supervisor's SIGTERM).
pub fn catch_signals() {
    // SAFETY: the handler only stores into an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

fn ended(s: ExitStatus) -> Ended {
    match (s.code(), s.signal()) {
        (Some(c), _) => Ended::Exited(c),
        (None, Some(sig)) => Ended::Signaled(sig),
        (None, None) => Ended::Exited(-1),
    }
}

/// The machine as the supervisor sees it.
pub struct OsHost {
    fifo: PathBuf,
    lines: Receiver<String>,
    children: Vec<Child>,
    started: Instant,
    /// What messages start with (`quadsim run`, or `launch.sh` through the script).
    pub name: String,
}

impl OsHost {
    /// Makes the readiness FIFO `<out>/.ready` and starts its reader.
    pub fn new(out: &Path, name: &str) -> std::io::Result<Self> {
        let fifo = out.join(".ready");
        let _ = std::fs::remove_file(&fifo);
        let c = std::ffi::CString::new(fifo.as_os_str().as_encoded_bytes())
            .map_err(|_| std::io::Error::other("a NUL in the output folder's path"))?;
        // SAFETY: a valid NUL-terminated path.
        if unsafe { libc::mkfifo(c.as_ptr(), 0o600) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        // Read and write: writers never block on a missing reader, and the reader never sees
        // the end of the file when a writer closes.
        let pipe = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&fifo)?;
        let (tx, lines) = mpsc::channel();
        std::thread::Builder::new()
            .name("ready-pipe".into())
            .spawn(move || {
                for line in BufReader::new(pipe).lines() {
                    let Ok(line) = line else { break };
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            })?;
        Ok(OsHost {
            fifo,
            lines,
            children: Vec::new(),
            started: Instant::now(),
            name: name.to_string(),
        })
    }
}

impl Drop for OsHost {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.fifo);
    }
}

/// Copies a child's standard error into its log and to ours.
fn tee(mut from: impl Read + Send + 'static, mut log: File) {
    let _ = std::thread::Builder::new()
        .name("tee".into())
        .spawn(move || {
            let mut buf = [0u8; 4096];
            loop {
                match from.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => {
                        let _ = log.write_all(&buf[..n]);
                        let mut e = std::io::stderr().lock();
                        let _ = e.write_all(&buf[..n]);
                        let _ = e.flush();
                    }
                }
            }
        });
}

impl Host for OsHost {
    fn spawn(&mut self, spec: &ProcessSpec) -> std::io::Result<ChildId> {
        let (program, args) = spec
            .argv
            .split_first()
            .ok_or_else(|| std::io::Error::other("an empty command line"))?;
        let mut c = Command::new(program);
        c.args(args);
        if spec.ready_file {
            c.arg("--ready-file").arg(&self.fifo);
        }
        let log = File::create(&spec.log)?;
        match spec.stderr {
            Stderr::Log => {
                c.stderr(Stdio::from(log));
            }
            Stderr::LogAndTerminal => {
                c.stderr(Stdio::piped());
            }
        }
        let mut child = c.spawn()?;
        if spec.stderr == Stderr::LogAndTerminal {
            if let Some(err) = child.stderr.take() {
                tee(err, File::create(&spec.log)?);
            }
        }
        self.children.push(child);
        Ok(self.children.len() - 1)
    }

    fn try_wait(&mut self, child: ChildId) -> Option<Ended> {
        self.children[child].try_wait().ok().flatten().map(ended)
    }

    fn terminate(&mut self, child: ChildId) {
        let c = &mut self.children[child];
        if let Ok(None) = c.try_wait() {
            // SAFETY: kill(2) on our own child's pid, not yet reaped.
            unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
        }
    }

    fn wait(&mut self, child: ChildId) -> Ended {
        self.children[child].wait().map_or(Ended::Exited(-1), ended)
    }

    fn ready_line(&mut self, timeout: Duration) -> Option<String> {
        self.lines.recv_timeout(timeout).ok()
    }

    fn now(&self) -> Duration {
        self.started.elapsed()
    }

    fn interrupted(&self) -> bool {
        INTERRUPTED.load(Ordering::SeqCst)
    }

    fn say(&mut self, line: &str) {
        // An indented line is a command to copy onto the other host: as it is.
        if line.starts_with("  ") {
            eprintln!("{line}");
        } else {
            eprintln!("{}: {line}", self.name);
        }
    }

    fn log_tail(&mut self, spec: &ProcessSpec) {
        let Ok(text) = std::fs::read_to_string(&spec.log) else {
            return;
        };
        if text.is_empty() {
            return;
        }
        eprintln!("---- last lines of {} ----", spec.log.display());
        let lines: Vec<_> = text.lines().collect();
        for l in &lines[lines.len().saturating_sub(15)..] {
            eprintln!("{l}");
        }
    }

    fn archive_log(&mut self, spec: &ProcessSpec, n: u32) {
        let to = spec.log.with_extension(format!("{n}.log"));
        let _ = std::fs::copy(&spec.log, to);
    }
}
