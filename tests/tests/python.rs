//! Bring your own controller (issue 14): the Python package `quadsim` (python/, installed by
//! tests/run.sh with `pip install ./python`) against the real plant-proc and planner-proc.
//!
//! - its contract module equals the Rust contract (layouts, names, numbers, QoS);
//! - the SE(3) example flies the paper's 40 s slalom in lockstep through launch.sh
//!   --controller, every command accounted for;
//! - a controller of another contract version is refused naming both versions, and it refuses
//!   a plant of another version;
//! - a Python controller that dies mid-run hands the vehicle to the plant's failsafe, and its
//!   restart takes it back.

use serde_json::Value;
use std::process::{Child, Command, Stdio};
use std::thread;
use std::time::{Duration, Instant};
use tests::*;

/// The Python interpreter of the tests (the one tests/run.sh installed the package into).
fn python() -> String {
    std::env::var("QUADSIM_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

/// The example's command line for launch.sh --controller, with `extra` options.
fn se3(extra: &str) -> String {
    format!("{} python/examples/se3_controller.py {extra}", python())
        .trim_end()
        .to_string()
}

/// Runs the installed package (never the checkout's python/ folder: the test runs elsewhere).
fn python_json(code: &str) -> Value {
    let o = Command::new(python())
        .args(["-c", code])
        .current_dir(std::env::temp_dir())
        .output()
        .expect("python3 runs");
    assert!(
        o.status.success(),
        "the quadsim package must be installed (tests/run.sh: pip install ./python)\n{}",
        describe(&o)
    );
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", describe(&o)))
}

#[test]
fn the_python_contract_module_equals_the_rust_contract() {
    use core::mem::{align_of, offset_of, size_of};
    use runtime::ipc;
    use shared_types::*;
    let py = python_json(
        r#"
import ctypes, json, quadsim, quadsim.contract as c
assert "/python/quadsim" not in quadsim.__file__ or "site-packages" in quadsim.__file__, quadsim.__file__
out = {k: v for k, v in vars(c).items() if k.isupper() and not k.startswith("_") and isinstance(v, (int, str))}
out["TYPES"] = [t.__name__ for t in c.TYPES]
out["types"] = {t.__name__: {"type_name": t.type_name(), "size": ctypes.sizeof(t), "align": ctypes.alignment(t),
                "fields": {f: getattr(t, f).offset for f, _ in t._fields_}} for t in c.TYPES}
out["buffer_for"] = [c.buffer_for(b, n, s) for b in (16, 64, 256, 1024, 2048) for n in (1, 16, 100, 1000, 4096) for s in (56, 168, 184)]
print(json.dumps(out))
"#,
    );
    let n = |k: &str| {
        py[k]
            .as_u64()
            .unwrap_or_else(|| panic!("contract.{k} missing: {py}"))
    };
    let s = |k: &str| {
        py[k]
            .as_str()
            .unwrap_or_else(|| panic!("contract.{k} missing: {py}"))
            .to_string()
    };
    assert_eq!(n("CONTRACT_VERSION"), u64::from(CONTRACT_VERSION));
    assert_eq!(n("FLAG_END_OF_RUN"), u64::from(FLAG_END_OF_RUN));
    assert_eq!(n("FLAG_LOCKSTEP"), u64::from(FLAG_LOCKSTEP));
    assert_eq!(n("OUTCOME_ON_TIME"), u64::from(OUTCOME_ON_TIME));
    assert_eq!(n("OUTCOME_HELD"), u64::from(OUTCOME_HELD));
    assert_eq!(n("NO_DURATION"), NO_DURATION);
    for (k, v) in [
        ("SATURATION_THRUST_MIN", saturation::THRUST_MIN),
        ("SATURATION_TILT_THETA", saturation::TILT_THETA),
        ("SATURATION_TILT_PHI", saturation::TILT_PHI),
        ("SATURATION_COSINE_GUARD", saturation::COSINE_GUARD),
        ("SATURATION_ROTOR_LIMIT", saturation::ROTOR_LIMIT),
        ("SATURATION_FAILSAFE", saturation::FAILSAFE),
    ] {
        assert_eq!(n(k), u64::from(v), "{k}");
    }
    for (k, v) in [
        ("SENSOR_IMU", sensor::IMU),
        ("SENSOR_BAROMETER", sensor::BAROMETER),
        ("SENSOR_MAGNETOMETER", sensor::MAGNETOMETER),
        ("SENSOR_FIX", sensor::FIX),
        ("SENSOR_IMU_SATURATED", sensor::IMU_SATURATED),
    ] {
        assert_eq!(n(k), u64::from(v), "{k}");
    }
    for (k, v) in [
        ("SERVICE_STATE", services::STATE),
        ("SERVICE_STATE_EVENT", services::STATE_EVENT),
        ("SERVICE_COMMAND", services::COMMAND),
        ("SERVICE_COMMAND_EVENT", services::COMMAND_EVENT),
        ("SERVICE_REFERENCE", services::REFERENCE),
        ("SERVICE_REFERENCE_EVENT", services::REFERENCE_EVENT),
        ("SERVICE_REFERENCE_REQUEST", services::REFERENCE_REQUEST),
        (
            "SERVICE_REFERENCE_REQUEST_EVENT",
            services::REFERENCE_REQUEST_EVENT,
        ),
        ("SERVICE_CYCLE", services::CYCLE),
        ("SERVICE_SENSORS", services::SENSORS),
        ("SERVICE_SENSORS_EVENT", services::SENSORS_EVENT),
        ("SERVICE_ESTIMATE", services::ESTIMATE),
        ("SERVICE_ESTIMATE_EVENT", services::ESTIMATE_EVENT),
        ("SERVICE_ESTIMATE_STATUS", services::ESTIMATE_STATUS),
        ("DEFAULT_PREFIX", services::DEFAULT_PREFIX),
        ("ATTRIBUTE_VEHICLES", ipc::VEHICLES_KEY),
    ] {
        assert_eq!(s(k), v, "{k}");
    }
    for (k, v) in [
        ("MAX_SUBSCRIBERS", ipc::MAX_SUBSCRIBERS),
        ("STATE_BUFFER", ipc::STATE_BUFFER),
        ("COMMAND_BUFFER", ipc::COMMAND_BUFFER),
        ("REFERENCE_BUFFER", ipc::REFERENCE_BUFFER),
        ("CYCLE_BUFFER", ipc::CYCLE_BUFFER),
        ("REQUEST_BUFFER", ipc::REQUEST_BUFFER),
        ("SENSOR_BUFFER", ipc::SENSOR_BUFFER),
        ("SERVICE_BUDGET_BYTES", ipc::SERVICE_BUDGET_BYTES),
        ("MIN_BUFFER", ipc::MIN_BUFFER),
        ("MAX_PUBLISHERS", ipc::MAX_PUBLISHERS),
        ("MAX_NODES", ipc::MAX_NODES),
        ("MAX_BORROWED_SAMPLES", ipc::MAX_BORROWED_SAMPLES),
        ("EVENT_MAX_LISTENERS", ipc::EVENT_MAX_LISTENERS),
        ("EVENT_MAX_NOTIFIERS", ipc::EVENT_MAX_NOTIFIERS),
    ] {
        assert_eq!(n(k), v as u64, "{k}");
    }
    let mut rust_buffers = Vec::new();
    for b in [16, 64, 256, 1024, 2048] {
        for e in [1, 16, 100, 1000, 4096] {
            for size in [56, 168, 184] {
                rust_buffers.push(Value::from(ipc::buffer_for(b, e, size)));
            }
        }
    }
    assert_eq!(py["buffer_for"], Value::Array(rust_buffers), "buffer_for");

    assert_eq!(
        py["TYPES"],
        serde_json::json!([
            "Header",
            "VehicleState",
            "ActuatorCommand",
            "ReferenceSample",
            "ReferenceRequest",
            "CycleReport",
            "SensorSample",
            "EstimateStatus"
        ])
    );
    let ty = |name: &str| &py["types"][name];
    macro_rules! layout {
        ($t:ty, $name:literal, $type_name:literal, [$($field:ident $(as $py:literal)?),*]) => {{
            let t = ty($name);
            assert_eq!(t["type_name"], $type_name, "{}", $name);
            assert_eq!(num(t, "/size") as usize, size_of::<$t>(), "size of {}", $name);
            assert_eq!(num(t, "/align") as usize, align_of::<$t>(), "alignment of {}", $name);
            let fields = t["fields"].as_object().expect("fields");
            let rust = [$((layout!(@name $field $($py)?), offset_of!($t, $field))),*];
            assert_eq!(fields.len(), rust.len(), "fields of {}: {fields:?}", $name);
            for (f, offset) in rust {
                assert_eq!(
                    fields.get(f).and_then(Value::as_u64),
                    Some(offset as u64),
                    "offset of {}.{f}", $name
                );
            }
        }};
        (@name $field:ident) => { stringify!($field) };
        (@name $field:ident $py:literal) => { $py };
    }
    layout!(
        Header,
        "Header",
        "quadsim::Header",
        [
            seq,
            sim_time_ns,
            publish_time_ns,
            version,
            flags,
            vehicle,
            vehicles
        ]
    );
    layout!(
        VehicleState,
        "VehicleState",
        "quadsim::VehicleState",
        [header, position, velocity, euler, body_rates, rotor_speeds]
    );
    layout!(
        ActuatorCommand,
        "ActuatorCommand",
        "quadsim::ActuatorCommand",
        [
            header,
            state_seq,
            state_received_ns,
            compute_cpu_ns,
            u,
            saturation,
            health,
            lyapunov,
            reference,
            lyapunov_ratio
        ]
    );
    layout!(
        ReferenceSample,
        "ReferenceSample",
        "quadsim::ReferenceSample",
        [header, position, velocity, acceleration, jerk, snap, psi]
    );
    layout!(
        ReferenceRequest,
        "ReferenceRequest",
        "quadsim::ReferenceRequest",
        [header, from as "from_", horizon]
    );
    layout!(
        CycleReport,
        "CycleReport",
        "quadsim::CycleReport",
        [
            header,
            round_trip_ns,
            wake_jitter_ns,
            deadline_slack_ns,
            outcome,
            _reserved,
            host_stalls,
            loop_misses,
            slips,
            applied_u
        ]
    );
    layout!(
        SensorSample,
        "SensorSample",
        "quadsim::SensorSample",
        [
            header,
            present,
            _reserved,
            imu_time_ns,
            gyro,
            accel,
            barometer_time_ns,
            altitude,
            magnetometer_time_ns,
            field,
            fix_measured_ns,
            fix_available_ns,
            fix_position,
            rotor_speeds
        ]
    );
    layout!(
        EstimateStatus,
        "EstimateStatus",
        "quadsim::EstimateStatus",
        [
            header,
            sensors_received_ns,
            compute_cpu_ns,
            position_sigma,
            velocity_sigma,
            attitude_sigma,
            accel_bias,
            gyro_bias,
            rejected,
            _reserved
        ]
    );
}

#[test]
fn the_python_se3_controller_flies_the_slalom_in_lockstep_and_every_command_is_accounted_for() {
    let out = fresh_dir("python-se3");
    let prefix = unique_prefix("py");
    let started = Instant::now();
    // With the flight recorder: it pairs every command with the plant's cycle report.
    let o = launch_into(&out, &prefix, &["--lockstep", "--controller", &se3("")]);
    assert!(o.status.success(), "{}", describe(&o));
    let plant = report(&out, "plant");
    let ctx = format!("{plant}");
    assert_eq!(plant["outcome"], "completed", "{ctx}");
    assert_eq!(num(&plant, "/ticks"), 40_000, "{ctx}");
    assert_eq!(num(&plant, "/misses"), 0, "{ctx}");
    assert_eq!(num(&plant, "/deadlines/on_time"), 40_000, "{ctx}");
    assert_eq!(num(&plant, "/deadlines/rejected_commands"), 0, "{ctx}");
    assert_eq!(num(&plant, "/deadlines/late_commands"), 0, "{ctx}");
    assert_eq!(num(&plant, "/failsafe/trips"), 0, "{ctx}");
    // |p - p_ref| after 5 s.
    let m = &plant["metrics"];
    assert_eq!(m["track_from"], 5.0, "{m}");
    let rms = m["position_rms_tracking"].as_f64().expect("position RMS");
    let max = m["position_max_tracking"].as_f64().expect("position max");
    assert!(
        rms <= 0.05,
        "RMS position error after 5 s {rms} m > 5 cm: {m}"
    );
    assert!(max <= 0.10, "max position error after 5 s {max} m: {m}");
    // One command per state, consecutive: the controller's and the recorder's counts agree.
    let ctrl = report(&out, "controller");
    assert_eq!(ctrl["runtime"], "python", "{ctrl}");
    assert_eq!(ctrl["outcome"], "end of run", "{ctrl}");
    assert_eq!(num(&ctrl, "/states_received"), 40_001, "{ctrl}");
    assert_eq!(num(&ctrl, "/commands_sent"), 40_000, "{ctrl}");
    for k in [
        "/state_gaps",
        "/states_skipped",
        "/held_references",
        "/states_rejected",
    ] {
        assert_eq!(num(&ctrl, k), 0, "{k}: {ctrl}");
    }
    assert_eq!(num(&ctrl, "/histograms/controller_compute/count"), 40_000);
    let rec = report(&out, "recorder");
    assert_eq!(num(&rec, "/messages/commands"), 40_000, "{rec}");
    assert_eq!(num(&rec, "/messages/missing_commands"), 0, "{rec}");
    assert_eq!(num(&rec, "/unlogged_commands"), 0, "{rec}");
    let summary = report(&out, "summary");
    assert_eq!(num(&summary, "/log_loss/total"), 0, "{summary}");
    assert_eq!(num(&summary, "/commands_sent"), 40_000, "{summary}");
    eprintln!(
        "python SE(3) lockstep 40 s: RMS {rms:.2e} m, max {max:.2e} m after 5 s, {:.1} s wall, compute p50 {} us",
        started.elapsed().as_secs_f64(),
        ctrl["histograms"]["controller_compute"]["p50_us"]
    );
}

#[test]
fn a_python_controller_of_another_contract_version_is_refused_naming_both() {
    let out = fresh_dir("python-contract");
    let prefix = unique_prefix("pyv");
    let o = launch_into(
        &out,
        &prefix,
        &[
            "--duration",
            "2",
            "--no-record",
            "--controller",
            &se3("--contract-version 2"),
        ],
    );
    let text = describe(&o);
    assert_eq!(o.status.code(), Some(1), "the run must fail: {text}");
    // The planner refuses the controller's first request, naming both versions; launch.sh
    // names the controller that did not become ready and shows both logs.
    assert!(
        text.contains("exited before it was ready"),
        "launch.sh names the failed controller: {text}"
    );
    assert!(
        text.contains("sent a sample of contract v2")
            && text.contains(&format!("has v{}", shared_types::CONTRACT_VERSION)),
        "both versions named: {text}"
    );
    assert!(
        !out.join("plant.json").exists(),
        "no flight began: the plant never started"
    );
}

fn spawn(program: &str, args: &[&str]) -> Child {
    Command::new(program)
        .args(args)
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{program}: {e}"))
}

#[test]
fn a_python_controller_refuses_a_plant_of_another_contract_version_naming_both() {
    let _lock = machine_lock();
    let out = fresh_dir("python-contract-plant");
    let prefix = unique_prefix("pyp");
    let o = out.to_str().unwrap();
    let common = ["--prefix", prefix.as_str(), "--out", o];
    let planner = bin("planner-proc");
    let mut planner = spawn(planner.to_str().unwrap(), &common);
    thread::sleep(Duration::from_millis(200));
    let mut controller = spawn(
        &python(),
        &[&["python/examples/se3_controller.py"], &common[..]].concat(),
    );
    let plant = bin("plant-proc");
    let mut plant = spawn(
        plant.to_str().unwrap(),
        &[&common[..], &["--contract-version", "99"]].concat(),
    );
    let (code, err) = wait_exit(&mut controller, Duration::from_secs(15));
    let _ = plant.kill();
    let _ = planner.kill();
    let _ = plant.wait();
    let _ = planner.wait();
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("the plant sent a sample of contract v99")
            && err.contains(&format!(
                "this controller has v{}",
                shared_types::CONTRACT_VERSION
            )),
        "{err}"
    );
    let ctrl = report(&out, "controller");
    assert_eq!(ctrl["outcome"], "failed", "{ctrl}");
    assert!(
        ctrl["failure"].as_str().unwrap_or("").contains("v99"),
        "{ctrl}"
    );
}

#[test]
fn a_python_controller_that_dies_mid_run_hands_the_vehicle_to_the_failsafe_and_a_restart_takes_over(
) {
    let out = fresh_dir("python-dies");
    let prefix = unique_prefix("pyd");
    // Real time, 10 s: the controller kills itself (SIGKILL) at tick 5000; launch.sh restarts
    // it, and the new one (joining after tick 5000) flies on.
    let o = launch_into(
        &out,
        &prefix,
        &[
            "--duration",
            "10",
            "--no-record",
            "--controller",
            &se3("--die-at-tick 5000"),
        ],
    );
    assert!(o.status.success(), "the run must recover: {}", describe(&o));
    let text = String::from_utf8_lossy(&o.stderr);
    assert!(
        text.contains("died (exit status 137); restarting it (1/3)"),
        "{text}"
    );
    let dead_log = std::fs::read_to_string(out.join("controller.1.log")).unwrap();
    assert!(dead_log.contains("--die-at-tick 5000"), "{dead_log}");
    let plant = report(&out, "plant");
    assert_eq!(plant["outcome"], "completed", "{plant}");
    let fs = &plant["failsafe"];
    // The trip of the controller's death, and its hand-back. (A Python controller's late
    // answers, round trip p99 376 us, may trip the failsafe once more elsewhere: not this
    // test's subject, and it is at most a few.)
    let trips = num(fs, "/trips");
    assert!((1..=3).contains(&trips), "{fs}");
    let t = fs["transitions"].as_array().expect("transitions");
    let died = t
        .iter()
        .position(|x| x["entered"] == true && x["tick"].as_u64().unwrap() >= 5000)
        .unwrap_or_else(|| panic!("no failsafe after tick 5000: {fs}"));
    let entered = t[died]["tick"].as_u64().unwrap();
    let last_timely = t[died]["last_timely_tick"].as_u64().unwrap();
    assert!(
        (5000..5010).contains(&entered) && entered - last_timely <= 3,
        "failsafe at {entered}, last good command {last_timely}: {fs}"
    );
    let hand_back = t
        .get(died + 1)
        .filter(|x| x["entered"] == false)
        .unwrap_or_else(|| panic!("no hand-back after the trip at {entered}: {fs}"));
    assert!(num(&plant, "/deadlines/controller_absent") > 0, "{plant}");
    assert!(
        plant["max_touchdown_speed"].as_f64().unwrap() <= 1.0,
        "{plant}"
    );
    // The restarted controller ended the run normally, and tracks again 2 s after the hand-back.
    let ctrl = report(&out, "controller");
    assert_eq!(ctrl["outcome"], "end of run", "{ctrl}");
    let back = hand_back["tick"].as_u64().unwrap() as usize;
    let rows = csv_rows(&out.join("trajectory.csv"));
    let worst = rows[back + 2000..]
        .iter()
        .map(|r| position_error(r))
        .fold(0.0, f64::max);
    assert!(
        worst < 0.10,
        "error {worst:.3} m 2 s after the hand-back at tick {back}"
    );
}

#[test]
fn bad_controller_commands_and_options_are_refused_naming_them() {
    let o = launch(&["--help"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("--controller <CMD>"));
    let o = launch(&["--controller", "no-such-controller --x"]);
    assert_exit_naming(&o, 2, "'no-such-controller' is not a command");
    // The Python runtime refuses what controller-proc would, with argparse's exit status 2.
    for (args, says) in [
        (vec!["--frobnicate"], "unrecognized arguments: --frobnicate"),
        (vec!["--fifo", "120"], "120 is not a priority"),
        (vec!["--mlock", "some"], "'some' is not a mode"),
        (vec!["--prefix", "a/b"], "run prefix 'a/b' is invalid"),
    ] {
        let o = Command::new(python())
            .arg("python/examples/se3_controller.py")
            .args(&args)
            .current_dir(root())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", describe(&o));
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(says),
            "{args:?}: {}",
            describe(&o)
        );
    }
    let dir = fresh_dir("python-badcfg");
    let cfg = scenario_file(&dir, "bad.toml", "[vehicle]\nmass = -1.0\n");
    let o = Command::new(python())
        .args(["python/examples/se3_controller.py", "--config"])
        .arg(&cfg)
        .current_dir(root())
        .output()
        .unwrap();
    assert_exit_naming(&o, 1, "vehicle.mass = -1.0 is invalid");
}

#[test]
fn a_python_controller_whose_plant_dies_exits_with_a_clear_error() {
    let _lock = machine_lock();
    let out = fresh_dir("python-plant-gone");
    let prefix = unique_prefix("pyg");
    let o = out.to_str().unwrap();
    let common = ["--prefix", prefix.as_str(), "--out", o, "--duration", "30"];
    let planner = bin("planner-proc");
    let mut planner = spawn(planner.to_str().unwrap(), &common);
    thread::sleep(Duration::from_millis(200));
    let mut controller = spawn(
        &python(),
        &[&["python/examples/se3_controller.py"], &common[..]].concat(),
    );
    let plant = bin("plant-proc");
    let mut plant = spawn(plant.to_str().unwrap(), &common);
    thread::sleep(Duration::from_millis(2500));
    plant.kill().unwrap(); // SIGKILL
    let _ = plant.wait();
    let killed = Instant::now();
    let (code, err) = wait_exit(&mut controller, Duration::from_secs(5));
    let noticed = killed.elapsed();
    let _ = planner.kill();
    let _ = planner.wait();
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("the plant") && err.contains("is gone"),
        "{err}"
    );
    assert!(
        noticed < Duration::from_millis(1000),
        "the controller noticed after {noticed:?}"
    );
    let ctrl = report(&out, "controller");
    assert_eq!(ctrl["outcome"], "the plant is gone", "{ctrl}");
    assert!(num(&ctrl, "/commands_sent") > 1000, "{ctrl}");
}
