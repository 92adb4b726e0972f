//! How the stability analysis runs; every default is documented where it is set.

use chrono::NaiveDate;
use serde::{Deserialize, Serialize};

use super::acceptance::AcceptanceThresholds;
use super::units::DisplayUnit;

/// Options of [`super::analyse`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StabilityOptions {
    /// The installation reported; `None`: the first record's. Records of other installations
    /// are ignored.
    pub installation: Option<String>,
    /// Unit of every angle in the report (default gon, the seed paper's).
    pub angle_unit: DisplayUnit,
    /// Length of the trailing calendar window of the rolling statistics (default 30 days).
    pub window_days: u32,
    /// Only days in [from, to] are analysed (events before `from` still set the segments).
    pub from: Option<NaiveDate>,
    pub to: Option<NaiveDate>,
    /// Error probability of each automatic test (default 0.001: on a stable installation the
    /// outlier and χ² tests together raise about 1.5 false flags a year of daily flights).
    pub alpha: f64,
    /// Fewest days for the robust (median/MAD) tests; below, those tests are not run (default 5).
    pub min_days_robust: usize,
    /// A day's EO STD must reach at least this multiple of the median day's to be flagged, however
    /// tight the other days are (default 2: the seed paper's "large STD values > 0.01 gon" against
    /// its 0.005 gon a priori precision).
    pub eo_ratio_min: f64,
    /// A priori GNSS/INS precision for the χ² test of the EO STDs, where a record gives none
    /// (default none: the test runs only where both a priori and degrees of freedom are known).
    pub apriori_eo_position_m: Option<[f64; 3]>,
    pub apriori_eo_attitude_rad: Option<[f64; 3]>,
    /// |ρ| above which two parameters are not resolvable on a day (default 0.9).
    pub correlation_limit: f64,
    /// Fewest accepted earlier days of the segment before the change tests run (default 5).
    pub change_min_days: usize,
    /// CUSUM reference value k and decision interval h in units of the robust day-to-day scatter
    /// (defaults 0.5 and 7; Siegmund's approximation gives a two-sided in-control run length of
    /// about 3500 days per angle, and a step of 1σ / 1.5σ / 2σ detected after about 14 / 8 / 5
    /// days; h = 5, the textbook value, would raise a false alarm every ~160 days on three angles).
    pub cusum_k: f64,
    pub cusum_h: f64,
    /// Also recommend the mean vertical offset c0 of the accepted days (default false).
    pub recommend_vertical_offset: bool,
    /// The installation's acceptance thresholds (default: σ0 ≤ 2, nothing else checked).
    pub acceptance: AcceptanceThresholds,
}

impl Default for StabilityOptions {
    fn default() -> Self {
        Self {
            installation: None,
            angle_unit: DisplayUnit::Gon,
            window_days: 30,
            from: None,
            to: None,
            alpha: 0.001,
            min_days_robust: 5,
            eo_ratio_min: 2.0,
            apriori_eo_position_m: None,
            apriori_eo_attitude_rad: None,
            correlation_limit: 0.9,
            change_min_days: 5,
            cusum_k: 0.5,
            cusum_h: 7.0,
            recommend_vertical_offset: false,
            acceptance: AcceptanceThresholds::default(),
        }
    }
}
