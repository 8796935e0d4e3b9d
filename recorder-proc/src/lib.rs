//! The flight recorder's library: the fourth process's node and its live view. The log's
//! format, writer and reader are the `flightlog` crate's.
//!
//! * [`pairing`]: the recorder's node: commands paired with the plant's cycle reports, lost
//!   commands counted (no IPC, no clock).
//! * [`live`]: the live view (Foxglove WebSocket server) fed by a tap on the flight log.

pub mod live;
pub mod pairing;
