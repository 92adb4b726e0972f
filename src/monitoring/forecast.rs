//! The DG forecast of seed paper table 5, kept current in the background: after every change to
//! an installation (a new result, a review, an import, an event) the long-term analysis is run
//! once, the recommendation is kept as issued, and every result whose cached forecast applied
//! another calibration than its segment's current one is intersected again
//! ([`direct_georeferencing`] of all its ground points from the GNSS/INS EO corrected by that
//! boresight) and stored. Requests for one installation coalesce: a burst of results costs one
//! analysis and, where the calibration moved, one pass over the documents.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use tokio::sync::Notify;
use tokio_util::sync::CancellationToken;
use tracing::Instrument;

use super::{ReportCache, ReportQuery, load};
use crate::adjust::{Calibration, PointSelection, direct_georeferencing};
use crate::flight::{FlightDefaults, parse_flight};
use crate::stability::forecast_calibrations;
use crate::store::{Store, StoreError, StoredDayRecord};
use crate::telemetry::spawn_blocking_in_span;

/// A cached forecast is kept while its boresight differs from the calibration to apply by at
/// most this much on every angle (rad): 1e-7 rad moves a ground point by 0.2 mm at 2 km flying
/// height, three orders below the decimetre DG accuracy the forecast reports. Without it every
/// new day would shift the long-term mean by a hair and re-intersect ten years of flights.
pub const FORECAST_TOLERANCE_RAD: f64 = 1e-7;

/// Documents parsed and intersected per blocking task and per write transaction.
const CHUNK: usize = 64;

#[derive(Debug, Default)]
struct State {
    queued: BTreeSet<String>,
    running: Option<String>,
    /// Changes being written right now (a [`ChangeGuard`] each), by installation.
    changing: Vec<String>,
}

#[derive(Debug)]
struct Inner {
    store: Store,
    defaults: FlightDefaults,
    /// Warmed with the whole-history report after each refresh, so that the first dashboard
    /// read after a change does not pay for the analysis.
    reports: ReportCache,
    state: Mutex<State>,
    wake: Notify,
}

/// Handle to the background task that keeps forecasts and recommendations current.
#[derive(Debug, Clone)]
pub struct ForecastRefresher {
    inner: Arc<Inner>,
}

/// Held while a change to an installation is written; its drop requests the refresh. Until then
/// reports say `refreshing`, so no reader sees a new day without knowing its forecast is due.
#[derive(Debug)]
pub struct ChangeGuard {
    refresher: ForecastRefresher,
    installation: String,
}

impl Drop for ChangeGuard {
    fn drop(&mut self) {
        let mut state = self.refresher.lock();
        if let Some(i) = state.changing.iter().position(|n| *n == self.installation) {
            state.changing.swap_remove(i);
        }
        state.queued.insert(std::mem::take(&mut self.installation));
        drop(state);
        self.refresher.inner.wake.notify_one();
    }
}

/// What one refresh did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RefreshOutcome {
    /// Forecasts computed (their calibration had moved, or there was none yet).
    pub computed: usize,
    /// Forecasts dropped: their segment has no accepted day to take a calibration from.
    pub cleared: usize,
    /// Whether a changed recommendation was kept as issued.
    pub recommendation_issued: bool,
}

impl ForecastRefresher {
    /// `defaults`: the service's fallback sigmas (documents are parsed with the installation's
    /// settings over them, as the worker does); `reports`: the cache the API reads through.
    pub fn new(store: Store, defaults: FlightDefaults, reports: ReportCache) -> Self {
        Self {
            inner: Arc::new(Inner {
                store,
                defaults,
                reports,
                state: Mutex::default(),
                wake: Notify::new(),
            }),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // The state is a few sets: a panic elsewhere cannot leave it inconsistent.
        self.inner
            .state
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Marks a change to `installation` in progress; the refresh is requested when the guard
    /// drops (after the change is committed, or abandoned).
    pub fn change(&self, installation: &str) -> ChangeGuard {
        self.lock().changing.push(installation.to_string());
        ChangeGuard {
            refresher: self.clone(),
            installation: installation.to_string(),
        }
    }

    /// Asks for a refresh of `installation` (coalesced with any already queued).
    pub fn request(&self, installation: &str) {
        self.lock().queued.insert(installation.to_string());
        self.inner.wake.notify_one();
    }

    /// Whether a refresh of `installation` is queued, running, or about to be requested.
    pub fn is_refreshing(&self, installation: &str) -> bool {
        let state = self.lock();
        state.queued.contains(installation)
            || state.running.as_deref() == Some(installation)
            || state.changing.iter().any(|n| n == installation)
    }

    /// Refreshes queued installations one at a time until `cancel` fires.
    pub async fn run(self, cancel: CancellationToken) {
        loop {
            let next = {
                let mut state = self.lock();
                let next = state.queued.pop_first();
                state.running.clone_from(&next);
                next
            };
            let Some(installation) = next else {
                tokio::select! {
                    () = cancel.cancelled() => return,
                    () = self.inner.wake.notified() => continue,
                }
            };
            let span = tracing::info_span!("dg_forecast_refresh", installation = %installation);
            let started = Instant::now();
            let this = self.clone();
            let name = installation.clone();
            // A task of its own: a panic fails this refresh, not the refresher.
            let mut work = tokio::spawn(
                async move {
                    let outcome = this.refresh_now(&name).await;
                    if outcome.is_ok() {
                        let warmed = this
                            .inner
                            .reports
                            .report(
                                &this.inner.store,
                                &name,
                                &this.inner.defaults,
                                ReportQuery::default(),
                            )
                            .await;
                        // The fresh whole-history report raises the alerts and sets the gauges.
                        let observed = match warmed {
                            Ok(Some(report)) => super::alerts::observe(&this.inner.store, &report)
                                .await
                                .map(|_| ()),
                            Ok(None) => Ok(()),
                            Err(e) => Err(e),
                        };
                        if let Err(e) = observed {
                            tracing::warn!(error = %e, "report cache not warmed or alerts not raised");
                        }
                    }
                    outcome
                }
                .instrument(span.clone()),
            );
            let outcome = tokio::select! {
                () = cancel.cancelled() => {
                    work.abort();
                    None
                }
                joined = &mut work => Some(joined.unwrap_or_else(|e| {
                    Err(StoreError::Constraint(format!("forecast refresh ended: {e}")))
                })),
            };
            self.lock().running = None;
            let Some(outcome) = outcome else { return };
            metrics::histogram!("dgcal_forecast_refresh_seconds")
                .record(started.elapsed().as_secs_f64());
            let _enter = span.enter();
            match outcome {
                Ok(o) => tracing::debug!(
                    computed = o.computed,
                    cleared = o.cleared,
                    recommendation_issued = o.recommendation_issued,
                    duration_ms = started.elapsed().as_millis() as u64,
                    "forecasts current"
                ),
                // A later change requests another try; the last forecasts stay served.
                Err(e) => tracing::warn!(error = %e, "forecast refresh failed"),
            }
        }
    }

    /// One refresh of `installation`, now (the background task's unit of work; tests and
    /// benchmarks call it directly).
    pub async fn refresh_now(&self, installation: &str) -> Result<RefreshOutcome, StoreError> {
        let store = &self.inner.store;
        // Instances on one database refresh an installation one at a time: read, compute and
        // write must not interleave with another instance's.
        let _exclusive = store.exclusive(&format!("forecast/{installation}")).await?;
        let Some(inputs) = load(store, installation, &self.inner.defaults).await? else {
            return Ok(RefreshOutcome::default());
        };
        let rows = store.day_record_rows(installation).await?;
        let unit = inputs.unit;
        let (inputs, report, plan) = spawn_blocking_in_span(move || {
            let options = inputs.options(None, None, None);
            let (report, calibrations) =
                forecast_calibrations(&inputs.records, &inputs.reviews, &inputs.events, &options);
            let plan = Plan::of(rows, |day| calibrations.for_day(day));
            (inputs, report, plan)
        })
        .await
        .map_err(|e| StoreError::Constraint(format!("forecast analysis: {e}")))?;
        let recommendation_issued = store
            .record_recommendation(installation, &report.recommended, unit)
            .await?;
        let defaults = Arc::new(inputs.defaults);
        let computed = plan.stale.len();
        let mut stale = plan.stale;
        while !stale.is_empty() {
            let chunk: Vec<(StoredDayRecord, [f64; 3])> =
                stale.drain(..CHUNK.min(stale.len())).collect();
            let ids: Vec<i64> = chunk.iter().map(|(row, _)| row.result).collect();
            let documents = store.result_documents(&ids).await?;
            let defaults = defaults.clone();
            let updated = spawn_blocking_in_span(move || {
                chunk
                    .into_iter()
                    .map(|(mut row, boresight)| {
                        let document = documents.iter().find(|(id, _)| *id == row.result);
                        row.record.dg_forecast_rms_m = document
                            .and_then(|(_, doc)| forecast(row.result, boresight, doc, &defaults));
                        row.record.dg_forecast_boresight_rad = Some(boresight);
                        row
                    })
                    .collect::<Vec<_>>()
            })
            .await
            .map_err(|e| StoreError::Constraint(format!("forecast: {e}")))?;
            store.update_day_records(&updated).await?;
            metrics::counter!("dgcal_forecasts_computed_total").increment(updated.len() as u64);
        }
        let cleared = plan.cleared.len();
        if !plan.cleared.is_empty() {
            let rows: Vec<StoredDayRecord> = plan
                .cleared
                .into_iter()
                .map(|mut row| {
                    row.record.dg_forecast_rms_m = None;
                    row.record.dg_forecast_boresight_rad = None;
                    row
                })
                .collect();
            store.update_day_records(&rows).await?;
        }
        Ok(RefreshOutcome {
            computed,
            cleared,
            recommendation_issued,
        })
    }
}

/// Which cached forecasts must go or be computed again.
#[derive(Debug, Default)]
struct Plan {
    /// Records and the boresight to apply to them.
    stale: Vec<(StoredDayRecord, [f64; 3])>,
    cleared: Vec<StoredDayRecord>,
}

impl Plan {
    fn of(
        rows: Vec<StoredDayRecord>,
        calibration: impl Fn(chrono::NaiveDate) -> Option<[f64; 3]>,
    ) -> Self {
        let mut plan = Self::default();
        for row in rows {
            let current = row.record.dg_forecast_boresight_rad;
            match calibration(row.record.day) {
                None if current.is_some() => plan.cleared.push(row),
                None => {}
                Some(target) => {
                    let moved = current.is_none_or(|c| {
                        c.iter()
                            .zip(&target)
                            .any(|(a, b)| (a - b).abs() > FORECAST_TOLERANCE_RAD)
                    });
                    if moved {
                        plan.stale.push((row, target));
                    }
                }
            }
        }
        plan
    }
}

/// The DG forecast RMS of one stored document (all its ground points); `None` where none could
/// be intersected, or where the document no longer parses (with a warning, so that it is not
/// retried on every refresh: the record keeps the calibration, hence counts as current).
fn forecast(
    result: i64,
    boresight_rad: [f64; 3],
    document: &[u8],
    defaults: &FlightDefaults,
) -> Option<[f64; 3]> {
    match parse_flight(document, defaults) {
        Ok(flight) => {
            let calibration = Calibration {
                boresight_rad,
                position_offset_m: None,
                self_calibration: None,
            };
            direct_georeferencing(&flight, &calibration, PointSelection::AllGroundPoints).rms_m
        }
        Err(e) => {
            tracing::warn!(result, error = %e, "stored flight no longer parses; no DG forecast");
            None
        }
    }
}
