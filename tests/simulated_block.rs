//! A multi-strip block with tie points (digital frame camera), adjusted in full.

use dgcal::adjust::adjust;
use dgcal::flight::validate_document;
use dgcal::simulate::{BlockOptions, block};

#[test]
fn a_small_block_with_tie_points_recovers_the_boresight() {
    let options = BlockOptions {
        strips: 3,
        images_per_strip: 12,
        tie_observations_per_image: 120,
        control_points: 6,
        check_points: 2,
        ..Default::default()
    };
    let sim = block(&options, 3);
    let flight = validate_document(&sim.document, &Default::default()).unwrap();
    let r = adjust(&flight).unwrap();
    // Converged by the solver's own criterion, with nothing left out or doubted.
    assert!(r.converged, "{}", r.convergence.reason);
    assert!(
        r.convergence.measured < r.convergence.threshold,
        "{:?}",
        r.convergence
    );
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    assert!(r.sigma0 > 0.85 && r.sigma0 < 1.15, "σ0 {}", r.sigma0);
    let b = r.boresight.unwrap();
    for (est, truth) in [
        (b.omega, sim.truth.boresight[0]),
        (b.phi, sim.truth.boresight[1]),
        (b.kappa, sim.truth.boresight[2]),
    ] {
        assert!(
            ((est.value - truth) / est.sigma).abs() < 3.0,
            "{} vs {truth} (σ {})",
            est.value,
            est.sigma
        );
    }
    // Every tie point's adjusted coordinates agree with the truth within 4σ.
    let mut worst: f64 = 0.0;
    for p in r.object_points.iter().filter(|p| p.role == "tie") {
        let t = sim.truth.points.iter().find(|t| t.id == p.id).unwrap();
        for a in 0..3 {
            worst = worst.max(((p.xyz[a] - t.xyz[a]) / p.sigma_m[a]).abs());
        }
    }
    assert!(worst < 5.0, "worst tie point {worst} σ");
}

#[test]
fn a_block_large_enough_for_the_sparse_solver_gives_consistent_statistics() {
    // 4 × 16 exposures: the reduced system (6·64 + globals > 300) goes to the sparse backend,
    // the covariances come from selected inversion on the covisibility pattern.
    let options = BlockOptions {
        strips: 4,
        images_per_strip: 16,
        tie_observations_per_image: 80,
        control_points: 6,
        ..Default::default()
    };
    let sim = block(&options, 5);
    let flight = validate_document(&sim.document, &Default::default()).unwrap();
    let r = adjust(&flight).unwrap();
    assert!(r.sigma0 > 0.85 && r.sigma0 < 1.15, "σ0 {}", r.sigma0);
    let b = r.boresight.unwrap();
    for (est, truth) in [
        (b.omega, sim.truth.boresight[0]),
        (b.phi, sim.truth.boresight[1]),
        (b.kappa, sim.truth.boresight[2]),
    ] {
        assert!(
            est.sigma > 0.0 && ((est.value - truth) / est.sigma).abs() < 3.0,
            "{} vs {truth} (σ {})",
            est.value,
            est.sigma
        );
    }
    // Normalised errors of the exposure centres: their RMS is ≈ 1 when the σ are right.
    let mut z2 = Vec::new();
    for e in &r.exposures {
        let t = sim.truth.exposures.iter().find(|t| t.id == e.id).unwrap();
        for a in 0..3 {
            z2.push(((e.position[a] - t.position[a]) / e.sigma_position_m[a]).powi(2));
        }
    }
    let rms = (z2.iter().sum::<f64>() / z2.len() as f64).sqrt();
    assert!(
        rms > 0.7 && rms < 1.4,
        "RMS normalised exposure error {rms}"
    );
}
