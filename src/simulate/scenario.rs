//! The part every scenario shares: from a true scene (exposures, points, calibration) to a
//! `dgcal.flight/1` document with noisy observations and the [`Truth`] that made it.

use nalgebra::{Matrix3, Vector3};
use rand::rngs::StdRng;

use super::SimulatedFlight;
use super::noise::{gauss, gauss3, plant_blunders};
use super::projection::{InteriorOrientation, project, rotation};
use super::truth::{
    Blunder, ExposureTruth, GroupDrift, GroupValue, NoiseLevels, PointTruth, SelfCalibrationValue,
    Truth, TruthRole,
};
use crate::flight::{
    AdjustmentDocument, AngleUnit, CameraDocument, ExposureDocument, FORMAT, FlightDocument,
    GroundPointDocument, ObservationDocument, PointRole,
};

/// Observations closer than this (or 6σ of the image noise) to the format edge are not
/// generated (mm), so that noise does not carry one outside.
pub const EDGE_MARGIN_MM: f64 = 0.5;

/// One true exposure: perspective centre and body attitude (radians).
#[derive(Debug, Clone)]
pub struct SceneExposure {
    pub id: String,
    pub strip: String,
    pub time_s: f64,
    pub centre: Vector3<f64>,
    pub body_rad: [f64; 3],
}

#[derive(Debug, Clone)]
pub struct ScenePoint {
    pub id: String,
    pub role: TruthRole,
    pub xyz: Vector3<f64>,
    /// The coordinates a survey delivered (true plus its noise); unused for tie points.
    pub surveyed: [f64; 3],
    /// The one strip (index) that measures this point, where the scenario restricts it.
    pub strip: Option<usize>,
}

/// What is planted and how noisy the observations are; angles in radians.
#[derive(Debug, Clone)]
pub struct Planting {
    pub boresight_rad: [f64; 3],
    /// (group, value): `block` or a strip id.
    pub position_offsets: Vec<(String, [f64; 3])>,
    pub position_drifts: Vec<(String, [f64; 3])>,
    pub attitude_strip_offsets_rad: Vec<(String, [f64; 3])>,
    pub attitude_drifts_rad: Vec<(String, [f64; 3])>,
    pub noise: NoiseLevels,
    /// Noise levels are in [`NoiseLevels`] in the flight unit; INS noise in radians here.
    pub ins_sigma_rad: [f64; 3],
    pub blunder_count: usize,
    pub blunder_um: f64,
}

/// The document's own statements: identity, a priori sigmas, the adjustment request.
#[derive(Debug, Clone)]
pub struct Header {
    pub installation: String,
    pub flight_id: String,
    pub day: String,
    pub angle_unit: AngleUnit,
    pub camera_id: String,
    pub sigma_image_mm: f64,
    pub sigma_position_m: [f64; 3],
    /// In the flight's unit.
    pub sigma_attitude: [f64; 3],
    pub sigma_ground_m: [f64; 3],
    pub adjustment: AdjustmentDocument,
}

/// Projects, perturbs and writes out one flight. `candidates(point)` lists the exposures that
/// may see a point (all of them for a small block; a spatial look-up for a big one).
pub fn assemble(
    header: Header,
    io: &InteriorOrientation,
    exposures: &[SceneExposure],
    mut points: Vec<ScenePoint>,
    planting: &Planting,
    candidates: impl Fn(&ScenePoint) -> Vec<usize>,
    rng: &mut StdRng,
) -> SimulatedFlight {
    let unit = header.angle_unit;
    let delta_r = rotation(planting.boresight_rad);
    let cameras: Vec<Matrix3<f64>> = exposures
        .iter()
        .map(|e| rotation(e.body_rad) * delta_r)
        .collect();

    // (exposure, point, xy) with noiseless xy; tie and check points need two rays.
    let margin = EDGE_MARGIN_MM.max(6.0 * planting.noise.image_sigma_mm);
    let mut observations: Vec<(usize, usize, [f64; 2])> = Vec::new();
    let mut kept: Vec<ScenePoint> = Vec::with_capacity(points.len());
    for point in points.drain(..) {
        let start = observations.len();
        for e in candidates(&point) {
            if let Some(xy) = project(io, &exposures[e].centre, &cameras[e], &point.xyz) {
                if io.inside(xy, margin) {
                    observations.push((e, kept.len(), xy));
                }
            }
        }
        let rays = observations.len() - start;
        if rays == 0 || (point.role != TruthRole::Control && rays < 2) {
            observations.truncate(start);
        } else {
            kept.push(point);
        }
    }
    let points = kept;
    observations.sort_by_key(|&(e, p, _)| (e, p));
    for (_, _, xy) in &mut observations {
        // Noise beyond the 6σ margin is clipped at the format edge (probability ~10⁻⁹).
        let (hx, hy) = (0.5 * io.format_mm[0], 0.5 * io.format_mm[1]);
        let [px, py] = io.principal_point_mm;
        xy[0] = (xy[0] + gauss(rng, planting.noise.image_sigma_mm)).clamp(px - hx, px + hx);
        xy[1] = (xy[1] + gauss(rng, planting.noise.image_sigma_mm)).clamp(py - hy, py + hy);
    }

    let blunders = plant_blunders(
        io,
        &mut observations,
        planting.blunder_count,
        planting.blunder_um,
        points.len(),
        rng,
    );

    let group_of = |groups: &[(String, [f64; 3])], strip: &str| -> [f64; 3] {
        let hit = groups
            .iter()
            .find(|(g, _)| g == strip)
            .or_else(|| groups.iter().find(|(g, _)| g == "block"));
        hit.map_or([0.0; 3], |(_, v)| *v)
    };
    let t_mean = |group: &str| -> f64 {
        let times: Vec<f64> = exposures
            .iter()
            .filter(|e| group == "block" || e.strip == group)
            .map(|e| e.time_s)
            .collect();
        if times.is_empty() {
            0.0
        } else {
            times.iter().sum::<f64>() / times.len() as f64
        }
    };
    let drift_at = |groups: &[(String, [f64; 3])], e: &SceneExposure| -> [f64; 3] {
        let hit = groups
            .iter()
            .find(|(g, _)| *g == e.strip)
            .or_else(|| groups.iter().find(|(g, _)| g == "block"));
        hit.map_or([0.0; 3], |(g, rate)| {
            rate.map(|r| r * (e.time_s - t_mean(g)))
        })
    };

    let mut exposure_docs = Vec::with_capacity(exposures.len());
    let mut exposure_truth = Vec::with_capacity(exposures.len());
    for e in exposures {
        let offset = group_of(&planting.position_offsets, &e.strip);
        let drift = drift_at(&planting.position_drifts, e);
        let noise = gauss3(rng, planting.noise.gnss_sigma_m);
        let position: [f64; 3] =
            std::array::from_fn(|k| e.centre[k] + offset[k] + drift[k] + noise[k]);
        let att_offset = group_of(&planting.attitude_strip_offsets_rad, &e.strip);
        let att_drift = drift_at(&planting.attitude_drifts_rad, e);
        let att_noise = gauss3(rng, planting.ins_sigma_rad);
        let attitude: [f64; 3] = std::array::from_fn(|k| {
            unit.from_rad(e.body_rad[k] + att_offset[k] + att_drift[k] + att_noise[k])
        });
        exposure_docs.push(ExposureDocument {
            id: e.id.clone(),
            strip: e.strip.clone(),
            time_s: e.time_s,
            position: Some(position),
            attitude: Some(attitude),
            sigma_position_m: Some(header.sigma_position_m),
            sigma_attitude: Some(header.sigma_attitude),
        });
        exposure_truth.push(ExposureTruth {
            id: e.id.clone(),
            strip: e.strip.clone(),
            time_s: e.time_s,
            position: [e.centre.x, e.centre.y, e.centre.z],
            attitude: e.body_rad.map(|a| unit.from_rad(a)),
        });
    }

    let mut ground_points = Vec::new();
    for p in points.iter().filter(|p| p.role != TruthRole::Tie) {
        ground_points.push(GroundPointDocument {
            id: p.id.clone(),
            xyz: p.surveyed,
            sigma_m: Some(header.sigma_ground_m),
            role: if p.role == TruthRole::Control {
                PointRole::Control
            } else {
                PointRole::Check
            },
        });
    }

    let observation_docs = observations
        .iter()
        .map(|&(e, p, xy)| ObservationDocument {
            exposure: exposures[e].id.as_str().into(),
            point: points[p].id.as_str().into(),
            xy_mm: xy,
            sigma_mm: None,
        })
        .collect();

    let to_unit = |groups: &[(String, [f64; 3])]| -> Vec<(String, [f64; 3])> {
        groups
            .iter()
            .map(|(g, v)| (g.clone(), v.map(|a| unit.from_rad(a))))
            .collect()
    };
    let values = |groups: &[(String, [f64; 3])]| {
        groups
            .iter()
            .map(|(g, v)| GroupValue {
                group: g.clone(),
                value: *v,
            })
            .collect()
    };
    let drifts = |groups: &[(String, [f64; 3])]| {
        groups
            .iter()
            .map(|(g, v)| GroupDrift {
                group: g.clone(),
                t_mean_s: t_mean(g),
                rate_per_s: *v,
            })
            .collect()
    };
    let names = [
        "b1", "b2", "b3", "b4", "b5", "b6", "b7", "b8", "b9", "b10", "b11", "b12",
    ];
    let self_calibration = io
        .ebner
        .iter()
        .zip(names)
        .filter(|(v, _)| **v != 0.0)
        .map(|(v, n)| SelfCalibrationValue {
            set: "ebner12".into(),
            name: n.into(),
            value: *v,
        })
        .collect();

    let truth = Truth {
        flight_id: header.flight_id.clone(),
        angle_unit: unit,
        boresight: planting.boresight_rad.map(|a| unit.from_rad(a)),
        position_offsets: values(&planting.position_offsets),
        position_drifts: drifts(&planting.position_drifts),
        attitude_strip_offsets: values(&to_unit(&planting.attitude_strip_offsets_rad)),
        attitude_drifts: drifts(&to_unit(&planting.attitude_drifts_rad)),
        self_calibration,
        ebner_b_mm: io.ebner_b_mm,
        deformation_max_um: io.deformation_max_um(),
        exposures: exposure_truth,
        points: points
            .iter()
            .map(|p| PointTruth {
                id: p.id.clone(),
                role: p.role,
                xyz: [p.xyz.x, p.xyz.y, p.xyz.z],
            })
            .collect(),
        blunders: blunders
            .into_iter()
            .map(|(i, d)| Blunder {
                exposure: exposures[observations[i].0].id.clone(),
                point: points[observations[i].1].id.clone(),
                dx_mm: d[0],
                dy_mm: d[1],
            })
            .collect(),
        noise: planting.noise.clone(),
    };
    let document = FlightDocument {
        format: FORMAT.to_string(),
        installation: header.installation,
        flight_id: header.flight_id,
        day: header.day,
        angle_unit: unit,
        camera: CameraDocument {
            id: header.camera_id,
            focal_length_mm: io.focal_length_mm,
            principal_point_mm: io.principal_point_mm,
            format_mm: io.format_mm,
            ebner_b_mm: Some(io.ebner_b_mm),
        },
        exposures: exposure_docs,
        ground_points,
        observations: observation_docs,
        sigma_image_mm: Some(header.sigma_image_mm),
        adjustment: Some(header.adjustment),
        frame: None,
        supersedes: None,
    };
    SimulatedFlight { document, truth }
}
