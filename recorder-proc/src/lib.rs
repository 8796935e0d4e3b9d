//! The flight recorder's library: what the fourth process writes and what the tools read.
//!
//! * [`flightlog`]: the MCAP flight log (writer, schemas, segments) and [`flightlog::read`].
//! * [`live`]: the live view (Foxglove WebSocket server) fed by a tap on the flight log.
//! * [`pairing`]: the recorder's node: commands paired with the plant's cycle reports, lost
//!   commands counted (no IPC, no clock).
//! * [`summary`]: the run summary (`summary.json`, what the logs lost, the one-screen text).
//! * [`figures`]: the paper's figures and the latency plots, from a log or a run.
//! * [`fleet_figures`]: a fleet log's figures: every lane's path, the per-vehicle errors.
//! * [`replay`]: a flight log replayed through the controller, compared bit for bit.

pub mod figures;
pub mod fleet_figures;
pub mod flightlog;
pub mod live;
pub mod pairing;
pub mod replay;
pub mod scale_plot;
pub mod summary;

/// The lib's tests count their allocations (the fleet encoder allocates nothing once warm).
#[cfg(test)]
#[global_allocator]
static ALLOC: runtime::alloc::CountingAlloc = runtime::alloc::CountingAlloc;
