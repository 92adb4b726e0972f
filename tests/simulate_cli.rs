//! `dgcal simulate` end to end: files named by flight id, documents the parser accepts, truth
//! that matches, and a one-line refusal for bad options.

use std::process::Command;

fn dgcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dgcal"))
}

#[test]
fn paper_scenario_writes_a_flight_and_a_truth_per_day() {
    let dir = tempfile::tempdir().unwrap();
    let status = dgcal()
        .args([
            "simulate",
            "--scenario",
            "paper",
            "--days",
            "3",
            "--seed",
            "5",
            "--tie-points",
            "20",
            "--out",
        ])
        .arg(dir.path())
        .status()
        .unwrap();
    assert!(status.success());
    for day in ["2001-01-29", "2001-01-31", "2001-02-05"] {
        let bytes = std::fs::read(dir.path().join(format!("{day}-cal.flight.json"))).unwrap();
        let flight = dgcal::flight::parse_flight(&bytes, &Default::default()).unwrap();
        assert_eq!(flight.exposures.len(), 14);
        let truth: dgcal::simulate::Truth = serde_json::from_slice(
            &std::fs::read(dir.path().join(format!("{day}-cal.truth.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(truth.flight_id, flight.flight_id);
        assert_eq!(truth.exposures.len(), 14);
    }
    // The files are the library's output for the same seed.
    let again = dgcal::simulate::paper_days(
        &dgcal::simulate::PaperOptions {
            tie_points_per_image: 20,
            ..Default::default()
        },
        1,
        5,
    );
    let written = std::fs::read(dir.path().join("2001-01-29-cal.flight.json")).unwrap();
    assert_eq!(
        written,
        serde_json::to_vec_pretty(&again[0].document).unwrap()
    );
}

#[test]
fn block_scenario_writes_one_block() {
    let dir = tempfile::tempdir().unwrap();
    let out = dgcal()
        .args([
            "simulate",
            "--scenario",
            "block",
            "--strips",
            "2",
            "--images-per-strip",
            "5",
            "--seed",
            "3",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(dir.path().join("block-2x5-s3.flight.json")).unwrap();
    let flight = dgcal::flight::parse_flight(&bytes, &Default::default()).unwrap();
    assert_eq!(flight.exposures.len(), 10);
    assert!(dir.path().join("block-2x5-s3.truth.json").exists());
}

#[test]
fn bad_options_are_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    for args in [
        vec!["--noise-scale=-1"],
        vec!["--installation", "has space"],
        vec!["--days", "0"],
    ] {
        let out = dgcal()
            .arg("simulate")
            .args(&args)
            .arg("--out")
            .arg(dir.path())
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.starts_with("dgcal simulate: "), "{stderr}");
    }
}
