//! The flight log's memory across roll-overs, counted exactly: a run of equal segments, each
//! the same messages written and its file finished, holds the same live heap at every
//! roll-over once warm. This is the leak test of the recorder's segmented log; the soak
//! (tests/tests/soak.rs) sees the same series from the real process, where the chunk in
//! progress at a roll-over varies with the load, and bounds it less tightly.
//!
//! One test in its own binary: the counter is the process's, and no other test allocates
//! beside it.

use flightlog::FlightLog;
use serde_json::json;
use shared_types::{ActuatorCommand, CycleReport, Header, ReferenceSample, VehicleState};
use std::io::Cursor;

#[global_allocator]
static ALLOC: runtime::alloc::CountingAlloc = runtime::alloc::CountingAlloc;

/// Ticks per segment: several 256 KiB chunks of the one-vehicle topics.
const TICKS: u64 = 5_000;

fn segment<W: std::io::Write + std::io::Seek>(log: &mut FlightLog<W>, first: u64) {
    for k in first..first + TICKS {
        let t = k * 1_000_000;
        let state = VehicleState {
            header: Header::new(k, t),
            position: [k as f64 * 1e-3, 0.5, 1.0],
            euler: [0.01, -0.02, 0.03],
            ..Default::default()
        };
        let command = ActuatorCommand {
            header: state.header,
            state_seq: k,
            u: [10.8, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        let cycle = CycleReport {
            header: state.header,
            ..Default::default()
        };
        let reference = ReferenceSample {
            header: Header::new(k, t),
            ..Default::default()
        };
        log.write_state(&state).unwrap();
        log.write_command(&command, Some(true)).unwrap();
        log.write_cycle(&cycle).unwrap();
        log.write_reference(&reference).unwrap();
    }
}

#[test]
fn equal_segments_hold_the_same_heap_at_every_roll_over() {
    let run = json!({"mode": "test"});
    let mut log = FlightLog::new(Cursor::new(Vec::with_capacity(4 << 20)), &run).unwrap();
    let mut heaps = Vec::new();
    for i in 0..8u64 {
        segment(&mut log, i * TICKS);
        let next = Cursor::new(Vec::with_capacity(4 << 20));
        let (new, previous) = log.split_segment(next, &run).unwrap();
        previous.finish().unwrap();
        heaps.push(runtime::alloc::live_heap_bytes());
        log = new;
    }
    log.finish().unwrap();
    eprintln!("live heap at the roll-overs: {heaps:?} bytes");
    // The first two roll-overs warm up (the writer's buffers reach their size); from then
    // on a byte kept per tick would add 5 000 bytes per roll-over.
    let warm = &heaps[2..];
    let (lo, hi) = (*warm.iter().min().unwrap(), *warm.iter().max().unwrap());
    assert!(
        hi - lo <= 1024,
        "live heap at the roll-overs {heaps:?} bytes: {} apart",
        hi - lo
    );
}
