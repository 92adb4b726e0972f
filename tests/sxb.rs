//! External proof of conventions and statistics: the real SXB block (DBAT's Strasbourg set)
//! adjusted by dgcal and compared with DBAT and PhotoModeler by the data set's own `check.py`
//! (σ0 within 1 %, EO within 0.05 σ, σ within 2 %, equal redundancy).

use std::path::{Path, PathBuf};
use std::process::Command;

fn sxb_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/external/sxb")
}

fn adjust_variant(variant: &str) -> serde_json::Value {
    let path = sxb_dir().join(format!("sxb-{variant}.flight.json"));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let flight = dgcal::flight::parse_flight(&bytes, &Default::default()).expect("valid flight");
    let result = dgcal::adjust::adjust(&flight).expect("adjusts");
    serde_json::to_value(&result).unwrap()
}

fn check(variant: &str) {
    let result = adjust_variant(variant);
    let reference: serde_json::Value = serde_json::from_slice(
        &std::fs::read(sxb_dir().join(format!("sxb-{variant}.reference.json"))).unwrap(),
    )
    .unwrap();
    // Independent of the Python checker: σ0 and redundancy against DBAT.
    let dbat = &reference["sources"]["dbat"];
    let s0 = dbat["sigma0"]["value"].as_f64().unwrap();
    let r = dbat["redundancy"]["value"].as_i64().unwrap();
    assert_eq!(
        result["redundancy"].as_i64().unwrap(),
        r,
        "{variant}: redundancy"
    );
    let mine = result["sigma0"].as_f64().unwrap();
    assert!(
        (mine / s0 - 1.0).abs() < 0.01,
        "{variant}: σ0 {mine} vs DBAT {s0}"
    );

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("result.json");
    std::fs::write(&out, serde_json::to_vec(&result).unwrap()).unwrap();
    let status = Command::new("python3")
        .arg(sxb_dir().join("check.py"))
        .arg(&out)
        .arg(sxb_dir().join(format!("sxb-{variant}.reference.json")))
        .args(["--source", "all"])
        .output()
        .expect("python3 runs check.py");
    let text = String::from_utf8_lossy(&status.stdout);
    assert!(
        status.status.success(),
        "{variant}: check.py failed:\n{text}"
    );
    assert!(text.contains("PASS"), "{text}");
}

#[test]
fn sxb_w_op0_matches_dbat_and_photomodeler() {
    check("w-op0");
}

#[test]
fn sxb_wsmart_matches_dbat() {
    check("wsmart");
}

#[test]
fn sxb_prior_eo_matches_dbat() {
    check("prior-eo");
}

#[test]
fn sxb_check_points_match_dbat() {
    check("check");
    let result = adjust_variant("check");
    let points = result["check_points"]["integrated"]["points"]
        .as_array()
        .unwrap();
    assert_eq!(points.len(), 2);
    // DBAT: 351 differs by +0.167/+0.008/−0.459 m.
    let p351 = points.iter().find(|p| p["id"] == "351").unwrap();
    let d: Vec<f64> = p351["d_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (d[0] - 0.167).abs() < 0.002
            && (d[1] - 0.008).abs() < 0.002
            && (d[2] + 0.459).abs() < 0.002,
        "{d:?}"
    );
}
