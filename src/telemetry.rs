//! The tracing subscriber, and CPU work on the blocking pool inside the caller's span.

use tracing::Span;
use tracing_subscriber::EnvFilter;

/// Installs the global subscriber: `RUST_LOG` where set, else `filter`; JSON lines where
/// `json`. A second call (several apps in one test process) keeps the first subscriber.
pub fn init(filter: &str, json: bool) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(filter));
    // Colours only for a terminal: a log file or collector gets plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_writer(std::io::stderr);
    let _already_set = if json {
        builder
            .json()
            .flatten_event(true)
            .with_current_span(true)
            .try_init()
    } else {
        builder.try_init()
    };
}

/// Runs `work` on tokio's blocking pool (never on the runtime's worker threads), inside the
/// span current at the call, so the engine's events carry `job.id`.
pub fn spawn_blocking_in_span<F, R>(work: F) -> tokio::task::JoinHandle<R>
where
    F: FnOnce() -> R + Send + 'static,
    R: Send + 'static,
{
    let span = Span::current();
    tokio::task::spawn_blocking(move || span.in_scope(work))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn blocking_work_runs_off_the_runtime_thread_in_the_callers_span() {
        // A global registry gives spans ids on every thread.
        let _ = tracing::subscriber::set_global_default(tracing_subscriber::registry());
        let span = tracing::info_span!("job", job.id = 7);
        let caller = std::thread::current().id();
        let (thread, in_span) = {
            let _entered = span.enter();
            spawn_blocking_in_span(move || (std::thread::current().id(), Span::current().id()))
        }
        .await
        .unwrap();
        assert_ne!(thread, caller);
        assert!(span.id().is_some());
        assert_eq!(in_span, span.id());
    }
}
