//! `bridge-<side>.json`: what one host's bridge did (bridge's `main.rs` fills it). The run
//! summary does not read it.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The bridge's own fields of `bridge-plant-host.json` or `bridge-remote-host.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Bridge {
    /// `plant-host` or `remote-host`.
    pub side: String,
    /// The processes of this host (`plant`, `controller`, `planner`, `recorder`).
    pub here: Vec<String>,
    /// The processes the peer bridge said are on its host.
    pub peer_here: Vec<String>,
    /// The processes this bridge expected on the other host.
    pub there: Vec<String>,
    /// The run's name on Zenoh (keys `quadsim/<run>/...`).
    pub run: String,
    /// `end of run`, `interrupted` or `failed`.
    pub outcome: String,
    /// Why forwarding threads failed.
    pub failures: Vec<String>,
    /// Frames lost on the link, all services.
    pub lost_frames: u64,
    /// Every bridged service's report by its key (`direction`, `counts`, and for an import
    /// `one_way_us`): the forwarding engine's own counters, kept as JSON (nothing reads into
    /// them but the tests, by JSON pointer).
    pub services: BTreeMap<String, serde_json::Value>,
    /// The Zenoh session's settings.
    pub zenoh: Zenoh,
    /// The link faults injected.
    pub faults: Faults,
}

/// The Zenoh session's settings.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Zenoh {
    /// Always `peer`.
    pub mode: String,
    /// Endpoints listened on, and connected to.
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// Always false: the peers are given.
    pub multicast_scouting: bool,
    /// Zenoh's express flag (no batching).
    pub express: bool,
    /// Zenoh's low-latency transport.
    pub low_latency: bool,
    /// Every service's priority by its key.
    pub priority: BTreeMap<String, String>,
    /// The congestion control of the services, in words.
    pub congestion_control: String,
    /// The link's reliability, in words.
    pub reliability: String,
}

/// The link faults injected (`bridge::LinkFaults`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Faults {
    /// Delay of the imported samples of `delay_on`, µs (0: none).
    pub delay_us: u64,
    /// Delay only samples whose simulated time is in [from, until), s (until null: the end).
    pub delay_from_s: f64,
    pub delay_until_s: Option<f64>,
    /// The services whose imports are delayed.
    pub delay_on: Vec<String>,
    /// Fraction of the exported samples of `loss_on` not sent.
    pub loss: f64,
    /// The services whose exports are lost.
    pub loss_on: Vec<String>,
}
