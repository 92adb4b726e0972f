//! `dgcal serve`: the HTTP service with its worker pool.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use tokio_util::sync::CancellationToken;

use crate::app::Application;
use crate::settings::{Overrides, Settings};

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Configuration file over the built-in defaults (config/default.toml).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Listen address, over the configuration.
    #[arg(long, value_name = "ADDR")]
    pub listen: Option<SocketAddr>,
    /// Database URL (`sqlite://PATH` or `postgres://…`), over the configuration.
    #[arg(long, value_name = "URL")]
    pub database: Option<String>,
}

pub fn run(args: ServeArgs) -> ExitCode {
    let overrides = Overrides {
        listen: args.listen,
        database_url: args.database,
    };
    let settings = match Settings::load(args.config.as_deref(), &overrides) {
        Ok(settings) => settings,
        Err(e) => {
            crate::telemetry::init("info", false);
            tracing::error!(error = %e, "refusing to start");
            return ExitCode::FAILURE;
        }
    };
    crate::telemetry::init(&settings.log_filter, settings.json_logs);
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(runtime) => runtime,
        Err(e) => {
            tracing::error!(error = %e, "cannot start the async runtime");
            return ExitCode::FAILURE;
        }
    };
    let outcome = runtime.block_on(async move {
        let application = Application::build(settings).await?;
        let shutdown = CancellationToken::new();
        tokio::spawn(on_signal(shutdown.clone()));
        application.run(shutdown).await
    });
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(error = %error_chain(&e), "dgcal serve failed");
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes on one line, each cause once: wrappers such as sqlx's repeat
/// their source's text, which `{:#}` would print again for every level.
pub fn error_chain(error: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in error.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Cancels on Ctrl-C or SIGTERM (what `docker stop` sends).
async fn on_signal(shutdown: CancellationToken) {
    let interrupt = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(term) => term,
                Err(e) => {
                    tracing::error!(error = %e, "cannot listen for SIGTERM");
                    let _ = interrupt.await;
                    shutdown.cancel();
                    return;
                }
            };
        tokio::select! {
            _ = interrupt => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    let _ = interrupt.await;
    tracing::info!("shutting down");
    shutdown.cancel();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("database: {0}")]
    struct Wrapper(#[source] std::io::Error);

    #[test]
    fn each_cause_is_printed_once() {
        let io = std::io::Error::other("attempt to write a readonly database");
        let e = anyhow::Error::new(Wrapper(io)).context("opening the database sqlite://x");
        assert_eq!(
            error_chain(&e),
            "opening the database sqlite://x: database: attempt to write a readonly database"
        );
        assert_eq!(
            format!("{e:#}").matches("readonly").count(),
            2,
            "what {{:#}} does"
        );
    }
}
