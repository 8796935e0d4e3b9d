//! The recorder's iceoryx2 subscriptions, and the live view's server.

use crate::run_loop::Ports;
use anyhow::Result;
use flightlog::Contents;
use iceoryx2::node::Node;
use recorder::live::{Decimation, LiveServer};
use runtime::ipc::{self, Svc};
use shared_types::services;
use std::net::SocketAddr;

/// Subscribes to the run's states, commands, references and cycle reports of a fleet of
/// `vehicles`, with the buffers of [`ipc::Buffers::for_fleet`]; and to the sensor samples of a
/// log with [`Contents::sensors`], the estimates and the estimator's statuses of one with
/// [`Contents::estimator`] (the scenario's `[sensors]` and `[estimator]`: the services of a run
/// without them are not opened).
pub fn open(node: &Node<Svc>, vehicles: u32, contents: Contents) -> Result<Ports> {
    let b = ipc::Buffers::for_fleet(vehicles);
    Ok(Ports {
        sensors: contents
            .sensors
            .then(|| ipc::subscriber(node, services::SENSORS, b.sensors, b.sensors, vehicles))
            .transpose()?,
        estimates: contents
            .estimator
            .then(|| ipc::subscriber(node, services::ESTIMATE, b.estimate, b.estimate, vehicles))
            .transpose()?,
        statuses: contents
            .estimator
            .then(|| {
                ipc::subscriber(
                    node,
                    services::ESTIMATE_STATUS,
                    b.status,
                    b.status,
                    vehicles,
                )
            })
            .transpose()?,
        states: ipc::subscriber(node, services::STATE, b.state, b.state, vehicles)?,
        commands: ipc::subscriber(node, services::COMMAND, b.command, b.command, vehicles)?,
        references: ipc::subscriber(
            node,
            services::REFERENCE,
            b.reference,
            b.reference,
            vehicles,
        )?,
        cycles: ipc::subscriber(node, services::CYCLE, b.cycle, b.cycle, vehicles)?,
        vehicles,
    })
}

/// Starts the live view's server on `addr`, its threads on the recorder's CPU `core`.
pub fn start_live(
    addr: SocketAddr,
    decimation: Decimation,
    core: Option<usize>,
) -> Result<LiveServer> {
    // The server's threads are started on the recorder's CPU, before the recorder's thread
    // takes its real-time priority: they keep the normal priority, below the file's writing
    // whenever SCHED_FIFO is granted (launch.sh as root: --fifo 10).
    let placement = runtime::realtime::RtSettings {
        core,
        ..Default::default()
    };
    for w in runtime::realtime::apply(&placement) {
        eprintln!("quadsim-recorder: warning: {w}");
    }
    let server = LiveServer::start(addr, decimation)?;
    eprintln!(
        "quadsim-recorder: live view on ws://{} (per-tick topics every {} ticks)",
        server.address(),
        decimation.every()
    );
    Ok(server)
}
