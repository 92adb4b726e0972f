//! dgcal: long-term monitoring of GNSS/INS camera system calibration for direct
//! georeferencing (Cramer & Stallmann). Modules in reading order:

/// The photogrammetric core: model, solver, statistics. Knows nothing of HTTP or SQL.
pub mod adjust;
/// The buildable service: API and workers side by side.
pub mod app;
/// The `dgcal` command line.
pub mod cli;
/// The input document `dgcal.flight/1`: types, validation with JSON pointers, units.
pub mod flight;
/// Production formats (Metashape, PAT-B, IGN, EO tables, SBET, ODM): bytes in, flight parts out.
pub mod formats;
/// Geodetic frames: CRSs through PROJ, the local tangent frame L, attitude conventions.
pub mod geodesy;
/// The HTTP API: router, one file per resource, the one ApiError.
pub mod http;
/// Monitoring between store and API: reads for reports, DG forecasts kept current.
pub mod monitoring;
/// The calibration parameters' names, shared by the input layer and the solver.
pub mod parameters;
/// The durable job queue and its worker pool.
pub mod queue;
/// Typed, layered configuration: config/default.toml → file → DGCAL_… environment.
pub mod settings;
/// Flight simulator: scenarios with known truth (the seed paper's calibration days, big blocks).
pub mod simulate;
/// Long-term stability: daily series, robust statistics, flags, recommended calibration.
pub mod stability;
/// Persistence behind one interface (SQLite now, PostgreSQL later).
pub mod store;
/// The tracing subscriber and span helpers.
pub mod telemetry;
