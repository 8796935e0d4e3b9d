//! The binaries, the `quadsim` command and the launch script answer --help and refuse bad
//! input with clear messages; `launch.sh` and `quadsim run` are one front door.

use std::process::{Command, Output};
use tests::*;

#[test]
fn every_binary_and_subcommand_has_help() {
    for b in ["plant-proc", "controller-proc", "planner-proc", "quadsim"] {
        let o = Command::new(bin(b)).arg("--help").output().unwrap();
        assert!(o.status.success(), "{b}: {}", describe(&o));
        assert!(String::from_utf8_lossy(&o.stdout).contains("Usage"), "{b}");
    }
    for sub in ["run", "sim", "log", "replay", "summary", "contract"] {
        let o = quadsim(sub).arg("--help").output().unwrap();
        assert!(o.status.success(), "quadsim {sub}: {}", describe(&o));
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(
            text.contains(&format!("Usage: quadsim {sub}")),
            "{sub}: {text}"
        );
    }
    let o = launch(&["--help"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("--lockstep") && text.contains("Usage: quadsim run"),
        "{text}"
    );
}

/// The front door's answers, through launch.sh and through `quadsim run`.
fn both(args: &[&str]) -> [Output; 2] {
    [
        launch(args),
        quadsim("run")
            .args(args)
            .current_dir(root())
            .output()
            .unwrap(),
    ]
}

#[test]
fn the_front_door_refuses_bad_options_naming_them() {
    for o in both(&["--frobnicate"]) {
        assert_exit_naming(&o, 2, "'--frobnicate'");
    }
    for o in both(&["--duration", "ten"]) {
        assert_exit_naming(&o, 2, "'ten' is not a number");
    }
    for o in both(&["--config", "/nonexistent.toml"]) {
        assert_exit_naming(&o, 2, "/nonexistent.toml");
    }
    for o in both(&["--remote", "plant", "--remote-host", "print"]) {
        assert_exit_naming(&o, 2, "valid: controller, planner, recorder");
    }
    for o in both(&["--plant-core", "7"]) {
        assert_exit_naming(&o, 2, "CPU 7 of --plant-core");
    }
    // A bad scenario is refused before any process starts, naming the key.
    let dir = fresh_dir("run-badcfg");
    let cfg = scenario_file(&dir, "bad.toml", "[vehicle]\nmass = -1.0\n");
    for o in both(&[
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]) {
        assert_exit_naming(&o, 2, "vehicle.mass");
    }
}

#[test]
fn quadsim_run_flies_a_lockstep_run_like_launch_sh() {
    let out = fresh_dir("quadsim-run");
    let prefix = unique_prefix("qrun");
    let _lock = machine_lock();
    let o = quadsim("run")
        .args([
            "--lockstep",
            "--duration",
            "2",
            "--no-record",
            "--prefix",
            &prefix,
        ])
        .arg("--out")
        .arg(&out)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", describe(&o));
    let plant = report(&out, "plant");
    assert_eq!(plant["outcome"], "completed", "{plant}");
    let summary = report(&out, "summary");
    assert_eq!(
        summary["processes"]["plant"]["ended"], "exit status 0",
        "{summary}"
    );
    let rows = csv_rows(&out.join("trajectory.csv"));
    assert_eq!(rows.len(), 2000);
}

#[test]
fn a_bad_config_is_refused_naming_the_key_and_its_place() {
    let dir = fresh_dir("badcfg");
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "[controller]\nkx1 = 5.0\nkx_1 = 2.0\n").unwrap();
    for b in [
        "plant-proc",
        "controller-proc",
        "planner-proc",
        "quadsim sim",
    ] {
        let mut c = if b == "quadsim sim" {
            quadsim("sim")
        } else {
            Command::new(bin(b))
        };
        let o = c
            .args([
                "--config",
                cfg.to_str().unwrap(),
                "--out",
                dir.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{b}: {}", describe(&o));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("kx_1") && err.contains("line 3"), "{b}: {err}");
    }
    std::fs::write(&cfg, "[vehicle]\nmass = 0.0\n").unwrap();
    let o = quadsim("sim")
        .args([
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("vehicle.mass") && err.contains("> 0"), "{err}");
    assert_eq!(
        err.matches("is invalid").count(),
        1,
        "the error is printed once: {err}"
    );
}

#[test]
fn a_missing_peer_is_reported_not_waited_for_forever() {
    let dir = fresh_dir("nopeer");
    let prefix = unique_prefix("np");
    for (node, says) in [
        ("controller-proc", "no planner"),
        ("plant-proc", "no controller"),
    ] {
        let o = Command::new(bin(node))
            .args(["--prefix", &prefix, "--out", dir.to_str().unwrap()])
            .args(["--startup-timeout", "0.5"])
            .output()
            .unwrap();
        assert_exit_naming(&o, 1, says);
    }
}
