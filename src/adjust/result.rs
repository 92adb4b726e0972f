//! The adjustment result, key for key as `api-v1.md` ("Adjustment result") fixes it, plus
//! dgcal's additions. Angles are in the flight's `angle_unit`; lengths in m, image in mm/µm.

use serde::{Deserialize, Serialize};

/// A value with its a posteriori standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    pub value: f64,
    pub sigma: f64,
}

/// An offset, drift or self-calibration parameter with its significance test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestedEstimate {
    pub value: f64,
    pub sigma: f64,
    /// |value/σ| exceeds the two-sided t quantile at the requested level.
    pub significant: bool,
    /// The parameter was eliminated as insignificant and held at zero in the final adjustment.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub eliminated: bool,
    /// value / σ.
    pub t: f64,
    /// Not estimated: held at `value` by the model (σ 0), not by a significance test.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub held: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Boresight {
    pub omega: Estimate,
    pub phi: Estimate,
    pub kappa: Estimate,
    /// Not estimated (`boresight: none`): the held value, σ 0.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub held: bool,
}

/// One group's position offsets and drifts; only the estimated keys are present.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct PositionOffsetGroup {
    pub group: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub a0: Option<TestedEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub b0: Option<TestedEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub c0: Option<TestedEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub a1: Option<TestedEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub b1: Option<TestedEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub c1: Option<TestedEstimate>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct AttitudeOffsetGroup {
    pub group: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u0: Option<TestedEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v0: Option<TestedEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub w0: Option<TestedEstimate>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct AttitudeDriftGroup {
    pub group: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub u1: Option<TestedEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub v1: Option<TestedEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub w1: Option<TestedEstimate>,
}

/// The body-fixed lever-arm refinement and its correlation with the object-frame shift.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeverArm {
    /// Body-frame offset (m) x, y, z.
    pub body_m: [TestedEstimate; 3],
    /// Correlation of each lever-arm component with the position offset of the same axis
    /// where offsets are estimated: with several offset groups (strips), the correlation of
    /// largest magnitude over the groups.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub correlation_with_offsets: Option<[f64; 3]>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SelfCalibrationParameter {
    pub set: String,
    pub name: String,
    pub value: f64,
    pub sigma: f64,
    pub significant: bool,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub eliminated: bool,
    pub t: f64,
}

/// Total image deformation (Δx, Δy) on a regular grid over the format (seed paper, figures 1–2).
/// `dx_um[i][j]` is at (`x_mm[j]`, `y_mm[i]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct DeformationGrid {
    pub x_mm: Vec<f64>,
    pub y_mm: Vec<f64>,
    pub dx_um: Vec<Vec<f64>>,
    pub dy_um: Vec<Vec<f64>>,
    pub max_um: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct SelfCalibrationResult {
    pub parameters: Vec<SelfCalibrationParameter>,
    pub deformation_grid: DeformationGrid,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckPointDifference {
    pub id: String,
    /// Estimated minus known (m).
    pub d_m: [f64; 3],
    /// Number of rays the point was intersected from.
    pub rays: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct CheckPointSet {
    /// `null` where the flight has no check points.
    pub rms_m: Option<[f64; 3]>,
    pub points: Vec<CheckPointDifference>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct CheckPoints {
    pub direct_georeferencing: CheckPointSet,
    pub integrated: CheckPointSet,
}

/// Mean and STD (population, divide by n) of GNSS/INS minus control-only EO.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EoDifferenceStats {
    pub n: usize,
    pub position_mean_m: Option<[f64; 3]>,
    pub position_std_m: Option<[f64; 3]>,
    pub attitude_mean: Option<[f64; 3]>,
    pub attitude_std: Option<[f64; 3]>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct EoDifferences {
    /// False where the flight cannot support a control-only adjustment; `reason` says why.
    pub available: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The reference adjustment compared with: `control_only_self_calibration` (the flight's
    /// self-calibration terms estimated again without GNSS/INS) or `control_only` (no
    /// self-calibration: the control alone could not determine it; `reason` says why).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub block: Option<EoDifferenceStats>,
    pub strips: std::collections::BTreeMap<String, EoDifferenceStats>,
    /// Per exposure: id, strip, ΔX0 (m), Δattitude (angle unit); the paper's figures 3–6.
    pub exposures: Vec<EoDifferenceExposure>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EoDifferenceExposure {
    pub id: String,
    pub strip: String,
    pub time_s: f64,
    pub position_m: Option<[f64; 3]>,
    pub attitude: Option<[f64; 3]>,
}

/// An observation whose w-test fails (api-v1.md: `flagged_observations`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlaggedObservation {
    /// `image`, `gnss_position`, `ins_attitude` or `control`.
    #[serde(default = "image_group")]
    pub group: String,
    /// The exposure (image, GNSS and INS observations).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exposure: Option<String>,
    /// The point (image and control observations).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub point: Option<String>,
    /// `x`, `y`, `z` or `omega`, `phi`, `kappa`: the component whose test failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub component: Option<String>,
    pub normalized_residual: f64,
    /// Removed by data snooping (true) or only reported (false).
    pub removed: bool,
}

fn image_group() -> String {
    "image".into()
}

/// Something the adjustment left out or doubts (api-v1.md: `warnings`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Warning {
    /// What happened, one word: `single_ray_point`, `under_observed_exposure`,
    /// `snooping_limit`, `snooping_skipped`, `point_not_determined`, `point_behind_camera`,
    /// `near_singular`, `variance_components`, `eo_differences_model`.
    pub kind: String,
    /// The exposures, points or parameters concerned.
    pub ids: Vec<String>,
    pub message: String,
}

impl Warning {
    pub fn new(kind: &str, ids: Vec<String>, message: impl Into<String>) -> Self {
        Self {
            kind: kind.into(),
            ids,
            message: message.into(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExposureResult {
    pub id: String,
    pub strip: String,
    pub position: [f64; 3],
    /// Camera attitude: the angles of R_P^L.
    pub attitude: [f64; 3],
    pub sigma_position_m: [f64; 3],
    pub sigma_attitude: [f64; 3],
    /// With a geodetic frame: `position` in the document's CRS ([E, N, h], [lon, lat, h] or
    /// [X, Y, Z], heights as the document gives them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_crs: Option<[f64; 3]>,
    /// With a geodetic frame: the camera attitude in the document's attitude convention
    /// (`frame.attitude`; for `rph`, the roll, pitch and heading an IMU aligned with the
    /// camera through M would read).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attitude_frame: Option<[f64; 3]>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectPointResult {
    pub id: String,
    /// `control`, `check` or `tie`.
    pub role: String,
    pub xyz: [f64; 3],
    pub sigma_m: [f64; 3],
    pub rays: usize,
    /// With a geodetic frame: `xyz` in the document's CRS.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub xyz_crs: Option<[f64; 3]>,
}

/// Variance component of one observation group (Förstner): the factor by which its a priori
/// sigmas should be scaled, and the redundancy it rests on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VarianceComponent {
    pub group: String,
    pub n: usize,
    pub redundancy: f64,
    /// sqrt(vᵀPv / r) of the group, against a priori σ0 = 1; `null` where the group's
    /// redundancy is too small to estimate it.
    pub factor: Option<f64>,
    /// With `variance_components`: whether the iterated estimate settled (every group's
    /// σ̂² within 1 % of 1 in the last pass); absent where the weights were not iterated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub converged: Option<bool>,
    /// The a priori sigma times the factor, in the group's unit (`unit`).
    pub sigma_estimated: Option<[f64; 3]>,
    pub unit: String,
}

/// Internal reliability of one observation (Baarda): redundancy number and minimal detectable
/// blunder at α = 0.1 %, β = 80 % (δ0 = 4.13).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReliabilityEntry {
    pub kind: String,
    pub exposure: Option<String>,
    pub point: Option<String>,
    pub redundancy_number: [f64; 3],
    /// In the observation's unit (mm for image, m for GNSS and control, angle unit for INS).
    pub mdb: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Reliability {
    /// Control points sorted by the smallest redundancy number first: what the calibration
    /// hangs on.
    pub control_points: Vec<ReliabilityEntry>,
    pub min_image_redundancy_number: Option<f64>,
    pub max_image_mdb_mm: Option<f64>,
}

/// The correlation matrix of the calibration parameters (boresight, offsets, drifts, lever arm,
/// self-calibration), row-major over `names`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct CalibrationCorrelation {
    pub names: Vec<String>,
    pub matrix: Vec<Vec<f64>>,
}

/// Per-iteration evidence (ceres' Solver::Summary).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    pub iteration: u32,
    /// vᵀPv after the step.
    pub cost: f64,
    pub damping: f64,
    /// The largest update in units of its parameter's σ-scale (sqrt of the normal diagonal).
    pub max_scaled_step: f64,
    pub accepted: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Convergence {
    pub reason: String,
    pub measured: f64,
    pub threshold: f64,
    pub history: Vec<IterationRecord>,
    /// Adjustments run to produce this result (snooping and elimination re-adjust).
    pub adjustments: u32,
}

/// The full product of one flight's adjustment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdjustmentResult {
    pub format: String,
    pub flight_id: String,
    pub installation: String,
    pub day: String,
    pub angle_unit: String,
    pub converged: bool,
    pub iterations: u32,
    pub sigma0: f64,
    pub redundancy: i64,
    pub sigma0_test: Sigma0Test,
    pub observations: ObservationCounts,
    /// The estimated boresight, or with `boresight: none` the held one (σ 0, `held: true`);
    /// `null` only in results stored before held values were reported.
    pub boresight: Option<Boresight>,
    pub position_offsets: Vec<PositionOffsetGroup>,
    pub attitude_offsets: Vec<AttitudeOffsetGroup>,
    pub attitude_drifts: Vec<AttitudeDriftGroup>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lever_arm: Option<LeverArm>,
    pub self_calibration: SelfCalibrationResult,
    pub calibration_correlation: CalibrationCorrelation,
    pub check_points: CheckPoints,
    pub eo_differences: EoDifferences,
    pub flagged_observations: Vec<FlaggedObservation>,
    /// What was left out or is doubtful; empty when there is nothing to say.
    #[serde(default)]
    pub warnings: Vec<Warning>,
    pub variance_components: Vec<VarianceComponent>,
    pub reliability: Reliability,
    pub exposures: Vec<ExposureResult>,
    pub object_points: Vec<ObjectPointResult>,
    /// Where the per-point section was shortened (`summary` or `none`, see
    /// `points_detail.rs`); absent where `object_points` lists every point.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_points_detail: Option<super::points_detail::PointsDetail>,
    /// With `object_points_detail: summary`: the points in brief.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_point_summary: Option<super::points_detail::ObjectPointSummary>,
    pub convergence: Convergence,
    /// The geodetic frame of the document, where it had one: every position and attitude
    /// above is in its adjustment frame L.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<FrameReport>,
    /// The robust re-weighting, where the flight asked for it (`robust`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robust: Option<RobustReport>,
}

/// What Huber re-weighting did (`robust.rs`): every statistic of the result is that of the
/// re-weighted adjustment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustReport {
    /// `huber`.
    pub method: String,
    /// Huber's constant on the standardised residual.
    pub k: f64,
    /// Re-weighted adjustments after the first.
    pub passes: u32,
    pub converged: bool,
    /// Image observations with a weight factor below 1.
    pub downweighted: usize,
    /// Those below half their weight, lowest first.
    pub observations: Vec<RobustObservation>,
}

/// One strongly down-weighted image observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustObservation {
    pub exposure: String,
    pub point: String,
    /// The weight factor wᵢ (its weight is wᵢ/σᵢ²).
    pub weight: f64,
    /// v̄ᵢ = |v|∞/σᵢ at the solution.
    pub standardised_residual: f64,
}

/// The frame a result is in (conventions.md, "Geodetic frames").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameReport {
    /// The document's CRS, as written, and PROJ's name of it.
    pub crs: String,
    pub crs_name: String,
    /// `projected`, `geographic` or `geocentric`.
    pub kind: String,
    /// `ellipsoidal` or `orthometric`.
    pub heights: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub geoid_undulation_m: Option<f64>,
    /// `opk_grid`, `opk_local` or `rph`.
    pub attitude: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub imu_to_camera: Option<[[f64; 3]; 3]>,
    /// L: east-north-up at O on the ellipsoid.
    pub adjustment_frame: String,
    pub origin: FrameOrigin,
}

/// O, the origin of L.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameOrigin {
    pub lon_deg: f64,
    pub lat_deg: f64,
    pub h_m: f64,
    pub ecef_m: [f64; 3],
}

/// Global test of the a posteriori variance factor: r·σ0² ~ χ²(r).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sigma0Test {
    pub statistic: f64,
    pub lower: f64,
    pub upper: f64,
    pub level: f64,
    pub passed: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ObservationCounts {
    pub image_points: usize,
    pub gnss_positions: usize,
    pub ins_attitudes: usize,
    pub control_points: usize,
    pub unknowns: usize,
}
