//! `switchpush`: the command line. Argument parsing and wiring only; the
//! science lives in `switchpush-core`, the drawings in `switchpush-viz`.

mod args;
mod cmd;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "switchpush", version, about = "Switching-push-point planning for planar pushing", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the built-in objects, or show one (or a custom object file).
    Objects(cmd::objects::ObjectsArgs),
    /// Push an object at constant velocity in the quasi-static simulator.
    Sim(cmd::sim::SimArgs),
    /// Run one simulated episode (SP-MPC or SP-PP; DDPG-HER with its model).
    Episode(cmd::episode::EpisodeArgs),
    /// Evaluate a selector over random starts (success rate and metrics).
    Eval(cmd::eval::EvalArgs),
    /// Train a push-point selection policy (DQN) in simulation, or the DDPG-HER baseline.
    Train(cmd::train::TrainArgs),
    /// Rerun the paper's experiments (Fig. 8, Fig. 10) for SP-MPC, SP-PP and DDPG-HER, and write the report.
    Repro(cmd::repro::ReproArgs),
    /// Run the service: gRPC and REST servers with an embedded worker.
    Serve(cmd::serve::ServeArgs),
    /// Load-test the service on loopback: concurrent Plan calls, then a burst of tasks.
    Loadtest(cmd::loadtest::LoadtestArgs),
    /// Soak the service on loopback: submissions, cancels, worker kills and Plan load, then an audit.
    Soak(cmd::soak::SoakArgs),
    /// Lease tasks from a server and run them.
    Worker(cmd::worker::WorkerArgs),
    /// Submit, list, watch and cancel tasks on a server.
    Tasks(cmd::client::TasksArgs),
    /// List, show, download and alias model versions on a server.
    Models(cmd::client::ModelsArgs),
    /// Run one live episode on a lab cell over zenoh, without the server.
    Live(cmd::live::LiveArgs),
    /// Transfer test and latency figures: live episodes on several simulated cells at once.
    LiveEval(cmd::live_eval::LiveEvalArgs),
    /// Run a simulated lab cell on zenoh (rapier3d physics) until Ctrl-C.
    CellSim(cmd::cell_sim::CellSimArgs),
    /// Check that a cell conforms to the cell protocol: drives it through every mode, rejection and timeout.
    CellCheck(cmd::cell_check::CellCheckArgs),
}

fn main() -> std::process::ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            // One line naming what is wrong, not a page of usage.
            let text = e.to_string();
            let line = text
                .lines()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("error: bad arguments");
            eprintln!("{line}");
            return std::process::ExitCode::from(2);
        }
        Err(e) => {
            let _ = e.print();
            return std::process::ExitCode::SUCCESS;
        }
    };
    let result = match cli.command {
        Command::Objects(a) => cmd::objects::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Episode(a) => cmd::episode::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Repro(a) => cmd::repro::run(a),
        Command::Serve(a) => cmd::serve::run(a),
        Command::Loadtest(a) => cmd::loadtest::run(a),
        Command::Soak(a) => cmd::soak::run(a),
        Command::Worker(a) => cmd::worker::run(a),
        Command::Tasks(a) => cmd::client::tasks(a),
        Command::Models(a) => cmd::client::models(a),
        Command::Live(a) => cmd::live::run(a),
        Command::LiveEval(a) => cmd::live_eval::run(a),
        Command::CellSim(a) => cmd::cell_sim::run(a),
        Command::CellCheck(a) => cmd::cell_check::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
