//! The cross-process ping-pong of `benches/ipc.rs` and its far end, the `bench-peer` binary.
//!
//! Two modes share one protocol: the bench publishes a *ping* (a sequence number in it), the
//! peer answers with a *pong* that echoes that number.
//!
//! * [`Mode::Controller`]: ping = [`VehicleState`], pong = [`ActuatorCommand`] computed by the
//!   real backstepping law, as `controller-proc` answers the plant.
//! * [`Mode::Raw`]: ping = [`RawPing`], pong = [`RawPong`], plain words of exactly the same sizes
//!   and no computation: the transport's floor.
//!
//! Both modes use the same QoS (the contract's, through [`ipc`]) and the same buffers, so the
//! only differences between them are the sample types and the work done by the peer. Each mode
//! has its own service names; every configuration also runs under its own iceoryx2 prefix.

use iceoryx2::prelude::*;
use runtime::ipc;
use shared_types::{ActuatorCommand, VehicleState, FLAG_END_OF_RUN};
use std::fmt::Debug;

/// Words of a [`RawPing`]: `size_of::<VehicleState>() / 8` (160 bytes).
pub const PING_WORDS: usize = core::mem::size_of::<VehicleState>() / 8;
/// Words of a [`RawPong`]: `size_of::<ActuatorCommand>() / 8` (160 bytes).
pub const PONG_WORDS: usize = core::mem::size_of::<ActuatorCommand>() / 8;

/// Subscriber buffer (service maximum and depth) of the ping service: the state service's.
pub const PING_BUFFER: usize = ipc::STATE_BUFFER;
/// Subscriber buffer (service maximum and depth) of the pong service: the command service's.
pub const PONG_BUFFER: usize = ipc::COMMAND_BUFFER;

/// The raw ping: word 0 = sequence number, word 1 = flags (`FLAG_END_OF_RUN`), the rest zero.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("quadsim_bench::RawPing")]
pub struct RawPing {
    pub words: [u64; PING_WORDS],
}

/// The raw pong: word 0 = sequence number of the ping it answers, the rest zero.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("quadsim_bench::RawPong")]
pub struct RawPong {
    pub words: [u64; PONG_WORDS],
}

// The floor is only a floor if the payloads have the real sizes (and alignment).
const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<RawPing>() == size_of::<VehicleState>());
    assert!(size_of::<RawPong>() == size_of::<ActuatorCommand>());
    assert!(align_of::<RawPing>() == align_of::<VehicleState>());
    assert!(align_of::<RawPong>() == align_of::<ActuatorCommand>());
};

/// What the peer does with a ping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// `VehicleState` in, backstepping `ActuatorCommand` out.
    Controller,
    /// Same-size words in and out, no computation.
    Raw,
}

/// How both ends wait for the other's sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WakeMode {
    /// Publish, then notify an event; the other end blocks in `ppoll` on its listener's fd and
    /// drains the listener only after a wake-up.
    Events,
    /// Publish only; the other end busy-polls its subscriber (`ipc::spin_for_samples`). No
    /// event services are created.
    Polling,
}

impl WakeMode {
    pub fn as_str(self) -> &'static str {
        match self {
            WakeMode::Events => "events",
            WakeMode::Polling => "polling",
        }
    }
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Controller => "controller",
            Mode::Raw => "raw",
        }
    }
}

/// The four services of one mode.
#[derive(Debug, Clone, Copy)]
pub struct Names {
    pub ping: &'static str,
    pub ping_event: &'static str,
    pub pong: &'static str,
    pub pong_event: &'static str,
}

/// Service names of `mode` (distinct per mode, so a peer of the other mode can never answer).
pub fn names(mode: Mode) -> Names {
    match mode {
        Mode::Controller => Names {
            ping: "bench/state",
            ping_event: "bench/state/event",
            pong: "bench/command",
            pong_event: "bench/command/event",
        },
        Mode::Raw => Names {
            ping: "bench/ping",
            ping_event: "bench/ping/event",
            pong: "bench/pong",
            pong_event: "bench/pong/event",
        },
    }
}

/// A sample the bench sends.
pub trait Ping: Copy + Debug + ZeroCopySend + 'static {
    fn seq(&self) -> u64;
    /// Sets the sequence number (and, for the real state, the publish time, as the plant does).
    fn stamp(&mut self, seq: u64);
    fn flags(&self) -> u32;
    fn set_flags(&mut self, flags: u32);
    /// True for the last ping of a run: the peer exits without answering.
    fn is_end_of_run(&self) -> bool {
        self.flags() & FLAG_END_OF_RUN != 0
    }
}

/// A sample the peer answers with.
pub trait Pong: Copy + Debug + ZeroCopySend + 'static {
    /// Sequence number of the ping this pong answers.
    fn answers(&self) -> u64;
}

impl Ping for VehicleState {
    #[inline]
    fn seq(&self) -> u64 {
        self.header.seq
    }
    #[inline]
    fn stamp(&mut self, seq: u64) {
        self.header.seq = seq;
        self.header.publish_time_ns = runtime::clock::monotonic_ns();
    }
    fn flags(&self) -> u32 {
        self.header.flags
    }
    fn set_flags(&mut self, flags: u32) {
        self.header.flags = flags;
    }
}

impl Pong for ActuatorCommand {
    #[inline]
    fn answers(&self) -> u64 {
        self.state_seq
    }
}

impl Ping for RawPing {
    #[inline]
    fn seq(&self) -> u64 {
        self.words[0]
    }
    #[inline]
    fn stamp(&mut self, seq: u64) {
        self.words[0] = seq;
    }
    fn flags(&self) -> u32 {
        self.words[1] as u32
    }
    fn set_flags(&mut self, flags: u32) {
        self.words[1] = u64::from(flags);
    }
}

impl RawPong {
    /// The pong answering ping `seq`.
    #[inline]
    pub fn answering(seq: u64) -> Self {
        let mut p = Self::default();
        p.words[0] = seq;
        p
    }
}

impl Pong for RawPong {
    #[inline]
    fn answers(&self) -> u64 {
        self.words[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_samples_echo_and_flag() {
        let mut p = RawPing::default();
        p.stamp(42);
        assert_eq!(p.seq(), 42);
        assert!(!p.is_end_of_run());
        p.set_flags(FLAG_END_OF_RUN);
        assert!(p.is_end_of_run());
        assert_eq!(RawPong::answering(p.seq()).answers(), 42);
    }

    #[test]
    fn modes_use_distinct_services() {
        let (c, r) = (names(Mode::Controller), names(Mode::Raw));
        for a in [c.ping, c.ping_event, c.pong, c.pong_event] {
            for b in [r.ping, r.ping_event, r.pong, r.pong_event] {
                assert_ne!(a, b);
            }
        }
    }
}
