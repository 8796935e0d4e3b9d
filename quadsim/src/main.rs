//! `quadsim`: one command for every job a user does with quadsim. The five process binaries
//! (plant-proc, controller-proc, planner-proc, quadsim-recorder, quadsim-bridge) are the nodes
//! that `quadsim run` starts; users do not type them.

use clap::{Parser, Subcommand};
use quadsim::{cmd, launch};

/// quadsim: a real-time, multi-process quadrotor flight simulation (iceoryx2, 1 kHz).
#[derive(Parser, Debug)]
#[command(name = "quadsim", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run a scenario through its processes (what ./launch.sh runs): start them in order,
    /// supervise and restart them, write the summary and the figures.
    Run(Box<launch::options::RunArgs>),
    /// Run a scenario in one process (plant, controller and planner in one thread, no IPC,
    /// deterministic): trajectory.csv (a fleet's: trajectory.parquet), flight.mcap and
    /// summary.json.
    Sim(cmd::sim::Cli),
    /// Read a run's flight log (flight.mcap): figures, CSV export, a completeness check.
    Log(cmd::log::Cli),
    /// Replay a flight log through the controller and compare every command bit for bit.
    Replay(cmd::replay::Cli),
    /// Merge a run's reports into summary.json and print the one-screen summary (exit 3 when a
    /// log lost samples).
    Summary(cmd::summary::Cli),
    /// Print or write the wire contract for C, C++ and Python.
    Contract(cmd::contract::Cli),
}

fn main() -> std::process::ExitCode {
    let code = match Cli::parse().command {
        Command::Run(a) => launch::main(*a),
        Command::Sim(a) => cmd::sim::main(a),
        Command::Log(a) => cmd::log::main(a),
        Command::Replay(a) => cmd::replay::main(a),
        Command::Summary(a) => cmd::summary::main(a),
        Command::Contract(a) => return cmd::contract::main(a),
    };
    std::process::ExitCode::from(u8::try_from(code).unwrap_or(1))
}
