//! Agisoft Metashape (and PhotoScan before it): the camera calibration XML and the project
//! document `doc.xml` (alone or inside a `.psz` zip).

pub mod calibration;
pub mod project;
mod zip;

pub use calibration::{BrownRefit, MetashapeCalibration};
pub use project::{AdjustedCamera, Project, ProjectOptions, read_project};
