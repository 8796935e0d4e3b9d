//! Soak: N minutes at 1 kHz through the launch script, once plainly and once under
//! `stress-ng --cpu 2`: zero lost samples, zero process failures, the
//! loop processes' anonymous RSS growth <= 1 % and file-backed RSS bounded, the recorder's heap flat
//! across roll-overs (a gross leak; flightlog's segment_heap test is exact) and its RSS bounded.
//!
//! QUADSIM_SOAK_MINUTES sets N (default 2; 0 skips both); a 1 h soak is
//! `QUADSIM_SOAK_MINUTES=60 cargo test --release -p tests --test soak -- --nocapture`.

use std::process::Command;
use std::sync::Mutex;
use std::thread;
use std::time::{Duration, Instant};
use tests::*;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The recorder's RSS without shared memory at N = 1, segmented log: a bound on what it may
/// hold at any time of any run length (its heap is a few MB; the rest is code and the
/// allocator's arenas).
const RECORDER_PRIVATE_RSS_KIB: u64 = 32 * 1024;
/// File-backed RSS of a loop process (its binary's and libraries' pages): about 6 MiB.
const LOOP_FILE_RSS_KIB: u64 = 32 * 1024;

fn minutes() -> f64 {
    std::env::var("QUADSIM_SOAK_MINUTES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2.0)
}

fn soak(name: &str, stress: bool) {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let m = minutes();
    if m <= 0.0 {
        eprintln!("soak skipped (QUADSIM_SOAK_MINUTES = 0)");
        return;
    }
    let seconds = (m * 60.0).round() as u64;
    let out = fresh_dir(name);
    let prefix = unique_prefix(&name[..2]);
    let mut stressor = stress.then(|| {
        Command::new("stress-ng")
            .args([
                "--cpu",
                "2",
                "--timeout",
                &format!("{}s", seconds + 30),
                "--quiet",
            ])
            .spawn()
            .expect("stress-ng runs (tests/run.sh installs it)")
    });
    // The flight log in six segments: the recorder's memory must stay as flat as everyone's
    // (one MCAP file would keep a chunk index per chunk until its end).
    let segment_seconds = (seconds / 6).max(10);
    let segment = segment_seconds.to_string();
    let run = launch_in_background(
        &out,
        &prefix,
        &[
            "--duration",
            &seconds.to_string(),
            "--log-segment",
            &segment,
        ],
    );
    // RSS of each process, sampled from outside every 5 s.
    let names = [
        "plant-proc",
        "controller-proc",
        "planner-proc",
        "quadsim-recorder",
    ];
    let pids: Vec<u32> = names
        .iter()
        .map(|n| wait_pid(&format!("{n}.*--prefix {prefix}")))
        .collect();
    // (seconds since start, [VmRSS, RssAnon, RssFile, RssShmem] in KiB) per process.
    let mut samples: Vec<Vec<(f64, [u64; 4])>> = vec![Vec::new(); names.len()];
    let start = Instant::now();
    while !run.is_finished() {
        for (i, pid) in pids.iter().enumerate() {
            if let Some(r) = rss_kib_of(*pid) {
                samples[i].push((start.elapsed().as_secs_f64(), r));
            }
        }
        thread::sleep(Duration::from_secs(5));
    }
    let o = run.join().unwrap();
    if let Some(s) = stressor.as_mut() {
        let _ = s.kill();
        let _ = s.wait();
    }
    assert!(
        o.status.success(),
        "zero process failures\n{}",
        describe(&o)
    );
    let plant = report(&out, "plant");
    let ctrl = report(&out, "controller");
    let rec = report(&out, "recorder");
    let ticks = num(&plant, "/ticks");
    assert_eq!(ticks, seconds * 1000);
    // Zero lost samples.
    assert_eq!(num(&ctrl, "/state_gaps"), 0, "{ctrl}");
    assert_eq!(num(&ctrl, "/states_received"), ticks + 1);
    assert_eq!(num(&plant, "/records_dropped"), 0);
    assert_eq!(num(&plant, "/rows_written"), ticks);
    assert_eq!(num(&rec, "/messages/gaps"), 0, "{rec}");
    assert_eq!(num(&rec, "/messages/states"), ticks + 1, "{rec}");
    // Each logged command has its tracking error (its state is logged before it).
    assert_eq!(
        num(&rec, "/messages/tracking_errors"),
        num(&rec, "/messages/commands"),
        "{rec}"
    );
    let d = &plant["deadlines"];
    assert_eq!(num(d, "/on_time") + num(&plant, "/misses"), ticks);
    // No leak: the heap bytes the loops' processes hold at the end are those of the end of the
    // warm-up, give or take what late subscribers' connections cost once (4.2 KiB measured in
    // the controller; 1 byte a cycle leaked would be 180 KiB here).
    for (who, r) in [("plant", &plant), ("controller", &ctrl)] {
        let start = r
            .pointer("/heap/live_steady_start_bytes")
            .and_then(|v| v.as_i64())
            .unwrap_or_else(|| panic!("{who} reports its live heap at the warm-up\n{r}"));
        let end = r
            .pointer("/heap/live_bytes")
            .and_then(|v| v.as_i64())
            .unwrap_or_else(|| panic!("{who} reports its live heap\n{r}"));
        assert!(
            end - start <= 16 * 1024,
            "{who}: live heap {start} -> {end} bytes after the warm-up"
        );
    }
    // The recorder's heap at each roll-over (each segment as long, its index freed when it is
    // finished). The exact leak test is flightlog's tests/segment_heap.rs (equal segments,
    // counted to the byte); here the chunk in progress at a roll-over varies with how the drain
    // batches messages under load (2.64-2.75 MB in one CI run, 2026-12-23), so the bound
    // catches a gross leak only: 256 KiB over four roll-overs is about 2 bytes a tick kept.
    let rolls: Vec<i64> = rec
        .pointer("/heap/live_at_rolls_bytes")
        .and_then(|v| v.as_array())
        .unwrap_or_else(|| panic!("the recorder reports its heap at each roll-over\n{rec}"))
        .iter()
        .filter_map(|v| v.as_i64())
        .collect();
    let segments = seconds.div_ceil(segment_seconds);
    assert_eq!(
        rolls.len() as u64,
        segments - 1,
        "{segments} segments: {rolls:?}"
    );
    assert!(
        rolls[rolls.len() - 1] - rolls[1] <= 256 * 1024,
        "recorder: live heap at the roll-overs {rolls:?} bytes"
    );
    eprintln!("quadsim-recorder: live heap at the roll-overs {rolls:?} bytes");
    // Anonymous RSS growth <= 1 % from the end of the first third on, for the loop's processes
    // (they allocate nothing in steady state); absolute bounds for the rest. Shared memory is left out of the ratio: it is iceoryx2's
    // fixed-size mapping, whose pages a process touches the first time the publisher hands it a
    // chunk it had not used before (under load more chunks are in flight, so the recorder's
    // shmem rose 240 -> 360 KiB in a 3 min run on CI); it cannot grow past the mapping, so it
    // is bounded instead of ratioed.
    for (i, s) in samples.iter().enumerate() {
        let t0 = seconds as f64 / 3.0;
        let from = s.iter().find(|(t, _)| *t >= t0).copied();
        let to = s.last().copied();
        if let (Some((_, [a, a_anon, a_file, a_shm])), Some((_, [b, b_anon, b_file, b_shm]))) =
            (from, to)
        {
            let breakdown = format!(
                "anon {a_anon} -> {b_anon} KiB, file {a_file} -> {b_file} KiB, shmem {a_shm} -> {b_shm} KiB"
            );
            let private_from = a_anon + a_file;
            let private_to = b_anon + b_file;
            let growth = private_to as f64 / private_from as f64 - 1.0;
            // The recorder's heap is checked above (flat across roll-overs: the leak test).
            // Its RSS is bounded, not ratioed: what the allocator keeps of a segment's
            // high-water mark is the allocator's business, not a leak (growth is printed below
            // for the long soak's record).
            if names[i] == "quadsim-recorder" {
                assert!(
                    private_to <= RECORDER_PRIVATE_RSS_KIB,
                    "{}: RSS without shmem {private_to} KiB, over the bound {RECORDER_PRIVATE_RSS_KIB} KiB ({breakdown})",
                    names[i]
                );
            } else {
                // A loop process's leak would be anonymous memory (its counted heap is checked
                // above): at most 1 % more. File-backed pages are the binary's and the
                // libraries' code and data, paged in as late code paths first run (plant-proc
                // +128 KiB of them in a CI run, 2026-12-23, anon flat): bounded, not ratioed.
                let anon_growth = b_anon as f64 / a_anon.max(1) as f64 - 1.0;
                assert!(
                    anon_growth <= 0.01,
                    "{}: anonymous RSS {a_anon} -> {b_anon} KiB (+{:.2} %; {breakdown})",
                    names[i],
                    anon_growth * 100.0
                );
                assert!(
                    b_file <= LOOP_FILE_RSS_KIB,
                    "{}: file-backed RSS {b_file} KiB, over the bound {LOOP_FILE_RSS_KIB} KiB ({breakdown})",
                    names[i]
                );
            }
            // Every service's pool together is well under 4 MiB per process at N = 1.
            assert!(
                b_shm <= 4 * 1024,
                "{}: shmem {b_shm} KiB, more than the services map ({breakdown})",
                names[i]
            );
            eprintln!(
                "{}: RSS {:.1} MiB -> {:.1} MiB (without shmem {:+.3} %; {breakdown})",
                names[i],
                a as f64 / 1024.0,
                b as f64 / 1024.0,
                growth * 100.0
            );
        }
    }
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    eprintln!("{name}: {}", String::from_utf8_lossy(&o.stdout));
    let _ = summary;
}

#[test]
fn soak_at_1_khz() {
    soak("soak", false);
}

#[test]
fn soak_at_1_khz_under_stress_ng() {
    soak("soak-stress", true);
}
