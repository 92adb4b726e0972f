//! dgcal: long-term monitoring of GNSS/INS camera system calibration for direct
//! georeferencing (Cramer & Stallmann). Modules in reading order:

/// The input document `dgcal.flight/1`: types, validation with JSON pointers, units.
pub mod flight;
/// The photogrammetric core: model, solver, statistics. Knows nothing of HTTP or SQL.
pub mod adjust;
