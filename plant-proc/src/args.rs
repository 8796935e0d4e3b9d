//! The plant process's options.

use clap::Parser;
use plant::failsafe::Policy;
use plant::node::{LatePolicy, Settings};
use runtime::cli::CommonArgs;

/// The plant process of quadsim (owns the simulation clock).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
pub struct Cli {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Lateness of a wake-up, in microseconds, that counts as a host stall.
    #[arg(long, value_name = "US", default_value_t = 300)]
    pub stall_threshold_us: u64,
    /// Seconds to wait for the controller at start-up.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
    pub startup_timeout: f64,
    /// What a late wake-up of the plant itself (a host stall) does to the schedule: `slip` moves
    /// the following deadlines by the stall (the simulated world pauses with the simulator, the
    /// slip is counted); `catch-up` keeps the wall-clock schedule and runs the backlog with held
    /// commands (every tick of the backlog is a host-stall miss).
    #[arg(long, value_enum, default_value_t = LateArg::Slip)]
    pub late_policy: LateArg,
    /// Failsafe: consecutive cycles without a timely command that hand the vehicle to the
    /// plant's safe descent (level attitude, bounded descent, motors off on the ground).
    #[arg(long, value_name = "N", default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    pub failsafe_after: u32,
    /// Failsafe: consecutive timely commands after which control is handed back.
    #[arg(long, value_name = "M", default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    pub hand_back_after: u32,
    /// Live status line on stderr (cycles, misses by kind, round-trip p99 so far); `auto`: when
    /// stderr is a terminal.
    #[arg(long, value_enum, default_value_t = StatusLine::Auto)]
    pub status_line: StatusLine,
    /// Busy-poll for the command this many microseconds before blocking (0: event wake-ups).
    #[arg(long, value_name = "US", default_value_t = 0)]
    pub poll_us: u64,
    /// Write no trajectory file (the metrics and the outcome table are still made).
    #[arg(long)]
    pub no_trajectory: bool,
    /// The trajectory file's format: csv (trajectory.csv, the default for one vehicle) or
    /// parquet (trajectory.parquet, the default for a fleet).
    #[arg(long, value_name = "FORMAT", value_parser = shared_types::trajectory::TrajectoryFormat::parse)]
    pub trajectory_format: Option<shared_types::trajectory::TrajectoryFormat>,
    /// Lockstep only: seconds without a command before the controller is declared gone.
    #[arg(long, value_name = "SECONDS", default_value_t = 5.0)]
    pub command_timeout: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StatusLine {
    Auto,
    Always,
    Never,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LateArg {
    Slip,
    CatchUp,
}

impl Cli {
    /// The plant node's settings.
    pub fn settings(&self) -> Settings {
        Settings {
            lockstep: self.common.lockstep,
            stall_threshold_ns: self.stall_threshold_us * 1000,
            late_policy: match self.late_policy {
                LateArg::Slip => LatePolicy::Slip,
                LateArg::CatchUp => LatePolicy::CatchUp,
            },
            failsafe: Policy {
                trip_after: self.failsafe_after,
                hand_back_after: self.hand_back_after,
            },
        }
    }

    /// The status line: `None` when stderr decides (auto).
    pub fn status_line(&self) -> Option<bool> {
        match self.status_line {
            StatusLine::Auto => None,
            StatusLine::Always => Some(true),
            StatusLine::Never => Some(false),
        }
    }
}
