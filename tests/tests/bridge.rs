//! The loop across two hosts: the controller in another network namespace than the plant,
//! planner and recorder, each namespace a host with its own iceoryx2 prefix, linked only by
//! two quadsim-bridge processes over Zenoh on a veth pair (10.77.0.1 <-> 10.77.0.2, multicast
//! scouting off). Every test makes its namespaces and removes them, also when it fails.
//!
//! Needs root (ip netns); run by tests/run.sh as root.

use serde_json::Value;
use shared_types::CONTRACT_VERSION;
use std::path::Path;
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};
use tests::*;

static HOSTS: AtomicU32 = AtomicU32::new(0);

/// Two network namespaces joined by a veth pair: "host A" at 10.77.0.1, "host B" at 10.77.0.2.
/// Dropping it deletes both (and with them the veth pair).
struct Hosts {
    a: String,
    b: String,
}

fn ip(args: &[&str]) {
    let o = Command::new("ip").args(args).output().expect("ip runs");
    assert!(
        o.status.success(),
        "ip {}: {}",
        args.join(" "),
        describe(&o)
    );
}

impl Hosts {
    fn new() -> Self {
        let n = HOSTS.fetch_add(1, Ordering::SeqCst);
        let tag = format!("{}{n}", std::process::id() % 100_000);
        let hosts = Hosts {
            a: format!("qbA{tag}"),
            b: format!("qbB{tag}"),
        };
        let (va, vb) = (format!("qa{tag}"), format!("qb{tag}"));
        ip(&["netns", "add", &hosts.a]);
        ip(&["netns", "add", &hosts.b]);
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb]);
        ip(&["link", "set", &va, "netns", &hosts.a]);
        ip(&["link", "set", &vb, "netns", &hosts.b]);
        ip(&["-n", &hosts.a, "addr", "add", "10.77.0.1/24", "dev", &va]);
        ip(&["-n", &hosts.b, "addr", "add", "10.77.0.2/24", "dev", &vb]);
        for (ns, dev) in [(&hosts.a, &va), (&hosts.b, &vb)] {
            ip(&["-n", ns, "link", "set", dev, "up"]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        hosts
    }

    /// launch.sh in host A with the controller in host B, under the machine lock.
    fn launch(&self, out: &Path, args: &[&str]) -> Output {
        let remote = format!("ip netns exec {}", self.b);
        self.launch_with(out, &["--remote-controller", &remote], args)
    }

    /// launch.sh in host A with `placement` (the --remote* options) and `args`, under the
    /// machine lock.
    fn launch_with(&self, out: &Path, placement: &[&str], args: &[&str]) -> Output {
        let _lock = machine_lock();
        self.command(out, placement, args)
            .output()
            .expect("launch.sh runs")
    }

    /// The launch.sh command line in host A (prefixes of this test, the veth's endpoints).
    fn command(&self, out: &Path, placement: &[&str], args: &[&str]) -> Command {
        let prefix = unique_prefix("bra");
        let remote_prefix = unique_prefix("brb");
        let out = out.to_str().expect("UTF-8 test folders");
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.a])
            .arg(root().join("launch.sh"))
            .args(["--no-build", "--out", out, "--prefix", &prefix])
            .args(placement)
            .args(["--remote-prefix", &remote_prefix])
            .args(["--bridge-listen", "tcp/10.77.0.1:7447"])
            .args(["--bridge-connect", "tcp/10.77.0.1:7447"])
            .args(args)
            .current_dir(root());
        c
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for ns in [&self.a, &self.b] {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

fn service<'a>(bridge: &'a Value, name: &str) -> &'a Value {
    bridge
        .pointer(&format!("/services/{name}/counts"))
        .unwrap_or_else(|| panic!("{name} missing in {bridge}"))
}

fn count(v: &Value, key: &str) -> u64 {
    v[key]
        .as_u64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

#[test]
fn lockstep_through_the_bridge_equals_the_in_process_run_bit_for_bit() {
    let hosts = Hosts::new();
    let out = fresh_dir("bridge-lockstep40");
    let o = hosts.launch(&out, &["--lockstep"]);
    assert!(o.status.success(), "{}", describe(&o));
    let multi = std::fs::read(out.join("trajectory.csv")).unwrap();
    assert!(
        multi == in_process_csv(40.0),
        "the lockstep trajectory through the bridge differs from the in-process one"
    );
    let plant = report(&out, "plant");
    assert_eq!(num(&plant, "/ticks"), 40_000);
    assert_eq!(num(&plant, "/misses"), 0);
    // The bridge was the path: every state and command crossed it, none was lost.
    let a = report(&out, "bridge-plant-host");
    let b = report(&out, "bridge-remote-host");
    assert_eq!(num(&a, "/lost_frames") + num(&b, "/lost_frames"), 0);
    let states_out = count(service(&a, "state"), "sent");
    assert!(states_out >= 40_000, "{a}");
    assert_eq!(count(service(&b, "state"), "forwarded"), states_out);
    assert_eq!(
        count(service(&a, "command"), "forwarded"),
        count(service(&b, "command"), "sent")
    );
    let controller = report(&out, "controller");
    assert_eq!(
        count(service(&b, "command"), "received"),
        num(&controller, "/commands_sent")
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_remote_planner_and_recorder_fly_the_lockstep_run_bit_for_bit_and_log_all_of_it() {
    // Host B runs the planner and the recorder, host A the plant and the controller: the
    // references cross one way, every state, command, reference and cycle report to the
    // recorder the other.
    let hosts = Hosts::new();
    let out = fresh_dir("bridge-remote-planner");
    let remote = format!("ip netns exec {}", hosts.b);
    let o = hosts.launch_with(
        &out,
        &["--remote", "planner,recorder", "--remote-host", &remote],
        &["--lockstep", "--duration", "10"],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let multi = std::fs::read(out.join("trajectory.csv")).unwrap();
    assert!(
        multi == in_process_csv(10.0),
        "the lockstep trajectory with the planner on another host differs from the in-process one"
    );
    let a = report(&out, "bridge-plant-host");
    let b = report(&out, "bridge-remote-host");
    assert_eq!(num(&a, "/lost_frames") + num(&b, "/lost_frames"), 0);
    for (service_name, exported, imported) in [
        ("reference", &b, &a),
        ("state", &a, &b),
        ("command", &a, &b),
        ("cycle", &a, &b),
    ] {
        let (out_counts, in_counts) = (
            service(exported, service_name),
            service(imported, service_name),
        );
        assert_eq!(
            count(out_counts, "sent"),
            count(in_counts, "forwarded"),
            "{service_name}: {exported} {imported}"
        );
    }
    // A reference burst travels packed: fewer frames than references.
    let references = service(&b, "reference");
    assert!(
        count(references, "sent") < count(references, "received"),
        "{references}"
    );
    assert_eq!(
        count(service(&a, "reference"), "samples"),
        count(references, "received")
    );
    // The remote recorder logged every sample of the run, as `quadsim log check` verifies.
    let check = quadsim("log")
        .args(["check", "--mcap"])
        .arg(out.join("flight.mcap"))
        .output()
        .expect("quadsim log runs");
    assert!(check.status.success(), "{}", describe(&check));
    let recorder = report(&out, "recorder");
    assert_eq!(num(&recorder, "/messages/missing"), 0, "{recorder}");
    assert_eq!(num(&recorder, "/messages/states"), 10_001, "{recorder}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_fleet_of_eight_in_lockstep_through_the_bridge_equals_the_in_process_fleet() {
    // Every sample carries the 8 vehicles, one entry each, as one frame.
    let hosts = Hosts::new();
    let out = fresh_dir("bridge-fleet8");
    let o = hosts.launch(
        &out,
        &[
            "--lockstep",
            "--vehicles",
            "8",
            "--duration",
            "5",
            "--no-record",
        ],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let sim = out.join("sim");
    let s = quadsim("sim")
        .args(["--vehicles", "8", "--duration", "5", "--out"])
        .arg(&sim)
        .output()
        .expect("quadsim sim runs");
    assert!(s.status.success(), "{}", describe(&s));
    let multi = std::fs::read(out.join("trajectory.parquet")).unwrap();
    assert!(
        multi == std::fs::read(sim.join("trajectory.parquet")).unwrap(),
        "the lockstep fleet through the bridge differs from the in-process one"
    );
    let a = report(&out, "bridge-plant-host");
    let b = report(&out, "bridge-remote-host");
    assert_eq!(num(&a, "/lost_frames") + num(&b, "/lost_frames"), 0);
    assert_eq!(
        count(service(&a, "state"), "sent"),
        count(service(&b, "state"), "forwarded")
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn launch_prints_the_other_host_s_commands_and_flies_once_they_run() {
    // --remote-host print: launch.sh prints the commands for the other host and waits; the
    // test runs them in host B as a person would on the other computer.
    use std::io::BufRead;
    let hosts = Hosts::new();
    let out = fresh_dir("bridge-print");
    let _lock = machine_lock();
    let mut launch = hosts
        .command(
            &out,
            &["--remote", "controller,planner", "--remote-host", "print"],
            &["--lockstep", "--duration", "5", "--no-record"],
        )
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("launch.sh runs");
    let mut err = std::io::BufReader::new(launch.stderr.take().unwrap());
    let mut printed = Vec::new();
    let mut seen = String::new();
    let mut line = String::new();
    loop {
        line.clear();
        let n = err.read_line(&mut line).unwrap();
        assert!(
            n > 0,
            "launch.sh ended before printing the commands:\n{seen}"
        );
        seen.push_str(&line);
        if line.starts_with("quadsim run: waiting for them") {
            break;
        }
        if let Some(command) = line.strip_prefix("  ") {
            printed.push(command.trim().trim_end_matches('&').trim().to_string());
        }
    }
    assert_eq!(printed.len(), 3, "bridge, planner, controller:\n{seen}");
    assert!(
        printed[0].contains("quadsim-bridge") && printed[0].contains("--here controller,planner"),
        "{seen}"
    );
    assert!(
        printed[1].contains("planner-proc") && printed[2].contains("controller-proc"),
        "{seen}"
    );
    // Each printed line is pasted into a shell on the other host, as a person would.
    let mut others: Vec<std::process::Child> = printed
        .iter()
        .map(|c| {
            Command::new("ip")
                .args(["netns", "exec", &hosts.b, "sh", "-c"])
                .arg(format!("exec {c}"))
                .current_dir(root())
                .stderr(std::process::Stdio::null())
                .spawn()
                .expect("the printed command runs")
        })
        .collect();
    let mut rest = String::new();
    use std::io::Read;
    err.read_to_string(&mut rest).unwrap();
    let status = launch.wait().unwrap();
    let codes: Vec<_> = others
        .iter_mut()
        .map(|c| c.wait().unwrap().code())
        .collect();
    assert!(status.success(), "{seen}{rest}");
    assert_eq!(
        codes,
        vec![Some(0); 3],
        "the other host's processes:\n{seen}{rest}"
    );
    let multi = std::fs::read(out.join("trajectory.csv")).unwrap();
    assert!(
        multi == in_process_csv(5.0),
        "the printed setup's trajectory differs from the in-process one"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn real_time_with_the_controller_on_another_host_accounts_for_every_sample() {
    let hosts = Hosts::new();
    let out = fresh_dir("bridge-realtime30");
    let o = hosts.launch(&out, &["--duration", "30"]);
    assert!(o.status.success(), "{}", describe(&o));
    let plant = report(&out, "plant");
    let controller = report(&out, "controller");
    let a = report(&out, "bridge-plant-host");
    let b = report(&out, "bridge-remote-host");
    assert_eq!(num(&plant, "/ticks"), 30_000);
    let d = &plant["deadlines"];
    assert_eq!(
        num(d, "/deadlines"),
        num(d, "/on_time") + num(&plant, "/misses"),
        "{d}"
    );
    // States: the plant's, through host A's exporter, into host B.
    let (state_a, state_b) = (service(&a, "state"), service(&b, "state"));
    assert_eq!(count(state_a, "subscriber_gaps"), 0, "{a}");
    assert_eq!(count(state_a, "received"), count(state_a, "sent"));
    assert_eq!(
        count(state_a, "sent"),
        count(state_b, "forwarded") + count(state_b, "lost"),
        "{b}"
    );
    assert!(count(state_a, "sent") >= 30_000);
    // Commands: the controller's, through host B's exporter, into host A.
    let (command_b, command_a) = (service(&b, "command"), service(&a, "command"));
    assert_eq!(
        count(command_b, "received"),
        num(&controller, "/commands_sent")
    );
    assert_eq!(
        count(command_b, "sent"),
        count(command_a, "forwarded") + count(command_a, "lost")
    );
    assert_eq!(num(&a, "/lost_frames") + num(&b, "/lost_frames"), 0);
    // The summary has the link's column.
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary.pointer("/misses/link").is_some(), "{summary}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn two_ms_of_link_delay_hands_the_vehicle_to_the_failsafe_and_back() {
    let hosts = Hosts::new();
    let out = fresh_dir("bridge-delay");
    // Commands of simulated seconds [3, 4) are 2 ms late on host A.
    let o = hosts.launch(
        &out,
        &[
            "--duration",
            "6",
            "--no-record",
            "--bridge-arg",
            "--delay-us=2000",
            "--bridge-arg",
            "--delay-from=3",
            "--bridge-arg",
            "--delay-until=4",
        ],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let plant = report(&out, "plant");
    let d = &plant["deadlines"];
    let transitions = plant
        .pointer("/failsafe/transitions")
        .and_then(Value::as_array)
        .expect("transitions");
    let tick = |t: &Value| t["tick"].as_u64().unwrap();
    // In the failsafe within 3 cycles of the delay's start (tick 3000): entered at or before
    // tick 3003 and not handed back before it (this busy machine may have tripped it earlier).
    let last_before = transitions
        .iter()
        .rev()
        .find(|t| tick(t) <= 3003)
        .unwrap_or_else(|| panic!("no failsafe by tick 3003: {transitions:?}"));
    assert!(
        last_before["entered"] == true,
        "not in the failsafe at tick 3003: {transitions:?}"
    );
    // Control comes back once the delay ends (tick 4000).
    let back = transitions
        .iter()
        .find(|t| t["entered"] == false && tick(t) >= 4000)
        .unwrap_or_else(|| panic!("control never came back: {transitions:?}"));
    assert!(
        tick(back) < 5000,
        "control came back at tick {}",
        tick(back)
    );
    // The delayed ticks are the link's: nearly all of the 1000 (were they counted as the
    // controller's absence, as the failsafe flies, there would be a few hundred at most). The
    // other 5000 ticks add the bridged loop's own late commands, link misses too: 16-190 in ten
    // runs on a quiet machine of this kind (2026-12-16; round trip p50 450-520 us, p99
    // 610-960 us through two bridges, issue 15), 0-10 on a busy one.
    let link = num(d, "/link_misses");
    assert!((990..=1300).contains(&link), "link misses {link}: {d}");
    let a = report(&out, "bridge-plant-host");
    assert!(count(service(&a, "command"), "delayed") >= 990, "{a}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn one_percent_of_link_loss_is_counted_and_nothing_crashes() {
    let hosts = Hosts::new();
    let out = fresh_dir("bridge-loss");
    let o = hosts.launch(
        &out,
        &[
            "--duration",
            "5",
            "--no-record",
            "--bridge-arg",
            "--loss=0.01",
            "--bridge-arg",
            "--loss-on=state",
            "--remote-bridge-arg",
            "--loss=0.01",
            "--remote-bridge-arg",
            "--loss-on=command",
        ],
    );
    // Exit status 3: frames were lost on the link (counted).
    assert_eq!(o.status.code(), Some(3), "{}", describe(&o));
    let plant = report(&out, "plant");
    assert_eq!(plant["outcome"], "completed", "{plant}");
    let controller = report(&out, "controller");
    assert_eq!(controller["outcome"], "end of run", "{controller}");
    let a = report(&out, "bridge-plant-host");
    let b = report(&out, "bridge-remote-host");
    let states_dropped = count(service(&a, "state"), "injected_losses");
    let commands_dropped = count(service(&b, "command"), "injected_losses");
    assert!((15..=90).contains(&states_dropped), "{a}");
    assert!((15..=90).contains(&commands_dropped), "{b}");
    // Each side counts what the other dropped.
    assert_eq!(count(service(&b, "state"), "lost"), states_dropped, "{b}");
    assert_eq!(
        count(service(&a, "command"), "lost"),
        commands_dropped,
        "{a}"
    );
    assert!(num(&controller, "/state_gaps") >= 1, "{controller}");
    // Every lost command (and every unanswered lost state) is a miss of the plant.
    assert!(
        num(&plant, "/misses") >= commands_dropped,
        "{}",
        plant["deadlines"]
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_bridge_of_another_contract_is_refused_naming_both_versions() {
    // Two bridges on the loopback of one fresh namespace: no run, only the hello.
    let hosts = Hosts::new();
    let out = fresh_dir("bridge-contract");
    let o = out.to_str().unwrap();
    let bridge = bin("quadsim-bridge");
    let spawn = |here: &str, prefix: &str, extra: &[&str]| {
        Command::new("ip")
            .args(["netns", "exec", &hosts.a])
            .arg(&bridge)
            .args([
                "--here", here, "--prefix", prefix, "--run", "contract", "--out", o,
            ])
            .args(["--peer-timeout", "10"])
            .args(extra)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("quadsim-bridge runs")
    };
    let mut plant_side = spawn(
        "plant,planner",
        &unique_prefix("bca"),
        &["--listen", "tcp/127.0.0.1:7448"],
    );
    let mut remote = spawn(
        "controller",
        &unique_prefix("bcb"),
        &[
            "--connect",
            "tcp/127.0.0.1:7448",
            "--contract-version",
            "99",
        ],
    );
    let (code, err) = wait_exit(&mut remote, std::time::Duration::from_secs(20));
    let (code_a, err_a) = wait_exit(&mut plant_side, std::time::Duration::from_secs(20));
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains(&format!(
            "the peer bridge has contract v{CONTRACT_VERSION}, this one v99"
        )),
        "{err}"
    );
    assert_eq!(code_a, Some(1), "{err_a}");
    assert!(
        err_a.contains(&format!(
            "the peer bridge has contract v99, this one v{CONTRACT_VERSION}"
        )),
        "{err_a}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
