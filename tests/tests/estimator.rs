//! Four real OS processes: estimator-proc between the plant and the controller, the
//! controller flying on the estimate (docs/SENSORS.md).

use tests::*;

/// `quadsim sim` of `config` into `out/sim`: its trajectory file.
fn in_process(config: &std::path::Path, out: &std::path::Path) -> Vec<u8> {
    let sim = out.join("sim");
    let s = quadsim("sim")
        .args([
            "--config",
            config.to_str().unwrap(),
            "--out",
            sim.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(s.status.success(), "{}", describe(&s));
    std::fs::read(sim.join("trajectory.csv")).unwrap()
}

#[test]
fn lockstep_through_four_processes_on_the_estimate_equals_the_in_process_run_bit_for_bit() {
    let cfg = root().join("scenarios/mocap.toml");
    let out = fresh_dir("estimator-lockstep");
    let prefix = unique_prefix("el");
    let o = launch_into(
        &out,
        &prefix,
        &["--lockstep", "--config", cfg.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", describe(&o));
    assert!(
        std::fs::read(out.join("trajectory.csv")).unwrap() == in_process(&cfg, &out),
        "the lockstep run on the estimate differs from the in-process one"
    );
    let plant = report(&out, "plant");
    assert_eq!(num(&plant, "/ticks"), 40_000);
    assert_eq!(num(&plant, "/misses"), 0, "{plant}");
    assert_eq!(num(&plant, "/failsafe/trips"), 0, "{plant}");
    // Every sensor sample estimated, in order; every estimate answered.
    let est = report(&out, "estimator");
    assert_eq!(est["outcome"], "end of run", "{est}");
    assert_eq!(num(&est, "/sensor_samples"), 40_001, "{est}");
    assert_eq!(num(&est, "/estimates_published"), 40_001, "{est}");
    assert_eq!(num(&est, "/sensor_gaps"), 0, "{est}");
    assert_eq!(num(&est, "/non_finite_readings"), 0, "{est}");
    assert_eq!(num(&est, "/fusions/imu_samples"), 40_001, "{est}");
    // Mocap at 200 Hz from 5 ms on; barometer 50 Hz; magnetometer 100 Hz.
    let fixes = num(&est, "/fusions/position/fused") + num(&est, "/fusions/position/gated");
    assert_eq!(fixes, 8_000, "{est}");
    assert_eq!(num(&est, "/histograms/estimator_compute/count"), 40_001);
    let ctrl = report(&out, "controller");
    assert_eq!(ctrl["input"], "estimate", "{ctrl}");
    assert_eq!(num(&ctrl, "/states_received"), 40_001, "{ctrl}");
    assert_eq!(num(&ctrl, "/state_gaps"), 0, "{ctrl}");
    let summary = report(&out, "summary");
    assert_eq!(summary["outcome"]["estimator"], "end of run", "{summary}");
    assert_eq!(summary["estimator"]["controller_input"], "estimate");
    assert_eq!(num(&summary, "/log_loss/total"), 0, "{summary}");
}

#[test]
fn the_estimator_flag_needs_the_sensors_and_names_them() {
    let o = launch(&["--lockstep", "--estimator", "--duration", "1"]);
    assert_exit_naming(&o, 2, "sensors.enabled = true");
    // A process given it alone says the same.
    let o = std::process::Command::new(bin("controller-proc"))
        .args(["--estimator", "--duration", "1"])
        .output()
        .unwrap();
    assert_exit_naming(&o, 1, "needs sensors.enabled = true");
}

#[test]
fn a_python_controller_flies_on_the_estimate_with_the_estimator_flag_unchanged() {
    // The sensors of the mocap preset, the estimator off in the file: --estimator turns it on
    // for every process, the Python runtime included.
    let out = fresh_dir("estimator-python");
    let cfg = scenario_file(
        &out,
        "sensors.toml",
        "[sensors]\nenabled = true\n\n[sensors.fix]\nsource = \"mocap\"\n",
    );
    let prefix = unique_prefix("ep");
    let py = format!(
        "{} python/examples/se3_controller.py",
        std::env::var("QUADSIM_PYTHON").unwrap_or_else(|_| "python3".into())
    );
    let o = launch_into(
        &out,
        &prefix,
        &[
            "--lockstep",
            "--estimator",
            "--duration",
            "20",
            "--config",
            cfg.to_str().unwrap(),
            "--controller",
            &py,
        ],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let ctrl = report(&out, "controller");
    assert_eq!(ctrl["runtime"], "python", "{ctrl}");
    assert_eq!(ctrl["input"], "estimate", "{ctrl}");
    assert_eq!(num(&ctrl, "/commands_sent"), 20_000, "{ctrl}");
    let est = report(&out, "estimator");
    assert_eq!(num(&est, "/estimates_published"), 20_001, "{est}");
    let plant = report(&out, "plant");
    assert_eq!(num(&plant, "/misses"), 0, "{plant}");
    let rms = plant["metrics"]["position_rms_tracking"].as_f64().unwrap();
    assert!(
        rms <= 0.05,
        "SE(3) on the mocap estimate: RMS {rms} m > 5 cm"
    );
}

#[test]
fn real_time_with_the_estimator_accounts_for_every_deadline() {
    let cfg = root().join("scenarios/mocap.toml");
    let out = fresh_dir("estimator-rt");
    let prefix = unique_prefix("er");
    let o = launch_into(
        &out,
        &prefix,
        &["--duration", "10", "--config", cfg.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let plant = report(&out, "plant");
    let ticks = num(&plant, "/ticks");
    assert_eq!(ticks, 10_000);
    let d = &plant["deadlines"];
    assert_eq!(num(d, "/on_time") + num(&plant, "/misses"), ticks, "{d}");
    assert_eq!(
        num(&plant, "/misses"),
        [
            "/host_stalls",
            "/controller_late_wakes",
            "/controller_descheduled",
            "/loop_misses",
            "/estimator_late_wakes",
            "/estimator_descheduled",
            "/estimator_loop_misses",
            "/unanswered",
            "/controller_absent",
            "/link_misses",
        ]
        .iter()
        .map(|k| num(d, k))
        .sum::<u64>(),
        "every miss has one kind: {d}"
    );
    let est = report(&out, "estimator");
    assert_eq!(num(&est, "/sensor_gaps"), 0, "{est}");
    assert_eq!(num(&est, "/estimates_published"), ticks + 1, "{est}");
    assert_eq!(
        num(&est, "/histograms/estimator_compute/count"),
        ticks + 1,
        "{est}"
    );
    // The estimator's loop allocates nothing of its own: one allocation per loan.
    assert!(num(&est, "/steady_cycles") > 8000, "{est}");
    assert_eq!(
        num(&est, "/steady_allocations"),
        num(&est, "/steady_loans"),
        "{est}"
    );
    let text = std::fs::read_to_string(out.join("estimator_compute.hgrm")).unwrap();
    assert!(text.contains("Total count"));
}

#[test]
fn the_gnss_slalom_through_four_processes_equals_the_in_process_run_and_holds_1_m() {
    let cfg = root().join("scenarios/gnss.toml");
    let out = fresh_dir("estimator-gnss");
    let prefix = unique_prefix("eg");
    let o = launch_into(
        &out,
        &prefix,
        &[
            "--lockstep",
            "--no-record",
            "--config",
            cfg.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", describe(&o));
    assert!(
        std::fs::read(out.join("trajectory.csv")).unwrap() == in_process(&cfg, &out),
        "the GNSS run on the estimate differs from the in-process one"
    );
    let plant = report(&out, "plant");
    assert_eq!(num(&plant, "/failsafe/trips"), 0, "{plant}");
    let rms = plant["metrics"]["position_rms_tracking"].as_f64().unwrap();
    assert!(rms <= 1.0, "GNSS: RMS tracking after 5 s {rms} m > 1 m");
}
