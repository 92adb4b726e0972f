//! The inputs of the stability analysis: one [`DayRecord`] per flight (or per imported
//! calibration), reviewers' decisions and maintenance events. Angles are radians throughout;
//! the report converts them to the output unit at the very end.

use chrono::{DateTime, NaiveDate, Utc};
use compact_str::CompactString;
use serde::{Deserialize, Serialize};

use crate::adjust::result::AdjustmentResult;
use crate::flight::AngleUnit;

/// A value with its standard deviation and the adjustment's significance decision.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TestedValue {
    pub value: f64,
    pub sigma: f64,
    pub significant: bool,
}

/// The strip-dependent heading offset w0ₛ of one strip (radians), zero-sum over the strips of
/// its flight (`conventions.md`, "Strip-dependent attitude offsets").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StripOffset {
    pub strip: CompactString,
    pub w0_rad: f64,
    pub sigma_rad: f64,
}

/// Mean and STD of one strip's GNSS/INS minus control-only attitude differences (the seed
/// paper's table 3 per strip), radians. Strip-dependent means reveal an attitude jump between
/// strips even where the adjustment estimated no strip offsets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StripAttitudeDifference {
    pub strip: CompactString,
    /// Exposures with an attitude difference.
    pub n: u32,
    /// Mean [ω, φ, κ] over the strip's exposures.
    pub mean_rad: [f64; 3],
    /// Population STD (divide by n), as the adjustment reports it.
    pub std_rad: [f64; 3],
}

/// The global test of the a posteriori variance factor, r·σ0² ~ χ²(r), as the adjustment ran it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sigma0Check {
    pub sigma0: f64,
    pub passed: bool,
    /// r·σ0².
    pub statistic: f64,
    /// The upper χ² bound the statistic was held against.
    pub threshold: f64,
}

/// A pair of calibration parameters whose correlation on this day exceeds the caller's limit,
/// e.g. (`"brown.dc"`, `"c0"`, 0.97). Names are canonicalised by [`canonical_parameter`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Correlation {
    pub a: CompactString,
    pub b: CompactString,
    pub rho: f64,
}

/// One flight's (or one imported day's) calibration figures.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DayRecord {
    pub installation: CompactString,
    /// Stored as a day number in the binary record (see [`calendar_day`]).
    #[serde(with = "calendar_day")]
    pub day: NaiveDate,
    /// `None` for imports that name no flight.
    pub flight_id: Option<CompactString>,
    /// `"dgcal"` for the service's own adjustments, else the import's `source`.
    pub source: CompactString,
    /// The unit the figures arrived in (information only; values here are radians).
    pub angle_unit: AngleUnit,
    /// Boresight misalignment [Δω, Δφ, Δκ] (rad).
    pub boresight_rad: [f64; 3],
    pub boresight_sigma_rad: Option<[f64; 3]>,
    /// Full 3×3 covariance of the boresight (rad²), where the adjustment gives it. Boxed,
    /// like the a priori precisions: only imports carry them, and ten years of records are
    /// moved about by value.
    pub boresight_covariance_rad2: Option<Box<[[f64; 3]; 3]>>,
    /// STD of GNSS/INS minus control-only positions (table 2), m.
    pub eo_std_position_m: Option<[f64; 3]>,
    /// STD of GNSS/INS minus control-only attitudes (table 3), rad.
    pub eo_std_attitude_rad: Option<[f64; 3]>,
    /// Degrees of freedom of those STDs (exposures − 1); enables the a priori χ² test.
    pub eo_dof: Option<u32>,
    /// The a priori GNSS/INS precision the flight assumed (else the options' value).
    pub eo_apriori_position_m: Option<Box<[f64; 3]>>,
    pub eo_apriori_attitude_rad: Option<Box<[f64; 3]>>,
    /// Per-strip heading offsets w0ₛ where the adjustment estimated them.
    pub strip_heading_offsets: Vec<StripOffset>,
    pub sigma0: Option<Sigma0Check>,
    /// Block position offsets [a0, b0, c0] (m), each where estimated.
    pub position_offset: [Option<TestedValue>; 3],
    /// Parameter pairs with |ρ| above the caller's limit; the analysis applies its own limit too.
    pub high_correlations: Vec<Correlation>,
    /// Check-point RMS [X, Y, Z] (m) of direct georeferencing with this day's own calibration.
    pub check_rms_dg_m: Option<[f64; 3]>,
    /// Check-point RMS of the integrated (GNSS/INS-AT) solution.
    pub check_rms_integrated_m: Option<[f64; 3]>,
    /// Check-point RMS of direct georeferencing with the long-term calibration (table 5),
    /// computed elsewhere and passed in.
    pub dg_forecast_rms_m: Option<[f64; 3]>,
    /// The boresight [Δω, Δφ, Δκ] (rad) that forecast applied, where known.
    #[serde(default)]
    pub dg_forecast_boresight_rad: Option<[f64; 3]>,
    /// Per-strip attitude EO differences of a dgcal adjustment, in strip order (empty for
    /// imports and for records stored before they were kept).
    #[serde(default)]
    pub strip_attitude_differences: Vec<StripAttitudeDifference>,
    /// The reference adjustment the EO differences were taken against
    /// (`control_only_self_calibration`, or `control_only` where the control alone could not
    /// determine the self-calibration): STDs of different references are not compared.
    /// `None` for imports.
    #[serde(default, deserialize_with = "reference_name")]
    pub eo_reference: Option<CompactString>,
}

/// A day as its calendar date (`2001-02-18`) in JSON and as the day number from 0001-01-01
/// (a varint of three bytes) in the binary day record: parsing ten years of dates as text
/// was a fifth of the records' decoding.
mod calendar_day {
    use chrono::{Datelike, NaiveDate};
    use serde::{Deserialize, Deserializer, Serialize, Serializer, de::Error};

    pub fn serialize<S: Serializer>(day: &NaiveDate, s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() {
            day.serialize(s)
        } else {
            day.num_days_from_ce().serialize(s)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<NaiveDate, D::Error> {
        if d.is_human_readable() {
            NaiveDate::deserialize(d)
        } else {
            let n = i32::deserialize(d)?;
            NaiveDate::from_num_days_from_ce_opt(n)
                .ok_or_else(|| D::Error::custom(format!("day number {n} out of range")))
        }
    }
}

/// The EO reference names the adjustment writes, kept as static strings (no allocation per
/// record: `control_only_self_calibration` is too long to be stored inline).
fn reference_name<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<CompactString>, D::Error> {
    const KNOWN: [&str; 2] = ["control_only_self_calibration", "control_only"];
    let name = Option::<CompactString>::deserialize(d)?;
    Ok(name.map(|n| {
        KNOWN
            .iter()
            .find(|k| **k == n)
            .map_or(n, |k| CompactString::const_new(k))
    }))
}

/// A reviewer's decision on a day. Reviews are a history: all are kept, the latest (by `at`,
/// then by input order) decides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Review {
    pub day: NaiveDate,
    pub excluded: bool,
    pub reason: String,
    pub reviewer: String,
    pub at: DateTime<Utc>,
}

/// What happened to the installation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    Remount,
    LensExchange,
    HardLanding,
    Firmware,
    ProcessingChange,
    Other,
}

/// A maintenance event. Where `segments` is true the calibration changed on `day`: that day and
/// all later ones form a new segment with statistics of their own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    pub day: NaiveDate,
    pub kind: EventKind,
    pub note: String,
    pub segments: bool,
}

/// The canonical report name of a calibration parameter: bare boresight angles and offsets get
/// their group prefix (`kappa` → `boresight.kappa`, `c0` → `offset.c0`); other names are kept.
pub fn canonical_parameter(name: &str) -> String {
    let bare = name.rsplit('.').next().unwrap_or(name);
    match bare {
        "omega" | "phi" | "kappa" if !name.starts_with("eo_") => format!("boresight.{bare}"),
        "a0" | "b0" | "c0" if name == bare || name.starts_with("block.") => {
            format!("offset.{bare}")
        }
        _ => name.to_string(),
    }
}

impl DayRecord {
    /// The record of one dgcal adjustment. `correlation_limit` picks the pairs of
    /// `calibration_correlation` worth keeping (the analysis applies its own limit again).
    /// Returns `None` where the boresight was held (`boresight: none`): nothing to monitor.
    pub fn from_adjustment(result: &AdjustmentResult, correlation_limit: f64) -> Option<Self> {
        // A held boresight (`boresight: none`) or an adjustment that did not converge is not a
        // calibration of the day.
        let boresight = result
            .boresight
            .as_ref()
            .filter(|b| !b.held && result.converged)?;
        let unit = match result.angle_unit.as_str() {
            "deg" => AngleUnit::Deg,
            "rad" => AngleUnit::Rad,
            _ => AngleUnit::Gon,
        };
        let k = unit.to_rad();
        let day = NaiveDate::parse_from_str(&result.day, "%Y-%m-%d").ok()?;
        let block = result.eo_differences.block.as_ref();
        let position_offset = result
            .position_offsets
            .iter()
            .find(|g| g.group == "block")
            .map(|g| {
                [&g.a0, &g.b0, &g.c0].map(|e| {
                    e.as_ref().filter(|e| !e.eliminated).map(|e| TestedValue {
                        value: e.value,
                        sigma: e.sigma,
                        significant: e.significant,
                    })
                })
            })
            .unwrap_or([None; 3]);
        let strip_heading_offsets = result
            .attitude_offsets
            .iter()
            .filter_map(|g| {
                g.w0.as_ref().map(|w| StripOffset {
                    strip: g.group.as_str().into(),
                    w0_rad: w.value * k,
                    sigma_rad: w.sigma * k,
                })
            })
            .collect();
        let strip_attitude_differences = strip_attitude_differences(result, k);
        let cc = &result.calibration_correlation;
        let mut high_correlations = Vec::new();
        for (i, row) in cc.matrix.iter().enumerate() {
            for (j, &rho) in row.iter().enumerate().skip(i + 1) {
                if rho.abs() > correlation_limit && i < cc.names.len() && j < cc.names.len() {
                    high_correlations.push(Correlation {
                        a: cc.names[i].as_str().into(),
                        b: cc.names[j].as_str().into(),
                        rho,
                    });
                }
            }
        }
        Some(Self {
            installation: result.installation.as_str().into(),
            day,
            flight_id: Some(result.flight_id.as_str().into()),
            source: CompactString::const_new("dgcal"),
            angle_unit: unit,
            boresight_rad: [
                boresight.omega.value,
                boresight.phi.value,
                boresight.kappa.value,
            ]
            .map(|v| v * k),
            boresight_sigma_rad: Some(
                [
                    boresight.omega.sigma,
                    boresight.phi.sigma,
                    boresight.kappa.sigma,
                ]
                .map(|s| s * k),
            ),
            boresight_covariance_rad2: None,
            eo_std_position_m: block.and_then(|b| b.position_std_m),
            eo_std_attitude_rad: block.and_then(|b| b.attitude_std).map(|a| a.map(|v| v * k)),
            eo_dof: block.and_then(|b| u32::try_from(b.n.saturating_sub(1)).ok()),
            eo_apriori_position_m: None,
            eo_apriori_attitude_rad: None,
            strip_heading_offsets,
            sigma0: Some(Sigma0Check {
                sigma0: result.sigma0,
                passed: result.sigma0_test.passed,
                statistic: result.sigma0_test.statistic,
                threshold: result.sigma0_test.upper,
            }),
            position_offset,
            high_correlations,
            check_rms_dg_m: result.check_points.direct_georeferencing.rms_m,
            check_rms_integrated_m: result.check_points.integrated.rms_m,
            dg_forecast_rms_m: None,
            dg_forecast_boresight_rad: None,
            strip_attitude_differences,
            eo_reference: block.and(result.eo_differences.reference.as_deref().map(Into::into)),
        })
    }
}

/// The per-strip attitude figures of `result.eo_differences` in radians (`k` converts from the
/// result's unit). The count is that of the exposures with an attitude difference where the
/// result lists them (a strip's `n` counts every exposure, also those without attitude).
fn strip_attitude_differences(result: &AdjustmentResult, k: f64) -> Vec<StripAttitudeDifference> {
    let eo = &result.eo_differences;
    if !eo.available {
        return Vec::new();
    }
    eo.strips
        .iter()
        .filter_map(|(strip, stats)| {
            let mean = stats.attitude_mean?;
            let std = stats.attitude_std?;
            let listed = eo.exposures.iter().filter(|x| &x.strip == strip);
            let n = if eo.exposures.is_empty() {
                stats.n
            } else {
                listed.filter(|x| x.attitude.is_some()).count()
            };
            let finite = mean.iter().chain(&std).all(|v| v.is_finite());
            Some(StripAttitudeDifference {
                strip: strip.as_str().into(),
                n: u32::try_from(n).ok()?,
                mean_rad: mean.map(|v| v * k),
                std_rad: std.map(|v| v * k),
            })
            .filter(|_| finite && n > 0)
        })
        .collect()
}
