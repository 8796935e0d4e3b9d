//! `quadsim replay` (issue 16): flight logs of real runs replayed through the real
//! controller-proc over iceoryx2, compared bit for bit; and the Lyapunov health monitor on the
//! runs that keep the design's assumptions and on one that breaks them.

use quadsim::replay::{self, Recorded};
use shared_types::health;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::thread;
use std::time::Duration;
use tests::*;

fn quadsim_replay(flight: &Path, extra: &[&str]) -> Output {
    quadsim("replay")
        .arg(flight)
        .args(extra)
        .output()
        .expect("quadsim replay runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The number before `suffix` on the line holding it ("40000 commands compared").
fn number_before(text: &str, suffix: &str) -> u64 {
    let at = text
        .find(suffix)
        .unwrap_or_else(|| panic!("no {suffix:?} in {text}"));
    text[..at]
        .split_whitespace()
        .last()
        .and_then(|w| w.trim_start_matches('(').parse().ok())
        .unwrap_or_else(|| panic!("no number before {suffix:?} in {text}"))
}

/// `quadsim sim` with `config` (None: the paper) for `duration` seconds; the log's path.
fn in_process_log(name: &str, config: Option<&Path>, duration: &str) -> PathBuf {
    let out = fresh_dir(name);
    let mut c = quadsim("sim");
    c.args(["--out", out.to_str().unwrap(), "--duration", duration]);
    if let Some(config) = config {
        c.arg("--config").arg(config);
    }
    let o = c.output().unwrap();
    assert!(o.status.success(), "{}", describe(&o));
    out.join("flight.mcap")
}

fn read(flight: &Path) -> Recorded {
    replay::read(flight).unwrap_or_else(|e| panic!("{}: {e}", flight.display()))
}

/// The printed design (Table 2 gains, no allocation, the step start) with rotor forces in
/// [0, F_max]: it flips over (docs/ACTUATORS.md).
const PRINTED_UNDER_LIMITS: &str = "[plant]\nrotor_force_min = 0.0\nrotor_force_max = 5.3955\n";

#[test]
fn a_lockstep_paper_run_replays_all_40000_commands_bit_for_bit_and_raises_no_health_flag() {
    let out = fresh_dir("replay-lockstep");
    let prefix = unique_prefix("rl");
    // Lockstep has no deadline: no machine lock needed.
    let o = launch_into_unlocked(&out, &prefix, &["--lockstep"]);
    assert!(o.status.success(), "{}", describe(&o));
    let summary = report(&out, "summary");
    assert_eq!(num(&summary, "/health/flagged_commands"), 0, "{summary}");
    assert!(stdout(&o).contains("Lyapunov health: 0 flagged commands"));
    let flight = out.join("flight.mcap");
    for extra in [&[][..], &["--in-process"][..]] {
        let r = quadsim_replay(&flight, extra);
        let text = stdout(&r);
        assert_eq!(r.status.code(), Some(0), "{extra:?}: {}", describe(&r));
        assert_eq!(number_before(&text, "commands compared"), 40_000, "{text}");
        assert_eq!(number_before(&text, "differ"), 0, "{text}");
        assert!(text.contains("result: identical"), "{text}");
    }
}

#[test]
fn a_real_time_run_with_held_ticks_replays_every_command_it_has() {
    let out = fresh_dir("replay-realtime");
    let prefix = unique_prefix("rr");
    // The controller stalls 30 ms at tick 2000: the plant holds ~30 ticks, the controller then
    // skips the states it missed, and its late command arrives after the plant held.
    let config = scenario_file(
        &out,
        "stall.toml",
        "[faults.command]\nstall_at = 2000\nstall_ms = 30\n",
    );
    let o = launch_into(
        &out,
        &prefix,
        &["--duration", "5", "--config", config.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let flight = out.join("flight.mcap");
    let rec = read(&flight);
    assert!(!rec.held.is_empty(), "the stall holds ticks");
    let r = quadsim_replay(&flight, &[]);
    let text = stdout(&r);
    assert_eq!(r.status.code(), Some(0), "{}", describe(&r));
    // Every command of the log was replayed and compared, and none differs.
    assert_eq!(
        number_before(&text, "commands compared"),
        rec.commands.len() as u64,
        "{text}"
    );
    assert_eq!(number_before(&text, "differ"), 0, "{text}");
    assert_eq!(
        number_before(&text, "ticks (") as usize,
        rec.held.len(),
        "the held ticks are reported: {text}"
    );
    let skipped = number_before(&text, "states in the run");
    let plan = replay::plan(&rec);
    assert_eq!(skipped, plan.skipped_by_controller, "{text}");
    assert!(
        plan.steps.len() + skipped as usize >= 5000 - 1,
        "every tick accounted for: {text}"
    );
}

fn recorder_pid(prefix: &str) -> u32 {
    wait_pid(&format!("quadsim-recorder.*--prefix {prefix}"))
}

#[test]
fn a_log_with_gaps_says_which_ticks_it_could_not_replay_and_compares_the_rest() {
    let out = fresh_dir("replay-gaps");
    let prefix = unique_prefix("rg");
    let run = launch_in_background(&out, &prefix, &["--duration", "5"]);
    let pid = recorder_pid(&prefix);
    thread::sleep(Duration::from_millis(1500));
    signal(pid, "-STOP");
    thread::sleep(Duration::from_millis(2000));
    signal(pid, "-CONT");
    let o = run.join().unwrap();
    assert_eq!(o.status.code(), Some(3), "log loss: {}", describe(&o));
    let flight = out.join("flight.mcap");
    let r = quadsim_replay(&flight, &[]);
    let text = stdout(&r);
    assert_eq!(
        r.status.code(),
        Some(2),
        "incomplete, not different: {}",
        describe(&r)
    );
    assert!(
        text.contains("could not replay") || text.contains("without a recorded command"),
        "{text}"
    );
    assert_eq!(number_before(&text, "differ"), 0, "{text}");
    assert!(number_before(&text, "commands compared") > 2000, "{text}");
    assert!(text.contains("result: incomplete"), "{text}");
}

/// The first tick at which the x-theta subsystem's inputs are not all exactly zero: the state's
/// x, v_x, theta, q and the reference's x and its derivatives. Before it every error of that
/// subsystem is exactly 0.0, so a gain of that subsystem multiplies zeros.
fn first_x_activity(rec: &Recorded) -> u64 {
    rec.states
        .iter()
        .find(|(k, s)| {
            let r = &rec.references[k];
            [
                s.position[0],
                s.velocity[0],
                s.euler[1],
                s.body_rates[1],
                r.position[0],
                r.velocity[0],
                r.acceleration[0],
                r.jerk[0],
                r.snap[0],
            ]
            .iter()
            .any(|v| *v != 0.0)
        })
        .map(|(k, _)| *k)
        .expect("the x loop acts at some point")
}

#[test]
fn replay_with_one_gain_changed_reports_the_first_divergence_where_that_loop_first_acts() {
    let realistic = root().join("scenarios/realistic.toml");
    let flight = in_process_log("replay-gain", Some(&realistic), "40");
    let rec = read(&flight);
    // The realistic preset without wind raises no health flag.
    assert!(
        rec.commands.iter().all(|c| c.health == 0),
        "realistic.toml raised a health flag"
    );
    let expected = first_x_activity(&rec);
    // The take-off climbs straight up: x acts when the blend into the slalom starts (1 s).
    assert!((1000..1100).contains(&expected), "{expected}");
    // The recorded scenario with k_x1 = 6 instead of 5.
    let text = std::fs::read_to_string(&realistic).unwrap();
    let at = text
        .find("\n[controller]")
        .expect("realistic.toml has [controller]")
        + 1;
    let end = at + text[at..].find('\n').unwrap() + 1;
    let changed = format!("{}kx1 = 6.0\n{}", &text[..end], &text[end..]);
    let out = fresh_dir("replay-gain-out");
    let config = scenario_file(&out, "kx1.toml", &changed);
    let r = quadsim_replay(
        &flight,
        &[
            "--scenario",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let said = stdout(&r);
    assert_eq!(r.status.code(), Some(0), "{}", describe(&r));
    assert!(
        said.contains(&format!("first divergence: tick {expected} ")),
        "expected the first divergence at tick {expected}: {said}"
    );
    let csv = std::fs::read_to_string(out.join("commands.csv")).unwrap();
    assert_eq!(csv.lines().count(), 40_001);
    for png in ["comparison.png", "lyapunov.png"] {
        assert!(
            std::fs::metadata(out.join(png)).unwrap().len() > 10_000,
            "{png}"
        );
    }
    // The same log with its own scenario: identical.
    let same = quadsim_replay(&flight, &["--in-process"]);
    assert_eq!(same.status.code(), Some(0), "{}", describe(&same));
}

#[test]
fn the_monitor_flags_the_printed_law_under_rotor_limits_within_50_ms_of_the_growth() {
    let dir = fresh_dir("replay-monitor");
    let config = scenario_file(&dir, "printed-limits.toml", PRINTED_UNDER_LIMITS);
    let flight = in_process_log("replay-monitor-sim", Some(&config), "2");
    let rec = read(&flight);
    let first = rec
        .commands
        .iter()
        .find(|c| c.health != 0)
        .expect("the flip must be flagged");
    let i = health::SUBSYSTEMS
        .iter()
        .position(|b| first.health & b != 0)
        .unwrap();
    // The growth that was flagged started where V_i last stopped decreasing.
    let v: Vec<f64> = rec.commands.iter().map(|c| c.lyapunov[i]).collect();
    let f = first.tick as usize;
    let mut g = f;
    while g > 0 && v[g - 1] < v[g] {
        g -= 1;
    }
    assert!(
        f - g <= 50,
        "V_{} grew from tick {g}, flagged at tick {f}",
        health::NAMES[i]
    );
    assert!(v[f] > v[g], "it grew");
    // Through the real processes: the same first flag, in the summary.
    let out = fresh_dir("replay-monitor-run");
    let prefix = unique_prefix("rm");
    let o = launch_into_unlocked(
        &out,
        &prefix,
        &[
            "--lockstep",
            "--duration",
            "1",
            "--config",
            config.to_str().unwrap(),
        ],
    );
    let summary = report(&out, "summary");
    assert!(
        num(&summary, "/health/flagged_commands") > 0,
        "{}: {summary}",
        describe(&o)
    );
    assert_eq!(num(&summary, "/health/first_flag_tick"), first.tick);
    assert!(stdout(&o).contains("Lyapunov health: "), "{}", describe(&o));
    // ... and the log's health topic replays bit for bit, flags included.
    let r = quadsim_replay(&out.join("flight.mcap"), &[]);
    assert_eq!(r.status.code(), Some(0), "{}", describe(&r));
}
