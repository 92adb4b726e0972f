//! Issue 12 through the real server: installation settings (display unit, acceptance
//! thresholds) validated and versioned; every report, CSV and series in the installation's
//! unit whatever unit the data came in; withdrawal and restoration of a flight with the day
//! recomputed; `GET /v1/jobs`; the 409 naming the fields that differ; the Prometheus gauges.

mod service_support;

use dgcal::simulate::{PaperOptions, paper_days};
use serde_json::{Value, json};
use service_support::{TestServer, assert_problem, flight};

const INSTALLATION: &str = "rmk-top30";
const GON_TO_ARCSEC: f64 = 3240.0;

/// Ten imported days around the seed paper's boresight (gon), day 8 with κ 0.03 gon off.
fn import(unit: &str, scale: f64, first_day: u32) -> Value {
    let noise = [0.002, -0.001, 0.0015, -0.002, 0.0005];
    let days: Vec<Value> = (0..10)
        .map(|k| {
            let kappa = -0.1294 + noise[(k + 2) % 5] + if k == 8 { 0.03 } else { 0.0 };
            json!({
                "day": format!("2026-11-{:02}", first_day + k as u32),
                "flight_id": format!("f{k}"),
                "boresight": [(0.4859 + noise[k % 5]) * scale, (0.0628 + noise[(k + 1) % 5]) * scale, kappa * scale],
                "boresight_sigma": vec![0.001 * scale; 3],
                "eo_std_position_m": [0.1, 0.1, 0.1],
            })
        })
        .collect();
    json!({"angle_unit": unit, "source": "archive", "days": days})
}

async fn post(server: &TestServer, path: &str, body: &Value) -> (u16, Value) {
    server
        .post_raw(path, serde_json::to_vec(body).unwrap(), None)
        .await
}

fn day<'a>(report: &'a Value, d: &str) -> &'a Value {
    report["days"]
        .as_array()
        .unwrap()
        .iter()
        .find(|x| x["day"] == d)
        .unwrap_or_else(|| panic!("no day {d}"))
}

#[tokio::test]
async fn settings_are_validated_versioned_and_decide_the_unit_and_the_thresholds() {
    let server = TestServer::start(|_| {}).await;
    let path = format!("/v1/installations/{INSTALLATION}");
    let settings = json!({
        "display_angle_unit": "arcsec",
        "acceptance": {"boresight": {"tolerance": [60, 60, 60], "unit": "arcsec"}}
    });
    let (status, body) = server.put(&path, &settings, None).await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(body["settings_revision"], 1);

    // Refused with the pointer of the field; nothing half-stored.
    for (bad, pointer) in [
        (
            json!({"acceptance": {"boresight": {"tolerance": [60, -1, 60], "unit": "arcsec"}}}),
            "/acceptance/boresight/tolerance/1",
        ),
        (
            json!({"acceptance": {"sigma0_max": 0.5}}),
            "/acceptance/sigma0_max",
        ),
        (json!({"display_angle_unit": "grad"}), "/display_angle_unit"),
        (
            json!({"acceptance": {"boresight": {"tolerance": [1, 1, 1], "unit": "furlong"}}}),
            "/acceptance/boresight/unit",
        ),
    ] {
        let (status, body) = server.put(&path, &bad, None).await;
        assert_problem(status, &body, 422, Some(pointer));
    }
    let (_, history) = server.get(&format!("{path}/settings/history"), None).await;
    let history = history.as_array().unwrap();
    assert_eq!(history.len(), 1);
    assert_eq!(history[0]["revision"], 1);
    assert_eq!(history[0]["changed_by"], "anonymous");
    assert_eq!(history[0]["settings"]["display_angle_unit"], "arcsec");

    // Days imported in degrees: the report stays in arc seconds.
    let (status, body) = post(
        &server,
        &format!("{path}/calibrations"),
        &import("deg", 0.9, 1),
    )
    .await;
    assert_eq!(status, 200, "{body}");
    let report = server.settled_stability(INSTALLATION).await;
    assert_eq!(report["angle_unit"], "arcsec");
    let omega = day(&report, "2026-11-01")["boresight"]["omega"]["value"]
        .as_f64()
        .unwrap();
    assert!(
        (omega - (0.4859 + 0.002) * GON_TO_ARCSEC).abs() < 1e-6,
        "{omega}"
    );
    // κ of day 8 is 0.03 gon = 97″ off: beyond the 60″ tolerance, with the excess stated.
    let flag = day(&report, "2026-11-09")["flags"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["kind"] == "acceptance_threshold")
        .cloned()
        .unwrap_or_else(|| panic!("{}", day(&report, "2026-11-09")));
    assert_eq!(flag["parameter"], "boresight.kappa");
    assert_eq!(flag["unit"], "arcsec");
    assert_eq!(flag["threshold"], 60.0);
    assert!(flag["excess"].as_f64().unwrap() > 30.0, "{flag}");
    assert_eq!(day(&report, "2026-11-09")["excluded"], true);

    // CSV and series say their unit.
    let csv = server
        .client
        .get(server.url(&format!("{path}/stability")))
        .header("accept", "text/csv")
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        csv.starts_with("day,flights,segment,omega_arcsec,omega_sigma_arcsec,"),
        "{csv}"
    );
    let (_, rows) = server
        .get(&format!("{path}/series?parameter=boresight.kappa"), None)
        .await;
    assert!(
        rows.as_array()
            .unwrap()
            .iter()
            .all(|r| r["unit"] == "arcsec"),
        "{rows}"
    );
    let (_, rec) = server.get(&format!("{path}/recommendation"), None).await;
    assert_eq!(rec["angle_unit"], "arcsec", "{rec}");

    // A second version: mgon, no boresight tolerance. The report follows, the history grows.
    let (status, body) = server
        .put(&path, &json!({"display_angle_unit": "mgon"}), None)
        .await;
    assert_eq!(
        (status, body["settings_revision"].clone()),
        (200, json!(2)),
        "{body}"
    );
    let report = server.settled_stability(INSTALLATION).await;
    assert_eq!(report["angle_unit"], "mgon");
    let kappa = day(&report, "2026-11-01")["boresight"]["kappa"]["value"]
        .as_f64()
        .unwrap();
    assert!(
        (kappa - (-0.1294 + 0.0015) * 1000.0).abs() < 1e-6,
        "{kappa}"
    );
    assert!(
        !day(&report, "2026-11-09")["flags"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f["kind"] == "acceptance_threshold")
    );
    let (_, history) = server.get(&format!("{path}/settings/history"), None).await;
    assert_eq!(history.as_array().unwrap().len(), 2);

    // The gauges of the installation, for Alertmanager.
    let metrics = server.get_text("/metrics").await;
    for gauge in [
        "dgcal_stability_days_since_accepted{installation=\"rmk-top30\"}",
        "dgcal_stability_flagged_days_30d{installation=\"rmk-top30\"}",
        "dgcal_stability_boresight_deviation_sigma{",
    ] {
        assert!(metrics.contains(gauge), "{gauge} missing");
    }
    server.stop().await;
}

/// Posts simulated paper days re-dated to one day (two flights on it) and waits for them.
async fn two_flights_on_one_day(server: &TestServer) -> Vec<String> {
    two_flights_on_one_day_in(server, INSTALLATION).await
}

async fn two_flights_on_one_day_in(server: &TestServer, installation: &str) -> Vec<String> {
    let options = PaperOptions {
        installation: installation.into(),
        kappa_jump: false,
        ..PaperOptions::default()
    };
    let mut ids = Vec::new();
    let mut jobs = Vec::new();
    for (k, sim) in paper_days(&options, 2, 11).into_iter().enumerate() {
        let mut doc = serde_json::to_value(&sim.document).unwrap();
        doc["day"] = "2001-03-01".into();
        doc["flight_id"] = format!("flight-{k}").into();
        let (status, body) = server.post_flight(installation, &doc, None).await;
        assert_eq!(status, 202, "{body}");
        jobs.push(body["job"].as_i64().unwrap());
        ids.push(format!("flight-{k}"));
    }
    for job in jobs {
        assert_eq!(server.wait_for_job(job).await["state"], "succeeded");
    }
    ids
}

#[tokio::test]
async fn a_withdrawn_flight_leaves_the_day_and_comes_back_on_restore() {
    let server = TestServer::start(|_| {}).await;
    let ids = two_flights_on_one_day(&server).await;
    let report = server.settled_stability(INSTALLATION).await;
    let both = day(&report, "2001-03-01").clone();
    assert_eq!(both["flights"], json!(ids));
    let base = format!("/v1/installations/{INSTALLATION}/flights");

    // No reason: refused. An unknown successor: refused. Nothing written.
    let (status, body) = post(
        &server,
        &format!("{base}/flight-1/withdraw"),
        &json!({"reason": " "}),
    )
    .await;
    assert_problem(status, &body, 422, Some("/reason"));
    let (status, body) = post(
        &server,
        &format!("{base}/flight-1/withdraw"),
        &json!({"reason": "wrong lever arm", "superseded_by": "nope"}),
    )
    .await;
    assert_problem(status, &body, 422, Some("/superseded_by"));

    // DELETE withdraws, kept for audit.
    let response = server
        .client
        .delete(server.url(&format!("{base}/flight-1")))
        .json(&json!({"reason": "posted with the wrong camera file", "superseded_by": "flight-0"}))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 200);
    let report = server.settled_stability(INSTALLATION).await;
    let one = day(&report, "2001-03-01");
    assert_eq!(one["flights"], json!(["flight-0"]));
    // The day is now flight-0's own result.
    let (_, result) = server.get(&format!("{base}/flight-0/result"), None).await;
    let own = result["boresight"]["kappa"]["value"].as_f64().unwrap();
    assert!((one["boresight"]["kappa"]["value"].as_f64().unwrap() - own).abs() < 1e-9);
    assert_ne!(one["boresight"], both["boresight"]);
    // The result stays readable; withdrawing twice is a conflict.
    assert_eq!(
        server.get(&format!("{base}/flight-1/result"), None).await.0,
        200
    );
    let (status, body) = post(
        &server,
        &format!("{base}/flight-1/withdraw"),
        &json!({"reason": "again"}),
    )
    .await;
    assert_problem(status, &body, 409, None);

    // Restored: both flights again.
    let (status, body) = post(
        &server,
        &format!("{base}/flight-1/restore"),
        &json!({"reason": "the camera file was right"}),
    )
    .await;
    assert_eq!(status, 200, "{body}");
    let report = server.settled_stability(INSTALLATION).await;
    assert_eq!(day(&report, "2001-03-01")["flights"], json!(ids));
    let (_, history) = server.get(&format!("{base}/flight-1/history"), None).await;
    assert_eq!(history["withdrawn"], false);
    let steps: Vec<(bool, String, String)> = history["withdrawals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| {
            (
                w["withdrawn"].as_bool().unwrap(),
                w["actor"].as_str().unwrap().to_string(),
                w["reason"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    assert_eq!(
        steps,
        [
            (
                true,
                "anonymous".into(),
                "posted with the wrong camera file".into()
            ),
            (
                false,
                "anonymous".into(),
                "the camera file was right".into()
            )
        ]
    );
    assert_eq!(history["withdrawals"][0]["superseded_by"], "flight-0");
    assert_eq!(
        server.get(&format!("{base}/nope/history"), None).await.0,
        404
    );
    server.stop().await;
}

#[tokio::test]
async fn jobs_are_listed_with_filters_and_pages_and_a_changed_document_names_its_fields() {
    let server = TestServer::start(|_| {}).await;
    let mut jobs = Vec::new();
    for (installation, id) in [("a", "1"), ("b", "2"), ("a", "3"), ("a", "4"), ("a", "5")] {
        let (status, body) = server
            .post_flight(installation, &flight(installation, id, "2016-06-22"), None)
            .await;
        assert_eq!(status, 202, "{body}");
        jobs.push(body["job"].as_i64().unwrap());
    }
    for job in &jobs {
        server.wait_for_job(*job).await;
    }
    let (status, page) = server.get("/v1/jobs?installation=a&limit=2", None).await;
    assert_eq!(status, 200, "{page}");
    let ids = |page: &Value| -> Vec<String> {
        page["jobs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| j["flight_id"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(ids(&page), ["5", "4"]);
    let next = page["next"].as_str().unwrap().to_string();
    let (_, page2) = server.get(&next, None).await;
    assert_eq!(ids(&page2), ["3", "1"]);
    // The last page: no link to an empty one.
    assert!(page2.get("next").is_none(), "{page2}");
    let (_, done) = server
        .get("/v1/jobs?state=succeeded&since=2000-01-01", None)
        .await;
    assert_eq!(done["jobs"].as_array().unwrap().len(), 5);
    let (_, none) = server
        .get("/v1/jobs?since=2999-01-01T00:00:00Z", None)
        .await;
    assert!(none["jobs"].as_array().unwrap().is_empty());
    for bad in [
        "/v1/jobs?state=done",
        "/v1/jobs?limit=0",
        "/v1/jobs?since=yesterday",
        "/v1/jobs?colour=red",
    ] {
        let (status, body) = server.get(bad, None).await;
        assert_problem(status, &body, 400, None);
    }

    // The same flight_id with another day and camera: the 409 names both fields.
    let mut changed = flight("a", "1", "2016-06-23");
    changed["camera"]["focal_length_mm"] = json!(153.0);
    let (status, body) = server.post_flight("a", &changed, None).await;
    assert_problem(status, &body, 409, None);
    let detail = body["detail"].as_str().unwrap();
    assert!(detail.contains("camera, day differ"), "{detail}");
    assert!(detail.contains("\"supersedes\": \"1\""), "{detail}");
    server.stop().await;
}

/// Issue 12's one-step correction: a document posted with `supersedes` withdraws the wrong
/// flight in the same transaction; refused with nothing stored where the old flight is
/// unknown, is the flight itself, or was superseded already.
#[tokio::test]
async fn a_corrected_document_supersedes_the_wrong_flight_in_one_step() {
    let server = TestServer::start(|_| {}).await;
    let ids = two_flights_on_one_day(&server).await;
    let base = format!("/v1/installations/{INSTALLATION}/flights");
    // flight-1 belonged to the next day: its corrected document, under a new flight_id.
    let options = PaperOptions {
        installation: INSTALLATION.into(),
        kappa_jump: false,
        ..PaperOptions::default()
    };
    let mut corrected =
        serde_json::to_value(&paper_days(&options, 2, 11).pop().unwrap().document).unwrap();
    corrected["day"] = "2001-03-02".into();
    corrected["flight_id"] = "flight-1b".into();

    for (supersedes, pointer) in [
        ("nope", "/supersedes"),
        ("flight-1b", "/supersedes"),
        ("../x", "/supersedes"),
    ] {
        corrected["supersedes"] = supersedes.into();
        let (status, body) = server.post_flight(INSTALLATION, &corrected, None).await;
        assert_problem(status, &body, 422, Some(pointer));
        let (status, _) = server.get(&format!("{base}/flight-1b/history"), None).await;
        assert_eq!(
            status, 404,
            "flight-1b stored by a refused post ({supersedes})"
        );
        let (_, history) = server.get(&format!("{base}/flight-1/history"), None).await;
        assert_eq!(history["withdrawn"], false, "{supersedes}: {history}");
    }

    corrected["supersedes"] = "flight-1".into();
    let (status, body) = server.post_flight(INSTALLATION, &corrected, None).await;
    assert_eq!(status, 202, "{body}");
    // At once: flight-1 is out, the day is flight-0's alone.
    let (_, history) = server.get(&format!("{base}/flight-1/history"), None).await;
    assert_eq!(history["withdrawn"], true, "{history}");
    let step = &history["withdrawals"][0];
    assert_eq!(step["superseded_by"], "flight-1b");
    assert_eq!(step["actor"], "anonymous");
    assert!(
        step["reason"].as_str().unwrap().contains("flight-1b"),
        "{step}"
    );
    assert_eq!(
        server.wait_for_job(body["job"].as_i64().unwrap()).await["state"],
        "succeeded"
    );
    let report = server.settled_stability(INSTALLATION).await;
    assert_eq!(day(&report, "2001-03-01")["flights"], json!([ids[0]]));
    assert_eq!(day(&report, "2001-03-02")["flights"], json!(["flight-1b"]));
    // The same post again is a repeat, not a second withdrawal.
    let (status, _) = server.post_flight(INSTALLATION, &corrected, None).await;
    assert_eq!(status, 200);
    let (_, history) = server.get(&format!("{base}/flight-1/history"), None).await;
    assert_eq!(history["withdrawals"].as_array().unwrap().len(), 1);

    // Superseding flight-1 once more: a conflict naming its successor, nothing stored.
    corrected["flight_id"] = "flight-1c".into();
    let (status, body) = server.post_flight(INSTALLATION, &corrected, None).await;
    assert_problem(status, &body, 409, None);
    assert!(
        body["detail"].as_str().unwrap().contains("\"flight-1b\""),
        "{body}"
    );
    assert_eq!(
        server
            .get(&format!("{base}/flight-1c/history"), None)
            .await
            .0,
        404
    );
    // Restoring the wrong flight brings it back beside its correction.
    let (status, body) = post(
        &server,
        &format!("{base}/flight-1/restore"),
        &json!({"reason": "both flights were flown"}),
    )
    .await;
    assert_eq!(status, 200, "{body}");
    let report = server.settled_stability(INSTALLATION).await;
    assert_eq!(day(&report, "2001-03-01")["flights"], json!(ids));
    server.stop().await;
}

/// The value of the gauge `name{labels}` in a Prometheus text exposition.
fn gauge(metrics: &str, name: &str, labels: &str) -> Option<f64> {
    let key = format!("{name}{{{labels}}} ");
    metrics
        .lines()
        .find_map(|l| l.strip_prefix(&key))
        .map(|v| v.trim().parse().unwrap())
}

/// The Alertmanager gauges carry the values their definitions give on the installation's
/// report (issue 12, "Alerts"): deviation of the latest day from the recommendation in σ,
/// days since the last accepted day, flagged days in the last 30 days, the last σ0.
#[tokio::test]
async fn the_gauges_hold_the_reports_figures() {
    let server = TestServer::start(|_| {}).await;
    // An installation of its own: the metrics recorder is the process's, shared by the tests.
    const INSTALLATION: &str = "gauge-check";
    two_flights_on_one_day_in(&server, INSTALLATION).await;
    // Recent imported days, the last one far off in κ.
    let today = chrono::Utc::now().date_naive();
    let days: Vec<Value> = (0..8u64)
        .map(|k| {
            let off = if k == 7 { 0.05 } else { 0.001 * (k % 2) as f64 };
            json!({"day": (today - chrono::Days::new(12 - k)).to_string(),
                   "boresight": [0.4859, 0.0628 - off / 10.0, -0.1294 + off],
                   "boresight_sigma": [0.0005, 0.0006, 0.0007]})
        })
        .collect();
    server.import_days(INSTALLATION, "archive", days).await;
    let report = server.settled_stability(INSTALLATION).await;
    let days = report["days"].as_array().unwrap();
    let last = days.last().unwrap();
    assert_eq!(last["excluded"], true, "the far-off day: {last}");
    let accepted = days.iter().rev().find(|d| d["excluded"] == false).unwrap();
    let day_of = |d: &Value| {
        chrono::NaiveDate::parse_from_str(d["day"].as_str().unwrap(), "%Y-%m-%d").unwrap()
    };
    let since_accepted = (today - day_of(accepted)).num_days() as f64;
    let month_ago = today - chrono::Days::new(30);
    let flagged = days
        .iter()
        .filter(|d| day_of(d) > month_ago && !d["flags"].as_array().unwrap().is_empty())
        .count() as f64;
    assert!(flagged >= 1.0);
    let sigma0 = days
        .iter()
        .rev()
        .find_map(|d| d["sigma0"].as_f64())
        .expect("the posted flights' σ0");
    let labels = format!("installation=\"{INSTALLATION}\"");
    // The gauges are set when the background analysis has looked at the report.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    let metrics = loop {
        let metrics = server.get_text("/metrics").await;
        if gauge(&metrics, "dgcal_stability_flagged_days_30d", &labels) == Some(flagged) {
            break metrics;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "gauges not set: {metrics}"
        );
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    };
    assert_eq!(
        gauge(&metrics, "dgcal_stability_days_since_accepted", &labels),
        Some(since_accepted)
    );
    let shown = gauge(&metrics, "dgcal_stability_last_sigma0", &labels).unwrap();
    assert!((shown - sigma0).abs() < 1e-9, "{shown} against {sigma0}");
    for angle in ["omega", "phi", "kappa"] {
        let (x, r) = (
            &last["boresight"][angle],
            &report["recommended"]["boresight"][angle],
        );
        let sigma =
            (x["sigma"].as_f64().unwrap().powi(2) + r["sigma"].as_f64().unwrap().powi(2)).sqrt();
        let expected = (x["value"].as_f64().unwrap() - r["value"].as_f64().unwrap()).abs() / sigma;
        let shown = gauge(
            &metrics,
            "dgcal_stability_boresight_deviation_sigma",
            &format!("{labels},angle=\"{angle}\""),
        )
        .unwrap_or_else(|| panic!("no deviation gauge for {angle}"));
        assert!(
            (shown - expected).abs() < 1e-9 * expected.max(1.0),
            "{angle}: {shown} against {expected}"
        );
        if angle == "kappa" {
            assert!(shown > 10.0, "κ 0.05 gon off: {shown} σ");
        }
    }
    server.stop().await;
}
