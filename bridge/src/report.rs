//! `bridge-<side>.json`: what one host's bridge did ([`shared_types::report::bridge`]).

use crate::link::Tally;
use crate::{qos, LinkFaults, Role, Service, Side};
use shared_types::report::bridge::{Bridge, Faults, Zenoh};

/// What the report is made of.
pub struct Inputs<'a> {
    pub side: Side,
    /// The processes of this host, of the peer's (as its hello said), and those expected there.
    pub here: &'a [Role],
    pub peer_here: &'a [Role],
    pub there: &'a [Role],
    /// The run's name on Zenoh.
    pub run: &'a str,
    /// How the link ended (`end of run`, `interrupted`).
    pub end: &'a str,
    /// What the service threads reported.
    pub tally: &'a Tally,
    /// The Zenoh endpoints listened on and connected to.
    pub listen: &'a [String],
    pub connect: &'a [String],
    /// Zenoh's express flag and low-latency transport.
    pub express: bool,
    pub low_latency: bool,
    pub lockstep: bool,
    pub faults: &'a LinkFaults,
}

/// The fields of the report (the common fields are added by `process::write_report`).
pub fn fields(i: &Inputs<'_>) -> Bridge {
    let names = |roles: &[Role]| roles.iter().map(|r| r.node_name().to_string()).collect();
    let keys = |services: &[Service]| services.iter().map(|s| s.key().to_string()).collect();
    let outcome = match i.tally.failures.is_empty() {
        true => i.end,
        false => "failed",
    };
    Bridge {
        side: i.side.as_str().to_string(),
        here: names(i.here),
        peer_here: names(i.peer_here),
        there: names(i.there),
        run: i.run.to_string(),
        outcome: outcome.to_string(),
        failures: i.tally.failures.clone(),
        lost_frames: i.tally.lost,
        services: i.tally.services.clone().into_iter().collect(),
        zenoh: Zenoh {
            mode: "peer".to_string(),
            listen: i.listen.to_vec(),
            connect: i.connect.to_vec(),
            multicast_scouting: false,
            express: i.express,
            low_latency: i.low_latency,
            priority: qos::priorities(),
            congestion_control: qos::congestion_summary(i.lockstep),
            reliability: "reliable (TCP link)".to_string(),
        },
        faults: Faults {
            delay_us: i.faults.delay_us,
            delay_from_s: i.faults.delay_from_s,
            delay_until_s: i.faults.delay_until_s,
            delay_on: keys(&i.faults.delay_services),
            loss: i.faults.loss,
            loss_on: keys(&i.faults.loss_services),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// The report is key for key what the bridge wrote before its type existed (a `json!` of
    /// the same values, as the bridge's main built it).
    #[test]
    fn the_report_is_what_the_bridge_wrote_before() {
        let here = [Role::Plant, Role::Recorder];
        let there = [Role::Controller, Role::Planner];
        let mut tally = Tally {
            lost: 2,
            failures: vec!["import of command: boom".to_string()],
            ..Tally::default()
        };
        tally
            .services
            .insert("state".into(), json!({"direction": "export", "counts": {}}));
        let faults = LinkFaults {
            delay_us: 300,
            delay_from_s: 1.5,
            delay_until_s: None,
            delay_services: vec![Service::Command],
            loss: 0.25,
            loss_services: vec![Service::State, Service::Command],
            seed: 1,
        };
        let (listen, connect) = (vec!["tcp/10.77.0.1:7447".to_string()], vec![]);
        let typed = fields(&Inputs {
            side: Side::PlantHost,
            here: &here,
            peer_here: &there,
            there: &there,
            run: "r1",
            end: "end of run",
            tally: &tally,
            listen: &listen,
            connect: &connect,
            express: true,
            low_latency: false,
            lockstep: true,
            faults: &faults,
        });
        let before = json!({
            "side": Side::PlantHost,
            "here": here,
            "peer_here": there,
            "there": there,
            "run": "r1",
            "outcome": "failed",
            "failures": tally.failures,
            "lost_frames": tally.lost,
            "services": tally.services,
            "zenoh": {
                "mode": "peer", "listen": listen, "connect": connect,
                "multicast_scouting": false, "express": true,
                "low_latency": false,
                "priority": qos::priorities(),
                "congestion_control": qos::congestion_summary(true),
                "reliability": "reliable (TCP link)",
            },
            "faults": {
                "delay_us": faults.delay_us, "delay_from_s": faults.delay_from_s,
                "delay_until_s": faults.delay_until_s,
                "delay_on": faults.delay_services, "loss": faults.loss, "loss_on": faults.loss_services,
            },
        });
        assert_eq!(serde_json::to_value(typed).unwrap(), before);
    }
}
