//! A fleet through the three processes: N vehicles in batched samples (one loan per hop per
//! tick), lockstep bit-identical to the in-process fleet, one vehicle's bad commands failing
//! that vehicle alone, and a real-time run of 100 vehicles accounting for every sample.

use std::collections::BTreeMap;
use std::path::Path;
use tests::*;

/// `quadsim sim` with `args`, into `out`.
fn in_process(out: &Path, args: &[&str]) {
    let s = quadsim("sim")
        .args(args)
        .args(["--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(s.status.success(), "{}", describe(&s));
}

/// A fleet's trajectory.parquet as rows per vehicle, each row's numbers as their bits (a NaN
/// equals itself).
fn rows_by_vehicle(path: &Path) -> BTreeMap<u32, Vec<Vec<u64>>> {
    let mut by: BTreeMap<u32, Vec<Vec<u64>>> = BTreeMap::new();
    for (v, r) in flightlog::trajectory::read(path).unwrap() {
        let bits = std::iter::once(r.t)
            .chain(r.position)
            .chain(r.euler)
            .chain(r.reference)
            .chain(r.u)
            .map(f64::to_bits)
            .collect();
        by.entry(v).or_default().push(bits);
    }
    by
}

#[test]
fn sixty_four_vehicles_with_a_sweep_gusts_and_noise_through_the_processes_equal_the_in_process_fleet(
) {
    // The fleet of sim/tests/fleet.rs's 64-vehicle rule (equal, vehicle by vehicle, to 64
    // single runs), through the processes on two threads each: states and commands written in
    // place in their loans by the crews, bit for bit the in-process fleet.
    let out = fresh_dir("fleet64");
    let base = std::fs::read_to_string(root().join("scenarios/realistic-wind.toml")).unwrap();
    let text = base
        .replace("position_std = 0.0 ", "position_std = 0.002 ")
        .replace("velocity_std = 0.0 ", "velocity_std = 0.01 ")
        + "\n[fleet]\nvehicles = 64\ncolumns = 8\nspacing = [1.5, 2.0]\nseed_stride = 3\n\n\
           [[fleet.sweep]]\nkey = \"controller.kx1\"\nfrom = 2.0\nto = 6.0\n";
    assert_ne!(text, base);
    let cfg = scenario_file(&out, "fleet64.toml", &text);
    let cfg = cfg.to_str().unwrap();
    let prefix = unique_prefix("f64");
    let o = launch_into(
        &out,
        &prefix,
        &[
            "--lockstep",
            "--config",
            cfg,
            "--duration",
            "5",
            "--threads",
            "2",
        ],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let sim = out.join("sim");
    in_process(&sim, &["--config", cfg, "--duration", "5"]);
    let multi = rows_by_vehicle(&out.join("trajectory.parquet"));
    let single = rows_by_vehicle(&sim.join("trajectory.parquet"));
    assert_eq!(multi.len(), 64);
    assert!(multi.values().all(|rows| rows.len() == 5_000));
    for (v, rows) in &multi {
        assert!(
            rows == &single[v],
            "vehicle {v} differs from the in-process fleet"
        );
    }
    // The noise and the sweep were applied: the vehicles differ.
    assert_ne!(multi[&0], multi[&9]);
    let plant = report(&out, "plant");
    assert_eq!(num(&plant, "/threads"), 2);
    assert_eq!(num(&plant, "/misses"), 0);
}

#[test]
fn sixteen_vehicles_in_lockstep_on_two_threads_each_equal_the_in_process_fleet() {
    let out = fresh_dir("fleet16");
    let prefix = unique_prefix("f16");
    let o = launch_into(
        &out,
        &prefix,
        // A helper thread each for the plant and the controller: chunks of the fleet on two
        // threads change nothing in the numbers.
        &[
            "--lockstep",
            "--vehicles",
            "16",
            "--duration",
            "10",
            "--threads",
            "2",
        ],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let sim = out.join("sim");
    in_process(&sim, &["--vehicles", "16", "--duration", "10"]);
    // A fleet's trajectory is a Parquet file, the same bytes from both runs.
    let multi = std::fs::read(out.join("trajectory.parquet")).unwrap();
    assert!(
        multi == std::fs::read(sim.join("trajectory.parquet")).unwrap(),
        "the lockstep fleet differs from the in-process one"
    );
    assert!(!out.join("trajectory.csv").exists());
    let by = rows_by_vehicle(&out.join("trajectory.parquet"));
    assert_eq!(by.len(), 16);
    assert!(by.values().all(|rows| rows.len() == 10_000));
    // pyarrow reads it back as the same numbers as quadsim sim's trajectory.csv of the run.
    let text = out.join("sim-csv");
    in_process(
        &text,
        &[
            "--vehicles",
            "16",
            "--duration",
            "10",
            "--trajectory-format",
            "csv",
        ],
    );
    let o = std::process::Command::new("python3")
        .arg(root().join("tests/compare_parquet_trajectory.py"))
        .arg(out.join("trajectory.parquet"))
        .arg(text.join("trajectory.csv"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", describe(&o));
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        "equal: 160000 rows, 16 columns"
    );
    let plant = report(&out, "plant");
    assert_eq!(num(&plant, "/ticks"), 10_000);
    assert_eq!(num(&plant, "/vehicles"), 16);
    assert_eq!(num(&plant, "/threads"), 2);
    assert_eq!(num(&plant, "/misses"), 0);
    assert_eq!(num(&plant, "/rows_written"), 160_000);
    // One state sample per tick carried all 16 vehicles: the controller received 10 001.
    let ctrl = report(&out, "controller");
    assert_eq!(num(&ctrl, "/states_received"), 10_001);
    assert_eq!(num(&ctrl, "/threads"), 2);
    assert_eq!(num(&ctrl, "/commands_sent"), 10_000);
    // The outcome table has a row per vehicle.
    let table = std::fs::read_to_string(out.join("outcomes.csv")).unwrap();
    assert_eq!(table.lines().count(), 17);
    assert!(
        plant["fleet"]["closest_approach"]["distance"]
            .as_f64()
            .unwrap()
            > 1.0
    );
}

#[test]
fn nan_commands_for_one_vehicle_put_only_it_into_its_failsafe() {
    let out = fresh_dir("fleet-nan");
    let cfg = scenario_file(
        &out,
        "scenario.toml",
        "[fleet]\nvehicles = 16\n[faults.command]\nnan_at = 3000\nnan_until = 3020\nvehicles = [5]\n",
    );
    let prefix = unique_prefix("fna");
    let o = launch_into(
        &out,
        &prefix,
        &[
            "--lockstep",
            "--duration",
            "6",
            "--config",
            cfg.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let plant = report(&out, "plant");
    let fs = &plant["failsafe"];
    assert_eq!(num(fs, "/vehicles_tripped"), 1, "{fs}");
    assert_eq!(num(fs, "/trips"), 1, "{fs}");
    let transitions = fs["transitions"].as_array().unwrap();
    assert!(
        transitions.iter().all(|t| t["vehicle"] == 5),
        "{transitions:?}"
    );
    // Tripped on the third refused command, handed back after the poison ended.
    assert_eq!(num(&transitions[0], "/tick"), 3002);
    assert_eq!(num(fs, "/hand_backs"), 1);
    assert_eq!(num(&plant, "/deadlines/rejected_commands"), 20);
    assert_eq!(num(&plant, "/misses"), 0, "every tick was answered in time");
    // The other 15 fly exactly the fleet without the fault; vehicle 5 does not.
    let sim = out.join("sim");
    in_process(&sim, &["--vehicles", "16", "--duration", "6"]);
    let faulty = rows_by_vehicle(&out.join("trajectory.parquet"));
    let clean = rows_by_vehicle(&sim.join("trajectory.parquet"));
    for v in 0..16 {
        if v == 5 {
            assert_ne!(faulty[&v], clean[&v], "vehicle 5 flew its failsafe");
        } else {
            assert!(faulty[&v] == clean[&v], "vehicle {v} left its track");
        }
    }
}

#[test]
fn a_real_time_run_of_100_vehicles_accounts_for_every_sample() {
    let out = fresh_dir("fleet100");
    let prefix = unique_prefix("f100");
    let o = launch_into(&out, &prefix, &["--vehicles", "100", "--duration", "10"]);
    assert!(o.status.success(), "{}", describe(&o));
    let plant = report(&out, "plant");
    let ctrl = report(&out, "controller");
    let rec = report(&out, "recorder");
    let ticks = num(&plant, "/ticks");
    assert_eq!(ticks, 10_000);
    assert_eq!(num(&plant, "/vehicles"), 100);
    // Every state sample reached the controller and the recorder.
    assert_eq!(num(&ctrl, "/state_gaps"), 0, "{ctrl}");
    assert_eq!(num(&ctrl, "/states_received"), ticks + 1, "{ctrl}");
    assert_eq!(num(&rec, "/messages/gaps"), 0, "{rec}");
    assert_eq!(num(&rec, "/messages/states"), ticks + 1, "{rec}");
    // Every deadline is settled, every command sample accounted for.
    let d = &plant["deadlines"];
    assert_eq!(num(d, "/on_time") + num(&plant, "/misses"), ticks, "{d}");
    assert_eq!(
        num(&ctrl, "/commands_sent"),
        num(d, "/on_time") + num(d, "/late_commands"),
        "controller {ctrl}\nplant {d}"
    );
    assert_eq!(num(d, "/rejected_commands"), 0);
    // Every vehicle's row of every tick is in the trajectory.
    assert_eq!(num(&plant, "/records_dropped"), 0);
    assert_eq!(num(&plant, "/rows_written"), ticks * 100);
    // The loops allocate nothing of their own at N = 100 either.
    for r in [&plant, &ctrl] {
        assert_eq!(
            num(r, "/steady_allocations"),
            num(r, "/steady_loans"),
            "{r}"
        );
    }
}

#[test]
fn a_decimated_fleet_log_counts_every_sample_it_leaves_out() {
    let out = fresh_dir("fleet-decimated");
    let prefix = unique_prefix("fdec");
    let o = launch_into(
        &out,
        &prefix,
        &[
            "--lockstep",
            "--vehicles",
            "16",
            "--duration",
            "4",
            "--log-every",
            "7",
        ],
    );
    assert!(o.status.success(), "{}", describe(&o));
    let plant = report(&out, "plant");
    let ctrl = report(&out, "controller");
    let rec = report(&out, "recorder");
    let ticks = num(&plant, "/ticks");
    assert_eq!(ticks, 4000);
    assert_eq!(num(&rec, "/fleet_log_every"), 7);
    assert_eq!(num(&rec, "/messages/gaps"), 0, "{rec}");
    // Every state, command and cycle report was received: written or counted as decimated.
    let m = &rec["messages"];
    assert_eq!(
        num(m, "/states") + num(m, "/commands") + num(m, "/cycles") + num(m, "/decimated"),
        num(&ctrl, "/states_received") + num(&ctrl, "/commands_sent") + ticks,
        "{rec}"
    );
    // The states of ticks 0, 7, ..., 3997 and the last one, 4000.
    assert_eq!(num(m, "/states"), 4000 / 7 + 2, "{rec}");
    assert_eq!(num(m, "/state_entries"), 16 * (4000 / 7 + 2), "{rec}");
    // The log's own check agrees: one tick in 7, nothing missing.
    let check = quadsim("log")
        .args(["check", "--mcap"])
        .arg(out.join("flight.mcap"))
        .output()
        .unwrap();
    assert!(check.status.success(), "{}", describe(&check));
    let text = String::from_utf8_lossy(&check.stdout);
    for topic in ["state", "command", "cycle"] {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("completeness /quadsim/fleet/{topic}:")))
            .unwrap_or_else(|| panic!("no completeness line for {topic}:\n{text}"));
        assert!(
            line.contains("one tick in 7") && line.ends_with(", 0 missing"),
            "{line}"
        );
    }
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(summary["fleet_log"]["every"], 7, "{summary}");
}
