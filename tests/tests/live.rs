//! The live view (issue 17): real-time runs through `launch.sh --live` watched by an independent
//! client of the Foxglove WebSocket protocol (tests/live_client.py: Python `websockets`,
//! subprotocol foxglove.sdk.v1, written from the protocol's specification).
//!
//! - a client that connects while the run flies gets `serverInfo` and every channel of
//!   flight.mcap, subscribes to the state and `/tf`, receives at least 95 % of the states of its
//!   window at their rate (1 kHz with `--live-every 1`), each decoded against the advertised JSON
//!   schema, and the scene although it was written before the client came;
//! - a client that stops reading for 7 s does not stall the recording: flight.mcap has every
//!   message, every process exits 0, and the client, once it reads again, gets the run's latest
//!   states, with the gaps of what the server dropped for it alone;
//! - a client that leaves and comes back gets the handshake and the scene again, and the
//!   decimated topics at 100 Hz (the default `--live-every 10`), every message of every topic
//!   decoded.

use serde_json::Value;
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;
use tests::*;

fn python() -> String {
    std::env::var("QUADSIM_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

/// A TCP port nobody listens on now (the kernel's pick).
fn free_port() -> u16 {
    // Below the kernel's ephemeral range (ip_local_port_range, 32768-60999 here): bind(0) and
    // every outgoing connection take their local port from that range, so a port picked there
    // and released may be another socket's by the time the recorder binds it (in CI another
    // test's client, retrying its connection every 50 ms, probably held one: the recorder could not
    // listen and this test's client was refused for 15 s). A port below the range is taken only
    // by a socket bound to it by number.
    static NEXT: AtomicU32 = AtomicU32::new(0);
    for _ in 0..PORTS {
        let offset = (std::process::id() * 16 + NEXT.fetch_add(1, Ordering::Relaxed)) % PORTS;
        let port = (FIRST_PORT + offset) as u16;
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
    panic!("no free port in {FIRST_PORT}..{}", FIRST_PORT + PORTS)
}

/// The live servers' ports: [FIRST_PORT, FIRST_PORT + PORTS), below the ephemeral range.
const FIRST_PORT: u32 = 20_000;
const PORTS: u32 = 12_000;

/// Starts tests/live_client.py with `args`; its report is the JSON of its stdout.
fn client(args: &[&str]) -> std::process::Child {
    Command::new(python())
        .arg(root().join("tests/live_client.py"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs tests/live_client.py (tests/run.sh installs websockets)")
}

/// Waits for a client and parses the last line of its stdout; on failure, what it printed
/// (the caller adds the run's output: a client refused for lack of a server is the run's story).
fn client_report(mut child: std::process::Child, within: Duration) -> Result<Value, String> {
    let (code, err) = wait_exit(&mut child, within);
    let mut out = String::new();
    use std::io::Read;
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    if code != Some(0) {
        return Err(format!("live client failed ({code:?}):\n{out}\n{err}"));
    }
    let last = out.lines().last().unwrap_or_default();
    serde_json::from_str(last).map_err(|e| format!("{e}: {out}\n{err}"))
}

/// The client's report, or a failure that shows the client's and the run's output.
fn reported(report: Result<Value, String>, run: &Output) -> Value {
    report.unwrap_or_else(|e| panic!("{e}\n--- the run:\n{}", describe(run)))
}

/// The topics of a one-vehicle flight.mcap.
const TOPICS: [&str; 12] = [
    "/quadsim/command",
    "/quadsim/cycle",
    "/quadsim/gap",
    "/quadsim/health",
    "/quadsim/reference",
    "/quadsim/run",
    "/quadsim/scene",
    "/quadsim/state",
    "/quadsim/tracking_error",
    "/scene/path",
    "/scene/trees",
    "/tf",
];

/// The topics docs/foxglove-layout.json shows: the 3D panel's topics and the plots' series.
fn layout_topics() -> Vec<String> {
    let text = std::fs::read_to_string(root().join("docs/foxglove-layout.json")).unwrap();
    let layout: Value = serde_json::from_str(&text).unwrap();
    let mut topics = Vec::new();
    for panel in layout["configById"].as_object().unwrap().values() {
        if let Some(t) = panel["topics"].as_object() {
            topics.extend(t.keys().cloned());
        }
        for path in panel["paths"].as_array().into_iter().flatten() {
            let value = path["value"].as_str().unwrap();
            topics.push(value.split('.').next().unwrap().to_string());
        }
    }
    topics.sort();
    topics.dedup();
    assert!(topics.len() >= 5, "{topics:?}");
    topics
}

/// Every topic of the layout is served live, as it is in the file (`/scene/fleet` is in a
/// fleet's file and stream only).
fn check_layout(session: &Value, fleet: bool) {
    let advertised = session["advertised"].as_array().unwrap();
    for topic in layout_topics() {
        if topic == "/scene/fleet" && !fleet {
            continue;
        }
        assert!(
            advertised.iter().any(|t| t == topic.as_str()),
            "the layout's {topic} is not served live: {advertised:?}"
        );
    }
}

/// The handshake of a session: serverInfo with the time capability, every topic advertised.
fn check_handshake(session: &Value) {
    assert_eq!(session["server_info"]["op"], "serverInfo", "{session}");
    let caps = session["server_info"]["capabilities"].to_string();
    assert!(caps.contains("\"time\""), "time capability: {caps}");
    let advertised: Vec<&str> = session["advertised"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    assert_eq!(advertised, TOPICS, "the live channels are the file's");
    assert_eq!(session["unknown_subscription"], 0);
}

/// The per-tick topics of a one-vehicle log, protobuf (the others are JSON).
const PROTOBUF_TOPICS: [&str; 6] = [
    "/quadsim/state",
    "/quadsim/reference",
    "/quadsim/command",
    "/quadsim/tracking_error",
    "/quadsim/cycle",
    "/tf",
];

/// A topic of a session: every message decoded against its advertised schema (JSON schema,
/// or protobuf descriptor set for the per-tick and the fleet topics).
fn decoded<'a>(session: &'a Value, topic: &str) -> &'a Value {
    let t = &session["topics"][topic];
    let n = t["messages"].as_u64().unwrap_or(0);
    let protobuf = PROTOBUF_TOPICS.contains(&topic) || topic.starts_with("/quadsim/fleet/");
    let (message, schema) = if protobuf {
        ("protobuf", "protobuf")
    } else {
        ("json", "jsonschema")
    };
    assert_eq!(t["schema_encoding"], schema, "{topic}: {t}");
    assert_eq!(t["encoding"], message, "{topic}: {t}");
    assert_eq!(
        t["decoded"].as_u64(),
        Some(n),
        "{topic}: every message decodes against its schema: {}",
        t["invalid"]
    );
    t
}

/// The states of a session: at least 95 % of the window's states at `rate_hz`, in order, each
/// `every`-th sample.
fn check_states(session: &Value, rate_hz: f64, every: u64) {
    let state = decoded(session, "/quadsim/state");
    assert_eq!(state["schema_name"], "quadsim.VehicleState");
    let window = session["window_s"].as_f64().unwrap();
    let n = state["messages"].as_u64().unwrap() as f64;
    // The window's states are those the server's clock (the `time` messages: simulated time,
    // sent in the same stream as the messages) passed during the window. Not the wall clock's:
    // the plant's simulated time falls behind it by what its late wake-ups cost (slips; 8-20 %
    // of the wall time in 10 s runs on a quiet machine of this kind, 2026-12-16, where a CI
    // run got 214 states in a 2.50 s window at 100 Hz, every one of the 2.13 s it simulated).
    let simulated = simulated_s(session, "/quadsim/state");
    assert!(
        simulated >= 0.5 * window,
        "the run simulated {simulated:.2} s of the {window:.2} s window"
    );
    let expected = simulated * rate_hz;
    assert!(
        n >= 0.95 * expected,
        "{n} states in a {window:.2} s window that simulated {simulated:.2} s, expected {expected:.0} (95 %: {:.0}): {state}",
        0.95 * expected
    );
    let (first, last) = (
        state["first_seq"].as_u64().unwrap(),
        state["last_seq"].as_u64().unwrap(),
    );
    assert_eq!(first % every, 0, "decimated by sequence number: {state}");
    let span = (last - first) / every + 1;
    let distinct = state["distinct_seqs"].as_u64().unwrap();
    assert!(
        distinct as f64 >= 0.95 * span as f64,
        "{distinct} distinct states of {span} between seq {first} and {last}"
    );
    assert_eq!(state["in_order"], true);
    assert_eq!(state["seq_steps"][0].as_u64(), Some(every), "{state}");
    // They arrive at their rate, as the simulation makes them (not in one burst at the end).
    let rate = state["rate_hz"].as_f64().unwrap() * window / simulated;
    assert!(
        (0.9 * rate_hz..1.1 * rate_hz).contains(&rate),
        "states arrive at {rate:.1} Hz of simulated time, sent at {rate_hz} Hz"
    );
    // The transform of each state travels with it.
    let tf = decoded(session, "/tf");
    assert_eq!(tf["schema_name"], "foxglove.FrameTransform");
    let tf_n = tf["messages"].as_u64().unwrap() as f64;
    assert!(
        tf_n >= 0.95 * expected,
        "{tf_n} transforms, expected {expected:.0}"
    );
    assert!(session["time_messages"].as_u64().unwrap() > 0, "the clock");
}

/// Simulated seconds between a topic's first message in the window and the server's clock at
/// the window's end (see `check_states`).
fn simulated_s(session: &Value, topic: &str) -> f64 {
    let first = session["topics"][topic]["first_log_time"]
        .as_u64()
        .unwrap_or_else(|| panic!("{topic}: no message in the window: {session}"));
    let end = session["server_time_end_ns"]
        .as_u64()
        .unwrap_or_else(|| panic!("the server's clock reached the client: {session}"));
    end.saturating_sub(first) as f64 * 1e-9
}

/// The scene, written before the client came, reached it.
fn check_scene(session: &Value) {
    for topic in [
        "/quadsim/run",
        "/quadsim/scene",
        "/scene/trees",
        "/scene/path",
    ] {
        let t = decoded(session, topic);
        assert!(
            t["messages"].as_u64().unwrap() >= 1,
            "{topic} reaches a client that connects late: {t}"
        );
        assert_eq!(t["first_log_time"], 0, "{topic}");
    }
}

/// The run ended well and flight.mcap holds every message.
fn check_run(out: &std::path::Path, o: &std::process::Output, seconds: u64) -> Value {
    assert!(o.status.success(), "{}", describe(o));
    let rec = report(out, "recorder");
    assert_eq!(rec["outcome"], "end of run", "{rec}");
    let ticks = seconds * 1000;
    assert_eq!(num(&rec, "/messages/missing"), 0, "{rec}");
    assert!(num(&rec, "/messages/states") >= ticks, "{rec}");
    assert!(num(&rec, "/messages/commands") >= ticks, "{rec}");
    let check = quadsim("log")
        .args(["check", "--mcap", out.join("flight.mcap").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(check.status.success(), "{}", describe(&check));
    let text = String::from_utf8_lossy(&check.stdout);
    let line = text
        .lines()
        .find(|l| l.starts_with("completeness /quadsim/state: "))
        .unwrap_or_else(|| panic!("no state completeness:\n{text}"));
    assert!(line.ends_with(", 0 missing"), "{line}");
    // The run's summary shows the live view and what it dropped, apart from the logs.
    let text = describe(o);
    assert!(text.contains("live view ws://127.0.0.1:"), "{text}");
    assert!(text.contains("logs: complete"), "{text}");
    rec["live"].clone()
}

#[test]
fn a_late_client_gets_every_state_at_1_khz_and_a_client_that_stops_reading_stalls_nothing() {
    let out = fresh_dir("live-full");
    let prefix = unique_prefix("livef");
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let url = format!("ws://{addr}");
    let run = launch_in_background(
        &out,
        &prefix,
        &["--duration", "10", "--live", &addr, "--live-every", "1"],
    );
    // The slow client first: it subscribes to everything, then never reads.
    let slow = client(&[
        "stall",
        "--url",
        &url,
        "--resume-after",
        "7",
        "--seconds",
        "30",
    ]);
    // The watcher comes once the flight is under way.
    std::thread::sleep(Duration::from_secs(2));
    let watcher = client(&[
        "watch",
        "--url",
        &url,
        "--topics",
        "/quadsim/state,/tf,/quadsim/run,/quadsim/scene,/scene/trees,/scene/path",
        "--seconds",
        "4",
        "--window-from",
        "/quadsim/state",
    ]);
    let watched = client_report(watcher, Duration::from_secs(40));
    let o = run.join().expect("launch thread");
    let watched = reported(watched, &o);
    let stalled = reported(client_report(slow, Duration::from_secs(40)), &o);
    eprintln!("slow client: {stalled}");
    assert!(stalled["subscribed"].as_u64().unwrap() >= 11, "{stalled}");
    // The slow client was neither waited for nor cut off: once it reads again it gets the
    // latest states to the end of the run, and what it could not take was dropped for it
    // alone (its states have gaps; the file and the watcher have every one).
    let (first, last) = (num(&stalled, "/first_seq"), num(&stalled, "/last_seq"));
    assert!(
        last >= 9_500,
        "the slow client reads the run's last states: {stalled}"
    );
    // What it could not take was dropped for it alone, if anything: since the per-tick topics
    // are protobuf (a third of their JSON bytes: 6.5 MB of states in 40 s, 18.9 MB as JSON), the SDK's queue and the socket's
    // buffers may hold all of a 7 s stall (a run of 2026-12-24: 9404 states of 9404, seq
    // 597..=10000). The run not waiting for it is `check_run`'s: every state in the file.
    assert!(
        num(&stalled, "/distinct_states") <= last - first + 1,
        "the slow client got each state once at most: {stalled}"
    );

    let live = check_run(&out, &o, 10);
    let session = &watched["sessions"][0];
    check_handshake(session);
    check_states(session, 1000.0, 1);
    check_scene(session);
    check_layout(session, false);
    assert_eq!(live["every"], 1);
    assert!(num(&live, "/connections") >= 2, "{live}");
    // The recorder sent the watcher's and the slow client's subscriptions (what the SDK then
    // dropped for the slow client is its own queue's).
    assert!(
        num(&live, "/topics/~1quadsim~1state/queued") >= 4000,
        "{live}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_client_that_leaves_and_comes_back_sees_the_scene_again_and_every_topic_at_100_hz() {
    let out = fresh_dir("live-again");
    let prefix = unique_prefix("livea");
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let url = format!("ws://{addr}");
    let run = launch_in_background(&out, &prefix, &["--duration", "10", "--live", &addr]);
    std::thread::sleep(Duration::from_secs(1));
    let watcher = client(&[
        "watch",
        "--url",
        &url,
        "--topics",
        "all",
        "--seconds",
        "2.5",
        "--sessions",
        "2",
        "--pause",
        "1",
        "--window-from",
        "/quadsim/state",
    ]);
    let watched = client_report(watcher, Duration::from_secs(40));
    let o = run.join().expect("launch thread");
    let watched = reported(watched, &o);
    let live = check_run(&out, &o, 10);
    assert_eq!(live["every"], 10);
    assert_eq!(num(&live, "/connections"), 2, "{live}");
    let sessions = watched["sessions"].as_array().unwrap();
    assert_eq!(sessions.len(), 2);
    for session in sessions {
        check_handshake(session);
        check_states(session, 100.0, 10);
        check_scene(session);
        // Every topic's messages decode against their schemas; the per-tick ones at 100 Hz.
        for topic in TOPICS {
            decoded(session, topic);
        }
        for topic in [
            "/quadsim/command",
            "/quadsim/cycle",
            "/quadsim/tracking_error",
        ] {
            let t = &session["topics"][topic];
            let n = t["messages"].as_u64().unwrap() as f64;
            let window = simulated_s(session, topic);
            assert!(
                n >= 0.9 * window * 100.0,
                "{topic}: {n} in {window:.2} s simulated"
            );
        }
        let references = &session["topics"]["/quadsim/reference"];
        assert!(references["messages"].as_u64().unwrap() > 0, "{references}");
        assert_eq!(
            references["seq_steps"][0].as_u64(),
            Some(10),
            "{references}"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_fleet_is_served_live_with_its_scene_and_every_vehicle_in_protobuf() {
    let out = fresh_dir("live-fleet");
    let prefix = unique_prefix("livefl");
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let url = format!("ws://{addr}");
    let run = launch_in_background(
        &out,
        &prefix,
        &["--duration", "5", "--vehicles", "4", "--live", &addr],
    );
    std::thread::sleep(Duration::from_secs(1));
    let watcher = client(&[
        "watch",
        "--url",
        &url,
        "--topics",
        "all",
        "--seconds",
        "2",
        "--window-from",
        "/quadsim/fleet/state",
    ]);
    let watched = client_report(watcher, Duration::from_secs(40));
    let o = run.join().expect("launch thread");
    let watched = reported(watched, &o);
    assert!(o.status.success(), "{}", describe(&o));
    let rec = report(&out, "recorder");
    assert_eq!(num(&rec, "/messages/missing"), 0, "{rec}");
    let session = &watched["sessions"][0];
    let advertised = session["advertised"].to_string();
    for topic in [
        "/quadsim/fleet/state",
        "/quadsim/fleet/command",
        "/quadsim/fleet/cycle",
        "/scene/fleet",
    ] {
        assert!(advertised.contains(topic), "{topic}: {advertised}");
    }
    check_scene(session);
    check_layout(session, true);
    for topic in [
        "/quadsim/fleet/state",
        "/quadsim/fleet/command",
        "/quadsim/fleet/cycle",
    ] {
        let t = &session["topics"][topic];
        assert_eq!(t["schema_encoding"], "protobuf", "{topic}: {t}");
        let n = t["messages"].as_u64().unwrap();
        assert_eq!(t["decoded"].as_u64(), Some(n), "{topic}: {}", t["invalid"]);
        let window = simulated_s(session, topic);
        assert!(
            n as f64 >= 0.9 * window * 100.0,
            "{topic}: {n} in {window:.2} s simulated"
        );
        assert_eq!(t["seq_steps"][0].as_u64(), Some(10), "{topic}: {t}");
        assert_eq!(
            t["vehicles"],
            serde_json::json!([0, 1, 2, 3]),
            "{topic}: every vehicle, vehicle 0 first of all"
        );
    }
    let scene = decoded(session, "/scene/fleet");
    assert!(scene["messages"].as_u64().unwrap() >= 20, "{scene}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_live_options_are_refused_naming_the_value_and_what_is_valid() {
    for (args, says) in [
        (
            &["--live", "localhost:8765"][..],
            "'localhost:8765' is not an address IP:PORT",
        ),
        (
            &["--live", "127.0.0.1"][..],
            "'127.0.0.1' is not an address IP:PORT",
        ),
        (
            &["--live-every", "0"][..],
            "'0' is not a whole number of ticks >= 1",
        ),
        (
            &["--live", "--no-record"][..],
            "--live needs the flight recorder",
        ),
    ] {
        // Refused before anything starts: no lock needed.
        let o = launch_unlocked(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", describe(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
    }
    let help = launch_unlocked(&["--help"]);
    let text = String::from_utf8_lossy(&help.stdout);
    assert!(
        text.contains("--live [<ADDR>]") && text.contains("--live-every <N>"),
        "{text}"
    );
    // The recorder refuses a bad address itself, naming it.
    let out = fresh_dir("live-bad");
    let o = Command::new(bin("quadsim-recorder"))
        .args(["--live", "nowhere", "--prefix", &unique_prefix("livebad")])
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&out);
    assert!(!o.status.success(), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--live 'nowhere' is not an address"), "{err}");
    // A port another program listens on: the recorder fails before it is ready, naming it.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let out = fresh_dir("live-taken");
    let o = Command::new(bin("quadsim-recorder"))
        .args(["--live", &addr, "--prefix", &unique_prefix("livetaken")])
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&out);
    assert!(!o.status.success(), "{}", describe(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("the live view could not listen on {addr}")),
        "{err}"
    );
}
