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

/// `text` as Chromium's DOM dump writes it in an element (`&`, `<`, `>` escaped).
fn html_text(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Issue 12's dashboard items, each read from the page as a user sees it without a click: the
/// main page lists every installation with its status (as `/v1/overview` has it), the compare
/// view holds both series, the days table shows flag reasons and imported badges and pages
/// through every day, every plot names its unit, the band legend says what the band is, a
/// zoom separates days, and arc seconds and mgon convert the report's values.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_shows_status_paging_reasons_units_zoom_and_comparison() {
    if !browser_available() {
        return;
    }
    let server = TestServer::start(|_| {}).await;
    // fleet-a: 63 days up to yesterday, the paper's eight days over and over (its Feb 18/19
    // κ STDs flag two days in eight), the boresight a little off each day.
    let today = chrono::Utc::now().date_naive();
    let first = today - chrono::Days::new(63);
    let recent: Vec<Value> = (0..63u64)
        .map(|i| {
            let (_, pos, att, bore, dg) = PAPER[i as usize % 8];
            let wiggle = ((i * 37 % 11) as f64 - 5.0) * 2e-4;
            json!({"day": (first + chrono::Days::new(i)).to_string(),
                   "boresight": [bore[0] + wiggle, bore[1] - wiggle, bore[2] + 0.5 * wiggle],
                   "eo_std_position_m": pos, "eo_std_attitude": att, "dg_forecast_rms_m": dg})
        })
        .collect();
    server.import_days("fleet-a", "archive-2024", recent).await;
    let paper: Vec<Value> = PAPER
        .iter()
        .map(|(day, pos, att, bore, dg)| {
            json!({"day": day, "boresight": bore, "eo_std_position_m": pos,
                   "eo_std_attitude": att, "dg_forecast_rms_m": dg})
        })
        .collect();
    server
        .import_days("fleet-b", "cramer-stallmann-2001", paper)
        .await;
    let report = server.settled_stability("fleet-a").await;
    server.settled_stability("fleet-b").await;
    let days = report["days"].as_array().unwrap();
    assert_eq!(days.len(), 63);

    // The main page: both installations with their status, as /v1/overview reports it.
    let (status, overview) = server.get("/v1/overview", None).await;
    assert_eq!(status, 200, "{overview}");
    let a = overview
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["installation"] == "fleet-a")
        .unwrap();
    let month_ago = (today - chrono::Days::new(30)).to_string();
    let recent_days: Vec<&Value> = days
        .iter()
        .filter(|d| d["day"].as_str().unwrap() > month_ago.as_str())
        .collect();
    let accepted = recent_days
        .iter()
        .filter(|d| d["excluded"] == false)
        .count();
    let flagged = recent_days
        .iter()
        .filter(|d| !d["flags"].as_array().unwrap().is_empty())
        .count();
    assert_eq!(recent_days.len(), 29, "days after {month_ago}");
    assert_eq!(a["accepted_30d"], accepted, "{a}");
    assert_eq!(a["flagged_30d"], flagged, "{a}");
    assert!(flagged > 0 && accepted > 0, "{a}");
    let yesterday = (today - chrono::Days::new(1)).to_string();
    assert_eq!(a["last_day"], yesterday.as_str());
    let age = a["recommendation_age_days"].as_i64().unwrap();
    assert!((1..=3).contains(&age), "{a}");
    let dom = render(&server, "/", "dashboard-installations.png").await;
    assert_eq!(
        attribute(&dom, "<body", "data-ready").as_deref(),
        Some("true")
    );
    assert_eq!(
        attribute(&dom, "id=\"installations\"", "data-count").as_deref(),
        Some("2")
    );
    let status_line = format!(
        "last day {yesterday} · 30 days: {accepted} accepted, {flagged} flagged · \
         recommendation {age} days old"
    );
    assert!(
        dom.contains(&status_line),
        "main page lacks {status_line:?}"
    );
    assert!(dom.contains(">fleet-b<"), "main page lacks fleet-b");

    // The comparison of the two installations' boresight series.
    let dom = render(
        &server,
        "/#/compare/fleet-a/fleet-b",
        "dashboard-compare.png",
    )
    .await;
    assert_eq!(
        attribute(&dom, "<body", "data-ready").as_deref(),
        Some("true")
    );
    for angle in ["omega", "phi", "kappa"] {
        assert_eq!(
            attribute(&dom, &format!("id=\"compare-{angle}\""), "data-points").as_deref(),
            Some("71"),
            "compare {angle}: 63 + 8 days"
        );
    }
    assert!(dom.contains("■ fleet-a") && dom.contains("■ fleet-b"));

    // One installation: the newest 50 days, their reasons and badges, units, band legend.
    let dom = render(&server, "/?installation=fleet-a", "dashboard-fleet-a.png").await;
    assert_eq!(
        attribute(&dom, "<body", "data-ready").as_deref(),
        Some("true")
    );
    assert_eq!(
        text_of(&dom, "page-info").as_deref(),
        Some("days 1–50 of 63 (page 1 of 2)")
    );
    assert_eq!(
        attribute(&dom, "<tbody", "data-rows").as_deref(),
        Some("50")
    );
    assert_eq!(dom.matches("imported: archive-2024").count(), 50);
    assert!(dom.contains("class=\"dots imported\""), "no imported dots");
    let newest_flagged = days
        .iter()
        .rev()
        .take(50)
        .find(|d| !d["flags"].as_array().unwrap().is_empty())
        .expect("a flagged day among the newest 50");
    for flag in newest_flagged["flags"].as_array().unwrap() {
        let shown = format!(
            "{} ({}): </b>{}",
            flag["kind"].as_str().unwrap().replace('_', " "),
            flag["parameter"].as_str().unwrap(),
            html_text(flag["message"].as_str().unwrap())
        );
        assert!(dom.contains(&shown), "the table lacks the reason {shown:?}");
    }
    let window = report["window_days"].as_u64().unwrap();
    assert_eq!(
        text_of(&dom, "band-definition"),
        Some(format!(
            "rolling mean ± 1 sample STD of the accepted days in the trailing {window} days \
             (per segment)"
        ))
    );
    for label in [
        "Δω − mean [gon]",
        "Δφ − mean [gon]",
        "Δκ − mean [gon]",
        "STD [m]",
        "STD [gon]",
        "RMS [m]",
    ] {
        assert!(
            dom.contains(&format!("class=\"y-label\">{label}<")),
            "no axis {label:?}"
        );
    }
    assert!(dom.matches("<span class=\"unit\">gon</span>").count() >= 6);

    // Page 2: the oldest 13 days.
    let dom = render(
        &server,
        "/?installation=fleet-a&page=2",
        "dashboard-page-2.png",
    )
    .await;
    assert_eq!(
        text_of(&dom, "page-info").as_deref(),
        Some("days 51–63 of 63 (page 2 of 2)")
    );
    assert_eq!(
        attribute(&dom, "<tbody", "data-rows").as_deref(),
        Some("13")
    );
    assert!(
        dom.contains(&format!(">{}<", first)),
        "page 2 lacks the first day"
    );

    // A zoom on 10 days keeps 10 points on each plot.
    let (from, to) = (first + chrono::Days::new(20), first + chrono::Days::new(29));
    let dom = render(
        &server,
        &format!("/?installation=fleet-a&from={from}&to={to}"),
        "dashboard-zoom.png",
    )
    .await;
    for chart in [
        "chart-omega",
        "chart-phi",
        "chart-kappa",
        "chart-eo-position",
        "chart-dg",
    ] {
        assert_eq!(
            attribute(&dom, &format!("id=\"{chart}\""), "data-points").as_deref(),
            Some("10"),
            "{chart} zoomed to {from}…{to}"
        );
    }

    // Arc seconds and mgon: units everywhere, the recommendation converted from gon.
    for (unit, per_gon) in [("arcsec", 3240.0), ("mgon", 1000.0)] {
        let dom = render(
            &server,
            &format!("/?installation=fleet-a&unit={unit}"),
            &format!("dashboard-{unit}.png"),
        )
        .await;
        assert!(dom.contains(&format!("class=\"y-label\">Δκ − mean [{unit}]<")));
        assert!(dom.contains(&format!("class=\"y-label\">STD [{unit}]<")));
        assert!(
            dom.matches(&format!("<span class=\"unit\">{unit}</span>"))
                .count()
                >= 6
        );
        assert!(dom.contains(&format!("Recommended calibration [{unit}]")));
        for angle in ["omega", "phi", "kappa"] {
            let gon = report["recommended"]["boresight"][angle]["value"]
                .as_f64()
                .unwrap();
            let shown = format!(">{:.2}<", gon * per_gon);
            assert!(
                dom.contains(&shown),
                "{unit}: no recommended {angle} {shown}"
            );
        }
    }
    server.stop().await;
}
