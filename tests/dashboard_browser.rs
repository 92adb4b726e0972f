//! The dashboard in a real headless browser (Debian's chromium): the page served by the running
//! service loads the paper's imported days through `/v1`, every chart holds one point per day,
//! and a screenshot is saved as an artifact (`$CARGO_TARGET_TMPDIR/dashboard.png`).
//!
//! Without `/usr/bin/chromium` the test fails, unless `DGCAL_SKIP_BROWSER=1` says to skip it.

mod service_support;

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{Value, json};
use service_support::TestServer;

const CHROMIUM: &str = "/usr/bin/chromium";

/// Day, table 2 (m), table 3 (gon), table 4 (gon), table 5 (m).
type PaperDay = (&'static str, [f64; 3], [f64; 3], [f64; 3], [f64; 3]);

#[rustfmt::skip]
const PAPER: [PaperDay; 8] = [
    ("2001-01-29", [0.183, 0.233, 0.148], [0.0079, 0.0053, 0.0086], [0.4851, 0.0702, -0.1349], [0.174, 0.091, 0.536]),
    ("2001-01-31", [0.151, 0.357, 0.077], [0.0066, 0.0079, 0.0053], [0.4805, 0.0656, -0.1278], [0.211, 0.066, 0.575]),
    ("2001-02-05", [0.274, 0.252, 0.103], [0.0021, 0.0066, 0.0109], [0.4882, 0.0607, -0.1124], [0.194, 0.112, 0.385]),
    ("2001-02-18", [0.197, 0.156, 0.118], [0.0058, 0.0034, 0.0226], [0.4880, 0.0617, -0.1431], [0.076, 0.170, 0.365]),
    ("2001-02-19", [0.090, 0.130, 0.050], [0.0052, 0.0051, 0.0439], [0.4782, 0.0689, -0.1207], [0.184, 0.167, 0.380]),
    ("2001-02-21", [0.226, 0.199, 0.135], [0.0029, 0.0061, 0.0052], [0.4901, 0.0563, -0.1289], [0.072, 0.078, 0.270]),
    ("2001-02-24", [0.223, 0.123, 0.184], [0.0029, 0.0059, 0.0069], [0.4870, 0.0629, -0.1328], [0.073, 0.077, 0.463]),
    ("2001-03-12", [0.136, 0.183, 0.122], [0.0051, 0.0051, 0.0076], [0.4900, 0.0557, -0.1348], [0.088, 0.094, 0.436]),
];

/// The value of `attribute` on the element whose start tag contains `marker`.
fn attribute(dom: &str, marker: &str, attribute: &str) -> Option<String> {
    let start = dom.find(marker)?;
    let tag_start = dom[..start].rfind('<')?;
    let tag_end = start + dom[start..].find('>')?;
    let tag = &dom[tag_start..tag_end];
    let key = format!("{attribute}=\"");
    let at = tag.find(&key)? + key.len();
    let len = tag[at..].find('"')?;
    Some(tag[at..at + len].to_string())
}

async fn chromium(profile: &Path, args: &[String]) -> std::process::Output {
    let mut command = tokio::process::Command::new(CHROMIUM);
    command
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--virtual-time-budget=5000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .kill_on_drop(true);
    tokio::time::timeout(Duration::from_secs(120), command.output())
        .await
        .expect("chromium did not finish within 120 s")
        .expect("chromium could not be started")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_renders_the_paper_days_in_headless_chromium() {
    if !Path::new(CHROMIUM).exists() {
        assert!(
            std::env::var("DGCAL_SKIP_BROWSER").is_ok_and(|v| v == "1"),
            "{CHROMIUM} is missing: install it (`apt-get install -y chromium`) or set \
             DGCAL_SKIP_BROWSER=1 to skip the browser test"
        );
        return;
    }
    let server = TestServer::start(|_| {}).await;
    let days: Vec<Value> = PAPER
        .iter()
        .map(|(day, pos, att, bore, dg)| {
            json!({"day": day, "boresight": bore, "eo_std_position_m": pos,
                   "eo_std_attitude": att, "dg_forecast_rms_m": dg})
        })
        .collect();
    let body = json!({"angle_unit": "gon", "source": "cramer-stallmann-2001", "days": days});
    let (status, answer) = server
        .post_raw(
            "/v1/installations/rmk-top30/calibrations",
            serde_json::to_vec(&body).unwrap(),
            None,
        )
        .await;
    assert_eq!(status, 200, "{answer}");

    let profile = tempfile::tempdir().unwrap();
    let page = server.url("/?installation=rmk-top30");
    let output = chromium(profile.path(), &["--dump-dom".into(), page.clone()]).await;
    let dom = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success() && dom.contains("<body"),
        "chromium failed: {}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    assert_eq!(
        attribute(&dom, "<body", "data-ready").as_deref(),
        Some("true"),
        "the page did not finish loading: {}",
        attribute(&dom, "id=\"status\"", "class").unwrap_or_default()
    );
    for chart in [
        "chart-omega",
        "chart-phi",
        "chart-kappa",
        "chart-eo-position",
        "chart-eo-attitude",
        "chart-dg",
    ] {
        assert_eq!(
            attribute(&dom, &format!("id=\"{chart}\""), "data-points").as_deref(),
            Some("8"),
            "{chart} does not hold the 8 days"
        );
    }

    // The screenshot artifact, of the same page.
    let shot: PathBuf = Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard.png");
    let _ = std::fs::remove_file(&shot);
    let output = chromium(
        profile.path(),
        &[
            format!("--screenshot={}", shot.display()),
            "--window-size=1400,1800".into(),
            page,
        ],
    )
    .await;
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let png = std::fs::read(&shot).expect("no screenshot written");
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 10_000,
        "not a screenshot: {} bytes",
        png.len()
    );
    server.stop().await;
}

#[tokio::test]
async fn the_dashboard_files_are_served_with_their_types() {
    let server = TestServer::start(|_| {}).await;
    for (path, kind, needle) in [
        ("/", "text/html", "/dashboard/app.js"),
        ("/dashboard/", "text/html", "<svg id=\"chart-kappa\""),
        ("/dashboard/app.js", "text/javascript", "/v1/installations"),
        ("/dashboard/style.css", "text/css", "{"),
    ] {
        let response = server.client.get(server.url(path)).send().await.unwrap();
        assert_eq!(response.status(), 200, "{path}");
        let content_type = response.headers()["content-type"]
            .to_str()
            .unwrap()
            .to_string();
        assert!(content_type.starts_with(kind), "{path}: {content_type}");
        let text = response.text().await.unwrap();
        assert!(text.contains(needle), "{path} lacks {needle:?}");
        // Air-gapped: nothing is fetched from another host.
        assert!(
            !text.contains("https://"),
            "{path} refers to an external URL"
        );
    }
    server.stop().await;
}

/// Whether the browser tests can run here (else they must be skipped explicitly).
fn browser_available() -> bool {
    if Path::new(CHROMIUM).exists() {
        return true;
    }
    assert!(
        std::env::var("DGCAL_SKIP_BROWSER").is_ok_and(|v| v == "1"),
        "{CHROMIUM} is missing: install it (`apt-get install -y chromium`) or set \
         DGCAL_SKIP_BROWSER=1 to skip the browser test"
    );
    false
}

/// The text of the element with `id`.
fn text_of(dom: &str, id: &str) -> Option<String> {
    let marker = format!("id=\"{id}\"");
    let start = dom.find(&marker)?;
    let open_end = start + dom[start..].find('>')? + 1;
    let close = open_end + dom[open_end..].find('<')?;
    Some(dom[open_end..close].to_string())
}

/// Loads `path` in headless Chromium: its DOM, and a screenshot saved as `shot` (checked to be a
/// real PNG).
async fn render(server: &TestServer, path: &str, shot: &str) -> String {
    let profile = tempfile::tempdir().unwrap();
    let page = server.url(path);
    let output = chromium(profile.path(), &["--dump-dom".into(), page.clone()]).await;
    let dom = String::from_utf8_lossy(&output.stdout).to_string();
    assert!(
        output.status.success() && dom.contains("<body"),
        "chromium failed on {path}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let file: PathBuf = Path::new(env!("CARGO_TARGET_TMPDIR")).join(shot);
    let _ = std::fs::remove_file(&file);
    let output = chromium(
        profile.path(),
        &[
            format!("--screenshot={}", file.display()),
            "--window-size=1200,2400".into(),
            page,
        ],
    )
    .await;
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let png = std::fs::read(&file).expect("no screenshot written");
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 10_000,
        "{shot}: {} bytes",
        png.len()
    );
    dom
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_long_term_report_renders_table_4_and_figure_7_in_headless_chromium() {
    if !browser_available() {
        return;
    }
    let server = TestServer::start(|_| {}).await;
    let days: Vec<Value> = PAPER
        .iter()
        .map(|(day, pos, att, bore, dg)| {
            json!({"day": day, "boresight": bore, "eo_std_position_m": pos,
                   "eo_std_attitude": att, "dg_forecast_rms_m": dg})
        })
        .collect();
    let body = json!({"angle_unit": "gon", "source": "cramer-stallmann-2001", "days": days});
    let (status, answer) = server
        .post_raw(
            "/v1/installations/rmk-top30/calibrations",
            serde_json::to_vec(&body).unwrap(),
            None,
        )
        .await;
    assert_eq!(status, 200, "{answer}");
    let (status, _) = server
        .put(
            "/v1/installations/rmk-top30",
            &json!({"display_angle_unit": "mgon"}),
            None,
        )
        .await;
    assert_eq!(status, 200);
    let report = server.settled_stability("rmk-top30").await;

    let dom = render(
        &server,
        "/v1/installations/rmk-top30/report.html",
        "long-term-report.png",
    )
    .await;
    assert_eq!(
        attribute(&dom, "<body", "data-report").as_deref(),
        Some("installation")
    );
    assert_eq!(text_of(&dom, "unit").as_deref(), Some("mgon"));
    assert_eq!(text_of(&dom, "days").as_deref(), Some("8"));
    // The recommendation as the JSON report has it, in mgon with 2 decimals.
    for angle in ["omega", "phi", "kappa"] {
        let value = report["recommended"]["boresight"][angle]["value"]
            .as_f64()
            .unwrap();
        assert_eq!(
            text_of(&dom, &format!("recommended-{angle}")),
            Some(format!("{value:.2}")),
            "{angle}"
        );
        assert_eq!(
            attribute(&dom, &format!("id=\"figure-7-{angle}\""), "data-points").as_deref(),
            Some("8"),
            "figure 7 {angle}"
        );
    }
    // Table 4: the mean of all days' ω (paper: 0.4858875 gon = 485.89 mgon).
    assert!(dom.contains(">485.89<"), "table 4 lacks the mean ω");
    assert!(
        dom.contains("rolling mean ± the rolling sample STD"),
        "band not explained"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_flight_report_renders_its_tables_in_headless_chromium() {
    if !browser_available() {
        return;
    }
    let server = TestServer::start(|_| {}).await;
    let options = dgcal::simulate::PaperOptions::default();
    let sim = dgcal::simulate::paper_days(&options, 1, 5).remove(0);
    let doc = serde_json::to_value(&sim.document).unwrap();
    let installation = options.installation.clone();
    let (status, body) = server.post_flight(&installation, &doc, None).await;
    assert_eq!(status, 202, "{body}");
    let done = server.wait_for_job(body["job"].as_i64().unwrap()).await;
    assert_eq!(done["state"], "succeeded", "{done}");
    server.settled_stability(&installation).await;
    let flight_id = sim.document.flight_id.clone();
    let (_, result) = server
        .get(
            &format!("/v1/installations/{installation}/flights/{flight_id}/result"),
            None,
        )
        .await;

    let dom = render(
        &server,
        &format!("/v1/installations/{installation}/flights/{flight_id}/report.html"),
        "flight-report.png",
    )
    .await;
    assert_eq!(
        attribute(&dom, "<body", "data-report").as_deref(),
        Some("flight")
    );
    let sigma0 = result["sigma0"].as_f64().unwrap();
    assert_eq!(text_of(&dom, "sigma0"), Some(format!("{sigma0:.3}")));
    assert_eq!(
        text_of(&dom, "redundancy"),
        Some(result["redundancy"].as_i64().unwrap().to_string())
    );
    // Table 1 in gon (the default display unit), 5 decimals.
    for angle in ["omega", "phi", "kappa"] {
        let v = result["boresight"][angle]["value"].as_f64().unwrap();
        assert!(
            dom.contains(&format!(">{v:.5}<")),
            "boresight {angle} {v:.5} missing"
        );
    }
    for table in ["boresight", "eo-differences", "check-rms"] {
        assert!(dom.contains(&format!("id=\"{table}\"")), "{table} missing");
    }
    server.stop().await;
}
