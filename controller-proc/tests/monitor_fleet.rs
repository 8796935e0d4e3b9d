//! The Lyapunov health monitor per vehicle of a fleet: one monitor per law, so a vehicle whose
//! error diverges is flagged alone, and the node counts it.

use controller::fleet_from_scenario;
use shared_types::config::{Layout, Scenario};
use shared_types::{health, Header, ReferenceSample, VehicleState, CONTRACT_VERSION};

const N: u32 = 2;

fn header(k: u64, vehicle: u32) -> Header {
    Header {
        version: CONTRACT_VERSION,
        vehicle,
        vehicles: N,
        ..Header::new(k, k * 1_000_000)
    }
}

#[test]
fn only_the_diverging_vehicle_of_a_fleet_is_flagged() {
    let mut s = Scenario::paper();
    s.fleet.vehicles = N;
    s.fleet.layout = Layout::Points;
    s.fleet.points = vec![[0.0; 3]; N as usize];
    let mut node = fleet_from_scenario(&s).unwrap();
    let mut first_flag = None;
    for k in 0..100u64 {
        let t = k as f64 * 1e-3;
        let reference = ReferenceSample {
            header: header(k, 0),
            position: [0.0, 0.0, 1.0],
            ..ReferenceSample::default()
        };
        node.on_reference(&reference).unwrap();
        // Vehicle 0 hovers on its reference; vehicle 1's x error grows as 0.3 e^(20 t).
        let hover = VehicleState {
            header: header(k, 0),
            position: [0.0, 0.0, 1.0],
            ..VehicleState::default()
        };
        let growth = 0.3 * (20.0 * t).exp();
        let diverging = VehicleState {
            header: header(k, 1),
            position: [growth, 0.0, 1.0],
            velocity: [20.0 * growth, 0.0, 0.0],
            ..VehicleState::default()
        };
        let batch = [hover, diverging];
        node.take_state(&batch).unwrap();
        assert!(node.next_state().is_some());
        node.answer(&batch);
        let c = node.commands();
        assert_eq!(c[0].health, 0, "tick {k}: the hovering vehicle is healthy");
        if c[1].health != 0 {
            assert_eq!(c[1].health, health::LYAPUNOV_X, "tick {k}");
            assert!(c[1].lyapunov_ratio[1] > 2.0, "{:?}", c[1].lyapunov_ratio);
            first_flag.get_or_insert(k);
        }
    }
    // V_x grows as e^(40 t): 4.95x per 40 ms window, flagged at the first judged tick.
    let window = (s.controller.monitor.window / s.plant.dt).round() as u64;
    assert_eq!(first_flag, Some(window));
    let counts = node.counts();
    assert_eq!(counts.health_flagged_commands, Some(100 - window));
    assert_eq!(counts.health_flags, Some([0, 100 - window, 0, 0]));
    assert_eq!(counts.first_health_flag_tick, Some(window));
}
