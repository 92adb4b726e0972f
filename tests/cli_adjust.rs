//! `dgcal adjust` end to end: single file to stdout, batch into a folder, refusals.

use std::path::Path;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dgcal"))
}

fn sxb(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/external/sxb")
        .join(name)
}

#[test]
fn single_flight_to_stdout() {
    let out = bin()
        .args(["adjust"])
        .arg(sxb("sxb-w-op0.flight.json"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["flight_id"], "sxb-w-op0");
    assert_eq!(v["redundancy"], 64);
}

#[test]
fn batch_writes_one_result_per_flight() {
    let input = tempfile::tempdir().unwrap();
    for v in ["w-op0", "check"] {
        std::fs::copy(
            sxb(&format!("sxb-{v}.flight.json")),
            input.path().join(format!("sxb-{v}.flight.json")),
        )
        .unwrap();
    }
    let out_dir = tempfile::tempdir().unwrap();
    let out = bin()
        .arg("adjust")
        .arg(input.path())
        .arg("--out")
        .arg(out_dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for id in ["sxb-w-op0", "sxb-check"] {
        let text =
            std::fs::read_to_string(out_dir.path().join(format!("{id}.result.json"))).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["flight_id"], id);
    }
}

#[test]
fn a_refused_flight_exits_non_zero_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    let mut doc: serde_json::Value =
        serde_json::from_slice(&std::fs::read(sxb("sxb-w-op0.flight.json")).unwrap()).unwrap();
    doc["observations"][3]["exposure"] = serde_json::json!("nope");
    std::fs::write(&bad, serde_json::to_vec(&doc).unwrap()).unwrap();
    let out = bin().arg("adjust").arg(&bad).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("/observations/3/exposure"), "{err}");
}

#[test]
fn overrides_from_the_command_line_apply() {
    // Brown self-calibration on SXB: five images, no GNSS: the override must reach the engine
    // (refused or adjusted, never silently ignored).
    let out = bin()
        .arg("adjust")
        .arg(sxb("sxb-wsmart.flight.json"))
        .args(["--self-calibration", "ebner12,brown"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("self-calibration"));
}

/// `--points`: the default (`auto`) lists a calibration block's points; `summary` and `none`
/// shorten the section and say so; everything else in the result stays the same.
#[test]
fn the_points_section_is_as_long_as_asked() {
    let run = |points: Option<&str>| {
        let mut cmd = bin();
        cmd.arg("adjust")
            .arg(sxb("sxb-w-op0.flight.json"))
            .arg("--compact");
        if let Some(p) = points {
            cmd.args(["--points", p]);
        }
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let full = run(None);
    let points = full["object_points"].as_array().unwrap();
    assert!(!points.is_empty());
    assert!(full.get("object_points_detail").is_none());
    assert_eq!(run(Some("all")), full);

    let summary = run(Some("summary"));
    assert_eq!(summary["object_points"], serde_json::json!([]));
    assert_eq!(summary["object_points_detail"], "summary");
    let s = &summary["object_point_summary"];
    assert_eq!(s["n"], points.len());
    let tie = points.iter().filter(|p| p["role"] == "tie").count();
    assert_eq!(s["tie"], tie);
    let max_z = points
        .iter()
        .map(|p| p["sigma_m"][2].as_f64().unwrap())
        .fold(0.0, f64::max);
    assert_eq!(s["sigma_max_m"][2].as_f64().unwrap(), max_z);
    let worst = &s["worst"][0];
    assert!(points.contains(worst), "{worst}");

    let none = run(Some("none"));
    assert_eq!(none["object_points_detail"], "none");
    assert!(none.get("object_point_summary").is_none());
    // Only the per-point keys differ.
    let strip = |mut v: serde_json::Value| {
        for key in [
            "object_points",
            "object_points_detail",
            "object_point_summary",
        ] {
            v.as_object_mut().unwrap().remove(key);
        }
        v
    };
    assert_eq!(strip(none), strip(full.clone()));
    assert_eq!(strip(summary), strip(full));

    let refused = bin()
        .arg("adjust")
        .arg(sxb("sxb-w-op0.flight.json"))
        .args(["--points", "some"])
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--points"));
}

/// `--timings`: every phase of the run is timed on stderr (the engine's spans included), and
/// the result on stdout is the one without it.
#[test]
fn timings_name_every_phase_and_change_nothing_else() {
    let run = |timings: bool| {
        let mut cmd = bin();
        cmd.arg("adjust")
            .arg(sxb("sxb-w-op0.flight.json"))
            .arg("--compact")
            .env_remove("RUST_LOG");
        if timings {
            cmd.arg("--timings");
        }
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        (out.stdout, String::from_utf8(out.stderr).unwrap())
    };
    let (plain, quiet) = run(false);
    assert!(quiet.is_empty(), "{quiet}");
    let (timed, log) = run(true);
    assert_eq!(timed, plain);
    for phase in [
        "read",
        "parse",
        "validate",
        "initial_values",
        "assemble",
        "factor",
        "solve",
        "eo_differences",
        "statistics",
        "summary",
        "serialise",
    ] {
        let line = log
            .lines()
            .find(|l| l.contains(&format!("{phase}:")) && l.contains("close"))
            .unwrap_or_else(|| panic!("no closing line for {phase} in\n{log}"));
        assert!(line.contains("time.busy="), "{line}");
    }
}
