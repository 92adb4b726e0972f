//! A large block for the engine's performance tests (issue 2, "Performance"): a digital frame
//! camera, 10 strips × 100 images at 60 % / 30 % overlap, GSD 10 cm, ~400 tie observations per
//! image, a handful of GCPs, GNSS/INS on every exposure and one boresight.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::noise::{gauss, gauss3, stream, uniform};
use super::scenario::{Header, Planting, SceneExposure, ScenePoint, assemble};
use super::truth::{NoiseLevels, TruthRole};
use super::{CameraModel, NoiseScale, SimulatedFlight};
use crate::flight::{AdjustmentDocument, AngleUnit, BoresightMode, GroupMode};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BlockOptions {
    pub installation: String,
    pub day: String,
    pub camera: CameraModel,
    /// Ground sample distance (m) and pixel size (µm): the image scale is gsd / pixel.
    pub gsd_m: f64,
    pub pixel_um: f64,
    pub strips: usize,
    pub images_per_strip: usize,
    pub forward_overlap: f64,
    pub side_overlap: f64,
    /// Tie observations per image, on average.
    pub tie_observations_per_image: usize,
    pub control_points: usize,
    /// How many of the GCPs get role `check`.
    pub check_points: usize,
    pub boresight_gon: [f64; 3],
    /// GNSS offset (a0, b0, c0) of the whole block (m); estimated as a block offset where ≠ 0.
    pub position_offset_m: [f64; 3],
    pub image_sigma_mm: f64,
    pub gnss_sigma_m: [f64; 3],
    pub ins_sigma_gon: [f64; 3],
    pub ground_sigma_m: [f64; 3],
    pub noise_scale: NoiseScale,
    pub blunders: usize,
    pub blunder_um: f64,
}

impl Default for BlockOptions {
    fn default() -> Self {
        Self {
            installation: "digital-frame-aerocontrol".into(),
            day: "2001-04-02".into(),
            camera: CameraModel::DigitalFrame,
            gsd_m: 0.10,
            pixel_um: 6.0,
            strips: 10,
            images_per_strip: 100,
            forward_overlap: 0.6,
            side_overlap: 0.3,
            tie_observations_per_image: 400,
            control_points: 9,
            check_points: 0,
            boresight_gon: [0.0321, -0.0187, 0.1204],
            position_offset_m: [0.0; 3],
            image_sigma_mm: 0.003,
            gnss_sigma_m: [0.05, 0.05, 0.08],
            ins_sigma_gon: [0.003, 0.003, 0.005],
            ground_sigma_m: [0.01, 0.01, 0.02],
            noise_scale: NoiseScale::default(),
            blunders: 0,
            blunder_um: 50.0,
        }
    }
}

/// Terrain of the block (m): a rolling landscape of ±40 m around 300 m.
fn terrain(x: f64, y: f64) -> f64 {
    300.0 + 30.0 * (x / 4100.0).sin() * (y / 2900.0).cos() + 10.0 * (x / 970.0 + y / 1310.0).sin()
}

/// One block; strips alternate east and west, each tie point is measured wherever it falls
/// inside a format (2–6 images at these overlaps). Linear in memory and time: every point is
/// projected only into the few exposures of the neighbouring grid cells.
pub fn block(options: &BlockOptions, seed: u64) -> SimulatedFlight {
    let gon = AngleUnit::Gon.to_rad();
    let mut rng = stream(seed, 1 << 40);
    let io = options.camera.interior_orientation();
    let scale_m = options.gsd_m / (options.pixel_um / 1000.0); // ground metres per image mm
    let height = io.focal_length_mm * scale_m;
    let [along_mm, across_mm] = io.format_mm;
    let base = (1.0 - options.forward_overlap) * along_mm * scale_m;
    let spacing = (1.0 - options.side_overlap) * across_mm * scale_m;
    let (ns, ni) = (options.strips.max(1), options.images_per_strip.max(1));
    let origin = Vector3::new(500_000.0, 5_400_000.0, 0.0);
    let width = ni.max(999).to_string().len();

    let mut exposures = Vec::with_capacity(ns * ni);
    let mut grid = vec![0usize; ns * ni]; // grid[s · ni + i]: the exposure at nominal (s, i)
    let mut time = 30_000.0;
    for s in 0..ns {
        let east = s % 2 == 0;
        let y = origin.y + s as f64 * spacing;
        for k in 0..ni {
            let i = if east { k } else { ni - 1 - k };
            let x = origin.x + i as f64 * base;
            let xy = [x + gauss(&mut rng, 3.0), y + gauss(&mut rng, 3.0)];
            let kappa = if east { 0.0 } else { std::f64::consts::PI };
            grid[s * ni + i] = exposures.len();
            exposures.push(SceneExposure {
                id: format!("{}{:0width$}", s + 1, k + 1),
                strip: (s + 1).to_string(),
                time_s: time,
                centre: Vector3::new(
                    xy[0],
                    xy[1],
                    terrain(xy[0], xy[1]) + height + gauss(&mut rng, 2.0),
                ),
                body_rad: [
                    gauss(&mut rng, 0.3 * gon),
                    gauss(&mut rng, 0.3 * gon),
                    kappa + gauss(&mut rng, 0.3 * gon),
                ],
            });
            time += base / 70.0;
        }
        time += 240.0; // the turn
    }

    // Tie points uniform over the covered area, as many as give the requested rays per image.
    let (foot_x, foot_y) = (along_mm * scale_m, across_mm * scale_m);
    let x_range = (
        origin.x - 0.5 * foot_x,
        origin.x + (ni - 1) as f64 * base + 0.5 * foot_x,
    );
    let y_range = (
        origin.y - 0.5 * foot_y,
        origin.y + (ns - 1) as f64 * spacing + 0.5 * foot_y,
    );
    let area = (x_range.1 - x_range.0) * (y_range.1 - y_range.0);
    let count =
        (options.tie_observations_per_image as f64 * area / (foot_x * foot_y)).round() as usize;
    let mut points = Vec::with_capacity(count + options.control_points);
    for (k, (x, y)) in control_layout(options.control_points, x_range, y_range, foot_x, foot_y)
        .into_iter()
        .enumerate()
    {
        let xyz = Vector3::new(x, y, terrain(x, y));
        let noise = gauss3(
            &mut rng,
            options
                .ground_sigma_m
                .map(|s| s * options.noise_scale.ground),
        );
        let check = (0..options.check_points.min(options.control_points))
            .any(|j| j * options.control_points / options.check_points.max(1) == k);
        points.push(ScenePoint {
            id: format!("GCP{:02}", k + 1),
            role: if check {
                TruthRole::Check
            } else {
                TruthRole::Control
            },
            xyz,
            surveyed: [x + noise[0], y + noise[1], xyz.z + noise[2]],
            strip: None,
        });
    }
    for t in 0..count {
        let x = uniform(&mut rng, x_range.0, x_range.1);
        let y = uniform(&mut rng, y_range.0, y_range.1);
        let xyz = Vector3::new(x, y, terrain(x, y));
        points.push(ScenePoint {
            id: format!("T{t:06}"),
            role: TruthRole::Tie,
            xyz,
            surveyed: [x, y, xyz.z],
            strip: None,
        });
    }

    // Only the exposures of the neighbouring cells can see a point (a footprint spans 2.5 bases).
    let candidates = |p: &ScenePoint| {
        let fs = ((p.xyz.y - origin.y) / spacing).round() as i64;
        let fi = ((p.xyz.x - origin.x) / base).round() as i64;
        let mut out = Vec::with_capacity(15);
        for s in (fs - 1).max(0)..=(fs + 1).min(ns as i64 - 1) {
            for i in (fi - 2).max(0)..=(fi + 2).min(ni as i64 - 1) {
                out.push(grid[s as usize * ni + i as usize]);
            }
        }
        out
    };

    let ins_sigma = options.ins_sigma_gon.map(|s| s * options.noise_scale.ins);
    let offsets = options.position_offset_m.iter().any(|v| *v != 0.0);
    let planting = Planting {
        boresight_rad: options.boresight_gon.map(|a| a * gon),
        position_offsets: if offsets {
            vec![("block".into(), options.position_offset_m)]
        } else {
            Vec::new()
        },
        position_drifts: Vec::new(),
        attitude_strip_offsets_rad: Vec::new(),
        attitude_drifts_rad: Vec::new(),
        noise: NoiseLevels {
            image_sigma_mm: options.image_sigma_mm * options.noise_scale.image,
            gnss_sigma_m: options.gnss_sigma_m.map(|s| s * options.noise_scale.gnss),
            ins_sigma,
            ground_sigma_m: options
                .ground_sigma_m
                .map(|s| s * options.noise_scale.ground),
        },
        ins_sigma_rad: ins_sigma.map(|s| s * gon),
        blunder_count: options.blunders,
        blunder_um: options.blunder_um,
    };
    let header = Header {
        installation: options.installation.clone(),
        flight_id: format!("block-{ns}x{ni}-s{seed}"),
        day: options.day.clone(),
        angle_unit: AngleUnit::Gon,
        camera_id: options.camera.id().to_string(),
        sigma_image_mm: options.image_sigma_mm,
        sigma_position_m: options.gnss_sigma_m,
        sigma_attitude: options.ins_sigma_gon,
        sigma_ground_m: options.ground_sigma_m,
        adjustment: AdjustmentDocument {
            self_calibration: Some(Vec::new()),
            position_offsets: Some(if offsets {
                GroupMode::Block
            } else {
                GroupMode::None
            }),
            boresight: Some(BoresightMode::Estimate),
            ..AdjustmentDocument::default()
        },
    };
    assemble(
        header, &io, &exposures, points, &planting, candidates, &mut rng,
    )
}

/// GCPs on a near-square grid over the block, inset by a quarter footprint from its edges
/// (corners, edge midpoints and centre for nine).
fn control_layout(
    count: usize,
    x: (f64, f64),
    y: (f64, f64),
    foot_x: f64,
    foot_y: f64,
) -> Vec<(f64, f64)> {
    if count == 0 {
        return Vec::new();
    }
    let cols = (count as f64).sqrt().ceil() as usize;
    let rows = count.div_ceil(cols);
    let (x0, x1) = (x.0 + 0.75 * foot_x, x.1 - 0.75 * foot_x);
    let (y0, y1) = (y.0 + 0.75 * foot_y, y.1 - 0.75 * foot_y);
    let at = |lo: f64, hi: f64, k: usize, n: usize| {
        if n <= 1 {
            0.5 * (lo + hi)
        } else {
            lo + (hi - lo) * k as f64 / (n - 1) as f64
        }
    };
    (0..count)
        .map(|k| (at(x0, x1, k % cols, cols), at(y0, y1, k / cols, rows)))
        .collect()
}
