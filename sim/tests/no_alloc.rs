//! The 1 kHz path of the numerical core allocates nothing: a counting global allocator sees zero
//! allocations over steady-state ticks of the closed loop, the paper's and the realistic
//! presets' (noise and gusts included): the plant's node (deadline book, failsafe, actuators,
//! RK4), the controller's (reference ring, law) and the planner's. The transport's share is
//! checked by the cross-process tests.

use runtime::alloc::{thread_allocations, CountingAlloc};
use shared_types::config::{DerivativeMode, PsiMode, Scenario};
use sim::ClosedLoop;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn steady_allocations(scenario: &Scenario) -> u64 {
    let mut sim = ClosedLoop::new(scenario).unwrap();
    // The tick of every run: the plant's, the controller's and the planner's nodes.
    let mut step = |_k: u64| {
        sim.advance().unwrap();
        std::hint::black_box(sim.commands());
    };
    for k in 0..1000 {
        step(k);
    }
    let before = thread_allocations();
    for k in 1000..20_000 {
        step(k);
    }
    thread_allocations() - before
}

fn preset(name: &str) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    Scenario::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn the_realistic_closed_loop_step_does_not_allocate() {
    let mut noisy = preset("realistic-wind.toml");
    noisy.plant.state_noise.position_std = 0.002;
    noisy.plant.state_noise.rate_std = 0.01;
    for s in [
        preset("realistic.toml"),
        preset("realistic-wind.toml"),
        noisy,
    ] {
        assert_eq!(steady_allocations(&s), 0);
    }
}

#[test]
fn the_closed_loop_step_does_not_allocate() {
    // The counter works: an allocation is seen.
    let before = thread_allocations();
    std::hint::black_box(vec![1u8; 16]);
    assert_eq!(thread_allocations() - before, 1);

    assert_eq!(steady_allocations(&Scenario::paper()), 0);
    let mut s = Scenario::paper();
    s.controller.derivative = DerivativeMode::FiniteDifference;
    assert_eq!(steady_allocations(&s), 0);
    let mut s = Scenario::paper();
    s.planner.psi_mode = PsiMode::PathTangent;
    assert_eq!(steady_allocations(&s), 0);
}

#[test]
fn a_fleet_tick_does_not_allocate() {
    // 64 vehicles in lanes with their own seeds, a sweep, and the separation sweep every tick.
    let mut s = preset("realistic-wind.toml");
    s.fleet.vehicles = 64;
    s.fleet.sweep = vec![shared_types::config::Sweep {
        key: "vehicle.mass".into(),
        from: Some(1.0),
        to: Some(1.2),
        ..Default::default()
    }];
    s.validate().unwrap();
    assert_eq!(steady_allocations(&s), 0);
}

#[test]
fn the_sensors_and_the_estimator_do_not_allocate() {
    // The plant's sensor models and the estimator, the controller on the estimate (mocap) and
    // beside it (GNSS: late fixes through the filter's history); and a fleet of 16 with both.
    let mut fleet = preset("mocap.toml");
    fleet.fleet.vehicles = 16;
    fleet.validate().unwrap();
    for s in [preset("mocap.toml"), preset("gnss.toml"), fleet] {
        assert_eq!(steady_allocations(&s), 0);
    }
}
