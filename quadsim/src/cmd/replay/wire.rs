//! The replay through the real `controller-proc`: this process plays the plant (publishes each
//! recorded state, waits for its command) and the planner (serves every reference request from
//! the recorded references), over iceoryx2 in lockstep (lossless delivery).

use super::Cli;
use crate::replay::{self, Controller, Outcome, Plan, Recorded, ReplayError};
use anyhow::{anyhow, bail, Context, Result};
use runtime::clock::monotonic_ns;
use runtime::ipc::{self, Delivery, Sender, Svc};
use shared_types::config::Scenario;
use shared_types::{
    services, ActuatorCommand, ReferenceRequest, ReferenceSample, VehicleState, FLAG_END_OF_RUN,
    FLAG_LOCKSTEP,
};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

type Subscriber<T> = iceoryx2::port::subscriber::Subscriber<Svc, [T], ()>;
type Listener = iceoryx2::port::listener::Listener<Svc>;

/// The plant's and the planner's ports, and the controller process.
struct Wire<'n, 'r> {
    states: Sender<'n, VehicleState>,
    commands: Subscriber<ActuatorCommand>,
    command_event: Listener,
    references: Sender<'n, ReferenceSample>,
    requests: Subscriber<ReferenceRequest>,
    request_event: Listener,
    recorded: &'r BTreeMap<u64, ReferenceSample>,
    child: Child,
    timeout_ns: u64,
    /// Requests served (the first one says the controller is up).
    requests_served: u64,
    last_tick: Option<u64>,
}

fn transport(e: impl std::fmt::Display) -> ReplayError {
    ReplayError::Transport(e.to_string())
}

impl Wire<'_, '_> {
    /// Publishes the recorded references of every request received.
    fn serve(&mut self) -> Result<(), ReplayError> {
        ipc::drain(&self.request_event);
        let mut any = false;
        while let Some(sample) = self
            .requests
            .receive()
            .map_err(|e| transport(format!("{e:?}")))?
        {
            for r in sample.payload() {
                self.requests_served += 1;
                if r.header.flags & FLAG_END_OF_RUN != 0 {
                    continue;
                }
                for (_, reference) in self.recorded.range(r.from..r.horizon) {
                    let mut x = *reference;
                    x.header.publish_time_ns = monotonic_ns();
                    self.references.publish(&[x]).map_err(transport)?;
                    any = true;
                }
            }
        }
        if any {
            self.references.notify();
        }
        Ok(())
    }

    /// The controller is still running.
    fn alive(&mut self) -> Result<(), ReplayError> {
        match self.child.try_wait() {
            Ok(None) => Ok(()),
            Ok(Some(status)) => Err(transport(format!(
                "controller-proc exited ({status}) at tick {:?}; its log is controller.log in the output folder",
                self.last_tick
            ))),
            Err(e) => Err(transport(e)),
        }
    }

    /// Serves requests until the controller's first request has come.
    fn wait_for_controller(&mut self) -> Result<(), ReplayError> {
        let since = monotonic_ns();
        while self.requests_served == 0 {
            self.serve()?;
            self.alive()?;
            if monotonic_ns() - since > self.timeout_ns || ipc::termination_requested() {
                return Err(transport("controller-proc did not ask for references"));
            }
            let _ = ipc::wait_readable(ipc::listener_fd(&self.request_event), Some(1_000_000));
        }
        Ok(())
    }

    /// Tells the controller the run is over and waits for it to exit.
    fn finish(&mut self, tick: u64) -> Result<()> {
        let mut end = VehicleState {
            header: replay::state_header(tick, 0),
            ..VehicleState::default()
        };
        end.header.flags = FLAG_LOCKSTEP | FLAG_END_OF_RUN;
        end.header.publish_time_ns = monotonic_ns();
        self.states.send(&[end])?;
        let since = monotonic_ns();
        loop {
            self.serve()?;
            if let Some(status) = self.child.try_wait()? {
                if !status.success() {
                    bail!("controller-proc ended with {status}");
                }
                return Ok(());
            }
            if monotonic_ns() - since > self.timeout_ns {
                bail!("controller-proc did not exit after the end of the run");
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

impl Controller for Wire<'_, '_> {
    fn answer(
        &mut self,
        state: &VehicleState,
        _reference: &ReferenceSample,
    ) -> Result<ActuatorCommand, ReplayError> {
        let k = state.header.seq;
        self.last_tick = Some(k);
        self.serve()?;
        let mut s = *state;
        s.header.publish_time_ns = monotonic_ns();
        self.states.send(&[s]).map_err(transport)?;
        let fd = ipc::listener_fd(&self.command_event);
        let since = monotonic_ns();
        loop {
            let mut found = None;
            while let Some(sample) = self
                .commands
                .receive()
                .map_err(|e| transport(format!("{e:?}")))?
            {
                if let Some(c) = sample.payload().iter().find(|c| c.state_seq == k) {
                    found = Some(*c);
                }
            }
            if let Some(c) = found {
                return Ok(c);
            }
            self.serve()?;
            self.alive()?;
            if monotonic_ns() - since > self.timeout_ns {
                return Err(ReplayError::NoAnswer { tick: k });
            }
            if ipc::termination_requested() {
                return Err(transport("interrupted"));
            }
            if ipc::wait_readable(fd, Some(1_000_000)) == ipc::Wake::Ready {
                ipc::drain(&self.command_event);
            }
        }
    }
}

/// Replays `plan` through a controller-proc started for `scenario`; its files go to `work`.
pub fn replay(
    cli: &Cli,
    scenario: &Scenario,
    rec: &Recorded,
    plan: &Plan,
    work: &Path,
    stop_at_difference: bool,
    keep: bool,
) -> Result<Outcome> {
    if scenario.fleet.vehicles != 1 {
        bail!(
            "the scenario flies {} vehicles: quadsim-replay replays one",
            scenario.fleet.vehicles
        );
    }
    std::fs::create_dir_all(work).with_context(|| format!("creating {}", work.display()))?;
    let config = work.join("replay-scenario.toml");
    let text = toml::to_string(scenario).context("writing the scenario as TOML")?;
    std::fs::write(&config, text).with_context(|| format!("writing {}", config.display()))?;
    let bin = match &cli.controller_bin {
        Some(b) => b.clone(),
        None => std::env::current_exe()?
            .parent()
            .ok_or_else(|| anyhow!("no folder for this binary"))?
            .join("controller-proc"),
    };
    let prefix = cli
        .prefix
        .clone()
        .unwrap_or_else(|| format!("replay{}_", std::process::id()));
    let cfg = ipc::config(&prefix, Delivery::Lossless)?;
    let plant_node = ipc::node(&cfg, "plant")?;
    let planner_node = ipc::node(&cfg, "planner")?;
    let b = ipc::Buffers::for_fleet(1);
    let states = Sender::<VehicleState>::new(
        &plant_node,
        services::STATE,
        b.state,
        1,
        1,
        Some(services::STATE_EVENT),
    )?;
    let commands = ipc::subscriber::<ActuatorCommand, _>(
        &plant_node,
        services::COMMAND,
        b.command,
        64.min(b.command),
        1,
    )?;
    let command_event = ipc::listener(&plant_node, services::COMMAND_EVENT)?;
    let references = Sender::<ReferenceSample>::new(
        &planner_node,
        services::REFERENCE,
        b.reference,
        1,
        1,
        Some(services::REFERENCE_EVENT),
    )?;
    let requests = ipc::subscriber::<ReferenceRequest, _>(
        &planner_node,
        services::REFERENCE_REQUEST,
        b.request,
        b.request,
        1,
    )?;
    let request_event = ipc::listener(&planner_node, services::REFERENCE_REQUEST_EVENT)?;
    let log = std::fs::File::create(work.join("controller.log"))?;
    let child = Command::new(&bin)
        .arg("--config")
        .arg(&config)
        .args(["--prefix", &prefix, "--lockstep", "--out"])
        .arg(work)
        .arg("--startup-timeout")
        .arg(cli.timeout.to_string())
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting {}", bin.display()))?;
    let mut wire = Wire {
        states,
        commands,
        command_event,
        references,
        requests,
        request_event,
        recorded: &rec.references,
        child,
        timeout_ns: (cli.timeout * 1e9) as u64,
        requests_served: 0,
        last_tick: None,
    };
    let result = (|| -> Result<Outcome> {
        wire.wait_for_controller()?;
        let outcome = replay::run(rec, plan, &mut wire, stop_at_difference, keep)?;
        let end = plan.steps.last().map_or(0, |s| s.tick + 1);
        wire.finish(end)?;
        Ok(outcome)
    })();
    if result.is_err() {
        // Only the process this replay started.
        let _ = wire.child.kill();
        let _ = wire.child.wait();
    }
    result
}
