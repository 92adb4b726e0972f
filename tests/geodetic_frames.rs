//! Geodetic frames (issue 8; conventions.md, "Geodetic frames"): conversions against PROJ's
//! own command-line tools, one simulated day written in four frames, the regression guard
//! against treating a map grid as Cartesian, round trips and refusals.

use dgcal::adjust::{AdjustmentResult, adjust};
use dgcal::flight::{
    AttitudeConvention, FlightDefaults, FlightDocument, FrameDocument, HeightKind,
    validate_document,
};
use dgcal::geodesy::frame::{meridian_convergence, meridian_convergence_at};
use dgcal::geodesy::{Crs, Ellipsoid, Geodetic};
use dgcal::simulate::{
    GeodeticOutput, GnssInsNoise, NoiseScale, PaperOptions, paper_days, write_in_frame,
};

/// (lon°, lat°) → (E, N) as printed by PROJ 9.1.1's
/// `echo "lat lon 0" | cs2cs -f "%.6f" EPSG:4258 EPSG:25832` (ETRS89 / UTM 32N) and
/// `… EPSG:4171 EPSG:2154` (RGF93 / Lambert-93).
const PROJECTED: &[(&str, f64, f64, f64, f64)] = &[
    // 3° east of the UTM 32 central meridian at 50° N.
    ("EPSG:25832", 12.0, 50.0, 714984.236737, 5542944.018526),
    ("EPSG:25832", 9.0, 48.0, 500000.000000, 5316300.224329),
    ("EPSG:25832", 7.5, 53.5, 400504.549507, 5928940.793459),
    // Outside the zone's 6°–12° E (ETRS89/UTM 32N is used for all of Germany to 15° E).
    ("EPSG:25832", 13.8, 47.2, 863526.303483, 5238575.186463),
    // Lambert-93: its origin, Paris, Strasbourg, the Pyrenees.
    ("EPSG:2154", 3.0, 46.5, 700000.000000, 6600000.000000),
    ("EPSG:2154", 2.35, 48.85, 652301.564831, 6861302.725900),
    ("EPSG:2154", 7.75, 48.58, 1050163.943557, 6841622.715488),
    ("EPSG:2154", -1.2, 43.3, 359156.802553, 6253603.968757),
];

/// (lon°, lat°, h) → ECEF, from `echo "lat lon h" | cs2cs -f "%.6f" EPSG:4937 EPSG:4936`.
const GEOCENTRIC: &[(f64, f64, f64, [f64; 3])] = &[
    (
        12.0,
        50.0,
        1700.0,
        [4019166.264962, 854300.162061, 4864091.313146],
    ),
    (
        3.0,
        46.5,
        250.5,
        [4392317.267368, 230191.593889, 4603862.104814],
    ),
];

/// Meridian convergence from `echo "lon lat" | proj -V <projection>` ("Convergence", degrees,
/// positive where true north lies west of grid north); conventions.md's γ (true east → grid
/// east, counter-clockwise) is its negative.
const CONVERGENCE: &[(&str, f64, f64, f64)] = &[
    ("EPSG:25832", 12.0, 50.0, 2.29900844),
    ("EPSG:2154", 7.75, 48.58, 3.44663688),
];

#[test]
fn projections_match_cs2cs_to_the_millimetre() {
    for &(def, lon, lat, e, n) in PROJECTED {
        let crs = Crs::new(def).unwrap();
        let [x, y] = crs
            .from_lon_lat(lon.to_radians(), lat.to_radians())
            .unwrap();
        assert!(
            (x - e).abs() < 1e-3 && (y - n).abs() < 1e-3,
            "{def} {lon} {lat}: {x} {y}"
        );
        let (l, p) = crs.to_lon_lat([e, n]).unwrap();
        assert!(
            (l - lon.to_radians()).abs() < 1e-9,
            "{def}: λ {}",
            l.to_degrees()
        );
        assert!(
            (p - lat.to_radians()).abs() < 1e-9,
            "{def}: φ {}",
            p.to_degrees()
        );
    }
}

#[test]
fn geocentric_coordinates_match_cs2cs() {
    let crs = Crs::new("EPSG:4937").unwrap();
    let ell = crs.ellipsoid();
    assert_eq!(ell, Ellipsoid::GRS80);
    for &(lon, lat, h, xyz) in GEOCENTRIC {
        let p = ell.to_ecef(Geodetic {
            lon: lon.to_radians(),
            lat: lat.to_radians(),
            h,
        });
        for k in 0..3 {
            assert!((p[k] - xyz[k]).abs() < 1e-3, "{lon} {lat}: {p}");
        }
    }
}

#[test]
fn meridian_convergence_matches_proj() {
    for &(def, lon, lat, c) in CONVERGENCE {
        let crs = Crs::new(def).unwrap();
        let gamma = meridian_convergence(&crs, lon.to_radians(), lat.to_radians()).unwrap();
        assert!(
            (gamma + c.to_radians()).abs() < 1e-9,
            "{def}: γ {}° against PROJ's {c}°",
            gamma.to_degrees()
        );
        // From grid coordinates already at hand: the same angle.
        let xy = crs
            .from_lon_lat(lon.to_radians(), lat.to_radians())
            .unwrap();
        let at = meridian_convergence_at(&crs, lat.to_radians(), xy).unwrap();
        assert_eq!(at, gamma, "{def}");
    }
}

#[test]
fn unknown_and_unusable_crss_are_refused() {
    assert!(Crs::new("EPSG:999999").is_err());
    assert!(Crs::new("not a crs").is_err());
    // A vertical CRS has no ellipsoid to put a block on.
    assert!(Crs::new("EPSG:5714").is_err());
    // A PROJ string is a CRS once +type=crs is implied.
    let crs = Crs::new("+proj=utm +zone=32 +ellps=GRS80 +units=m +no_defs").unwrap();
    let [x, _] = crs
        .from_lon_lat(12f64.to_radians(), 50f64.to_radians())
        .unwrap();
    assert!((x - 714984.236737).abs() < 1e-3);
}

// ---------------------------------------------------------------------------------------------
// One simulated day in four frames.

fn paper_day(seed: u64) -> FlightDocument {
    let options = PaperOptions {
        gnss_ins_noise: GnssInsNoise::Fixed {
            position_m: [0.1; 3],
            attitude_gon: [0.005; 3],
        },
        kappa_jump: false,
        ..Default::default()
    };
    paper_days(&options, 1, seed).pop().unwrap().document
}

fn run(doc: &FlightDocument) -> AdjustmentResult {
    let f = validate_document(doc, &FlightDefaults::default())
        .unwrap_or_else(|e| panic!("{}: {e}", doc.flight_id));
    adjust(&f).unwrap_or_else(|e| panic!("{}: {e}", doc.flight_id))
}

fn written(
    doc: &FlightDocument,
    crs: &str,
    attitude: AttitudeConvention,
    n: Option<f64>,
) -> FlightDocument {
    write_in_frame(
        doc,
        &GeodeticOutput {
            crs: crs.into(),
            site_lat_deg: 50.0,
            site_lon_deg: 12.0,
            attitude,
            geoid_undulation_m: n,
        },
    )
    .unwrap()
}

fn boresight(r: &AdjustmentResult) -> [(f64, f64); 3] {
    let b = r.boresight.as_ref().unwrap();
    [b.omega, b.phi, b.kappa].map(|e| (e.value, e.sigma))
}

#[test]
fn one_day_in_four_frames_gives_one_boresight() {
    let local = paper_day(3);
    let reference = boresight(&run(&local));
    let frames = [
        (
            "UTM 32N, ellipsoidal, rph",
            written(&local, "EPSG:25832", AttitudeConvention::Rph, None),
        ),
        (
            "UTM 32N, orthometric, grid ω φ κ",
            written(
                &local,
                "EPSG:25832",
                AttitudeConvention::OpkGrid,
                Some(47.1),
            ),
        ),
        (
            "ETRS89 geographic, local ω φ κ",
            written(&local, "EPSG:4937", AttitudeConvention::OpkLocal, None),
        ),
    ];
    for (name, doc) in &frames {
        // The numbers really changed: UTM eastings near 714 984 m, longitudes near 12°.
        let p = doc.exposures[0].position.unwrap();
        assert!(p[0] > 10.0 && (p[0] - local.exposures[0].position.unwrap()[0]).abs() > 1.0);
        let r = run(doc);
        let frame = r.frame.as_ref().expect("frame reported");
        assert!(
            (frame.origin.lat_deg - 50.0).abs() < 0.01,
            "{name}: {frame:?}"
        );
        for (k, ((v, s), (v0, s0))) in boresight(&r).iter().zip(&reference).enumerate() {
            assert!(
                (v - v0).abs() < 0.05 * s0,
                "{name}, angle {k}: {v} against {v0} (σ {s0}, {:.3} σ)",
                (v - v0) / s0
            );
            assert!((s / s0 - 1.0).abs() < 0.01, "{name}: σ {s} against {s0}");
        }
    }
}

#[test]
fn a_map_grid_taken_as_cartesian_moves_kappa_by_over_100_sigma() {
    let local = paper_day(5);
    let reference = boresight(&run(&local));
    // UTM coordinates with the angles to true north (opk_local), posted without `frame`.
    let mut naive = written(&local, "EPSG:25832", AttitudeConvention::OpkLocal, None);
    naive.frame = None;
    let wrong = boresight(&run(&naive));
    let z = (wrong[2].0 - reference[2].0) / reference[2].1;
    assert!(z.abs() > 100.0, "κ moved by only {z:.1} σ");
    // With its frame the same document is right again.
    let mut framed = naive.clone();
    framed.frame = Some(FrameDocument {
        crs: "EPSG:25832".into(),
        heights: None,
        geoid_undulation_m: None,
        attitude: Some(AttitudeConvention::OpkLocal),
        imu_to_camera: None,
    });
    let right = boresight(&run(&framed));
    assert!((right[2].0 - reference[2].0).abs() < 0.05 * reference[2].1);
}

#[test]
fn results_convert_back_to_the_input_where_the_adjustment_does_not_move_them() {
    // Nearly noise-free, GNSS and control held by huge weights: the adjusted positions are
    // the observed ones (less the estimated GNSS offset for the exposures).
    let options = PaperOptions {
        noise_scale: NoiseScale::uniform(0.001),
        position_offsets: false,
        kappa_jump: false,
        ..Default::default()
    };
    let local = paper_days(&options, 1, 7).pop().unwrap().document;
    let mut doc = written(&local, "EPSG:25832", AttitudeConvention::Rph, Some(47.1));
    for e in &mut doc.exposures {
        e.sigma_position_m = Some([1e-4; 3]);
    }
    for g in &mut doc.ground_points {
        if g.sigma_m.is_some() {
            g.sigma_m = Some([1e-4; 3]);
        }
    }
    let r = run(&doc);
    // No offsets planted: the estimated ones vanish (and are along L, so they are checked
    // here rather than carried into the CRS comparison).
    let o = r.position_offsets.first().map_or([0.0; 3], |g| {
        [g.a0.as_ref(), g.b0.as_ref(), g.c0.as_ref()].map(|e| e.map_or(0.0, |e| e.value))
    });
    assert!(o.iter().all(|v| v.abs() < 1e-3), "offset {o:?}");
    for (e, input) in r.exposures.iter().zip(&doc.exposures) {
        let back = e.position_crs.unwrap();
        let observed = input.position.unwrap();
        for k in 0..3 {
            assert!(
                (back[k] + o[k] - observed[k]).abs() < 1e-3,
                "exposure {}: {back:?} + {o:?} against {observed:?}",
                e.id
            );
        }
    }
    for g in doc.ground_points.iter().filter(|g| g.sigma_m.is_some()) {
        let p = r.object_points.iter().find(|p| p.id == g.id).unwrap();
        let back = p.xyz_crs.unwrap();
        for k in 0..3 {
            assert!(
                (back[k] - g.xyz[k]).abs() < 1e-3,
                "{}: {back:?} against {:?}",
                g.id,
                g.xyz
            );
        }
    }
}

#[test]
fn without_frame_the_result_has_no_frame_fields() {
    let doc = paper_day(2);
    let r = run(&doc);
    let json = serde_json::to_value(&r).unwrap();
    assert!(json.get("frame").is_none());
    assert!(json["exposures"][0].get("position_crs").is_none());
    assert!(json["object_points"][0].get("xyz_crs").is_none());
}

// ---------------------------------------------------------------------------------------------
// Refusals, each by pointer.

fn refusal(doc: &FlightDocument) -> (String, String) {
    let e = validate_document(doc, &FlightDefaults::default()).expect_err("must be refused");
    (e.pointer().to_string(), e.message().to_string())
}

#[test]
fn bad_frames_are_refused_by_pointer() {
    let good = written(&paper_day(1), "EPSG:25832", AttitudeConvention::Rph, None);
    validate_document(&good, &FlightDefaults::default()).unwrap();

    let mut d = good.clone();
    d.frame.as_mut().unwrap().crs = "EPSG:999999".into();
    assert_eq!(refusal(&d).0, "/frame/crs");

    let mut d = good.clone();
    d.frame.as_mut().unwrap().heights = Some(HeightKind::Orthometric);
    assert_eq!(refusal(&d).0, "/frame/geoid_undulation_m");

    let mut d = good.clone();
    d.frame.as_mut().unwrap().imu_to_camera =
        Some([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]);
    let (pointer, message) = refusal(&d);
    assert_eq!(pointer, "/frame/imu_to_camera", "{message}");

    let mut d = good.clone();
    d.frame.as_mut().unwrap().imu_to_camera =
        Some([[2.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]);
    assert_eq!(refusal(&d).0, "/frame/imu_to_camera");

    // Geographic coordinates with latitude and longitude swapped.
    let mut d = written(
        &paper_day(1),
        "EPSG:4937",
        AttitudeConvention::OpkLocal,
        None,
    );
    for e in &mut d.exposures {
        let p = e.position.as_mut().unwrap();
        // [lat, lon + 90]: what a swap looks like once the latitude passes the pole.
        p.swap(0, 1);
        p[1] += 90.0;
    }
    let (pointer, message) = refusal(&d);
    assert_eq!(pointer, "/exposures/0/position", "{message}");
    assert!(message.contains("latitude"), "{message}");

    // A coordinate far outside the CRS's area of use.
    let mut d = good.clone();
    d.ground_points[2].xyz[1] -= 3.0e6;
    assert_eq!(refusal(&d).0, "/ground_points/2/xyz");

    // opk_grid with a geographic CRS has no grid to refer to.
    let mut d = written(
        &paper_day(1),
        "EPSG:4937",
        AttitudeConvention::OpkLocal,
        None,
    );
    d.frame.as_mut().unwrap().attitude = Some(AttitudeConvention::OpkGrid);
    assert_eq!(refusal(&d).0, "/frame/attitude");
}

#[test]
fn an_installation_default_frame_applies_where_the_document_has_none() {
    let framed = written(&paper_day(4), "EPSG:25832", AttitudeConvention::Rph, None);
    let mut bare = framed.clone();
    let frame = bare.frame.take();
    let defaults = FlightDefaults {
        frame: frame.clone(),
        ..Default::default()
    };
    let a = adjust(&validate_document(&bare, &defaults).unwrap()).unwrap();
    let b = run(&framed);
    assert_eq!(
        serde_json::to_string(&a.boresight).unwrap(),
        serde_json::to_string(&b.boresight).unwrap()
    );
    // The document's own frame wins over the installation's.
    let mut other = framed.clone();
    other.frame = Some(FrameDocument {
        crs: "EPSG:25833".into(),
        ..frame.unwrap()
    });
    let defaults = FlightDefaults {
        frame: framed.frame.clone(),
        ..Default::default()
    };
    let f = validate_document(&other, &defaults).unwrap();
    assert_eq!(f.frame.unwrap().crs, "EPSG:25833");
}
