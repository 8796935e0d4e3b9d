//! The Zenoh QoS of each service's samples (set by the exporters, written in the report from
//! the same functions).

use crate::Service;
use zenoh::qos::{CongestionControl, Priority};

/// The Zenoh priority of a service's samples: the 1 kHz loop's first.
pub fn priority(service: Service) -> Priority {
    match service {
        Service::State | Service::Command => Priority::RealTime,
        Service::Reference | Service::Request => Priority::InteractiveHigh,
        Service::Cycle => Priority::DataHigh,
    }
}

/// The loop's samples in real time: a full link drops (counted by the receiver's sequence
/// check), never waits. Everything else, and everything in lockstep, waits: nothing is lost
/// (a planner's burst of references, 500 ahead, must not be dropped).
pub fn congestion(service: Service, lockstep: bool) -> CongestionControl {
    if !lockstep && is_loop(service) {
        CongestionControl::Drop
    } else {
        CongestionControl::Block
    }
}

/// Are a service's samples sent with Zenoh's express flag (no batching)? The loop's are,
/// unless `--no-express` (`wanted` false).
pub fn express(service: Service, wanted: bool) -> bool {
    wanted && is_loop(service)
}

/// The samples of the 1 kHz loop.
fn is_loop(service: Service) -> bool {
    matches!(service, Service::State | Service::Command)
}

/// The report's `zenoh.priority`: every service's [`priority`] by its Zenoh name.
pub fn priorities() -> std::collections::BTreeMap<String, String> {
    Service::ALL
        .into_iter()
        .map(|s| (s.key().to_string(), format!("{:?}", priority(s))))
        .collect()
}

/// The report's `zenoh.congestion_control`, from [`congestion`]: the policy of every service
/// ("Block"), or the exceptions and the policy of the rest ("Drop for states and commands,
/// Block for the rest").
pub fn congestion_summary(lockstep: bool) -> String {
    let policies: Vec<(Service, CongestionControl)> = Service::ALL
        .into_iter()
        .map(|s| (s, congestion(s, lockstep)))
        .collect();
    let count = |c: CongestionControl| policies.iter().filter(|(_, p)| *p == c).count();
    // The policy of most services is "the rest"; ties go to the first service's.
    let mut rest = policies[0].1;
    for &(_, p) in &policies {
        if count(p) > count(rest) {
            rest = p;
        }
    }
    let mut parts = Vec::new();
    let mut seen = vec![rest];
    for &(_, p) in &policies {
        if seen.contains(&p) {
            continue;
        }
        seen.push(p);
        let services: Vec<String> = policies
            .iter()
            .filter(|(_, q)| *q == p)
            .map(|(s, _)| format!("{}s", s.key()))
            .collect();
        parts.push(format!("{p:?} for {}", and_list(&services)));
    }
    if parts.is_empty() {
        return format!("{rest:?}");
    }
    parts.push(format!("{rest:?} for the rest"));
    parts.join(", ")
}

/// "a", "a and b", "a, b and c".
fn and_list(items: &[String]) -> String {
    match items {
        [] => String::new(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_s_samples_go_first_and_drop_in_real_time_only() {
        use CongestionControl::{Block, Drop};
        let table: Vec<_> = Service::ALL
            .into_iter()
            .map(|s| {
                (
                    s.key(),
                    priority(s),
                    congestion(s, false),
                    congestion(s, true),
                    express(s, true),
                    express(s, false),
                )
            })
            .collect();
        assert_eq!(
            table,
            vec![
                ("state", Priority::RealTime, Drop, Block, true, false),
                ("command", Priority::RealTime, Drop, Block, true, false),
                (
                    "reference",
                    Priority::InteractiveHigh,
                    Block,
                    Block,
                    false,
                    false
                ),
                (
                    "request",
                    Priority::InteractiveHigh,
                    Block,
                    Block,
                    false,
                    false
                ),
                ("cycle", Priority::DataHigh, Block, Block, false, false),
            ]
        );
    }

    #[test]
    fn the_report_states_the_policy_the_exporters_apply() {
        assert_eq!(
            serde_json::to_value(priorities()).unwrap(),
            serde_json::json!({
                "state": "RealTime", "command": "RealTime", "reference": "InteractiveHigh",
                "request": "InteractiveHigh", "cycle": "DataHigh",
            })
        );
        assert_eq!(congestion_summary(true), "Block");
        assert_eq!(
            congestion_summary(false),
            "Drop for states and commands, Block for the rest"
        );
    }

    #[test]
    fn lists_are_joined_with_and() {
        let l = |v: &[&str]| and_list(&v.iter().map(|s| s.to_string()).collect::<Vec<_>>());
        assert_eq!(l(&[]), "");
        assert_eq!(l(&["states"]), "states");
        assert_eq!(l(&["states", "commands"]), "states and commands");
        assert_eq!(l(&["a", "b", "c"]), "a, b and c");
    }
}
