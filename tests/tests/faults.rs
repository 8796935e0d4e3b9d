//! Faults and bad input: a killed or restarted peer, poisoned samples, mismatched builds.
//! The vehicle and the log must survive what a user or a peer process can do.

use std::process::{Child, Command, Stdio};
use std::thread;
use std::time::{Duration, Instant};
use tests::*;

fn seed() -> u64 {
    std::env::var("QUADSIM_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        })
}

fn check_log_reads(out: &std::path::Path) -> String {
    let o = quadsim("log")
        .args(["check", "--mcap", out.join("flight.mcap").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the flight log must read: {}",
        describe(&o)
    );
    String::from_utf8_lossy(&o.stdout).to_string()
}

/// kill -9 of `victim` at a random moment of a real-time run; the launch script restarts it.
fn kill_and_restart(
    victim: &str,
    trial: usize,
    rng: &mut Rng,
) -> (serde_json::Value, std::path::PathBuf, f64) {
    let out = fresh_dir(&format!("kill-{victim}-{trial}"));
    let prefix = unique_prefix(&format!("k{}{trial}", &victim[..2]));
    let at = 1.0 + 2.5 * rng.next_f64();
    let run = launch_in_background(&out, &prefix, &["--duration", "7"]);
    let pattern = format!("{victim}-proc.*--prefix {prefix}");
    let pid = wait_pid(&format!("plant-proc.*--prefix {prefix}"));
    let _ = pid;
    let victim_pid = wait_pid(&pattern);
    thread::sleep(Duration::from_secs_f64(at));
    signal(victim_pid, "-KILL");
    let o = run.join().unwrap();
    assert!(
        o.status.success(),
        "{victim} killed at +{at:.2} s: the run must recover\n{}",
        describe(&o)
    );
    (report(&out, "plant"), out, at)
}

#[test]
fn killing_the_controller_trips_the_failsafe_within_3_cycles_and_a_restart_takes_over() {
    let s = seed();
    let mut rng = Rng(s);
    for trial in 0..5 {
        let (plant, out, at) = kill_and_restart("controller", trial, &mut rng);
        let ctx = format!("seed {s}, trial {trial}, kill at +{at:.2} s");
        let fs = &plant["failsafe"];
        let t = &fs["transitions"];
        assert_eq!(fs["trips"], 1, "{ctx}: {fs}");
        assert_eq!(fs["hand_backs"], 1, "{ctx}: {fs}");
        let entered = num(t, "/0/tick");
        let last_timely = num(t, "/0/last_timely_tick");
        assert!(
            entered - last_timely <= 3,
            "{ctx}: failsafe {entered} after last good command {last_timely}"
        );
        assert!(
            plant["max_touchdown_speed"].as_f64().unwrap() <= 1.0,
            "{ctx}: {plant}"
        );
        // After the hand-back, tracking is within 10 cm in 2 s and stays there.
        let back = num(t, "/1/tick") as usize;
        let rows = csv_rows(&out.join("trajectory.csv"));
        let worst = rows[back + 2000..]
            .iter()
            .map(|r| position_error(r))
            .fold(0.0, f64::max);
        assert!(
            worst < 0.10,
            "{ctx}: error {worst:.3} m 2 s after the hand-back at tick {back}"
        );
        let log = check_log_reads(&out);
        assert!(log.contains("finished true"), "{ctx}: {log}");
    }
}

#[test]
fn killing_the_planner_holds_the_reference_and_a_restart_resumes_tracking() {
    let s = seed() ^ 0x5151;
    let mut rng = Rng(s);
    for trial in 0..5 {
        let (plant, out, at) = kill_and_restart("planner", trial, &mut rng);
        let ctx = format!("seed {s}, trial {trial}, kill at +{at:.2} s");
        assert_eq!(plant["outcome"], "completed", "{ctx}");
        assert_eq!(
            num(&plant, "/failsafe/trips"),
            0,
            "{ctx}: the controller kept flying"
        );
        let rows = csv_rows(&out.join("trajectory.csv"));
        let kill_tick = (at * 1000.0) as usize;
        let worst = rows[kill_tick + 2500..]
            .iter()
            .map(|r| position_error(r))
            .fold(0.0, f64::max);
        assert!(
            worst < 0.10,
            "{ctx}: error {worst:.3} m after the planner restart"
        );
        check_log_reads(&out);
    }
}

#[test]
fn without_a_planner_the_controller_hovers_at_the_last_reference() {
    let out = fresh_dir("planner-gone");
    let prefix = unique_prefix("pg");
    let run = launch_in_background(&out, &prefix, &["--duration", "5", "--restarts", "0"]);
    let pid = wait_pid(&format!("planner-proc.*--prefix {prefix}"));
    wait_pid(&format!("plant-proc.*--prefix {prefix}"));
    thread::sleep(Duration::from_millis(1500));
    signal(pid, "-KILL");
    let _ = run.join().unwrap();
    let ctrl = report(&out, "controller");
    assert!(num(&ctrl, "/held_references") > 1000, "{ctrl}");
    let log = std::fs::read_to_string(out.join("controller.log")).unwrap();
    assert!(log.contains("the planner is gone"), "{log}");
    // Hovering: the last 1.5 s of the flight stay where the reference stopped.
    let rows = csv_rows(&out.join("trajectory.csv"));
    let last = rows.last().unwrap();
    let held = &rows[rows.len() - 1500];
    assert_eq!(last[7..10], held[7..10], "the held reference does not move");
    assert!(
        position_error(last) < 0.10,
        "hovering at the held reference: {last:?}"
    );
}

fn spawn(name: &str, args: &[&str]) -> Child {
    Command::new(bin(name))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn killing_the_plant_ends_controller_and_planner_cleanly_and_leaves_the_log() {
    let out = fresh_dir("plant-gone");
    let prefix = unique_prefix("kp");
    let o = out.to_str().unwrap();
    let common = ["--prefix", prefix.as_str(), "--out", o, "--duration", "30"];
    let mut planner = spawn("planner-proc", &common);
    let mut recorder = spawn("quadsim-recorder", &common);
    thread::sleep(Duration::from_millis(300));
    let mut controller = spawn("controller-proc", &common);
    let mut plant = spawn("plant-proc", &common);
    thread::sleep(Duration::from_millis(2000));
    plant.kill().unwrap(); // SIGKILL
    let _ = plant.wait();
    let killed = Instant::now();
    let (code, err) = wait_exit(&mut controller, Duration::from_secs(5));
    let noticed = killed.elapsed();
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("the plant") && err.contains("is gone"),
        "{err}"
    );
    assert!(
        noticed < Duration::from_millis(1000),
        "the controller noticed after {noticed:?}"
    );
    let (code, err) = wait_exit(&mut planner, Duration::from_secs(5));
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("is gone"), "{err}");
    let (code, err) = wait_exit(&mut recorder, Duration::from_secs(15));
    assert_eq!(code, Some(0), "{err}");
    assert!(report(&out, "controller")["outcome"] == "the plant is gone");
    let log = check_log_reads(&out);
    assert!(log.contains("finished true"), "{log}");
}

#[test]
fn after_kill_9_of_everything_the_next_launch_just_works() {
    let prefix = unique_prefix("k9");
    let out = fresh_dir("k9-first");
    let run = launch_in_background(&out, &prefix, &["--duration", "10"]);
    let pids: Vec<u32> = ["plant", "controller", "planner", "quadsim-recorder"]
        .iter()
        .map(|n| {
            let pat = if n.starts_with("quadsim") {
                format!("{n}.*--prefix {prefix}")
            } else {
                format!("{n}-proc.*--prefix {prefix}")
            };
            wait_pid(&pat)
        })
        .collect();
    thread::sleep(Duration::from_millis(500));
    // All four at once (one kill(1) call), as a user's `kill -9` of the whole run would.
    let mut kill = Command::new("kill");
    kill.arg("-KILL").args(pids.iter().map(|p| p.to_string()));
    assert!(kill.status().unwrap().success());
    let _ = run.join().unwrap();
    let out2 = fresh_dir("k9-second");
    let o = launch_into(&out2, &prefix, &["--duration", "2"]);
    assert!(
        o.status.success(),
        "the next launch after kill -9 must work\n{}",
        describe(&o)
    );
}

fn run_with(name: &str, toml: &str) -> (std::path::PathBuf, std::process::Output) {
    let out = fresh_dir(name);
    let cfg = scenario_file(&out, "scenario.toml", toml);
    let prefix = unique_prefix(&name[..3]);
    let o = launch_into(
        &out,
        &prefix,
        &["--duration", "4", "--config", cfg.to_str().unwrap()],
    );
    (out, o)
}

#[test]
fn a_nan_state_is_rejected_counted_and_the_flight_goes_on() {
    let (out, o) = run_with("nan-state", "[faults.state]\nnan_at = 2000\n");
    assert!(o.status.success(), "{}", describe(&o));
    // The controller answers the vehicle's poisoned state with a NaN command (it keeps no
    // law of its own for a vehicle it cannot see), which the plant refuses: the vehicle holds
    // its last command for that one tick.
    let ctrl = report(&out, "controller");
    assert_eq!(num(&ctrl, "/vehicle_states_rejected"), 1, "{ctrl}");
    assert_eq!(num(&ctrl, "/states_rejected"), 0, "{ctrl}");
    let plant = report(&out, "plant");
    assert_eq!(num(&plant, "/deadlines/rejected_commands"), 1, "{plant}");
    assert_eq!(num(&plant, "/failsafe/trips"), 0, "{plant}");
    assert!(position_error(csv_rows(&out.join("trajectory.csv")).last().unwrap()) < 0.01);
}

#[test]
fn a_50_ms_plant_stall_is_survived_and_costs_the_controllers_loop_no_allocation() {
    // 50 ms without a state: the controller's 20 ms timeout asks its plant watchdog (a thread of
    // its own that scans iceoryx2's registry, ~27 700 allocations a scan) whether the plant is
    // alive, with one atomic load; it is, and the flight goes on. The loop thread allocates
    // nothing of its own.
    let (out, o) = run_with(
        "stall-state",
        "[faults.state]\nstall_at = 2500\nstall_ms = 50\n",
    );
    assert!(o.status.success(), "{}", describe(&o));
    let ctrl = report(&out, "controller");
    assert_eq!(
        num(&ctrl, "/state_gaps"),
        0,
        "a stall loses no state: {ctrl}"
    );
    // One allocation per iceoryx2 loan, nothing of ours.
    assert_eq!(
        num(&ctrl, "/steady_allocations"),
        num(&ctrl, "/steady_loans"),
        "{ctrl}"
    );
    // The scans run on the watchdog's thread (its malloc arena may settle by a few KiB); the
    // process's memory stays within the soak's bound.
    let (rss, start) = (
        num(&ctrl, "/rss_bytes"),
        num(&ctrl, "/rss_steady_start_bytes"),
    );
    assert!(
        rss <= start + start / 100,
        "RSS grew from {start} to {rss}: {ctrl}"
    );
    let plant = report(&out, "plant");
    assert!(plant["failure"].is_null(), "{plant}");
    assert!(position_error(csv_rows(&out.join("trajectory.csv")).last().unwrap()) < 0.01);
}

#[test]
fn a_nan_reference_is_rejected_counted_and_held_over() {
    let (out, o) = run_with("nan-ref", "[faults.reference]\nnan_at = 2500\n");
    assert!(o.status.success(), "{}", describe(&o));
    let ctrl = report(&out, "controller");
    assert_eq!(num(&ctrl, "/rejected_references"), 1, "{ctrl}");
    assert_eq!(num(&ctrl, "/held_references"), 1, "{ctrl}");
}

#[test]
fn a_nan_command_is_rejected_counted_and_the_last_good_one_kept() {
    let (out, o) = run_with("nan-cmd", "[faults.command]\nnan_at = 1500\n");
    assert!(o.status.success(), "{}", describe(&o));
    let plant = report(&out, "plant");
    assert_eq!(num(&plant, "/deadlines/rejected_commands"), 1, "{plant}");
    assert_eq!(num(&plant, "/failsafe/trips"), 0);
}

#[test]
fn dropped_commands_are_misses_and_enough_of_them_trip_the_failsafe() {
    let (out, o) = run_with(
        "drop-cmd",
        "[faults.command]\ndrop_from = 2000\ndrop_until = 2010\n",
    );
    assert!(o.status.success(), "{}", describe(&o));
    let plant = report(&out, "plant");
    assert_eq!(num(&plant, "/failsafe/trips"), 1, "{plant}");
    assert_eq!(
        num(&plant, "/failsafe/transitions/0/tick"),
        2002,
        "failsafe on the third missed tick"
    );
    assert_eq!(num(&plant, "/failsafe/hand_backs"), 1);
}

#[test]
fn a_peer_from_another_contract_version_is_refused_naming_both() {
    let out = fresh_dir("contract");
    let prefix = unique_prefix("cv");
    let o = out.to_str().unwrap();
    let mut planner = spawn("planner-proc", &["--prefix", &prefix, "--out", o]);
    thread::sleep(Duration::from_millis(200));
    let mut controller = spawn("controller-proc", &["--prefix", &prefix, "--out", o]);
    let mut plant = spawn(
        "plant-proc",
        &["--prefix", &prefix, "--out", o, "--contract-version", "99"],
    );
    let (code, err) = wait_exit(&mut controller, Duration::from_secs(10));
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("v99") && err.contains(&format!("v{}", shared_types::CONTRACT_VERSION)),
        "{err}"
    );
    let _ = plant.kill();
    let _ = planner.kill();
    let _ = plant.wait();
    let _ = planner.wait();
}

#[test]
fn bad_scenes_and_colliding_paths_are_refused_with_the_place() {
    let dir = fresh_dir("bad-scene");
    let paper = std::fs::read_to_string(root().join("scenes/paper-trees.toml")).unwrap();
    let cases = [
        (
            "collide.toml",
            "[planner]\namplitude = 0.0\n".to_string(),
            "tree 0",
        ),
        (
            "wrong-type.toml",
            "[planner]\nspeed = \"fast\"\n".to_string(),
            "line 2",
        ),
        (
            "mass.toml",
            "[vehicle]\nmass = 0.0\n".to_string(),
            "vehicle.mass",
        ),
        (
            "gain.toml",
            "[controller]\nkphi2 = -1.0\n".to_string(),
            "controller.kphi2",
        ),
        ("dt.toml", "[plant]\ndt = 0.0\n".to_string(), "plant.dt"),
    ];
    for (file, text, needle) in cases {
        let cfg = scenario_file(&dir, file, &text);
        let o = Command::new(bin("planner-proc"))
            .args([
                "--config",
                cfg.to_str().unwrap(),
                "--out",
                dir.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{file}: {}", describe(&o));
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(needle),
            "{file}: {}",
            describe(&o)
        );
    }
    // A scene with a negative width, and one with overlapping trees.
    let negative = paper.replacen("tree_width_px = ", "tree_width_px = -", 1);
    scenario_file(&dir, "negative-scene.toml", &negative);
    let cfg = scenario_file(
        &dir,
        "neg.toml",
        "[planner]\nscene = \"negative-scene.toml\"\n",
    );
    let o = Command::new(bin("planner-proc"))
        .args([
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_exit_naming(&o, 1, "tree_width_px");
}

#[test]
fn a_plant_killed_at_a_random_moment_leaves_whole_rows_a_summary_naming_it_and_a_valid_log() {
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(7, |d| d.as_nanos() as u64);
    let after_ms = 800 + (Rng(seed).next_f64() * 3000.0) as u64;
    eprintln!("killing the plant {after_ms} ms after it started (seed {seed})");
    let out = fresh_dir("plant-k9");
    let prefix = unique_prefix("pk");
    let run = launch_in_background(&out, &prefix, &["--duration", "6"]);
    let pid = wait_pid(&format!("plant-proc.*--prefix {prefix}"));
    thread::sleep(Duration::from_millis(after_ms));
    signal(pid, "-KILL");
    let o = run.join().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", describe(&o));
    // Every row is complete: 15 numbers, none torn.
    let text = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(text.ends_with('\n'), "the file ends on a complete row");
    let rows = csv_rows(&out.join("trajectory.csv"));
    assert!(rows.len() > 100, "{} rows", rows.len());
    for (i, r) in rows.iter().enumerate() {
        assert!(
            r.len() == 15 && r.iter().all(|x| x.is_finite()),
            "row {i}: {r:?}"
        );
    }
    // The summary exists and names the plant's death.
    let summary = report(&out, "summary");
    assert_eq!(summary["processes"]["plant"]["report"], false, "{summary}");
    let ended = summary["processes"]["plant"]["ended"]
        .as_str()
        .unwrap_or("");
    assert!(ended.contains("signal 9"), "{summary}");
    assert_eq!(num(&summary, "/log_loss/csv_rows"), rows.len() as u64);
    // The flight log validates (the recorder finished it when the launch script stopped it).
    let v = Command::new("python3")
        .arg(root().join("tests/validate_mcap.py"))
        .arg(out.join("flight.mcap"))
        .output()
        .unwrap();
    assert!(v.status.success(), "{}", describe(&v));
}
