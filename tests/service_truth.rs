//! The service end to end on a simulated calibration day: the boresight it serves lies within
//! 3σ of the simulation's truth.

mod service_support;

use std::process::Command;

use serde_json::Value;
use service_support::TestServer;

#[tokio::test]
async fn served_boresight_is_within_three_sigma_of_the_simulated_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("days");
    let status = Command::new(env!("CARGO_BIN_EXE_dgcal"))
        .args([
            "simulate",
            "--scenario",
            "paper",
            "--days",
            "1",
            "--seed",
            "11",
            "--out",
        ])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success(), "dgcal simulate failed");
    let flight_path = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(".flight.json"))
        .expect("a simulated flight");
    let document: Value = serde_json::from_slice(&std::fs::read(&flight_path).unwrap()).unwrap();
    let truth_path = flight_path
        .to_string_lossy()
        .replace(".flight.json", ".truth.json");
    let truth: Value = serde_json::from_slice(&std::fs::read(truth_path).unwrap()).unwrap();
    assert_eq!(truth["angle_unit"], document["angle_unit"]);

    let server = TestServer::start(|_| {}).await;
    let installation = document["installation"].as_str().unwrap().to_string();
    let flight_id = document["flight_id"].as_str().unwrap().to_string();
    let (status, body) = server.post_flight(&installation, &document, None).await;
    assert_eq!(status, 202, "{body}");
    let done = server.wait_for_job(body["job"].as_i64().unwrap()).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    let (status, result) = server
        .get(
            &format!("/v1/installations/{installation}/flights/{flight_id}/result"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{result}");
    assert_eq!(result["angle_unit"], truth["angle_unit"]);
    for (i, angle) in ["omega", "phi", "kappa"].into_iter().enumerate() {
        let value = result["boresight"][angle]["value"].as_f64().unwrap();
        let sigma = result["boresight"][angle]["sigma"].as_f64().unwrap();
        let expected = truth["boresight"][i].as_f64().unwrap();
        assert!(sigma > 0.0, "{angle}: σ {sigma}");
        assert!(
            (value - expected).abs() <= 3.0 * sigma,
            "{angle}: {value} vs truth {expected} (σ {sigma})"
        );
    }
    // The stored columns say the same as the document.
    let (_, history) = server
        .get(
            &format!("/v1/installations/{installation}/flights/{flight_id}/results"),
            None,
        )
        .await;
    assert_eq!(
        history[0]["boresight"][2],
        result["boresight"]["kappa"]["value"]
    );
    server.stop().await;
}
