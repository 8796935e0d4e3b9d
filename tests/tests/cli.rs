//! The binaries and the launch script answer --help and refuse bad input with clear messages.

use std::process::Command;
use tests::*;

#[test]
fn every_binary_has_help() {
    for b in [
        "plant-proc",
        "controller-proc",
        "planner-proc",
        "quadsim-sim",
        "quadsim-summary",
    ] {
        let o = Command::new(bin(b)).arg("--help").output().unwrap();
        assert!(o.status.success(), "{b}: {}", describe(&o));
        assert!(String::from_utf8_lossy(&o.stdout).contains("Usage"), "{b}");
    }
    let o = launch(&["--help"]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("--lockstep"));
}

#[test]
fn launch_script_refuses_bad_options() {
    let o = launch(&["--frobnicate"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown option '--frobnicate'"));
    let o = launch(&["--duration", "ten"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("'ten' is not a number"));
    let o = launch(&["--config", "/nonexistent.toml"]);
    assert_eq!(o.status.code(), Some(2));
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
        "quadsim-sim",
    ] {
        let o = Command::new(bin(b))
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
    let o = Command::new(bin("quadsim-sim"))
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
    let o = Command::new(bin("controller-proc"))
        .args([
            "--prefix",
            &prefix,
            "--out",
            dir.to_str().unwrap(),
            "--startup-timeout",
            "0.5",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no planner"),
        "{}",
        describe(&o)
    );
    let o = Command::new(bin("plant-proc"))
        .args([
            "--prefix",
            &prefix,
            "--out",
            dir.to_str().unwrap(),
            "--startup-timeout",
            "0.5",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no controller"),
        "{}",
        describe(&o)
    );
}
