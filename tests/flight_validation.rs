//! Malformed and invalid flight documents are refused with the JSON pointer of the field.

use dgcal::flight::{FlightError, parse_flight};
use serde_json::{Value, json};

fn valid() -> Value {
    let mut obs = Vec::new();
    let mut points = Vec::new();
    for p in 0..4 {
        points.push(json!({"id": format!("G{p}"), "xyz": [100.0 * p as f64, 50.0 * (p % 2) as f64, 10.0], "sigma_m": [0.01, 0.01, 0.02], "role": "control"}));
        for e in ["1001", "1002"] {
            obs.push(
                json!({"exposure": e, "point": format!("G{p}"), "xy_mm": [1.0 + p as f64, -2.0]}),
            );
        }
    }
    json!({
        "format": "dgcal.flight/1",
        "installation": "inst-a",
        "flight_id": "2001-01-29-cal",
        "day": "2001-01-29",
        "angle_unit": "gon",
        "camera": {"id": "RMK", "focal_length_mm": 305.0, "principal_point_mm": [0.0, 0.0], "format_mm": [230.0, 230.0]},
        "exposures": [
            {"id": "1001", "strip": "1", "time_s": 1.0, "position": [0.0, 0.0, 1700.0], "attitude": [0.0, 0.0, 0.0]},
            {"id": "1002", "strip": "1", "time_s": 2.0, "position": [500.0, 0.0, 1700.0], "attitude": [0.0, 0.0, 0.0]}
        ],
        "ground_points": points,
        "observations": obs,
        "sigma_image_mm": 0.005,
        "adjustment": {"self_calibration": ["ebner12"], "position_offsets": "block"}
    })
}

fn refuse(doc: &Value) -> FlightError {
    parse_flight(&serde_json::to_vec(doc).unwrap(), &Default::default())
        .expect_err("must be refused")
}

#[track_caller]
fn assert_pointer(doc: &Value, pointer: &str) {
    let e = refuse(doc);
    assert_eq!(e.pointer(), pointer, "{e}");
}

#[test]
fn the_valid_document_parses_with_defaults() {
    let f = parse_flight(&serde_json::to_vec(&valid()).unwrap(), &Default::default()).unwrap();
    assert_eq!(f.exposures.len(), 2);
    // Default a priori sigmas: 0.1 m and 0.005 gon.
    assert_eq!(f.exposures[0].sigma_position_m, [0.1; 3]);
    assert!(
        (f.exposures[0].sigma_attitude_rad[0] - 0.005 * std::f64::consts::PI / 200.0).abs() < 1e-15
    );
    assert_eq!(f.camera.ebner_b_mm, 92.0);
}

#[test]
fn unknown_fields_are_refused_by_pointer() {
    let mut d = valid();
    d["exposures"][1]["postion"] = json!([0, 0, 0]);
    assert_pointer(&d, "/exposures/1/postion");
    let mut d = valid();
    d["adjustment"]["selfcal"] = json!([]);
    assert_pointer(&d, "/adjustment/selfcal");
}

#[test]
fn wrong_types_and_missing_fields_name_their_place() {
    let mut d = valid();
    d["observations"][3]["xy_mm"] = json!([1.0]);
    assert_eq!(refuse(&d).pointer(), "/observations/3/xy_mm");
    let mut d = valid();
    d["angle_unit"] = json!("grad");
    assert_eq!(refuse(&d).pointer(), "/angle_unit");
}

#[test]
fn semantic_rules() {
    type Edit = Box<dyn Fn(&mut Value)>;
    let cases: Vec<(Edit, &str)> = vec![
        (
            Box::new(|d| d["format"] = json!("dgcal.flight/2")),
            "/format",
        ),
        (Box::new(|d| d["day"] = json!("2001-02-30")), "/day"),
        (
            Box::new(|d| d["camera"]["focal_length_mm"] = json!(-1.0)),
            "/camera/focal_length_mm",
        ),
        (
            Box::new(|d| d["observations"][5]["exposure"] = json!("9999")),
            "/observations/5/exposure",
        ),
        (
            Box::new(|d| d["exposures"][0]["sigma_position_m"] = json!([0.1, -0.1, 0.1])),
            "/exposures/0/sigma_position_m/1",
        ),
        (
            Box::new(|d| d["ground_points"][2]["sigma_m"] = json!([0.0, 0.01, 0.01])),
            "/ground_points/2/sigma_m/0",
        ),
        (
            Box::new(|d| d["exposures"][1]["id"] = json!("1001")),
            "/exposures/1/id",
        ),
        (
            Box::new(|d| {
                d.as_object_mut().unwrap().remove("sigma_image_mm");
            }),
            "/sigma_image_mm",
        ),
        (
            Box::new(|d| d["adjustment"]["self_calibration"] = json!(["ebner13"])),
            "/adjustment/self_calibration/0",
        ),
        (
            Box::new(|d| {
                d["adjustment"]["self_calibration"] =
                    json!([{"set": "brown", "parameters": ["dc", "k9"]}])
            }),
            "/adjustment/self_calibration/0/parameters/1",
        ),
        (
            Box::new(|d| d["observations"][2]["point"] = json!("G0")),
            "/observations/2/point",
        ),
    ];
    for (edit, pointer) in cases {
        let mut d = valid();
        edit(&mut d);
        assert_pointer(&d, pointer);
    }
}

#[test]
fn non_finite_and_unparseable_numbers_are_refused() {
    let text = serde_json::to_string(&valid())
        .unwrap()
        .replacen("1700.0", "1e999", 1);
    let e = parse_flight(text.as_bytes(), &Default::default()).unwrap_err();
    assert!(matches!(e, FlightError::Malformed { .. }), "{e}");
    let e = parse_flight(b"{not json", &Default::default()).unwrap_err();
    assert!(matches!(e, FlightError::Malformed { .. }));
}

#[test]
fn refusals_of_the_engine_name_what_cannot_be_determined() {
    // Full Ebner and full Brown together are singular: refused by name.
    let mut d = valid();
    d["adjustment"]["self_calibration"] = json!(["ebner12", "brown"]);
    let f = parse_flight(&serde_json::to_vec(&d).unwrap(), &Default::default()).unwrap();
    let e = dgcal::adjust::adjust(&f).unwrap_err();
    assert_eq!(e.pointer(), Some("/adjustment/self_calibration"));
    assert!(e.to_string().contains("brown."), "{e}");
    // A tie point in one image only is left out and named (issue 10), not refused.
    let mut d = valid();
    d["observations"]
        .as_array_mut()
        .unwrap()
        .push(json!({"exposure": "1001", "point": "T1", "xy_mm": [3.0, 4.0]}));
    let f = parse_flight(&serde_json::to_vec(&d).unwrap(), &Default::default()).unwrap();
    match dgcal::adjust::adjust(&f) {
        Ok(r) => assert!(
            r.warnings
                .iter()
                .any(|w| w.kind == "single_ray_point" && w.ids == ["T1"]),
            "{:?}",
            r.warnings
        ),
        // Whatever else refuses this small flight, it is not the one-ray tie point.
        Err(e) => assert!(!e.to_string().contains("T1"), "{e}"),
    }
}

#[test]
fn gruen44_is_refused_by_name_as_not_offered() {
    // No published statement of Grün's 44 basis functions could be verified to implement them
    // from: the set is refused where it is asked for, whole or as a subset, and says why.
    for (request, pointer) in [
        (json!(["gruen44"]), "/adjustment/self_calibration/0"),
        (
            json!(["ebner12", {"set": "gruen44", "parameters": ["a1"]}]),
            "/adjustment/self_calibration/1",
        ),
    ] {
        let mut d = valid();
        d["adjustment"]["self_calibration"] = request;
        let e = refuse(&d);
        assert_eq!(e.pointer(), pointer, "{e}");
        assert!(
            e.to_string()
                .contains("Grün 44-parameter set is not offered"),
            "{e}"
        );
    }
}

/// A point measured twice in one exposure is refused at the first repeat in document order,
/// whichever point it is and however many times it repeats; the same point in two exposures,
/// or two points in one exposure, is not a repeat.
#[test]
fn a_point_measured_twice_in_one_exposure_is_refused_at_its_first_repeat() {
    let obs = |d: &mut Value| d["observations"].as_array_mut().unwrap().clone();
    let mut d = valid();
    let mut list = obs(&mut d);
    // G3 in 1002 again at the end, G1 in 1001 again (twice) before it.
    list.push(json!({"exposure": "1001", "point": "G1", "xy_mm": [0.5, 0.5]}));
    list.push(json!({"exposure": "1002", "point": "G3", "xy_mm": [0.5, 0.5]}));
    list.push(json!({"exposure": "1001", "point": "G1", "xy_mm": [0.7, 0.5]}));
    let n = list.len();
    d["observations"] = Value::Array(list);
    let e = refuse(&d);
    assert_eq!(e.pointer(), format!("/observations/{}/point", n - 3), "{e}");
    assert!(
        e.to_string()
            .contains(r#"point "G1" is measured twice in exposure "1001""#),
        "{e}"
    );

    // A pair measured early in the list repeats one measured later in the file order: the
    // later occurrence is the repeat, whichever was written first in the valid document.
    let mut d = valid();
    let mut list = obs(&mut d);
    list.insert(
        2,
        json!({"exposure": "1002", "point": "G3", "xy_mm": [0.5, 0.5]}),
    );
    d["observations"] = Value::Array(list);
    let e = refuse(&d);
    // G3 in 1002 is observation 7 of the valid document, 8 after the insertion at 2.
    assert_eq!(e.pointer(), "/observations/8/point", "{e}");

    // A new point in an exposure, and a known point in a new pairing, pass.
    let mut d = valid();
    let mut list = obs(&mut d);
    list.push(json!({"exposure": "1001", "point": "T9", "xy_mm": [0.5, 0.5]}));
    list.push(json!({"exposure": "1002", "point": "T9", "xy_mm": [0.6, 0.5]}));
    d["observations"] = Value::Array(list);
    parse_flight(&serde_json::to_vec(&d).unwrap(), &Default::default()).unwrap();
}
