//! The forwarding engine: one thread per bridged service between this host's iceoryx2 and
//! Zenoh (`services`), the hello both bridges exchange before anything flows (`hello`), the
//! mirror of the other host's processes' liveness (`liveness`), and the end of the run.
//! [`Link`] is what they share.
//!
//! One thread per bridged service: an exporter (`export`) wakes on the service's event (the
//! one its publisher notifies) and puts every sample on Zenoh; an importer (`import`) takes
//! every Zenoh sample, publishes it into iceoryx2 and notifies the event the receiver sleeps
//! on.

mod export;
mod hello;
mod import;
mod liveness;
mod services;

pub use hello::hello_key;
pub use services::{Outcome, Services, Tally};

use crate::{BridgeError, LinkFaults, Service, Side};
use runtime::clock::monotonic_ns;
use runtime::ipc::{self, Config, IpcError};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

/// Errors of the forwarding engine. Zenoh's errors are kept as their text, which already
/// holds their causes.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("zenoh setting {key} = {value}: {reason}")]
    Setting {
        key: &'static str,
        value: String,
        reason: String,
    },
    /// Zenoh did not open the session.
    #[error("{0}")]
    Open(String),
    #[error("starting {what}")]
    Spawn {
        what: &'static str,
        source: std::io::Error,
    },
    /// A service thread could not set up its ports: iceoryx2's or Zenoh's refusal, as the
    /// text both the thread and the starter report.
    #[error("{0}")]
    Setup(String),
    #[error("{name}: receiving: {reason}")]
    Receive { name: &'static str, reason: String },
    #[error("publishing {name} into iceoryx2: {source}")]
    Publish {
        name: &'static str,
        source: IpcError,
    },
    #[error("{key}: the importer's state was poisoned by a panic")]
    Poisoned { key: String },
    /// This bridge's hello could not be written.
    #[error(transparent)]
    Hello(serde_json::Error),
    #[error("declaring {key}: {reason}")]
    Declare { key: String, reason: String },
    #[error("asking {key}: {reason}")]
    Ask { key: String, reason: String },
    #[error("no peer bridge ({peer}) answered on quadsim/{run}/hello within {timeout_s} s: is it running with --run {run} and reachable ({endpoints})?")]
    NoPeer {
        peer: Side,
        run: String,
        timeout_s: f64,
        endpoints: String,
    },
    /// The peer's hello disagrees with ours.
    #[error("the peer bridge's hello")]
    Refused(#[source] BridgeError),
    #[error("the peer's hello on {key} is not a quadsim-bridge hello")]
    NotHello {
        key: String,
        source: serde_json::Error,
    },
}

/// A Zenoh peer on exactly the endpoints given: no multicast scouting, no gossip
/// ([`crate::zenoh_settings`]).
pub fn open_session(
    listen: &[String],
    connect: &[String],
    low_latency: bool,
) -> Result<zenoh::Session, LinkError> {
    let mut c = zenoh::Config::default();
    for (key, value) in crate::zenoh_settings(listen, connect, low_latency) {
        if let Err(e) = c.insert_json5(key, &value) {
            return Err(LinkError::Setting {
                key,
                value,
                reason: e.to_string(),
            });
        }
    }
    zenoh::open(c)
        .wait()
        .map_err(|e| LinkError::Open(e.to_string()))
}

/// How a bridge links its host to the other one.
#[derive(Debug, Clone)]
pub struct LinkSettings {
    /// This host's iceoryx2 (the run's prefix).
    pub cfg: Config,
    /// The run's name on Zenoh (keys `quadsim/<run>/...`).
    pub run: String,
    pub vehicles: u32,
    pub lockstep: bool,
    /// Zenoh's express flag for the loop's samples ([`crate::qos::express`]).
    pub express: bool,
    pub faults: LinkFaults,
    /// Where to announce the other host's processes (`--announce-ready`).
    pub announce: Option<PathBuf>,
}

/// What the threads of a bridge tell each other.
#[derive(Debug, Default)]
pub(crate) struct Flags {
    stop: AtomicBool,
    /// The plant's last state went through.
    end_state: AtomicBool,
    /// The controller's last request went through.
    end_request: AtomicBool,
    /// A reference came in from the other host (a controller here is ready soon after).
    first_reference: AtomicBool,
}

/// After the end of the run is seen, the linger that lets the last frames through, ns.
const LINGER_NS: u64 = 300_000_000;
/// The longest linger, waiting for the controller's last request, ns.
const LINGER_MAX_NS: u64 = 3_000_000_000;

impl Flags {
    pub(crate) fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    pub(crate) fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// A sample of `service` flagged the end of the run went through (states and requests
    /// count).
    pub(crate) fn saw_end(&self, service: Service) {
        match service {
            Service::State => self.end_state.store(true, Ordering::Relaxed),
            Service::Request => self.end_request.store(true, Ordering::Relaxed),
            _ => {}
        }
    }

    pub(crate) fn saw_reference(&self) {
        self.first_reference.store(true, Ordering::Relaxed);
    }

    pub(crate) fn reference_came(&self) -> bool {
        self.first_reference.load(Ordering::Relaxed)
    }

    /// Is the run over at `now` (ns)? It ends with the plant's last state and, when this
    /// bridge carries requests, the controller's last request; `since` keeps when the last
    /// state was first seen, for the linger.
    pub(crate) fn over(&self, carries_requests: bool, since: &mut Option<u64>, now: u64) -> bool {
        if !self.end_state.load(Ordering::Relaxed) {
            return false;
        }
        let waited = now.saturating_sub(*since.get_or_insert(now));
        let request_done = !carries_requests || self.end_request.load(Ordering::Relaxed);
        (request_done && waited > LINGER_NS) || waited > LINGER_MAX_NS
    }
}

/// How a bridge's run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// A termination was requested (SIGINT, SIGTERM).
    Interrupted,
    /// The run's last samples went through.
    EndOfRun,
}

impl End {
    /// The report's `outcome`.
    pub fn as_str(self) -> &'static str {
        match self {
            End::Interrupted => "interrupted",
            End::EndOfRun => "end of run",
        }
    }
}

/// The link of this host to the other one: the settings, the Zenoh session and the flags
/// every thread of the bridge shares.
#[derive(Clone)]
pub struct Link {
    settings: Arc<LinkSettings>,
    session: zenoh::Session,
    flags: Arc<Flags>,
}

impl Link {
    pub fn new(settings: LinkSettings, session: zenoh::Session) -> Self {
        Self {
            settings: Arc::new(settings),
            session,
            flags: Arc::default(),
        }
    }

    pub fn settings(&self) -> &LinkSettings {
        &self.settings
    }

    /// Waits for the end of the run: the plant's last state (and, when `carries_requests`,
    /// the controller's last request to the planner) and a short linger, or a termination
    /// request.
    pub fn wait_for_end(&self, carries_requests: bool) -> End {
        let mut end_seen_at = None;
        loop {
            std::thread::sleep(Duration::from_millis(5));
            if ipc::termination_requested() {
                return End::Interrupted;
            }
            if self
                .flags
                .over(carries_requests, &mut end_seen_at, monotonic_ns())
            {
                return End::EndOfRun;
            }
        }
    }

    /// Tells every thread of the link to finish.
    pub fn stop(&self) {
        self.flags.stop();
    }

    /// Closes the Zenoh session (errors ignored: the bridge is finishing).
    pub fn close(&self) {
        let _ = self.session.close().wait();
    }
}

/// Starts a thread named `name` (`what` names it in the error).
fn spawn<T: Send + 'static>(
    name: String,
    what: &'static str,
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<std::thread::JoinHandle<T>, LinkError> {
    std::thread::Builder::new()
        .name(name)
        .spawn(f)
        .map_err(|source| LinkError::Spawn { what, source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_run_ends_a_linger_after_the_last_state_and_request() {
        let f = Flags::default();
        let mut since = None;
        assert!(!f.over(true, &mut since, 1_000));
        f.saw_end(Service::Reference);
        f.saw_end(Service::Command);
        assert!(!f.over(false, &mut since, 2_000), "no state's end yet");
        assert_eq!(since, None);
        f.saw_end(Service::State);
        let t0 = 5_000_000_000;
        assert!(!f.over(false, &mut since, t0));
        assert_eq!(since, Some(t0));
        assert!(!f.over(false, &mut since, t0 + LINGER_NS));
        assert!(f.over(false, &mut since, t0 + LINGER_NS + 1));
        // With requests carried, the last request is waited for, up to the longest linger.
        assert!(!f.over(true, &mut since, t0 + LINGER_NS + 1));
        assert!(f.over(true, &mut since, t0 + LINGER_MAX_NS + 1));
        f.saw_end(Service::Request);
        assert!(f.over(true, &mut since, t0 + LINGER_NS + 1));
    }

    #[test]
    fn the_flags_start_down() {
        let f = Flags::default();
        assert!(!f.stopping() && !f.reference_came());
        f.saw_reference();
        f.stop();
        assert!(f.stopping() && f.reference_came());
        assert_eq!(End::EndOfRun.as_str(), "end of run");
        assert_eq!(End::Interrupted.as_str(), "interrupted");
    }

    #[test]
    fn link_errors_read_as_before() {
        let e = LinkError::Spawn {
            what: "a service thread",
            source: std::io::Error::other("no memory"),
        };
        assert_eq!(
            runtime::cli::error_text(&e),
            "starting a service thread: no memory"
        );
        let e = LinkError::Setup("publisher on quadsim/state: refused".into());
        assert_eq!(e.to_string(), "publisher on quadsim/state: refused");
        let bad = serde_json::from_slice::<crate::Hello>(b"{").unwrap_err();
        let text = bad.to_string();
        let e = LinkError::NotHello {
            key: "quadsim/r/hello/plant-host".into(),
            source: bad,
        };
        assert_eq!(
            runtime::cli::error_text(&e),
            format!("the peer's hello on quadsim/r/hello/plant-host is not a quadsim-bridge hello: {text}")
        );
    }
}
