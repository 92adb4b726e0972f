//! Geodetic frames through the service: a framed flight posted, adjusted and read back with
//! its frame; a bad frame refused with its pointer before anything is stored; an
//! installation's default frame applied to a bare document.

mod service_support;

use dgcal::flight::AttitudeConvention;
use dgcal::simulate::{GeodeticOutput, PaperOptions, paper_days, write_in_frame};
use serde_json::{Value, json};
use service_support::{TestServer, assert_problem};

const INSTALLATION: &str = "hansa-rmk-top30-aerocontrol";

fn framed_day(seed: u64) -> Value {
    let doc = paper_days(&PaperOptions::default(), 1, seed)
        .pop()
        .unwrap()
        .document;
    let doc = write_in_frame(
        &doc,
        &GeodeticOutput {
            crs: "EPSG:25832".into(),
            site_lat_deg: 50.0,
            site_lon_deg: 12.0,
            attitude: AttitudeConvention::Rph,
            geoid_undulation_m: None,
        },
    )
    .unwrap();
    serde_json::to_value(doc).unwrap()
}

#[tokio::test]
async fn a_framed_flight_is_adjusted_and_reported_in_its_crs() {
    let server = TestServer::start(|_| {}).await;
    let doc = framed_day(21);
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_eq!(status, 202, "{body}");
    let job = server.wait_for_job(body["job"].as_i64().unwrap()).await;
    assert_eq!(job["state"], "succeeded", "{job}");
    let flight_id = doc["flight_id"].as_str().unwrap();
    let (status, result) = server
        .get(
            &format!("/v1/installations/{INSTALLATION}/flights/{flight_id}/result"),
            None,
        )
        .await;
    assert_eq!(status, 200, "{result}");
    let result = if result.get("result").is_some() {
        &result["result"]
    } else {
        &result
    };
    assert_eq!(result["frame"]["crs"], "EPSG:25832", "{}", result["frame"]);
    assert_eq!(result["frame"]["attitude"], "rph");
    let e = &result["exposures"][0];
    let crs = e["position_crs"].as_array().unwrap();
    let input = doc["exposures"][0]["position"].as_array().unwrap();
    // Within the GNSS offsets and noise of the input, and far from the L coordinates.
    for k in 0..2 {
        let d = crs[k].as_f64().unwrap() - input[k].as_f64().unwrap();
        assert!(d.abs() < 2.0, "axis {k}: {d}");
    }
    assert!(e["position"][0].as_f64().unwrap().abs() < 1e5);
    server.stop().await;
}

#[tokio::test]
async fn a_bad_frame_is_refused_with_its_pointer_and_nothing_is_stored() {
    let server = TestServer::start(|_| {}).await;
    let mut doc = framed_day(22);
    doc["frame"]["crs"] = json!("EPSG:999999");
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_problem(status, &body, 422, Some("/frame/crs"));
    let mut doc = framed_day(22);
    doc["frame"]["heights"] = json!("orthometric");
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_problem(status, &body, 422, Some("/frame/geoid_undulation_m"));
    // The corrected document is accepted under the same flight_id: nothing was stored.
    let doc = framed_day(22);
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_eq!(status, 202, "{body}");
    server.stop().await;
}

#[tokio::test]
async fn an_installation_default_frame_applies_to_bare_documents() {
    let server = TestServer::start(|_| {}).await;
    let mut doc = framed_day(23);
    let frame = doc.as_object_mut().unwrap().remove("frame").unwrap();
    let (status, body) = server
        .put(
            &format!("/v1/installations/{INSTALLATION}"),
            &json!({ "frame": frame }),
            None,
        )
        .await;
    assert!(status == 200 || status == 201, "{status} {body}");
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_eq!(status, 202, "{body}");
    let job = server.wait_for_job(body["job"].as_i64().unwrap()).await;
    assert_eq!(job["state"], "succeeded", "{job}");
    let flight_id = doc["flight_id"].as_str().unwrap();
    let (_, result) = server
        .get(
            &format!("/v1/installations/{INSTALLATION}/flights/{flight_id}/result"),
            None,
        )
        .await;
    let result = if result.get("result").is_some() {
        &result["result"]
    } else {
        &result
    };
    assert_eq!(result["frame"]["crs"], "EPSG:25832", "{result}");
    server.stop().await;
}
