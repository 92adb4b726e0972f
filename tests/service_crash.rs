//! Crash safety with the real binary: post flights, SIGKILL the process while jobs run,
//! start it again on the same database; every acknowledged flight ends in its final state
//! exactly once.

mod service_support;

use std::process::Command;
use std::time::Duration;

use service_support::{
    expected_state, free_port, into_json, spawn_serve, sxb_flight, wait_for_job, wait_ready,
};

const INSTALLATION: &str = "sxb-crash";
const FLIGHTS: usize = 40;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_while_jobs_run_loses_nothing_and_runs_nothing_twice() {
    let dir = tempfile::tempdir().unwrap();
    let db = format!("sqlite://{}", dir.path().join("crash.sqlite3").display());
    let client = reqwest::Client::new();

    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let mut child = spawn_serve(&db, port, &[("DGCAL_POLL_INTERVAL_MS", "20")]);
    wait_ready(&client, &base, &mut child).await;
    let mut acknowledged = Vec::new();
    for i in 0..FLIGHTS {
        let doc = sxb_flight(INSTALLATION, &format!("k{i}"));
        let response = client
            .post(format!("{base}/v1/installations/{INSTALLATION}/flights"))
            .json(&doc)
            .send()
            .await
            .unwrap();
        let (status, body) = into_json(response).await;
        assert_eq!(status, 202, "{body}");
        acknowledged.push((format!("k{i}"), body["job"].as_i64().unwrap()));
    }
    // Kill once the workers are under way: SIGKILL, no drain, no cleanup; whatever runs stays
    // `running` in the database.
    let first = acknowledged[0].1;
    for _ in 0..500 {
        let (_, job) = into_json(
            client
                .get(format!("{base}/v1/jobs/{first}"))
                .send()
                .await
                .unwrap(),
        )
        .await;
        if job["state"] != "queued" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let store = dgcal::store::Store::connect(&db).await.unwrap();
    let at_kill = store.queue_counts().await.unwrap();
    store.close().await;
    eprintln!("at SIGKILL: {at_kill:?}");
    assert_eq!(
        at_kill.queued + at_kill.running + at_kill.succeeded + at_kill.failed,
        FLIGHTS as i64
    );

    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let mut child = spawn_serve(&db, port, &[("DGCAL_POLL_INTERVAL_MS", "20")]);
    wait_ready(&client, &base, &mut child).await;
    let expected = expected_state(&sxb_flight(INSTALLATION, "any"));
    for (flight_id, job) in &acknowledged {
        let done = wait_for_job(&client, &base, *job).await;
        assert_eq!(done["state"], expected, "{done}");
        let history = client
            .get(format!(
                "{base}/v1/installations/{INSTALLATION}/flights/{flight_id}/results"
            ))
            .send()
            .await
            .unwrap();
        let (_, history) = into_json(history).await;
        let results = history.as_array().unwrap().len();
        assert_eq!(
            results,
            usize::from(expected == "succeeded"),
            "{flight_id}: {history}"
        );
    }
    let (_, flights) = into_json(
        client
            .get(format!("{base}/v1/installations/{INSTALLATION}/flights"))
            .send()
            .await
            .unwrap(),
    )
    .await;
    let flights = flights.as_array().unwrap();
    assert_eq!(
        flights.len(),
        FLIGHTS,
        "every acknowledged flight is stored"
    );
    assert!(
        flights.iter().all(|f| f["jobs"] == 1),
        "no flight got a second job"
    );

    // A graceful stop (SIGTERM) ends the process with success.
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let exit = tokio::task::spawn_blocking(move || child.wait().unwrap())
        .await
        .unwrap();
    assert!(exit.success(), "{exit:?}");
}
