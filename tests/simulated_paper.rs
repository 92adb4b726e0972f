//! The engine on simulated flights with known truth (the seed paper's calibration block).

use dgcal::adjust::{AdjustmentResult, adjust};
use dgcal::flight::{
    AttitudeOffsetMode, FlightDocument, LeverArmMode, parse_flight, validate_document,
};
use dgcal::simulate::{GnssInsNoise, PaperOptions, SimulatedFlight, StripDirection, paper_days};

fn fixed_noise() -> PaperOptions {
    // GNSS/INS noise equal to the documents' a priori sigmas, so σ0 should be ≈ 1.
    PaperOptions {
        gnss_ins_noise: GnssInsNoise::Fixed {
            position_m: [0.1; 3],
            attitude_gon: [0.005; 3],
        },
        ..Default::default()
    }
}

fn day(options: &PaperOptions, index: usize, seed: u64) -> SimulatedFlight {
    paper_days(options, index + 1, seed).pop().unwrap()
}

fn run(doc: &FlightDocument) -> AdjustmentResult {
    let f = validate_document(doc, &Default::default()).expect("valid simulated document");
    adjust(&f).unwrap_or_else(|e| panic!("{}: {e}", doc.flight_id))
}

fn gon(v: f64) -> f64 {
    v
}

#[test]
fn a_simulated_paper_day_recovers_the_truth_within_its_sigma() {
    let options = PaperOptions {
        check_points: 5,
        ..fixed_noise()
    };
    let sim = day(&options, 5, 11);
    let r = run(&sim.document);
    // Converged by the solver's own criterion, with nothing left out or doubted.
    assert!(r.converged, "{}", r.convergence.reason);
    assert!(
        r.convergence.measured < r.convergence.threshold,
        "{:?}",
        r.convergence
    );
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    assert!(r.sigma0 > 0.8 && r.sigma0 < 1.25, "σ0 = {}", r.sigma0);
    let b = r.boresight.as_ref().unwrap();
    for (est, truth, name) in [
        (&b.omega, sim.truth.boresight[0], "ω"),
        (&b.phi, sim.truth.boresight[1], "φ"),
        (&b.kappa, sim.truth.boresight[2], "κ"),
    ] {
        let z = (est.value - gon(truth)) / est.sigma;
        assert!(
            z.abs() < 3.0,
            "{name}: {} vs {truth} (σ {}, z {z:.2})",
            est.value,
            est.sigma
        );
        assert!(
            est.sigma > 0.0005 && est.sigma < 0.01,
            "{name}: σ {} gon",
            est.sigma
        );
    }
    let c0_true = sim
        .truth
        .position_offsets
        .iter()
        .find(|g| g.group == "block")
        .map_or(0.0, |g| g.value[2]);
    let c0 = r.position_offsets[0].c0.as_ref().unwrap();
    assert!(
        ((c0.value - c0_true) / c0.sigma).abs() < 3.0,
        "c0 {} vs {c0_true} σ {}",
        c0.value,
        c0.sigma
    );
    // Check points: integrated differences consistent with their predicted σ.
    let cp = &r.check_points.integrated;
    assert_eq!(cp.points.len(), 5);
    for p in &cp.points {
        let op = r.object_points.iter().find(|o| o.id == p.id).unwrap();
        for a in 0..3 {
            assert!(
                (p.d_m[a] / op.sigma_m[a]).abs() < 4.0,
                "{} axis {a}: {} m vs σ {}",
                p.id,
                p.d_m[a],
                op.sigma_m[a]
            );
        }
    }
    // Direct georeferencing with the boresight alone carries the GNSS offset into the heights.
    let dg = r.check_points.direct_georeferencing.rms_m.unwrap();
    assert!(
        dg[2] > 0.5 * c0_true.abs(),
        "DG Z RMS {} with c0 {c0_true}",
        dg[2]
    );
    assert!(r.eo_differences.available, "{:?}", r.eo_differences.reason);
    // Film deformation of ~10 µm recovered in size.
    let max = r.self_calibration.deformation_grid.max_um;
    assert!(max > 3.0 && max < 30.0, "deformation {max} µm");
}

#[test]
fn monte_carlo_bias_and_sigma_match_the_empirical_scatter() {
    let options = PaperOptions {
        deformation_um: 0.0,
        ..fixed_noise()
    };
    let n = 40;
    let mut errors = vec![Vec::new(); 4];
    let mut sigmas = vec![Vec::new(); 4];
    for seed in 0..n {
        let sim = day(&options, 5, 1000 + seed);
        let mut doc = sim.document.clone();
        doc.adjustment.as_mut().unwrap().self_calibration = Some(vec![]);
        let r = run(&doc);
        let b = r.boresight.as_ref().unwrap();
        let c0_true = sim
            .truth
            .position_offsets
            .iter()
            .find(|g| g.group == "block")
            .map_or(0.0, |g| g.value[2]);
        let c0 = r.position_offsets[0].c0.clone().unwrap();
        for (k, (est, truth)) in [
            (b.omega.value, sim.truth.boresight[0]),
            (b.phi.value, sim.truth.boresight[1]),
            (b.kappa.value, sim.truth.boresight[2]),
            (c0.value, c0_true),
        ]
        .into_iter()
        .enumerate()
        {
            errors[k].push(est - truth);
        }
        sigmas[0].push(b.omega.sigma);
        sigmas[1].push(b.phi.sigma);
        sigmas[2].push(b.kappa.sigma);
        sigmas[3].push(c0.sigma);
    }
    for (k, name) in ["ω", "φ", "κ", "c0"].iter().enumerate() {
        let m = errors[k].iter().sum::<f64>() / n as f64;
        let std = (errors[k].iter().map(|e| (e - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        let predicted = sigmas[k].iter().sum::<f64>() / n as f64;
        let ratio = std / predicted;
        assert!(
            m.abs() < 3.0 * predicted / (n as f64).sqrt(),
            "{name}: bias {m} vs σ {predicted}"
        );
        assert!(
            (0.8..=1.25).contains(&ratio),
            "{name}: empirical STD {std} / predicted σ {predicted} = {ratio}"
        );
    }
}

#[test]
fn planted_50_micrometre_blunders_are_found_by_snooping() {
    let options = PaperOptions {
        blunders: 3,
        blunder_um: 50.0,
        tie_points_per_image: 12,
        ..fixed_noise()
    };
    let sim = day(&options, 1, 5);
    let mut doc = sim.document.clone();
    doc.adjustment.as_mut().unwrap().snooping = Some(true);
    let r = run(&doc);
    assert_eq!(sim.truth.blunders.len(), 3);
    for b in &sim.truth.blunders {
        // A ground point's rays are well separated and the blunder is located in its image. On a
        // tie point of 2–3 rays the along-base residuals are almost perfectly correlated: the test
        // finds the point but cannot tell which ray is wrong (the rest is absorbed by the point).
        let ground = doc.ground_points.iter().any(|g| g.id == b.point);
        assert!(
            r.flagged_observations.iter().any(|f| f.group == "image"
                && f.point.as_deref() == Some(b.point.as_str())
                && f.removed
                && (f.exposure.as_deref() == Some(b.exposure.as_str()) || !ground)),
            "blunder {}/{} not found; flagged {:?}",
            b.exposure,
            b.point,
            r.flagged_observations
        );
    }
    assert!(
        r.flagged_observations.len() <= 5,
        "{:?}",
        r.flagged_observations
    );
    assert!(r.sigma0 < 1.25, "σ0 after snooping {}", r.sigma0);
}

#[test]
fn the_feb_18_kappa_jump_is_estimated_as_strip_offsets() {
    let sim = day(&fixed_noise(), 3, 3);
    let mut doc = sim.document.clone();
    doc.adjustment.as_mut().unwrap().attitude_offsets = Some(AttitudeOffsetMode::Strip);
    let r = run(&doc);
    assert_eq!(r.attitude_offsets.len(), 2);
    for g in &r.attitude_offsets {
        let w0 = g.w0.as_ref().unwrap();
        let truth = sim.truth.attitude_strip_offset(&g.group)[2];
        assert!(truth.abs() > 0.01, "the simulator plants the jump");
        assert!(
            ((w0.value - truth) / w0.sigma).abs() < 3.0,
            "strip {}: w0 {} vs {truth}",
            g.group,
            w0.value
        );
        assert!(w0.significant);
    }
}

#[test]
fn strip_all_with_opposite_strips_is_refused_by_name() {
    let sim = day(&fixed_noise(), 0, 1);
    let mut doc = sim.document.clone();
    doc.adjustment.as_mut().unwrap().attitude_offsets = Some(AttitudeOffsetMode::StripAll);
    let f = validate_document(&doc, &Default::default()).unwrap();
    let e = adjust(&f).unwrap_err();
    assert_eq!(e.pointer(), Some("/adjustment/attitude_offsets"), "{e}");
    assert!(e.to_string().contains("strip_all"));
}

#[test]
fn a_lever_arm_on_a_single_heading_is_refused_as_undetermined() {
    let options = PaperOptions {
        strips: vec![StripDirection::East],
        ..fixed_noise()
    };
    let sim = day(&options, 0, 2);
    let mut doc = sim.document.clone();
    doc.adjustment.as_mut().unwrap().lever_arm = Some(LeverArmMode::Estimate);
    let f = validate_document(&doc, &Default::default()).unwrap();
    let e = adjust(&f).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("lever_arm") || text.contains("block."),
        "{text}"
    );
}

#[test]
fn documents_round_trip_through_json() {
    let sim = day(&fixed_noise(), 2, 9);
    let bytes = serde_json::to_vec(&sim.document).unwrap();
    let f = parse_flight(&bytes, &Default::default()).unwrap();
    assert_eq!(f.exposures.len(), 14);
}

#[test]
fn variance_components_tell_what_the_gnss_really_delivered() {
    // GNSS noise drawn at twice the a priori sigma: its variance factor must say so, the image
    // group's must stay near 1.
    let options = PaperOptions {
        noise_scale: dgcal::simulate::NoiseScale {
            gnss: 2.0,
            ..Default::default()
        },
        ..fixed_noise()
    };
    let mut factors = Vec::new();
    for seed in 0..6 {
        let sim = day(&options, 5, 300 + seed);
        let mut doc = sim.document.clone();
        doc.adjustment.as_mut().unwrap().variance_components = Some(true);
        let r = run(&doc);
        let f = |g: &str| {
            r.variance_components
                .iter()
                .find(|v| v.group == g)
                .unwrap()
                .factor
                .expect("a factor for every group with redundancy")
        };
        factors.push((f("gnss_position"), f("image")));
    }
    let gnss = factors.iter().map(|f| f.0).sum::<f64>() / factors.len() as f64;
    let image = factors.iter().map(|f| f.1).sum::<f64>() / factors.len() as f64;
    assert!(
        (1.6..2.4).contains(&gnss),
        "GNSS factor {gnss} ({factors:?})"
    );
    assert!((0.85..1.15).contains(&image), "image factor {image}");
}
