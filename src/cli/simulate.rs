//! `dgcal simulate`.

use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct SimulateArgs {}

pub fn run(_args: SimulateArgs) -> ExitCode {
    eprintln!("dgcal simulate: not built yet");
    ExitCode::FAILURE
}
