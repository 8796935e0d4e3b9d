//! `quadsim run`'s options (the same as `launch.sh`'s), checked by clap as they are parsed.

use clap::{Args, ValueEnum};
use std::net::SocketAddr;
use std::path::PathBuf;

/// Runs the paper's scenario (or --config FILE) through its processes: plant-proc,
/// controller-proc (or --controller CMD) and planner-proc (and estimator-proc, with the
/// scenario's [estimator] or --estimator) exchange samples through iceoryx2 shared memory at
/// 1 kHz; quadsim-recorder writes flight.mcap. Writes trajectory.csv, the
/// latency histograms (*.hgrm), each process's report and summary.json into the output folder,
/// and the figures into its figures/.
///
/// Exit status: 0 the run completed and every log is whole; 1 a process failed or died
/// (summary.json names it and how it ended); 2 a bad option; 3 the run completed but a log
/// lost samples (the loss per topic is in the summary), or a bridge lost frames on the link
/// (--allow-log-loss turns the log's loss into 0); 130 stopped by a signal (the partial run is
/// kept).
#[derive(Args, Debug, Clone, Default)]
pub struct RunArgs {
    /// The plant waits for each command instead of the clock (deterministic, as fast as the
    /// loop allows; bit-identical to `quadsim sim`).
    #[arg(long)]
    pub lockstep: bool,
    /// Simulated duration (default: the scenario's run.duration, 40 s).
    #[arg(long, value_name = "SECONDS", value_parser = seconds)]
    pub duration: Option<String>,
    /// Scenario file (TOML); default: the paper's scenario.
    #[arg(long, value_name = "FILE", value_parser = existing_file)]
    pub config: Option<PathBuf>,
    /// Fly a fleet of N vehicles (overrides the scenario's [fleet] vehicles): every sample
    /// carries all N, one entry per vehicle.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub vehicles: Option<u32>,
    /// Output folder (default: runs/<date>-<time>-<mode>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// iceoryx2 prefix of the run (default: quadsim_); a prefix in use by a running launch is
    /// refused.
    #[arg(long, value_name = "PREFIX")]
    pub prefix: Option<String>,
    /// SCHED_FIFO (controller 82, plant 81, recorder 10) and mlockall (default: in real time
    /// as root).
    #[arg(long, overrides_with = "no_rt")]
    pub rt: bool,
    /// No SCHED_FIFO, no mlockall.
    #[arg(long)]
    pub no_rt: bool,
    /// How --rt locks the plant's and the controller's memory: on-fault (each page once
    /// touched) or all (every mapped page, code never run included); docs/REALTIME.md
    /// measures both.
    #[arg(long, value_enum, value_name = "MODE", default_value_t = Mlock::OnFault)]
    pub mlock: Mlock,
    /// CPU of the plant loop (default: 1 on a machine with 2+ CPUs).
    #[arg(long, value_name = "N")]
    pub plant_core: Option<usize>,
    /// CPU of the controller loop (default: the plant's in real time, 0 in lockstep).
    #[arg(long, value_name = "N")]
    pub controller_core: Option<usize>,
    /// CPU of the planner and the recorder (default: 0).
    #[arg(long, value_name = "N")]
    pub planner_core: Option<usize>,
    /// Threads of the plant's and of the controller's loop (default: 2 from 500 vehicles on a
    /// machine with 2+ CPUs, else 1): with 2, a helper thread on the other CPU shares each
    /// tick's per-vehicle work.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=2))]
    pub threads: Option<u32>,
    /// Busy-poll N us before blocking on an event (default: 0 in real time; 200 in lockstep,
    /// where plant and controller get a CPU each).
    #[arg(long, value_name = "N")]
    pub poll_us: Option<u64>,
    /// Run the command line CMD in place of controller-proc, with the arguments
    /// controller-proc gets appended (--prefix, --out, --config, --duration, --vehicles,
    /// --lockstep, --ready-file, --core, --fifo, --mlock, --poll-us), under the same
    /// supervision, restarts, reports and summary; e.g. --controller "python3
    /// python/examples/se3_controller.py" (docs/BRING-YOUR-OWN.md). CMD is split into words
    /// as a shell splits them (quote a path with a space) and runs in the current folder.
    #[arg(long, value_name = "CMD")]
    pub controller: Option<String>,
    /// Fly the controller on the estimate (docs/SENSORS.md): estimator-proc runs between the
    /// plant and the controller, fusing the vehicle's own sensors; the scenario's [sensors]
    /// must be enabled (scenarios/mocap.toml, scenarios/gnss.toml). Every process is given
    /// --estimator, controller-proc, the Python runtime and --controller CMD alike. A
    /// scenario whose [estimator] is enabled runs estimator-proc without it.
    #[arg(long)]
    pub estimator: bool,
    /// Run the controller on another host, linked by two quadsim-bridge processes over Zenoh
    /// (docs/BRIDGE.md): HOSTCMD prefixes every command of that host (e.g. "ip netns exec
    /// B"; the host must see this folder), or is "print": print the commands to run there and
    /// wait for them.
    #[arg(long, value_name = "HOSTCMD", conflicts_with_all = ["remote", "remote_host"])]
    pub remote_controller: Option<String>,
    /// The processes that run on the other host, comma-separated, from controller, planner,
    /// recorder (e.g. planner,recorder); with --remote-host. The plant stays here: it owns
    /// the clock.
    #[arg(long, value_name = "LIST", value_parser = remote_list, requires = "remote_host")]
    pub remote: Option<RemoteList>,
    /// How to reach the other host for --remote: as for --remote-controller (a command
    /// prefix, or print).
    #[arg(long, value_name = "HOSTCMD", requires = "remote")]
    pub remote_host: Option<String>,
    /// iceoryx2 prefix on the other host (default: --prefix).
    #[arg(long, value_name = "PREFIX")]
    pub remote_prefix: Option<String>,
    /// Zenoh endpoint this host's bridge listens on (default tcp/0.0.0.0:7447).
    #[arg(long, value_name = "ENDPOINT")]
    pub bridge_listen: Option<String>,
    /// Zenoh endpoint the other host's bridge connects to (default: the listen endpoint; give
    /// this host's address when it listens on 0.0.0.0).
    #[arg(long, value_name = "ENDPOINT")]
    pub bridge_connect: Option<String>,
    /// CPU of both bridges (default: the plant's in real time, the planner's in lockstep).
    #[arg(long, value_name = "N")]
    pub bridge_core: Option<usize>,
    /// One more argument for this host's bridge, e.g. fault injection (--delay-us 2000,
    /// --loss 0.01; `quadsim-bridge --help`); repeatable.
    #[arg(long, value_name = "ARG", allow_hyphen_values = true)]
    pub bridge_arg: Vec<String>,
    /// The same for the other host's bridge.
    #[arg(long, value_name = "ARG", allow_hyphen_values = true)]
    pub remote_bridge_arg: Vec<String>,
    /// No flight recorder (no flight.mcap, no figures).
    #[arg(long)]
    pub no_record: bool,
    /// The flight recorder also serves the run live over the Foxglove WebSocket protocol on
    /// ADDR (IP:PORT, default 127.0.0.1:8765): open ws://127.0.0.1:8765 in Foxglove
    /// (docs/LIVE.md). Same topics and schemas as flight.mcap; the per-tick topics are
    /// decimated for the view (see --live-every), the file keeps every message.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765",
          value_parser = address)]
    pub live: Option<SocketAddr>,
    /// The live view sends the per-tick topics every N ticks (default 10, i.e. 100 Hz; 1:
    /// every sample).
    #[arg(long, value_name = "N", value_parser = ticks)]
    pub live_every: Option<u64>,
    /// No trajectory file (metrics and outcomes.csv are still made): the default for a
    /// real-time fleet of more than 100 vehicles, whose every row of every tick the disk
    /// writer does not keep up with.
    #[arg(long, overrides_with = "trajectory")]
    pub no_trajectory: bool,
    /// The trajectory file even then.
    #[arg(long)]
    pub trajectory: bool,
    /// The trajectory file's format: csv (trajectory.csv, the default for one vehicle) or
    /// parquet (trajectory.parquet, columnar, the default for a fleet).
    #[arg(long, value_name = "FORMAT", value_parser = shared_types::trajectory::TrajectoryFormat::parse)]
    pub trajectory_format: Option<shared_types::trajectory::TrajectoryFormat>,
    /// A fleet's states, commands and cycle reports go into flight.mcap every K ticks
    /// (default: every tick in lockstep and up to 100 vehicles; in real time one tick in
    /// ceil(N / 100)); the others are counted as decimated.
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u64).range(1..))]
    pub log_every: Option<u64>,
    /// Split the flight log into complete MCAP files of this many simulated seconds
    /// (flight.mcap, flight.001.mcap, ...; default 600, 60 for a fleet of 1000 vehicles or
    /// more, between them 60000/N; 0: one file).
    #[arg(long, value_name = "SECONDS", value_parser = seconds)]
    pub log_segment: Option<String>,
    /// Restart a controller or planner that dies, up to N times each (default 3, or the
    /// scenario's launch.<process>.restarts; the plant's failsafe flies the vehicle meanwhile);
    /// a dead plant ends the run.
    #[arg(long, value_name = "N")]
    pub restarts: Option<u32>,
    /// Seconds a process may take to be ready before the run is given up (a restart's too).
    #[arg(long, value_name = "SECONDS", value_parser = seconds, default_value = "120")]
    pub ready_timeout: String,
    /// Exit 0 even when trajectory.csv or flight.mcap lost samples (the loss is still
    /// counted and shown).
    #[arg(long)]
    pub allow_log_loss: bool,
    /// Print the binaries the run needs ("needs NAME" lines) and exit: launch.sh builds them.
    #[arg(long, hide = true)]
    pub list_binaries: bool,
    /// The scenario's `[launch]` table (not an option: `quadsim run` reads it from --config);
    /// every option above that names the same setting overrides it.
    #[arg(skip)]
    pub launch: shared_types::config::LaunchConfig,
    /// The scenario's `[estimator]` is enabled (not an option: read from --config, or set by
    /// --estimator): estimator-proc runs between the plant and the controller.
    #[arg(skip)]
    pub runs_estimator: bool,
    /// The controller flies on the estimate (the scenario's `controller_input`, or
    /// --estimator).
    #[arg(skip)]
    pub controller_on_estimate: bool,
}

/// How --rt locks memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub enum Mlock {
    /// Each page once touched.
    #[default]
    OnFault,
    /// Every mapped page.
    All,
}

impl Mlock {
    pub fn as_arg(self) -> &'static str {
        match self {
            Mlock::OnFault => "on-fault",
            Mlock::All => "all",
        }
    }
}

/// A process that may run on the other host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RemoteRole {
    Controller,
    Planner,
    Recorder,
}

/// A duration in seconds, kept as written (the processes parse it again).
fn seconds(s: &str) -> Result<String, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 && !s.starts_with('+') => Ok(s.to_string()),
        _ => Err(format!(
            "'{s}' is not a number of seconds (e.g. 40 or 12.5)"
        )),
    }
}

fn existing_file(s: &str) -> Result<PathBuf, String> {
    let p = PathBuf::from(s);
    if p.is_file() {
        Ok(p)
    } else {
        Err(format!("'{s}': no such file"))
    }
}

/// The processes of `--remote`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RemoteList(pub Vec<RemoteRole>);

/// An IP:PORT address.
fn address(s: &str) -> Result<SocketAddr, String> {
    s.parse()
        .map_err(|_| format!("'{s}' is not an address IP:PORT (e.g. 127.0.0.1:8765)"))
}

/// A whole number of ticks >= 1.
fn ticks(s: &str) -> Result<u64, String> {
    match s.parse::<u64>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!("'{s}' is not a whole number of ticks >= 1")),
    }
}

fn remote_list(s: &str) -> Result<RemoteList, String> {
    let mut roles = Vec::new();
    for r in s.split(',') {
        roles.push(match r {
            "controller" => RemoteRole::Controller,
            "planner" => RemoteRole::Planner,
            "recorder" => RemoteRole::Recorder,
            "plant" => {
                return Err(format!(
                    "'{s}': the plant stays on this host (it owns the clock); valid: controller, planner, recorder"
                ))
            }
            _ => {
                return Err(format!(
                    "'{s}': unknown process '{r}'; valid: controller, planner, recorder"
                ))
            }
        });
    }
    Ok(RemoteList(roles))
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

    fn parse(args: &[&str]) -> Result<RunArgs, String> {
        Cli::try_parse_from(std::iter::once("run").chain(args.iter().copied()))
            .map(|c| c.run)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn bad_values_are_refused_naming_them() {
        let e = parse(&["--duration", "ten"]).unwrap_err();
        assert!(e.contains("'ten' is not a number of seconds"), "{e}");
        let e = parse(&["--remote", "plant", "--remote-host", "print"]).unwrap_err();
        assert!(e.contains("the plant stays on this host"), "{e}");
        let e = parse(&["--live", "nowhere"]).unwrap_err();
        assert!(e.contains("'nowhere'"), "{e}");
        let e = parse(&["--threads", "3"]).unwrap_err();
        assert!(e.contains("'3'"), "{e}");
        // --live with --no-record parses, and the plan refuses it (plan.rs).
        assert!(parse(&["--live", "--no-record"]).is_ok());
        let a = parse(&["--remote", "planner,recorder", "--remote-host", "print"]).unwrap();
        assert_eq!(
            a.remote,
            Some(RemoteList(vec![RemoteRole::Planner, RemoteRole::Recorder]))
        );
        assert!(
            parse(&["--remote", "planner"]).is_err(),
            "needs --remote-host"
        );
    }

    #[test]
    fn live_takes_an_optional_address_and_bridge_args_take_options() {
        let a = parse(&["--live", "--duration", "5"]).unwrap();
        assert_eq!(a.live, Some("127.0.0.1:8765".parse().unwrap()));
        assert_eq!(a.duration.as_deref(), Some("5"));
        let a = parse(&["--bridge-arg", "--delay-us", "--bridge-arg", "2000"]).unwrap();
        assert_eq!(a.bridge_arg, ["--delay-us", "2000"]);
        let a = parse(&["--trajectory", "--no-trajectory"]).unwrap();
        assert!(a.no_trajectory && !a.trajectory);
    }
}
