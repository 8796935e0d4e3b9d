//! The planner's iceoryx2 side: the refusal of a prefix in use, and its ports (the references
//! it publishes, the controller's requests and their event).

use anyhow::{bail, Result};

use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use runtime::ipc::{self, Config, Sender, Svc};
use shared_types::{services, ReferenceRequest, ReferenceSample};

/// The planner's ports.
pub struct Ports<'n> {
    pub references: Sender<'n, ReferenceSample>,
    pub requests: Subscriber<Svc, [ReferenceRequest], ()>,
    pub request_event: Listener<Svc>,
}

/// Refuses to start when any live quadsim process already uses `prefix` (`--exclusive`);
/// cleans up the dead nodes of an earlier run under it.
pub fn refuse_prefix_in_use(cfg: &Config, prefix: &str) -> Result<()> {
    let (alive, cleaned) = ipc::live_nodes(cfg)?;
    if cleaned > 0 {
        eprintln!(
            "planner-proc: cleaned up {cleaned} dead node(s) of an earlier run under prefix {prefix}"
        );
    }
    if !alive.is_empty() {
        bail!(
            "prefix {prefix} is in use by running processes ({}); stop that run or choose another --prefix",
            alive.join(", ")
        );
    }
    Ok(())
}

/// Opens the ports of a fleet of `vehicles` on `node`.
pub fn open(node: &Node<Svc>, vehicles: u32) -> Result<Ports<'_>> {
    let buffers = ipc::Buffers::for_fleet(vehicles);
    Ok(Ports {
        references: Sender::<ReferenceSample>::new(
            node,
            services::REFERENCE,
            buffers.reference,
            vehicles,
            1,
            Some(services::REFERENCE_EVENT),
        )?,
        requests: ipc::subscriber::<ReferenceRequest, _>(
            node,
            services::REFERENCE_REQUEST,
            buffers.request,
            buffers.request,
            vehicles,
        )?,
        request_event: ipc::listener(node, services::REFERENCE_REQUEST_EVENT)?,
    })
}
