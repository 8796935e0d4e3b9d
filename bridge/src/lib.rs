//! quadsim-bridge, the library of the `quadsim-bridge` binary.
//!
//! The pure parts, here and in [`frame`] and [`qos`]: which services a host exports or
//! imports, the frame a sample travels in over Zenoh, the Zenoh QoS of each service, the hello
//! both bridges exchange (the contract check), the link's fault injection and the per-service
//! link accounting. No IPC, no clock: every time is an argument. [`report`] fills the
//! bridge's report, `bridge-<side>.json`.
//!
//! The forwarding engine, in [`link`]: the service threads between iceoryx2 and Zenoh, the
//! hello handshake, the liveness mirror and the end of the run.
//!
//! A run spread over two hosts has one bridge per host. Each bridge knows which processes run
//! on its host (`--here`); a service whose publisher is here and one of whose subscribers is
//! not is exported (iceoryx2 -> Zenoh), one whose publisher is not here and one of whose
//! subscribers is, imported (Zenoh -> iceoryx2, with the service's wake-up event).

pub mod frame;
pub mod link;
pub mod qos;
pub mod report;

pub use frame::{decode, encode, Frame, FrameError, FRAME_HEADER, FRAME_MAGIC};
pub use link::{Link, LinkError, LinkSettings};

use serde::{Deserialize, Serialize};
use shared_types::wire::Described;
use shared_types::{
    ActuatorCommand, CycleReport, ReferenceRequest, ReferenceSample, VehicleState, CONTRACT_VERSION,
};

/// The processes of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    Plant,
    Controller,
    Planner,
    Recorder,
}

impl Role {
    pub const ALL: [Role; 4] = [Role::Plant, Role::Controller, Role::Planner, Role::Recorder];

    /// The iceoryx2 node name of the process (the watchdogs look peers up by it).
    pub fn node_name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Controller => "controller",
            Role::Planner => "planner",
            Role::Recorder => "recorder",
        }
    }

    /// The role of a node name, if it is one.
    pub fn of_name(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.node_name() == name)
    }
}

/// Errors of the bridge's settings and of the peer's hello.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BridgeError {
    #[error("--here/--there {0:?}: unknown process; valid: plant, controller, planner, recorder")]
    UnknownRole(String),
    #[error("--here/--there names no process; give the processes of the host, e.g. --here plant,planner,recorder")]
    NoRole,
    #[error(
        "--{option} {value:?}: unknown service; valid: state, command, reference, request, cycle"
    )]
    UnknownService { option: &'static str, value: String },
    #[error("--loss {0}: not a fraction in [0, 1)")]
    Loss(f64),
    #[error("--delay-from {from} s is after --delay-until {until} s")]
    DelayWindow { from: f64, until: f64 },
    #[error(
        "the peer bridge has contract v{theirs}, this one v{ours}; build both hosts from one checkout"
    )]
    ContractVersion { ours: u32, theirs: u32 },
    #[error("the peer bridge runs a fleet of {theirs} vehicles, this one {ours}; give both the same --vehicles")]
    FleetSize { ours: u32, theirs: u32 },
    #[error("the peer bridge's {name} is {theirs_type} of {theirs_size} bytes, this one's {ours_type} of {ours_size} bytes")]
    Layout {
        name: &'static str,
        ours_type: String,
        ours_size: usize,
        theirs_type: String,
        theirs_size: usize,
    },
    #[error("the peer bridge runs a {theirs} run, this one a {ours} run; give both the same mode (--lockstep)")]
    Mode {
        ours: &'static str,
        theirs: &'static str,
    },
    #[error("both bridges say {0} runs on their host; a process runs on one host only")]
    SameRole(&'static str),
    #[error("this bridge expects the other host to run {expected}, the peer bridge's host runs {theirs}; give both bridges matching --here and --there")]
    Placement { expected: String, theirs: String },
}

/// The services a bridge forwards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Service {
    State,
    Command,
    Reference,
    Request,
    Cycle,
}

impl Service {
    pub const ALL: [Service; 5] = [
        Service::State,
        Service::Command,
        Service::Reference,
        Service::Request,
        Service::Cycle,
    ];

    /// Short name (Zenoh key suffix, report key, option value).
    pub fn key(self) -> &'static str {
        match self {
            Service::State => "state",
            Service::Command => "command",
            Service::Reference => "reference",
            Service::Request => "request",
            Service::Cycle => "cycle",
        }
    }

    pub fn parse(option: &'static str, value: &str) -> Result<Service, BridgeError> {
        Service::ALL
            .into_iter()
            .find(|s| s.key() == value)
            .ok_or_else(|| BridgeError::UnknownService {
                option,
                value: value.to_string(),
            })
    }

    /// The iceoryx2 service name of the contract.
    pub fn iceoryx_name(self) -> &'static str {
        use shared_types::services as s;
        match self {
            Service::State => s::STATE,
            Service::Command => s::COMMAND,
            Service::Reference => s::REFERENCE,
            Service::Request => s::REFERENCE_REQUEST,
            Service::Cycle => s::CYCLE,
        }
    }

    /// The event service its receivers wait on (none: they poll).
    pub fn event(self) -> Option<&'static str> {
        use shared_types::services as s;
        match self {
            Service::State => Some(s::STATE_EVENT),
            Service::Command => Some(s::COMMAND_EVENT),
            Service::Reference => Some(s::REFERENCE_EVENT),
            Service::Request => Some(s::REFERENCE_REQUEST_EVENT),
            Service::Cycle => None,
        }
    }

    /// Who publishes it.
    pub fn publisher(self) -> Role {
        match self {
            Service::State | Service::Cycle => Role::Plant,
            Service::Command | Service::Request => Role::Controller,
            Service::Reference => Role::Planner,
        }
    }

    /// Who subscribes to it.
    pub fn subscribers(self) -> &'static [Role] {
        match self {
            Service::State => &[Role::Controller, Role::Recorder],
            Service::Command => &[Role::Plant, Role::Recorder],
            Service::Reference => &[Role::Controller, Role::Recorder],
            Service::Request => &[Role::Planner],
            Service::Cycle => &[Role::Recorder],
        }
    }

    /// The iceoryx2 type name and size of one entry.
    pub fn entry(self) -> (&'static str, usize) {
        let l = match self {
            Service::State => VehicleState::LAYOUT,
            Service::Command => ActuatorCommand::LAYOUT,
            Service::Reference => ReferenceSample::LAYOUT,
            Service::Request => ReferenceRequest::LAYOUT,
            Service::Cycle => CycleReport::LAYOUT,
        };
        (l.type_name, l.size)
    }

    /// Entries per sample for a fleet of `vehicles` (references and requests: one).
    pub fn max_entries(self, vehicles: u32) -> usize {
        match self {
            Service::Reference | Service::Request => 1,
            _ => vehicles.max(1) as usize,
        }
    }

    /// Does a frame of this service carry several samples (of one entry each)? References and
    /// requests come in bursts (a planner's answer is hundreds of references): packed, a
    /// burst is one Zenoh message, one write and one wake-up, instead of hundreds.
    pub fn packs(self) -> bool {
        matches!(self, Service::Reference | Service::Request)
    }

    /// Entries one frame may carry: a sample's for the loop's services, as many one-entry
    /// samples as fit one Zenoh batch (at most [`MAX_PACK`]) for those that [`pack`](Self::packs).
    pub fn frame_entries(self, vehicles: u32) -> usize {
        if self.packs() {
            ((ZENOH_BATCH - FRAME_HEADER) / self.entry().1).clamp(1, MAX_PACK)
        } else {
            self.max_entries(vehicles)
        }
    }

    /// The Zenoh key of the service in run `run`.
    pub fn zenoh_key(self, run: &str) -> String {
        format!("quadsim/{run}/{}", self.key())
    }
}

/// What a bridge does with a service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Direction {
    /// iceoryx2 of this host -> Zenoh.
    Export,
    /// Zenoh -> iceoryx2 of this host.
    Import,
    /// Not bridged (every party on one host, or none here).
    Local,
}

/// The processes of this host, from `--here plant,planner,recorder`.
pub fn parse_here(list: &str) -> Result<Vec<Role>, BridgeError> {
    let mut roles = Vec::new();
    for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
        let role = Role::of_name(name).ok_or_else(|| BridgeError::UnknownRole(name.to_string()))?;
        if !roles.contains(&role) {
            roles.push(role);
        }
    }
    if roles.is_empty() {
        return Err(BridgeError::NoRole);
    }
    roles.sort();
    Ok(roles)
}

/// The processes not in `here` (the other host's, unless told otherwise).
pub fn others(here: &[Role]) -> Vec<Role> {
    Role::ALL
        .into_iter()
        .filter(|r| !here.contains(r))
        .collect()
}

/// Comma-separated node names of `roles` ("nothing" for none).
pub fn role_list(roles: &[Role]) -> String {
    if roles.is_empty() {
        return "nothing".into();
    }
    roles
        .iter()
        .map(|r| r.node_name())
        .collect::<Vec<_>>()
        .join(",")
}

/// Node names of `roles`, separated by ", " (the bridge's messages).
pub fn role_names(roles: &[Role]) -> String {
    roles
        .iter()
        .map(|r| r.node_name())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The services of a comma-separated `list` given to `--option` (e.g. `--loss-on state,command`).
pub fn parse_services(option: &'static str, list: &str) -> Result<Vec<Service>, BridgeError> {
    list.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| Service::parse(option, s))
        .collect()
}

/// What this host's bridge does with `service`, the processes of this host being `here` and
/// those of the other host `there` (a process on neither, e.g. a run without recorder, is
/// nobody's to forward to).
pub fn direction(service: Service, here: &[Role], there: &[Role]) -> Direction {
    let publisher_here = here.contains(&service.publisher());
    let publisher_there = there.contains(&service.publisher());
    let subscriber_here = service.subscribers().iter().any(|r| here.contains(r));
    let subscriber_there = service.subscribers().iter().any(|r| there.contains(r));
    if publisher_here && subscriber_there {
        Direction::Export
    } else if publisher_there && subscriber_here {
        Direction::Import
    } else {
        Direction::Local
    }
}

/// The side of a bridge (the name of its hello, of its report and in its messages): the
/// plant's host, or the other one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Side {
    PlantHost,
    RemoteHost,
}

impl Side {
    /// The side of the host of the processes `here`.
    pub fn of(here: &[Role]) -> Side {
        if here.contains(&Role::Plant) {
            Side::PlantHost
        } else {
            Side::RemoteHost
        }
    }

    /// The side of the peer bridge.
    pub fn peer(self) -> Side {
        match self {
            Side::PlantHost => Side::RemoteHost,
            Side::RemoteHost => Side::PlantHost,
        }
    }

    /// Its name, as serialized.
    pub fn as_str(self) -> &'static str {
        match self {
            Side::PlantHost => "plant-host",
            Side::RemoteHost => "remote-host",
        }
    }
}

impl std::fmt::Display for Side {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl PartialEq<&str> for Side {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

/// The side of the host of the processes `here` ([`Side::of`]).
pub fn side(here: &[Role]) -> Side {
    Side::of(here)
}

/// What a bridge tells its peer before anything is forwarded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hello {
    pub contract_version: u32,
    pub vehicles: u32,
    pub lockstep: bool,
    pub here: Vec<Role>,
    /// The processes this bridge expects on the other host.
    pub there: Vec<Role>,
    /// Every service's entry: (iceoryx2 type name, size in bytes).
    pub entries: Vec<(Service, String, usize)>,
}

impl Hello {
    pub fn new(vehicles: u32, lockstep: bool, here: &[Role]) -> Self {
        Self::with_version(CONTRACT_VERSION, vehicles, lockstep, here)
    }

    pub fn with_version(version: u32, vehicles: u32, lockstep: bool, here: &[Role]) -> Self {
        Self {
            contract_version: version,
            vehicles,
            lockstep,
            here: here.to_vec(),
            there: others(here),
            entries: Service::ALL
                .into_iter()
                .map(|s| {
                    let (name, size) = s.entry();
                    (s, name.to_string(), size)
                })
                .collect(),
        }
    }

    /// The same hello, expecting `there` on the other host (default: every process not here).
    pub fn expecting(mut self, there: &[Role]) -> Self {
        self.there = there.to_vec();
        self
    }

    /// Refuses a peer that disagrees, naming both values.
    pub fn check(&self, peer: &Hello) -> Result<(), BridgeError> {
        if peer.contract_version != self.contract_version {
            return Err(BridgeError::ContractVersion {
                ours: self.contract_version,
                theirs: peer.contract_version,
            });
        }
        if peer.vehicles != self.vehicles {
            return Err(BridgeError::FleetSize {
                ours: self.vehicles,
                theirs: peer.vehicles,
            });
        }
        for (service, name, size) in &self.entries {
            let theirs = peer.entries.iter().find(|(s, _, _)| s == service);
            let (theirs_type, theirs_size) = theirs
                .map(|(_, n, z)| (n.clone(), *z))
                .unwrap_or_else(|| ("nothing".to_string(), 0));
            if &theirs_type != name || theirs_size != *size {
                return Err(BridgeError::Layout {
                    name: service.key(),
                    ours_type: name.clone(),
                    ours_size: *size,
                    theirs_type,
                    theirs_size,
                });
            }
        }
        let mode = |l: bool| if l { "lockstep" } else { "real-time" };
        if peer.lockstep != self.lockstep {
            return Err(BridgeError::Mode {
                ours: mode(self.lockstep),
                theirs: mode(peer.lockstep),
            });
        }
        if let Some(r) = self.here.iter().find(|r| peer.here.contains(r)) {
            return Err(BridgeError::SameRole(r.node_name()));
        }
        if peer.here != self.there {
            return Err(BridgeError::Placement {
                expected: role_list(&self.there),
                theirs: role_list(&peer.here),
            });
        }
        Ok(())
    }
}

/// Samples one frame of a packing service carries at most.
pub const MAX_PACK: usize = 256;

/// Zenoh's largest batch, bytes: a message of the low-latency transport must fit in one
/// (it does not fragment).
pub const ZENOH_BATCH: usize = 65_535;

/// The Zenoh settings of a bridge's (and the ping-pong's) session, as (json5 key, value):
/// a peer on exactly the given endpoints, no multicast scouting, no gossip. `low_latency`
/// turns on Zenoh's low-latency unicast transport, which writes a message to the socket in
/// the sender's own thread instead of handing it to Zenoh's transmission task; it has no
/// priorities (QoS must be off) and no fragmentation (every frame must fit [`ZENOH_BATCH`]).
pub fn zenoh_settings(
    listen: &[String],
    connect: &[String],
    low_latency: bool,
) -> Vec<(&'static str, String)> {
    let list = |l: &[String]| {
        let quoted: Vec<String> = l.iter().map(|e| format!("{e:?}")).collect();
        format!("[{}]", quoted.join(", "))
    };
    let mut s = vec![
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", list(listen)),
        ("connect/endpoints", list(connect)),
        (
            "connect/retry",
            "{ period_init_ms: 50, period_max_ms: 500, period_increase_factor: 2 }".to_string(),
        ),
        ("scouting/multicast/enabled", "false".to_string()),
        ("scouting/gossip/enabled", "false".to_string()),
    ];
    if low_latency {
        s.push(("transport/unicast/lowlatency", "true".to_string()));
        s.push(("transport/unicast/qos/enabled", "false".to_string()));
    }
    s
}

/// Whether every frame of a fleet of `vehicles` fits one Zenoh batch (the low-latency
/// transport's condition): the largest sample of any service, behind its frame header.
pub fn fits_one_batch(vehicles: u32) -> bool {
    Service::ALL
        .iter()
        .all(|s| FRAME_HEADER + s.frame_entries(vehicles) * s.entry().1 <= ZENOH_BATCH)
}

/// Faults injected by the bridge into the link (`tc netem` stand-in), off by default.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkFaults {
    /// Extra delay of the imported samples of `delay_services`, us (0: none).
    pub delay_us: u64,
    /// Delay only samples whose simulated time is in [from, until), s.
    pub delay_from_s: f64,
    pub delay_until_s: Option<f64>,
    pub delay_services: Vec<Service>,
    /// Fraction of the exported samples of `loss_services` that are not sent.
    pub loss: f64,
    pub loss_services: Vec<Service>,
    /// Seed of the loss decisions (deterministic for a seed).
    pub seed: u64,
}

impl LinkFaults {
    pub fn validate(&self) -> Result<(), BridgeError> {
        if !(0.0..1.0).contains(&self.loss) {
            return Err(BridgeError::Loss(self.loss));
        }
        if let Some(until) = self.delay_until_s {
            if until < self.delay_from_s {
                return Err(BridgeError::DelayWindow {
                    from: self.delay_from_s,
                    until,
                });
            }
        }
        Ok(())
    }

    /// The delay of an imported sample of `service` stamped with simulated time `sim_ns`.
    pub fn delay_ns(&self, service: Service, sim_ns: u64) -> u64 {
        if self.delay_us == 0 || !self.delay_services.contains(&service) {
            return 0;
        }
        let t = sim_ns as f64 * 1e-9;
        let after = t >= self.delay_from_s;
        let before = self.delay_until_s.is_none_or(|u| t < u);
        if after && before {
            self.delay_us * 1000
        } else {
            0
        }
    }

    /// Is the exported sample number `seq` of `service` lost?
    pub fn drops(&self, service: Service, seq: u64) -> bool {
        if self.loss <= 0.0 || !self.loss_services.contains(&service) {
            return false;
        }
        let salt = service as u64 + 1;
        uniform(self.seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ seq) < self.loss
    }
}

/// A number in [0, 1) from `x` (splitmix64's finalizer).
fn uniform(x: u64) -> f64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

/// The accounting of one imported service: sequence gaps are losses on the link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ImportCounts {
    /// Frames received and published into iceoryx2.
    pub forwarded: u64,
    /// Samples published into iceoryx2 (a packed frame of references carries several).
    pub samples: u64,
    /// Frames the exporter sent that never came (gaps in its sequence numbers).
    pub lost: u64,
    /// Frames that came out of order or twice (not forwarded).
    pub stale: u64,
    /// Frames refused (bad frame, another contract or fleet size in an entry).
    pub refused: u64,
    /// Frames held back by the injected delay.
    pub delayed: u64,
    /// The exporter restarted (its sequence numbers began again).
    pub restarts: u64,
    #[serde(skip)]
    next: Option<u64>,
}

impl ImportCounts {
    /// Books frame `seq`; false when it is stale (not to be forwarded).
    pub fn arrived(&mut self, seq: u64) -> bool {
        match self.next {
            Some(next) if seq < next => {
                if seq == 0 {
                    self.restarts += 1;
                    self.next = Some(1);
                    return true;
                }
                self.stale += 1;
                false
            }
            Some(next) => {
                self.lost += seq - next;
                self.next = Some(seq + 1);
                true
            }
            None => {
                // The first frame: the exporter may have sent some before this bridge listened.
                self.lost += seq;
                self.next = Some(seq + 1);
                true
            }
        }
    }
}

/// The accounting of one exported service.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ExportCounts {
    /// Samples taken from iceoryx2.
    pub received: u64,
    /// Frames put on Zenoh.
    pub sent: u64,
    /// Frames not sent by the injected loss.
    pub injected_losses: u64,
    /// Frames Zenoh refused to send (an error of the put).
    pub send_errors: u64,
    /// Samples lost in the bridge's own iceoryx2 subscriber buffer (gaps in `header.seq` of
    /// a state or reference; only counted where seq is consecutive).
    pub subscriber_gaps: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_controller_on_another_host_bridges_states_commands_references_and_requests() {
        let plant_host = parse_here("plant,planner,recorder").unwrap();
        let remote = parse_here("controller").unwrap();
        use Direction::*;
        let table: Vec<_> = Service::ALL
            .iter()
            .map(|&s| {
                (
                    s.key(),
                    direction(s, &plant_host, &remote),
                    direction(s, &remote, &plant_host),
                )
            })
            .collect();
        assert_eq!(
            table,
            vec![
                ("state", Export, Import),
                ("command", Import, Export),
                ("reference", Export, Import),
                ("request", Import, Export),
                ("cycle", Local, Local),
            ]
        );
        assert_eq!(side(&plant_host), "plant-host");
        assert_eq!(side(&remote), "remote-host");
    }

    #[test]
    fn without_a_recorder_nothing_is_forwarded_for_it() {
        let plant_host = parse_here("plant,planner").unwrap();
        let remote = parse_here("controller").unwrap();
        assert_eq!(
            direction(Service::Cycle, &plant_host, &remote),
            Direction::Local
        );
        assert_eq!(
            direction(Service::Cycle, &plant_host, &others(&plant_host)),
            Direction::Export
        );
        assert_eq!(
            direction(Service::Reference, &remote, &plant_host),
            Direction::Import
        );
    }

    #[test]
    fn the_zenoh_settings_name_only_the_given_endpoints_and_low_latency_turns_qos_off() {
        let s = zenoh_settings(&["tcp/10.77.0.1:7447".into()], &[], false);
        let get = |s: &[(&str, String)], k: &str| {
            s.iter().find(|(key, _)| *key == k).map(|(_, v)| v.clone())
        };
        assert_eq!(
            get(&s, "listen/endpoints").unwrap(),
            r#"["tcp/10.77.0.1:7447"]"#
        );
        assert_eq!(get(&s, "connect/endpoints").unwrap(), "[]");
        assert_eq!(get(&s, "scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(get(&s, "transport/unicast/lowlatency"), None);
        let l = zenoh_settings(&[], &["tcp/10.77.0.1:7447".into()], true);
        assert_eq!(get(&l, "transport/unicast/lowlatency").unwrap(), "true");
        assert_eq!(get(&l, "transport/unicast/qos/enabled").unwrap(), "false");
    }

    #[test]
    fn a_burst_of_references_fits_one_frame_and_the_loop_s_samples_one_each() {
        assert!(Service::Reference.frame_entries(1) > 100);
        assert!(Service::Request.frame_entries(1) > 1);
        assert_eq!(Service::State.frame_entries(4), 4);
        assert_eq!(Service::Command.frame_entries(1), 1);
        for s in Service::ALL {
            assert!(
                FRAME_HEADER + s.frame_entries(1) * s.entry().1 <= ZENOH_BATCH,
                "{s:?}"
            );
        }
    }

    #[test]
    fn a_small_fleet_fits_one_zenoh_batch_and_a_large_one_does_not() {
        assert!(fits_one_batch(1));
        assert!(!fits_one_batch(1000));
    }

    #[test]
    fn a_remote_recorder_gets_everything_and_sends_nothing() {
        let remote = parse_here("recorder").unwrap();
        for s in Service::ALL {
            let d = direction(s, &remote, &others(&remote));
            if s == Service::Request {
                assert_eq!(d, Direction::Local);
            } else {
                assert_eq!(d, Direction::Import, "{s:?}");
            }
        }
    }

    #[test]
    fn unknown_processes_and_services_are_refused_by_name() {
        assert_eq!(
            parse_here("plant,pilot"),
            Err(BridgeError::UnknownRole("pilot".into()))
        );
        assert_eq!(parse_here(" , "), Err(BridgeError::NoRole));
        let e = Service::parse("loss-on", "states").unwrap_err();
        assert!(e.to_string().contains("\"states\""), "{e}");
        assert!(e.to_string().contains("state, command"), "{e}");
    }

    #[test]
    fn a_peer_of_another_contract_fleet_or_mode_is_refused_naming_both() {
        let here = parse_here("plant,planner").unwrap();
        let there = parse_here("controller").unwrap();
        let ours = Hello::new(1, false, &here).expecting(&there);
        assert_eq!(ours.check(&Hello::new(1, false, &there)), Ok(()));
        let e = ours
            .check(&Hello::new(
                1,
                false,
                &parse_here("controller,recorder").unwrap(),
            ))
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "this bridge expects the other host to run controller, the peer bridge's host runs controller,recorder; give both bridges matching --here and --there"
        );
        let e = ours
            .check(&Hello::with_version(99, 1, false, &there))
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("the peer bridge has contract v99, this one v{CONTRACT_VERSION}; build both hosts from one checkout")
        );
        let e = ours.check(&Hello::new(8, false, &there)).unwrap_err();
        assert!(
            e.to_string().contains("fleet of 8 vehicles, this one 1"),
            "{e}"
        );
        let e = ours.check(&Hello::new(1, true, &there)).unwrap_err();
        assert!(
            e.to_string()
                .contains("a lockstep run, this one a real-time run"),
            "{e}"
        );
        let mut odd = Hello::new(1, false, &there);
        odd.entries[1].2 += 8;
        let e = ours.check(&odd).unwrap_err();
        let size = std::mem::size_of::<shared_types::ActuatorCommand>();
        let expected = format!(
            "command is quadsim::ActuatorCommand of {} bytes, this one's quadsim::ActuatorCommand of {size} bytes",
            size + 8
        );
        assert!(e.to_string().contains(&expected), "{e}");
        let e = ours.check(&Hello::new(1, false, &here)).unwrap_err();
        assert_eq!(e, BridgeError::SameRole("plant"));
    }

    #[test]
    fn gaps_are_losses_and_old_frames_are_stale() {
        let mut c = ImportCounts::default();
        assert!(c.arrived(0));
        assert!(c.arrived(1));
        assert!(c.arrived(4));
        assert_eq!(c.lost, 2);
        assert!(!c.arrived(3));
        assert_eq!(c.stale, 1);
        assert!(c.arrived(0), "a restarted exporter starts again at 0");
        assert_eq!(c.restarts, 1);
        assert!(c.arrived(1));
        assert_eq!(c.lost, 2);
    }

    #[test]
    fn injected_loss_is_about_its_fraction_and_delay_keeps_to_its_window() {
        let f = LinkFaults {
            loss: 0.01,
            loss_services: vec![Service::State],
            delay_us: 2000,
            delay_from_s: 5.0,
            delay_until_s: Some(6.0),
            delay_services: vec![Service::Command],
            ..Default::default()
        };
        f.validate().unwrap();
        let lost = (0..100_000).filter(|&k| f.drops(Service::State, k)).count();
        assert!((800..1200).contains(&lost), "{lost}");
        assert!(!(0..1000).any(|k| f.drops(Service::Command, k)));
        assert_eq!(f.delay_ns(Service::Command, 4_999_000_000), 0);
        assert_eq!(f.delay_ns(Service::Command, 5_000_000_000), 2_000_000);
        assert_eq!(f.delay_ns(Service::Command, 6_000_000_000), 0);
        assert_eq!(f.delay_ns(Service::State, 5_500_000_000), 0);
        assert_eq!(
            LinkFaults {
                loss: 1.0,
                ..Default::default()
            }
            .validate(),
            Err(BridgeError::Loss(1.0))
        );
    }
}
