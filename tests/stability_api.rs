//! The stability endpoints on a real server: the seed paper's tables imported through the API,
//! reviews, idempotent imports, series and CSV, refusals, and the end-to-end path from simulated
//! flights through the job queue to the report.

mod service_support;

use dgcal::simulate::{PaperOptions, paper_days};
use serde_json::{Value, json};
use service_support::{TestServer, assert_problem};

/// The paper's tables 2–5 (values from /work/shared/seed/paper-tables.json): day, flights,
/// table 2 EO position STD (m), table 3 EO attitude STD (gon), table 4 boresight (gon),
/// table 5 DG RMS (m).
type PaperDay = (
    &'static str,
    &'static str,
    [f64; 3],
    [f64; 3],
    [f64; 3],
    [f64; 3],
);

#[rustfmt::skip]
const PAPER: [PaperDay; 8] = [
    ("2001-01-29", "1+2",   [0.183, 0.233, 0.148], [0.0079, 0.0053, 0.0086], [0.4851, 0.0702, -0.1349], [0.174, 0.091, 0.536]),
    ("2001-01-31", "5+6",   [0.151, 0.357, 0.077], [0.0066, 0.0079, 0.0053], [0.4805, 0.0656, -0.1278], [0.211, 0.066, 0.575]),
    ("2001-02-05", "8+9",   [0.274, 0.252, 0.103], [0.0021, 0.0066, 0.0109], [0.4882, 0.0607, -0.1124], [0.194, 0.112, 0.385]),
    ("2001-02-18", "10+11", [0.197, 0.156, 0.118], [0.0058, 0.0034, 0.0226], [0.4880, 0.0617, -0.1431], [0.076, 0.170, 0.365]),
    ("2001-02-19", "12+13", [0.090, 0.130, 0.050], [0.0052, 0.0051, 0.0439], [0.4782, 0.0689, -0.1207], [0.184, 0.167, 0.380]),
    ("2001-02-21", "14+15", [0.226, 0.199, 0.135], [0.0029, 0.0061, 0.0052], [0.4901, 0.0563, -0.1289], [0.072, 0.078, 0.270]),
    ("2001-02-24", "16+17", [0.223, 0.123, 0.184], [0.0029, 0.0059, 0.0069], [0.4870, 0.0629, -0.1328], [0.073, 0.077, 0.463]),
    ("2001-03-12", "18+19", [0.136, 0.183, 0.122], [0.0051, 0.0051, 0.0076], [0.4900, 0.0557, -0.1348], [0.088, 0.094, 0.436]),
];

/// Means of the paper's tables 2 (m) and 3 (gon).
const TABLE2_MEAN_M: [f64; 3] = [0.185, 0.204, 0.117];
const TABLE3_MEAN_GON: [f64; 3] = [0.0048, 0.0057, 0.0139];

const INSTALLATION: &str = "rmk-top30";

/// The api-v1 import body of the paper's tables.
fn paper_import() -> Value {
    let days: Vec<Value> = PAPER
        .iter()
        .map(|(day, flights, pos, att, bore, dg)| {
            json!({
                "day": day,
                "flight_id": flights,
                "boresight": bore,
                "eo_std_position_m": pos,
                "eo_std_attitude": att,
                "dg_forecast_rms_m": dg,
            })
        })
        .collect();
    json!({"angle_unit": "gon", "source": "cramer-stallmann-2001", "days": days})
}

async fn post_json(server: &TestServer, path: &str, body: &Value) -> (u16, Value) {
    server
        .post_raw(path, serde_json::to_vec(body).unwrap(), None)
        .await
}

async fn text(server: &TestServer, path: &str, accept: &str) -> (u16, String, String) {
    let response = server
        .client
        .get(server.url(path))
        .header("accept", accept)
        .send()
        .await
        .unwrap();
    let status = response.status().as_u16();
    let content_type = response
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    (status, content_type, response.text().await.unwrap())
}

fn triple(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap_or_else(|| panic!("not an array: {v}"));
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

#[track_caller]
fn assert_close(actual: [f64; 3], expected: [f64; 3], tolerance: f64, what: &str) {
    for i in 0..3 {
        assert!(
            (actual[i] - expected[i]).abs() <= tolerance,
            "{what}[{i}]: {} vs {} (±{tolerance})",
            actual[i],
            expected[i]
        );
    }
}

fn day<'a>(report: &'a Value, day: &str) -> &'a Value {
    report["days"]
        .as_array()
        .unwrap()
        .iter()
        .find(|d| d["day"] == day)
        .unwrap_or_else(|| panic!("no day {day} in the report"))
}

fn flag_kinds(day: &Value) -> Vec<String> {
    day["flags"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["kind"].as_str().unwrap().to_string())
        .collect()
}

#[tokio::test]
async fn the_paper_tables_imported_through_the_api_reproduce_tables_4_and_the_excluded_day_std() {
    let server = TestServer::start(|_| {}).await;
    let base = format!("/v1/installations/{INSTALLATION}");
    let (status, body) = post_json(&server, &format!("{base}/calibrations"), &paper_import()).await;
    assert_eq!(status, 200, "{body}");
    assert_eq!(body["imported"], 8);

    let (status, report) = server.get(&format!("{base}/stability"), None).await;
    assert_eq!(status, 200, "{report}");
    assert_eq!(report["angle_unit"], "gon");
    assert_eq!(report["days"].as_array().unwrap().len(), 8);
    let all = &report["summary"]["all"];
    assert_eq!(all["n"], 8);
    assert_close(
        triple(&all["mean"]),
        [0.4859, 0.0628, -0.1294],
        5e-5,
        "table 4 mean",
    );
    assert_close(
        triple(&all["std_population"]),
        [0.0041, 0.0049, 0.0088],
        1e-4,
        "table 4 STD",
    );
    // Feb 18 and Feb 19: the κ EO STDs of table 3 are 2.8 and 5.4 times the median day's.
    for d in ["2001-02-18", "2001-02-19"] {
        let kinds = flag_kinds(day(&report, d));
        assert!(
            kinds.iter().any(|k| k.contains("gnss_ins")),
            "{d} not flagged for GNSS/INS quality: {kinds:?}"
        );
    }
    assert!(
        day(&report, "2001-02-21")["flags"]
            .as_array()
            .unwrap()
            .is_empty(),
        "Feb 21 is the cleanest day: {}",
        day(&report, "2001-02-21")
    );
    // The imported forecast is reported as table 5.
    assert_eq!(report["dg_forecast"].as_array().unwrap().len(), 8);

    // A repeated import changes nothing, byte for byte (once the refresh it asks for is done).
    server.settled_stability(INSTALLATION).await;
    let (_, _, before) = text(&server, &format!("{base}/stability"), "application/json").await;
    let (status, _) = post_json(&server, &format!("{base}/calibrations"), &paper_import()).await;
    assert_eq!(status, 200);
    server.settled_stability(INSTALLATION).await;
    let (_, _, after) = text(&server, &format!("{base}/stability"), "application/json").await;
    assert_eq!(
        before, after,
        "re-importing the same body changed the report"
    );

    // The reviewer excludes days 3–5 as the paper did.
    for d in ["2001-02-05", "2001-02-18", "2001-02-19"] {
        let (status, body) = server
            .put(
                &format!("{base}/days/{d}/review"),
                &json!({"excluded": true, "reason": "GNSS/INS attitude κ worse than 0.01 gon"}),
                None,
            )
            .await;
        assert_eq!(status, 200, "{body}");
        assert_eq!(body["reviewer"], "anonymous");
        assert!(body["at"].is_string());
    }
    let (_, report) = server.get(&format!("{base}/stability"), None).await;
    let accepted = &report["summary"]["accepted"];
    assert_eq!(accepted["n"], 5, "{accepted}");
    assert_close(
        triple(&accepted["std_population"]),
        [0.0036, 0.0055, 0.0030],
        5e-5,
        "STD without days 3–5",
    );
    assert_eq!(
        day(&report, "2001-02-05")["review"]["reason"],
        "GNSS/INS attitude κ worse than 0.01 gon"
    );
    // The recommendation rests on the five accepted days and was kept as issued.
    let recommended = &report["recommended"];
    assert_eq!(
        recommended["days"].as_array().unwrap().len(),
        5,
        "{recommended}"
    );
    let (status, answer) = server
        .get(&format!("{base}/recommendation?on=2001-03-12"), None)
        .await;
    assert_eq!(status, 200, "{answer}");
    assert_eq!(answer["recommended"]["n"], 5, "{answer}");
    assert_eq!(
        answer["recommended"]["boresight"]["kappa"]["value"],
        recommended["boresight"]["kappa"]["value"]
    );
    // By 2001-02-01 only the first two days existed.
    let (_, early) = server
        .get(&format!("{base}/recommendation?on=2001-02-01"), None)
        .await;
    assert_eq!(early["recommended"]["n"], 2, "{early}");
    // Issued today, so nothing had been issued on the paper's dates.
    assert!(answer["issued"].is_null(), "{answer}");
    let today = chrono::Utc::now().date_naive();
    let (_, now) = server
        .get(&format!("{base}/recommendation?on={today}"), None)
        .await;
    assert_eq!(
        now["issued"]["recommended"]["days"]
            .as_array()
            .unwrap()
            .len(),
        5,
        "{now}"
    );

    // Reviews are a history: accepting a day again is kept on top of the exclusion.
    let (status, _) = server
        .put(
            &format!("{base}/days/2001-02-05/review"),
            &json!({"excluded": false, "reason": "re-checked: the κ STD is borderline"}),
            None,
        )
        .await;
    assert_eq!(status, 200);
    let (_, report) = server.get(&format!("{base}/stability"), None).await;
    let feb05 = day(&report, "2001-02-05");
    assert_eq!(feb05["review"]["count"], 2, "{feb05}");
    assert_eq!(feb05["excluded"], false, "{feb05}");
    assert_eq!(report["summary"]["accepted"]["n"], 6);
    server.stop().await;
}

#[tokio::test]
async fn series_are_sorted_rfc3339_rows_csv_has_a_header_and_events_are_listed() {
    let server = TestServer::start(|_| {}).await;
    let base = format!("/v1/installations/{INSTALLATION}");
    // Days posted in reverse order: the series still comes out sorted.
    let mut body = paper_import();
    body["days"].as_array_mut().unwrap().reverse();
    let (status, _) = post_json(&server, &format!("{base}/calibrations"), &body).await;
    assert_eq!(status, 200);

    let (status, rows) = server
        .get(&format!("{base}/series?parameter=boresight.kappa"), None)
        .await;
    assert_eq!(status, 200, "{rows}");
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 8);
    let days: Vec<&str> = rows.iter().map(|r| r["day"].as_str().unwrap()).collect();
    let mut sorted = days.clone();
    sorted.sort();
    assert_eq!(days, sorted);
    for (row, paper) in rows.iter().zip(PAPER) {
        let t = chrono::DateTime::parse_from_rfc3339(row["day"].as_str().unwrap()).unwrap();
        assert_eq!(t.date_naive().to_string(), paper.0);
        assert!(
            (row["value"].as_f64().unwrap() - paper.4[2]).abs() < 1e-9,
            "{row}"
        );
    }
    let (status, filtered) = server
        .get(
            &format!("{base}/series?parameter=eo_std_attitude.kappa&from=2001-02-18&to=2001-02-21"),
            None,
        )
        .await;
    assert_eq!(status, 200);
    let filtered = filtered.as_array().unwrap();
    assert_eq!(filtered.len(), 3);
    assert_eq!(filtered[1]["value"], 0.0439);
    assert_eq!(filtered[1]["flagged"], true);

    let (status, problem) = server
        .get(&format!("{base}/series?parameter=boresight.yaw"), None)
        .await;
    assert_problem(status, &problem, 400, None);
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains("boresight.kappa"),
        "the refusal lists the valid names: {problem}"
    );

    let (status, content_type, csv) = text(&server, &format!("{base}/stability"), "text/csv").await;
    assert_eq!(status, 200);
    assert!(content_type.starts_with("text/csv"), "{content_type}");
    let lines: Vec<&str> = csv.split("\r\n").filter(|l| !l.is_empty()).collect();
    assert!(lines[0].starts_with("day,flights,"), "{}", lines[0]);
    assert_eq!(lines.len(), 9);
    assert!(lines[1].starts_with("2001-01-29,1+2,"), "{}", lines[1]);

    // A remount event opens a new segment.
    let (status, event) = post_json(
        &server,
        &format!("{base}/events"),
        &json!({"day": "2001-02-20", "kind": "remount", "note": "IMU re-mounted", "segments": true}),
    )
    .await;
    assert_eq!(status, 201, "{event}");
    let (status, events) = server.get(&format!("{base}/events"), None).await;
    assert_eq!(status, 200);
    assert_eq!(events.as_array().unwrap().len(), 1);
    assert_eq!(events[0]["kind"], "remount");
    let (_, report) = server.get(&format!("{base}/stability"), None).await;
    assert_eq!(report["segments"].as_array().unwrap().len(), 2);
    assert_eq!(day(&report, "2001-02-21")["segment"], 1);
    server.stop().await;
}

#[tokio::test]
async fn refusals_are_problem_json() {
    let server = TestServer::start(|_| {}).await;
    let base = format!("/v1/installations/{INSTALLATION}");
    // All or nothing: an invalid fourth day stores nothing.
    let mut body = paper_import();
    body["days"][3]["boresight"] = json!([0.488, "x", -0.1431]);
    let (status, problem) = post_json(&server, &format!("{base}/calibrations"), &body).await;
    assert_problem(status, &problem, 422, Some("/days/3/boresight/1"));
    let mut body = paper_import();
    body["days"][2]["eo_std_attitude"] = json!([0.002, -0.006, 0.01]);
    let (status, problem) = post_json(&server, &format!("{base}/calibrations"), &body).await;
    assert_problem(status, &problem, 422, Some("/days/2/eo_std_attitude/1"));
    let mut body = paper_import();
    body["days"][5]["day"] = json!("2001-02-30");
    let (status, problem) = post_json(&server, &format!("{base}/calibrations"), &body).await;
    assert_problem(status, &problem, 422, Some("/days/5/day"));
    let (status, problem) = server.get(&format!("{base}/stability"), None).await;
    assert_problem(status, &problem, 404, None);

    let (status, _) = post_json(&server, &format!("{base}/calibrations"), &paper_import()).await;
    assert_eq!(status, 200);
    let (status, problem) = server
        .put(
            &format!("{base}/days/2001-02-18/review"),
            &json!({"excluded": true}),
            None,
        )
        .await;
    assert_problem(status, &problem, 422, None);
    let (status, problem) = server
        .put(
            &format!("{base}/days/2001-02-18/review"),
            &json!({"excluded": true, "reason": "  "}),
            None,
        )
        .await;
    assert_problem(status, &problem, 422, Some("/reason"));
    let (status, problem) = server
        .put(
            &format!("{base}/days/2001-02-17/review"),
            &json!({"excluded": true, "reason": "no data that day"}),
            None,
        )
        .await;
    assert_problem(status, &problem, 404, None);
    for path in [
        "stability",
        "series?parameter=boresight.kappa",
        "recommendation",
        "events",
    ] {
        let (status, problem) = server
            .get(&format!("/v1/installations/nowhere/{path}"), None)
            .await;
        assert_problem(status, &problem, 404, None);
    }
    let (status, problem) = server
        .put(
            "/v1/installations/nowhere/days/2001-02-18/review",
            &json!({"excluded": true, "reason": "x"}),
            None,
        )
        .await;
    assert_problem(status, &problem, 404, None);
    let (status, problem) = server
        .get(&format!("{base}/stability?from=2001-13-01"), None)
        .await;
    assert_problem(status, &problem, 400, None);
    server.stop().await;
}

/// `dgcal simulate --scenario paper --days 8` through the service: per-day boresights within 3σ
/// of the truth, the degraded κ days flagged, the recommendation within 3σ of the true mean.
#[tokio::test]
async fn simulated_paper_days_through_the_queue_give_the_truth_back() {
    let server = TestServer::start(|_| {}).await;
    let options = PaperOptions::default();
    let days = paper_days(&options, 8, 2001);
    let installation = options.installation.clone();
    let mut jobs = Vec::new();
    for sim in &days {
        let mut document = sim.document.clone();
        // The installation's typical GNSS/INS precision as a priori (the means of the paper's
        // tables 2 and 3), so that σ0 ≈ 1 on an ordinary day and only the degraded days fail.
        for exposure in &mut document.exposures {
            exposure.sigma_position_m = Some(TABLE2_MEAN_M);
            exposure.sigma_attitude = Some(TABLE3_MEAN_GON);
        }
        let doc = serde_json::to_value(&document).unwrap();
        let (status, body) = server.post_flight(&installation, &doc, None).await;
        assert_eq!(status, 202, "{body}");
        jobs.push(body["job"].as_i64().unwrap());
    }
    for job in jobs {
        let done = server.wait_for_job(job).await;
        assert_eq!(done["state"], "succeeded", "{done}");
    }
    let report = server.settled_stability(&installation).await;
    assert_eq!(report["angle_unit"], "gon");
    let report_days = report["days"].as_array().unwrap();
    assert_eq!(report_days.len(), 8);
    for sim in &days {
        let d = day(&report, &sim.document.day.to_string());
        // The a posteriori σ: the a priori one scaled by the day's σ0 (> 1 where the day's
        // GNSS/INS is worse than the typical level the documents assume).
        let sigma0 = d["sigma0"].as_f64().unwrap().max(1.0);
        for (i, angle) in ["omega", "phi", "kappa"].iter().enumerate() {
            let value = d["boresight"][angle]["value"].as_f64().unwrap();
            let sigma = d["boresight"][angle]["sigma"].as_f64().unwrap() * sigma0;
            let truth = sim.truth.boresight[i];
            assert!(
                (value - truth).abs() <= 3.0 * sigma,
                "{} {angle}: {value} vs truth {truth} (σ {sigma})",
                sim.document.day
            );
        }
    }
    // Feb 19, the paper's worst κ day (table 3: 0.0439 gon), is flagged for its GNSS/INS
    // quality. Feb 18's κ jumps between the two opposite strips (the gyro scale-factor error of
    // the paper's figure 6): the strip means of its EO differences give it away, and its κ
    // boresight is then untrustworthy. Both days are left out of the recommendation.
    let feb19 = day(&report, "2001-02-19");
    assert!(
        flag_kinds(feb19).iter().any(|k| k == "gnss_ins_quality"),
        "{feb19}"
    );
    let feb18 = day(&report, "2001-02-18");
    let jump = feb18["flags"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["kind"] == "strip_attitude_jump")
        .unwrap_or_else(|| panic!("Feb 18 not flagged for the strip jump: {feb18}"));
    assert_eq!(jump["parameter"], "eo_strip_attitude.kappa", "{jump}");
    assert!(
        jump["statistic"].as_f64().unwrap() > jump["threshold"].as_f64().unwrap(),
        "{jump}"
    );
    let message = jump["message"].as_str().unwrap();
    assert!(
        message.contains("heading κ differs by") && message.contains("between strip"),
        "{message}"
    );
    for degraded in [feb18, feb19] {
        assert_eq!(degraded["excluded"], true, "{degraded}");
    }
    // The ordinary days carry no GNSS/INS attitude flag. (Positions may be flagged: Jan 31 has
    // table 2's worst Y, 0.357 m, near the 2 × median floor, and with this seed above it.)
    for d in report_days {
        let name = d["day"].as_str().unwrap();
        if ["2001-02-18", "2001-02-19"].contains(&name) {
            continue;
        }
        let attitude = d["flags"].as_array().unwrap().iter().any(|f| {
            f["kind"] == "strip_attitude_jump"
                || (f["kind"] == "gnss_ins_quality"
                    && f["parameter"]
                        .as_str()
                        .unwrap()
                        .starts_with("eo_std_attitude."))
        });
        assert!(!attitude, "{name}: {}", d["flags"]);
    }
    // The recommendation against the mean truth of the days it rests on.
    let recommended = &report["recommended"];
    let rest_on: Vec<&str> = recommended["days"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_str().unwrap())
        .collect();
    assert!(rest_on.len() >= 4, "{recommended}");
    assert!(
        !rest_on.contains(&"2001-02-18") && !rest_on.contains(&"2001-02-19"),
        "{recommended}"
    );
    let truths: Vec<[f64; 3]> = days
        .iter()
        .filter(|s| rest_on.contains(&s.document.day.to_string().as_str()))
        .map(|s| s.truth.boresight)
        .collect();
    for (i, angle) in ["omega", "phi", "kappa"].iter().enumerate() {
        let mean = truths.iter().map(|t| t[i]).sum::<f64>() / truths.len() as f64;
        let value = recommended["boresight"][angle]["value"].as_f64().unwrap();
        let sigma = recommended["boresight"][angle]["sigma"].as_f64().unwrap();
        assert!(
            (value - mean).abs() <= 3.0 * sigma,
            "recommended {angle}: {value} vs true mean {mean} (σ {sigma})"
        );
    }
    // Table 5: the long-term boresight applied to every day's GNSS/INS EO.
    let forecast = report["dg_forecast"].as_array().unwrap();
    assert_eq!(forecast.len(), 8, "{}", report["dg_forecast"]);
    for row in forecast {
        let rms = triple(&row["rms_m"]);
        // The planted GNSS offsets (c0 12–40 cm) stay in the heights; horizontally sub-metre.
        assert!(
            rms.iter().all(|v| v.is_finite() && *v > 0.0 && *v < 2.0),
            "{row}"
        );
    }
    assert_eq!(report["dg_forecast_summary"]["n"], 8);
    // …and it is the recommended one (to the cache tolerance, 1e-7 rad ≈ 6.4e-6 gon).
    for row in forecast {
        for (i, angle) in ["omega", "phi", "kappa"].iter().enumerate() {
            let applied = row["boresight"][i].as_f64().unwrap();
            let value = recommended["boresight"][angle]["value"].as_f64().unwrap();
            assert!((applied - value).abs() < 7e-6, "{row} vs {recommended}");
        }
    }
    server.stop().await;
}
