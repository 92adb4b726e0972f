//! `GET /v1/jobs`: jobs filtered by state, installation and creation time, newest first, paged
//! by keyset (`before` = the last id of the previous page), so that a page stays right while
//! new jobs arrive.

use super::dialect::on_backend;
use super::jobs::{JOB_VIEW, JobId, JobState, JobView, job_view};
use super::{Store, StoreError};

/// Which jobs, and how many.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JobFilter {
    pub state: Option<JobState>,
    pub installation: Option<String>,
    /// Only jobs created at or after this UTC ISO 8601 instant (text comparison: the store
    /// writes `YYYY-MM-DDTHH:MM:SS.sssZ`).
    pub since: Option<String>,
    /// Only jobs with a smaller id (the previous page's last).
    pub before: Option<JobId>,
    pub limit: u32,
}

fn state_name(state: JobState) -> &'static str {
    match state {
        JobState::Queued => "queued",
        JobState::Running => "running",
        JobState::Succeeded => "succeeded",
        JobState::Failed => "failed",
    }
}

/// The state of `name` as the API and the table spell it.
pub fn parse_job_state(name: &str) -> Option<JobState> {
    [
        JobState::Queued,
        JobState::Running,
        JobState::Succeeded,
        JobState::Failed,
    ]
    .into_iter()
    .find(|s| state_name(*s) == name)
}

impl Store {
    /// One page of jobs, newest first; one more than `limit` is read to tell whether another
    /// page follows (returned as the second value).
    pub async fn list_jobs(&self, filter: &JobFilter) -> Result<(Vec<JobView>, bool), StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query(sqlx::AssertSqlSafe(format!(
                "{JOB_VIEW}
                 where ($1 is null or j.state = $1) and ($2 is null or f.installation = $2)
                   and ($3 is null or j.created_at >= $3) and ($4 is null or j.id < $4)
                 order by j.id desc limit $5"
            )))
            .bind(filter.state.map(state_name))
            .bind(&filter.installation)
            .bind(&filter.since)
            .bind(filter.before.map(|b| b.0))
            .bind(i64::from(filter.limit) + 1)
            .fetch_all(pool)
            .await?;
            let more = rows.len() > filter.limit as usize;
            let jobs = rows
                .iter()
                .take(filter.limit as usize)
                .map(job_view)
                .collect::<Result<Vec<_>, StoreError>>()?;
            Ok((jobs, more))
        })
    }
}

#[cfg(test)]
mod tests {
    use chrono::NaiveDate;

    use super::*;
    use crate::store::testing::temp_store;
    use crate::store::{IngestOutcome, NewFlight};

    #[tokio::test]
    async fn filters_and_keyset_pages() {
        let (store, _dir) = temp_store().await;
        for (installation, flight_id) in [("a", "1"), ("b", "2"), ("a", "3"), ("a", "4")] {
            let flight = NewFlight {
                installation,
                flight_id,
                day: NaiveDate::from_ymd_opt(2026, 12, 1).unwrap(),
                angle_unit: "gon",
                document: flight_id.as_bytes(),
                sha256: flight_id,
            };
            let outcome = store.ingest_flight(&flight, 100, 1).await.unwrap();
            assert!(matches!(outcome, IngestOutcome::Queued(_)));
        }
        let claimed = store.claim_job().await.unwrap().unwrap();
        store
            .fail_job(claimed.id, "engine refused", None)
            .await
            .unwrap();

        let page = |filter: JobFilter| {
            let store = store.clone();
            async move {
                let (jobs, more) = store.list_jobs(&filter).await.unwrap();
                (
                    jobs.iter().map(|j| j.flight_id.clone()).collect::<Vec<_>>(),
                    more,
                )
            }
        };
        let all_a = JobFilter {
            installation: Some("a".into()),
            limit: 2,
            ..Default::default()
        };
        assert_eq!(
            page(all_a.clone()).await,
            (vec!["4".into(), "3".into()], true)
        );
        let (first, _) = store.list_jobs(&all_a).await.unwrap();
        let next = JobFilter {
            before: Some(first[1].id),
            ..all_a.clone()
        };
        assert_eq!(page(next).await, (vec!["1".into()], false));
        let failed = JobFilter {
            state: Some(JobState::Failed),
            limit: 10,
            ..Default::default()
        };
        assert_eq!(page(failed).await, (vec!["1".into()], false));
        let future = JobFilter {
            since: Some("2999-01-01T00:00:00Z".into()),
            limit: 10,
            ..Default::default()
        };
        assert_eq!(page(future).await, (vec![], false));
        assert_eq!(parse_job_state("succeeded"), Some(JobState::Succeeded));
        assert_eq!(parse_job_state("done"), None);
    }
}
