//! Flight simulator: `dgcal.flight/1` documents with known truth.
//!
//! - [`paper_days`]: the seed paper's calibration days (Cramer & Stallmann, section 3): two
//!   opposite strips of 7 RMK Top30 images at 1:5500 over 21 signalised control points, with the
//!   per-day GNSS/INS quality of its tables 2 and 3, the boresights of table 4, vertical GNSS
//!   offsets of 12–40 cm, a ~10 µm film deformation and the 18 February κ jump.
//! - [`block`]: a large digital-frame block (10 × 100 images, ~400 tie observations per image)
//!   for the engine's performance tests.
//!
//! The geometry is the simulator's own ([`projection`]), written from `conventions.md` and not
//! shared with the engine, so that adjusting a simulated flight cross-checks both. Everything is
//! deterministic for a seed, every observation lies inside the image format, every document
//! passes `crate::flight::parse_flight`.

mod block;
mod geodetic;
mod noise;
mod paper;
mod paper_day;
pub mod plant;
pub mod projection;
mod scenario;
mod truth;

#[cfg(test)]
mod block_tests;
#[cfg(test)]
mod tests;

pub use block::{BlockOptions, block};
pub use geodetic::{GeodeticOutput, write_in_frame};
pub use paper::{GnssInsNoise, PAPER_DAYS, PaperDay, PaperOptions, StripDirection, paper_days};
pub use truth::{
    Blunder, ExposureTruth, GroupDrift, GroupValue, NoiseLevels, PointTruth, SelfCalibrationValue,
    Truth, TruthRole,
};

use serde::{Deserialize, Serialize};

use crate::flight::FlightDocument;

/// One simulated flight: the document as the pipeline would post it, and what produced it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulatedFlight {
    pub document: FlightDocument,
    pub truth: Truth,
}

/// The cameras the simulator knows. `format_mm` is [along x = flight direction, along y].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CameraModel {
    /// Z/I RMK Top30 normal-angle film camera: c = 305 mm, 230 × 230 mm (the seed paper's).
    RmkTop30,
    /// Z/I RMK Top15 wide-angle film camera: c = 153 mm, 230 × 230 mm.
    RmkTop15,
    /// A large-format digital frame camera (UltraCam-like): c = 100.5 mm, 67.4 × 103.9 mm.
    DigitalFrame,
}

impl CameraModel {
    /// Names as the command line takes them.
    pub const NAMES: [&'static str; 3] = ["rmk-top30", "rmk-top15", "digital-frame"];

    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "rmk-top30" => Some(Self::RmkTop30),
            "rmk-top15" => Some(Self::RmkTop15),
            "digital-frame" | "ultracam" => Some(Self::DigitalFrame),
            _ => None,
        }
    }

    /// Camera id as written into documents.
    pub fn id(self) -> &'static str {
        match self {
            Self::RmkTop30 => "RMK-TOP30",
            Self::RmkTop15 => "RMK-TOP15",
            Self::DigitalFrame => "DIGITAL-FRAME-100",
        }
    }

    pub fn focal_length_mm(self) -> f64 {
        match self {
            Self::RmkTop30 => 305.0,
            Self::RmkTop15 => 153.0,
            Self::DigitalFrame => 100.5,
        }
    }

    pub fn format_mm(self) -> [f64; 2] {
        match self {
            Self::RmkTop30 | Self::RmkTop15 => [230.0, 230.0],
            Self::DigitalFrame => [67.4, 103.9],
        }
    }

    /// An undistorted interior orientation with the default Ebner grid spacing (0.4 × the
    /// larger format side, as `flight-v1.md` defaults it).
    pub fn interior_orientation(self) -> projection::InteriorOrientation {
        let format_mm = self.format_mm();
        projection::InteriorOrientation {
            focal_length_mm: self.focal_length_mm(),
            principal_point_mm: [0.0, 0.0],
            format_mm,
            ebner_b_mm: 0.4 * format_mm[0].max(format_mm[1]),
            ebner: [0.0; 12],
        }
    }
}

/// Multipliers on the noise actually drawn (1 = nominal, 0 = noiseless). The documents' a
/// priori sigmas stay nominal, so a scale ≠ 1 shows up as σ0 ≠ 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseScale {
    pub image: f64,
    pub gnss: f64,
    pub ins: f64,
    pub ground: f64,
}

impl NoiseScale {
    pub fn uniform(factor: f64) -> Self {
        Self {
            image: factor,
            gnss: factor,
            ins: factor,
            ground: factor,
        }
    }
}

impl Default for NoiseScale {
    fn default() -> Self {
        Self::uniform(1.0)
    }
}
