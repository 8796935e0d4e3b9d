//! The flight log: read back with the Rust mcap reader and checked by an independent reader
//! (PyPI `mcap` + `jsonschema`, installed by tests/run.sh), including a recorder killed with
//! SIGKILL and gaps forced by a paused recorder.

use std::process::Command;
use std::thread;
use std::time::Duration;
use tests::*;

fn python_validate(file: &std::path::Path, extra: &[&str]) -> std::process::Output {
    Command::new("python3")
        .arg(root().join("tests/validate_mcap.py"))
        .arg(file)
        .args(extra)
        .output()
        .expect("python3 runs")
}

fn export(mcap: &std::path::Path) -> Vec<u8> {
    let o = Command::new(bin("quadsim-log"))
        .args(["export", "--mcap", mcap.to_str().unwrap(), "--csv", "-"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", describe(&o));
    o.stdout
}

fn count(flight: &std::path::Path, topic: &str) -> u64 {
    let o = Command::new(bin("quadsim-log"))
        .args(["check", "--mcap", flight.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", describe(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    text.lines()
        .find_map(|l| {
            l.strip_prefix(topic)
                .map(|n| n.trim().parse::<u64>().unwrap())
        })
        .unwrap_or(0)
}

#[test]
fn in_process_log_holds_every_sample_and_decodes_to_the_simulated_values() {
    let out = fresh_dir("mcap-inproc");
    let o = Command::new(bin("quadsim-sim"))
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", describe(&o));
    let mcap = out.join("flight.mcap");
    for topic in [
        "/quadsim/state",
        "/quadsim/command",
        "/quadsim/reference",
        "/quadsim/cycle",
        "/tf",
    ] {
        assert_eq!(count(&mcap, topic), 40_000, "{topic}");
    }
    // Decoded values equal the simulated ones, bit for bit.
    assert!(export(&mcap) == std::fs::read(out.join("trajectory.csv")).unwrap());
    let v = python_validate(
        &mcap,
        &[
            "--expect-topic",
            "/quadsim/state:40000",
            "--expect-topic",
            "/scene/trees:1",
        ],
    );
    assert!(v.status.success(), "{}", describe(&v));
}

#[test]
fn recorded_real_time_run_matches_its_trajectory_and_validates() {
    let out = fresh_dir("mcap-rt");
    let prefix = unique_prefix("mr");
    let o = launch_into(&out, &prefix, &["--duration", "5"]);
    assert!(o.status.success(), "{}", describe(&o));
    let mcap = out.join("flight.mcap");
    let plant = report(&out, "plant");
    let ticks = num(&plant, "/ticks");
    assert_eq!(count(&mcap, "/quadsim/cycle"), ticks);
    assert_eq!(
        count(&mcap, "/quadsim/state"),
        ticks + 1,
        "states 0..=ticks"
    );
    assert_eq!(
        count(&mcap, "/quadsim/command"),
        num(&report(&out, "controller"), "/commands_sent")
    );
    assert_eq!(count(&mcap, "/quadsim/gap"), 0);
    assert!(export(&mcap) == std::fs::read(out.join("trajectory.csv")).unwrap());
    let v = python_validate(&mcap, &[]);
    assert!(v.status.success(), "{}", describe(&v));
    for f in [
        "fig5_path_xy",
        "fig7_z_psi",
        "fig8_x_y",
        "tracking_errors",
        "latency_percentiles",
    ] {
        assert!(out.join("figures").join(format!("{f}.png")).exists(), "{f}");
    }
}

fn recorder_pid(prefix: &str) -> u32 {
    wait_pid(&format!("quadsim-recorder.*--prefix {prefix}"))
}

#[test]
fn a_paused_recorder_records_the_gap_and_the_loop_does_not_care() {
    let out = fresh_dir("mcap-gap");
    let prefix = unique_prefix("mg");
    let run = launch_in_background(&out, &prefix, &["--duration", "5"]);
    let pid = recorder_pid(&prefix);
    thread::sleep(Duration::from_millis(1500));
    signal(pid, "-STOP");
    thread::sleep(Duration::from_millis(2000)); // longer than its 1 s state buffer
    signal(pid, "-CONT");
    let o = run.join().unwrap();
    assert!(o.status.success(), "{}", describe(&o));
    let mcap = out.join("flight.mcap");
    let check = Command::new(bin("quadsim-log"))
        .args(["check", "--mcap", mcap.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(text.contains("gap in /quadsim/state"), "{text}");
    let rec = report(&out, "recorder");
    assert!(num(&rec, "/messages/missing") > 0, "{rec}");
    // What was recorded plus what is missing is every state.
    // The loop never waits for the recorder: no loop miss (a host stall of the VM may still
    // happen, as in any run), and with its memory locked the plant publishes into resident
    // pages even while the paused recorder holds a full buffer of samples.
    let plant = report(&out, "plant");
    assert_eq!(
        num(&plant, "/deadlines/loop_misses"),
        0,
        "pausing the recorder must not disturb the loop: {plant}"
    );
    if plant["memory_lock"] != "Off" {
        assert_eq!(num(&plant, "/steady_page_faults/major"), 0, "{plant}");
    }
    eprintln!(
        "plant page faults in steady state: {}",
        plant["steady_page_faults"]
    );
    let v = python_validate(&mcap, &[]);
    assert!(v.status.success(), "{}", describe(&v));
}

#[test]
fn a_recorder_killed_with_sigkill_leaves_a_readable_file() {
    let out = fresh_dir("mcap-kill");
    let prefix = unique_prefix("mk");
    let run = launch_in_background(&out, &prefix, &["--duration", "4"]);
    let pid = recorder_pid(&prefix);
    thread::sleep(Duration::from_millis(2500));
    signal(pid, "-KILL");
    let o = run.join().unwrap();
    // The flight went on; the run reports the recorder's failure.
    assert!(!o.status.success(), "{}", describe(&o));
    assert_eq!(report(&out, "plant")["outcome"], "completed");
    let mcap = out.join("flight.mcap");
    let check = Command::new(bin("quadsim-log"))
        .args(["check", "--mcap", mcap.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(check.status.success(), "{}", describe(&check));
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(text.contains("finished false"), "{text}");
    let rows: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix("rows "))
        .and_then(|l| l.split(';').next())
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        rows > 1000,
        "at least the flushed second of flight is readable: {text}"
    );
    let strict = python_validate(&mcap, &[]);
    assert!(
        !strict.status.success(),
        "a file with no summary is not a finished file"
    );
    let lenient = python_validate(&mcap, &["--allow-unfinished"]);
    assert!(lenient.status.success(), "{}", describe(&lenient));
}
