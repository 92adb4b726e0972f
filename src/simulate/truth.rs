//! What the simulator planted: written next to each flight document as `<flight_id>.truth.json`,
//! so that any adjustment of the document can be compared with the values that made it.
//! Angles are in the flight's unit; offsets mean *measured minus true* (conventions.md).

use serde::{Deserialize, Serialize};

use crate::flight::AngleUnit;

/// The true state behind one simulated flight document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Truth {
    pub flight_id: String,
    pub angle_unit: AngleUnit,
    /// Boresight misalignment (Δω, Δφ, Δκ): ΔR_P^B = R(Δω, Δφ, Δκ).
    pub boresight: [f64; 3],
    /// GNSS position offsets (a0, b0, c0) in metres per group (`block` or a strip id).
    pub position_offsets: Vec<GroupValue>,
    /// GNSS position drifts (a1, b1, c1) in m/s per group.
    pub position_drifts: Vec<GroupDrift>,
    /// Strip-dependent attitude offsets (u0ₛ, v0ₛ, w0ₛ), zero-sum over the strips.
    pub attitude_strip_offsets: Vec<GroupValue>,
    /// Attitude drifts (u1, v1, w1) in angle unit per second per group.
    pub attitude_drifts: Vec<GroupDrift>,
    /// Planted additional parameters, with the Ebner grid spacing they refer to.
    pub self_calibration: Vec<SelfCalibrationValue>,
    pub ebner_b_mm: f64,
    /// Largest total image deformation on an 11 × 11 grid over the format, µm.
    pub deformation_max_um: f64,
    pub exposures: Vec<ExposureTruth>,
    /// True coordinates of every object point (control, check and tie).
    pub points: Vec<PointTruth>,
    pub blunders: Vec<Blunder>,
    pub noise: NoiseLevels,
}

/// One group's constant value (an offset).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupValue {
    /// `block` or the strip id.
    pub group: String,
    pub value: [f64; 3],
}

/// One group's linear drift: value(t) = rate · (t − t̄), t̄ the group's mean exposure time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroupDrift {
    pub group: String,
    pub t_mean_s: f64,
    pub rate_per_s: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelfCalibrationValue {
    pub set: String,
    pub name: String,
    pub value: f64,
}

/// True perspective centre and true body attitude (ω_B, φ_B, κ_B) of one exposure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExposureTruth {
    pub id: String,
    pub strip: String,
    pub time_s: f64,
    pub position: [f64; 3],
    pub attitude: [f64; 3],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TruthRole {
    Control,
    Check,
    Tie,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointTruth {
    pub id: String,
    pub role: TruthRole,
    pub xyz: [f64; 3],
}

/// A gross error added to one image observation (mm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Blunder {
    pub exposure: String,
    pub point: String,
    pub dx_mm: f64,
    pub dy_mm: f64,
}

/// The standard deviations of the noise actually drawn (not the documents' a priori values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseLevels {
    pub image_sigma_mm: f64,
    pub gnss_sigma_m: [f64; 3],
    /// INS attitude noise per axis, angle unit.
    pub ins_sigma: [f64; 3],
    /// Ground-point coordinate noise (x, y, z) in metres added to the documents' known coordinates.
    pub ground_sigma_m: [f64; 3],
}

impl Truth {
    /// The strip offset of `strip`, zero where none was planted.
    pub fn attitude_strip_offset(&self, strip: &str) -> [f64; 3] {
        self.attitude_strip_offsets
            .iter()
            .find(|g| g.group == strip)
            .map_or([0.0; 3], |g| g.value)
    }
}
