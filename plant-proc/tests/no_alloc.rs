//! The 1 kHz path of the numerical core allocates nothing: a counting global allocator sees zero
//! allocations over steady-state steps of the paper's closed loop (reference sample, controller,
//! actuators, RK4). The transport's share is checked by the cross-process tests.

use controller::ControlLaw;
use plant::scenario::ClosedLoop;
use shared_types::config::{DerivativeMode, PsiMode, Scenario};
use shared_types::rt::alloc::{thread_allocations, CountingAlloc};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn steady_allocations(scenario: &Scenario) -> u64 {
    let mut sim = ClosedLoop::new(scenario).unwrap();
    let dt = scenario.plant.dt;
    let mut step = |k: u64| {
        let state = sim.plant.sample();
        let reference = sim.planner.sample(k, dt);
        let out = sim.controller.compute(&state, &reference);
        let command = out.to_command(&state, &reference);
        sim.plant.set_command(&command.u).unwrap();
        sim.plant.step().unwrap();
        let row = plant::trajectory::Row::new(&state, &command);
        std::hint::black_box(row);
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
