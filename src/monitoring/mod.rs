//! Long-term monitoring of an installation (issue 4) between the store and the HTTP edge: its
//! days read from the store ([`load`]), analysed by [`crate::stability`], and the DG forecasts
//! and issued recommendations kept current in the background ([`ForecastRefresher`]).
//!
//! Reads never write and never parse a flight document: a report is one query for the days
//! (each result's [`DayRecord`] with its cached forecast, migration 0003), one for the imports,
//! two small ones for reviews and events, and one [`analyse`]. The expensive part of table 5 — intersecting every
//! day's ground points with the long-term calibration — runs after each write instead.
//!
//! [`DayRecord`]: crate::stability::DayRecord

pub mod alerts;
mod cache;
mod dispatch;
mod forecast;

use chrono::NaiveDate;

pub use cache::{ReportCache, ReportQuery};
pub use dispatch::{AlertDispatcher, DELIVERY_HEADER, EVENT_HEADER, SIGNATURE_HEADER, signature};
pub use forecast::{ChangeGuard, FORECAST_TOLERANCE_RAD, ForecastRefresher, RefreshOutcome};

use crate::flight::FlightDefaults;
use crate::stability::{
    AcceptanceThresholds, DayRecord, DisplayUnit, Event, Review, RowRange, SeriesParameter,
    SeriesRow, StabilityOptions, StabilityReport, analyse, series_of,
};
use crate::store::{Store, StoreError};

/// Everything the analysis of one installation needs, read from the store.
#[derive(Debug, Clone)]
pub struct Inputs {
    pub installation: String,
    /// The installation's dgcal results (latest per flight, ingestion order), then its imports.
    pub records: Vec<DayRecord>,
    pub reviews: Vec<Review>,
    pub events: Vec<Event>,
    /// The installation's `display_angle_unit` (default gon): never the unit of a flight.
    pub unit: DisplayUnit,
    /// Its acceptance thresholds.
    pub acceptance: AcceptanceThresholds,
    /// The sigmas and options its documents are parsed with.
    pub defaults: FlightDefaults,
    /// The installation asks for the mean vertical offset in the recommendation.
    pub recommend_vertical_offset: bool,
}

/// Reads an installation's inputs; `None` where it does not exist.
pub async fn load(
    store: &Store,
    installation: &str,
    service_defaults: &FlightDefaults,
) -> Result<Option<Inputs>, StoreError> {
    // Five independent reads, issued together: each is a round trip to a pool connection, and
    // one after the other they cost as much as the day records themselves.
    let (stored, mut records, imports, reviews, events) = tokio::try_join!(
        store.get_installation(installation),
        store.day_records(installation),
        store.calibration_imports(installation),
        store.reviews(installation),
        store.events(installation),
    )?;
    let Some(stored) = stored else {
        return Ok(None);
    };
    records.extend(imports);
    Ok(Some(Inputs {
        installation: installation.to_string(),
        records,
        reviews,
        events: events.into_iter().map(|e| e.event).collect(),
        unit: stored.settings.display_unit(),
        acceptance: stored.settings.acceptance_thresholds(),
        defaults: stored.settings.flight_defaults(service_defaults),
        recommend_vertical_offset: stored.settings.recommend_vertical_offset,
    }))
}

impl Inputs {
    /// The analysis options for a query: the installation's unit, the caller's range and window.
    pub fn options(
        &self,
        from: Option<NaiveDate>,
        to: Option<NaiveDate>,
        window_days: Option<u32>,
    ) -> StabilityOptions {
        let mut options = StabilityOptions {
            installation: Some(self.installation.clone()),
            angle_unit: self.unit,
            from,
            to,
            recommend_vertical_offset: self.recommend_vertical_offset,
            acceptance: self.acceptance.clone(),
            ..Default::default()
        };
        if let Some(w) = window_days {
            options.window_days = w;
        }
        options
    }

    /// The report with `options`, the cached forecasts as they stand.
    pub fn report(&self, options: &StabilityOptions) -> StabilityReport {
        analyse(&self.records, &self.reviews, &self.events, options)
    }

    /// One series with `options` (see [`series_of`]), without building the report.
    pub fn series(
        &self,
        options: &StabilityOptions,
        parameter: SeriesParameter,
        rows: RowRange,
    ) -> Vec<SeriesRow> {
        series_of(
            &self.records,
            &self.reviews,
            &self.events,
            options,
            parameter,
            rows,
        )
    }
}

#[cfg(test)]
mod tests;
