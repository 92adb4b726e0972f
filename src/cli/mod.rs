//! The `dgcal` command line: `serve`, `adjust`, `simulate`.

pub mod adjust;
pub mod serve;
pub mod simulate;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "dgcal",
    version,
    about = "GNSS/INS camera system calibration monitoring"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the HTTP service with its worker pool.
    Serve(serve::ServeArgs),
    /// Adjust flight documents and write their results.
    Adjust(adjust::AdjustArgs),
    /// Write simulated calibration flights with their truth.
    Simulate(simulate::SimulateArgs),
}

/// Runs the command line; the process exit code is the returned value.
pub fn run() -> std::process::ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Serve(args) => serve::run(args),
        Command::Adjust(args) => adjust::run(args),
        Command::Simulate(args) => simulate::run(args),
    }
}
