//! One job: the stored document through the engine's validation and adjustment. Synchronous,
//! run on the blocking pool; the service never computes a Jacobian itself.

use crate::adjust::{AdjustError, AdjustmentResult};
use crate::flight::{
    FlightDefaults, FlightError, merge_adjustment, parse_document, validate_document,
};
use crate::store::{ClaimedJob, StoreError};

/// Why a job did not produce a result.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// The stored document no longer validates (the installation's defaults changed since).
    #[error("flight document refused: {0}")]
    Flight(#[from] FlightError),
    #[error("adjustment: {0}")]
    Engine(#[from] AdjustError),
    /// The engine panicked; the panic is contained to this job.
    #[error("the engine panicked: {0}")]
    Panic(String),
    #[error("store: {0}")]
    Store(#[from] StoreError),
    /// The blocking task was lost (runtime shutting down).
    #[error("the job's task ended early: {0}")]
    Interrupted(String),
}

impl JobError {
    /// Whether running the same job again can help: the engine is deterministic, so only
    /// storage and interruption failures are retried.
    pub fn is_retryable(&self) -> bool {
        match self {
            Self::Flight(_) | Self::Panic(_) => false,
            Self::Engine(e) => e.is_retryable(),
            Self::Store(e) => e.is_retryable(),
            Self::Interrupted(_) => true,
        }
    }

    /// A short label for metrics.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Flight(_) => "flight",
            Self::Engine(_) => "engine",
            Self::Panic(_) => "panic",
            Self::Store(_) => "store",
            Self::Interrupted(_) => "interrupted",
        }
    }
}

/// Validates the stored document with the installation's defaults (over the service's) and
/// the job's option override (over the document's own), then adjusts it.
pub fn run_engine(
    job: &ClaimedJob,
    service: &FlightDefaults,
) -> Result<AdjustmentResult, JobError> {
    let defaults = job.installation_settings.flight_defaults(service);
    let mut document = parse_document(&job.flight.document)?;
    if let Some(options) = &job.options_override {
        let own = document.adjustment.take().unwrap_or_default();
        document.adjustment = Some(merge_adjustment(options, &own));
    }
    let flight = validate_document(&document, &defaults)?;
    Ok(crate::adjust::adjust(&flight)?)
}

/// The text of a caught panic.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "non-string panic payload".into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flight::GroupMode;

    #[test]
    fn only_storage_and_interruptions_are_retried() {
        let engine = JobError::Engine(AdjustError::Numerical {
            message: "nan".into(),
        });
        assert!(!engine.is_retryable());
        assert!(!JobError::Panic("boom".into()).is_retryable());
        assert!(!JobError::Flight(FlightError::invalid("/day", "bad")).is_retryable());
        assert!(JobError::Interrupted("cancelled".into()).is_retryable());
        let busy = JobError::Store(StoreError::Database(sqlx::Error::PoolTimedOut));
        assert!(busy.is_retryable());
        assert!(!JobError::Store(StoreError::Constraint("x".into())).is_retryable());
    }

    #[test]
    fn panic_messages_are_recovered() {
        let caught = std::panic::catch_unwind(|| panic!("index {} out of range", 3)).unwrap_err();
        assert_eq!(panic_message(caught.as_ref()), "index 3 out of range");
        let caught = std::panic::catch_unwind(|| panic!("plain")).unwrap_err();
        assert_eq!(panic_message(caught.as_ref()), "plain");
    }

    #[test]
    fn a_stored_document_that_no_longer_parses_is_a_flight_error() {
        let job = ClaimedJob {
            id: crate::store::JobId(1),
            attempts: 1,
            max_attempts: 3,
            options_override: Some(crate::flight::AdjustmentDocument {
                position_offsets: Some(GroupMode::Block),
                ..Default::default()
            }),
            flight: crate::store::StoredFlight {
                row_id: 1,
                installation: "a".into(),
                flight_id: "b".into(),
                document: b"{\"format\": 1}".to_vec(),
            },
            installation_settings: Default::default(),
            suspect: false,
            transient_failures: 0,
        };
        let err = run_engine(&job, &FlightDefaults::default()).unwrap_err();
        assert!(
            matches!(&err, JobError::Flight(e) if e.pointer() == "/format"),
            "{err}"
        );
        assert!(!err.is_retryable());
    }
}
