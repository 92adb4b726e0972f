//! The SXB block's PhotoScan 1.2 project (`../shared/external/sxb/sxb.psz.doc.xml`: 5 images,
//! 16 markers with references, 47 marker image locations) imported and adjusted with the markers
//! as control, compared with PhotoScan's own adjusted camera transforms in the same file after
//! its chunk transform, and with DBAT's adjustment of the same measurements (`sxb-w-op0`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use dgcal::adjust::adjust;
use dgcal::adjust::rotation::{angle_difference, angles, rotation};
use dgcal::flight::{AdjustmentDocument, BoresightMode, GroupMode, validate_document};
use dgcal::formats::metashape::{ProjectOptions, read_project};
use dgcal::formats::{self, ConvertOptions, InputFile, ReadOptions};

fn sxb() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/external/sxb")
}

fn project_file() -> InputFile {
    InputFile {
        name: "sxb.psz.doc.xml".into(),
        bytes: std::fs::read(sxb().join("sxb.psz.doc.xml")).unwrap(),
        format: None,
    }
}

fn no_self_calibration() -> AdjustmentDocument {
    AdjustmentDocument {
        self_calibration: Some(vec![]),
        position_offsets: Some(GroupMode::None),
        position_drift: Some(GroupMode::None),
        attitude_drift: Some(GroupMode::None),
        boresight: Some(BoresightMode::None),
        ..Default::default()
    }
}

#[test]
fn the_project_reads_its_calibration_markers_and_locations() {
    let p = read_project(
        "sxb.psz.doc.xml",
        &project_file().bytes,
        &ProjectOptions::default(),
    )
    .unwrap();
    assert_eq!(p.version, "1.2.0");
    let cam = &p.parts.camera.as_ref().unwrap().document;
    // PhotoScan 1.2: fx = fy = 20656.5 px, absolute cx = 4430, cy = 6468 on 8858 × 12996 px of 6 µm.
    assert!((cam.focal_length_mm - 123.939).abs() < 1e-9);
    assert!(
        (cam.principal_point_mm[0] - 0.006).abs() < 1e-12
            && (cam.principal_point_mm[1] - 0.18).abs() < 1e-12
    );
    assert_eq!(p.parts.ground_points.len(), 16);
    assert_eq!(p.parts.observations.len(), 47);
    assert_eq!(p.parts.exposures.len(), 5);
    assert_eq!(p.adjusted.len(), 5);
    // The project's marker measurement accuracy (accuracy_projections 0.1 px).
    assert!((p.parts.sigma_image_mm.unwrap() - 0.0006).abs() < 1e-15);
    // Its marker locations are PhotoModeler's marks (stored as float32: 1e-5 mm = 0.002 px): 8811 / 216 = 8811 / 317 of the DBAT export.
    let flight: serde_json::Value =
        serde_json::from_slice(&std::fs::read(sxb().join("sxb-w-op0.flight.json")).unwrap())
            .unwrap();
    let dbat = flight["observations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["exposure"] == "8811" && o["point"] == "317")
        .unwrap();
    let doc = p
        .parts
        .clone()
        .into_document(&ConvertOptions::default())
        .unwrap();
    let ms = doc
        .observations
        .iter()
        .find(|o| o.exposure == "8811" && o.point == "216")
        .unwrap();
    assert!((ms.xy_mm[0] - dbat["xy_mm"][0].as_f64().unwrap()).abs() < 1e-5);
    assert!((ms.xy_mm[1] - dbat["xy_mm"][1].as_f64().unwrap()).abs() < 1e-5);
}

#[test]
fn the_adjusted_project_agrees_with_photoscans_own_cameras() {
    let options = ConvertOptions {
        installation: "sxb-photoscan".into(),
        flight_id: "sxb-psz".into(),
        day: "2013-08-22".into(),
        // 1 px: the marks' precision in DBAT's and PhotoModeler's adjustments.
        sigma_image_mm: Some(0.006),
        ..Default::default()
    };
    let (mut doc, _) = formats::convert(
        "metashape",
        &[project_file()],
        &ReadOptions::default(),
        &options,
    )
    .unwrap();
    doc.adjustment = Some(no_self_calibration());
    let flight = validate_document(&doc, &Default::default()).unwrap();
    let result = adjust(&flight).unwrap();
    println!(
        "σ0 {:.4} (r = {}), DBAT on the same marks: 0.9849 (r = 64)",
        result.sigma0, result.redundancy
    );
    assert_eq!(result.redundancy, 64);
    // The same marks, c 0.2 µm and the principal point 3 µm off DBAT's: σ0 within 2 %.
    assert!(
        (result.sigma0 / 0.984904 - 1.0).abs() < 0.02,
        "σ0 {}",
        result.sigma0
    );

    let p = read_project(
        "sxb.psz.doc.xml",
        &project_file().bytes,
        &ProjectOptions::default(),
    )
    .unwrap();
    let photoscan: HashMap<&str, _> = p.adjusted.iter().map(|a| (a.id.as_str(), a)).collect();
    let u = std::f64::consts::PI / 180.0;
    let mut worst: f64 = 0.0;
    for e in &result.exposures {
        let ps = photoscan[e.id.as_str()];
        let mine = e.attitude.map(|a| a * u);
        // Compare rotations through the angles of R_mine · R_psᵀ… reduced to ω φ κ differences.
        let d_angles = {
            let a = angles(&rotation(mine));
            [0, 1, 2].map(|i| angle_difference(a[i], ps.attitude_rad[i]) / u)
        };
        let mut row = format!("{}:", e.id);
        for i in 0..3 {
            let dp = e.position[i] - ps.position[i];
            let t = dp / e.sigma_position_m[i];
            worst = worst.max(t.abs());
            row.push_str(&format!(
                " d{}={:+.3} m ({:+.2}σ)",
                ["X", "Y", "Z"][i],
                dp,
                t
            ));
        }
        for i in 0..3 {
            let t = d_angles[i] / e.sigma_attitude[i];
            worst = worst.max(t.abs());
            row.push_str(&format!(
                " d{}={:+.4}° ({:+.2}σ)",
                ["ω", "φ", "κ"][i],
                d_angles[i],
                t
            ));
        }
        println!("{row}");
    }
    println!("largest |Δ|/σ against PhotoScan: {worst:.2}");
    assert!(worst < 3.0, "PhotoScan's cameras differ by {worst:.2} σ");
}
