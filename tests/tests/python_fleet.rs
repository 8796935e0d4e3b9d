//! Python fleets in one call (issue 26): the Python runtime's vectorised form
//! (`quadsim.FleetController.compute_fleet`, numpy views of the whole received sample, the
//! commands written into the loaned sample) against the per-vehicle form (`Controller.compute`,
//! one call per vehicle), both through the real plant-proc and planner-proc.
//!
//! - the SE(3) example's vectorised form flies a 16-vehicle lockstep fleet within 1e-9 m of
//!   its per-vehicle form on every logged position (the same IEEE operations per vehicle; only
//!   numpy's and Python's math cos, sin and sqrt may round differently);
//! - NaN commands a fleet controller writes for one vehicle fail that vehicle alone;
//! - the fleet form flies on the estimate (`--estimator`).

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tests::*;

/// The Python interpreter of the tests (the one tests/run.sh installed the package into).
fn python() -> String {
    std::env::var("QUADSIM_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

/// The SE(3) example in one form, as launch.sh --controller's command.
fn se3(form: &str) -> String {
    format!(
        "{} python/examples/se3_controller.py --fleet-form {form}",
        python()
    )
}

/// A fresh empty folder under the build's target folder (CARGO_TARGET_DIR when set, so that a
/// test run of another target folder writes nothing into the checkout's).
fn out_dir(name: &str) -> PathBuf {
    let d = bin_dir()
        .parent()
        .expect("target/release has a parent")
        .join("test-runs")
        .join(format!("{}-{}", name, std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create test folder");
    d
}

/// A fleet's trajectory.parquet: per vehicle, the rows' (t, position).
fn positions(path: &Path) -> BTreeMap<u32, Vec<(f64, [f64; 3])>> {
    let mut by: BTreeMap<u32, Vec<(f64, [f64; 3])>> = BTreeMap::new();
    for (v, r) in flightlog::trajectory::read(path).unwrap() {
        by.entry(v).or_default().push((r.t, r.position));
    }
    by
}

/// A lockstep run of the example's `form` with `vehicles`, for `duration` s, into `out`.
fn fly(out: &Path, form: &str, vehicles: &str, duration: &str, extra: &[&str]) -> (Value, Value) {
    let prefix = unique_prefix("pf");
    let controller = se3(form);
    let mut args = vec![
        "--lockstep",
        "--vehicles",
        vehicles,
        "--duration",
        duration,
        "--controller",
        &controller,
    ];
    args.extend_from_slice(extra);
    let o = launch_into(out, &prefix, &args);
    assert!(o.status.success(), "{form}: {}", describe(&o));
    let plant = report(out, "plant");
    let ctrl = report(out, "controller");
    (plant, ctrl)
}

#[test]
fn the_vectorised_python_fleet_flies_within_1e_9_m_of_the_per_vehicle_form() {
    let ticks = 20_000;
    let mut runs = Vec::new();
    for (form, class, form_name) in [
        ("per-vehicle", "SE3", "per-vehicle"),
        ("vectorised", "SE3Fleet", "fleet"),
    ] {
        let out = out_dir(&format!("python-fleet16-{form}"));
        let (plant, ctrl) = fly(&out, form, "16", "20", &[]);
        let ctx = format!("{form}: {plant}");
        assert_eq!(plant["outcome"], "completed", "{ctx}");
        assert_eq!(num(&plant, "/ticks"), ticks, "{ctx}");
        assert_eq!(num(&plant, "/vehicles"), 16, "{ctx}");
        assert_eq!(num(&plant, "/misses"), 0, "{ctx}");
        assert_eq!(num(&plant, "/deadlines/on_time"), ticks, "{ctx}");
        assert_eq!(num(&plant, "/deadlines/rejected_commands"), 0, "{ctx}");
        assert_eq!(num(&plant, "/failsafe/trips"), 0, "{ctx}");
        assert_eq!(num(&plant, "/rows_written"), 16 * ticks, "{ctx}");
        // The slalom is flown, not only matched: the paper's tracking after 5 s.
        let m = &plant["metrics"];
        let rms = m["position_rms_tracking"].as_f64().expect("position RMS");
        assert!(rms <= 0.05, "{form}: RMS position error {rms} m: {m}");
        // One command sample per state, consecutive, in the form asked for.
        assert_eq!(ctrl["runtime"], "python", "{ctrl}");
        assert_eq!(ctrl["form"], form_name, "{ctrl}");
        assert_eq!(ctrl["controller_class"], class, "{ctrl}");
        assert_eq!(ctrl["outcome"], "end of run", "{ctrl}");
        assert_eq!(num(&ctrl, "/states_received"), ticks + 1, "{ctrl}");
        assert_eq!(num(&ctrl, "/commands_sent"), ticks, "{ctrl}");
        for k in [
            "/state_gaps",
            "/states_skipped",
            "/states_rejected",
            "/vehicle_states_rejected",
            "/held_references",
            "/rejected_references",
        ] {
            assert_eq!(num(&ctrl, k), 0, "{form} {k}: {ctrl}");
        }
        eprintln!(
            "python SE(3) {form}, 16 vehicles, lockstep 20 s: RMS {rms:.2e} m, compute p50 {} us",
            ctrl["histograms"]["controller_compute"]["p50_us"]
        );
        runs.push(positions(&out.join("trajectory.parquet")));
    }
    let (per_vehicle, vectorised) = (&runs[0], &runs[1]);
    assert_eq!(per_vehicle.len(), 16);
    assert_eq!(vectorised.len(), 16);
    let mut worst = (0.0f64, 0u32, 0.0f64);
    for (v, rows) in per_vehicle {
        let other = &vectorised[v];
        assert_eq!(rows.len(), ticks as usize, "vehicle {v}");
        assert_eq!(other.len(), rows.len(), "vehicle {v}");
        for ((t, p), (t2, p2)) in rows.iter().zip(other) {
            assert_eq!(
                t.to_bits(),
                t2.to_bits(),
                "vehicle {v}: the rows' times differ"
            );
            for (a, b) in p.iter().zip(p2) {
                let d = (a - b).abs();
                // NaN fails too: a difference that is not <= 1e-9.
                assert!(
                    d <= 1e-9,
                    "vehicle {v} at t = {t}: per-vehicle {p:?}, vectorised {p2:?}"
                );
                if d > worst.0 {
                    worst = (d, *v, *t);
                }
            }
        }
    }
    eprintln!(
        "largest position difference {:.3e} m (vehicle {}, t = {} s)",
        worst.0, worst.1, worst.2
    );
}

#[test]
fn nan_commands_of_a_python_fleet_controller_for_one_vehicle_put_only_it_into_its_failsafe() {
    let out = out_dir("python-fleet-nan");
    // The vectorised SE(3) fleet, poisoning vehicle 5's commands for ticks 3000..3020.
    let script = out.join("nan_fleet.py");
    std::fs::write(
        &script,
        r#"import math, sys
sys.path.insert(0, "python/examples")
import quadsim
from se3_controller import SE3Fleet

class Poisoned(SE3Fleet):
    def compute_fleet(self, states, ref, out):
        super().compute_fleet(states, ref, out)
        if 3000 <= states.seq < 3020:
            out.u[5] = math.nan

quadsim.main(Poisoned)
"#,
    )
    .unwrap();
    let prefix = unique_prefix("pfn");
    let controller = format!("{} {}", python(), script.display());
    let o = launch_into(
        &out,
        &prefix,
        &[
            "--lockstep",
            "--vehicles",
            "16",
            "--duration",
            "6",
            "--no-record",
            "--controller",
            &controller,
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
    assert_eq!(num(&transitions[0], "/tick"), 3002, "{fs}");
    assert_eq!(num(fs, "/hand_backs"), 1, "{fs}");
    assert_eq!(num(&plant, "/deadlines/rejected_commands"), 20, "{plant}");
    assert_eq!(num(&plant, "/misses"), 0, "every tick was answered in time");
    let ctrl = report(&out, "controller");
    assert_eq!(ctrl["form"], "fleet", "{ctrl}");
    assert_eq!(ctrl["controller_class"], "Poisoned", "{ctrl}");
    assert_eq!(num(&ctrl, "/commands_sent"), 6000, "{ctrl}");
}

#[test]
fn the_vectorised_python_fleet_flies_on_the_estimate() {
    let out = out_dir("python-fleet-estimate");
    let cfg = root().join("scenarios/mocap.toml");
    let (plant, ctrl) = fly(
        &out,
        "vectorised",
        "4",
        "6",
        &["--no-record", "--config", cfg.to_str().unwrap()],
    );
    assert_eq!(plant["outcome"], "completed", "{plant}");
    assert_eq!(num(&plant, "/ticks"), 6000, "{plant}");
    assert_eq!(num(&plant, "/misses"), 0, "{plant}");
    assert_eq!(num(&plant, "/deadlines/rejected_commands"), 0, "{plant}");
    assert_eq!(ctrl["form"], "fleet", "{ctrl}");
    assert_eq!(ctrl["input"], "estimate", "{ctrl}");
    assert_eq!(ctrl["outcome"], "end of run", "{ctrl}");
    assert_eq!(num(&ctrl, "/commands_sent"), 6000, "{ctrl}");
    assert_eq!(num(&ctrl, "/vehicle_states_rejected"), 0, "{ctrl}");
    assert_eq!(num(&plant, "/failsafe/trips"), 0, "{plant}");
}
