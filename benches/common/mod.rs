//! Inputs shared by the benchmarks: the seed paper's calibration block as a document, with data
//! snooping, in the local frame and written in ETRS89 / UTM 32N with roll, pitch, heading.

use dgcal::flight::{AttitudeConvention, FlightDocument};
use dgcal::simulate::{GeodeticOutput, PaperOptions, paper_days, write_in_frame};

/// The paper block's document in the local frame (one simulated day, seed 42, snooping on).
pub fn paper_document() -> FlightDocument {
    let sim = paper_days(&PaperOptions::default(), 1, 42)
        .pop()
        .expect("a day");
    let mut doc = sim.document;
    doc.adjustment.get_or_insert_with(Default::default).snooping = Some(true);
    doc
}

/// The same block written in EPSG:25832 with roll, pitch, heading, at 12° E, 50° N.
pub fn paper_document_in_utm(local: &FlightDocument) -> FlightDocument {
    write_in_frame(
        local,
        &GeodeticOutput {
            crs: "EPSG:25832".into(),
            site_lat_deg: 50.0,
            site_lon_deg: 12.0,
            attitude: AttitudeConvention::Rph,
            geoid_undulation_m: None,
        },
    )
    .expect("written in UTM")
}
