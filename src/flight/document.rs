//! Serde types of the wire format, field for field as `flight-v1.md` lists them.
//! Unknown fields are rejected everywhere: a misspelt option must not be silently ignored.

use compact_str::CompactString;
use serde::{Deserialize, Serialize};

pub use crate::geodesy::{AttitudeConvention, HeightKind};

use super::model::AngleUnit;
use super::options::{AttitudeOffsetMode, BoresightMode, GroupMode, LeverArmMode};

/// One calibration flight as posted by the pipeline.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FlightDocument {
    pub format: String,
    pub installation: String,
    pub flight_id: String,
    pub day: String,
    pub angle_unit: AngleUnit,
    pub camera: CameraDocument,
    pub exposures: Vec<ExposureDocument>,
    #[serde(default)]
    pub ground_points: Vec<GroundPointDocument>,
    pub observations: Vec<ObservationDocument>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_image_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adjustment: Option<AdjustmentDocument>,
    /// The geodetic frame of every coordinate and attitude (conventions.md, "Geodetic
    /// frames"); absent: one local Cartesian frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<FrameDocument>,
    /// The flight_id of an earlier flight of this installation that this document corrects
    /// (issue 12, "Correcting mistakes"): storing this flight withdraws that one in the same
    /// transaction, `superseded_by` this flight, kept for audit and reversible.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supersedes: Option<String>,
}

/// `frame` as the document states it (flight-v1.md, conventions.md "Geodetic frames").
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FrameDocument {
    /// `EPSG:n` or a PROJ string; coordinates are [E, N, h], [lon°, lat°, h] or [X, Y, Z].
    pub crs: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heights: Option<HeightKind>,
    /// N in h = H + N, required with `orthometric` heights.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geoid_undulation_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attitude: Option<AttitudeConvention>,
    /// M: maps camera-nominal body vectors B into the IMU body frame b (`rph` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imu_to_camera: Option<[[f64; 3]; 3]>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraDocument {
    pub id: String,
    pub focal_length_mm: f64,
    pub principal_point_mm: [f64; 2],
    pub format_mm: [f64; 2],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ebner_b_mm: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ExposureDocument {
    pub id: String,
    pub strip: String,
    pub time_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attitude: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_position_m: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_attitude: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GroundPointDocument {
    pub id: String,
    pub xyz: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_m: Option<[f64; 3]>,
    pub role: super::model::PointRole,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ObservationDocument {
    /// Ids inline up to 24 bytes: a mission block's hundreds of thousands of rows parse
    /// without an allocation each.
    #[schema(value_type = String)]
    pub exposure: CompactString,
    #[schema(value_type = String)]
    pub point: CompactString,
    pub xy_mm: [f64; 2],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_mm: Option<f64>,
}

/// A self-calibration request: a set name, or a set restricted to some of its parameters.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, utoipa::ToSchema)]
#[serde(untagged)]
pub enum SelfCalibrationSpec {
    Set(String),
    Subset {
        set: String,
        parameters: Vec<String>,
    },
}

/// `adjustment` as the document states it; every field optional, filled from the
/// installation's settings and then the service's configuration.
///
/// Fields past `boresight_value` are dgcal extensions of `flight-v1.md` (docs/flight-v1.md).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AdjustmentDocument {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub self_calibration: Option<Vec<SelfCalibrationSpec>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_offsets: Option<GroupMode>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_drift: Option<GroupMode>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attitude_drift: Option<GroupMode>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attitude_offsets: Option<AttitudeOffsetMode>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boresight: Option<BoresightMode>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boresight_value: Option<[f64; 3]>,
    /// Body-fixed lever-arm refinement (metres, body frame).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lever_arm: Option<LeverArmMode>,
    /// Baarda data snooping with iterative removal.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub snooping: Option<bool>,
    /// Robust re-weighting of the image observations: `none` or `huber`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robust: Option<super::options::RobustMethod>,
    /// Two-sided significance level of the parameter t-tests (default 0.05).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub significance_level: Option<f64>,
    /// Eliminate insignificant offsets, drifts and self-calibration parameters and re-adjust.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eliminate_insignificant: Option<bool>,
    /// Estimate variance components per observation group.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variance_components: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<u32>,
}
