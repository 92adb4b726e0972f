//! The photogrammetric core: integrated GNSS/INS sensor orientation with self-calibration
//! (seed paper, equations 1–4). Pure and synchronous: no tokio, no SQL, no HTTP.
//!
//! Reading order: `rotation` → `collinearity` → `self_calibration` → `problem` (the unknowns) →
//! `evaluate` (residuals and Jacobians) → `schur` (point elimination) → `linear_solver` →
//! `solver` (Levenberg–Marquardt) → `statistics` → `snooping` → `forward_intersection` →
//! `summary` (the result document).

mod error;
pub mod linear_solver;
pub mod result;
pub mod self_calibration;

pub use error::AdjustError;
pub use result::AdjustmentResult;

use crate::flight::Flight;

/// Adjusts one flight and computes its whole product (api-v1.md, "Adjustment result").
pub fn adjust(flight: &Flight) -> Result<AdjustmentResult, AdjustError> {
    let _ = flight;
    Err(AdjustError::Unsupported { pointer: None, message: "the engine is being built".into() })
}
