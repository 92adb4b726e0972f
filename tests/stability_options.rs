//! One option vocabulary for the CLI and the API (issue 12): `none` asks for no
//! self-calibration in a document as on the command line, and is refused beside a set.

use dgcal::flight::{SelfCalibrationSet, parse_flight};
use serde_json::{Value, json};

fn document(self_calibration: Value) -> Value {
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
        "adjustment": {"self_calibration": self_calibration}
    })
}

fn parse(doc: &Value) -> Result<dgcal::flight::Flight, dgcal::flight::FlightError> {
    parse_flight(&serde_json::to_vec(doc).unwrap(), &Default::default())
}

#[test]
fn none_means_no_self_calibration_in_a_document_too() {
    assert_eq!(SelfCalibrationSet::NONE, "none");
    let flight = parse(&document(json!(["none"]))).expect("[\"none\"] is accepted");
    assert!(flight.options.self_calibration.is_empty());
    let with_set = parse(&document(json!(["brown"]))).unwrap();
    assert_eq!(with_set.options.self_calibration.len(), 1);
    assert_eq!(
        parse(&document(json!([])))
            .unwrap()
            .options
            .self_calibration,
        flight.options.self_calibration
    );
}

#[test]
fn none_beside_a_set_or_an_unknown_name_is_refused_with_its_pointer() {
    let e = parse(&document(json!(["brown", "none"]))).unwrap_err();
    assert_eq!(e.pointer(), "/adjustment/self_calibration/1", "{e}");
    assert!(e.to_string().contains("none"), "{e}");
    let e = parse(&document(json!(["nothing"]))).unwrap_err();
    assert_eq!(e.pointer(), "/adjustment/self_calibration/0");
    assert!(e.to_string().contains("or none"), "{e}");
}

fn sxb(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/external/sxb")
        .join(name)
}

#[test]
fn the_cli_speaks_the_same_vocabulary() {
    let run = |sets: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_dgcal"))
            .arg("adjust")
            .arg(sxb("sxb-w-op0.flight.json"))
            .args(["--self-calibration", sets, "--compact"])
            .output()
            .unwrap()
    };
    let out = run("none");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["flight_id"], "sxb-w-op0");
    let out = run("none,brown");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("/adjustment/self_calibration/0") && stderr.contains("none"),
        "{stderr}"
    );
}
