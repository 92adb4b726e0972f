//! Fault injection for the storage-fault tests: an armed operation fails with a real SQLite
//! result code (`SQLITE_FULL`, `SQLITE_READONLY`, …) as if the file system had refused it,
//! where a tiny file system cannot be mounted. Disarmed (the normal case) it costs one
//! relaxed atomic load per store call.

use std::borrow::Cow;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use super::StoreError;

/// A store operation that can be made to fail.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultPoint {
    /// The claim's commit (`claim_job`).
    Claim,
    /// Storing a result (`complete_job`).
    Complete,
    /// Recording a failure (`fail_job`).
    Fail,
    /// The ingest transaction's commit.
    Ingest,
    /// The readiness write probe.
    Probe,
}

/// Armed faults: (operation, SQLite result code, failures left).
#[derive(Debug, Default)]
pub struct FaultInjector {
    armed: AtomicBool,
    faults: Mutex<Vec<(FaultPoint, i32, u32)>>,
}

impl FaultInjector {
    /// The next `times` calls of `point` fail with SQLite result `code` (13 = full,
    /// 8 = read-only, 10 = I/O error).
    pub fn fail(&self, point: FaultPoint, code: i32, times: u32) {
        let mut faults = self.faults.lock().expect("not poisoned");
        faults.retain(|(p, _, _)| *p != point);
        faults.push((point, code, times));
        self.armed.store(true, Ordering::Release);
    }

    /// Disarms every fault.
    pub fn clear(&self) {
        self.faults.lock().expect("not poisoned").clear();
        self.armed.store(false, Ordering::Release);
    }

    /// The injected error for `point`, if one is armed.
    pub(crate) fn check(&self, point: FaultPoint) -> Result<(), StoreError> {
        if !self.armed.load(Ordering::Acquire) {
            return Ok(());
        }
        let mut faults = self.faults.lock().expect("not poisoned");
        let Some(fault) = faults.iter_mut().find(|(p, _, n)| *p == point && *n > 0) else {
            return Ok(());
        };
        fault.2 -= 1;
        let code = fault.1;
        faults.retain(|(_, _, n)| *n > 0);
        if faults.is_empty() {
            self.armed.store(false, Ordering::Release);
        }
        Err(StoreError::Database(sqlx::Error::Database(Box::new(
            InjectedError { code },
        ))))
    }
}

/// A database error carrying a SQLite result code, as sqlx reports real ones.
#[derive(Debug)]
struct InjectedError {
    code: i32,
}

impl std::fmt::Display for InjectedError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = match self.code & 0xff {
            8 => "attempt to write a readonly database",
            10 => "disk I/O error",
            13 => "database or disk is full",
            _ => "injected failure",
        };
        write!(f, "(code: {}) {what} (injected)", self.code)
    }
}

impl std::error::Error for InjectedError {}

impl sqlx::error::DatabaseError for InjectedError {
    fn message(&self) -> &str {
        "injected failure"
    }

    fn code(&self) -> Option<Cow<'_, str>> {
        Some(Cow::Owned(self.code.to_string()))
    }

    fn as_error(&self) -> &(dyn std::error::Error + Send + Sync + 'static) {
        self
    }

    fn as_error_mut(&mut self) -> &mut (dyn std::error::Error + Send + Sync + 'static) {
        self
    }

    fn into_error(self: Box<Self>) -> Box<dyn std::error::Error + Send + Sync + 'static> {
        self
    }

    fn kind(&self) -> sqlx::error::ErrorKind {
        sqlx::error::ErrorKind::Other
    }
}
