//! `dgcal migrate-store --from URL --to URL`: moves a whole store (every installation's
//! flights, sources, jobs, results, day records, withdrawals, imports, reviews, events,
//! recommendations and webhooks) into an empty store, typically SQLite to PostgreSQL, and
//! verifies it table by table (rows and SHA-256 on both sides). Prints the verification as
//! JSON; exits non-zero, with nothing written, where the target is not empty or the copy fails.

use std::process::ExitCode;

use crate::store::{OpenOptions, Store};

#[derive(Debug, clap::Args)]
pub struct MigrateStoreArgs {
    /// The store to copy from (`sqlite://PATH` or `postgres://…`); it must exist.
    #[arg(long)]
    pub from: String,
    /// The empty store to copy into (created and migrated where SQLite).
    #[arg(long)]
    pub to: String,
}

/// Runs `dgcal migrate-store`.
pub fn run(args: MigrateStoreArgs) -> ExitCode {
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("dgcal migrate-store: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(migrate(&args)) {
        Ok(report) => {
            println!(
                "{}",
                serde_json::to_string_pretty(&report).unwrap_or_default()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("dgcal migrate-store: {e}");
            ExitCode::FAILURE
        }
    }
}

async fn migrate(
    args: &MigrateStoreArgs,
) -> Result<crate::store::transfer::TransferReport, String> {
    let source = Store::open(
        &args.from,
        OpenOptions {
            create_if_missing: Some(false),
        },
    )
    .await
    .map_err(|e| format!("--from {}: {e}", args.from))?;
    let target = Store::open(
        &args.to,
        OpenOptions {
            create_if_missing: Some(true),
        },
    )
    .await
    .map_err(|e| format!("--to {}: {e}", args.to))?;
    let report = target.copy_from(&source).await.map_err(|e| e.to_string())?;
    source.close().await;
    target.close().await;
    Ok(report)
}
