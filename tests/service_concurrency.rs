//! Many flights posted in parallel from several clients: each stored once, processed once.

mod service_support;

use std::collections::HashSet;

use service_support::{TestServer, expected_state, flight};

const INSTALLATION: &str = "sxb-parallel";
const CLIENTS: usize = 6;
const FLIGHTS_PER_CLIENT: usize = 10;

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn parallel_posts_are_all_processed_exactly_once() {
    let server = TestServer::start(|s| s.workers = 2).await;
    let base = server.url("");
    let mut clients = tokio::task::JoinSet::new();
    for c in 0..CLIENTS {
        let base = base.clone();
        clients.spawn(async move {
            // Each client has its own connection pool, and posts every flight twice.
            let client = reqwest::Client::new();
            let mut jobs = Vec::new();
            for round in 0..2 {
                for f in 0..FLIGHTS_PER_CLIENT {
                    let doc = flight(INSTALLATION, &format!("c{c}-f{f}"), "2016-06-22");
                    let response = client
                        .post(format!("{base}/v1/installations/{INSTALLATION}/flights"))
                        .json(&doc)
                        .send()
                        .await
                        .unwrap();
                    let status = response.status().as_u16();
                    let body: serde_json::Value = response.json().await.unwrap();
                    assert_eq!(status, if round == 0 { 202 } else { 200 }, "{body}");
                    jobs.push((format!("c{c}-f{f}"), body["job"].as_i64().unwrap()));
                }
            }
            jobs
        });
    }
    let posted: Vec<(String, i64)> = clients.join_all().await.into_iter().flatten().collect();
    let distinct: HashSet<i64> = posted.iter().map(|(_, job)| *job).collect();
    assert_eq!(
        distinct.len(),
        CLIENTS * FLIGHTS_PER_CLIENT,
        "a repeat got a new job"
    );

    let expected = expected_state(&flight(INSTALLATION, "any", "2016-06-22"));
    for job in &distinct {
        let done = server.wait_for_job(*job).await;
        assert_eq!(done["state"], expected, "{done}");
        assert_eq!(done["attempts"], 1, "run once: {done}");
    }
    let (_, flights) = server
        .get(&format!("/v1/installations/{INSTALLATION}/flights"), None)
        .await;
    let flights = flights.as_array().unwrap();
    assert_eq!(flights.len(), CLIENTS * FLIGHTS_PER_CLIENT);
    assert!(flights.iter().all(|f| f["jobs"] == 1));
    if expected == "succeeded" {
        for (flight_id, _) in posted.iter().take(FLIGHTS_PER_CLIENT) {
            let (_, history) = server
                .get(
                    &format!("/v1/installations/{INSTALLATION}/flights/{flight_id}/results"),
                    None,
                )
                .await;
            assert_eq!(history.as_array().unwrap().len(), 1, "one result per job");
        }
    }
    server.stop().await;
}
