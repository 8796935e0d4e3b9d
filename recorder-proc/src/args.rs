//! The recorder's options, and what follows from them: the fleet log's tick step and the
//! drain period.

use clap::Parser;
use runtime::cli::CommonArgs;
use runtime::ipc;

/// The flight recorder of quadsim (one MCAP file per run).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
pub struct Cli {
    #[command(flatten)]
    pub common: CommonArgs,
    /// File name of the log inside --out.
    #[arg(long, value_name = "NAME", default_value = "flight.mcap")]
    pub mcap: String,
    /// Drain the subscriptions every this many milliseconds, at most: a large fleet's
    /// subscriber buffers hold fewer ticks (runtime::ipc::Buffers::for_fleet), and the recorder
    /// drains them at least 8 times per buffer length (every 2 ms for 1000 vehicles).
    #[arg(long, value_name = "MS", default_value_t = 10)]
    pub poll_ms: u64,
    /// Close and flush the open chunk at least every this many milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 500)]
    pub flush_ms: u64,
    /// Length of one log segment, seconds of simulated time (0: one file). A long run's log is a
    /// series of complete MCAP files, flight.mcap, flight.001.mcap, ..., each with its own
    /// summary and index, so that the recorder's memory stays flat for any run length and a
    /// crash loses at most the open segment's index. `quadsim log` reads them as one. Default:
    /// 600 s, shorter for a fleet of more than 100 vehicles (flightlog::
    /// default_segment_seconds), whose chunks come faster.
    #[arg(long, value_name = "SECONDS")]
    pub segment_seconds: Option<f64>,
    /// A fleet's states, commands and cycle reports are logged every K ticks (the last state
    /// always); the ticks between are received, sequence-checked and counted as `decimated`,
    /// not as lost. 0 (default): every tick in lockstep and for up to 100 vehicles; in real time
    /// a larger fleet keeps one tick in ceil(N / 100), about 100 000 vehicle entries per second
    /// and topic, what this recorder sustains on two CPUs beside the loop (docs/FLEET.md). The
    /// plant's metrics and outcomes.csv always see every tick.
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub fleet_log_every: u64,
    /// Seconds without any new sample, after the first, before the run is taken as over.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
    pub idle_timeout: f64,
    /// Serve the live view on this address (IP:PORT, e.g. 127.0.0.1:8765; port 0: any free
    /// port): the flight log's topics over the Foxglove WebSocket protocol (subprotocol
    /// foxglove.sdk.v1), for Foxglove or any client of that protocol (docs/LIVE.md).
    #[arg(long, value_name = "ADDR")]
    pub live: Option<String>,
    /// The live view sends the per-tick topics (state, /tf, command, tracking error, cycle,
    /// the sensors, the estimate and its status, the fleet topics) and the references every
    /// this many ticks (10: 100 Hz of a 1 kHz run; 1: every sample). The file keeps every
    /// message.
    #[arg(long, value_name = "TICKS", default_value_t = 10)]
    pub live_every: u64,
}

/// Vehicle entries per tick and topic a real-time fleet log keeps by default (100 000 per
/// second at 1 kHz).
const FLEET_LOG_ENTRIES_PER_TICK: u64 = 100;

/// The fleet log's tick step: `asked`, or by default (0) every tick in lockstep and for up to
/// [`FLEET_LOG_ENTRIES_PER_TICK`] vehicles, one tick in ceil(N / 100) for a larger real-time fleet.
pub fn fleet_log_every(asked: u64, vehicles: u32, lockstep: bool) -> u64 {
    match asked {
        0 if lockstep => 1,
        0 => u64::from(vehicles)
            .div_ceil(FLEET_LOG_ENTRIES_PER_TICK)
            .max(1),
        k => k,
    }
}

/// The drain period in real time: `poll_ms`, or less when a subscriber buffer of the state,
/// command or cycle service holds fewer than 8 periods of ticks (a tick is 1 ms), so that a late
/// wake-up or a long drain does not overflow it; never under 1 ms.
pub fn real_time_poll_ms(poll_ms: u64, buffers: &ipc::Buffers) -> u64 {
    let ticks = buffers.state.min(buffers.command).min(buffers.cycle) as u64;
    poll_ms.min(ticks / 8).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_real_time_fleet_log_is_decimated_by_default_and_lockstep_never() {
        assert_eq!(fleet_log_every(0, 1, false), 1);
        assert_eq!(fleet_log_every(0, 100, false), 1);
        assert_eq!(fleet_log_every(0, 101, false), 2);
        assert_eq!(fleet_log_every(0, 1000, false), 10);
        assert_eq!(fleet_log_every(0, 1000, true), 1);
        assert_eq!(fleet_log_every(3, 1000, true), 3);
        assert_eq!(fleet_log_every(1, 1000, false), 1);
    }

    #[test]
    fn the_poll_period_shrinks_with_the_buffers_of_a_large_fleet() {
        // One vehicle: buffers of 256 ticks or more, the period asked for.
        assert_eq!(real_time_poll_ms(10, &ipc::Buffers::for_fleet(1)), 10);
        assert_eq!(real_time_poll_ms(0, &ipc::Buffers::for_fleet(1)), 1);
        // 1000 vehicles: 16-tick buffers, drained every 2 ms.
        let b = ipc::Buffers::for_fleet(1000);
        assert_eq!(b.state.min(b.command).min(b.cycle), 16);
        assert_eq!(real_time_poll_ms(10, &b), 2);
        assert_eq!(real_time_poll_ms(1, &b), 1);
    }
}
