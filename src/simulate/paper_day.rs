//! One calibration day of the seed paper's configuration: the signalised field, the strips
//! flown over it and the day's planted calibration (sections 3 and 4.2).

use nalgebra::Vector3;

use super::SimulatedFlight;
use super::noise::{gauss, gauss3, stream, uniform};
use super::paper::{
    BORESIGHT_MEAN_GON, BORESIGHT_STD_GOOD_GON, GOOD_DAYS, GnssInsNoise, KAPPA_JUMP_DAY,
    KAPPA_JUMP_HALF_GON, PAPER_DAYS, PaperOptions, day_name,
};
use super::scenario::{Header, Planting, SceneExposure, ScenePoint, assemble};
use super::truth::{NoiseLevels, TruthRole};
use crate::flight::{AdjustmentDocument, AngleUnit, BoresightMode, GroupMode, SelfCalibrationSpec};
/// Terrain height of the calibration field (m): gentle relief around 25 m.
fn terrain(x: f64, y: f64) -> f64 {
    25.0 + 6.0 * (x / 900.0).sin() * (y / 700.0).cos() + 2.0 * (x / 230.0 + y / 310.0).sin()
}

/// Day k of a seed: the field, the strips over it, the day's calibration, then [`assemble`].
pub(super) fn paper_day(options: &PaperOptions, k: usize, seed: u64) -> SimulatedFlight {
    let gon = AngleUnit::Gon.to_rad();
    let mut rng = stream(seed, k as u64);
    let mut field_rng = stream(seed, u64::MAX);
    let mut io = options.camera.interior_orientation();
    let scale_m = options.image_scale / 1000.0; // ground metres per image mm
    let height = io.focal_length_mm * scale_m;
    let [along_mm, across_mm] = io.format_mm;
    let base = (1.0 - options.forward_overlap) * along_mm * scale_m;
    let n = options.images_per_strip;
    let centre = Vector3::new(4500.0, 3000.0, 0.0);
    let along = |j: usize| (j as f64 - (n as f64 - 1.0) / 2.0) * base;

    // The signalised field: rows of three under each exposure of an east–west line, at the
    // Gruber positions (centre and ±0.35 format across), placed to a few metres.
    let mut points = Vec::new();
    let across = 0.35 * across_mm * scale_m;
    let check_every = |i: usize| {
        let total = 3 * n;
        let m = options.check_points.min(total);
        (0..m).any(|j| (j * total + total / 2) / m.max(1) == i)
    };
    for j in 0..n {
        for (r, dy) in [-across, 0.0, across].into_iter().enumerate() {
            let i = points.len();
            let x = centre.x + along(j) + gauss(&mut field_rng, 3.0);
            let y = centre.y + dy + gauss(&mut field_rng, 3.0);
            let xyz = Vector3::new(x, y, terrain(x, y));
            let survey = gauss3(
                &mut field_rng,
                options
                    .ground_sigma_m
                    .map(|s| s * options.noise_scale.ground),
            );
            let role = if check_every(i) {
                TruthRole::Check
            } else {
                TruthRole::Control
            };
            let surveyed = [xyz.x + survey[0], xyz.y + survey[1], xyz.z + survey[2]];
            points.push(ScenePoint {
                id: format!("GCP{:02}", 3 * j + r + 1),
                role,
                xyz,
                surveyed,
                strip: None,
            });
        }
    }

    // The strips: each flown along its direction through the field centre.
    let t0 = 8.0 * 3600.0 + uniform(&mut rng, -1800.0, 1800.0);
    let speed = 70.0;
    let width = n.max(999).to_string().len();
    let mut exposures = Vec::new();
    let mut strip_members: Vec<Vec<usize>> = Vec::new();
    for (s, dir) in options.strips.iter().enumerate() {
        let kappa = dir.kappa_rad();
        let (sk, ck) = kappa.sin_cos();
        let start = t0 + s as f64 * options.strip_interval_s + uniform(&mut rng, -600.0, 600.0);
        let mut members = Vec::new();
        for i in 0..n {
            let a = along(i);
            let offset = Vector3::new(
                ck * a + gauss(&mut rng, 3.0),
                sk * a + gauss(&mut rng, 3.0),
                0.0,
            );
            let z = terrain(centre.x, centre.y) + height + gauss(&mut rng, 2.0);
            members.push(exposures.len());
            exposures.push(SceneExposure {
                id: format!("{}{:0width$}", s + 1, i + 1),
                strip: (s + 1).to_string(),
                time_s: start + i as f64 * base / speed,
                centre: Vector3::new(centre.x + offset.x, centre.y + offset.y, z),
                body_rad: [
                    gauss(&mut rng, 0.3 * gon),
                    gauss(&mut rng, 0.3 * gon),
                    kappa + gauss(&mut rng, 0.3 * gon),
                ],
            });
        }
        // Tie points of this strip only, uniform over its ground coverage.
        let length = (n as f64 - 1.0) * base + along_mm * scale_m;
        let count =
            (options.tie_points_per_image as f64 * length / (along_mm * scale_m)).round() as usize;
        for t in 0..count {
            let a = uniform(&mut rng, -0.5 * length, 0.5 * length);
            let c = uniform(&mut rng, -0.5, 0.5) * across_mm * scale_m;
            let (x, y) = (centre.x + ck * a - sk * c, centre.y + sk * a + ck * c);
            let xyz = Vector3::new(x, y, terrain(x, y));
            points.push(ScenePoint {
                id: format!("T{}{t:05}", s + 1),
                role: TruthRole::Tie,
                xyz,
                surveyed: [x, y, xyz.z],
                strip: Some(s),
            });
        }
        strip_members.push(members);
    }

    // The day's calibration: table 4 boresight, GNSS offsets, film deformation, κ jump.
    let boresight_gon = match PAPER_DAYS.get(k) {
        Some(row) => row.boresight_gon,
        None => std::array::from_fn(|a| {
            BORESIGHT_MEAN_GON[a] + gauss(&mut rng, BORESIGHT_STD_GOOD_GON[a])
        }),
    };
    let table = PAPER_DAYS
        .get(k)
        .copied()
        .unwrap_or_else(|| PAPER_DAYS[GOOD_DAYS[(k - 8) % GOOD_DAYS.len()]]);
    let jump = options.kappa_jump && k == KAPPA_JUMP_DAY && options.strips.len() >= 2;
    let mut position_offsets = Vec::new();
    if options.position_offsets {
        // Measured minus true: GNSS heights 12–40 cm too high, which an adjustment reports as a
        // negative height correction like table 1's ΔZ0 = −0.262 m (sign reading assumed).
        let c0 = uniform(&mut rng, 0.12, 0.40);
        let (mut a0, mut b0) = (0.0, 0.0);
        if uniform(&mut rng, 0.0, 1.0) < 0.5 {
            let size = uniform(&mut rng, 0.10, 0.20);
            let dir = uniform(&mut rng, 0.0, std::f64::consts::TAU);
            (a0, b0) = (size * dir.cos(), size * dir.sin());
        }
        position_offsets.push(("block".to_string(), [a0, b0, c0]));
    }
    let mut attitude_strip_offsets_rad = Vec::new();
    if jump {
        let raw: Vec<f64> = (0..options.strips.len())
            .map(|s| if s % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let mean = raw.iter().sum::<f64>() / raw.len() as f64;
        for (s, r) in raw.iter().enumerate() {
            attitude_strip_offsets_rad.push((
                (s + 1).to_string(),
                [0.0, 0.0, (r - mean) * KAPPA_JUMP_HALF_GON * gon],
            ));
        }
    }
    io.ebner = film_deformation(
        &io,
        options.deformation_um,
        uniform(&mut rng, 0.0, 1.0) < 0.4,
    );

    let (gnss_sigma, ins_sigma_gon, prior_pos, prior_att) = match options.gnss_ins_noise {
        GnssInsNoise::PaperPerDay => {
            let mut att = table.std_att_gon;
            if jump {
                att[2] = (att[2].powi(2) - KAPPA_JUMP_HALF_GON.powi(2))
                    .max(0.0)
                    .sqrt();
            }
            (table.std_pos_m, att, [0.1; 3], [0.005; 3])
        }
        GnssInsNoise::Fixed {
            position_m,
            attitude_gon,
        } => (position_m, attitude_gon, position_m, attitude_gon),
    };
    let gnss_sigma_m = gnss_sigma.map(|s| s * options.noise_scale.gnss);
    let ins_sigma = ins_sigma_gon.map(|s| s * options.noise_scale.ins);
    let drift_groups: Vec<String> = match options.drift_group {
        GroupMode::Strip => (1..=options.strips.len()).map(|s| s.to_string()).collect(),
        _ => vec!["block".to_string()],
    };
    let drifting = |rate: [f64; 3], factor: f64| -> Vec<(String, [f64; 3])> {
        if rate.iter().all(|r| *r == 0.0) || options.drift_group == GroupMode::None {
            return Vec::new();
        }
        drift_groups
            .iter()
            .map(|g| (g.clone(), rate.map(|r| r * factor)))
            .collect()
    };
    let planting = Planting {
        boresight_rad: boresight_gon.map(|a| a * gon),
        position_offsets,
        position_drifts: drifting(options.position_drift_m_per_s, 1.0),
        attitude_strip_offsets_rad,
        attitude_drifts_rad: drifting(options.attitude_drift_gon_per_s, gon),
        noise: NoiseLevels {
            image_sigma_mm: options.image_sigma_mm * options.noise_scale.image,
            gnss_sigma_m,
            ins_sigma,
            ground_sigma_m: options
                .ground_sigma_m
                .map(|s| s * options.noise_scale.ground),
        },
        ins_sigma_rad: ins_sigma.map(|s| s * gon),
        blunder_count: options.blunders,
        blunder_um: options.blunder_um,
    };
    let drift_mode = |rate: [f64; 3]| {
        if planting_has(rate) {
            Some(options.drift_group)
        } else {
            None
        }
    };
    let day = day_name(k);
    let header = Header {
        installation: options.installation.clone(),
        flight_id: format!("{day}-cal"),
        day,
        angle_unit: AngleUnit::Gon,
        camera_id: options.camera.id().to_string(),
        sigma_image_mm: options.image_sigma_mm,
        sigma_position_m: prior_pos,
        sigma_attitude: prior_att,
        sigma_ground_m: options.ground_sigma_m,
        adjustment: AdjustmentDocument {
            self_calibration: Some(vec![SelfCalibrationSpec::Set("ebner12".into())]),
            position_offsets: Some(GroupMode::Block),
            position_drift: drift_mode(options.position_drift_m_per_s),
            attitude_drift: drift_mode(options.attitude_drift_gon_per_s),
            boresight: Some(BoresightMode::Estimate),
            ..AdjustmentDocument::default()
        },
    };
    let all: Vec<usize> = (0..exposures.len()).collect();
    let candidates = |p: &ScenePoint| match p.strip {
        Some(s) => strip_members[s].clone(),
        None => all.clone(),
    };
    assemble(
        header, &io, &exposures, points, &planting, candidates, &mut rng,
    )
}

fn planting_has(rate: [f64; 3]) -> bool {
    rate.iter().any(|r| *r != 0.0)
}

/// Ebner parameters for a film deformation whose largest total vector over the format is
/// `max_um`: a cushion in flight direction (b7: Δx = b7·x̄·q(ȳ), the x scale varying across the
/// strip, with a little b3), plus a shear (b2) on some days, as section 4.2 describes.
fn film_deformation(
    io: &super::projection::InteriorOrientation,
    max_um: f64,
    shear: bool,
) -> [f64; 12] {
    if max_um <= 0.0 {
        return [0.0; 12];
    }
    let mut shape = io.clone();
    let hx = 0.5 * io.format_mm[0];
    let hy = 0.5 * io.format_mm[1];
    let b2 = io.ebner_b_mm * io.ebner_b_mm;
    shape.ebner = [0.0; 12];
    shape.ebner[6] = 1.0 / (hx * (hy * hy - 2.0 * b2 / 3.0)).abs();
    shape.ebner[2] = -0.15 / (2.0 * hx * hx - 4.0 * b2 / 3.0).abs();
    if shear {
        shape.ebner[1] = 0.25 / hy;
    }
    let unit_max = shape.deformation_max_um() / 1000.0;
    shape.ebner.map(|p| p * max_um / 1000.0 / unit_max)
}
