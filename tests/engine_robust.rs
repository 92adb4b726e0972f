//! Robust re-weighting (`robust: huber`, issue 10) on simulated paper days with many planted
//! blunders: the blunders are the observations it down-weights, the boresight comes back within
//! its σ of the truth where plain least squares is pulled off, and a clean day is left as it is.

use dgcal::adjust::{AdjustmentResult, adjust};
use dgcal::flight::{FlightDocument, RobustMethod, validate_document};
use dgcal::simulate::{GnssInsNoise, PaperOptions, SimulatedFlight, paper_days};

fn day(blunders: usize, seed: u64) -> SimulatedFlight {
    let options = PaperOptions {
        gnss_ins_noise: GnssInsNoise::Fixed {
            position_m: [0.1; 3],
            attitude_gon: [0.005; 3],
        },
        tie_points_per_image: 15,
        blunders,
        blunder_um: 60.0,
        ..Default::default()
    };
    paper_days(&options, 1, seed).pop().unwrap()
}

fn run(doc: &FlightDocument, robust: RobustMethod) -> AdjustmentResult {
    let mut doc = doc.clone();
    doc.adjustment.as_mut().unwrap().robust = Some(robust);
    let f = validate_document(&doc, &Default::default()).expect("valid document");
    adjust(&f).unwrap_or_else(|e| panic!("{e}"))
}

/// Largest |estimate − truth| / σ over the three boresight angles.
fn boresight_error(r: &AdjustmentResult, sim: &SimulatedFlight) -> f64 {
    let b = r.boresight.as_ref().unwrap();
    [&b.omega, &b.phi, &b.kappa]
        .iter()
        .zip(sim.truth.boresight)
        .map(|(e, t)| ((e.value - t) / e.sigma).abs())
        .fold(0.0, f64::max)
}

/// Largest |a − b| / σ_b over the three boresight angles.
fn boresight_difference(a: &AdjustmentResult, b: &AdjustmentResult) -> f64 {
    let (a, b) = (a.boresight.as_ref().unwrap(), b.boresight.as_ref().unwrap());
    [(&a.omega, &b.omega), (&a.phi, &b.phi), (&a.kappa, &b.kappa)]
        .iter()
        .map(|(x, y)| ((x.value - y.value) / y.sigma).abs())
        .fold(0.0, f64::max)
}

#[test]
fn huber_finds_the_blunders_and_keeps_the_boresight() {
    // 25 blunders among about 300 image observations: 8 %, more than snooping's one at a
    // time handles well.
    let sim = day(25, 61);
    assert_eq!(sim.truth.blunders.len(), 25);
    let n = sim.document.observations.len();
    assert!(n > 250, "{n} observations");
    let plain = run(&sim.document, RobustMethod::None);
    let robust = run(&sim.document, RobustMethod::Huber);
    let report = robust.robust.as_ref().expect("the robust report");
    assert_eq!(report.method, "huber");
    assert!(report.converged && report.passes > 0, "{report:?}");
    assert!(plain.robust.is_none());

    // The listed observations are the planted blunders (60 µm = 12σ).
    let planted: Vec<(String, String)> = sim
        .truth
        .blunders
        .iter()
        .map(|b| (b.exposure.clone(), b.point.clone()))
        .collect();
    let listed: Vec<(String, String)> = report
        .observations
        .iter()
        .map(|o| (o.exposure.clone(), o.point.clone()))
        .collect();
    let found = planted.iter().filter(|p| listed.contains(p)).count();
    assert!(found >= 22, "{found} of 25 blunders listed: {listed:?}");
    let false_alarms = listed.iter().filter(|l| !planted.contains(l)).count();
    assert!(
        false_alarms <= 4,
        "{false_alarms} clean observations listed"
    );
    for o in &report.observations {
        assert!(o.weight < 0.5 && (o.weight * o.standardised_residual - 2.0).abs() < 1e-9);
    }
    assert!(
        robust
            .warnings
            .iter()
            .any(|w| w.kind == "robust_downweighted"),
        "{:?}",
        robust.warnings
    );

    // The oracle: the same day with the planted blunders taken out. Huber comes close to it,
    // plain least squares is pulled away from it and its σ0 inflated.
    let mut clean = sim.document.clone();
    clean
        .observations
        .retain(|o| !planted.contains(&(o.exposure.to_string(), o.point.to_string())));
    let oracle = run(&clean, RobustMethod::None);
    let (d_plain, d_robust) = (
        boresight_difference(&plain, &oracle),
        boresight_difference(&robust, &oracle),
    );
    assert!(
        d_robust < 0.5 && d_robust < d_plain / 2.0,
        "robust {d_robust:.3}σ, plain {d_plain:.3}σ from the oracle"
    );
    assert!(boresight_error(&robust, &sim) < 3.0);
    // Huber does not reject: each blunder still adds k·v̄ to vᵀPv, so σ0 stays above 1 —
    // lower than plain least squares' all the same.
    assert!(plain.sigma0 > 1.5, "plain σ0 {}", plain.sigma0);
    assert!(robust.sigma0 < plain.sigma0, "robust σ0 {}", robust.sigma0);

    // Robust first, then snooping removes what Huber pointed at: σ0 as the clean day's.
    let mut doc = sim.document.clone();
    doc.adjustment.as_mut().unwrap().snooping = Some(true);
    let both = run(&doc, RobustMethod::Huber);
    let removed = both
        .flagged_observations
        .iter()
        .filter(|f| f.removed)
        .count();
    assert!(removed >= 22, "{removed} removed");
    assert!(
        (both.sigma0 - oracle.sigma0).abs() < 0.15,
        "σ0 {} vs the oracle's {}",
        both.sigma0,
        oracle.sigma0
    );
}

#[test]
fn a_clean_day_is_left_as_least_squares_has_it() {
    let sim = day(0, 62);
    let plain = run(&sim.document, RobustMethod::None);
    let robust = run(&sim.document, RobustMethod::Huber);
    let report = robust.robust.as_ref().unwrap();
    // About 5 % of clean components lie beyond 2σ; none far beyond.
    assert!(report.observations.is_empty(), "{:?}", report.observations);
    assert!(report.downweighted < sim.document.observations.len() / 5);
    let (p, r) = (plain.boresight.unwrap(), robust.boresight.unwrap());
    for (a, b) in [(&p.omega, &r.omega), (&p.phi, &r.phi), (&p.kappa, &r.kappa)] {
        assert!(
            ((a.value - b.value) / a.sigma).abs() < 0.3,
            "{} vs {} (σ {})",
            a.value,
            b.value,
            a.sigma
        );
    }
}
