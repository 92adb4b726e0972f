//! The `dgcal` command line: `serve`, `adjust`, `simulate`, `convert`, `export`.

pub mod adjust;
pub mod convert;
pub mod export;
pub mod migrate_store;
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
    /// Convert production files (Metashape, PAT-B, IGN, EO tables, SBET, ODM) into a flight.
    Convert(Box<convert::ConvertArgs>),
    /// Write a stored result in a production format (calibration XML, PAT-B, POSPac, IE).
    Export(export::ExportArgs),
    /// Copy a whole store into an empty one (SQLite to PostgreSQL) and verify it.
    MigrateStore(migrate_store::MigrateStoreArgs),
}

/// Runs the command line; the process exit code is the returned value.
pub fn run() -> std::process::ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Serve(args) => serve::run(args),
        Command::Adjust(args) => adjust::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Convert(args) => convert::run(*args),
        Command::Export(args) => export::run(args),
        Command::MigrateStore(args) => migrate_store::run(args),
    }
}
