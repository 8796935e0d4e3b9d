//! Runtime helpers shared by the three binaries (feature `runtime`): the clock, real-time
//! settings, latency histograms. Not part of the wire contract.

pub mod alloc;
pub mod cli;
pub mod clock;
pub mod faults;
pub mod histogram;
pub mod ipc;
pub mod realtime;
