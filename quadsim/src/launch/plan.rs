//! From the options, the scenario and the machine to the start-up steps of a run: placement
//! (CPUs, priorities, threads), the command line of each process, the two-host topology. A
//! pure function: no process is started here, and the tests read the plan it makes.

use super::options::{RemoteRole, RunArgs};
use super::spec::{ProcessSpec, Role, Stderr};
use super::supervise::Step;
use shared_types::config::{Host, ProcessLaunch};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What the plan depends on besides the options.
#[derive(Debug, Clone)]
pub struct Machine {
    pub cpus: usize,
    pub root: bool,
    /// Whether standard error is a terminal (the plant's status line).
    pub tty: bool,
    /// Where the process binaries are.
    pub bin_dir: PathBuf,
}

/// Placement defaults, measured on a 2-vCPU VM (docs/REALTIME.md).
pub mod defaults {
    /// From this many vehicles the plant's and the controller's loops get a helper thread.
    pub const HELPER_THREAD_FROM_VEHICLES: u32 = 500;
    /// Above this many vehicles a real-time run writes no trajectory.csv by default.
    pub const TRAJECTORY_UP_TO_VEHICLES: u32 = 100;
    /// Busy-poll before blocking, lockstep on 2+ CPUs.
    pub const LOCKSTEP_POLL_US: u64 = 200;
    pub const CONTROLLER_FIFO: u8 = 82;
    pub const PLANT_FIFO: u8 = 81;
    pub const BRIDGE_FIFO: u8 = 80;
    pub const RECORDER_FIFO: u8 = 10;
    pub const BRIDGE_LISTEN: &str = "tcp/0.0.0.0:7447";
    /// How long `--remote-host print` waits for the other host's processes.
    pub const PRINT_WAIT_S: u64 = 3600;
    /// Restarts of a controller or planner that dies.
    pub const RESTARTS: u32 = 3;
}

/// A bad combination of options (exit status 2).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    #[error("--controller '{0}' is not a command line (e.g. \"python3 python/examples/se3_controller.py\")")]
    EmptyCommand(String),
    #[error("{option} '{cmd}': '{word}' is not a command on PATH nor an executable file")]
    NoSuchController {
        option: &'static str,
        cmd: String,
        word: String,
    },
    #[error("{option} '{cmd}': '{word}' is not a command (e.g. \"ip netns exec B\", or print)")]
    NoSuchHostCommand {
        option: &'static str,
        cmd: String,
        word: String,
    },
    #[error("{0}: unbalanced quotes")]
    Quotes(String),
    #[error("--remote names the recorder and --no-record turns it off: drop one")]
    RemoteRecorderOff,
    #[error("--live needs the flight recorder, which --no-record turns off: drop one")]
    LiveNeedsRecorder,
    #[error(
        "--remote-prefix, --bridge-* and --remote-bridge-arg need --remote-controller or --remote"
    )]
    BridgeOptionsAlone,
    #[error("the estimate does not cross the bridge between hosts yet: run the controller on this host, or fly on the truth (no --estimator, [estimator] controller_input = \"truth\")")]
    EstimatorRemote,
    #[error("--threads 2 needs 2 CPUs; this machine has {0}")]
    ThreadsNeedTwoCpus(usize),
    #[error("CPU {cpu} of {option} does not exist (valid: 0..{last})")]
    NoSuchCpu {
        option: &'static str,
        cpu: usize,
        last: usize,
    },
}

/// A run's plan.
#[derive(Debug, Clone)]
pub struct Plan {
    pub steps: Vec<Step>,
    pub out: PathBuf,
    pub mode: &'static str,
    pub record: bool,
    /// The launcher's own notes before the start (the trajectory default of a large fleet).
    pub notes: Vec<String>,
    /// One line: mode, output, prefix, placement.
    pub headline: String,
    /// The binaries the run needs.
    pub binaries: Vec<PathBuf>,
}

fn os(v: &[String]) -> Vec<OsString> {
    v.iter().map(OsString::from).collect()
}

/// `words` as a shell would read them back (a word of only plain characters, commas
/// included, as it is).
fn shown(words: &[String]) -> String {
    let plain = |w: &str| {
        !w.is_empty()
            && w.chars()
                .all(|c| c.is_ascii_alphanumeric() || "_@%+=:,./-".contains(c))
    };
    words
        .iter()
        .map(|w| match plain(w) {
            true => w.clone(),
            false => shlex::try_quote(w).map_or_else(|_| w.clone(), |q| q.into_owned()),
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn split_words(option: &str, s: &str) -> Result<Vec<String>, PlanError> {
    shlex::split(s).ok_or_else(|| PlanError::Quotes(format!("{option} '{s}'")))
}

/// Whether `word` runs: a path to an executable file, or a name on PATH.
pub fn is_command(word: &str) -> bool {
    use std::os::unix::fs::PermissionsExt;
    let runs = |p: &Path| {
        p.metadata()
            .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
    };
    if word.contains('/') {
        return runs(Path::new(word));
    }
    std::env::var_os("PATH")
        .is_some_and(|path| std::env::split_paths(&path).any(|d| runs(&d.join(word))))
}

/// Makes the plan. `vehicles`: the fleet's size (the option, or the scenario's); `out`: the
/// output folder; `is_command` tells whether a command word runs.
pub fn plan(
    a: &RunArgs,
    m: &Machine,
    vehicles: u32,
    out: &Path,
    is_command: impl Fn(&str) -> bool,
) -> Result<Plan, PlanError> {
    use defaults::*;
    let lockstep = a.lockstep;
    let mode = if lockstep { "lockstep" } else { "realtime" };
    let two = m.cpus >= 2;
    let bin = |name: &str| m.bin_dir.join(name).into_os_string();
    let mut notes = Vec::new();

    let table = &a.launch;
    // The other host: which processes run there, and how it is reached (the options, else
    // the scenario's [launch] table).
    let from_table = || {
        let roles: Vec<RemoteRole> = [
            (RemoteRole::Controller, &table.controller),
            (RemoteRole::Planner, &table.planner),
            (RemoteRole::Recorder, &table.recorder),
        ]
        .into_iter()
        .filter(|(_, p)| p.host == Host::Remote)
        .map(|(r, _)| r)
        .collect();
        match (roles.is_empty(), &table.remote_host) {
            (false, Some(h)) => (roles, Some(h.clone())),
            _ => (vec![], None),
        }
    };
    let (remote_roles, remote_host) = match (&a.remote_controller, &a.remote, &a.remote_host) {
        (Some(h), _, _) => (vec![RemoteRole::Controller], Some(h.clone())),
        (None, Some(r), Some(h)) => (r.0.clone(), Some(h.clone())),
        _ => from_table(),
    };
    let is_remote = |r: RemoteRole| remote_roles.contains(&r);
    if is_remote(RemoteRole::Controller) && a.controller_on_estimate {
        return Err(PlanError::EstimatorRemote);
    }
    if is_remote(RemoteRole::Recorder) && a.no_record {
        return Err(PlanError::RemoteRecorderOff);
    }
    if a.live.is_some() && a.no_record {
        return Err(PlanError::LiveNeedsRecorder);
    }
    if remote_host.is_none()
        && (a.remote_prefix.is_some()
            || a.bridge_core.is_some()
            || a.bridge_listen.is_some()
            || a.bridge_connect.is_some()
            || !a.bridge_arg.is_empty()
            || !a.remote_bridge_arg.is_empty())
    {
        return Err(PlanError::BridgeOptionsAlone);
    }
    let print = remote_host.as_deref() == Some("print");
    let host_prefix: Vec<String> = match &remote_host {
        Some(h) if !print => {
            let option = if a.remote_controller.is_some() {
                "--remote-controller"
            } else if a.remote_host.is_some() {
                "--remote-host"
            } else {
                "launch.remote_host"
            };
            let words = split_words(option, h)?;
            if words.first().is_none_or(|w| !is_command(w)) {
                return Err(PlanError::NoSuchHostCommand {
                    option,
                    cmd: h.clone(),
                    word: words.first().cloned().unwrap_or_default(),
                });
            }
            words
        }
        _ => vec![],
    };
    // The controller's command: the option (split as a shell splits it), else the table's.
    let controller_command = match (&a.controller, &table.controller.command) {
        (Some(cmd), _) => {
            let words = split_words("--controller", cmd)?;
            if words.is_empty() {
                return Err(PlanError::EmptyCommand(cmd.clone()));
            }
            Some(("--controller", words))
        }
        (None, Some(words)) => Some(("launch.controller.command", words.clone())),
        (None, None) => None,
    };
    if let Some((option, words)) = &controller_command {
        if !is_command(&words[0]) {
            return Err(PlanError::NoSuchController {
                option,
                cmd: shown(words),
                word: words[0].clone(),
            });
        }
    }
    let controller_label = match &controller_command {
        Some((_, words)) => format!("controller ({})", shown(words)),
        None => "controller-proc".to_string(),
    };
    let controller_words = match &controller_command {
        Some((_, words)) => words.clone(),
        None => vec![m.bin_dir.join("controller-proc").display().to_string()],
    };
    let restarts = |cli: Option<u32>, p: &ProcessLaunch| cli.or(p.restarts).unwrap_or(RESTARTS);
    let controller_restarts = restarts(a.restarts, &table.controller);
    let planner_restarts = restarts(a.restarts, &table.planner);

    // Placement. Real time: plant and controller share CPU 1 (waking a process on the other
    // vCPU costs more than the loop), FIFO, event wake-ups. Lockstep: a CPU each and busy
    // polling, SCHED_OTHER (a FIFO spinner is throttled by the kernel).
    let plant_core = a.plant_core.or(table.plant.core);
    let controller_core = a.controller_core.or(table.controller.core);
    let planner_core = a.planner_core.or(table.planner.core);
    let (plant_core, controller_core, planner_core) = if two {
        let plant = plant_core.unwrap_or(1);
        let controller = controller_core.unwrap_or(if lockstep { 0 } else { plant });
        (
            Some(plant),
            Some(controller),
            Some(planner_core.unwrap_or(0)),
        )
    } else {
        (plant_core, controller_core, planner_core)
    };
    let recorder_core = table.recorder.core.or(planner_core);
    for (option, cpu) in [
        ("--plant-core", plant_core),
        ("--controller-core", controller_core),
        ("--planner-core", planner_core),
        ("launch.recorder.core", recorder_core),
        ("--bridge-core", a.bridge_core),
    ] {
        if let Some(cpu) = cpu.filter(|&c| c >= m.cpus) {
            return Err(PlanError::NoSuchCpu {
                option,
                cpu,
                last: m.cpus - 1,
            });
        }
    }
    let poll_us = a
        .poll_us
        .unwrap_or(if lockstep && two { LOCKSTEP_POLL_US } else { 0 });
    let rt_auto = !a.rt && !a.no_rt;
    let rt = if a.rt {
        true
    } else if a.no_rt {
        false
    } else {
        !lockstep && m.root
    };
    let threads = a
        .threads
        .unwrap_or(if two && vehicles >= HELPER_THREAD_FROM_VEHICLES {
            2
        } else {
            1
        });
    if threads == 2 && !two {
        return Err(PlanError::ThreadsNeedTwoCpus(m.cpus));
    }
    let trajectory = if a.no_trajectory {
        false
    } else if a.trajectory {
        true
    } else if !lockstep && vehicles > TRAJECTORY_UP_TO_VEHICLES {
        notes.push(format!("no trajectory file for a real-time fleet of more than {TRAJECTORY_UP_TO_VEHICLES} vehicles (a row per vehicle and tick is more than the disk writer keeps up with; the metrics and outcomes.csv see every tick); --trajectory writes it anyway"));
        false
    } else {
        true
    };

    let core = |c: Option<usize>| -> Vec<String> {
        c.map_or_else(Vec::new, |c| vec!["--core".into(), c.to_string()])
    };
    // A loop's helper runs on the other CPU than the loop.
    let helper = |c: Option<usize>| -> Vec<String> {
        if threads == 2 {
            let other = if c.unwrap_or(0) == 0 { 1 } else { 0 };
            vec!["--helper-core".into(), other.to_string()]
        } else {
            vec![]
        }
    };
    let prefix = a.prefix.clone().unwrap_or_else(|| "quadsim_".to_string());
    let out_s = out.display().to_string();
    let mut common = vec![
        "--prefix".to_string(),
        prefix.clone(),
        "--out".into(),
        out_s,
    ];
    if let Some(c) = &a.config {
        common.extend(["--config".into(), c.display().to_string()]);
    }
    if let Some(d) = &a.duration {
        common.extend(["--duration".into(), d.clone()]);
    }
    if let Some(n) = a.vehicles {
        common.extend(["--vehicles".into(), n.to_string()]);
    }
    // Every process of a lockstep run knows it: the services never overflow (nothing lost).
    if lockstep {
        common.push("--lockstep".into());
    }
    if a.estimator {
        common.push("--estimator".into());
    }
    let mut remote_common = common.clone();
    if remote_host.is_some() {
        remote_common[1] = a.remote_prefix.clone().unwrap_or_else(|| prefix.clone());
    }
    let mlock = a.mlock.as_arg().to_string();
    let fifo = |p: u8| vec!["--fifo".to_string(), p.to_string()];
    let priority = |p: &ProcessLaunch, default: u8| p.priority.unwrap_or(default);
    let (plant_rt, controller_rt, recorder_rt) = if rt {
        (
            [
                fifo(priority(&table.plant, PLANT_FIFO)),
                vec!["--mlock".into(), mlock.clone()],
            ]
            .concat(),
            [
                fifo(priority(&table.controller, CONTROLLER_FIFO)),
                vec!["--mlock".into(), mlock],
            ]
            .concat(),
            fifo(priority(&table.recorder, RECORDER_FIFO)),
        )
    } else {
        (vec![], vec![], vec![])
    };
    let mut recorder_args = recorder_rt;
    if let Some(s) = &a.log_segment {
        recorder_args.extend(["--segment-seconds".into(), s.clone()]);
    }
    if let Some(k) = a.log_every {
        recorder_args.extend(["--fleet-log-every".into(), k.to_string()]);
    }
    if let Some(addr) = a.live {
        recorder_args.extend(["--live".into(), addr.to_string()]);
    }
    if let Some(n) = a.live_every {
        recorder_args.extend(["--live-every".into(), n.to_string()]);
    }
    recorder_args.extend(core(recorder_core));
    let mut planner_args = core(planner_core);
    if let Some(p) = table.planner.priority.filter(|_| rt) {
        planner_args.extend(fifo(p));
    }
    // Lockstep through an estimator: three loops in a row on two CPUs, and only two may
    // spin. The plant polls on its CPU, the estimator on the controller's, and the
    // controller, woken by the estimate's event there, does not (measured: docs/SENSORS.md).
    let controller_poll_us = if lockstep && a.runs_estimator && a.poll_us.is_none() {
        0
    } else {
        poll_us
    };
    let controller_args = [
        controller_rt,
        vec!["--poll-us".into(), controller_poll_us.to_string()],
        core(controller_core),
        helper(controller_core),
    ]
    .concat();

    let log = |r: Role| out.join(format!("{}.log", r.name()));
    let ready = Duration::from_secs_f64(a.ready_timeout.parse::<f64>().unwrap_or(120.0));
    let spec = |role: Role, label: String, argv: Vec<OsString>, restarts: u32| ProcessSpec {
        role,
        label,
        argv,
        ready_file: true,
        log: log(role),
        stderr: Stderr::Log,
        restarts,
        restart_argv: None,
    };
    let here_prefix = |argv: Vec<OsString>| argv;
    let there_prefix = |argv: Vec<OsString>| [os(&host_prefix), argv].concat();
    let planner_bin = m.bin_dir.join("planner-proc").display().to_string();
    let recorder_bin = m.bin_dir.join("quadsim-recorder").display().to_string();
    let mut steps = Vec::new();

    // The processes here start first: the planner refuses a prefix already in use.
    if !is_remote(RemoteRole::Planner) {
        let argv = [
            vec![planner_bin.clone()],
            common.clone(),
            planner_args.clone(),
        ]
        .concat();
        let mut s = spec(
            Role::Planner,
            "planner-proc".into(),
            os(&[argv.clone(), vec!["--exclusive".into()]].concat()),
            planner_restarts,
        );
        s.restart_argv = Some(os(&argv));
        steps.extend(Step::start(s, ready));
    }
    let record = !a.no_record;
    let recorder_argv = |c: &[String]| {
        [
            vec![recorder_bin.clone()],
            c.to_vec(),
            recorder_args.clone(),
        ]
        .concat()
    };
    if record && !is_remote(RemoteRole::Recorder) {
        let s = spec(
            Role::Recorder,
            "recorder-proc".into(),
            here_prefix(os(&recorder_argv(&common))),
            0,
        );
        steps.extend(Step::start(s, ready));
    }
    let controller_argv_there = [
        controller_words.clone(),
        remote_common.clone(),
        controller_args.clone(),
    ]
    .concat();
    if let Some(_host) = &remote_host {
        // The other host's processes, linked by a bridge on each host (docs/BRIDGE.md).
        let listen = a
            .bridge_listen
            .clone()
            .unwrap_or_else(|| BRIDGE_LISTEN.to_string());
        let connect = a.bridge_connect.clone().unwrap_or_else(|| listen.clone());
        let mut here = vec!["plant"];
        let mut there = vec![];
        for (r, name) in [
            (RemoteRole::Controller, "controller"),
            (RemoteRole::Planner, "planner"),
            (RemoteRole::Recorder, "recorder"),
        ] {
            if is_remote(r) {
                there.push(name);
            } else if r != RemoteRole::Recorder || record {
                here.push(name);
            }
        }
        let (here, there) = (here.join(","), there.join(","));
        // Every hop of the loop crosses the bridges: SCHED_FIFO below the loop (in lockstep
        // too, as root: they never spin), and in real time on the loop's CPU.
        let bridge_rt = if rt || (rt_auto && m.root) {
            fifo(BRIDGE_FIFO)
        } else {
            vec![]
        };
        let bridge_core = a
            .bridge_core
            .or(if lockstep { planner_core } else { plant_core });
        let bridge_bin = m.bin_dir.join("quadsim-bridge").display().to_string();
        let remote_bridge = [
            vec![bridge_bin.clone()],
            remote_common.clone(),
            vec!["--run".into(), prefix.clone()],
            core(bridge_core),
            bridge_rt.clone(),
            vec![
                "--here".into(),
                there.clone(),
                "--there".into(),
                here.clone(),
            ],
            vec!["--connect".into(), connect],
            a.remote_bridge_arg.clone(),
        ]
        .concat();
        let announce: Vec<String> = if print {
            vec![
                "--announce-ready".into(),
                "--peer-timeout".into(),
                PRINT_WAIT_S.to_string(),
            ]
        } else {
            vec![]
        };
        let bridge = [
            vec![bridge_bin],
            common.clone(),
            vec!["--run".into(), prefix.clone()],
            core(bridge_core),
            bridge_rt,
            vec!["--here".into(), here, "--there".into(), there.clone()],
            vec!["--listen".into(), listen],
            announce,
            a.bridge_arg.clone(),
        ]
        .concat();
        let bridge_label = |r: Role| format!("quadsim-bridge ({r})");
        steps.push(Step::Spawn(spec(
            Role::Bridge,
            bridge_label(Role::Bridge),
            os(&bridge),
            0,
        )));
        if print {
            steps.push(Step::Say(
                "run these on the other host (in this order, from a checkout of the same commit):"
                    .into(),
            ));
            steps.push(Step::Say(format!("  {} &", shown(&remote_bridge))));
            if is_remote(RemoteRole::Planner) {
                let argv = [
                    vec![planner_bin.clone()],
                    remote_common.clone(),
                    planner_args.clone(),
                ]
                .concat();
                steps.push(Step::Say(format!("  {} &", shown(&argv))));
            }
            if is_remote(RemoteRole::Recorder) {
                steps.push(Step::Say(format!(
                    "  {} &",
                    shown(&recorder_argv(&remote_common))
                )));
            }
            if is_remote(RemoteRole::Controller) {
                steps.push(Step::Say(format!("  {}", shown(&controller_argv_there))));
            }
            steps.push(Step::Say(
                "waiting for them (the bridge says when each is up) ...".into(),
            ));
            let wait = Duration::from_secs(PRINT_WAIT_S);
            steps.push(Step::Await {
                lines: vec![Role::Bridge.ready_line()],
                watch: vec![Role::Bridge],
                timeout: wait,
                announce: false,
            });
            steps.push(Step::Await {
                lines: there.split(',').map(|r| format!("{r} ready")).collect(),
                watch: vec![Role::Bridge],
                timeout: wait,
                announce: true,
            });
        } else {
            steps.push(Step::Spawn(spec(
                Role::RemoteBridge,
                bridge_label(Role::RemoteBridge),
                there_prefix(os(&remote_bridge)),
                0,
            )));
            steps.push(Step::Await {
                lines: vec![Role::Bridge.ready_line(), Role::RemoteBridge.ready_line()],
                watch: vec![Role::Bridge, Role::RemoteBridge],
                timeout: ready,
                announce: false,
            });
            if is_remote(RemoteRole::Planner) {
                let argv = [
                    vec![planner_bin.clone()],
                    remote_common.clone(),
                    planner_args.clone(),
                ]
                .concat();
                steps.extend(Step::start(
                    spec(
                        Role::Planner,
                        "planner-proc".into(),
                        there_prefix(os(&argv)),
                        planner_restarts,
                    ),
                    ready,
                ));
            }
            if is_remote(RemoteRole::Recorder) {
                let s = spec(
                    Role::Recorder,
                    "recorder-proc".into(),
                    there_prefix(os(&recorder_argv(&remote_common))),
                    0,
                );
                steps.extend(Step::start(s, ready));
            }
            if is_remote(RemoteRole::Controller) {
                let s = spec(
                    Role::Controller,
                    controller_label.clone(),
                    there_prefix(os(&controller_argv_there)),
                    controller_restarts,
                );
                steps.extend(Step::start(s, ready));
            }
        }
    }
    // The estimator sits between the plant and the controller, on the controller's CPU (at
    // its priority in real time: it wakes first, on the sensors, and hands over the
    // estimate; in lockstep it polls there in the controller's place).
    if a.runs_estimator {
        let mut argv = [
            vec![m.bin_dir.join("estimator-proc").display().to_string()],
            common.clone(),
        ]
        .concat();
        if rt {
            argv.extend(fifo(priority(&table.controller, CONTROLLER_FIFO)));
            argv.extend(["--mlock".into(), a.mlock.as_arg().to_string()]);
        }
        argv.extend(core(controller_core));
        argv.extend(["--poll-us".into(), poll_us.to_string()]);
        steps.extend(Step::start(
            spec(Role::Estimator, "estimator-proc".into(), os(&argv), 0),
            ready,
        ));
    }
    if !is_remote(RemoteRole::Controller) {
        let argv = [controller_words, common.clone(), controller_args].concat();
        steps.extend(Step::start(
            spec(
                Role::Controller,
                controller_label,
                os(&argv),
                controller_restarts,
            ),
            ready,
        ));
    }
    let mut plant_args = [
        vec![m.bin_dir.join("plant-proc").display().to_string()],
        common,
        plant_rt,
        vec!["--poll-us".into(), poll_us.to_string()],
    ]
    .concat();
    if !trajectory {
        plant_args.push("--no-trajectory".into());
    } else if let Some(format) = a.trajectory_format {
        plant_args.extend(["--trajectory-format".into(), format.as_str().into()]);
    }
    // The plant's stderr goes to its log and to this terminal: tell it whether a person
    // is watching.
    plant_args.extend([
        "--status-line".into(),
        if m.tty { "always" } else { "never" }.into(),
    ]);
    plant_args.extend(core(plant_core));
    plant_args.extend(helper(plant_core));
    let mut plant = spec(Role::Plant, "plant-proc".into(), os(&plant_args), 0);
    plant.stderr = Stderr::LogAndTerminal;
    steps.extend(Step::start(plant, ready));

    let cpu = |c: Option<usize>| c.map_or_else(|| "-".to_string(), |c| c.to_string());
    let headline = format!(
        "{mode} run, output {}, prefix {prefix}, rt {}, poll {poll_us} us, threads {threads}, CPUs plant {} controller {} planner {}",
        out.display(),
        if rt { "on" } else { "off" },
        cpu(plant_core),
        cpu(controller_core),
        cpu(planner_core)
    );
    let mut binaries: Vec<PathBuf> = ["plant-proc", "planner-proc"]
        .iter()
        .map(|b| m.bin_dir.join(b))
        .collect();
    if controller_command.is_none() {
        binaries.push(m.bin_dir.join("controller-proc"));
    }
    if a.runs_estimator {
        binaries.push(m.bin_dir.join("estimator-proc"));
    }
    if record {
        binaries.push(m.bin_dir.join("quadsim-recorder"));
    }
    if remote_host.is_some() {
        binaries.push(m.bin_dir.join("quadsim-bridge"));
    }
    let _ = bin;
    Ok(Plan {
        steps,
        out: out.to_path_buf(),
        mode,
        record,
        notes,
        headline,
        binaries,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        run: RunArgs,
    }

    fn args(a: &[&str]) -> RunArgs {
        Cli::try_parse_from(std::iter::once("run").chain(a.iter().copied()))
            .unwrap()
            .run
    }

    fn machine(cpus: usize) -> Machine {
        Machine {
            cpus,
            root: true,
            tty: false,
            bin_dir: "/b".into(),
        }
    }

    /// The plan of `quadsim run ARGS` on a machine of `cpus` CPUs, as root, for `vehicles`,
    /// every binary present.
    fn planned(a: &[&str], cpus: usize, vehicles: u32) -> Result<Plan, PlanError> {
        plan(&args(a), &machine(cpus), vehicles, Path::new("o"), |_| true)
    }

    fn specs(p: &Plan) -> Vec<&ProcessSpec> {
        p.steps
            .iter()
            .filter_map(|s| match s {
                Step::Spawn(s) => Some(s),
                _ => None,
            })
            .collect()
    }

    fn argv(s: &ProcessSpec) -> String {
        s.argv
            .iter()
            .map(|a| a.to_string_lossy())
            .collect::<Vec<_>>()
            .join(" ")
    }

    #[test]
    fn a_real_time_run_as_root_pins_plant_and_controller_together_with_fifo() {
        let p = planned(&[], 2, 1).unwrap();
        let s = specs(&p);
        let roles: Vec<_> = s.iter().map(|s| s.role).collect();
        assert_eq!(
            roles,
            [Role::Planner, Role::Recorder, Role::Controller, Role::Plant]
        );
        assert_eq!(
            argv(s[0]),
            "/b/planner-proc --prefix quadsim_ --out o --core 0 --exclusive"
        );
        assert_eq!(
            s[0].restart().argv,
            os(&[
                "/b/planner-proc",
                "--prefix",
                "quadsim_",
                "--out",
                "o",
                "--core",
                "0"
            ]
            .map(String::from))
        );
        assert_eq!(
            argv(s[1]),
            "/b/quadsim-recorder --prefix quadsim_ --out o --fifo 10 --core 0"
        );
        assert_eq!(
            argv(s[2]),
            "/b/controller-proc --prefix quadsim_ --out o --fifo 82 --mlock on-fault --poll-us 0 --core 1"
        );
        assert_eq!(
            argv(s[3]),
            "/b/plant-proc --prefix quadsim_ --out o --fifo 81 --mlock on-fault --poll-us 0 --status-line never --core 1"
        );
        assert_eq!(s[3].stderr, Stderr::LogAndTerminal);
    }

    /// [`planned`] of a scenario whose `[estimator]` runs (and feeds the controller).
    fn planned_with_estimator(a: &[&str], cpus: usize) -> Result<Plan, PlanError> {
        let mut a = args(a);
        a.runs_estimator = true;
        a.controller_on_estimate = true;
        plan(&a, &machine(cpus), 1, Path::new("o"), |_| true)
    }

    #[test]
    fn the_estimator_starts_before_the_controller_on_its_cpu_just_below_it() {
        let p = planned_with_estimator(&["--estimator", "--no-record"], 2).unwrap();
        let s = specs(&p);
        let roles: Vec<_> = s.iter().map(|s| s.role).collect();
        assert_eq!(
            roles,
            [
                Role::Planner,
                Role::Estimator,
                Role::Controller,
                Role::Plant
            ]
        );
        assert_eq!(
            argv(s[1]),
            "/b/estimator-proc --prefix quadsim_ --out o --estimator --fifo 82 --mlock on-fault --core 1 --poll-us 0"
        );
        // Every process is told, a --controller CMD alike.
        assert!(s.iter().all(|s| argv(s).contains(" --estimator")));
        assert!(p.binaries.iter().any(|b| b.ends_with("estimator-proc")));
        // Without it, no estimator and no binary to build.
        let p = planned(&["--no-record"], 2, 1).unwrap();
        assert!(specs(&p).iter().all(|s| s.role != Role::Estimator));
        assert!(!p.binaries.iter().any(|b| b.ends_with("estimator-proc")));
    }

    #[test]
    fn in_lockstep_the_estimator_polls_on_the_controllers_cpu_in_its_place() {
        let p = planned_with_estimator(&["--lockstep", "--no-record"], 2).unwrap();
        let s = specs(&p);
        assert_eq!(
            argv(s[1]),
            "/b/estimator-proc --prefix quadsim_ --out o --lockstep --core 0 --poll-us 200"
        );
        assert!(
            argv(s[2]).ends_with("--lockstep --poll-us 0 --core 0"),
            "{}",
            argv(s[2])
        );
        // --poll-us given: every loop polls as told.
        let p =
            planned_with_estimator(&["--lockstep", "--no-record", "--poll-us", "50"], 2).unwrap();
        assert!(argv(specs(&p)[2]).contains("--poll-us 50"));
    }

    #[test]
    fn a_remote_controller_on_the_estimate_is_refused() {
        assert_eq!(
            planned_with_estimator(&["--remote-controller", "ip netns exec B"], 2).err(),
            Some(PlanError::EstimatorRemote)
        );
    }

    #[test]
    fn lockstep_gives_each_loop_a_cpu_and_polls_without_fifo() {
        let p = planned(&["--lockstep", "--no-record"], 2, 1).unwrap();
        let s = specs(&p);
        assert_eq!(s.len(), 3);
        assert!(
            argv(s[1]).ends_with("--lockstep --poll-us 200 --core 0"),
            "{}",
            argv(s[1])
        );
        assert!(argv(s[2]).contains("--lockstep --poll-us 200 --status-line never --core 1"));
    }

    #[test]
    fn a_large_fleet_gets_helper_threads_and_no_trajectory_in_real_time() {
        let p = planned(&["--vehicles", "1000"], 2, 1000).unwrap();
        let s = specs(&p);
        let plant = argv(s.last().unwrap());
        assert!(
            plant.contains("--no-trajectory") && plant.ends_with("--core 1 --helper-core 0"),
            "{plant}"
        );
        assert_eq!(p.notes.len(), 1);
        // The scenario's fleet size counts, not only --vehicles.
        let p = planned(&[], 2, 200).unwrap();
        assert!(argv(specs(&p).last().unwrap()).contains("--no-trajectory"));
        let e = planned(&["--threads", "2"], 1, 1).unwrap_err();
        assert_eq!(e, PlanError::ThreadsNeedTwoCpus(1));
    }

    #[test]
    fn a_controller_command_is_split_as_a_shell_splits_it() {
        let a = args(&["--controller", "'/opt/my dir/ctl' --gain 2"]);
        let p = plan(&a, &machine(2), 1, Path::new("o"), |_| true).unwrap();
        let c = specs(&p)[2];
        assert_eq!(c.argv[0], OsString::from("/opt/my dir/ctl"));
        assert_eq!(c.argv[1], OsString::from("--gain"));
        assert_eq!(c.label, "controller ('/opt/my dir/ctl' --gain 2)");
        let e = plan(
            &args(&["--controller", "no-such --x"]),
            &machine(2),
            1,
            Path::new("o"),
            |_| false,
        )
        .unwrap_err();
        assert!(e.to_string().contains("'no-such' is not a command"), "{e}");
    }

    #[test]
    fn a_remote_controller_runs_behind_the_host_command_between_two_bridges() {
        let a = args(&[
            "--remote-controller",
            "ip netns exec B",
            "--remote-prefix",
            "rb_",
        ]);
        let p = plan(&a, &machine(2), 1, Path::new("o"), |_| true).unwrap();
        let s = specs(&p);
        let roles: Vec<_> = s.iter().map(|s| s.role).collect();
        assert_eq!(
            roles,
            [
                Role::Planner,
                Role::Recorder,
                Role::Bridge,
                Role::RemoteBridge,
                Role::Controller,
                Role::Plant
            ]
        );
        assert!(argv(s[2]).contains(
            "--here plant,planner,recorder --there controller --listen tcp/0.0.0.0:7447"
        ));
        assert!(argv(s[3]).starts_with("ip netns exec B /b/quadsim-bridge --prefix rb_"));
        assert!(argv(s[4]).starts_with("ip netns exec B /b/controller-proc --prefix rb_"));
        assert!(p.binaries.iter().any(|b| b.ends_with("quadsim-bridge")));
        let e = planned(&["--bridge-core", "0"], 2, 1).unwrap_err();
        assert_eq!(e, PlanError::BridgeOptionsAlone);
    }

    fn with_table(cli: &[&str], toml: &str) -> RunArgs {
        let mut a = args(cli);
        a.launch = shared_types::config::Scenario::from_toml_str(toml, Path::new("s.toml"))
            .unwrap()
            .launch;
        a
    }

    #[test]
    fn the_launch_table_sets_command_cpus_priorities_and_restarts_and_options_override_it() {
        let table = "[launch.controller]\ncommand = [\"/opt/my dir/ctl\", \"--gain\", \"2\"]\ncore = 0\npriority = 70\nrestarts = 1\n[launch.plant]\ncore = 0\npriority = 75\n[launch.planner]\nrestarts = 0\n[launch.recorder]\ncore = 1\npriority = 5\n";
        let p = plan(
            &with_table(&[], table),
            &machine(2),
            1,
            Path::new("o"),
            |_| true,
        )
        .unwrap();
        let s = specs(&p);
        assert_eq!((s[0].role, s[0].restarts), (Role::Planner, 0));
        assert!(argv(s[1]).ends_with("--fifo 5 --core 1"), "{}", argv(s[1]));
        let c = s[2];
        assert_eq!(c.argv[0], OsString::from("/opt/my dir/ctl"));
        assert_eq!(c.label, "controller ('/opt/my dir/ctl' --gain 2)");
        assert_eq!(c.restarts, 1);
        assert!(
            argv(c).contains("--fifo 70 --mlock on-fault --poll-us 0 --core 0"),
            "{}",
            argv(c)
        );
        assert!(!p.binaries.iter().any(|b| b.ends_with("controller-proc")));
        assert!(argv(s[3]).contains("--fifo 75 ") && argv(s[3]).ends_with("--core 0"));
        // The options win over the table.
        let a = with_table(
            &[
                "--controller",
                "other",
                "--plant-core",
                "1",
                "--restarts",
                "5",
            ],
            table,
        );
        let p = plan(&a, &machine(2), 1, Path::new("o"), |_| true).unwrap();
        let s = specs(&p);
        assert_eq!((s[0].restarts, s[2].restarts), (5, 5));
        assert_eq!(s[2].argv[0], OsString::from("other"));
        assert!(argv(s[3]).ends_with("--core 1"));
        // A command that does not run is named with the key it came from.
        let e = plan(
            &with_table(&[], table),
            &machine(2),
            1,
            Path::new("o"),
            |_| false,
        )
        .unwrap_err();
        assert!(
            e.to_string().starts_with("launch.controller.command"),
            "{e}"
        );
    }

    #[test]
    fn processes_on_the_other_host_can_come_from_the_table() {
        let table =
            "[launch]\nremote_host = \"ip netns exec B\"\n[launch.planner]\nhost = \"remote\"\n";
        let p = plan(
            &with_table(&[], table),
            &machine(2),
            1,
            Path::new("o"),
            |_| true,
        )
        .unwrap();
        let s = specs(&p);
        let roles: Vec<_> = s.iter().map(|s| s.role).collect();
        assert_eq!(
            roles,
            [
                Role::Recorder,
                Role::Bridge,
                Role::RemoteBridge,
                Role::Planner,
                Role::Controller,
                Role::Plant
            ]
        );
        assert!(argv(s[3]).starts_with("ip netns exec B /b/planner-proc"));
        // --remote-controller replaces the table's topology.
        let a = with_table(&["--remote-controller", "ip netns exec C"], table);
        let p = plan(&a, &machine(2), 1, Path::new("o"), |_| true).unwrap();
        let s = specs(&p);
        assert_eq!(s[0].role, Role::Planner);
        assert!(argv(s[4]).starts_with("ip netns exec C /b/controller-proc"));
    }

    #[test]
    fn live_without_the_recorder_is_refused() {
        let e = planned(&["--live", "--no-record"], 2, 1).unwrap_err();
        assert_eq!(e, PlanError::LiveNeedsRecorder);
    }
}
