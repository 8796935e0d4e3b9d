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
    let o = quadsim("log")
        .args(["export", "--mcap", mcap.to_str().unwrap(), "--csv", "-"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", describe(&o));
    o.stdout
}

fn count(flight: &std::path::Path, topic: &str) -> u64 {
    let o = quadsim("log")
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
    let o = quadsim("sim")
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

/// A 5 s real-time run whose recorder is stopped (SIGSTOP) for 2 s, longer than its 1 s buffers.
fn paused_recorder_run(name: &str, extra: &[&str]) -> (std::path::PathBuf, std::process::Output) {
    let out = fresh_dir(name);
    let prefix = unique_prefix(&name[..2]);
    let mut args = vec!["--duration", "5"];
    args.extend_from_slice(extra);
    let run = launch_in_background(&out, &prefix, &args);
    let pid = recorder_pid(&prefix);
    thread::sleep(Duration::from_millis(1500));
    signal(pid, "-STOP");
    thread::sleep(Duration::from_millis(2000));
    signal(pid, "-CONT");
    (out, run.join().unwrap())
}

#[test]
fn a_paused_recorder_records_the_gap_counts_the_loss_per_topic_and_the_exit_status_says_so() {
    let (out, o) = paused_recorder_run("mcap-gap", &[]);
    assert_eq!(
        o.status.code(),
        Some(3),
        "log loss is exit status 3: {}",
        describe(&o)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("LOG LOSS"),
        "the summary shows the loss: {stdout}"
    );
    let mcap = out.join("flight.mcap");
    let check = quadsim("log")
        .args(["check", "--mcap", mcap.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&check.stdout);
    assert!(text.contains("gap in /quadsim/state"), "{text}");
    // The loss per topic, in the recorder's report and in the summary, agree.
    let rec = report(&out, "recorder");
    let summary = report(&out, "summary");
    assert!(num(&rec, "/messages/missing_states") > 0, "{rec}");
    assert!(num(&rec, "/messages/missing_cycles") > 0, "{rec}");
    for (topic, key) in [
        ("states", "missing_states"),
        ("commands", "missing_commands"),
        ("cycles", "missing_cycles"),
    ] {
        assert_eq!(
            num(&summary, &format!("/log_loss/mcap_missing/{topic}")),
            num(&rec, &format!("/messages/{key}")),
            "{topic}"
        );
    }
    assert!(num(&summary, "/log_loss/total") >= num(&rec, "/messages/missing"));
    // The loop never waits for the recorder in real time: no loop miss on the evidence (the host
    // may still stall the VM, as in any run), and with its memory locked the plant publishes
    // into resident pages even while the paused recorder holds a full buffer of samples.
    let plant = report(&out, "plant");
    assert_eq!(
        num(&plant, "/deadlines/loop_misses"),
        0,
        "pausing the recorder must not disturb the loop: {plant}"
    );
    if plant["memory_lock"] != "Off" {
        assert_eq!(num(&plant, "/steady_page_faults/major"), 0, "{plant}");
    }
    let v = python_validate(&mcap, &[]);
    assert!(v.status.success(), "{}", describe(&v));
}

#[test]
fn with_allow_log_loss_a_paused_recorder_still_counts_the_loss_and_exits_0() {
    let (out, o) = paused_recorder_run("mcap-allow", &["--allow-log-loss"]);
    assert!(o.status.success(), "{}", describe(&o));
    let summary = report(&out, "summary");
    assert!(num(&summary, "/log_loss/total") > 0, "{summary}");
    assert_eq!(summary["log_loss"]["allowed"], true);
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
    let check = quadsim("log")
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

#[test]
fn a_segmented_log_is_complete_files_that_read_back_as_one() {
    let out = fresh_dir("mcap-seg");
    let prefix = unique_prefix("ms");
    let o = launch_into(
        &out,
        &prefix,
        &["--lockstep", "--duration", "25", "--log-segment", "10"],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let first = out.join("flight.mcap");
    let files: Vec<_> = ["flight.mcap", "flight.001.mcap", "flight.002.mcap"]
        .iter()
        .map(|f| out.join(f))
        .collect();
    assert!(!out.join("flight.003.mcap").exists());
    // Each segment is a complete MCAP file on its own, with the scene and the run description.
    for f in &files {
        let v = python_validate(f, &["--expect-topic", "/scene/trees:1"]);
        assert!(v.status.success(), "{}: {}", f.display(), describe(&v));
    }
    // Read as one: every sample once, and the trajectory equals the CSV bit for bit.
    assert_eq!(count(&first, "/quadsim/state"), 25_001);
    assert_eq!(count(&first, "/quadsim/cycle"), 25_000);
    assert_eq!(count(&first, "/quadsim/command"), 25_000);
    assert!(export(&first) == std::fs::read(out.join("trajectory.csv")).unwrap());
    let rec = report(&out, "recorder");
    assert_eq!(rec["segments"].as_array().map(Vec::len), Some(3), "{rec}");
}
