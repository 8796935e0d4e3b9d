//! The plant's iceoryx2 ports: the states and cycle reports it publishes, the commands it
//! takes, and the wait for a controller at start-up.

use crate::args::Cli;
use crate::run_loop::Ports;
use anyhow::{bail, Context, Result};
use iceoryx2::node::Node;
use runtime::ipc::{self, Sender, Svc};
use shared_types::{
    services, ActuatorCommand, CycleReport, EstimateStatus, SensorSample, VehicleState,
};
use std::time::Duration;

/// Opens the ports of a fleet of `vehicles` on `node`, and the loop's helper thread.
pub fn open<'n>(node: &'n Node<Svc>, cli: &Cli, vehicles: u32, sensors: bool) -> Result<Ports<'n>> {
    let buffers = ipc::Buffers::for_fleet(vehicles);
    Ok(Ports {
        sensors: sensors
            .then(|| {
                Sender::<SensorSample>::new(
                    node,
                    services::SENSORS,
                    buffers.sensors,
                    vehicles,
                    vehicles as usize,
                    Some(services::SENSORS_EVENT),
                )
            })
            .transpose()?,
        statuses: sensors
            .then(|| {
                ipc::subscriber::<EstimateStatus, _>(
                    node,
                    services::ESTIMATE_STATUS,
                    buffers.status,
                    64.min(buffers.status),
                    vehicles,
                )
            })
            .transpose()?,
        states: Sender::<VehicleState>::new(
            node,
            services::STATE,
            buffers.state,
            vehicles,
            vehicles as usize,
            Some(services::STATE_EVENT),
        )?,
        cycles: Sender::<CycleReport>::new(
            node,
            services::CYCLE,
            buffers.cycle,
            vehicles,
            vehicles as usize,
            None,
        )?,
        commands: ipc::subscriber::<ActuatorCommand, _>(
            node,
            services::COMMAND,
            buffers.command,
            64.min(buffers.command),
            vehicles,
        )?,
        command_event: ipc::listener(node, services::COMMAND_EVENT)?,
        crew: cli
            .common
            .crew("plant-helper")
            .context("starting the plant's helper thread")?,
    })
}

/// Waits `--startup-timeout` for a controller (a subscriber of the states, or of the sensors
/// through an estimator, and a publisher of the commands). Ok(false): a termination was asked meanwhile; an error: none came.
pub fn wait_for_controller(
    node: &Node<Svc>,
    ports: &Ports<'_>,
    cli: &Cli,
    vehicles: u32,
) -> Result<bool> {
    let buffers = ipc::Buffers::for_fleet(vehicles);
    let timeout = Duration::from_secs_f64(cli.startup_timeout);
    let controller_up = ipc::wait_until(timeout, || {
        let (mut subs, _) = ports.states.peers()?;
        if let Some(sensors) = ports.sensors.as_ref() {
            subs += sensors.peers()?.0;
        }
        let (_, pubs) =
            ipc::peers::<ActuatorCommand, _>(node, services::COMMAND, buffers.command, vehicles)?;
        Ok(subs > 0 && pubs > 0)
    })?;
    if !controller_up {
        if ipc::termination_requested() {
            return Ok(false);
        }
        bail!(
            "no controller after {} s: start controller-proc with --prefix {} first (or use ./launch.sh)",
            cli.startup_timeout,
            cli.common.prefix
        );
    }
    Ok(true)
}
