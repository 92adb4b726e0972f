//! `dgcal adjust`.

use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct AdjustArgs {}

pub fn run(_args: AdjustArgs) -> ExitCode {
    eprintln!("dgcal adjust: not built yet");
    ExitCode::FAILURE
}
