//! The `mrta` command: generate scenarios, run episodes, view them, benchmark. `main.rs` only calls
//! [`main`]; tests call [`run_cli`] with the same arguments a user would type.

pub mod bench;
pub mod cli;
pub mod eval;
pub mod run;
pub mod solve;
pub mod swarm;
pub mod topology;
pub mod view;

use std::process::ExitCode;

use clap::Parser;
use cli::Command;

/// Parses the process arguments, runs, and maps an error to a message and exit code 1.
pub fn main() -> ExitCode {
    let args = cli::Cli::parse();
    mrta_swarm::net::init_tracing();
    mrta_swarm::args::exit_code(run_cli(args))
}

/// Runs one parsed command line.
pub fn run_cli(args: cli::Cli) -> anyhow::Result<()> {
    let command = match args.command {
        Some(c) => c,
        None => match cli::Cli::parse_from(["mrta", "run"]).command {
            Some(c) => c,
            None => unreachable!("`run` parses to a command"),
        },
    };
    match command {
        Command::Generate(a) => run::generate(&a),
        Command::Run(a) => run::run(&a).map(|_| ()),
        Command::Solve(a) => solve::run(&a).map(|_| ()),
        Command::View(a) => view::run(&a),
        Command::Key(a) => run::write_key(&a),
        Command::RobotsCopy(a) => run::robots_copy(&a),
        Command::Router(a) => run::router(&a),
        Command::Bench(a) => bench::run(&a),
        Command::RobotNode(a) => mrta_robot_node::run(a),
        Command::WorldSim(a) => mrta_world_sim::run(a),
        Command::Policy(a) => mrta_policy::cli::run(&a),
        Command::Train(a) => {
            let command: Vec<String> = std::env::args().collect();
            mrta_train::cli::run(&a, &mrta_train::output::card_command(&command)).map(|_| ())
        }
        Command::Analyze(cli::Analyze::Sinkhorn(a)) => mrta_train::analyze::run(&a).map(|_| ()),
        Command::Analyze(cli::Analyze::Topology(a)) => topology::run(&a).map(|_| ()),
        Command::Eval(a) => eval::run(&a),
    }
}
