//! Shared by the `service_*` integration tests: a real server on an ephemeral port with a
//! temporary database, flight documents, and JSON helpers.
#![allow(dead_code, reason = "each test binary uses a different part")]

use std::net::SocketAddr;
use std::time::Duration;

use dgcal::app::Application;
use dgcal::settings::Settings;
use serde_json::Value;
use tokio_util::sync::CancellationToken;

/// Set to true once the engine adjusts the shared SXB flight: the tests then insist on
/// `succeeded` instead of deriving the expectation from the engine.
pub const REQUIRE_ENGINE_SUCCESS: bool = true;

/// The real aerial block of `../shared/external/sxb/` (a valid `dgcal.flight/1` document).
pub fn sxb_document() -> Value {
    sxb_named("sxb-w-op0")
}

/// One of the SXB flights by name: `sxb-w-op0` (5 images, control only) or `sxb-wsmart`
/// (with 365 tie points, ~10× the work).
pub fn sxb_named(name: &str) -> Value {
    let path = format!(
        "{}/../shared/external/sxb/{name}.flight.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap()
}

/// The SXB flight re-labelled: another installation, flight id and day.
pub fn flight(installation: &str, flight_id: &str, day: &str) -> Value {
    let mut doc = sxb_document();
    doc["installation"] = installation.into();
    doc["flight_id"] = flight_id.into();
    doc["day"] = day.into();
    doc
}

/// The state a job on `doc` must end in: what the engine, called directly, makes of it.
pub fn expected_state(doc: &Value) -> &'static str {
    let bytes = serde_json::to_vec(doc).unwrap();
    let settings = Settings::defaults();
    let outcome = dgcal::flight::parse_flight(&bytes, &settings.defaults.flight_defaults())
        .map_err(|e| e.to_string())
        .and_then(|f| dgcal::adjust::adjust(&f).map_err(|e| e.to_string()));
    assert!(
        !REQUIRE_ENGINE_SUCCESS || outcome.is_ok(),
        "the engine refuses the SXB flight: {outcome:?}"
    );
    if outcome.is_ok() {
        "succeeded"
    } else {
        "failed"
    }
}

/// A running in-process server.
pub struct TestServer {
    pub addr: SocketAddr,
    pub client: reqwest::Client,
    pub settings: Settings,
    /// The server's store (its fault injector for the storage-fault tests).
    pub store: dgcal::store::Store,
    shutdown: CancellationToken,
    task: tokio::task::JoinHandle<anyhow::Result<()>>,
    _dir: Option<tempfile::TempDir>,
}

/// Settings for a test: loopback port 0, a fresh SQLite file in `dir`, 2 workers, fast polls.
pub fn test_settings(dir: &std::path::Path) -> Settings {
    let mut s = Settings::defaults();
    s.listen = "127.0.0.1:0".parse().unwrap();
    s.database_url = format!("sqlite://{}", dir.join("dgcal.sqlite3").display());
    s.workers = 2;
    s.poll_interval_ms = 20;
    s.drain_timeout_ms = 5_000;
    s
}

impl TestServer {
    /// Starts the real application with `configure` applied to the test settings.
    pub async fn start(configure: impl FnOnce(&mut Settings)) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let mut settings = test_settings(dir.path());
        configure(&mut settings);
        let mut server = Self::start_with(settings).await;
        server._dir = Some(dir);
        server
    }

    pub async fn start_with(settings: Settings) -> Self {
        let app = Application::build(settings.clone()).await.unwrap();
        let addr = app.local_addr().unwrap();
        let store = app.store().clone();
        let shutdown = CancellationToken::new();
        let task = tokio::spawn(app.run(shutdown.clone()));
        Self {
            addr,
            client: reqwest::Client::new(),
            settings,
            store,
            shutdown,
            task,
            _dir: None,
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// Posts a flight document as `installation`; returns status and body.
    pub async fn post_flight(
        &self,
        installation: &str,
        doc: &Value,
        token: Option<&str>,
    ) -> (u16, Value) {
        let body = serde_json::to_vec(doc).unwrap();
        self.post_raw(
            &format!("/v1/installations/{installation}/flights"),
            body,
            token,
        )
        .await
    }

    pub async fn post_raw(&self, path: &str, body: Vec<u8>, token: Option<&str>) -> (u16, Value) {
        let mut request = self
            .client
            .post(self.url(path))
            .header("content-type", "application/json")
            .body(body);
        if let Some(token) = token {
            request = request.bearer_auth(token);
        }
        into_json(request.send().await.unwrap()).await
    }

    pub async fn get(&self, path: &str, token: Option<&str>) -> (u16, Value) {
        let mut request = self.client.get(self.url(path));
        if let Some(token) = token {
            request = request.bearer_auth(token);
        }
        into_json(request.send().await.unwrap()).await
    }

    /// The body of an unauthenticated GET as text (metrics, stored sources).
    pub async fn get_text(&self, path: &str) -> String {
        let response = self.client.get(self.url(path)).send().await.unwrap();
        response.text().await.unwrap()
    }

    pub async fn put(&self, path: &str, body: &Value, token: Option<&str>) -> (u16, Value) {
        let mut request = self.client.put(self.url(path)).json(body);
        if let Some(token) = token {
            request = request.bearer_auth(token);
        }
        into_json(request.send().await.unwrap()).await
    }

    /// Imports per-day calibrations in gon from `source` (`POST …/calibrations`), asserting 200.
    pub async fn import_days(&self, installation: &str, source: &str, days: Vec<Value>) {
        let body = serde_json::json!({"angle_unit": "gon", "source": source, "days": days});
        let (status, answer) = self
            .post_raw(
                &format!("/v1/installations/{installation}/calibrations"),
                serde_json::to_vec(&body).unwrap(),
                None,
            )
            .await;
        assert_eq!(status, 200, "{answer}");
    }

    /// Polls a job until it leaves queued/running.
    pub async fn wait_for_job(&self, job: i64) -> Value {
        wait_for_job(&self.client, &self.url(""), job).await
    }

    /// The stability report of `installation` once its DG forecasts are current (the service
    /// refreshes them in the background after each result, review, import or event).
    pub async fn settled_stability(&self, installation: &str) -> Value {
        let path = format!("/v1/installations/{installation}/stability");
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        loop {
            let (status, report) = self.get(&path, None).await;
            assert_eq!(status, 200, "{report}");
            if report["dg_forecast_summary"]["refreshing"] == false {
                return report;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "forecasts of {installation} still refreshing after 60 s"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Graceful stop; returns once the application has ended.
    pub async fn stop(self) {
        self.shutdown.cancel();
        tokio::time::timeout(Duration::from_secs(20), self.task)
            .await
            .unwrap()
            .unwrap()
            .unwrap();
    }
}

/// Status and JSON body (Null where the body is not JSON).
pub async fn into_json(response: reqwest::Response) -> (u16, Value) {
    let status = response.status().as_u16();
    let bytes = response.bytes().await.unwrap();
    (
        status,
        serde_json::from_slice(&bytes).unwrap_or(Value::Null),
    )
}

pub async fn wait_for_job(client: &reqwest::Client, base: &str, job: i64) -> Value {
    for _ in 0..1500 {
        let response = client
            .get(format!("{base}/v1/jobs/{job}"))
            .send()
            .await
            .unwrap();
        let (status, body) = into_json(response).await;
        assert_eq!(status, 200, "{body}");
        if body["state"] == "succeeded" || body["state"] == "failed" {
            return body;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("job {job} did not finish");
}

/// Asserts a problem+json body with `status` and, where given, `pointer`.
#[track_caller]
pub fn assert_problem(status: u16, body: &Value, expected: u16, pointer: Option<&str>) {
    assert_eq!(status, expected, "{body}");
    assert_eq!(body["status"], expected, "{body}");
    assert!(
        body["type"].as_str().is_some_and(|t| !t.is_empty()),
        "{body}"
    );
    assert!(
        body["title"].is_string() && body["detail"].is_string(),
        "{body}"
    );
    if let Some(pointer) = pointer {
        assert_eq!(body["pointer"], pointer, "{body}");
    }
}

/// A free loopback port (nothing listens on it once this returns).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// `dgcal serve` as a child process on `port` over `db`: one worker, warnings only, output
/// dropped; `env` adds or overrides `DGCAL_…` settings.
pub fn spawn_serve(db: &str, port: u16, env: &[(&str, &str)]) -> std::process::Child {
    std::process::Command::new(env!("CARGO_BIN_EXE_dgcal"))
        .args([
            "serve",
            "--listen",
            &format!("127.0.0.1:{port}"),
            "--database",
            db,
        ])
        .env("DGCAL_WORKERS", "1")
        .env("DGCAL_LOG_FILTER", "warn")
        .envs(env.iter().copied())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("the dgcal binary starts")
}

/// Waits until the child's `/readyz` answers 200; fails if it exits first.
pub async fn wait_ready(client: &reqwest::Client, base: &str, child: &mut std::process::Child) {
    for _ in 0..1000 {
        if let Ok(response) = client.get(format!("{base}/readyz")).send().await
            && response.status() == 200
        {
            return;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "dgcal serve exited early"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("dgcal serve did not become ready");
}

/// The SXB block with tie points (tens of ms per adjustment), re-labelled.
pub fn sxb_flight(installation: &str, flight_id: &str) -> Value {
    let mut doc = sxb_named("sxb-wsmart");
    doc["installation"] = installation.into();
    doc["flight_id"] = flight_id.into();
    doc
}

/// The PostgreSQL server of the PostgreSQL tests (`POSTGRES_TEST_URL`, set by `.ci/run`).
pub fn postgres_test_server() -> Option<String> {
    std::env::var("POSTGRES_TEST_URL")
        .ok()
        .filter(|s| !s.is_empty())
}

/// A new, empty database `name` on `server` (dropped first if it exists); its URL.
pub async fn fresh_postgres(server: &str, name: &str) -> String {
    let admin = sqlx::PgPool::connect(server).await.unwrap();
    for statement in [
        format!("drop database if exists {name}"),
        format!("create database {name}"),
    ] {
        sqlx::query(sqlx::AssertSqlSafe(statement))
            .execute(&admin)
            .await
            .unwrap();
    }
    admin.close().await;
    let o = <sqlx::postgres::PgConnectOptions as std::str::FromStr>::from_str(server).unwrap();
    format!(
        "postgres://{}@{}:{}/{name}",
        o.get_username(),
        o.get_host(),
        o.get_port()
    )
}
