//! An installation's acceptance thresholds: limits the person responsible for the camera sets
//! (in any angle unit), checked on every day beside the statistical tests. A day beyond one is
//! flagged `acceptance_threshold` naming the threshold and the excess, and excluded unless a
//! reviewer accepts it.
//!
//! The boresight tolerance is checked in time order (`change.rs`) against the same reference as
//! the χ² test: the mean of the segment's accepted earlier days, once there are
//! `change_min_days` of them. The others need no reference and are checked here.

use serde::{Deserialize, Serialize};

use super::combine::CombinedDay;
use super::explanation::Explanation;
use super::flags::{ANGLES, Flag, FlagKind, fmt_angle};
use super::units::DisplayUnit;

/// σ0 above which a day counts as grossly failing where the installation sets no limit: the a
/// priori sigmas are then off by more than a factor of two, beyond what day-to-day GNSS/INS
/// quality explains (the production days ran at σ0 1.1–1.6).
pub const DEFAULT_SIGMA0_MAX: f64 = 2.0;

/// Acceptance thresholds in the analysis' units (radians, metres); `None` means unchecked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AcceptanceThresholds {
    /// Largest |Δω|, |Δφ|, |Δκ| of a day from the segment's accepted calibration (rad).
    pub boresight_rad: [Option<f64>; 3],
    /// Largest σ0 (default [`DEFAULT_SIGMA0_MAX`]).
    pub sigma0_max: Option<f64>,
    /// Largest STD of the GNSS/INS minus control-only positions X, Y, Z (m).
    pub eo_std_position_m: [Option<f64>; 3],
    /// Largest STD of the GNSS/INS minus control-only attitudes ω, φ, κ (rad).
    pub eo_std_attitude_rad: [Option<f64>; 3],
    /// Largest check-point RMS X, Y, Z of the DG forecast (table 5), m.
    pub dg_forecast_rms_m: [Option<f64>; 3],
}

impl Default for AcceptanceThresholds {
    fn default() -> Self {
        Self {
            boresight_rad: [None; 3],
            sigma0_max: Some(DEFAULT_SIGMA0_MAX),
            eo_std_position_m: [None; 3],
            eo_std_attitude_rad: [None; 3],
            dg_forecast_rms_m: [None; 3],
        }
    }
}

const AXES: [&str; 3] = ["x", "y", "z"];

/// The flag of a value beyond its threshold, both already in `unit` (None: a pure number).
pub(crate) fn threshold_flag(
    parameter: String,
    what: &str,
    value: f64,
    limit: f64,
    unit: Option<&'static str>,
) -> Flag {
    let show = move |v: f64| match unit {
        Some(u) => format!("{} {u}", tidy_number(v)),
        None => tidy_number(v),
    };
    let what = what.to_string();
    let message = Explanation::new(move |f| {
        write!(
            f,
            "{what} is {}, beyond the installation's acceptance threshold {} by {}.",
            show(value),
            show(limit),
            show(value - limit)
        )
    });
    let mut flag = Flag::new(
        FlagKind::AcceptanceThreshold,
        parameter,
        value,
        limit,
        message,
    );
    flag.excess = Some(value - limit);
    flag.unit = unit;
    flag
}

fn tidy_number(v: f64) -> String {
    if v != 0.0 && v.abs() < 1e-3 {
        format!("{v:.3e}")
    } else {
        format!("{v:.4}")
    }
}

/// The boresight tolerance of one angle: `deviation` (rad) from the reference of `n` days.
pub(crate) fn boresight_flag(
    axis: usize,
    deviation: f64,
    n: usize,
    thresholds: &AcceptanceThresholds,
    unit: DisplayUnit,
) -> Option<Flag> {
    let limit = thresholds.boresight_rad[axis]?;
    if deviation.abs() <= limit {
        return None;
    }
    let mut flag = threshold_flag(
        format!("boresight.{}", ANGLES[axis]),
        &format!(
            "The boresight {}'s deviation from the calibration of the {n} accepted earlier days",
            ANGLES[axis]
        ),
        unit.from_rad(deviation.abs()),
        unit.from_rad(limit),
        Some(unit.name()),
    );
    flag.message = flag
        .message
        .then(move |f| write!(f, " (Δ = {}.)", fmt_angle(deviation, unit).trim_end()));
    Some(flag)
}

/// The thresholds that need no reference: σ0, GNSS/INS quality, DG forecast.
pub(crate) fn static_flags(
    day: &CombinedDay,
    thresholds: &AcceptanceThresholds,
    unit: DisplayUnit,
    out: &mut Vec<Flag>,
) {
    if let (Some(limit), Some(check)) = (thresholds.sigma0_max, day.sigma0)
        && check.sigma0 > limit
    {
        out.push(threshold_flag(
            "sigma0".into(),
            "σ0",
            check.sigma0,
            limit,
            None,
        ));
    }
    for axis in 0..3 {
        if let (Some(limit), Some(v)) = (
            thresholds.eo_std_position_m[axis],
            day.eo_std_position_m.map(|v| v[axis]),
        ) && v > limit
        {
            out.push(threshold_flag(
                format!("eo_std_position.{}", AXES[axis]),
                &format!(
                    "The STD of the GNSS/INS position {} (EO differences)",
                    AXES[axis].to_uppercase()
                ),
                v,
                limit,
                Some("m"),
            ));
        }
        if let (Some(limit), Some(v)) = (
            thresholds.eo_std_attitude_rad[axis],
            day.eo_std_attitude.map(|v| v[axis]),
        ) && v > limit
        {
            out.push(threshold_flag(
                format!("eo_std_attitude.{}", ANGLES[axis]),
                &format!(
                    "The STD of the GNSS/INS attitude {} (EO differences)",
                    ANGLES[axis]
                ),
                unit.from_rad(v),
                unit.from_rad(limit),
                Some(unit.name()),
            ));
        }
        if let (Some(limit), Some(v)) = (
            thresholds.dg_forecast_rms_m[axis],
            day.dg_forecast_rms_m.map(|v| v[axis]),
        ) && v > limit
        {
            out.push(threshold_flag(
                format!("dg_forecast.{}", AXES[axis]),
                &format!(
                    "The check-point RMS {} of direct georeferencing with the long-term calibration",
                    AXES[axis].to_uppercase()
                ),
                v,
                limit,
                Some("m"),
            ));
        }
    }
}

/// Tolerances on three angles in a unit of the user's choice; `null` leaves an angle unchecked.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AngleTolerances {
    /// ω, φ, κ.
    #[schema(value_type = Vec<Option<f64>>)]
    pub tolerance: [Option<f64>; 3],
    pub unit: DisplayUnit,
}

/// The `acceptance` block of an installation's settings (`PUT /v1/installations/{name}`), as
/// the user writes it: every threshold optional, angles in any [`DisplayUnit`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AcceptanceSettings {
    /// Largest deviation of a day's boresight from the segment's accepted calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boresight: Option<AngleTolerances>,
    /// Largest σ0; default [`DEFAULT_SIGMA0_MAX`], `null` turns the check off.
    #[serde(default = "default_sigma0_max")]
    pub sigma0_max: Option<f64>,
    /// Largest STD of the GNSS/INS minus control-only positions X, Y, Z (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Vec<Option<f64>>>)]
    pub eo_std_position_m: Option<[Option<f64>; 3]>,
    /// Largest STD of the GNSS/INS minus control-only attitudes ω, φ, κ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eo_std_attitude: Option<AngleTolerances>,
    /// Largest check-point RMS X, Y, Z of the DG forecast with the long-term calibration (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Vec<Option<f64>>>)]
    pub dg_forecast_rms_m: Option<[Option<f64>; 3]>,
}

fn default_sigma0_max() -> Option<f64> {
    Some(DEFAULT_SIGMA0_MAX)
}

impl Default for AcceptanceSettings {
    fn default() -> Self {
        Self {
            boresight: None,
            sigma0_max: default_sigma0_max(),
            eo_std_position_m: None,
            eo_std_attitude: None,
            dg_forecast_rms_m: None,
        }
    }
}

/// A refused threshold: the JSON pointer (below `acceptance`) and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{pointer}: {message}")]
pub struct AcceptanceError {
    pub pointer: String,
    pub message: &'static str,
}

impl AcceptanceSettings {
    /// Every threshold must be a finite number > 0 (σ0's also > 1: below, every day that fits
    /// its a priori sigmas would be refused).
    pub fn validate(&self) -> Result<(), AcceptanceError> {
        let positive = |v: &Option<f64>| v.is_none_or(|x| x.is_finite() && x > 0.0);
        let triple = |values: Option<&[Option<f64>; 3]>, pointer: &str| {
            values
                .and_then(|v| v.iter().position(|x| !positive(x)))
                .map_or(Ok(()), |i| {
                    Err(AcceptanceError {
                        pointer: format!("{pointer}/{i}"),
                        message: "a threshold must be a finite number > 0 (or null: unchecked)",
                    })
                })
        };
        triple(
            self.boresight.as_ref().map(|t| &t.tolerance),
            "/boresight/tolerance",
        )?;
        triple(
            self.eo_std_attitude.as_ref().map(|t| &t.tolerance),
            "/eo_std_attitude/tolerance",
        )?;
        triple(self.eo_std_position_m.as_ref(), "/eo_std_position_m")?;
        triple(self.dg_forecast_rms_m.as_ref(), "/dg_forecast_rms_m")?;
        if let Some(s) = self.sigma0_max
            && !(s.is_finite() && s > 1.0)
        {
            return Err(AcceptanceError {
                pointer: "/sigma0_max".into(),
                message: "σ0's threshold must be a finite number > 1 (or null: unchecked)",
            });
        }
        Ok(())
    }

    /// In the analysis' units.
    pub fn thresholds(&self) -> AcceptanceThresholds {
        let angles = |t: &Option<AngleTolerances>| {
            t.as_ref().map_or([None; 3], |t| {
                t.tolerance.map(|v| v.map(|x| x * t.unit.to_rad()))
            })
        };
        AcceptanceThresholds {
            boresight_rad: angles(&self.boresight),
            sigma0_max: self.sigma0_max,
            eo_std_position_m: self.eo_std_position_m.unwrap_or([None; 3]),
            eo_std_attitude_rad: angles(&self.eo_std_attitude),
            dg_forecast_rms_m: self.dg_forecast_rms_m.unwrap_or([None; 3]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_convert_to_radians_and_refuse_nonsense_with_a_pointer() {
        let s: AcceptanceSettings = serde_json::from_value(serde_json::json!({
            "boresight": {"tolerance": [20, null, 40], "unit": "arcsec"},
            "eo_std_attitude": {"tolerance": [null, null, 8], "unit": "mgon"},
            "dg_forecast_rms_m": [0.3, 0.3, 0.5]
        }))
        .unwrap();
        s.validate().unwrap();
        let t = s.thresholds();
        let arcsec = std::f64::consts::PI / 648_000.0;
        assert!((t.boresight_rad[0].unwrap() - 20.0 * arcsec).abs() < 1e-15);
        assert_eq!(t.boresight_rad[1], None);
        assert!(
            (t.eo_std_attitude_rad[2].unwrap() - 0.008 * std::f64::consts::PI / 200.0).abs()
                < 1e-15
        );
        assert_eq!(
            t.sigma0_max,
            Some(DEFAULT_SIGMA0_MAX),
            "absent: the default"
        );
        assert_eq!(t.dg_forecast_rms_m, [Some(0.3), Some(0.3), Some(0.5)]);

        let off: AcceptanceSettings =
            serde_json::from_value(serde_json::json!({"sigma0_max": null})).unwrap();
        assert_eq!(off.thresholds().sigma0_max, None, "null turns it off");

        for (body, pointer) in [
            (
                serde_json::json!({"boresight": {"tolerance": [1, -1, 1], "unit": "mgon"}}),
                "/boresight/tolerance/1",
            ),
            (serde_json::json!({"sigma0_max": 0.9}), "/sigma0_max"),
            (
                serde_json::json!({"dg_forecast_rms_m": [0, 1, 1]}),
                "/dg_forecast_rms_m/0",
            ),
        ] {
            let s: AcceptanceSettings = serde_json::from_value(body).unwrap();
            assert_eq!(s.validate().unwrap_err().pointer, pointer);
        }
        assert!(
            serde_json::from_value::<AcceptanceSettings>(
                serde_json::json!({"boresight": {"tolerance": [1, 1, 1], "unit": "furlong"}})
            )
            .is_err()
        );
    }
}
