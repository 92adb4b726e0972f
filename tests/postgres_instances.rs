//! Scale-out (issue 13) with the real binary: two `dgcal serve` processes on one PostgreSQL
//! database, flights posted to both at once, one killed with SIGKILL while it runs a job.
//! Every acknowledged flight ends `succeeded` exactly once, with the same result as on SQLite.
//!
//! Needs a server: `POSTGRES_TEST_URL` (`.ci/run` starts a throw-away cluster with
//! `tests/postgres.sh`). Without it the test says so and passes.

mod service_support;

use std::time::Duration;

use serde_json::Value;
use service_support::{
    free_port, fresh_postgres, into_json, postgres_test_server, spawn_serve, sxb_flight,
    wait_for_job, wait_ready,
};

const INSTALLATION: &str = "sxb-scale";
const FLIGHTS: usize = 24;

/// Two instances' settings: a short lease, so that the survivor takes the dead instance's
/// job back quickly.
const INSTANCE: &[(&str, &str)] = &[
    ("DGCAL_POLL_INTERVAL_MS", "200"),
    ("DGCAL_JOB_LEASE_MS", "1500"),
];

async fn post_all(client: reqwest::Client, base: String, ids: Vec<String>) -> Vec<(String, i64)> {
    let mut acknowledged = Vec::new();
    for id in ids {
        let response = client
            .post(format!("{base}/v1/installations/{INSTALLATION}/flights"))
            .json(&sxb_flight(INSTALLATION, &id))
            .send()
            .await
            .unwrap();
        let (status, body) = into_json(response).await;
        assert_eq!(status, 202, "{body}");
        acknowledged.push((id, body["job"].as_i64().unwrap()));
    }
    acknowledged
}

async fn latest_result(client: &reqwest::Client, base: &str, flight_id: &str) -> Value {
    let response = client
        .get(format!(
            "{base}/v1/installations/{INSTALLATION}/flights/{flight_id}/result"
        ))
        .send()
        .await
        .unwrap();
    let (status, body) = into_json(response).await;
    assert_eq!(status, 200, "{body}");
    body
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_instances_one_killed_every_flight_once_and_as_on_sqlite() {
    let Some(server) = postgres_test_server() else {
        eprintln!("SKIPPED: POSTGRES_TEST_URL is not set (`.ci/run` sets it)");
        return;
    };
    let db = fresh_postgres(&server, &format!("dgcal_instances_{}", std::process::id())).await;
    let client = reqwest::Client::new();
    let (port_a, port_b) = (free_port(), free_port());
    let (base_a, base_b) = (
        format!("http://127.0.0.1:{port_a}"),
        format!("http://127.0.0.1:{port_b}"),
    );
    // Started together: the migrations run once, under sqlx's advisory lock.
    let mut a = spawn_serve(&db, port_a, INSTANCE);
    let mut b = spawn_serve(&db, port_b, INSTANCE);
    wait_ready(&client, &base_a, &mut a).await;
    wait_ready(&client, &base_b, &mut b).await;

    let ids: Vec<String> = (0..FLIGHTS).map(|i| format!("p{i}")).collect();
    let (to_a, to_b): (Vec<_>, Vec<_>) = ids
        .iter()
        .cloned()
        .partition(|id| id.trim_start_matches('p').parse::<usize>().unwrap() % 2 == 0);
    let (acked_a, acked_b) = tokio::join!(
        post_all(client.clone(), base_a.clone(), to_a),
        post_all(client.clone(), base_b.clone(), to_b)
    );
    let acknowledged: Vec<(String, i64)> = acked_a.into_iter().chain(acked_b).collect();
    assert_eq!(acknowledged.len(), FLIGHTS);

    // SIGKILL instance A while it holds a job: its lease lapses and B takes the job back. A is
    // frozen (SIGSTOP) before each look, so that the job seen running cannot finish between
    // the look and the kill (a paper flight adjusts in about a millisecond).
    let pool = sqlx::PgPool::connect(&db).await.unwrap();
    let owner = format!("%:{}:%", a.id());
    let signal = |name: &str| {
        let status = std::process::Command::new("kill")
            .args([name, &a.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success(), "kill {name}");
    };
    let mut held = 0i64;
    for _ in 0..2000 {
        signal("-STOP");
        // A commit A sent just before it stopped lands meanwhile.
        tokio::time::sleep(Duration::from_millis(20)).await;
        held = sqlx::query_scalar(
            "select count(*) from jobs where state = 'running' and lease_owner like $1",
        )
        .bind(&owner)
        .fetch_one(&pool)
        .await
        .unwrap();
        if held > 0 {
            break;
        }
        signal("-CONT");
        tokio::time::sleep(Duration::from_millis(3)).await;
    }
    assert!(held > 0, "instance A never ran a job");
    a.kill().unwrap();
    a.wait().unwrap();

    for (flight_id, job) in &acknowledged {
        let done = wait_for_job(&client, &base_b, *job).await;
        assert_eq!(done["state"], "succeeded", "{flight_id}: {done}");
    }
    // Exactly once: one job and one result per flight, nothing left running.
    let per_flight: Vec<(i64, i64)> = sqlx::query_as(
        "select (select count(*) from jobs j where j.flight = f.id),
                (select count(*) from results r where r.flight = f.id)
         from flights f order by f.id",
    )
    .fetch_all(&pool)
    .await
    .unwrap();
    assert_eq!(per_flight.len(), FLIGHTS);
    assert!(per_flight.iter().all(|c| *c == (1, 1)), "{per_flight:?}");
    let retaken: i64 = sqlx::query_scalar("select count(*) from jobs where attempts > 1")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert!(retaken >= 1, "the killed instance's job ran again on B");
    pool.close().await;

    // The same flights on SQLite give the same results.
    let dir = tempfile::tempdir().unwrap();
    let sqlite = format!("sqlite://{}", dir.path().join("ref.sqlite3").display());
    let port_s = free_port();
    let base_s = format!("http://127.0.0.1:{port_s}");
    let mut s = spawn_serve(&sqlite, port_s, INSTANCE);
    wait_ready(&client, &base_s, &mut s).await;
    let reference = post_all(client.clone(), base_s.clone(), ids.clone()).await;
    for (flight_id, job) in &reference {
        wait_for_job(&client, &base_s, *job).await;
        let on_postgres = latest_result(&client, &base_b, flight_id).await;
        let on_sqlite = latest_result(&client, &base_s, flight_id).await;
        assert_eq!(on_postgres, on_sqlite, "{flight_id}");
    }
    for child in [&mut b, &mut s] {
        child.kill().unwrap();
        child.wait().unwrap();
    }
}
