//! Alerts and gauges from the analysed report (issue 12): after every refresh the whole-history
//! report is looked at once; new flagged days and change points become webhook events (each key
//! raised once, in the store's durable outbox), and the Prometheus gauges of the installation
//! are set. Only days within [`ALERT_WINDOW_DAYS`] of the installation's latest day alert, so
//! that importing ten years of history does not page anyone.

use chrono::NaiveDate;

use crate::stability::{FlagKind, ReportDay, StabilityReport};
use crate::store::webhooks::{Alert, AlertKind};
use crate::store::{Store, StoreError};

/// Days older than this (before the installation's latest day) raise no alert.
pub const ALERT_WINDOW_DAYS: u64 = 30;

/// The flags of a day as an alert names them.
fn flag_data(day: &ReportDay, only: impl Fn(FlagKind) -> bool) -> Vec<serde_json::Value> {
    day.flags
        .iter()
        .filter(|f| only(f.kind))
        .map(|f| {
            serde_json::json!({
                "kind": f.kind.as_str(),
                "parameter": f.parameter,
                "statistic": f.statistic,
                "threshold": f.threshold,
                "excess": f.excess,
                "unit": f.unit,
                "message": f.message,
            })
        })
        .collect()
}

/// The alerts the report raises: a day excluded by its flags and not yet reviewed
/// (`day_flagged`, keyed by the day and its excluding flags, so that a new reason alerts
/// again), and each CUSUM or χ² alarm (`change_point`).
pub fn alerts_of(report: &StabilityReport) -> Vec<Alert> {
    let Some(latest) = report.days.last().map(|d| d.day) else {
        return Vec::new();
    };
    let since = latest
        .checked_sub_days(chrono::Days::new(ALERT_WINDOW_DAYS))
        .unwrap_or(NaiveDate::MIN);
    let report_url = format!("/v1/installations/{}/stability", report.installation);
    let mut alerts = Vec::new();
    for day in report.days.iter().filter(|d| d.day >= since) {
        let excluding: Vec<String> = day
            .flags
            .iter()
            .filter(|f| f.excludes)
            .map(|f| format!("{}:{}", f.kind.as_str(), f.parameter))
            .collect();
        if day.excluded && day.review.is_none() && !excluding.is_empty() {
            alerts.push(Alert {
                kind: AlertKind::DayFlagged,
                key: format!("day_flagged/{}/{}", day.day, excluding.join(",")),
                data: serde_json::json!({
                    "day": day.day,
                    "flights": day.flights,
                    "angle_unit": report.angle_unit,
                    "flags": flag_data(day, |_| true),
                    "review_url": format!(
                        "/v1/installations/{}/days/{}/review", report.installation, day.day
                    ),
                    "report_url": report_url,
                }),
            });
        }
        for f in day
            .flags
            .iter()
            .filter(|f| matches!(f.kind, FlagKind::Cusum | FlagKind::ChangeTest))
        {
            alerts.push(Alert {
                kind: AlertKind::ChangePoint,
                key: format!(
                    "change_point/{}/{}:{}",
                    day.day,
                    f.kind.as_str(),
                    f.parameter
                ),
                data: serde_json::json!({
                    "day": day.day,
                    "test": f.kind.as_str(),
                    "parameter": f.parameter,
                    "statistic": f.statistic,
                    "threshold": f.threshold,
                    "message": f.message,
                    "report_url": report_url,
                }),
            });
        }
    }
    alerts
}

/// The per-installation figures Alertmanager rules are written on.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Gauges {
    /// |latest day − recommendation| / sqrt(σ_day² + σ_rec²) per angle.
    pub deviation_sigma: Option<[f64; 3]>,
    /// Days from the last accepted day to `today`.
    pub days_since_accepted: Option<i64>,
    /// Days with a flag in the 30 days up to `today`.
    pub flagged_days_30d: usize,
    /// σ0 of the latest day that has one.
    pub last_sigma0: Option<f64>,
}

pub fn gauges_of(report: &StabilityReport, today: NaiveDate) -> Gauges {
    let deviation_sigma = report
        .days
        .last()
        .zip(report.recommended.boresight)
        .and_then(|(day, rec)| {
            let (x, r) = (day.boresight.as_array(), rec.as_array());
            let mut out = [0.0; 3];
            for i in 0..3 {
                let var = x[i].sigma.unwrap_or(0.0).powi(2) + r[i].sigma.unwrap_or(0.0).powi(2);
                if var <= 0.0 {
                    return None;
                }
                out[i] = (x[i].value - r[i].value).abs() / var.sqrt();
            }
            Some(out)
        });
    let month_ago = today - chrono::Days::new(30);
    Gauges {
        deviation_sigma,
        days_since_accepted: report
            .days
            .iter()
            .rev()
            .find(|d| !d.excluded)
            .map(|d| (today - d.day).num_days()),
        flagged_days_30d: report
            .days
            .iter()
            .filter(|d| d.day > month_ago && d.day <= today && !d.flags.is_empty())
            .count(),
        last_sigma0: report.days.iter().rev().find_map(|d| d.sigma0),
    }
}

/// Sets the installation's gauges (labels: installation, and angle for the deviation: the
/// cardinality is bounded by the installations).
pub fn publish(installation: &str, gauges: &Gauges) {
    let name = installation.to_string();
    for (i, angle) in ["omega", "phi", "kappa"].iter().enumerate() {
        metrics::gauge!("dgcal_stability_boresight_deviation_sigma",
            "installation" => name.clone(), "angle" => *angle)
        .set(gauges.deviation_sigma.map_or(f64::NAN, |d| d[i]));
    }
    metrics::gauge!("dgcal_stability_days_since_accepted", "installation" => name.clone())
        .set(gauges.days_since_accepted.map_or(f64::NAN, |d| d as f64));
    metrics::gauge!("dgcal_stability_flagged_days_30d", "installation" => name.clone())
        .set(gauges.flagged_days_30d as f64);
    metrics::gauge!("dgcal_stability_last_sigma0", "installation" => name)
        .set(gauges.last_sigma0.unwrap_or(f64::NAN));
}

/// Raises the report's new alerts and publishes its gauges; returns the alerts raised.
pub async fn observe(store: &Store, report: &StabilityReport) -> Result<usize, StoreError> {
    publish(
        &report.installation,
        &gauges_of(report, chrono::Utc::now().date_naive()),
    );
    let raised = store
        .raise_alerts(&report.installation, &alerts_of(report))
        .await?;
    if raised > 0 {
        tracing::info!(installation = %report.installation, alerts = raised, "alerts raised");
    }
    Ok(raised)
}
