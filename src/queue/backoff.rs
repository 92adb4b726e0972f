//! Waiting out storage trouble: capped exponential delays, and one log line per change of
//! state (healthy → failing → recovered) instead of one per loop.

use std::time::{Duration, Instant};

/// Capped exponential delays: `base`, `2·base`, `4·base`, … up to `cap`.
#[derive(Debug, Clone, Copy)]
pub struct Backoff {
    pub base: Duration,
    pub cap: Duration,
}

impl Backoff {
    /// The delay after `failures` consecutive failures (the first failure waits `base`).
    pub fn delay(&self, failures: u32) -> Duration {
        let factor = 2u32.saturating_pow(failures.saturating_sub(1).min(30));
        self.base.saturating_mul(factor).min(self.cap)
    }
}

/// Whether the store is failing, as the worker pool sees it.
#[derive(Debug, Default)]
pub struct StorageHealth {
    failures: u32,
    since: Option<Instant>,
}

impl StorageHealth {
    /// Records a storage failure of `what`; returns the consecutive failures so far. Logs
    /// an error on the first one only.
    pub fn failed(&mut self, what: &str, error: &dyn std::fmt::Display) -> u32 {
        self.failures = self.failures.saturating_add(1);
        if self.since.is_none() {
            self.since = Some(Instant::now());
            tracing::error!(error = %error, "storage failing ({what}); the worker pool backs off until it recovers");
        } else {
            tracing::debug!(error = %error, failures = self.failures, "storage still failing ({what})");
        }
        self.failures
    }

    /// Records a success; logs the recovery once.
    pub fn recovered(&mut self) {
        if let Some(since) = self.since.take() {
            tracing::info!(
                failures = self.failures,
                failing_ms = since.elapsed().as_millis() as u64,
                "storage recovered"
            );
        }
        self.failures = 0;
    }

    /// Consecutive failures (0 while healthy).
    pub fn failures(&self) -> u32 {
        self.failures
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_double_and_stop_at_the_cap() {
        let b = Backoff {
            base: Duration::from_millis(100),
            cap: Duration::from_secs(1),
        };
        let ms: Vec<u128> = (1..=7).map(|n| b.delay(n).as_millis()).collect();
        assert_eq!(ms, [100, 200, 400, 800, 1000, 1000, 1000]);
        assert_eq!(b.delay(u32::MAX), Duration::from_secs(1));
        assert_eq!(b.delay(0), Duration::from_millis(100));
    }

    #[test]
    fn health_counts_consecutive_failures_until_a_success() {
        let mut h = StorageHealth::default();
        assert_eq!(h.failed("claim", &"full"), 1);
        assert_eq!(h.failed("claim", &"full"), 2);
        h.recovered();
        assert_eq!(h.failures(), 0);
        assert_eq!(h.failed("claim", &"full"), 1);
    }
}
