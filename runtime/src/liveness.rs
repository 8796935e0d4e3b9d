//! One watchdog of a peer's node, used by every process: a thread (off the loop's CPU and
//! priority) looks the peer up in iceoryx2's node registry every `period`, or at once when the
//! loop asks ([`Watchdog::look_now`]); once the peer was
//! seen alive, its disappearance (dead or gone) sets a flag that the loop reads with one atomic
//! load. The loop itself never scans the registry (a scan takes hundreds of microseconds and
//! allocates).

use crate::ipc::{self, Config, Peer};
use crate::realtime;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

#[derive(Default)]
struct Flags {
    seen: AtomicBool,
    gone: AtomicBool,
    stop: AtomicBool,
}

/// Watches one peer node (by its node name, e.g. "controller") from its own thread.
pub struct Watchdog {
    flags: Arc<Flags>,
    thread: Option<JoinHandle<()>>,
}

impl Watchdog {
    /// Starts watching `peer`. `loop_core`: the CPU of the caller's loop, which the watchdog
    /// thread keeps off.
    pub fn start(
        cfg: Config,
        peer: &'static str,
        loop_core: Option<usize>,
        period: Duration,
    ) -> std::io::Result<Self> {
        let flags = Arc::new(Flags::default());
        let f = flags.clone();
        let thread = std::thread::Builder::new()
            .name(format!("watch-{peer}"))
            .stack_size(realtime::AUX_THREAD_STACK)
            .spawn(move || {
                realtime::demote_current_thread(loop_core);
                while !f.stop.load(Ordering::Relaxed) {
                    let alive = ipc::peer(&cfg, peer) == Peer::Alive;
                    let seen = f.seen.load(Ordering::Relaxed) || alive;
                    f.seen.store(seen, Ordering::Relaxed);
                    f.gone.store(seen && !alive, Ordering::Relaxed);
                    std::thread::park_timeout(period);
                }
            })?;
        Ok(Self {
            flags,
            thread: Some(thread),
        })
    }

    /// Asks for a look now rather than at the end of the period (the answer comes with a later
    /// [`Watchdog::gone`]). For a loop that stops hearing from the peer: one futex wake, no scan
    /// on the caller's thread.
    pub fn look_now(&self) {
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
    }

    /// The peer was seen alive and is now dead or gone.
    #[inline]
    pub fn gone(&self) -> bool {
        self.flags.gone.load(Ordering::Relaxed)
    }

    /// The peer has been seen alive at least once.
    #[inline]
    pub fn seen(&self) -> bool {
        self.flags.seen.load(Ordering::Relaxed)
    }

    /// Stops the thread and waits for it.
    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.flags.stop.store(true, Ordering::Relaxed);
        self.look_now();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.halt();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::Delivery;
    use std::time::Instant;

    fn wait_for(what: &str, timeout: Duration, cond: impl Fn() -> bool) {
        let start = Instant::now();
        while !cond() {
            assert!(start.elapsed() < timeout, "{what} not within {timeout:?}");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// A real iceoryx2 node under a prefix of its own: seen once it exists, gone once it left.
    #[test]
    fn a_peer_is_seen_then_gone_and_look_now_does_not_wait_for_the_period() {
        let prefix = format!("qs_live_{}_", std::process::id());
        let cfg = ipc::config(&prefix, Delivery::Latest).unwrap();
        let watchdog = Watchdog::start(cfg.clone(), "peer", None, Duration::from_secs(60)).unwrap();
        assert!(!watchdog.seen() && !watchdog.gone(), "never seen: not gone");
        let peer = ipc::node(&cfg, "peer").unwrap();
        watchdog.look_now();
        wait_for("seen", Duration::from_secs(5), || watchdog.seen());
        assert!(!watchdog.gone());
        drop(peer);
        watchdog.look_now();
        wait_for("gone", Duration::from_secs(5), || watchdog.gone());
        watchdog.stop();
    }
}
