//! Every figure the engine reports, against the simulation's truth or a hand computation: held
//! parameters, GNSS/INS/control w-tests with their group, snooping's limits, elimination of a
//! planted zero, EO differences, a planted lever arm and a planted Brown deformation.

use dgcal::adjust::result::SelfCalibrationParameter;
use dgcal::adjust::{AdjustmentResult, adjust};
use dgcal::flight::{
    BoresightMode, FlightDocument, GroupMode, LeverArmMode, PointRole, SelfCalibrationSpec,
    validate_document,
};
use dgcal::simulate::plant::{plant_brown, plant_lever_arm};
use dgcal::simulate::{GnssInsNoise, PaperOptions, SimulatedFlight, paper_days};

fn fixed_noise() -> PaperOptions {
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
    let f = validate_document(doc, &Default::default()).expect("valid document");
    adjust(&f).unwrap_or_else(|e| panic!("{}: {e}", doc.flight_id))
}

/// The correlation between two named calibration parameters in the result's matrix.
fn correlation(r: &AdjustmentResult, a: &str, b: &str) -> f64 {
    let cc = &r.calibration_correlation;
    let at = |n: &str| {
        cc.names
            .iter()
            .position(|x| x == n)
            .unwrap_or_else(|| panic!("{n} in {:?}", cc.names))
    };
    cc.matrix[at(a)][at(b)]
}

/// A request for Brown's parameters `names` only.
fn brown_subset<'a>(names: impl IntoIterator<Item = &'a str>) -> Option<Vec<SelfCalibrationSpec>> {
    Some(vec![SelfCalibrationSpec::Subset {
        set: "brown".into(),
        parameters: names.into_iter().map(str::to_string).collect(),
    }])
}

/// Brown's estimated `name` in the result.
fn brown_estimate<'r>(r: &'r AdjustmentResult, name: &str) -> &'r SelfCalibrationParameter {
    r.self_calibration
        .parameters
        .iter()
        .find(|p| p.set == "brown" && p.name == name)
        .unwrap_or_else(|| panic!("{name} not estimated"))
}

#[test]
fn a_held_boresight_is_reported_with_sigma_zero_and_held() {
    let sim = day(&fixed_noise(), 0, 31);
    let mut doc = sim.document.clone();
    let a = doc.adjustment.as_mut().unwrap();
    a.boresight = Some(BoresightMode::None);
    a.boresight_value = Some(sim.truth.boresight);
    let r = run(&doc);
    let b = r
        .boresight
        .as_ref()
        .expect("the held boresight is reported");
    assert!(b.held);
    for (e, truth) in [&b.omega, &b.phi, &b.kappa].iter().zip(sim.truth.boresight) {
        assert_eq!(e.sigma, 0.0);
        assert!((e.value - truth).abs() < 1e-12, "{} vs {truth}", e.value);
    }
    assert!(
        !r.calibration_correlation
            .names
            .iter()
            .any(|n| n.starts_with("boresight"))
    );
    // Estimated, the same day is not held.
    assert!(!run(&sim.document).boresight.unwrap().held);
}

#[test]
fn a_planted_lever_arm_is_recovered_within_its_sigma_and_its_z_is_held() {
    let mut sim = day(&fixed_noise(), 0, 32);
    let lever = [0.8, -0.6, 0.0];
    plant_lever_arm(&mut sim, lever);
    let mut doc = sim.document.clone();
    doc.adjustment.as_mut().unwrap().lever_arm = Some(LeverArmMode::Estimate);
    let r = run(&doc);
    let l = r.lever_arm.as_ref().expect("lever arm reported");
    for a in 0..2 {
        let e = &l.body_m[a];
        assert!(!e.held);
        assert!(
            ((e.value - lever[a]) / e.sigma).abs() < 3.0,
            "axis {a}: {} ± {} vs {}",
            e.value,
            e.sigma,
            lever[a]
        );
        assert!(e.sigma < 0.3, "axis {a}: σ {}", e.sigma);
        assert!(e.significant);
    }
    // Beside a vertical offset the vertical lever arm is held, and says so.
    assert!(l.body_m[2].held && l.body_m[2].sigma == 0.0);
    // The reported correlations are the calibration correlation matrix's entries of each
    // lever-arm axis with the offset of the same axis (z held: none, reported as 0).
    let c = l.correlation_with_offsets.expect("offsets are estimated");
    for (axis, (lever, offset)) in [("lever_arm.x", "block.a0"), ("lever_arm.y", "block.b0")]
        .into_iter()
        .enumerate()
    {
        let m = correlation(&r, lever, offset);
        assert!(m.is_finite() && m.abs() < 0.999, "{lever}–{offset}: {m}");
        assert!(
            (c[axis] - m).abs() < 1e-12,
            "axis {axis}: {} vs {m}",
            c[axis]
        );
    }
    assert_eq!(c[2], 0.0);
    assert!(
        !r.calibration_correlation
            .names
            .iter()
            .any(|n| n == "lever_arm.z")
    );
    // Without the lever arm in the model, the planted one shows as a wrong fit.
    let plain = run(&sim.document);
    assert!(plain.sigma0 > r.sigma0, "{} vs {}", plain.sigma0, r.sigma0);
}

#[test]
fn a_gnss_blunder_is_flagged_with_its_group_exposure_and_component() {
    let sim = day(&fixed_noise(), 1, 33);
    let mut doc = sim.document.clone();
    let id = doc.exposures[4].id.clone();
    doc.exposures[4].position.as_mut().unwrap()[2] += 1.5;
    let r = run(&doc);
    let f = r
        .flagged_observations
        .iter()
        .find(|f| f.group == "gnss_position")
        .unwrap_or_else(|| panic!("{:?}", r.flagged_observations));
    assert_eq!(f.exposure.as_deref(), Some(id.as_str()));
    assert_eq!(f.component.as_deref(), Some("z"));
    assert!(f.point.is_none() && !f.removed);
    assert!(f.normalized_residual.abs() > 3.29);
    assert!(
        run(&sim.document)
            .flagged_observations
            .iter()
            .all(|f| f.group != "gnss_position"),
        "the clean day flags no GNSS position"
    );
}

#[test]
fn a_control_point_blunder_is_flagged_as_control() {
    let sim = day(&fixed_noise(), 1, 34);
    let mut doc = sim.document.clone();
    let g = doc
        .ground_points
        .iter_mut()
        .find(|g| g.role == PointRole::Control)
        .unwrap();
    g.xyz[0] += 0.3;
    let id = g.id.clone();
    let r = run(&doc);
    let f = r
        .flagged_observations
        .iter()
        .find(|f| f.group == "control")
        .unwrap_or_else(|| panic!("{:?}", r.flagged_observations));
    assert_eq!(f.point.as_deref(), Some(id.as_str()));
    assert_eq!(f.component.as_deref(), Some("x"));
    assert!(f.exposure.is_none());
}

#[test]
fn an_ins_blunder_is_flagged_as_ins_attitude() {
    let sim = day(&fixed_noise(), 1, 35);
    let mut doc = sim.document.clone();
    let id = doc.exposures[9].id.clone();
    doc.exposures[9].attitude.as_mut().unwrap()[2] += 0.06;
    let r = run(&doc);
    let f = r
        .flagged_observations
        .iter()
        .find(|f| f.group == "ins_attitude")
        .unwrap_or_else(|| panic!("{:?}", r.flagged_observations));
    assert_eq!(f.exposure.as_deref(), Some(id.as_str()));
    assert_eq!(f.component.as_deref(), Some("kappa"));
}

#[test]
fn snooping_reports_reaching_its_limit() {
    let options = PaperOptions {
        blunders: 70,
        blunder_um: 60.0,
        tie_points_per_image: 16,
        ..fixed_noise()
    };
    let sim = day(&options, 2, 36);
    let mut doc = sim.document.clone();
    doc.adjustment.as_mut().unwrap().snooping = Some(true);
    let r = run(&doc);
    let removed = r.flagged_observations.iter().filter(|f| f.removed).count();
    assert_eq!(removed, 50, "{:?}", r.flagged_observations);
    let w = r
        .warnings
        .iter()
        .find(|w| w.kind == "snooping_limit")
        .unwrap_or_else(|| panic!("{:?}", r.warnings));
    assert!(w.message.contains("50"), "{}", w.message);
}

#[test]
fn a_snooping_removal_that_would_break_the_geometry_is_skipped() {
    let options = PaperOptions {
        tie_points_per_image: 6,
        ..fixed_noise()
    };
    let sim = day(&options, 3, 37);
    let mut doc = sim.document.clone();
    // Exposure 2 keeps its GNSS position but loses its attitude and all but 3 observations:
    // it is oriented, but removing any of the 3 would leave it undetermined.
    let id = doc.exposures[2].id.clone();
    doc.exposures[2].attitude = None;
    let control: Vec<String> = doc
        .ground_points
        .iter()
        .filter(|g| g.role == PointRole::Control)
        .map(|g| g.id.clone())
        .collect();
    let mut n = 0;
    doc.observations.retain(|o| {
        if o.exposure != id {
            return true;
        }
        // Three control points: their rays are well separated, a blunder shows in its own w.
        n += usize::from(control.iter().any(|c| *c == o.point));
        control.iter().any(|c| *c == o.point) && n <= 3
    });
    assert_eq!(n.min(3), 3, "exposure {id} sees three control points");
    let o = doc
        .observations
        .iter_mut()
        .find(|o| o.exposure == id)
        .unwrap();
    o.xy_mm[0] += 0.08;
    doc.adjustment.as_mut().unwrap().snooping = Some(true);
    let r = run(&doc);
    let w = r
        .warnings
        .iter()
        .find(|w| w.kind == "snooping_skipped")
        .unwrap_or_else(|| panic!("{:?} {:?}", r.warnings, r.flagged_observations));
    assert!(w.ids.contains(&id), "{w:?}");
    assert!(
        r.flagged_observations
            .iter()
            .any(|f| f.exposure.as_deref() == Some(id.as_str()) && !f.removed)
    );
    assert!(r.exposures.iter().any(|e| e.id == id));
}

#[test]
fn eliminate_insignificant_drops_the_planted_zero_offsets_and_keeps_c0() {
    let mut options = fixed_noise();
    options.deformation_um = 0.0;
    // A day whose planted horizontal offsets are zero (the simulator plants them on half).
    let sim = (0..40)
        .map(|seed| day(&options, 0, 400 + seed))
        .find(|s| {
            let v = s.truth.position_offsets[0].value;
            v[0] == 0.0 && v[1] == 0.0
        })
        .expect("a day without horizontal offsets");
    let truth = sim.truth.position_offsets[0].value;
    let mut doc = sim.document.clone();
    let a = doc.adjustment.as_mut().unwrap();
    a.eliminate_insignificant = Some(true);
    a.self_calibration = Some(Vec::new());
    a.position_offsets = Some(GroupMode::Block);
    let r = run(&doc);
    let g = &r.position_offsets[0];
    let c0 = g.c0.as_ref().unwrap();
    assert!(!c0.eliminated && c0.significant);
    assert!(((c0.value - truth[2]) / c0.sigma).abs() < 3.0);
    let a0 = g.a0.as_ref().unwrap();
    let b0 = g.b0.as_ref().unwrap();
    assert!(a0.eliminated || b0.eliminated, "{a0:?} {b0:?}");
    for e in [a0, b0] {
        if e.eliminated {
            assert_eq!(e.value, 0.0);
            assert!(e.t.abs() < 2.2, "eliminated at t = {}", e.t);
        }
    }
}

#[test]
fn eo_differences_match_the_simulated_gnss_ins_errors() {
    // The control-only AT's own error must be small against the 0.06 m tolerance: with the
    // paper's GCP rays alone its projection centres are off by h·σ_angle ≈ 0.3 m horizontally.
    let mut options = fixed_noise();
    options.tie_points_per_image = 20;
    options.image_sigma_mm = 0.001;
    let sim = day(&options, 4, 38);
    let r = run(&sim.document);
    let eo = &r.eo_differences;
    assert!(eo.available);
    assert_eq!(
        eo.reference.as_deref(),
        Some("control_only_self_calibration")
    );
    let mut sq = [0.0; 3];
    let mut att: Vec<[(f64, f64); 3]> = Vec::new();
    for (x, (doc, truth)) in eo
        .exposures
        .iter()
        .zip(sim.document.exposures.iter().zip(&sim.truth.exposures))
    {
        assert_eq!(x.id, truth.id);
        let d = x.position_m.unwrap();
        let observed = doc.position.unwrap();
        for a in 0..3 {
            // X̃0 − X0_AT against X̃0 − X0_true: the control-only AT's own error remains.
            let expected = observed[a] - truth.position[a];
            sq[a] += (d[a] - expected).powi(2);
        }
        // Table 3: (ω̃, φ̃, κ̃) − the AT's body attitude against (ω̃, φ̃, κ̃) − the true body
        // attitude (gon, the document's unit).
        let (da, observed) = (x.attitude.unwrap(), doc.attitude.unwrap());
        att.push([0, 1, 2].map(|a| (da[a], observed[a] - truth.attitude[a])));
    }
    let n = eo.exposures.len() as f64;
    for (a, s) in sq.iter().enumerate() {
        let rms = (s / n).sqrt();
        assert!(rms < 0.06, "axis {a}: rms(reported − truth) {rms} m");
    }
    for a in 0..3 {
        // Both centred: the boresight estimate absorbs the planted noise's mean over the 14
        // exposures, common to every difference; what remains is the control-only AT's own
        // attitude error, which with the paper's GCP rays and these ties is ~0.002 gon (its
        // 0.06 m of position error over h = 1700 m), the same share of the planted 0.005 gon as
        // the position check allows of the planted 0.1 m. The reported mean is ~0: the boresight
        // was taken out (a planted boresight left in would move it by its whole size).
        let mean = |k: usize| {
            att.iter()
                .map(|d| if k == 0 { d[a].0 } else { d[a].1 })
                .sum::<f64>()
                / n
        };
        let (m_rep, m_exp) = (mean(0), mean(1));
        let centred = |d: &[(f64, f64); 3]| (d[a].0 - m_rep) - (d[a].1 - m_exp);
        let rms = (att.iter().map(|d| centred(d).powi(2)).sum::<f64>() / n).sqrt();
        let noise = (att.iter().map(|d| (d[a].1 - m_exp).powi(2)).sum::<f64>() / n).sqrt();
        assert!(
            rms < 0.6 * noise && noise > 0.002,
            "angle {a}: rms(reported − truth) {rms} gon against the planted {noise} gon"
        );
        assert!(
            m_rep.abs() < 0.5 * noise,
            "angle {a}: mean difference {m_rep} gon"
        );
    }
    // The block STD is that of the planted GNSS noise (0.1 m) plus the offsets' spread (none).
    let std = eo.block.as_ref().unwrap().position_std_m.unwrap();
    assert!(std.iter().all(|s| (0.04..0.2).contains(s)), "{std:?}");
}

#[test]
fn a_planted_brown_deformation_is_recovered() {
    let mut options = fixed_noise();
    options.deformation_um = 0.0;
    options.tie_points_per_image = 12;
    let mut sim = day(&options, 2, 39);
    // About 33 µm radial at the format's corner (r ≈ 160 mm): with σ(k1) ≈ 1e-9 on this
    // block, t ≈ 8.
    let k1 = -8.0e-9;
    plant_brown(&mut sim, &[("k1", k1)]);
    let mut doc = sim.document.clone();
    doc.adjustment.as_mut().unwrap().self_calibration = brown_subset(["k1"]);
    let r = run(&doc);
    let p = &r.self_calibration.parameters[0];
    assert_eq!((p.set.as_str(), p.name.as_str()), ("brown", "k1"));
    assert!(p.significant, "{p:?}");
    assert!(((p.value - k1) / p.sigma).abs() < 3.0, "{p:?}");
    assert!(r.self_calibration.deformation_grid.max_um > 5.0);
}

#[test]
fn an_adjustment_stopped_by_its_iteration_limit_says_so() {
    let sim = day(&fixed_noise(), 0, 40);
    let mut doc = sim.document.clone();
    doc.adjustment.as_mut().unwrap().max_iterations = Some(1);
    let r = run(&doc);
    assert!(!r.converged);
    assert_eq!(r.iterations, 1);
    assert!(
        r.convergence.reason.contains("iteration limit"),
        "{}",
        r.convergence.reason
    );
    assert!(r.convergence.measured >= r.convergence.threshold);
    assert!(
        r.warnings.iter().any(|w| w.kind == "not_converged"),
        "{:?}",
        r.warnings
    );
    // The same day run to convergence.
    assert!(run(&sim.document).converged);
}

#[test]
fn a_planted_brown_set_is_recovered_term_by_term() {
    // Radial, decentring and affinity planted together (each a few µm to tens of µm at the
    // corner) and estimated together with many tie points: every term within 3σ of what was
    // planted, the large ones significant. Δc and the principal point stay out: on a flat block
    // flown at one height they trade against the GNSS offsets.
    let mut options = fixed_noise();
    options.deformation_um = 0.0;
    options.tie_points_per_image = 30;
    let mut sim = day(&options, 2, 41);
    let planted = [
        ("k1", -8.0e-9),
        ("p1", 4.0e-6),
        ("p2", -3.0e-6),
        ("b1", 5.0e-5),
        ("b2", -4.0e-5),
    ];
    plant_brown(&mut sim, &planted);
    let mut doc = sim.document.clone();
    doc.adjustment.as_mut().unwrap().self_calibration = brown_subset(planted.map(|(n, _)| n));
    let r = run(&doc);
    for (name, value) in planted {
        let p = brown_estimate(&r, name);
        assert!(
            ((p.value - value) / p.sigma).abs() < 3.0,
            "{name}: {p:?} vs {value}"
        );
        assert!(p.significant, "{name}: {p:?}");
    }
}

#[test]
fn a_planted_focal_length_and_principal_point_error_is_recovered_against_unbiased_gnss() {
    // Δc and the principal point are what a flat block flown at one height determines only
    // through the GNSS positions: with no GNSS offset planted or estimated, the heights fix
    // the image scale (Δc) and the horizontal positions the principal point, beside the
    // boresight. Planted at a few σ and recovered within 3σ.
    let mut options = fixed_noise();
    options.deformation_um = 0.0;
    options.position_offsets = false;
    options.tie_points_per_image = 30;
    let mut sim = day(&options, 3, 42);
    let planted = [("dc", 0.03), ("dx0", 0.04), ("dy0", -0.03)];
    plant_brown(&mut sim, &planted);
    let mut doc = sim.document.clone();
    let a = doc.adjustment.as_mut().unwrap();
    a.position_offsets = Some(GroupMode::None);
    a.position_drift = Some(GroupMode::None);
    a.self_calibration = brown_subset(planted.map(|(n, _)| n));
    let r = run(&doc);
    for (name, value) in planted {
        let p = brown_estimate(&r, name);
        assert!(
            ((p.value - value) / p.sigma).abs() < 3.0,
            "{name}: {p:?} vs {value}"
        );
        assert!(p.sigma < value.abs() / 2.0, "{name}: {p:?}");
    }
    // The boresight absorbs none of the principal point: it stays at its truth.
    let b = r.boresight.as_ref().unwrap();
    for (e, truth) in [&b.omega, &b.phi, &b.kappa].iter().zip(sim.truth.boresight) {
        assert!(
            ((e.value - truth) / e.sigma).abs() < 3.0,
            "{} ± {} vs {truth}",
            e.value,
            e.sigma
        );
    }
}

#[test]
fn with_strip_offsets_the_lever_arm_reports_its_strongest_correlation_over_the_groups() {
    // Strip offsets beside a lever arm are separable only where a strip turns: regroup the
    // paper day so that strip "A" holds every eastbound exposure and the first westbound one
    // (opposite headings within it), strip "B" the other westbound ones. Each lever-arm axis
    // then reports, of its correlations with A's and B's same-axis offsets, the one of largest
    // magnitude — as the calibration correlation matrix has them.
    let mut sim = day(&fixed_noise(), 0, 35);
    plant_lever_arm(&mut sim, [0.8, -0.6, 0.0]);
    let mut doc = sim.document.clone();
    let first = doc.exposures[0].strip.clone();
    let mut moved_one = false;
    for e in &mut doc.exposures {
        e.strip = if e.strip == first {
            "A".into()
        } else if !moved_one {
            moved_one = true;
            "A".into()
        } else {
            "B".into()
        };
    }
    let a = doc.adjustment.as_mut().unwrap();
    a.lever_arm = Some(LeverArmMode::Estimate);
    a.position_offsets = Some(GroupMode::Strip);
    a.attitude_offsets = None;
    let r = run(&doc);
    let l = r.lever_arm.as_ref().expect("lever arm reported");
    let c = l.correlation_with_offsets.expect("offsets are estimated");
    for (axis, (lever, offset)) in [("lever_arm.x", "a0"), ("lever_arm.y", "b0")]
        .into_iter()
        .enumerate()
    {
        let per_group: Vec<f64> = ["A", "B"]
            .iter()
            .map(|g| correlation(&r, lever, &format!("{g}.{offset}")))
            .collect();
        let strongest = if per_group[0].abs() >= per_group[1].abs() {
            per_group[0]
        } else {
            per_group[1]
        };
        assert!(
            (c[axis] - strongest).abs() < 1e-12,
            "axis {axis}: {} vs {per_group:?}",
            c[axis]
        );
        // The groups differ, so reading group A only would be caught (here B is the stronger:
        // −0.73 against 0.77 for x).
        assert!(
            (per_group[0].abs() - per_group[1].abs()).abs() > 1e-3,
            "{per_group:?}"
        );
    }
}
