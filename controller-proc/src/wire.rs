//! The controller's iceoryx2 ports: the states it answers (the plant's, or the estimator's
//! estimates: the same samples), the commands it publishes, the references it takes and asks
//! for; and the start-up wait for the planner's first window.

use crate::run_loop::Ports;
use anyhow::{bail, Context, Result};
use controller::node::ControllerNode;
use controller::ControlLaw;
use iceoryx2::node::Node;
use runtime::cli::CommonArgs;
use runtime::ipc::{self, Sender, Svc};
use shared_types::{services, ActuatorCommand, ReferenceRequest, ReferenceSample, VehicleState};
use std::time::Duration;

/// Opens the ports of a fleet of `vehicles` on `node` (a reference buffer for `lead` ticks
/// ahead; the estimator's estimates as the states when `estimate`), and the loop's helper
/// thread.
pub fn open<'n>(
    node: &'n Node<Svc>,
    common: &CommonArgs,
    vehicles: u32,
    lead: usize,
    estimate: bool,
) -> Result<Ports<'n>> {
    let buffers = ipc::Buffers::for_fleet(vehicles);
    let (input, input_event) = services::controller_input(estimate);
    let buffer = if estimate {
        buffers.estimate
    } else {
        buffers.state
    };
    Ok(Ports {
        states: ipc::subscriber::<VehicleState, _>(node, input, buffer, buffer, vehicles)?,
        state_event: ipc::listener(node, input_event)?,
        commands: Sender::<ActuatorCommand>::new(
            node,
            services::COMMAND,
            buffers.command,
            vehicles,
            vehicles as usize,
            Some(services::COMMAND_EVENT),
        )?,
        references: ipc::subscriber::<ReferenceSample, _>(
            node,
            services::REFERENCE,
            buffers.reference,
            (2 * lead + 64).min(buffers.reference),
            vehicles,
        )?,
        reference_event: ipc::listener(node, services::REFERENCE_EVENT)?,
        requests: Sender::<ReferenceRequest>::new(
            node,
            services::REFERENCE_REQUEST,
            buffers.request,
            vehicles,
            1,
            Some(services::REFERENCE_REQUEST_EVENT),
        )?,
        version: common.version(),
        vehicles,
        crew: common
            .crew("controller-helper")
            .context("starting the controller's helper thread")?,
    })
}

/// Start-up: the planner must be there within `timeout` s and fill the first window.
/// Ok(false): a termination was asked meanwhile.
pub fn start_up<L: ControlLaw>(
    ports: &mut Ports<'_>,
    node: &mut ControllerNode<L>,
    timeout_s: f64,
    prefix: &str,
) -> Result<bool> {
    let timeout = Duration::from_secs_f64(timeout_s);
    if !ipc::wait_until(timeout, || Ok(ports.requests.peers()?.0 > 0))? {
        bail!(
            "no planner after {timeout_s} s: start planner-proc with --prefix {prefix} first (or use ./launch.sh)"
        );
    }
    let first = node.first_request();
    ports.request(first, 0)?;
    if !ports.wait_for_references(node, |n| n.has_references(), timeout)? {
        if ipc::termination_requested() {
            return Ok(false);
        }
        bail!("the planner did not publish the first reference within {timeout_s} s");
    }
    Ok(true)
}
