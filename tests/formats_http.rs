//! Native files posted as `multipart/form-data` (issue 9, HTTP): the SXB block's PhotoScan
//! project and IGN's block with its RAF20 grid become the document `dgcal convert` makes, are
//! adjusted exactly as that document would be, and are kept byte for byte for audit; bad
//! parts are refused naming the part, with nothing stored.

mod service_support;

use std::path::{Path, PathBuf};

use dgcal::flight::{AdjustmentDocument, validate_document};
use dgcal::formats::{self, ConvertOptions, InputFile, ReadOptions};
use serde_json::{Value, json};
use service_support::{TestServer, assert_problem, into_json};

const INSTALLATION: &str = "sxb-photoscan";

fn shared(dir: &str, name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/external")
        .join(dir)
        .join(name)
}

fn read(dir: &str, name: &str) -> Vec<u8> {
    std::fs::read(shared(dir, name)).unwrap()
}

/// One part: a file (`Some(file name)`) or a text field.
struct Part<'a> {
    name: &'a str,
    file_name: Option<&'a str>,
    bytes: Vec<u8>,
}

fn field<'a>(name: &'a str, value: &str) -> Part<'a> {
    Part {
        name,
        file_name: None,
        bytes: value.as_bytes().to_vec(),
    }
}

fn file<'a>(name: &'a str, file_name: &'a str, bytes: Vec<u8>) -> Part<'a> {
    Part {
        name,
        file_name: Some(file_name),
        bytes,
    }
}

const BOUNDARY: &str = "dgcal-test-boundary-7d3f9a";

/// A `multipart/form-data` body (RFC 7578).
fn body(parts: &[Part]) -> Vec<u8> {
    let mut out = Vec::new();
    for p in parts {
        out.extend_from_slice(format!("--{BOUNDARY}\r\n").as_bytes());
        match p.file_name {
            Some(f) => out.extend_from_slice(
                format!(
                    "Content-Disposition: form-data; name=\"{}\"; filename=\"{f}\"\r\n\
                     Content-Type: application/octet-stream\r\n\r\n",
                    p.name
                )
                .as_bytes(),
            ),
            None => out.extend_from_slice(
                format!(
                    "Content-Disposition: form-data; name=\"{}\"\r\n\r\n",
                    p.name
                )
                .as_bytes(),
            ),
        }
        out.extend_from_slice(&p.bytes);
        out.extend_from_slice(b"\r\n");
    }
    out.extend_from_slice(format!("--{BOUNDARY}--\r\n").as_bytes());
    out
}

async fn post(server: &TestServer, installation: &str, parts: &[Part<'_>]) -> (u16, Value) {
    let response = server
        .client
        .post(server.url(&format!("/v1/installations/{installation}/flights")))
        .header(
            "content-type",
            format!("multipart/form-data; boundary={BOUNDARY}"),
        )
        .body(body(parts))
        .send()
        .await
        .unwrap();
    into_json(response).await
}

const NO_GNSS_INS: &str = r#"{"self_calibration": [], "position_offsets": "none",
    "position_drift": "none", "attitude_drift": "none", "boresight": "none"}"#;

fn sxb_parts(flight_id: &str) -> Vec<Part<'static>> {
    vec![
        field("format", "metashape"),
        field("flight_id", flight_id),
        field("day", "2013-08-22"),
        field("sigma_image_um", "6"),
        field("adjustment", NO_GNSS_INS),
        file("project", "sxb.psz.doc.xml", read("sxb", "sxb.psz.doc.xml")),
    ]
}

/// The same conversion and adjustment without the service: what `dgcal convert` and
/// `dgcal adjust` make of the project.
fn direct_sigma0() -> f64 {
    let options = ConvertOptions {
        installation: INSTALLATION.into(),
        flight_id: "sxb-psz".into(),
        day: "2013-08-22".into(),
        sigma_image_mm: Some(0.006),
        ..Default::default()
    };
    let files = [InputFile {
        name: "sxb.psz.doc.xml".into(),
        bytes: read("sxb", "sxb.psz.doc.xml"),
        format: None,
    }];
    let (mut doc, _) =
        formats::convert("metashape", &files, &ReadOptions::default(), &options).unwrap();
    doc.adjustment = Some(serde_json::from_str::<AdjustmentDocument>(NO_GNSS_INS).unwrap());
    let flight = validate_document(&doc, &Default::default()).unwrap();
    dgcal::adjust::adjust(&flight).unwrap().sigma0
}

#[tokio::test]
async fn a_photoscan_project_is_ingested_adjusted_and_kept_for_audit() {
    let server = TestServer::start(|_| {}).await;
    let (status, body) = post(&server, INSTALLATION, &sxb_parts("sxb-psz")).await;
    assert_eq!(status, 202, "{body}");
    let job = body["job"].as_i64().unwrap();
    let done = server.wait_for_job(job).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    let base = format!("/v1/installations/{INSTALLATION}/flights/sxb-psz");
    let (status, result) = server.get(&format!("{base}/result"), None).await;
    assert_eq!(status, 200, "{result}");
    // The service's path is the CLI's: the same document, the same adjustment.
    let sigma0 = result["sigma0"].as_f64().unwrap();
    assert!(
        (sigma0 - direct_sigma0()).abs() < 1e-12,
        "{sigma0} vs {}",
        direct_sigma0()
    );
    assert_eq!(result["exposures"].as_array().unwrap().len(), 5);
    // The per-point section on request (issue 14): shortened on the way out, the stored
    // result untouched; an unknown detail is refused naming the parameter.
    let (status, brief) = server
        .get(&format!("{base}/result?points=summary"), None)
        .await;
    assert_eq!(status, 200, "{brief}");
    let points = result["object_points"].as_array().unwrap();
    assert!(!points.is_empty());
    assert_eq!(brief["object_points"], serde_json::json!([]));
    assert_eq!(brief["object_points_detail"], "summary");
    assert_eq!(brief["object_point_summary"]["n"], points.len());
    assert_eq!(brief["sigma0"], result["sigma0"]);
    let (status, none) = server
        .get(&format!("{base}/result?points=none"), None)
        .await;
    assert_eq!(
        (status, &none["object_points_detail"]),
        (200, &"none".into())
    );
    let (status, all) = server.get(&format!("{base}/result?points=all"), None).await;
    assert_eq!((status, &all), (200, &result));
    let (status, refused) = server
        .get(&format!("{base}/result?points=some"), None)
        .await;
    assert_eq!(status, 422, "{refused}");
    assert!(refused.to_string().contains("/query/points"), "{refused}");

    // The project is kept byte for byte.
    let (status, sources) = server.get(&format!("{base}/sources"), None).await;
    assert_eq!(status, 200, "{sources}");
    let project = read("sxb", "sxb.psz.doc.xml");
    assert_eq!(sources.as_array().unwrap().len(), 1, "{sources}");
    let s = &sources[0];
    assert_eq!(
        (
            s["role"].as_str(),
            s["file_name"].as_str(),
            s["format"].as_str()
        ),
        (Some("project"), Some("sxb.psz.doc.xml"), Some("metashape"))
    );
    assert_eq!(s["size_bytes"], project.len());
    assert_eq!(s["sha256"], dgcal::settings::sha256_hex(&project));
    let response = server
        .client
        .get(server.url(&format!("{base}/sources/0")))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 200);
    assert_eq!(
        response.headers()["x-dgcal-sha256"].to_str().unwrap(),
        dgcal::settings::sha256_hex(&project)
    );
    assert_eq!(response.bytes().await.unwrap().to_vec(), project);
    assert_eq!(server.get(&format!("{base}/sources/1"), None).await.0, 404);

    // The result in the user's programs' forms, as `dgcal export` makes them.
    let adjusted: dgcal::adjust::AdjustmentResult = serde_json::from_value(result.clone()).unwrap();
    let export = |query: &str, accept: Option<&str>| {
        let mut request = server
            .client
            .get(server.url(&format!("{base}/result{query}")));
        if let Some(a) = accept {
            request = request.header("accept", a);
        }
        async move {
            let response = request.send().await.unwrap();
            let status = response.status().as_u16();
            let kind = response.headers()["content-type"]
                .to_str()
                .unwrap()
                .to_string();
            (status, kind, response.text().await.unwrap())
        }
    };
    let expected = dgcal::formats::export::export("patb-ori", &adjusted, None, None, None).unwrap();
    let (status, kind, text) = export("?format=patb-ori", None).await;
    assert_eq!(
        (status, kind.as_str()),
        (200, "text/vnd.dgcal.patb-ori"),
        "{text}"
    );
    assert_eq!(text, expected);
    for e in &adjusted.exposures {
        assert!(text.contains(&e.id), "{} missing: {text}", e.id);
    }
    let (status, _, by_accept) = export("", Some("text/vnd.dgcal.patb-ori")).await;
    assert_eq!((status, by_accept), (200, expected));
    let (status, kind, xml) = export("?format=metashape-calibration&pixel_size_um=6", None).await;
    assert_eq!(status, 200, "{xml}");
    assert!(
        kind.contains("xml") && xml.contains("<calibration"),
        "{xml}"
    );
    let (status, _, body) = export("?format=metashape-calibration", None).await;
    let body: Value = serde_json::from_str(&body).unwrap();
    assert_problem(status, &body, 422, Some("/query/pixel_size_um"));
    // The held boresight (reported with σ 0) as POSPac takes it.
    let (status, kind, text) = export("?format=pospac", None).await;
    assert_eq!(
        (status, kind.as_str()),
        (200, "text/vnd.dgcal.pospac"),
        "{text}"
    );
    assert_eq!(
        text,
        dgcal::formats::export::export("pospac", &adjusted, None, None, None).unwrap()
    );
    assert!(text.contains("boresight_deg"), "{text}");
    let (status, _, body) = export("?format=shapefile", None).await;
    let body: Value = serde_json::from_str(&body).unwrap();
    assert_problem(status, &body, 422, Some("/query/format"));
    let (status, kind, _) = export("?format=json", None).await;
    assert_eq!((status, kind.as_str()), (200, "application/json"));

    // The same files again: the same job (idempotent like JSON ingest).
    let (status, again) = post(&server, INSTALLATION, &sxb_parts("sxb-psz")).await;
    assert_eq!(status, 200, "{again}");
    assert_eq!(again["job"], job);
    // Other options under the same flight_id: the converted documents differ.
    let mut changed = sxb_parts("sxb-psz");
    changed[3] = field("sigma_image_um", "3");
    let (status, body) = post(&server, INSTALLATION, &changed).await;
    assert_problem(status, &body, 409, None);
    // The corrected files under a new flight_id, superseding the first: an unknown flight is
    // refused at the document's /supersedes; the right one is withdrawn in the same step.
    let mut corrected = sxb_parts("sxb-psz-2");
    corrected[3] = field("sigma_image_um", "3");
    corrected.push(field("supersedes", "sxb-nope"));
    let (status, body) = post(&server, INSTALLATION, &corrected).await;
    assert_problem(status, &body, 422, Some("/supersedes"));
    corrected.pop();
    corrected.push(field("supersedes", "sxb-psz"));
    let (status, body) = post(&server, INSTALLATION, &corrected).await;
    assert_eq!(status, 202, "{body}");
    let (_, history) = server.get(&format!("{base}/history"), None).await;
    assert_eq!(history["withdrawn"], true, "{history}");
    assert_eq!(history["withdrawals"][0]["superseded_by"], "sxb-psz-2");
    server.stop().await;
}

#[tokio::test]
async fn bad_parts_are_refused_by_name_and_nothing_is_stored() {
    let server = TestServer::start(|_| {}).await;
    let mut unknown = sxb_parts("f1");
    unknown.push(file("photos", "a.jpg", vec![1, 2, 3]));
    let (status, body) = post(&server, INSTALLATION, &unknown).await;
    assert_problem(status, &body, 422, Some("/parts/photos"));

    let without_format: Vec<Part> = sxb_parts("f2").into_iter().skip(1).collect();
    let (status, body) = post(&server, INSTALLATION, &without_format).await;
    assert_problem(status, &body, 422, Some("/parts/format"));

    let mut bad_unit = sxb_parts("f3");
    bad_unit.push(field("angle_unit", "grad"));
    let (status, body) = post(&server, INSTALLATION, &bad_unit).await;
    assert_problem(status, &body, 422, Some("/parts"));
    assert!(
        body["detail"].as_str().unwrap().contains("angle-unit"),
        "{body}"
    );

    let mut bad_number = sxb_parts("f4");
    bad_number[3] = field("sigma_image_um", "six");
    let (status, body) = post(&server, INSTALLATION, &bad_number).await;
    assert_problem(status, &body, 422, Some("/parts/sigma_image_um"));

    // A truncated project: the part is named and the file's position given.
    let mut truncated = sxb_parts("f5");
    let project = read("sxb", "sxb.psz.doc.xml");
    truncated[5] = file(
        "project",
        "sxb.psz.doc.xml",
        project[..project.len() / 2].to_vec(),
    );
    let (status, body) = post(&server, INSTALLATION, &truncated).await;
    assert_problem(status, &body, 422, Some("/parts/project"));
    assert!(
        body["detail"].as_str().unwrap().contains("sxb.psz.doc.xml"),
        "{body}"
    );

    // The adjustment field is checked like the document's own, with its pointer.
    let mut bad_adjustment = sxb_parts("f6");
    bad_adjustment[4] = field("adjustment", r#"{"boresight": "sometimes"}"#);
    let (status, body) = post(&server, INSTALLATION, &bad_adjustment).await;
    assert_problem(status, &body, 422, Some("/parts/adjustment/boresight"));

    // The converted document is validated as a posted one: its own pointer.
    let mut bad_day = sxb_parts("f7");
    bad_day[2] = field("day", "2013-13-01");
    let (status, body) = post(&server, INSTALLATION, &bad_day).await;
    assert_problem(status, &body, 422, Some("/day"));

    // Not one of them was stored.
    for id in ["f1", "f2", "f3", "f4", "f5", "f6", "f7"] {
        let path = format!("/v1/installations/{INSTALLATION}/flights/{id}/sources");
        assert_eq!(server.get(&path, None).await.0, 404, "{id}");
    }
    let (_, listing) = server.get("/v1/installations", None).await;
    assert!(!listing.to_string().contains(INSTALLATION), "{listing}");
    // A JSON ingest has no sources.
    let doc = service_support::flight("json-only", "j1", "2016-06-22");
    let (status, body) = server.post_flight("json-only", &doc, None).await;
    assert_eq!(status, 202, "{body}");
    let (status, sources) = server
        .get("/v1/installations/json-only/flights/j1/sources", None)
        .await;
    assert_eq!((status, sources), (200, json!([])));
    server.stop().await;
}

#[tokio::test]
async fn an_ign_block_converts_with_its_geoid_grid_posted_beside_it() {
    let server = TestServer::start(|_| {}).await;
    let mut parts = vec![
        field("format", "ign"),
        field("flight_id", "camargue"),
        field("day", "2020-06-01"),
        field("pixel_size_um", "4"),
        file(
            "eo",
            "23FD1305_alt_test.OPK",
            read("borea", "23FD1305_alt_test.OPK"),
        ),
        file("camera", "Camera1.txt", read("borea", "Camera1.txt")),
        file(
            "measurements",
            "terrain_test.mes",
            read("borea", "terrain_test.mes"),
        ),
        file(
            "measurements",
            "liaisons_test.mes",
            read("borea", "liaisons_test.mes"),
        ),
        file("control", "GCP_test.app", read("borea", "GCP_test.app")),
    ];
    // Altitudes need a geoid: refused without one, naming it.
    let (status, body) = post(&server, "ign-ultracam", &parts).await;
    assert_problem(status, &body, 422, None);
    assert!(body["detail"].as_str().unwrap().contains("geoid"), "{body}");
    parts.push(file(
        "geoid",
        "fr_ign_RAF20.tif",
        read("borea", "fr_ign_RAF20.tif"),
    ));
    let (status, body) = post(&server, "ign-ultracam", &parts).await;
    assert_eq!(status, 202, "{body}");
    let done = server.wait_for_job(body["job"].as_i64().unwrap()).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    // Lambert-93 with RAF20's ellipsoidal heights, as `dgcal convert --geoid` writes it.
    let (_, result) = server
        .get(
            "/v1/installations/ign-ultracam/flights/camargue/result",
            None,
        )
        .await;
    assert_eq!(result["frame"]["crs"], "EPSG:2154", "{}", result["frame"]);
    assert_eq!(result["frame"]["heights"], "ellipsoidal");
    let (_, sources) = server
        .get(
            "/v1/installations/ign-ultracam/flights/camargue/sources",
            None,
        )
        .await;
    let roles: Vec<&str> = sources
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["role"].as_str().unwrap())
        .collect();
    assert_eq!(
        roles,
        [
            "eo",
            "camera",
            "measurements",
            "measurements",
            "control",
            "geoid",
            "notes"
        ]
    );
    assert_eq!(
        sources[5]["size_bytes"],
        read("borea", "fr_ign_RAF20.tif").len()
    );
    // The readers' notes are kept with the files: here how the heights were reduced.
    let notes = server
        .get_text("/v1/installations/ign-ultracam/flights/camargue/sources/6")
        .await;
    assert!(
        notes.contains("linear alteration removed") && notes.contains("fr_ign_RAF20.tif"),
        "{notes}"
    );
    server.stop().await;
}
