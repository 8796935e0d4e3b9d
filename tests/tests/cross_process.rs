//! Three real OS processes over real iceoryx2 shared memory, through the launch script.

use std::thread;
use tests::*;

#[test]
fn lockstep_through_three_processes_equals_the_in_process_run_bit_for_bit() {
    let out = fresh_dir("lockstep40");
    let prefix = unique_prefix("ls");
    let o = launch_into(&out, &prefix, &["--lockstep"]);
    assert!(o.status.success(), "{}", describe(&o));
    let multi = std::fs::read(out.join("trajectory.csv")).unwrap();
    let reference = in_process_csv(40.0);
    assert_eq!(
        reference.iter().filter(|&&b| b == b'\n').count(),
        40_001,
        "header + 40 000 rows"
    );
    assert!(
        multi == reference,
        "the lockstep trajectory differs from the in-process one"
    );
    // The release in-process command agrees too.
    let sim_out = out.join("sim");
    let s = quadsim("sim")
        .args(["--out", sim_out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(s.status.success(), "{}", describe(&s));
    assert!(std::fs::read(sim_out.join("trajectory.csv")).unwrap() == multi);
    let plant = report(&out, "plant");
    assert_eq!(num(&plant, "/ticks"), 40_000);
    assert_eq!(num(&plant, "/misses"), 0);
}

#[test]
fn real_time_run_loses_nothing_silently() {
    let out = fresh_dir("realtime10");
    let prefix = unique_prefix("rt");
    let o = launch_into(&out, &prefix, &["--duration", "10"]);
    assert!(
        o.status.success(),
        "all three processes must exit 0\n{}",
        describe(&o)
    );
    let plant = report(&out, "plant");
    let ctrl = report(&out, "controller");
    let planner = report(&out, "planner");
    let ticks = num(&plant, "/ticks");
    assert_eq!(ticks, 10_000);
    assert_eq!(plant["outcome"], "completed");
    assert_eq!(ctrl["outcome"], "end of run");
    assert_eq!(planner["outcome"], "end of run");

    // Every state sequence number reaches the controller (states 0..=ticks, the last one ends the run).
    assert_eq!(num(&ctrl, "/state_gaps"), 0, "{ctrl}");
    assert_eq!(num(&ctrl, "/states_received"), ticks + 1, "{ctrl}");
    // Every deadline is settled: on time, or a miss of a named kind.
    let d = &plant["deadlines"];
    assert_eq!(num(d, "/deadlines"), ticks);
    assert_eq!(num(d, "/on_time") + num(&plant, "/misses"), ticks, "{d}");
    assert_eq!(
        num(&plant, "/misses"),
        num(d, "/host_stalls")
            + num(d, "/controller_late_wakes")
            + num(d, "/controller_descheduled")
            + num(d, "/loop_misses")
            + num(d, "/unanswered")
            + num(d, "/controller_absent"),
        "every miss has one kind: {d}"
    );
    // Every command sent reaches the plant: applied, or counted late.
    assert_eq!(
        num(&ctrl, "/commands_sent"),
        num(d, "/on_time") + num(d, "/late_commands") + num(d, "/rejected_commands"),
        "controller {ctrl}\nplant {d}"
    );
    assert_eq!(num(d, "/rejected_commands"), 0);
    // Histogram counts equal cycle counts.
    assert_eq!(num(&plant, "/histograms/plant_wake_jitter/count"), ticks);
    assert_eq!(
        num(&plant, "/histograms/deadline_slack/count"),
        num(d, "/on_time")
    );
    assert_eq!(
        num(&ctrl, "/histograms/controller_compute/count"),
        num(&ctrl, "/commands_sent")
    );
    assert_eq!(
        num(&ctrl, "/histograms/controller_wake/count"),
        num(&ctrl, "/commands_sent")
    );
    let rtt = num(&plant, "/histograms/round_trip/count");
    assert!(rtt >= num(d, "/on_time") && rtt <= num(&ctrl, "/commands_sent"));
    // Every cycle is in the trajectory.
    assert_eq!(num(&plant, "/rows_written"), ticks);
    assert_eq!(num(&plant, "/records_dropped"), 0);
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, ticks + 1);
    // The loop allocates nothing of its own: one allocation per iceoryx2 loan, nothing else;
    // and with its memory locked (root runs --rt) it never waits for a page from disk.
    for r in [&plant, &ctrl] {
        assert!(num(r, "/steady_cycles") > 8000, "{r}");
        if r["memory_lock"] != "Off" {
            assert_eq!(num(r, "/steady_page_faults/major"), 0, "{r}");
        }
        assert_eq!(
            num(r, "/steady_allocations"),
            num(r, "/steady_loans"),
            "{r}"
        );
    }
    // The .hgrm files exist and hold the counts.
    for h in [
        "plant_wake_jitter",
        "round_trip",
        "deadline_slack",
        "controller_wake",
        "controller_compute",
    ] {
        let text = std::fs::read_to_string(out.join(format!("{h}.hgrm"))).unwrap();
        assert!(text.contains("Total count"), "{h}.hgrm");
    }
    let summary = report(&out, "summary");
    assert_eq!(num(&summary, "/cycles"), ticks);
}

#[test]
fn two_runs_at_once_under_different_prefixes_do_not_disturb_each_other() {
    // Two runs at once on purpose: the machine is theirs for the test, and what it asserts (two
    // lockstep runs stay exact) does not depend on timing.
    let _lock = machine_lock();
    let runs: Vec<_> = (0..2)
        .map(|i| {
            let out = fresh_dir(&format!("parallel{i}"));
            let prefix = unique_prefix(&format!("p{i}"));
            thread::spawn(move || {
                let o = launch_into_unlocked(&out, &prefix, &["--lockstep", "--duration", "10"]);
                (o, out)
            })
        })
        .collect();
    let reference = in_process_csv(10.0);
    for r in runs {
        let (o, out) = r.join().unwrap();
        assert!(o.status.success(), "{}", describe(&o));
        let csv = std::fs::read(out.join("trajectory.csv")).unwrap();
        assert!(
            csv == reference,
            "{}: trajectory differs from the in-process run",
            out.display()
        );
        let ctrl = report(&out, "controller");
        assert_eq!(num(&ctrl, "/state_gaps"), 0);
        assert_eq!(num(&ctrl, "/states_received"), 10_001);
    }
}

#[test]
fn a_second_launch_under_a_prefix_in_use_is_refused() {
    // Two launches at once on purpose (the second is refused at start-up).
    let _lock = machine_lock();
    let prefix = unique_prefix("busy");
    let out1 = fresh_dir("busy1");
    let first = {
        let out1 = out1.clone();
        let prefix = prefix.clone();
        thread::spawn(move || launch_into_unlocked(&out1, &prefix, &["--duration", "4"]))
    };
    // Wait until the first run is up (its plant reports ready in plant.log's absence of errors).
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while !out1.join("plant.log").exists() && std::time::Instant::now() < deadline {
        thread::sleep(std::time::Duration::from_millis(20));
    }
    let out2 = fresh_dir("busy2");
    let second = launch_into_unlocked(&out2, &prefix, &["--duration", "1"]);
    assert!(!second.status.success());
    let log = std::fs::read_to_string(out2.join("planner.log")).unwrap_or_default();
    assert!(log.contains("is in use"), "{log}\n{}", describe(&second));
    let first = first.join().unwrap();
    assert!(
        first.status.success(),
        "the first run must not be disturbed\n{}",
        describe(&first)
    );
}

#[test]
fn the_realistic_presets_fly_through_the_three_processes() {
    for preset in ["realistic", "realistic-wind"] {
        let cfg = root().join(format!("scenarios/{preset}.toml"));
        let out = fresh_dir(&format!("preset-{preset}"));
        let prefix = unique_prefix("pr");
        let o = launch_into(
            &out,
            &prefix,
            &["--lockstep", "--config", cfg.to_str().unwrap()],
        );
        assert!(o.status.success(), "{preset}: {}", describe(&o));
        let sim = out.join("sim");
        let s = quadsim("sim")
            .args([
                "--config",
                cfg.to_str().unwrap(),
                "--out",
                sim.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(s.status.success(), "{}", describe(&s));
        assert!(
            std::fs::read(out.join("trajectory.csv")).unwrap()
                == std::fs::read(sim.join("trajectory.csv")).unwrap(),
            "{preset}: the lockstep run must equal the in-process run"
        );
        // Every rotor force asked stays inside what the rotors can give.
        let m = &report(&out, "plant")["metrics"];
        assert!(m["min_rotor_force"].as_f64().unwrap() >= 0.0, "{m}");
    }
    // And in real time.
    let cfg = root().join("scenarios/realistic.toml");
    let out = fresh_dir("preset-rt");
    let prefix = unique_prefix("prt");
    let o = launch_into(
        &out,
        &prefix,
        &["--duration", "8", "--config", cfg.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", describe(&o));
    assert_eq!(num(&report(&out, "plant"), "/ticks"), 8000);
}

/// `quadsim log check`'s completeness line of `topic`: (present, expected, missing).
fn completeness(mcap: &std::path::Path, topic: &str) -> (u64, u64, u64) {
    let o = quadsim("log")
        .args(["check", "--mcap", mcap.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", describe(&o));
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix(&format!("completeness {topic}: ")))
        .unwrap_or_else(|| panic!("no completeness of {topic}:\n{text}"));
    // "N of M (seq a..=b), K missing"
    let words: Vec<&str> = line.split_whitespace().collect();
    let n = |i: usize| words[i].trim_end_matches(',').parse::<u64>().unwrap();
    (n(0), n(2), n(5))
}

#[test]
fn five_lockstep_runs_under_stress_record_every_sample_and_equal_the_in_process_run() {
    let _lock = machine_lock();
    let sim = fresh_dir("lossless-sim");
    let s = quadsim("sim")
        .args(["--out", sim.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(s.status.success(), "{}", describe(&s));
    let reference = std::fs::read(sim.join("trajectory.csv")).unwrap();
    let mut stress = std::process::Command::new("stress-ng")
        .args(["--cpu", "2", "--timeout", "600s", "--quiet"])
        .spawn()
        .expect("stress-ng runs (tests/run.sh installs it)");
    let mut rates = Vec::new();
    for i in 0..5 {
        let out = fresh_dir(&format!("lossless{i}"));
        let prefix = unique_prefix(&format!("ll{i}"));
        let o = launch_into_unlocked(&out, &prefix, &["--lockstep"]);
        assert!(o.status.success(), "run {i}: {}", describe(&o));
        let csv = std::fs::read(out.join("trajectory.csv")).unwrap();
        assert_eq!(
            csv.iter().filter(|&&b| b == b'\n').count(),
            40_001,
            "run {i}: header + 40 000 rows"
        );
        assert!(
            csv == reference,
            "run {i}: trajectory differs from quadsim sim"
        );
        let mcap = out.join("flight.mcap");
        for (topic, expected) in [
            ("/quadsim/state", 40_001),
            ("/tf", 40_001),
            ("/quadsim/command", 40_000),
            ("/quadsim/cycle", 40_000),
        ] {
            assert_eq!(
                completeness(&mcap, topic),
                (expected, expected, 0),
                "run {i}: {topic}"
            );
        }
        // References: one per tick the controller asked for (0..=40 000), each exactly once.
        let (present, expected, missing) = completeness(&mcap, "/quadsim/reference");
        assert!(
            present == expected && missing == 0 && present >= 40_000,
            "run {i}: references {present} of {expected}"
        );
        let summary = report(&out, "summary");
        assert_eq!(num(&summary, "/log_loss/total"), 0, "run {i}: {summary}");
        rates.push(summary["steps_per_second"].as_f64().unwrap_or(0.0));
    }
    let _ = stress.kill();
    let _ = stress.wait();
    eprintln!("lockstep steps/s with recording, under stress-ng --cpu 2: {rates:?}");
}
