//! Exports of a stored adjustment result in the user's software's form (issue 9, item 4):
//! `metashape-calibration` (calibration XML refitted from dgcal's self-calibration, needs the
//! flight's camera and the pixel size), `patb-ori` (adjusted EO), `eo-table` (adjusted EO in a
//! profile), `pospac` and `inertial-explorer` (boresight and lever arm as those programs take
//! them, conventions in [`super::gnss_ins`]). Text in, text out: `dgcal export` reads the
//! files, the API serves `GET …/result?format=NAME`.

use crate::adjust::AdjustmentResult;
use crate::adjust::self_calibration::SelfCalibrationModel;
use crate::flight::{
    AngleUnit, CameraDocument, ExposureDocument, FlightDocument, SelfCalibrationChoice,
    SelfCalibrationSet,
};

use super::{
    FormatError, Profile, eo_table, gnss_ins, metashape::MetashapeCalibration, parts::PixelGrid,
    patb,
};

/// The export formats: (name, what it writes, media type for `Accept`).
pub const EXPORTS: [(&str, &str, &str); 5] = [
    (
        "metashape-calibration",
        "adjusted calibration as Metashape calibration XML (the flight's camera, pixel size)",
        "application/vnd.dgcal.metashape-calibration+xml",
    ),
    (
        "patb-ori",
        "adjusted EO as a PAT-B .ori",
        "text/vnd.dgcal.patb-ori",
    ),
    (
        "eo-table",
        "adjusted EO as a table in a profile",
        "text/vnd.dgcal.eo-table",
    ),
    (
        "pospac",
        "boresight and lever arm as entered in Applanix POSPac",
        "text/vnd.dgcal.pospac",
    ),
    (
        "inertial-explorer",
        "boresight and lever arm as entered in NovAtel Inertial Explorer",
        "text/vnd.dgcal.inertial-explorer",
    ),
];

fn unit(result: &AdjustmentResult) -> Result<AngleUnit, String> {
    match result.angle_unit.as_str() {
        "deg" => Ok(AngleUnit::Deg),
        "gon" => Ok(AngleUnit::Gon),
        "rad" => Ok(AngleUnit::Rad),
        other => Err(format!("result angle_unit {other:?}")),
    }
}

/// The export's text: `format` one of [`EXPORTS`]. `flight` is the result's flight document
/// (its camera for `metashape-calibration`, its `frame.imu_to_camera` for the GNSS/INS
/// programs), `pixel_size_um` the pixel pitch for pixel-based calibrations, `profile` the
/// table profile of `eo-table`.
pub fn export(
    format: &str,
    result: &AdjustmentResult,
    flight: Option<&FlightDocument>,
    pixel_size_um: Option<f64>,
    profile: Option<&Profile>,
) -> Result<String, String> {
    let u = unit(result)?.to_rad();
    match format {
        "patb-ori" => {
            let eo: Vec<_> = result
                .exposures
                .iter()
                .map(|e| (e.id.as_str(), e.position, e.attitude.map(|a| a * u)))
                .collect();
            patb::write_ori(&eo).map_err(|e| e.to_string())
        }
        "eo-table" => {
            let profile = profile.ok_or("eo-table needs a profile")?;
            // The adjusted camera attitudes: with the boresight in them, as an EO export has.
            let doc = result_as_document(result)?;
            eo_table::write(&doc, profile, None).map_err(|e: FormatError| e.to_string())
        }
        "pospac" | "inertial-explorer" => {
            let b = result
                .boresight
                .as_ref()
                .ok_or("the result has no boresight (boresight: none)")?;
            let bore = [b.omega.value * u, b.phi.value * u, b.kappa.value * u];
            let lever = result
                .lever_arm
                .as_ref()
                .map(|l| l.body_m.clone().map(|e| e.value));
            let mount = flight.and_then(|f| f.frame.as_ref().and_then(|fr| fr.imu_to_camera));
            let (e, program) = if format == "pospac" {
                (
                    gnss_ins::pospac(bore, lever, mount),
                    "Applanix POSPac: reference-to-camera boresight tx, ty, tz \
                     (R_c<-ref = Rz(tz) Ry(ty) Rx(tx)), lever arm x fwd, y right, z down (m)",
                )
            } else {
                (
                    gnss_ins::inertial_explorer(bore, lever, mount),
                    "NovAtel Inertial Explorer: camera boresight omega, phi, kappa (conventional \
                     camera axes x fwd, y left, z up), lever arm x right, y fwd, z up (m)",
                )
            };
            let mut s = format!(
                "# {program}\n# flight {} ({})\n",
                result.flight_id, result.day
            );
            let a = e.angles_deg;
            s.push_str(&format!(
                "boresight_deg {:.6} {:.6} {:.6}\n",
                a[0], a[1], a[2]
            ));
            if format == "pospac" {
                // POSPac's EO files state the boresight in arc-minutes.
                s.push_str(&format!(
                    "boresight_arcmin {:.4} {:.4} {:.4}\n",
                    a[0] * 60.0,
                    a[1] * 60.0,
                    a[2] * 60.0
                ));
            }
            match e.lever_arm_m {
                Some(l) => s.push_str(&format!(
                    "lever_arm_m {:.4} {:.4} {:.4}\n",
                    l[0], l[1], l[2]
                )),
                None => s.push_str("# lever arm not estimated: keep the one entered\n"),
            }
            Ok(s)
        }
        "metashape-calibration" => {
            let flight =
                flight.ok_or("metashape-calibration needs the flight document (its camera)")?;
            let ps = pixel_size_um.ok_or("metashape-calibration needs the pixel size")? * 1e-3;
            let cam = &flight.camera;
            let grid = PixelGrid {
                width: (cam.format_mm[0] / ps).round(),
                height: (cam.format_mm[1] / ps).round(),
                pixel_mm: ps,
            };
            let (model, values) = self_calibration(result, cam)?;
            let (cal, rms, max) =
                MetashapeCalibration::from_dgcal(cam, grid, |x, y| model.correction(x, y, &values));
            Ok(cal.write(&format!(
                "dgcal {} {}: refit of dgcal's self-calibration; residual {rms:.4} px RMS, {max:.4} px max",
                result.installation, result.flight_id
            )))
        }
        other => Err(format!(
            "unknown export {other:?}; exports: {}",
            EXPORTS.map(|e| e.0).join(", ")
        )),
    }
}

/// The result's self-calibration as a model and values, in the result's parameter order.
fn self_calibration(
    result: &AdjustmentResult,
    cam: &CameraDocument,
) -> Result<(SelfCalibrationModel, Vec<f64>), String> {
    let mut choices: Vec<SelfCalibrationChoice> = Vec::new();
    for p in &result.self_calibration.parameters {
        let set = match p.set.as_str() {
            "ebner12" => SelfCalibrationSet::Ebner12,
            "brown" => SelfCalibrationSet::Brown,
            other => return Err(format!("self-calibration set {other:?} cannot be exported")),
        };
        match choices.iter_mut().find(|c| c.set == set) {
            Some(c) => c.parameters.push(p.name.clone()),
            None => choices.push(SelfCalibrationChoice {
                set,
                parameters: vec![p.name.clone()],
            }),
        }
    }
    let b = cam
        .ebner_b_mm
        .unwrap_or(0.4 * cam.format_mm[0].max(cam.format_mm[1]));
    let model = SelfCalibrationModel::new(&choices, cam.focal_length_mm, b);
    // The model orders terms by set, then by the set's parameter order: look values up by name.
    let values = model
        .terms
        .iter()
        .map(|t| {
            result
                .self_calibration
                .parameters
                .iter()
                .find(|p| p.set == t.set.name() && p.name == t.name)
                .map(|p| if p.eliminated { 0.0 } else { p.value })
                .unwrap_or(0.0)
        })
        .collect();
    Ok((model, values))
}

/// The result's adjusted EO as a document (for the table writers).
fn result_as_document(result: &AdjustmentResult) -> Result<FlightDocument, String> {
    Ok(FlightDocument {
        format: crate::flight::FORMAT.into(),
        installation: result.installation.clone(),
        flight_id: result.flight_id.clone(),
        day: result.day.clone(),
        angle_unit: unit(result)?,
        camera: CameraDocument {
            id: String::new(),
            focal_length_mm: 0.0,
            principal_point_mm: [0.0, 0.0],
            format_mm: [0.0, 0.0],
            ebner_b_mm: None,
        },
        exposures: result
            .exposures
            .iter()
            .enumerate()
            .map(|(i, e)| ExposureDocument {
                id: e.id.clone(),
                strip: e.strip.clone(),
                time_s: i as f64,
                position: Some(e.position),
                attitude: Some(e.attitude),
                sigma_position_m: Some(e.sigma_position_m),
                sigma_attitude: None,
            })
            .collect(),
        ground_points: vec![],
        observations: vec![],
        sigma_image_mm: None,
        adjustment: None,
        frame: None,
        supersedes: None,
    })
}
