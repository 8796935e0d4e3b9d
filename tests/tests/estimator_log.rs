//! The estimation topics of the flight log (docs/SENSORS.md, "In the log"): a lockstep run of
//! scenarios/mocap.toml through four processes logs every sensor sample, estimate and
//! estimator status, each reading at its own rate, nothing lost, every message valid against
//! its schema (the independent validator, Foxglove's parser's rules included), the same
//! messages as `quadsim sim` of the scenario; and the live view serves the three topics.

use flightlog::messages::for_each_message;
use flightlog::LogError;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;
use tests::*;

const TOPICS: [&str; 3] = [
    "/quadsim/sensors",
    "/quadsim/estimate",
    "/quadsim/estimate/status",
];

/// The fields a process measures and an in-process run does not have.
const TIMING: [&str; 2] = ["compute_cpu_us", "sensors_to_publish_us"];

/// `quadsim log check`'s text of `mcap`.
fn check_text(mcap: &Path) -> String {
    let o = quadsim("log")
        .args(["check", "--mcap", mcap.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", describe(&o));
    String::from_utf8_lossy(&o.stdout).to_string()
}

/// The completeness line of `topic`: (present, expected, missing).
fn completeness(text: &str, topic: &str) -> (u64, u64, u64) {
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix(&format!("completeness {topic}: ")))
        .unwrap_or_else(|| panic!("no completeness of {topic}:\n{text}"));
    // "N of M (seq a..=b), K missing"
    let words: Vec<&str> = line.split_whitespace().collect();
    let n = |i: usize| words[i].trim_end_matches(',').parse::<u64>().unwrap();
    (n(0), n(2), n(5))
}

/// The `readings /quadsim/sensors:` line: count per reading.
fn readings(text: &str) -> BTreeMap<String, u64> {
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("readings /quadsim/sensors: "))
        .unwrap_or_else(|| panic!("no readings line:\n{text}"));
    line.split(", ")
        .map(|kv| {
            let (k, v) = kv.split_once(' ').unwrap();
            (k.to_string(), v.parse().unwrap())
        })
        .collect()
}

/// The messages of the estimation topics of `mcap`, by topic and sequence number (timing
/// fields removed).
fn messages(mcap: &Path) -> BTreeMap<String, BTreeMap<u32, Value>> {
    let mut out: BTreeMap<String, BTreeMap<u32, Value>> = BTreeMap::new();
    for_each_message(mcap, |m| {
        if TOPICS.contains(&m.topic) {
            let mut v: Value = m.json()?.expect("a one-vehicle topic");
            for key in TIMING {
                v.as_object_mut().unwrap().remove(key);
            }
            let previous = out
                .entry(m.topic.to_string())
                .or_default()
                .insert(m.sequence, v);
            assert!(previous.is_none(), "{} {} twice", m.topic, m.sequence);
        }
        Ok::<(), LogError>(())
    })
    .unwrap();
    out
}

fn python_validate(file: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(std::env::var("QUADSIM_PYTHON").unwrap_or_else(|_| "python3".into()))
        .arg(root().join("tests/validate_mcap.py"))
        .arg(file)
        .args(["--foxglove-lint", "error"])
        .args(extra)
        .output()
        .expect("python3 runs")
}

#[test]
fn a_lockstep_mocap_run_logs_every_reading_estimate_and_status_as_the_in_process_run_does() {
    let cfg = root().join("scenarios/mocap.toml");
    let out = fresh_dir("estimator-log");
    let prefix = unique_prefix("elog");
    let started = std::time::Instant::now();
    let o = launch_into(
        &out,
        &prefix,
        &["--lockstep", "--config", cfg.to_str().unwrap()],
    );
    let wall = started.elapsed().as_secs_f64();
    assert!(o.status.success(), "{}", describe(&o));
    eprintln!("lockstep mocap run with the estimation topics logged: {wall:.2} s");
    let mcap = out.join("flight.mcap");
    let text = check_text(&mcap);
    // Ticks 0..=40 000: every tick's sample, estimate and status, once, nothing missing.
    for topic in TOPICS {
        assert_eq!(
            completeness(&text, topic),
            (40_001, 40_001, 0),
            "{topic}:\n{text}"
        );
    }
    assert!(!text.contains("gap in"), "{text}");
    // Each reading at its own rate: the IMU every tick, the barometer at 50 Hz, the
    // magnetometer at 100 Hz (from tick 0 on), the mocap fix at 200 Hz, the first 5 ms late.
    let n = readings(&text);
    assert_eq!(n["imu"], 40_001, "{text}");
    assert_eq!(n["barometer"], 2_001, "{text}");
    assert_eq!(n["magnetometer"], 4_001, "{text}");
    assert_eq!(n["fix"], 8_000, "{text}");
    assert!(
        text.contains("errors /quadsim/estimate/status: 40001 of 40001 statuses"),
        "every status has the estimate's error against the true state:\n{text}"
    );
    // The recorder's counts, and no loss anywhere.
    let rec = report(&out, "recorder");
    for (key, expected) in [
        ("sensors", 40_001),
        ("estimates", 40_001),
        ("estimate_statuses", 40_001),
        ("estimation_errors", 40_001),
        ("imu_readings", 40_001),
        ("barometer_readings", 2_001),
        ("magnetometer_readings", 4_001),
        ("fix_readings", 8_000),
    ] {
        assert_eq!(
            num(&rec, &format!("/messages/{key}")),
            expected,
            "{key}: {rec}"
        );
    }
    for key in [
        "missing_sensors",
        "missing_estimates",
        "missing_estimate_statuses",
    ] {
        // Written only when not zero.
        assert!(rec["messages"].get(key).is_none(), "{key}: {rec}");
    }
    assert_eq!(num(&rec, "/messages/gaps"), 0, "{rec}");
    assert_eq!(num(&rec, "/messages/missing"), 0, "{rec}");
    let summary = report(&out, "summary");
    assert_eq!(num(&summary, "/log_loss/total"), 0, "{summary}");

    // Every message against its embedded schema, the counts by the independent reader.
    let v = python_validate(
        &mcap,
        &[
            "--expect-topic",
            "/quadsim/sensors:40001",
            "--expect-topic",
            "/quadsim/estimate:40001",
            "--expect-topic",
            "/quadsim/estimate/status:40001",
        ],
    );
    assert!(v.status.success(), "{}", describe(&v));

    // The same messages as the in-process run's, tick for tick (the processes' run also has
    // the end-of-run tick 40 000, and the estimator's timing).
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
    let sim_mcap = sim.join("flight.mcap");
    let sim_text = check_text(&sim_mcap);
    for topic in TOPICS {
        assert_eq!(
            completeness(&sim_text, topic),
            (40_000, 40_000, 0),
            "in process {topic}:\n{sim_text}"
        );
    }
    let v = python_validate(&sim_mcap, &[]);
    assert!(v.status.success(), "{}", describe(&v));
    let (recorded, in_process) = (messages(&mcap), messages(&sim_mcap));
    for topic in TOPICS {
        let (r, p) = (&recorded[topic], &in_process[topic]);
        assert_eq!(p.len(), 40_000, "{topic}");
        for (seq, m) in p {
            assert_eq!(r.get(seq), Some(m), "{topic} seq {seq}");
        }
        assert_eq!(r.keys().last(), Some(&40_000), "{topic}");
    }
    // What the plots show: after 5 s the error is within its 3-sigma bounds nearly always.
    let status = &recorded["/quadsim/estimate/status"];
    for block in ["position", "velocity", "attitude"] {
        let (mut inside, mut all) = (0u64, 0u64);
        for m in status.values().filter(|m| m["t"].as_f64().unwrap() >= 5.0) {
            for axis in ["x", "y", "z"] {
                let e = m[format!("{block}_error")][axis].as_f64().unwrap();
                let bound = m[format!("{block}_3sigma")][axis].as_f64().unwrap();
                assert_eq!(
                    m[format!("{block}_minus_3sigma")][axis].as_f64().unwrap(),
                    -bound
                );
                inside += u64::from(e.abs() <= bound);
                all += 1;
            }
        }
        let share = inside as f64 / all as f64;
        eprintln!(
            "{block} error within 3 sigma after 5 s: {:.2} %",
            share * 100.0
        );
        assert!(share >= 0.97, "{block}: {share}");
    }
}

/// A TCP port nobody listens on now, below the kernel's ephemeral range (see tests/live.rs).
fn free_port() -> u16 {
    for offset in 0..2_000u32 {
        let port = (18_000 + (std::process::id() * 7 + offset) % 2_000) as u16;
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
    panic!("no free port in 18000..20000")
}

#[test]
fn the_live_view_serves_the_estimation_topics_decimated_and_valid() {
    let cfg = root().join("scenarios/mocap.toml");
    let out = fresh_dir("estimator-live");
    let prefix = unique_prefix("elive");
    let addr = format!("127.0.0.1:{}", free_port());
    let url = format!("ws://{addr}");
    let run = launch_in_background(
        &out,
        &prefix,
        &[
            "--duration",
            "6",
            "--config",
            cfg.to_str().unwrap(),
            "--live",
            &addr,
        ],
    );
    std::thread::sleep(Duration::from_secs(2));
    let mut client =
        Command::new(std::env::var("QUADSIM_PYTHON").unwrap_or_else(|_| "python3".into()))
            .arg(root().join("tests/live_client.py"))
            .args([
                "watch",
                "--url",
                &url,
                "--topics",
                &TOPICS.join(","),
                "--seconds",
                "2",
                "--window-from",
                "/quadsim/estimate",
            ])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("python3 runs tests/live_client.py (tests/run.sh installs websockets)");
    let (code, err) = wait_exit(&mut client, Duration::from_secs(40));
    let o = run.join().expect("launch thread");
    let mut stdout = String::new();
    use std::io::Read;
    client
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    assert_eq!(
        code,
        Some(0),
        "live client:\n{stdout}\n{err}\n--- the run:\n{}",
        describe(&o)
    );
    assert!(o.status.success(), "{}", describe(&o));
    let watched: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let session = &watched["sessions"][0];
    let advertised = session["advertised"].as_array().unwrap();
    for (topic, schema) in [
        ("/quadsim/sensors", "quadsim.SensorSample"),
        ("/quadsim/estimate", "quadsim.VehicleState"),
        ("/quadsim/estimate/status", "quadsim.EstimateStatus"),
    ] {
        assert!(
            advertised.iter().any(|t| t == topic),
            "{topic}: {advertised:?}"
        );
        let t = &session["topics"][topic];
        let n = num(t, "/messages");
        assert_eq!(t["schema_name"], schema, "{topic}: {t}");
        assert_eq!(t["decoded"].as_u64(), Some(n), "{topic}: {}", t["invalid"]);
        // Decimated as the states (every 10th tick: 100 Hz), about 2 s of them.
        assert!(n >= 100, "{topic}: {t}");
        assert_eq!(num(t, "/first_seq") % 10, 0, "{topic}: {t}");
        assert_eq!(t["seq_steps"][0].as_u64(), Some(10), "{topic}: {t}");
    }
    // The file has every message all the same.
    let rec = report(&out, "recorder");
    assert_eq!(num(&rec, "/messages/missing"), 0, "{rec}");
    assert_eq!(
        num(&rec, "/messages/sensors"),
        num(&rec, "/messages/states"),
        "{rec}"
    );
    assert_eq!(
        rec["live"]["topics"]["/quadsim/estimate/status"]["rate"], "decimated",
        "{rec}"
    );
}
