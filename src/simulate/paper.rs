//! The seed paper's calibration days (Cramer & Stallmann, sections 3 and 4).

use chrono::{Duration, NaiveDate};
use serde::{Deserialize, Serialize};

use super::paper_day::paper_day;
use super::{CameraModel, NoiseScale, SimulatedFlight};
use crate::flight::GroupMode;

/// One row of the paper's tables 2, 3 and 4 (`paper-tables.json`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperDay {
    pub day: &'static str,
    /// Table 2: STD of GNSS minus AT positions (m).
    pub std_pos_m: [f64; 3],
    /// Table 3: STD of INS minus AT attitudes (gon).
    pub std_att_gon: [f64; 3],
    /// Table 4: estimated boresight (gon).
    pub boresight_gon: [f64; 3],
}

const fn row(
    day: &'static str,
    std_pos_m: [f64; 3],
    std_att_gon: [f64; 3],
    boresight_gon: [f64; 3],
) -> PaperDay {
    PaperDay {
        day,
        std_pos_m,
        std_att_gon,
        boresight_gon,
    }
}

/// The eight complete normal-angle calibration days.
pub const PAPER_DAYS: [PaperDay; 8] = [
    row(
        "2001-01-29",
        [0.183, 0.233, 0.148],
        [0.0079, 0.0053, 0.0086],
        [0.4851, 0.0702, -0.1349],
    ),
    row(
        "2001-01-31",
        [0.151, 0.357, 0.077],
        [0.0066, 0.0079, 0.0053],
        [0.4805, 0.0656, -0.1278],
    ),
    row(
        "2001-02-05",
        [0.274, 0.252, 0.103],
        [0.0021, 0.0066, 0.0109],
        [0.4882, 0.0607, -0.1124],
    ),
    row(
        "2001-02-18",
        [0.197, 0.156, 0.118],
        [0.0058, 0.0034, 0.0226],
        [0.4880, 0.0617, -0.1431],
    ),
    row(
        "2001-02-19",
        [0.090, 0.130, 0.050],
        [0.0052, 0.0051, 0.0439],
        [0.4782, 0.0689, -0.1207],
    ),
    row(
        "2001-02-21",
        [0.226, 0.199, 0.135],
        [0.0029, 0.0061, 0.0052],
        [0.4901, 0.0563, -0.1289],
    ),
    row(
        "2001-02-24",
        [0.223, 0.123, 0.184],
        [0.0029, 0.0059, 0.0069],
        [0.4870, 0.0629, -0.1328],
    ),
    row(
        "2001-03-12",
        [0.136, 0.183, 0.122],
        [0.0051, 0.0051, 0.0076],
        [0.4900, 0.0557, -0.1348],
    ),
];

/// Index of 18 February, the day with the strip-dependent κ offset (the paper's figure 6).
pub const KAPPA_JUMP_DAY: usize = 3;
/// Half the κ jump between the strips (gon): with ±0.0209 and 0.0086 gon of noise the day's κ
/// STD is √(0.0209² + 0.0086²) ≈ 0.0226 gon, table 3's value.
pub const KAPPA_JUMP_HALF_GON: f64 = 0.0209;
/// Days beyond the paper's eight draw their boresight around table 4's mean with the STD of the
/// five good days (section 4.2) and reuse the GNSS/INS quality of those days in turn.
pub(super) const GOOD_DAYS: [usize; 5] = [0, 1, 5, 6, 7];
pub(super) const BORESIGHT_MEAN_GON: [f64; 3] = [0.4859, 0.0628, -0.1294];
pub(super) const BORESIGHT_STD_GOOD_GON: [f64; 3] = [0.0035, 0.0055, 0.0029];

/// Direction a strip is flown; the camera's x axis points along it (κ = 0 for east).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StripDirection {
    East,
    West,
    North,
    South,
}

impl StripDirection {
    /// The nominal heading κ (radians, counter-clockwise from east).
    pub fn kappa_rad(self) -> f64 {
        use std::f64::consts::{FRAC_PI_2, PI};
        match self {
            Self::East => 0.0,
            Self::North => FRAC_PI_2,
            Self::West => PI,
            Self::South => -FRAC_PI_2,
        }
    }
}

/// Where the GNSS/INS noise sigmas come from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GnssInsNoise {
    /// Tables 2 and 3 per day; documents state the paper's assumed 0.1 m / 0.005 gon.
    PaperPerDay,
    /// The same sigmas every day, stated as the documents' a priori values too (σ0 ≈ 1).
    Fixed {
        position_m: [f64; 3],
        attitude_gon: [f64; 3],
    },
}

/// The paper's configuration by default; every field may be changed to plan other flights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperOptions {
    pub installation: String,
    pub camera: CameraModel,
    /// Image scale number: 5500 for 1:5500 (flying height = scale · c).
    pub image_scale: f64,
    pub strips: Vec<StripDirection>,
    pub images_per_strip: usize,
    pub forward_overlap: f64,
    /// Time between the starts of consecutive strips (s); the paper flew morning and evening.
    pub strip_interval_s: f64,
    /// Tie observations per image, within each strip (the paper's strips share only GCPs).
    pub tie_points_per_image: usize,
    /// How many of the GCPs get role `check`.
    pub check_points: usize,
    pub image_sigma_mm: f64,
    pub ground_sigma_m: [f64; 3],
    pub gnss_ins_noise: GnssInsNoise,
    pub noise_scale: NoiseScale,
    /// Plant the paper's GNSS offsets: c0 in 12–40 cm, 10–20 cm horizontally on half the days.
    pub position_offsets: bool,
    pub drift_group: GroupMode,
    pub position_drift_m_per_s: [f64; 3],
    pub attitude_drift_gon_per_s: [f64; 3],
    /// Plant the 18 February strip-dependent κ offsets.
    pub kappa_jump: bool,
    /// Largest film deformation (µm) of the planted Ebner parameters; 0 for none.
    pub deformation_um: f64,
    pub blunders: usize,
    pub blunder_um: f64,
}

impl Default for PaperOptions {
    fn default() -> Self {
        Self {
            installation: "hansa-rmk-top30-aerocontrol".into(),
            camera: CameraModel::RmkTop30,
            image_scale: 5500.0,
            strips: vec![StripDirection::East, StripDirection::West],
            images_per_strip: 7,
            forward_overlap: 0.6,
            strip_interval_s: 5.0 * 3600.0,
            tie_points_per_image: 0,
            check_points: 0,
            image_sigma_mm: 0.005,
            ground_sigma_m: [0.01, 0.01, 0.02],
            gnss_ins_noise: GnssInsNoise::PaperPerDay,
            noise_scale: NoiseScale::default(),
            position_offsets: true,
            drift_group: GroupMode::Block,
            position_drift_m_per_s: [0.0; 3],
            attitude_drift_gon_per_s: [0.0; 3],
            kappa_jump: true,
            deformation_um: 10.0,
            blunders: 0,
            blunder_um: 50.0,
        }
    }
}

/// The paper's calibration days 0..`days`: day k uses table row k (k < 8), later days continue
/// weekly after 12 March. Day k is the same whatever `days` is; the control field (true and
/// surveyed coordinates) is the same on every day of a seed, as a real field is.
pub fn paper_days(options: &PaperOptions, days: usize, seed: u64) -> Vec<SimulatedFlight> {
    (0..days).map(|k| paper_day(options, k, seed)).collect()
}

pub(super) fn day_name(k: usize) -> String {
    match PAPER_DAYS.get(k) {
        Some(row) => row.day.to_string(),
        None => {
            let last = NaiveDate::from_ymd_opt(2001, 3, 12).unwrap_or_default();
            (last + Duration::days(7 * (k as i64 - 7)))
                .format("%Y-%m-%d")
                .to_string()
        }
    }
}
