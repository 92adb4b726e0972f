//! The engine on imperfect production flights: what cannot take part is left out and named in
//! `warnings`, what cannot be determined is refused by name — at ingest already where nothing
//! can be adjusted.

use dgcal::adjust::{AdjustError, AdjustmentResult, adjust, preflight};
use dgcal::flight::{FlightDocument, GroupMode, LeverArmMode, PointRole, validate_document};
use dgcal::simulate::{GnssInsNoise, PaperOptions, SimulatedFlight, paper_days};

fn options() -> PaperOptions {
    PaperOptions {
        gnss_ins_noise: GnssInsNoise::Fixed {
            position_m: [0.1; 3],
            attitude_gon: [0.005; 3],
        },
        check_points: 5,
        tie_points_per_image: 8,
        ..Default::default()
    }
}

fn day(index: usize, seed: u64) -> SimulatedFlight {
    paper_days(&options(), index + 1, seed).pop().unwrap()
}

fn try_run(doc: &FlightDocument) -> Result<AdjustmentResult, AdjustError> {
    adjust(&validate_document(doc, &Default::default()).expect("valid document"))
}

fn run(doc: &FlightDocument) -> AdjustmentResult {
    try_run(doc).unwrap_or_else(|e| panic!("{}: {e}", doc.flight_id))
}

fn warning<'a>(r: &'a AdjustmentResult, kind: &str) -> &'a dgcal::adjust::Warning {
    r.warnings
        .iter()
        .find(|w| w.kind == kind)
        .unwrap_or_else(|| panic!("no {kind} warning in {:?}", r.warnings))
}

/// The document with every observation of `point` but the first removed.
fn keep_one_ray(doc: &mut FlightDocument, point: &str) {
    let mut seen = false;
    doc.observations.retain(|o| {
        if o.point != point {
            return true;
        }
        let keep = !seen;
        seen = true;
        keep
    });
}

/// The id of the first check point of `doc`.
fn first_check_point(doc: &FlightDocument) -> String {
    doc.ground_points
        .iter()
        .find(|g| g.role == PointRole::Check)
        .expect("a check point")
        .id
        .clone()
}

/// The first tie point of `doc` with at least `rays` rays, cut down to its first two; its id.
fn tie_point_cut_to_two_rays(doc: &mut FlightDocument, rays: usize) -> String {
    let controls: Vec<&str> = doc.ground_points.iter().map(|g| g.id.as_str()).collect();
    let tie = doc
        .observations
        .iter()
        .map(|o| o.point.to_string())
        .find(|p| {
            !controls.contains(&p.as_str())
                && doc.observations.iter().filter(|o| o.point == p).count() >= rays
        })
        .unwrap_or_else(|| panic!("no tie point with {rays} rays"));
    let mut kept = 0;
    doc.observations.retain(|o| {
        if o.point != tie {
            return true;
        }
        kept += 1;
        kept <= 2
    });
    tie
}

#[test]
fn a_check_point_seen_in_one_image_is_left_out_with_a_warning() {
    let sim = day(2, 21);
    let mut doc = sim.document.clone();
    let check = first_check_point(&doc);
    keep_one_ray(&mut doc, &check);
    let full = run(&sim.document);
    let r = run(&doc);
    let w = warning(&r, "single_ray_point");
    assert_eq!(w.ids, vec![check.clone()]);
    assert!(w.message.contains(&check), "{}", w.message);
    // Left out entirely: not among the adjusted points or the check points, one observation
    // (two rows) fewer and three unknowns fewer.
    assert!(r.object_points.iter().all(|p| p.id != check));
    assert!(
        r.check_points
            .integrated
            .points
            .iter()
            .all(|p| p.id != check)
    );
    let rays = |r: &AdjustmentResult| r.observations.image_points;
    let full_rays = full
        .object_points
        .iter()
        .find(|p| p.id == check)
        .unwrap()
        .rays;
    assert_eq!(rays(&r), rays(&full) - full_rays);
    assert_eq!(r.redundancy, full.redundancy - 2 * full_rays as i64 + 3);
    assert!(full.warnings.is_empty(), "{:?}", full.warnings);
}

#[test]
fn an_exposure_without_gnss_ins_and_two_observations_is_left_out() {
    let sim = day(1, 22);
    let mut doc = sim.document.clone();
    let id = doc.exposures[3].id.clone();
    doc.exposures[3].position = None;
    doc.exposures[3].attitude = None;
    let mut kept = 0;
    doc.observations.retain(|o| {
        if o.exposure != id {
            return true;
        }
        kept += 1;
        kept <= 2
    });
    let r = run(&doc);
    let w = warning(&r, "under_observed_exposure");
    assert_eq!(w.ids, vec![id.clone()]);
    assert_eq!(r.exposures.len(), doc.exposures.len() - 1);
    assert!(r.exposures.iter().all(|e| e.id != id));
    // The engine's pre-check at ingest says the same, before anything is stored.
    let flight = validate_document(&doc, &Default::default()).unwrap();
    let warnings = preflight(&flight).unwrap();
    assert!(warnings.iter().any(|w| w.kind == "under_observed_exposure"));
}

#[test]
fn a_flight_nothing_of_which_can_be_oriented_is_refused_before_ingest() {
    let sim = day(0, 23);
    let mut doc = sim.document.clone();
    for e in &mut doc.exposures {
        e.position = None;
        e.attitude = None;
    }
    let ids: Vec<String> = doc.exposures.iter().map(|e| e.id.clone()).collect();
    let mut per: std::collections::HashMap<String, usize> = Default::default();
    doc.observations.retain(|o| {
        let n = per.entry(o.exposure.to_string()).or_default();
        *n += 1;
        *n <= 2
    });
    // At most two rays per exposure are left: no exposure can be resected.
    for i in &ids {
        let kept = doc.observations.iter().filter(|o| o.exposure == i).count();
        assert!(kept <= 2, "{i}: {kept} observations left");
    }
    doc.adjustment.as_mut().unwrap().boresight = Some(dgcal::flight::BoresightMode::None);
    let flight = validate_document(&doc, &Default::default()).unwrap();
    let e = preflight(&flight).unwrap_err();
    assert!(e.pointer().is_some(), "{e}");
    assert!(e.to_string().contains("nothing is left"), "{e}");
    assert_eq!(adjust(&flight).unwrap_err(), e);
}

#[test]
fn a_lever_arm_with_strip_offsets_is_refused_by_name() {
    let sim = day(0, 24);
    let mut doc = sim.document.clone();
    let a = doc.adjustment.as_mut().unwrap();
    a.lever_arm = Some(LeverArmMode::Estimate);
    a.position_offsets = Some(GroupMode::Strip);
    let flight = validate_document(&doc, &Default::default()).unwrap();
    let e = preflight(&flight).unwrap_err();
    assert_eq!(e.pointer(), Some("/adjustment/lever_arm"), "{e}");
    match &e {
        AdjustError::Undetermined { parameters, .. } => {
            assert!(
                parameters.contains(&"lever_arm.x".to_string()),
                "{parameters:?}"
            );
            assert!(
                parameters.iter().any(|p| p.ends_with(".a0")),
                "{parameters:?}"
            );
        }
        other => panic!("{other}"),
    }
    assert_eq!(adjust(&flight).unwrap_err(), e);
}

#[test]
fn a_drift_over_milliseconds_of_flight_is_refused_by_name_and_over_minutes_is_estimated() {
    let sim = day(0, 25);
    let mut doc = sim.document.clone();
    let a = doc.adjustment.as_mut().unwrap();
    a.position_offsets = Some(GroupMode::Block);
    a.position_drift = Some(GroupMode::Block);
    // The same day adjusts with a block drift over its real time stamps …
    let r = run(&doc);
    let span = {
        let t: Vec<f64> = doc.exposures.iter().map(|e| e.time_s).collect();
        t.iter().cloned().fold(f64::MIN, f64::max) - t.iter().cloned().fold(f64::MAX, f64::min)
    };
    assert!(span > 10.0, "span {span}");
    let a1 = r.position_offsets[0].a1.as_ref().expect("block drift a1");
    assert!(a1.sigma.is_finite() && a1.sigma < 0.1, "{a1:?}");
    // … and is refused once its time stamps are compressed to milliseconds (hours read as
    // seconds would do the same): the rank test sees nothing there, the σ would be metres
    // per second.
    let t0 = doc.exposures[0].time_s;
    for e in &mut doc.exposures {
        e.time_s = t0 + (e.time_s - t0) * 2e-5;
    }
    let flight = validate_document(&doc, &Default::default()).unwrap();
    let e = preflight(&flight).unwrap_err();
    assert_eq!(e.pointer(), Some("/adjustment/position_drift"), "{e}");
    match &e {
        AdjustError::Undetermined {
            parameters,
            message,
            ..
        } => {
            assert_eq!(parameters, &["block.a1", "block.b1", "block.c1"]);
            assert!(message.contains("s of flight"), "{message}");
        }
        other => panic!("{other}"),
    }
    assert_eq!(adjust(&flight).unwrap_err(), e);
}

#[test]
fn a_tie_point_left_with_one_ray_by_snooping_is_dropped_with_a_warning() {
    // A tie point cut down to two rays and given a 60 µm y-parallax blunder: its two y
    // residuals fail the w-test, snooping removes one of them, and the one ray left determines
    // nothing — the point goes with it, named in a warning.
    let sim = day(0, 23);
    let mut doc = sim.document.clone();
    let tie = tie_point_cut_to_two_rays(&mut doc, 3);
    let first = doc
        .observations
        .iter()
        .position(|o| o.point == tie)
        .unwrap();
    doc.observations[first].xy_mm[1] += 0.060;
    doc.adjustment.get_or_insert_with(Default::default).snooping = Some(true);
    let r = run(&doc);
    let w = warning(&r, "single_ray_point");
    assert_eq!(w.ids, vec![tie.clone()], "{:?}", r.warnings);
    assert!(w.message.contains("data snooping"), "{}", w.message);
    assert!(r.object_points.iter().all(|p| p.id != tie));
    assert!(
        r.flagged_observations
            .iter()
            .any(|f| f.point.as_deref() == Some(tie.as_str()) && f.removed),
        "{:?}",
        r.flagged_observations
    );
}

#[test]
fn the_direct_georeferencing_check_leaves_out_what_snooping_removed() {
    // A 100 µm blunder on one ray of a check point, and data snooping on: the DG check (forward
    // intersection with the day's calibration, the paper's section 4.3) is that of the document
    // without the ray snooping removed — the ray count says so, the differences agree — and
    // visibly not that of all rays. (Snooping need not remove the blundered ray itself: on a
    // point of four rays the largest w can fall on another one.)
    let sim = day(1, 24);
    let mut doc = sim.document.clone();
    let check = first_check_point(&doc);
    let i = doc
        .observations
        .iter()
        .position(|o| o.point == check)
        .unwrap();
    doc.observations[i].xy_mm[0] += 0.100;
    let mut snooped = doc.clone();
    snooped
        .adjustment
        .get_or_insert_with(Default::default)
        .snooping = Some(true);
    let dg = |r: &AdjustmentResult| {
        r.check_points
            .direct_georeferencing
            .points
            .iter()
            .find(|p| p.id == check)
            .cloned()
            .unwrap()
    };
    let s = run(&snooped);
    let removed: Vec<_> = s
        .flagged_observations
        .iter()
        .filter(|f| f.removed && f.group == "image")
        .map(|f| (f.exposure.clone().unwrap(), f.point.clone().unwrap()))
        .collect();
    assert!(
        removed.iter().any(|(_, p)| p == &check),
        "{:?}",
        s.flagged_observations
    );
    let mut without = doc.clone();
    without
        .observations
        .retain(|o| !removed.contains(&(o.exposure.to_string(), o.point.to_string())));
    let (a, b, all) = (dg(&s), dg(&run(&without)), dg(&run(&doc)));
    assert_eq!(a.rays, b.rays);
    assert_eq!(a.rays + 1, all.rays);
    let gap = |x: &[f64; 3], y: &[f64; 3]| (0..3).map(|k| (x[k] - y[k]).abs()).fold(0.0, f64::max);
    assert!(gap(&a.d_m, &b.d_m) < 1e-3, "{:?} vs {:?}", a.d_m, b.d_m);
    assert!(gap(&a.d_m, &all.d_m) > 0.05, "{:?} vs {:?}", a.d_m, all.d_m);
}

#[test]
fn a_tie_point_whose_rays_meet_behind_the_cameras_is_dropped_with_a_warning() {
    // A mismatched tie point: its two measurements swapped between the images, so the
    // x-parallax is reversed and the rays meet above the aircraft — a mirror solution. It is
    // left out whole and named; the adjustment is that of the flight without it.
    let sim = day(0, 25);
    let mut doc = sim.document.clone();
    let tie = tie_point_cut_to_two_rays(&mut doc, 2);
    let rays: Vec<usize> = (0..doc.observations.len())
        .filter(|&i| doc.observations[i].point == tie)
        .collect();
    let (a, b) = (
        doc.observations[rays[0]].xy_mm,
        doc.observations[rays[1]].xy_mm,
    );
    doc.observations[rays[0]].xy_mm = b;
    doc.observations[rays[1]].xy_mm = a;
    let mut without = doc.clone();
    without.observations.retain(|o| o.point != tie);
    let r = run(&doc);
    let w = warning(&r, "point_behind_camera");
    assert_eq!(w.ids, vec![tie.clone()], "{:?}", r.warnings);
    assert!(r.object_points.iter().all(|p| p.id != tie));
    let clean = run(&without);
    assert_eq!(r.redundancy, clean.redundancy);
    assert!(
        (r.sigma0 / clean.sigma0 - 1.0).abs() < 1e-6,
        "{} vs {}",
        r.sigma0,
        clean.sigma0
    );
}

#[test]
fn leaving_out_every_exposure_with_an_ins_attitude_refuses_the_boresight_by_name() {
    // Strip 1 keeps its GNSS positions and loses its INS attitudes; strip 2 keeps its INS
    // attitudes, loses its positions and keeps two image observations per exposure: those are
    // left out (under-observed, not fully oriented), and no INS attitude remains to determine
    // the boresight. Refused at ingest, naming the three angles.
    let sim = day(0, 26);
    let mut doc = sim.document.clone();
    let strips: Vec<String> = doc.exposures.iter().map(|e| e.strip.clone()).collect();
    let first = strips[0].clone();
    let mut second = Vec::new();
    for e in &mut doc.exposures {
        if e.strip == first {
            e.attitude = None;
        } else {
            e.position = None;
            second.push(e.id.clone());
        }
    }
    assert!(!second.is_empty());
    let mut per: std::collections::HashMap<String, usize> = Default::default();
    doc.observations.retain(|o| {
        if !second.iter().any(|s| *s == o.exposure) {
            return true;
        }
        let n = per.entry(o.exposure.to_string()).or_default();
        *n += 1;
        *n <= 2
    });
    let flight = validate_document(&doc, &Default::default()).unwrap();
    let e = preflight(&flight).unwrap_err();
    assert_eq!(e.pointer(), Some("/adjustment/boresight"), "{e}");
    match &e {
        AdjustError::Undetermined { parameters, .. } => assert_eq!(
            parameters,
            &["boresight.omega", "boresight.phi", "boresight.kappa"]
        ),
        other => panic!("{other}"),
    }
    assert_eq!(adjust(&flight).unwrap_err(), e);
    // With the boresight held, the rest adjusts, the left-out exposures named.
    doc.adjustment
        .get_or_insert_with(Default::default)
        .boresight = Some(dgcal::flight::BoresightMode::None);
    let r = run(&doc);
    let w = warning(&r, "under_observed_exposure");
    let mut named = w.ids.clone();
    named.sort();
    second.sort();
    assert_eq!(named, second);
}
