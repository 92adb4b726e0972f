//! Scenario-level tests: documents parse, truth reproduces the observations, the paper's
//! configuration and statistics are what the paper says, blocks are big and well formed.

use std::collections::HashMap;

use nalgebra::Vector3;

use super::projection::{project, rotation};
use super::*;
use crate::flight::{FlightDocument, parse_flight};

pub(super) fn parses(doc: &FlightDocument) {
    let bytes = serde_json::to_vec(doc).expect("serialise");
    if let Err(e) = parse_flight(&bytes, &Default::default()) {
        panic!("{} does not parse: {e:?}", doc.flight_id);
    }
}

fn std_pop(v: &[f64]) -> f64 {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
}

/// Re-projects every observation from the truth: the residual must be pure image noise (or a
/// planted blunder), so a noiseless flight reproduces its coordinates exactly.
pub(super) fn max_reprojection_error_mm(flight: &SimulatedFlight) -> f64 {
    let truth = &flight.truth;
    let unit = truth.angle_unit.to_rad();
    let mut io = flight.document.camera.clone();
    let mut interior = CameraModel::RmkTop30.interior_orientation();
    interior.focal_length_mm = io.focal_length_mm;
    interior.format_mm = io.format_mm;
    interior.ebner_b_mm = io.ebner_b_mm.take().unwrap_or(truth.ebner_b_mm);
    for p in &truth.self_calibration {
        let k: usize = p.name[1..].parse().unwrap();
        interior.ebner[k - 1] = p.value;
    }
    let delta = rotation(truth.boresight.map(|a| a * unit));
    let exposures: HashMap<&str, _> = truth.exposures.iter().map(|e| (e.id.as_str(), e)).collect();
    let points: HashMap<&str, _> = truth.points.iter().map(|p| (p.id.as_str(), p)).collect();
    let mut worst: f64 = 0.0;
    for o in &flight.document.observations {
        let e = exposures[o.exposure.as_str()];
        let p = points[o.point.as_str()];
        let r = rotation(e.attitude.map(|a| a * unit)) * delta;
        let xy = project(
            &interior,
            &Vector3::from(e.position),
            &r,
            &Vector3::from(p.xyz),
        )
        .unwrap();
        let blunder = truth
            .blunders
            .iter()
            .find(|b| b.exposure == o.exposure && b.point == o.point);
        let (bx, by) = blunder.map_or((0.0, 0.0), |b| (b.dx_mm, b.dy_mm));
        worst = worst
            .max((o.xy_mm[0] - bx - xy[0]).abs())
            .max((o.xy_mm[1] - by - xy[1]).abs());
    }
    worst
}

#[test]
fn paper_day_has_the_papers_configuration() {
    let flights = paper_days(&PaperOptions::default(), 8, 42);
    assert_eq!(flights.len(), 8);
    let dates: Vec<&str> = flights.iter().map(|f| f.document.day.as_str()).collect();
    assert_eq!(dates, PAPER_DAYS.iter().map(|d| d.day).collect::<Vec<_>>());
    for (k, f) in flights.iter().enumerate() {
        let doc = &f.document;
        parses(doc);
        assert_eq!(doc.flight_id, format!("{}-cal", doc.day));
        assert_eq!(doc.exposures.len(), 14);
        assert_eq!(
            doc.ground_points
                .iter()
                .filter(|g| g.role == crate::flight::PointRole::Control)
                .count(),
            21
        );
        assert_eq!(f.truth.boresight, PAPER_DAYS[k].boresight_gon);
        // Two strips flown in opposite directions: κ ≈ 0 and ≈ 200 gon.
        let kappa = |s: &str| {
            doc.exposures
                .iter()
                .filter(|e| e.strip == s)
                .map(|e| e.attitude.unwrap()[2])
                .sum::<f64>()
                / 7.0
        };
        assert!(kappa("1").abs() < 2.0 && (kappa("2") - 200.0).abs() < 2.0);
        // Image scale 1:5500: flying height 1677.5 m above the ≈ 25 m field.
        let z = f.truth.exposures[0].position[2];
        assert!((z - 25.0 - 1677.5).abs() < 15.0, "{z}");
        let c0 = f.truth.position_offsets[0].value[2];
        assert!((0.12..=0.40).contains(&c0));
        assert!((f.truth.deformation_max_um - 10.0).abs() < 1e-6);
        assert!(f.truth.self_calibration.iter().any(|p| p.name == "b7"));
        assert!(
            doc.observations
                .iter()
                .all(|o| o.xy_mm[0].abs() < 115.0 && o.xy_mm[1].abs() < 115.0)
        );
        assert!(max_reprojection_error_mm(f) < 6.0 * 0.005);
        // The strip-dependent κ offsets exist on 18 February only.
        let jump = f.truth.attitude_strip_offset("1")[2] - f.truth.attitude_strip_offset("2")[2];
        if k == 3 {
            assert!((jump - 2.0 * paper::KAPPA_JUMP_HALF_GON).abs() < 1e-12);
        } else {
            assert_eq!(jump, 0.0);
        }
    }
    // Horizontal offsets on some days, not all.
    let horizontal = flights
        .iter()
        .filter(|f| f.truth.position_offsets[0].value[0] != 0.0)
        .count();
    assert!((1..8).contains(&horizontal), "{horizontal}");
}

#[test]
fn noiseless_paper_day_reproduces_its_observations() {
    let options = PaperOptions {
        noise_scale: NoiseScale::uniform(0.0),
        tie_points_per_image: 30,
        check_points: 4,
        ..Default::default()
    };
    for f in paper_days(&options, 2, 5) {
        parses(&f.document);
        assert!(
            max_reprojection_error_mm(&f) < 1e-9,
            "{}",
            max_reprojection_error_mm(&f)
        );
        assert_eq!(
            f.document
                .ground_points
                .iter()
                .filter(|g| g.role == crate::flight::PointRole::Check)
                .count(),
            4
        );
        // Observed GNSS = truth + offsets exactly, without noise.
        let (e, t) = (&f.document.exposures[3], &f.truth.exposures[3]);
        let off = f.truth.position_offsets[0].value;
        let observed = e.position.unwrap();
        for (k, o) in off.iter().enumerate() {
            assert!((observed[k] - t.position[k] - o).abs() < 1e-9);
        }
        let ties = f
            .truth
            .points
            .iter()
            .filter(|p| p.role == TruthRole::Tie)
            .count();
        assert!(ties > 20, "{ties}");
    }
}

#[test]
fn realised_attitude_noise_matches_table_3() {
    // Pool 20 seeds per day: the STD of (observed − true − planted offset) per axis, which must
    // be tables 2 and 3 (the 18 February κ without its jump: 0.0086 gon).
    let seeds: Vec<Vec<SimulatedFlight>> = (0..20)
        .map(|seed| paper_days(&PaperOptions::default(), 8, seed))
        .collect();
    for (k, row) in PAPER_DAYS.iter().enumerate() {
        let mut residuals: [Vec<f64>; 3] = Default::default();
        let mut positions: [Vec<f64>; 3] = Default::default();
        let mut totals = Vec::new();
        for f in seeds.iter().map(|days| &days[k]) {
            let mut kappas = Vec::new();
            for (e, t) in f.document.exposures.iter().zip(&f.truth.exposures) {
                let off = f.truth.attitude_strip_offset(&e.strip);
                let shift = f.truth.position_offsets[0].value;
                for a in 0..3 {
                    residuals[a].push(e.attitude.unwrap()[a] - t.attitude[a] - off[a]);
                    positions[a].push(e.position.unwrap()[a] - t.position[a] - shift[a]);
                }
                kappas.push(e.attitude.unwrap()[2] - t.attitude[2]);
            }
            totals.push(std_pop(&kappas));
        }
        for a in 0..3 {
            let expected = if k == paper::KAPPA_JUMP_DAY && a == 2 {
                0.0086
            } else {
                row.std_att_gon[a]
            };
            let got = std_pop(&residuals[a]);
            assert!(
                (got / expected - 1.0).abs() < 0.15,
                "day {k} axis {a}: {got} vs {expected}"
            );
            let got = std_pop(&positions[a]);
            assert!(
                (got / row.std_pos_m[a] - 1.0).abs() < 0.15,
                "day {k} position {a}: {got}"
            );
        }
        if k == paper::KAPPA_JUMP_DAY {
            // Jump and noise together give table 3's 0.0226 gon κ STD for the day.
            let rms = (totals.iter().map(|s| s * s).sum::<f64>() / totals.len() as f64).sqrt();
            assert!((rms / 0.0226 - 1.0).abs() < 0.1, "{rms}");
        }
    }
}

#[test]
fn simulation_is_deterministic_by_seed() {
    let options = PaperOptions {
        tie_points_per_image: 20,
        blunders: 2,
        ..Default::default()
    };
    let a = paper_days(&options, 3, 11);
    let b = paper_days(&options, 3, 11);
    assert_eq!(a, b);
    let c = paper_days(&options, 3, 12);
    assert_ne!(a[0].document.observations, c[0].document.observations);
    // Day k does not depend on how many days were asked for.
    assert_eq!(paper_days(&options, 1, 11)[0], a[0]);
    // The control field is the same physical field every day.
    assert_eq!(a[0].document.ground_points, a[2].document.ground_points);
    let small = BlockOptions {
        strips: 2,
        images_per_strip: 6,
        tie_observations_per_image: 50,
        ..Default::default()
    };
    assert_eq!(block(&small, 1), block(&small, 1));
    assert_ne!(
        block(&small, 1).document.observations,
        block(&small, 2).document.observations
    );
}

#[test]
fn blunders_are_planted_where_the_truth_says() {
    let options = PaperOptions {
        noise_scale: NoiseScale::uniform(0.0),
        blunders: 3,
        blunder_um: 50.0,
        ..Default::default()
    };
    let f = paper_days(&options, 1, 9).pop().unwrap();
    assert_eq!(f.truth.blunders.len(), 3);
    let clean = paper_days(
        &PaperOptions {
            blunders: 0,
            ..options
        },
        1,
        9,
    )
    .pop()
    .unwrap();
    let mut moved = 0;
    for (o, c) in f
        .document
        .observations
        .iter()
        .zip(&clean.document.observations)
    {
        let d = [o.xy_mm[0] - c.xy_mm[0], o.xy_mm[1] - c.xy_mm[1]];
        if d != [0.0, 0.0] {
            moved += 1;
            let b = f
                .truth
                .blunders
                .iter()
                .find(|b| b.exposure == o.exposure && b.point == o.point)
                .expect("planted");
            assert!((d[0] - b.dx_mm).abs() < 1e-12 && (d[1] - b.dy_mm).abs() < 1e-12);
            assert!(((b.dx_mm.abs() + b.dy_mm.abs()) - 0.05).abs() < 1e-12);
        }
    }
    assert_eq!(moved, 3);
    assert!(max_reprojection_error_mm(&f) < 1e-9);
}

#[test]
fn other_cameras_and_four_headings_make_valid_flights() {
    use StripDirection::*;
    for camera in [CameraModel::RmkTop15, CameraModel::DigitalFrame] {
        let options = PaperOptions {
            camera,
            strips: vec![East, West, North, South],
            tie_points_per_image: 40,
            position_drift_m_per_s: [0.0, 0.0, 1e-3],
            drift_group: crate::flight::GroupMode::Strip,
            ..Default::default()
        };
        let f = paper_days(&options, 1, 3).pop().unwrap();
        parses(&f.document);
        let [hx, hy] = camera.format_mm().map(|s| 0.5 * s);
        assert!(
            f.document
                .observations
                .iter()
                .all(|o| o.xy_mm[0].abs() < hx && o.xy_mm[1].abs() < hy)
        );
        assert_eq!(f.truth.position_drifts.len(), 4);
        assert!(max_reprojection_error_mm(&f) < 6.0 * 0.005);
    }
}

#[test]
fn drifts_follow_the_conventions_and_noise_never_leaves_the_format() {
    let options = PaperOptions {
        noise_scale: NoiseScale {
            image: 0.0,
            gnss: 0.0,
            ins: 0.0,
            ground: 0.0,
        },
        position_drift_m_per_s: [0.0, 2e-4, -1e-3],
        attitude_drift_gon_per_s: [0.0, 0.0, 1e-5],
        drift_group: crate::flight::GroupMode::Strip,
        ..Default::default()
    };
    let f = paper_days(&options, 1, 8).pop().unwrap();
    let adjustment = f.document.adjustment.as_ref().unwrap();
    assert_eq!(
        adjustment.position_drift,
        Some(crate::flight::GroupMode::Strip)
    );
    let off = f.truth.position_offsets[0].value;
    for (e, t) in f.document.exposures.iter().zip(&f.truth.exposures) {
        let d = f
            .truth
            .position_drifts
            .iter()
            .find(|d| d.group == e.strip)
            .unwrap();
        let a = f
            .truth
            .attitude_drifts
            .iter()
            .find(|d| d.group == e.strip)
            .unwrap();
        let dt = e.time_s - d.t_mean_s;
        let z = e.position.unwrap()[2] - t.position[2];
        assert!((z - off[2] - d.rate_per_s[2] * dt).abs() < 1e-9);
        let k = e.attitude.unwrap()[2] - t.attitude[2];
        assert!((k - a.rate_per_s[2] * dt).abs() < 1e-9);
    }
    // t̄ is each strip's own mean exposure time, so the drift averages out per strip.
    let t1 = &f.truth.position_drifts[0];
    let strip1: Vec<f64> = f
        .truth
        .exposures
        .iter()
        .filter(|e| e.strip == t1.group)
        .map(|e| e.time_s)
        .collect();
    assert!((strip1.iter().sum::<f64>() / strip1.len() as f64 - t1.t_mean_s).abs() < 1e-9);

    let noisy = PaperOptions {
        noise_scale: NoiseScale::uniform(60.0),
        ..Default::default()
    };
    let f = paper_days(&noisy, 1, 8).pop().unwrap();
    parses(&f.document);
    assert!(
        f.document
            .observations
            .iter()
            .all(|o| o.xy_mm[0].abs() <= 115.0 && o.xy_mm[1].abs() <= 115.0)
    );
}
