//! Webhooks against a local HTTP receiver (issue 12, "Alerts"): a test event reaches a receiver
//! that is down at first, through retries with backoff, signed with HMAC-SHA256; a flagged day,
//! a change of the recommendation and a failed job raise their events once; the delivery log
//! shows every attempt.

mod service_support;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::Router;
use axum::body::Bytes;
use axum::http::HeaderMap;
use axum::routing;
use hmac::{Hmac, KeyInit, Mac};
use serde_json::{Value, json};
use service_support::{TestServer, assert_problem, sxb_named};
use sha2::Sha256;

const INSTALLATION: &str = "rmk-top30";
const SECRET: &str = "a shared secret of the receiver";

/// What the receiver got: headers we care about and the raw body.
#[derive(Debug, Clone)]
struct Received {
    event: String,
    delivery: String,
    signature: String,
    body: Vec<u8>,
}

type Inbox = Arc<Mutex<Vec<Received>>>;

/// A receiver on `port` that records every post and answers 204.
async fn receiver(port: u16, inbox: Inbox) -> tokio::task::JoinHandle<()> {
    let app = Router::new().route(
        "/hook",
        routing::post(move |headers: HeaderMap, body: Bytes| {
            let inbox = inbox.clone();
            async move {
                let header = |name: &str| {
                    headers
                        .get(name)
                        .and_then(|v| v.to_str().ok())
                        .unwrap_or("")
                        .to_string()
                };
                inbox.lock().unwrap().push(Received {
                    event: header("x-dgcal-event"),
                    delivery: header("x-dgcal-delivery"),
                    signature: header("x-dgcal-signature-256"),
                    body: body.to_vec(),
                });
                axum::http::StatusCode::NO_CONTENT
            }
        }),
    );
    let listener = tokio::net::TcpListener::bind(("127.0.0.1", port))
        .await
        .unwrap();
    tokio::spawn(async move {
        axum::serve(listener, app).await.unwrap();
    })
}

/// A free port with nothing listening on it (yet).
async fn free_port() -> u16 {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    listener.local_addr().unwrap().port()
}

fn expected_signature(body: &[u8]) -> String {
    let mut mac = <Hmac<Sha256> as KeyInit>::new_from_slice(SECRET.as_bytes()).unwrap();
    mac.update(body);
    format!("sha256={}", hex::encode(mac.finalize().into_bytes()))
}

async fn create_installation(server: &TestServer) {
    let path = format!("/v1/installations/{INSTALLATION}");
    assert_eq!(server.put(&path, &json!({}), None).await.0, 200);
}

async fn post(server: &TestServer, path: &str, body: &Value) -> (u16, Value) {
    server
        .post_raw(path, serde_json::to_vec(body).unwrap(), None)
        .await
}

/// Polls `condition` on the inbox for up to 30 s.
async fn wait_until(inbox: &Inbox, what: &str, condition: impl Fn(&[Received]) -> bool) {
    for _ in 0..600 {
        if condition(&inbox.lock().unwrap()) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!(
        "{what}: not received within 30 s; inbox {:?}",
        inbox.lock().unwrap()
    );
}

/// Waits until nothing has arrived for 2 s (at most 30 s); the number received.
async fn settle(inbox: &Inbox) -> usize {
    let mut last = inbox.lock().unwrap().len();
    let mut quiet = 0;
    for _ in 0..300 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let n = inbox.lock().unwrap().len();
        if n == last {
            quiet += 1;
            if quiet >= 20 {
                break;
            }
        } else {
            (last, quiet) = (n, 0);
        }
    }
    last
}

fn events(inbox: &[Received], kind: &str) -> Vec<Value> {
    inbox
        .iter()
        .filter(|r| r.event == kind)
        .map(|r| serde_json::from_slice(&r.body).unwrap())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deliveries_survive_a_receiver_that_is_down_and_are_signed() {
    let server = TestServer::start(|_| {}).await;
    create_installation(&server).await;
    let port = free_port().await;
    let hooks = format!("/v1/installations/{INSTALLATION}/webhooks");

    // Refusals name the field.
    for (bad, pointer) in [
        (json!({"url": "https://example.org/hook"}), "/url"),
        (json!({"url": "ftp://x"}), "/url"),
        (
            json!({"url": "http://127.0.0.1/hook", "secret": "short"}),
            "/secret",
        ),
        (
            json!({"url": "http://127.0.0.1/hook", "events": []}),
            "/events",
        ),
        (
            json!({"url": "http://127.0.0.1/hook", "events": ["test"]}),
            "/events/0",
        ),
    ] {
        let (status, body) = post(&server, &hooks, &bad).await;
        assert_problem(status, &body, 422, Some(pointer));
    }

    let (status, hook) = post(
        &server,
        &hooks,
        &json!({
            "url": format!("http://127.0.0.1:{port}/hook"),
            "secret": SECRET,
            "retry": {"initial_delay_ms": 100, "max_delay_ms": 400, "max_attempts": 50}
        }),
    )
    .await;
    assert_eq!(status, 201, "{hook}");
    let id = hook["id"].as_i64().unwrap();
    assert_eq!(hook["secret"], SECRET, "shown once, at creation");
    let (_, list) = server.get(&hooks, None).await;
    assert!(list[0].get("secret").is_none(), "{list}");

    // The receiver is down: the test event is tried and retried.
    let (status, queued) = post(&server, &format!("{hooks}/{id}/test"), &json!({})).await;
    assert_eq!(status, 202, "{queued}");
    let log_path = format!("{hooks}/{id}/deliveries");
    let mut failed_attempts = 0;
    for _ in 0..100 {
        let (_, log) = server.get(&log_path, None).await;
        failed_attempts = log[0]["log"].as_array().map_or(0, Vec::len);
        if failed_attempts >= 3 {
            assert_eq!(log[0]["state"], "pending", "{log}");
            assert!(log[0]["log"][0]["status"].is_null(), "{log}");
            assert!(log[0]["log"][0]["error"].is_string(), "{log}");
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(
        failed_attempts >= 3,
        "no retries while the receiver was down"
    );

    // It comes up: the delivery arrives, signed, with its delivery id.
    let inbox: Inbox = Arc::default();
    let task = receiver(port, inbox.clone()).await;
    wait_until(&inbox, "the test event", |r| {
        r.iter().any(|x| x.event == "test")
    })
    .await;
    let got = inbox.lock().unwrap()[0].clone();
    assert_eq!(got.signature, expected_signature(&got.body));
    assert_eq!(
        got.delivery,
        queued["delivery"].as_i64().unwrap().to_string()
    );
    let body: Value = serde_json::from_slice(&got.body).unwrap();
    assert_eq!(
        (body["event"].clone(), body["installation"].clone()),
        (json!("test"), json!(INSTALLATION))
    );
    let (_, log) = server.get(&log_path, None).await;
    assert_eq!(log[0]["state"], "delivered", "{log}");
    let attempts = log[0]["log"].as_array().unwrap();
    assert_eq!(attempts.last().unwrap()["status"], 204);
    assert!(attempts.len() > failed_attempts.min(3));

    // Ten days, one of them far off: a flagged day and a recommendation change, each once.
    let days: Vec<Value> = (0..10)
        .map(|k| {
            let off = if k == 9 { 0.05 } else { 0.0 };
            json!({"day": format!("2026-12-{:02}", k + 1), "flight_id": format!("f{k}"),
                   "boresight": [0.4859 + 0.001 * ((k % 3) as f64 - 1.0), 0.0628, -0.1294 + off],
                   "boresight_sigma": [0.001, 0.001, 0.001]})
        })
        .collect();
    let import = json!({"angle_unit": "gon", "source": "archive", "days": days});
    let (status, body) = post(
        &server,
        &format!("/v1/installations/{INSTALLATION}/calibrations"),
        &import,
    )
    .await;
    assert_eq!(status, 200, "{body}");
    wait_until(&inbox, "the flagged day", |r| {
        !events(r, "day_flagged").is_empty() && !events(r, "recommendation_changed").is_empty()
    })
    .await;
    let flagged = events(&inbox.lock().unwrap(), "day_flagged");
    assert_eq!(flagged.len(), 1, "{flagged:?}");
    assert_eq!(flagged[0]["data"]["day"], "2026-12-10");
    assert!(
        flagged[0]["data"]["flags"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["parameter"] == "boresight.kappa")
    );
    let recommended = events(&inbox.lock().unwrap(), "recommendation_changed");
    let last = recommended.last().unwrap();
    assert!(
        last["data"]["recommended"]["boresight"]["kappa"]["value"].is_number(),
        "{last}"
    );
    // The same import again changes nothing and raises nothing. Events of the first import
    // may still be on their way (the analysis refreshes in the background): wait for quiet.
    let before = settle(&inbox).await;
    let (status, _) = post(
        &server,
        &format!("/v1/installations/{INSTALLATION}/calibrations"),
        &import,
    )
    .await;
    assert_eq!(status, 200);
    assert_eq!(settle(&inbox).await, before, "an alert raised twice");
    // Every delivery verifies.
    for r in inbox.lock().unwrap().iter() {
        assert_eq!(r.signature, expected_signature(&r.body), "{r:?}");
    }

    // A job that fails for good raises job_failed. Ingest and reruns refuse what the engine
    // cannot adjust (issue 10): full Ebner and Brown together are dependent, so the rerun asking
    // for them is a 422 naming the option. A job with those options can still reach a worker —
    // queued by an older dgcal, or written into the database by hand — and that one fails.
    let mut doc = sxb_named("sxb-w-op0");
    doc["installation"] = INSTALLATION.into();
    doc["flight_id"] = "brown-on-five-images".into();
    let (status, body) = server.post_flight(INSTALLATION, &doc, None).await;
    assert_eq!(status, 202, "{body}");
    let done = server.wait_for_job(body["job"].as_i64().unwrap()).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    let dependent = json!({"self_calibration": ["ebner12", "brown"]});
    let (status, body) = server
        .post_raw(
            &format!("/v1/installations/{INSTALLATION}/flights/brown-on-five-images/rerun"),
            serde_json::to_vec(&json!({ "adjustment": dependent })).unwrap(),
            None,
        )
        .await;
    assert_eq!(status, 422, "{body}");
    assert!(
        body["pointer"]
            .as_str()
            .is_some_and(|p| p.starts_with("/adjustment/self_calibration")),
        "{body}"
    );
    let db = sqlx::SqlitePool::connect(&server.settings.database_url)
        .await
        .unwrap();
    let job: i64 = sqlx::query_scalar(
        "insert into jobs (flight, max_attempts, options_override)
         select id, 1, ? from flights where flight_id = 'brown-on-five-images' returning id",
    )
    .bind(dependent.to_string())
    .fetch_one(&db)
    .await
    .unwrap();
    db.close().await;
    let done = server.wait_for_job(job).await;
    assert_eq!(done["state"], "failed", "{done}");
    wait_until(&inbox, "the failed job", |r| {
        !events(r, "job_failed").is_empty()
    })
    .await;
    let failed = events(&inbox.lock().unwrap(), "job_failed");
    assert_eq!(failed[0]["data"]["flight_id"], "brown-on-five-images");

    // Deleted: no more deliveries, the log stays.
    let response = server
        .client
        .delete(server.url(&format!("{hooks}/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 204);
    let (status, _) = post(&server, &format!("{hooks}/{id}/test"), &json!({})).await;
    assert_eq!(status, 409);
    let (status, log) = server.get(&log_path, None).await;
    assert_eq!(status, 200);
    assert!(log.as_array().unwrap().len() >= 4, "{log}");
    task.abort();
    server.stop().await;
}

/// A change point (CUSUM or χ² test) raises `change_point`; the event waits in the database's
/// outbox while the receiver is down, survives a restart of the service, and is delivered once
/// by the restarted one, with the delivery id the log showed before.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_change_point_waits_in_the_outbox_across_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let settings = service_support::test_settings(dir.path());
    let server = TestServer::start_with(settings.clone()).await;
    let port = free_port().await;
    let hooks = format!("/v1/installations/{INSTALLATION}/webhooks");
    create_installation(&server).await;
    let (status, hook) = post(
        &server,
        &hooks,
        &json!({
            "url": format!("http://127.0.0.1:{port}/hook"),
            "secret": SECRET,
            "events": ["change_point"],
            "retry": {"initial_delay_ms": 100, "max_delay_ms": 200, "max_attempts": 100}
        }),
    )
    .await;
    assert_eq!(status, 201, "{hook}");
    let log_path = format!("{hooks}/{}/deliveries", hook["id"]);

    // 20 quiet days (κ alternating ±0.001 gon), then κ 0.02 gon higher for good.
    let days: Vec<Value> = (0..26)
        .map(|k| {
            let kappa = -0.1294
                + if k >= 20 {
                    0.02
                } else if k % 2 == 0 {
                    0.001
                } else {
                    -0.001
                };
            json!({"day": format!("2026-11-{:02}", k + 1), "flight_id": format!("f{k}"),
                   "boresight": [0.4859, 0.0628, kappa],
                   "boresight_sigma": [0.001, 0.001, 0.001]})
        })
        .collect();
    server.import_days(INSTALLATION, "archive", days).await;
    let report = server.settled_stability(INSTALLATION).await;
    let change_days: Vec<&str> = report["days"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|d| {
            d["flags"]
                .as_array()
                .unwrap()
                .iter()
                .any(|f| f["kind"] == "cusum" || f["kind"] == "change_test")
        })
        .map(|d| d["day"].as_str().unwrap())
        .collect();
    assert!(
        !change_days.is_empty() && change_days.iter().all(|d| *d >= "2026-11-21"),
        "change points on {change_days:?}"
    );

    // The receiver is down: every change point is pending, tried at least twice.
    let mut pending = Vec::new();
    for _ in 0..200 {
        let (_, log) = server.get(&log_path, None).await;
        pending = log.as_array().unwrap().clone();
        if !pending.is_empty()
            && pending
                .iter()
                .all(|d| d["state"] == "pending" && d["log"].as_array().unwrap().len() >= 2)
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(!pending.is_empty(), "no change_point delivery queued");
    for d in &pending {
        assert_eq!(d["event"], "change_point", "{d}");
        assert_eq!(d["state"], "pending", "{d}");
        assert!(d["log"].as_array().unwrap().len() >= 2, "{d}");
    }
    let mut ids: Vec<String> = pending.iter().map(|d| d["id"].to_string()).collect();
    ids.sort();
    server.stop().await;

    // Restarted on the same database, with the receiver up: each delivered once.
    let inbox: Inbox = Arc::default();
    let task = receiver(port, inbox.clone()).await;
    let server = TestServer::start_with(settings).await;
    wait_until(&inbox, "the change points", |r| {
        events(r, "change_point").len() >= ids.len()
    })
    .await;
    settle(&inbox).await;
    let got = inbox.lock().unwrap().clone();
    let mut delivered: Vec<String> = got.iter().map(|r| r.delivery.clone()).collect();
    delivered.sort();
    assert_eq!(delivered, ids, "each pending delivery once, under its id");
    for r in &got {
        assert_eq!(r.event, "change_point");
        assert_eq!(r.signature, expected_signature(&r.body));
        let body: Value = serde_json::from_slice(&r.body).unwrap();
        assert!(
            change_days.contains(&body["data"]["day"].as_str().unwrap()),
            "{body}"
        );
        assert!(
            ["cusum", "change_test"].contains(&body["data"]["test"].as_str().unwrap()),
            "{body}"
        );
    }
    let (_, log) = server.get(&log_path, None).await;
    assert!(
        log.as_array()
            .unwrap()
            .iter()
            .all(|d| d["state"] == "delivered"),
        "{log}"
    );
    task.abort();
    server.stop().await;
}
