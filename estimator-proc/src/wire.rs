//! The estimator's iceoryx2 ports: the sensor samples it takes from the plant, the estimates
//! it publishes for the controller and the statuses for the plant's deadline accounting.

use crate::run_loop::Ports;
use anyhow::Result;
use iceoryx2::node::Node;
use runtime::ipc::{self, Sender, Svc};
use shared_types::{services, EstimateStatus, SensorSample, VehicleState};

/// Opens the ports of a fleet of `vehicles` on `node`.
pub fn open(node: &Node<Svc>, vehicles: u32) -> Result<Ports<'_>> {
    let buffers = ipc::Buffers::for_fleet(vehicles);
    Ok(Ports {
        sensors: ipc::subscriber::<SensorSample, _>(
            node,
            services::SENSORS,
            buffers.sensors,
            buffers.sensors,
            vehicles,
        )?,
        sensor_event: ipc::listener(node, services::SENSORS_EVENT)?,
        statuses: Sender::<EstimateStatus>::new(
            node,
            services::ESTIMATE_STATUS,
            buffers.status,
            vehicles,
            vehicles as usize,
            None,
        )?,
        estimates: Sender::<VehicleState>::new(
            node,
            services::ESTIMATE,
            buffers.estimate,
            vehicles,
            vehicles as usize,
            Some(services::ESTIMATE_EVENT),
        )?,
    })
}
