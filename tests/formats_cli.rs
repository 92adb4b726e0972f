//! `dgcal convert` and `dgcal export` end to end: the list, a real project converted and
//! adjusted, the exports of its result, and a refusal that writes nothing.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dgcal"))
}

fn shared(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/external")
        .join(path)
}

#[track_caller]
fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn list_names_every_format_and_profile() {
    let text = ok(&bin().args(["convert", "--list"]).output().unwrap());
    for name in [
        "metashape",
        "patb",
        "ign",
        "eo-table",
        "sbet",
        "odm-gcp",
        "pospac",
        "inertial-explorer",
        "pix4d",
        "ign-opk",
        "generic",
    ] {
        assert!(text.contains(name), "{name} missing from\n{text}");
    }
}

#[test]
fn ign_block_converts_with_raf20_and_exports_follow_an_adjustment() {
    let dir = tempfile::tempdir().unwrap();
    let flight = dir.path().join("flight.json");
    let b = |f: &str| shared(&format!("borea/{f}"));
    let out = bin()
        .args(["convert", "ign"])
        .args([
            b("23FD1305_alt_test.OPK"),
            b("Camera1.txt"),
            b("terrain_test.mes"),
            b("liaisons_test.mes"),
            b("GCP_test.app"),
        ])
        .args(["--pixel-size-um", "4", "--geoid"])
        .arg(b("fr_ign_RAF20.tif"))
        .args([
            "--installation",
            "ign-uce-m3",
            "--flight-id",
            "23FD1305",
            "--day",
            "2023-06-01",
            "-o",
        ])
        .arg(&flight)
        .output()
        .unwrap();
    ok(&out);
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&flight).unwrap()).unwrap();
    assert_eq!(doc["frame"]["crs"], "EPSG:2154");
    assert_eq!(doc["exposures"].as_array().unwrap().len(), 7);

    // The SXB project through the CLI, adjusted, then exported.
    let sxb = dir.path().join("sxb.json");
    ok(&bin()
        .args(["convert", "metashape"])
        .arg(shared("sxb/sxb.psz.doc.xml"))
        .args(["--sigma-image-um", "6", "-o"])
        .arg(&sxb)
        .output()
        .unwrap());
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&sxb).unwrap()).unwrap();
    v["adjustment"] = serde_json::json!({"self_calibration": [{"set": "brown", "parameters": ["k1"]}], "position_offsets": "none", "position_drift": "none", "attitude_drift": "none", "boresight": "none"});
    std::fs::write(&sxb, serde_json::to_vec(&v).unwrap()).unwrap();
    let result = dir.path().join("result.json");
    ok(&bin()
        .arg("adjust")
        .arg(&sxb)
        .arg("-o")
        .arg(&result)
        .output()
        .unwrap());
    let xml = ok(&bin()
        .args(["export", "metashape-calibration"])
        .arg(&result)
        .arg("--flight")
        .arg(&sxb)
        .args(["--pixel-size-um", "6"])
        .output()
        .unwrap());
    assert!(
        xml.contains("<calibration>") && xml.contains("<f>") && xml.contains("residual"),
        "{xml}"
    );
    let ori = ok(&bin()
        .args(["export", "patb-ori"])
        .arg(&result)
        .output()
        .unwrap());
    assert_eq!(ori.lines().count(), 5 * 3 + 1);
    let table = ok(&bin()
        .args(["export", "eo-table", "--profile", "pix4d"])
        .arg(&result)
        .output()
        .unwrap());
    assert!(
        table.starts_with("imageName X Y Z Omega Phi Kappa\n"),
        "{table}"
    );
}

#[test]
fn a_refused_conversion_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("flight.json");
    let b = |f: &str| shared(&format!("borea/{f}"));
    let out = bin()
        .args(["convert", "ign"])
        .args([
            b("23FD1305_alt_test.OPK"),
            b("Camera1.txt"),
            b("GCP_test.app"),
        ])
        .args(["-o"])
        .arg(&out_path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--pixel-size-um"), "{err}");
    assert!(!out_path.exists());
}
