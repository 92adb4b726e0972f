//! `dgcal serve`.

use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct ServeArgs {}

pub fn run(_args: ServeArgs) -> ExitCode {
    eprintln!("dgcal serve: not built yet");
    ExitCode::FAILURE
}
