//! Slow and hostile clients, access and stricter input of issue 11, against the real server.

mod service_support;

use std::time::{Duration, Instant};

use dgcal::settings::{Scope, TokenSettings, sha256_hex};
use serde_json::json;
use service_support::{TestServer, assert_problem, flight};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

const INSTALLATION: &str = "hansa-rmk-top30";

/// Reads until the peer closes (Ok(bytes read)) or `limit` passes (Err).
async fn closed_within(stream: &mut TcpStream, limit: Duration) -> Result<usize, ()> {
    let mut total = 0;
    let mut buf = [0u8; 4096];
    let deadline = tokio::time::Instant::now() + limit;
    loop {
        match tokio::time::timeout_at(deadline, stream.read(&mut buf)).await {
            Err(_) => return Err(()),
            Ok(Ok(0)) | Ok(Err(_)) => return Ok(total),
            Ok(Ok(n)) => total += n,
        }
    }
}

#[tokio::test]
async fn unfinished_headers_and_idle_connections_are_closed() {
    let server = TestServer::start(|s| {
        s.header_read_timeout_ms = 300;
        s.idle_timeout_ms = 600;
    })
    .await;
    // Headers never finished.
    let mut slow = TcpStream::connect(server.addr).await.unwrap();
    slow.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        .await
        .unwrap();
    let started = Instant::now();
    assert!(
        closed_within(&mut slow, Duration::from_secs(5))
            .await
            .is_ok()
    );
    assert!(started.elapsed() < Duration::from_secs(3));
    // A stalled upload: headers complete, the body never comes.
    let mut stalled = TcpStream::connect(server.addr).await.unwrap();
    stalled
        .write_all(
            format!(
                "POST /v1/installations/{INSTALLATION}/flights HTTP/1.1\r\nHost: x\r\n\
                 Content-Type: application/json\r\nContent-Length: 100000\r\n\r\n{{\"a\":"
            )
            .as_bytes(),
        )
        .await
        .unwrap();
    assert!(
        closed_within(&mut stalled, Duration::from_secs(5))
            .await
            .is_ok()
    );
    // A served keep-alive connection that goes quiet.
    let mut idle = TcpStream::connect(server.addr).await.unwrap();
    idle.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await
        .unwrap();
    let mut buf = [0u8; 1024];
    let n = idle.read(&mut buf).await.unwrap();
    assert!(String::from_utf8_lossy(&buf[..n]).starts_with("HTTP/1.1 200"));
    assert!(
        closed_within(&mut idle, Duration::from_secs(5))
            .await
            .is_ok()
    );
    server.stop().await;
}

#[tokio::test]
async fn connections_past_the_cap_are_closed_at_once_and_the_slots_come_back() {
    let server = TestServer::start(|s| {
        s.max_connections = 4;
        s.header_read_timeout_ms = 60_000;
        s.idle_timeout_ms = 60_000;
    })
    .await;
    let mut held = Vec::new();
    for _ in 0..4 {
        let mut c = TcpStream::connect(server.addr).await.unwrap();
        c.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
            .await
            .unwrap();
        held.push(c);
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut extra = TcpStream::connect(server.addr).await.unwrap();
    assert_eq!(
        closed_within(&mut extra, Duration::from_secs(2)).await,
        Ok(0)
    );
    drop(held);
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert_eq!(server.get("/healthz", None).await.0, 200);
    server.stop().await;
}

#[tokio::test]
async fn probes_answer_while_slow_uploads_hold_every_request_slot() {
    let server = TestServer::start(|s| {
        s.max_concurrent_requests = 2;
        s.request_timeout_ms = 20_000;
    })
    .await;
    let mut uploads = Vec::new();
    for _ in 0..2 {
        let mut c = TcpStream::connect(server.addr).await.unwrap();
        c.write_all(
            format!(
                "POST /v1/installations/{INSTALLATION}/flights HTTP/1.1\r\nHost: x\r\n\
                 Content-Type: application/json\r\nContent-Length: 100000\r\n\r\n{{"
            )
            .as_bytes(),
        )
        .await
        .unwrap();
        uploads.push(c);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (status, _) = server.get("/metrics", None).await;
    assert_eq!(status, 503, "the API is saturated");
    assert_eq!(server.get("/healthz", None).await.0, 200);
    assert_eq!(server.get("/readyz", None).await.0, 200);
    drop(uploads);
    server.stop().await;
}

#[tokio::test]
async fn concurrent_large_bodies_wait_for_room_in_the_memory_budget() {
    let server = TestServer::start(|s| {
        s.body_limit_bytes = 1 << 20;
        s.body_memory_budget_bytes = 1 << 20;
    })
    .await;
    // One slow upload declares the whole budget.
    let length = 1usize << 20;
    let mut big = TcpStream::connect(server.addr).await.unwrap();
    big.write_all(
        format!(
            "POST /v1/installations/{INSTALLATION}/flights HTTP/1.1\r\nHost: x\r\n\
             Content-Type: application/json\r\nContent-Length: {length}\r\n\r\n["
        )
        .as_bytes(),
    )
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(200)).await;
    // A second body waits for room; bodiless requests are not held back.
    let waiting = {
        let client = server.client.clone();
        let url = server.url(&format!("/v1/installations/{INSTALLATION}/flights"));
        let body = serde_json::to_vec(&flight(INSTALLATION, "f1", "2016-06-22")).unwrap();
        tokio::spawn(async move {
            client
                .post(url)
                .header("content-type", "application/json")
                .body(body)
                .send()
                .await
                .unwrap()
                .status()
                .as_u16()
        })
    };
    assert_eq!(server.get("/v1/installations", None).await.0, 200);
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(!waiting.is_finished(), "the second body must wait for room");
    // The first body completes (as a refused document) and frees its room.
    let rest = vec![b' '; length - 2];
    big.write_all(&rest).await.unwrap();
    big.write_all(b"]").await.unwrap();
    let mut head = [0u8; 12];
    big.read_exact(&mut head).await.unwrap();
    assert_eq!(&head[9..12], b"422");
    assert_eq!(
        tokio::time::timeout(Duration::from_secs(30), waiting)
            .await
            .unwrap()
            .unwrap(),
        202
    );
    server.stop().await;
}

#[tokio::test]
async fn invented_methods_do_not_create_metric_series_and_request_ids_are_sanitised() {
    let server = TestServer::start(|_| {}).await;
    for method in ["FROBNICATE", "XYZZY"] {
        let response = server
            .client
            .request(
                reqwest::Method::from_bytes(method.as_bytes()).unwrap(),
                server.url("/healthz"),
            )
            .send()
            .await
            .unwrap();
        assert!(response.status().is_client_error());
    }
    let text = server.get_text("/metrics").await;
    assert!(!text.contains("FROBNICATE") && !text.contains("XYZZY"));
    assert!(text.contains("method=\"other\""), "{text}");

    let id_of = |value: &'static str| {
        let server = &server;
        async move {
            let response = server
                .client
                .get(server.url("/healthz"))
                .header("x-request-id", value)
                .send()
                .await
                .unwrap();
            response.headers()["x-request-id"]
                .to_str()
                .unwrap()
                .to_string()
        }
    };
    assert_eq!(id_of("pipeline-42.a_b").await, "pipeline-42.a_b");
    for forged in [
        "x\" level=error msg=\"forged",
        "has space",
        "a=b",
        &*"a".repeat(65).leak(),
    ] {
        let id = id_of(forged).await;
        assert_ne!(id, forged);
        assert_eq!(id.len(), 36, "a generated UUID: {id}");
    }
    server.stop().await;
}

fn token(
    name: &str,
    secret: &str,
    scopes: Vec<Scope>,
    installations: Option<Vec<&str>>,
) -> TokenSettings {
    TokenSettings {
        name: name.into(),
        sha256: sha256_hex(secret.as_bytes()),
        scopes,
        installations: installations.map(|v| v.into_iter().map(String::from).collect()),
    }
}

#[tokio::test]
async fn tokens_are_scoped_to_installations_and_creating_one_is_a_right_of_its_own() {
    let server = TestServer::start(|s| {
        s.auth.tokens = vec![
            token(
                "hansa",
                "hansa-secret",
                vec![Scope::Ingest, Scope::Read],
                Some(vec!["hansa-*"]),
            ),
            token(
                "creator",
                "creator-secret",
                vec![Scope::Ingest, Scope::CreateInstallations],
                Some(vec!["hansa-*"]),
            ),
            token("ops", "ops-secret", vec![Scope::Admin], None),
            token(
                "importer",
                "importer-secret",
                vec![Scope::ImportCalibrations],
                Some(vec!["hansa-*"]),
            ),
        ];
    })
    .await;
    // Not allowed to create it; the creator may, lower-case scheme and all.
    let doc = flight(INSTALLATION, "f1", "2016-06-22");
    let (status, body) = server
        .post_flight(INSTALLATION, &doc, Some("hansa-secret"))
        .await;
    assert_problem(status, &body, 403, None);
    let response = server
        .client
        .post(server.url(&format!("/v1/installations/{INSTALLATION}/flights")))
        .header("content-type", "application/json")
        .header("authorization", "bearer creator-secret")
        .body(serde_json::to_vec(&doc).unwrap())
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 202);
    // Now it exists: ingest suffices.
    let doc2 = flight(INSTALLATION, "f2", "2016-06-23");
    let (status, body) = server
        .post_flight(INSTALLATION, &doc2, Some("hansa-secret"))
        .await;
    assert_eq!(status, 202, "{body}");
    // Another installation is out of reach, for posts and reads alike.
    let other = flight("other-camera", "f1", "2016-06-22");
    let (status, body) = server
        .post_flight("other-camera", &other, Some("creator-secret"))
        .await;
    assert_problem(status, &body, 403, None);
    assert!(
        body["detail"].as_str().unwrap().contains("other-camera"),
        "{body}"
    );
    let (status, _) = server
        .get(
            "/v1/installations/other-camera/flights",
            Some("hansa-secret"),
        )
        .await;
    assert_eq!(status, 403);
    let (status, _) = server
        .get(
            &format!("/v1/installations/{INSTALLATION}/flights"),
            Some("hansa-secret"),
        )
        .await;
    assert_eq!(status, 200);
    // Reads across installations show only those the token reaches: a job of another
    // installation (posted by an unlimited admin) is neither listed nor found.
    let (status, other_job) = server
        .post_flight("other-camera", &other, Some("ops-secret"))
        .await;
    assert_eq!(status, 202, "{other_job}");
    let other_job = other_job["job"].as_i64().unwrap();
    let (status, page) = server.get("/v1/jobs", Some("hansa-secret")).await;
    assert_eq!(status, 200, "{page}");
    let listed: Vec<&str> = page["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["installation"].as_str().unwrap())
        .collect();
    assert!(
        !listed.is_empty() && listed.iter().all(|i| *i == INSTALLATION),
        "{listed:?}"
    );
    let (status, page) = server.get("/v1/jobs", Some("ops-secret")).await;
    assert_eq!(status, 200);
    assert!(
        page["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .any(|j| j["installation"] == "other-camera")
    );
    let (status, _) = server
        .get("/v1/jobs?installation=other-camera", Some("hansa-secret"))
        .await;
    assert_eq!(status, 403);
    let (status, _) = server
        .get(&format!("/v1/jobs/{other_job}"), Some("hansa-secret"))
        .await;
    assert_eq!(status, 404);
    let (status, _) = server
        .get(&format!("/v1/jobs/{other_job}"), Some("ops-secret"))
        .await;
    assert_eq!(status, 200);
    for path in ["/v1/installations", "/v1/overview"] {
        let (status, body) = server.get(path, Some("hansa-secret")).await;
        assert_eq!(status, 200, "{body}");
        assert!(!body.to_string().contains("other-camera"), "{path}: {body}");
        let (_, all) = server.get(path, Some("ops-secret")).await;
        assert!(all.to_string().contains("other-camera"), "{path}: {all}");
    }
    // Importing calibrations needs its own scope …
    let (status, _) = server
        .post_raw(
            &format!("/v1/installations/{INSTALLATION}/calibrations"),
            b"{}".to_vec(),
            Some("hansa-secret"),
        )
        .await;
    assert_eq!(status, 403);
    // … and, into an installation that does not exist yet, the right to create one.
    let import = serde_json::json!({"angle_unit": "gon", "source": "old log",
        "days": [{"day": "2015-03-01", "boresight": [0.01, -0.02, 0.03]}]});
    let body = serde_json::to_vec(&import).unwrap();
    let (status, problem) = server
        .post_raw(
            "/v1/installations/hansa-new/calibrations",
            body.clone(),
            Some("importer-secret"),
        )
        .await;
    assert_problem(status, &problem, 403, None);
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains("create_installations"),
        "{problem}"
    );
    let (status, _) = server
        .get("/v1/installations/hansa-new", Some("ops-secret"))
        .await;
    assert_eq!(status, 404, "nothing was created");
    let (status, imported) = server
        .post_raw(
            &format!("/v1/installations/{INSTALLATION}/calibrations"),
            body,
            Some("importer-secret"),
        )
        .await;
    assert_eq!(status, 200, "{imported}");
    // A review records the token's name as its reviewer.
    let (status, review) = server
        .put(
            &format!("/v1/installations/{INSTALLATION}/days/2015-03-01/review"),
            &serde_json::json!({"excluded": true, "reason": "GNSS base station moved"}),
            Some("ops-secret"),
        )
        .await;
    assert_eq!(status, 200, "{review}");
    assert_eq!(review["reviewer"], "ops");
    server.stop().await;
}

#[tokio::test]
async fn stricter_input_is_refused_with_its_pointer() {
    let server = TestServer::start(|_| {}).await;
    let path = format!("/v1/installations/{INSTALLATION}/flights");
    let cases: Vec<(serde_json::Value, &str)> = {
        let base = flight(INSTALLATION, "f1", "2016-06-22");
        let with = |pointer: &str, value: serde_json::Value| {
            let mut doc = base.clone();
            *doc.pointer_mut(pointer).unwrap() = value;
            doc
        };
        let camera: Vec<serde_json::Value> = base["camera"]
            .as_object()
            .unwrap()
            .values()
            .cloned()
            .collect();
        vec![
            (with("/day", json!("2026-1-5")), "/day"),
            (with("/day", json!("+12026-01-01")), "/day"),
            (with("/day", json!("0000-01-01")), "/day"),
            (with("/day", json!(" 2016-06-22")), "/day"),
            (with("/day", json!("3000-01-01")), "/day"),
            (with("/flight_id", json!(".")), "/flight_id"),
            (with("/flight_id", json!("..")), "/flight_id"),
            (with("/flight_id", json!("-rf")), "/flight_id"),
            (with("/camera", json!(camera)), "/camera"),
            (
                with("/camera/format_mm/0", json!(1e300)),
                "/camera/format_mm/0",
            ),
            (
                with("/ground_points/0/xyz/0", json!(1e200)),
                "/ground_points/0/xyz/0",
            ),
            (json!([base["format"], base["installation"]]), ""),
        ]
    };
    for (doc, pointer) in cases {
        let (status, body) = server
            .post_raw(&path, serde_json::to_vec(&doc).unwrap(), None)
            .await;
        assert_problem(status, &body, 422, Some(pointer));
    }
    // Days are held to the document's form everywhere a day is taken (imports, events,
    // reviews, queries), and names to the document's rule.
    let base = format!("/v1/installations/{INSTALLATION}");
    let import = |day: &str, flight_id: &str| {
        serde_json::to_vec(&json!({"angle_unit": "gon", "source": "log", "days": [
            {"day": day, "flight_id": flight_id, "boresight": [0.0, 0.0, 0.0]}]}))
        .unwrap()
    };
    for (body, pointer) in [
        (import("2026-1-5", "a1"), "/days/0/day"),
        (import("+12026-01-01", "a1"), "/days/0/day"),
        (import("0000-01-01", "a1"), "/days/0/day"),
        (import("2016-06-22", "."), "/days/0/flight_id"),
        (import("2016-06-22", "-rf"), "/days/0/flight_id"),
    ] {
        let (status, problem) = server
            .post_raw(&format!("{base}/calibrations"), body, None)
            .await;
        assert_problem(status, &problem, 422, Some(pointer));
    }
    let event = json!({"day": "2016-6-22", "kind": "remount", "note": "camera re-mounted"});
    let (status, problem) = server
        .post_raw(
            &format!("{base}/events"),
            serde_json::to_vec(&event).unwrap(),
            None,
        )
        .await;
    assert_problem(status, &problem, 422, Some("/day"));
    let (status, problem) = server
        .put(
            &format!("{base}/days/0000-01-01/review"),
            &json!({"excluded": true, "reason": "x"}),
            None,
        )
        .await;
    assert_problem(status, &problem, 400, None);
    for query in ["from=2016-6-22", "to=+12026-01-01"] {
        let (status, problem) = server.get(&format!("{base}/stability?{query}"), None).await;
        assert_problem(status, &problem, 400, None);
    }
    let (status, problem) = server.put("/v1/installations/-rf", &json!({}), None).await;
    assert_problem(status, &problem, 422, None);
    // The same document re-indented is the same flight, not a conflict.
    let doc = flight(INSTALLATION, "f1", "2016-06-22");
    let (status, first) = server
        .post_raw(&path, serde_json::to_vec(&doc).unwrap(), None)
        .await;
    assert_eq!(status, 202, "{first}");
    let (status, again) = server
        .post_raw(&path, serde_json::to_vec_pretty(&doc).unwrap(), None)
        .await;
    assert_eq!(status, 200, "{again}");
    assert_eq!(again["job"], first["job"]);
    server.stop().await;
}

/// `supersedes` withdraws a flight, so it needs the right to withdraw (admin), not only ingest.
#[tokio::test]
async fn superseding_a_flight_needs_the_admin_scope() {
    let server = TestServer::start(|s| {
        s.auth.tokens = vec![
            token(
                "pipeline",
                "pipeline-secret",
                vec![Scope::Ingest, Scope::CreateInstallations, Scope::Read],
                None,
            ),
            token("ops", "ops-secret", vec![Scope::Admin], None),
        ];
    })
    .await;
    let doc = flight(INSTALLATION, "f1", "2016-06-22");
    let (status, body) = server
        .post_flight(INSTALLATION, &doc, Some("pipeline-secret"))
        .await;
    assert_eq!(status, 202, "{body}");
    let mut corrected = flight(INSTALLATION, "f2", "2016-06-23");
    corrected["supersedes"] = "f1".into();
    let (status, body) = server
        .post_flight(INSTALLATION, &corrected, Some("pipeline-secret"))
        .await;
    assert_problem(status, &body, 403, None);
    assert!(body["detail"].as_str().unwrap().contains("admin"), "{body}");
    let path = format!("/v1/installations/{INSTALLATION}/flights/f2/history");
    assert_eq!(server.get(&path, Some("ops-secret")).await.0, 404);
    let (status, body) = server
        .post_flight(INSTALLATION, &corrected, Some("ops-secret"))
        .await;
    assert_eq!(status, 202, "{body}");
    let path = format!("/v1/installations/{INSTALLATION}/flights/f1/history");
    let (_, history) = server.get(&path, Some("ops-secret")).await;
    assert_eq!(history["withdrawn"], true);
    assert_eq!(history["withdrawals"][0]["actor"], "ops");
    server.stop().await;
}
