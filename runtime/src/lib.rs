//! The runtime every quadsim process stands on: what sits between the pure libraries (plant,
//! control law, planner, nodes) and the operating system. Not part of the wire contract
//! (`shared-types`), and nothing here knows the paper's equations.
//!
//! * [`clock`]: CLOCK_MONOTONIC and the thread CPU clock, absolute sleeps.
//! * [`crew`]: the caller and a helper thread sharing a tick's per-vehicle work.
//! * [`realtime`]: scheduling, affinity, memory locking, /proc readings.
//! * [`alloc`]: the counting allocator behind "no allocation of ours in the loop".
//! * [`histogram`]: latency histograms (HdrHistogram) and their summaries.
//! * [`ipc`]: iceoryx2 wiring with typed errors, waiting on listeners, peers, backpressure.
//! * [`inbox`]: the contract-version check of every received sample, one wording.
//! * [`liveness`]: one watchdog of a peer's node, used by every process.
//! * [`process`]: start-up (common CLI, real-time settings, readiness) and the report writer.
//! * [`steady`]: the steady-state probe (allocations, loans, page faults of the loop thread).
//! * [`fault_injection`]: drops and poisons of `[faults]` at publish time.
//! * [`foreign`]: the wire contract for C and Python, written from the Rust definitions.

pub mod alloc;
pub mod cli;
pub mod clock;
pub mod crew;
pub mod fault_injection;
pub mod foreign;
pub mod histogram;
pub mod inbox;
pub mod ipc;
pub mod liveness;
pub mod process;
pub mod realtime;
pub mod steady;
