//! The API end to end against the real server on an ephemeral port with a temporary database.

mod service_support;

use dgcal::settings::{Scope, TokenSettings, sha256_hex};
use serde_json::{Value, json};
use service_support::{TestServer, assert_problem, expected_state, flight};

const INSTALLATION: &str = "sxb-test";

#[tokio::test]
async fn post_poll_and_fetch_the_result() {
    let server = TestServer::start(|_| {}).await;
    let doc = flight(INSTALLATION, "2016-06-22-a", "2016-06-22");
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_eq!(status, 202, "{body}");
    let job = body["job"].as_i64().unwrap();
    assert_eq!(body["status_url"], format!("/v1/jobs/{job}"));

    let done = server.wait_for_job(job).await;
    let expected = expected_state(&doc);
    assert_eq!(done["state"], expected, "{done}");
    assert_eq!(done["id"], job);
    let (status, result) = server
        .get(
            &format!("/v1/installations/{INSTALLATION}/flights/2016-06-22-a/result"),
            None,
        )
        .await;
    if expected == "succeeded" {
        assert_eq!(status, 200, "{result}");
        assert_eq!(
            done["result_url"],
            format!("/v1/installations/{INSTALLATION}/flights/2016-06-22-a/result")
        );
        for key in [
            "flight_id",
            "installation",
            "day",
            "angle_unit",
            "converged",
            "iterations",
            "sigma0",
            "redundancy",
        ] {
            assert!(result.get(key).is_some(), "{key} missing");
        }
        assert_eq!(result["flight_id"], "2016-06-22-a");
    } else {
        assert!(
            done["error"].as_str().is_some_and(|e| !e.is_empty()),
            "{done}"
        );
        assert!(done.get("result_url").is_none());
        assert_problem(status, &result, 404, None);
    }
    server.stop().await;
}

#[tokio::test]
async fn idempotent_on_flight_id_and_conflict_on_other_content() {
    let server = TestServer::start(|_| {}).await;
    let doc = flight(INSTALLATION, "f1", "2016-06-22");
    let (status, first) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_eq!(status, 202);
    let (status, again) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_eq!(status, 200, "{again}");
    assert_eq!(again["job"], first["job"]);

    let mut changed = doc.clone();
    changed["observations"][0]["xy_mm"][0] =
        json!(changed["observations"][0]["xy_mm"][0].as_f64().unwrap() + 0.001);
    let (status, conflict) = server.post_flight(INSTALLATION, &changed, None).await;
    assert_problem(status, &conflict, 409, None);

    let (status, flights) = server
        .get(&format!("/v1/installations/{INSTALLATION}/flights"), None)
        .await;
    assert_eq!(status, 200);
    assert_eq!(flights.as_array().unwrap().len(), 1);
    assert_eq!(flights[0]["jobs"], 1);
    server.stop().await;
}

#[tokio::test]
async fn malformed_and_invalid_documents_are_refused_and_nothing_is_stored() {
    let server = TestServer::start(|_| {}).await;
    let path = format!("/v1/installations/{INSTALLATION}/flights");
    let (status, body) = server
        .post_raw(&path, b"{\"format\": \"dgcal.flight/1\",".to_vec(), None)
        .await;
    assert_problem(status, &body, 400, None);

    let mut doc = flight(INSTALLATION, "bad", "2016-06-22");
    doc["observations"][3]["exposure"] = json!("no-such-exposure");
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_problem(status, &body, 422, Some("/observations/3/exposure"));

    let mut doc = flight(INSTALLATION, "bad", "2016-06-22");
    doc["camera"]["focal_lenght_mm"] = json!(120.0);
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_problem(status, &body, 422, None);
    assert!(
        body["pointer"].as_str().unwrap().starts_with("/camera"),
        "{body}"
    );

    let mut doc = flight(INSTALLATION, "bad", "2016-06-22");
    doc["day"] = json!("22.06.2016");
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_problem(status, &body, 422, Some("/day"));

    // The document names another installation than the path.
    let doc = flight("elsewhere", "bad", "2016-06-22");
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_problem(status, &body, 422, Some("/installation"));

    let (status, body) = server
        .client
        .post(server.url(&path))
        .header("content-type", "text/plain")
        .body("hello")
        .send()
        .await
        .map(|r| r.status().as_u16())
        .map(|s| (s, Value::Null))
        .unwrap();
    assert_eq!(status, 415, "{body}");

    // Nothing stored: no installation was even created.
    let (status, list) = server.get("/v1/installations", None).await;
    assert_eq!(status, 200);
    assert_eq!(list, json!([]));
    let (_, flights) = server
        .get(&format!("/v1/installations/{INSTALLATION}/flights"), None)
        .await;
    assert_eq!(flights["status"], 404);
    server.stop().await;
}

#[tokio::test]
async fn a_body_past_the_limit_is_413() {
    let server = TestServer::start(|s| s.body_limit_bytes = 4096).await;
    let doc = flight(INSTALLATION, "big", "2016-06-22");
    assert!(serde_json::to_vec(&doc).unwrap().len() > 4096);
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_problem(status, &body, 413, None);
    let (_, list) = server.get("/v1/installations", None).await;
    assert_eq!(list, json!([]));
    server.stop().await;
}

#[tokio::test]
async fn tokens_and_scopes_give_401_and_403() {
    let token = |name: &str, secret: &str, scopes: Vec<Scope>| TokenSettings {
        name: name.into(),
        sha256: sha256_hex(secret.as_bytes()),
        scopes,
        installations: None,
    };
    let server = TestServer::start(|s| {
        s.auth.tokens = vec![
            token("pipeline", "pipeline-secret", vec![Scope::Ingest]),
            token("reader", "reader-secret", vec![Scope::Read]),
            token("ops", "ops-secret", vec![Scope::Admin]),
        ];
    })
    .await;
    let doc = flight(INSTALLATION, "f1", "2016-06-22");
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_problem(status, &body, 401, None);
    let (status, body) = server
        .post_flight(INSTALLATION, &doc, Some("not-a-token"))
        .await;
    assert_problem(status, &body, 401, None);
    let (status, body) = server
        .post_flight(INSTALLATION, &doc, Some("reader-secret"))
        .await;
    assert_problem(status, &body, 403, None);
    // Ingest alone does not create installations.
    let (status, body) = server
        .post_flight(INSTALLATION, &doc, Some("pipeline-secret"))
        .await;
    assert_problem(status, &body, 403, None);
    assert!(
        body["detail"]
            .as_str()
            .unwrap()
            .contains("create_installations"),
        "{body}"
    );
    let (status, _) = server
        .put(
            &format!("/v1/installations/{INSTALLATION}"),
            &json!({}),
            Some("ops-secret"),
        )
        .await;
    assert_eq!(status, 200);
    let (status, body) = server
        .post_flight(INSTALLATION, &doc, Some("pipeline-secret"))
        .await;
    assert_eq!(status, 202, "{body}");
    let job = body["job"].as_i64().unwrap();

    let (status, body) = server.get(&format!("/v1/jobs/{job}"), None).await;
    assert_problem(status, &body, 401, None);
    let (status, body) = server
        .get(&format!("/v1/jobs/{job}"), Some("pipeline-secret"))
        .await;
    assert_problem(status, &body, 403, None);
    let (status, _) = server
        .get(&format!("/v1/jobs/{job}"), Some("reader-secret"))
        .await;
    assert_eq!(status, 200);
    let (status, _) = server
        .get(&format!("/v1/jobs/{job}"), Some("ops-secret"))
        .await;
    assert_eq!(status, 200, "admin implies read");

    let settings = json!({"description": "test"});
    let (status, body) = server
        .put(
            &format!("/v1/installations/{INSTALLATION}"),
            &settings,
            Some("reader-secret"),
        )
        .await;
    assert_problem(status, &body, 403, None);
    let (status, _) = server
        .put(
            &format!("/v1/installations/{INSTALLATION}"),
            &settings,
            Some("ops-secret"),
        )
        .await;
    assert_eq!(status, 200);
    // Probes stay open.
    assert_eq!(server.get("/healthz", None).await.0, 200);
    assert_eq!(server.get("/readyz", None).await.0, 200);
    server.stop().await;
}

#[tokio::test]
async fn installations_are_configured_and_their_defaults_apply() {
    let server = TestServer::start(|_| {}).await;
    let (status, body) = server
        .put(
            "/v1/installations/top15",
            &json!({"supersedes": "top30"}),
            None,
        )
        .await;
    assert_problem(status, &body, 422, Some("/supersedes"));
    let (status, _) = server
        .put(
            "/v1/installations/top30",
            &json!({"description": "RMK Top30"}),
            None,
        )
        .await;
    assert_eq!(status, 200);
    let settings = json!({
        "description": "RMK Top15, IMU re-mounted",
        "supersedes": "top30",
        "adjustment": {"position_offsets": "block"},
        "priors": {"sigma_position_m": [0.05, 0.05, 0.1], "sigma_attitude": [0.003, 0.003, 0.005], "angle_unit": "gon"}
    });
    let (status, body) = server.put("/v1/installations/top15", &settings, None).await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(body["settings"]["supersedes"], "top30");
    let (status, body) = server.get("/v1/installations/top15", None).await;
    assert_eq!(status, 200);
    assert_eq!(body["settings"]["adjustment"]["position_offsets"], "block");
    let (status, body) = server.put("/v1/installations/top15", &json!({"priors": {"sigma_position_m": [0.1, -1, 0.1], "sigma_attitude": [1, 1, 1], "angle_unit": "gon"}}), None).await;
    assert_problem(status, &body, 422, Some("/priors/sigma_position_m/1"));
    let (status, body) = server
        .put(
            "/v1/installations/top15",
            &json!({"adjustment": {"position_offset": "block"}}),
            None,
        )
        .await;
    assert_problem(status, &body, 422, None);
    assert!(
        body["pointer"].as_str().unwrap().starts_with("/adjustment"),
        "{body}"
    );
    let (status, list) = server.get("/v1/installations", None).await;
    assert_eq!(status, 200);
    assert_eq!(list.as_array().unwrap().len(), 2);
    assert_problem(
        server.get("/v1/installations/none", None).await.0,
        &server.get("/v1/installations/none", None).await.1,
        404,
        None,
    );
    server.stop().await;
}

#[tokio::test]
async fn listing_by_day_rerun_keeps_history() {
    let server = TestServer::start(|_| {}).await;
    for (id, day) in [
        ("a", "2001-01-29"),
        ("b", "2001-02-05"),
        ("c", "2001-03-01"),
    ] {
        let (status, _) = server
            .post_flight(INSTALLATION, &flight(INSTALLATION, id, day), None)
            .await;
        assert_eq!(status, 202);
    }
    let (status, some) = server
        .get(
            &format!("/v1/installations/{INSTALLATION}/flights?from=2001-02-01&to=2001-02-28"),
            None,
        )
        .await;
    assert_eq!(status, 200);
    assert_eq!(
        some.as_array()
            .unwrap()
            .iter()
            .map(|f| f["flight_id"].as_str().unwrap())
            .collect::<Vec<_>>(),
        ["b"]
    );
    let (status, body) = server
        .get(
            &format!("/v1/installations/{INSTALLATION}/flights?from=yesterday"),
            None,
        )
        .await;
    assert_problem(status, &body, 400, None);

    let first = some[0]["latest_job"].as_i64().unwrap();
    server.wait_for_job(first).await;
    let path = format!("/v1/installations/{INSTALLATION}/flights/b/rerun");
    let (status, body) = server
        .post_raw(
            &path,
            br#"{"adjustment": {"significance_level": 0.9}}"#.to_vec(),
            None,
        )
        .await;
    assert_problem(status, &body, 422, Some("/adjustment/significance_level"));
    let (status, body) = server
        .post_raw(
            &path,
            br#"{"adjustment": {"snooping": true}}"#.to_vec(),
            None,
        )
        .await;
    assert_eq!(status, 202, "{body}");
    let rerun = body["job"].as_i64().unwrap();
    assert_ne!(rerun, first);
    let done = server.wait_for_job(rerun).await;
    assert_eq!(done["options_override"]["snooping"], true);
    assert_eq!(
        done["state"],
        expected_state(&flight(INSTALLATION, "b", "2001-02-05"))
    );
    let (_, first_job) = server.get(&format!("/v1/jobs/{first}"), None).await;
    assert_eq!(first_job["state"], done["state"], "the first run is kept");
    let (_, listed) = server
        .get(
            &format!("/v1/installations/{INSTALLATION}/flights?from=2001-02-05&to=2001-02-05"),
            None,
        )
        .await;
    assert_eq!(listed[0]["jobs"], 2);
    assert_eq!(listed[0]["latest_job"], rerun);
    let (status, history) = server
        .get(
            &format!("/v1/installations/{INSTALLATION}/flights/b/results"),
            None,
        )
        .await;
    assert_eq!(status, 200);
    let successes = usize::from(done["state"] == "succeeded") * 2;
    assert_eq!(history.as_array().unwrap().len(), successes);
    let (status, body) = server
        .post_raw(
            &format!("/v1/installations/{INSTALLATION}/flights/zz/rerun"),
            Vec::new(),
            None,
        )
        .await;
    assert_problem(status, &body, 404, None);
    server.stop().await;
}

#[tokio::test]
async fn a_full_queue_answers_503_with_retry_after() {
    // No workers in this process: the queue only fills.
    let server = TestServer::start(|s| {
        s.queue_bound = 2;
        s.start_workers = false;
    })
    .await;
    for id in ["q1", "q2"] {
        let (status, body) = server
            .post_flight(INSTALLATION, &flight(INSTALLATION, id, "2016-06-22"), None)
            .await;
        assert_eq!(status, 202, "{body}");
    }
    let response = server
        .client
        .post(server.url(&format!("/v1/installations/{INSTALLATION}/flights")))
        .json(&flight(INSTALLATION, "q3", "2016-06-22"))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 503);
    assert_eq!(response.headers()["retry-after"], "5");
    assert_eq!(
        response.headers()["content-type"],
        "application/problem+json"
    );
    // A repeat adds nothing and is still answered; the refused flight was not stored.
    let (status, _) = server
        .post_flight(
            INSTALLATION,
            &flight(INSTALLATION, "q1", "2016-06-22"),
            None,
        )
        .await;
    assert_eq!(status, 200);
    let (_, flights) = server
        .get(&format!("/v1/installations/{INSTALLATION}/flights"), None)
        .await;
    assert_eq!(flights.as_array().unwrap().len(), 2);
    let (_, job) = server
        .get(&format!("/v1/jobs/{}", flights[0]["latest_job"]), None)
        .await;
    assert_eq!(job["state"], "queued");
    server.stop().await;
}

#[tokio::test]
async fn operations_endpoints() {
    let server = TestServer::start(|_| {}).await;
    let (status, body) = server.get("/healthz", None).await;
    assert_eq!((status, body["status"].as_str()), (200, Some("ok")));
    let (status, body) = server.get("/readyz", None).await;
    assert_eq!((status, body["status"].as_str()), (200, Some("ready")));
    let (status, openapi) = server.get("/openapi.json", None).await;
    assert_eq!(status, 200);
    assert!(
        openapi["paths"]["/v1/installations/{installation}/flights"]["post"].is_object(),
        "{openapi}"
    );
    assert!(openapi["paths"]["/v1/jobs/{job}"]["get"].is_object());
    for (path, method) in [
        ("/v1/installations/{installation}/stability", "get"),
        ("/v1/installations/{installation}/series", "get"),
        ("/v1/installations/{installation}/calibrations", "post"),
        ("/v1/installations/{installation}/days/{day}/review", "put"),
        ("/v1/installations/{installation}/events", "post"),
        ("/v1/installations/{installation}/events", "get"),
        ("/v1/installations/{installation}/recommendation", "get"),
        ("/v1/jobs", "get"),
        ("/v1/overview", "get"),
        ("/v1/installations/{installation}/settings/history", "get"),
        (
            "/v1/installations/{installation}/flights/{flight_id}/withdraw",
            "post",
        ),
        (
            "/v1/installations/{installation}/flights/{flight_id}/restore",
            "post",
        ),
        (
            "/v1/installations/{installation}/flights/{flight_id}/history",
            "get",
        ),
        (
            "/v1/installations/{installation}/flights/{flight_id}/sources",
            "get",
        ),
        (
            "/v1/installations/{installation}/flights/{flight_id}/sources/{position}",
            "get",
        ),
        (
            "/v1/installations/{installation}/flights/{flight_id}/report.html",
            "get",
        ),
        ("/v1/installations/{installation}/report.html", "get"),
        ("/v1/installations/{installation}/webhooks", "post"),
        ("/v1/installations/{installation}/webhooks", "get"),
        ("/v1/installations/{installation}/webhooks/{id}", "delete"),
        (
            "/v1/installations/{installation}/webhooks/{id}/deliveries",
            "get",
        ),
        (
            "/v1/installations/{installation}/webhooks/{id}/test",
            "post",
        ),
    ] {
        assert!(
            openapi["paths"][path][method].is_object(),
            "{method} {path} missing from /openapi.json"
        );
    }
    let (status, body) = server.get("/no/such/thing", None).await;
    assert_problem(status, &body, 404, None);
    let response = server
        .client
        .delete(server.url("/v1/installations"))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 405);

    let (_, posted) = server
        .post_flight(
            INSTALLATION,
            &flight(INSTALLATION, "m1", "2016-06-22"),
            None,
        )
        .await;
    server.wait_for_job(posted["job"].as_i64().unwrap()).await;
    let response = server
        .client
        .get(server.url("/metrics"))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 200);
    assert!(
        response.headers().get("x-request-id").is_some(),
        "request ids are propagated"
    );
    let text = response.text().await.unwrap();
    assert!(text.contains("dgcal_http_requests_total"), "{text}");
    assert!(
        text.contains(r#"route="/v1/installations/{installation}/flights""#),
        "{text}"
    );
    assert!(text.contains(r#"dgcal_jobs{state="queued"}"#), "{text}");
    assert!(text.contains("dgcal_job_duration_seconds"), "{text}");
    server.stop().await;
}

/// Opens a request whose body never completes: it holds a concurrency slot until answered.
async fn stalled_post(server: &TestServer) -> tokio::net::TcpStream {
    use tokio::io::AsyncWriteExt;
    let mut stream = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    let head = format!(
        "POST /v1/installations/{INSTALLATION}/flights HTTP/1.1\r\nhost: {}\r\ncontent-type: application/json\r\ncontent-length: 1000\r\n\r\n{{",
        server.addr
    );
    stream.write_all(head.as_bytes()).await.unwrap();
    stream
}

#[tokio::test]
async fn overload_and_request_timeouts_answer_503_with_retry_after() {
    use tokio::io::AsyncReadExt;
    let server = TestServer::start(|s| {
        s.max_concurrent_requests = 1;
        s.request_timeout_ms = 1500;
    })
    .await;
    let mut stalled = stalled_post(&server).await;
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    // The probes pass outside the limit (a busy service is alive): the API sheds.
    assert_eq!(server.get("/healthz", None).await.0, 200);
    let response = server
        .client
        .get(server.url("/v1/installations"))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 503, "the one slot is taken: shed");
    assert_eq!(response.headers()["retry-after"], "5");
    // The stalled request itself times out with a problem.
    let mut answer = vec![0u8; 4096];
    let n = tokio::time::timeout(
        std::time::Duration::from_secs(10),
        stalled.read(&mut answer),
    )
    .await
    .unwrap()
    .unwrap();
    let answer = String::from_utf8_lossy(&answer[..n]);
    assert!(answer.starts_with("HTTP/1.1 503"), "{answer}");
    assert!(
        answer.to_ascii_lowercase().contains("retry-after: 5"),
        "{answer}"
    );
    assert!(answer.contains("application/problem+json"), "{answer}");
    drop(stalled);
    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    assert_eq!(
        server.get("/v1/installations", None).await.0,
        200,
        "the slot is free again"
    );
    server.stop().await;
}
