//! Analysed reports kept while nothing they depend on changed. Dashboards ask the same
//! questions over and over (the report, a few series, every minute, on several screens); the
//! installation's stability version (moved by database triggers on every write, from whichever
//! process, migration 0003) says when an answer is stale. A miss reads and analyses afresh.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use chrono::NaiveDate;

use super::{Inputs, load};
use crate::flight::FlightDefaults;
use crate::stability::{RowRange, SeriesParameter, SeriesRow, StabilityReport, series_between};
use crate::store::{Store, StoreError};
use crate::telemetry::spawn_blocking_in_span;

/// Installations kept; past it the least recently used goes.
const INSTALLATIONS: usize = 32;
/// Reports (distinct `from`/`to`/`window_days`) kept per installation.
const REPORTS: usize = 8;

/// The query a report answers; the default is the whole history with the default window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct ReportQuery {
    pub from: Option<NaiveDate>,
    pub to: Option<NaiveDate>,
    pub window_days: Option<u32>,
}

#[derive(Debug)]
struct Entry {
    version: i64,
    inputs: Arc<Inputs>,
    /// Most recently used last.
    reports: Vec<(ReportQuery, Arc<StabilityReport>)>,
    used: u64,
}

#[derive(Debug, Default)]
struct Entries {
    by_installation: HashMap<String, Entry>,
    clock: u64,
}

/// See the module documentation.
#[derive(Debug, Clone, Default)]
pub struct ReportCache {
    entries: Arc<Mutex<Entries>>,
}

impl ReportCache {
    fn lock(&self) -> std::sync::MutexGuard<'_, Entries> {
        // Plain maps of immutable values: a panic elsewhere leaves nothing half-done.
        self.entries.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The installation's inputs as they stand; `None` where it does not exist.
    pub async fn inputs(
        &self,
        store: &Store,
        installation: &str,
        defaults: &FlightDefaults,
    ) -> Result<Option<(i64, Arc<Inputs>)>, StoreError> {
        let version = store.stability_version(installation).await?;
        {
            let mut entries = self.lock();
            entries.clock += 1;
            let now = entries.clock;
            if let Some(entry) = entries.by_installation.get_mut(installation)
                && entry.version == version
            {
                entry.used = now;
                metrics::counter!("dgcal_report_cache_total", "outcome" => "hit").increment(1);
                return Ok(Some((version, entry.inputs.clone())));
            }
        }
        metrics::counter!("dgcal_report_cache_total", "outcome" => "miss").increment(1);
        // Read after the version: a write in between only makes the next read miss again.
        let Some(inputs) = load(store, installation, defaults).await? else {
            return Ok(None);
        };
        let inputs = Arc::new(inputs);
        let mut entries = self.lock();
        entries.clock += 1;
        let used = entries.clock;
        if entries.by_installation.len() >= INSTALLATIONS
            && !entries.by_installation.contains_key(installation)
            && let Some(oldest) = entries
                .by_installation
                .iter()
                .min_by_key(|(_, e)| e.used)
                .map(|(k, _)| k.clone())
        {
            entries.by_installation.remove(&oldest);
        }
        entries.by_installation.insert(
            installation.to_string(),
            Entry {
                version,
                inputs: inputs.clone(),
                reports: Vec::new(),
                used,
            },
        );
        Ok(Some((version, inputs)))
    }

    /// The report for `query`, analysed once per stability version.
    pub async fn report(
        &self,
        store: &Store,
        installation: &str,
        defaults: &FlightDefaults,
        query: ReportQuery,
    ) -> Result<Option<Arc<StabilityReport>>, StoreError> {
        let Some((version, inputs)) = self.inputs(store, installation, defaults).await? else {
            return Ok(None);
        };
        if let Some(entry) = self.lock().by_installation.get_mut(installation)
            && entry.version == version
            && let Some(k) = entry.reports.iter().position(|(q, _)| *q == query)
        {
            let hit = entry.reports.remove(k);
            let report = hit.1.clone();
            entry.reports.push(hit);
            return Ok(Some(report));
        }
        let report = spawn_blocking_in_span(move || {
            Arc::new(inputs.report(&inputs.options(query.from, query.to, query.window_days)))
        })
        .await
        .map_err(|e| StoreError::Constraint(format!("stability analysis: {e}")))?;
        if let Some(entry) = self.lock().by_installation.get_mut(installation)
            && entry.version == version
        {
            if entry.reports.len() >= REPORTS {
                entry.reports.remove(0);
            }
            entry.reports.push((query, report.clone()));
        }
        Ok(Some(report))
    }

    /// One series of the report for `query`: from that report where it is held, else straight
    /// from the analysis (nothing cached: building the whole report would cost more than the
    /// series, and the report's own request caches it).
    pub async fn series(
        &self,
        store: &Store,
        installation: &str,
        defaults: &FlightDefaults,
        query: ReportQuery,
        parameter: SeriesParameter,
        rows: RowRange,
    ) -> Result<Option<Vec<SeriesRow>>, StoreError> {
        let Some((version, inputs)) = self.inputs(store, installation, defaults).await? else {
            return Ok(None);
        };
        let held = self
            .lock()
            .by_installation
            .get(installation)
            .filter(|entry| entry.version == version)
            .and_then(|entry| entry.reports.iter().find(|(q, _)| *q == query))
            .map(|(_, report)| report.clone());
        let rows = spawn_blocking_in_span(move || match held {
            Some(report) => series_between(&report, parameter, rows),
            None => inputs.series(
                &inputs.options(query.from, query.to, query.window_days),
                parameter,
                rows,
            ),
        })
        .await
        .map_err(|e| StoreError::Constraint(format!("stability analysis: {e}")))?;
        Ok(Some(rows))
    }

    /// Whether a report for `query` of this version is held.
    #[cfg(test)]
    pub(crate) fn holds(&self, installation: &str, version: i64, query: ReportQuery) -> bool {
        self.lock()
            .by_installation
            .get(installation)
            .is_some_and(|e| e.version == version && e.reports.iter().any(|(q, _)| *q == query))
    }
}
