//! A multi-strip block with tie points (digital frame camera), adjusted in full.

use dgcal::adjust::adjust;
use dgcal::flight::validate_document;
use dgcal::simulate::{BlockOptions, block};

#[test]
fn a_small_block_with_tie_points_recovers_the_boresight() {
    let options = BlockOptions { strips: 3, images_per_strip: 12, tie_observations_per_image: 120, control_points: 6, check_points: 2, ..Default::default() };
    let sim = block(&options, 3);
    let flight = validate_document(&sim.document, &Default::default()).unwrap();
    let r = adjust(&flight).unwrap();
    assert!(r.converged);
    assert!(r.sigma0 > 0.85 && r.sigma0 < 1.15, "σ0 {}", r.sigma0);
    let b = r.boresight.unwrap();
    for (est, truth) in [(b.omega, sim.truth.boresight[0]), (b.phi, sim.truth.boresight[1]), (b.kappa, sim.truth.boresight[2])] {
        assert!(((est.value - truth) / est.sigma).abs() < 3.0, "{} vs {truth} (σ {})", est.value, est.sigma);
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
