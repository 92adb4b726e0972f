//! Jobs: the durable queue's storage. Claim with one atomic `UPDATE … RETURNING` inside a
//! committed write transaction (a claim whose commit fails, e.g. on a full disk, is an error,
//! never a job); complete, fail or retry only a job that is still `running`, so that a job
//! re-queued after a crash is never completed twice.
//!
//! Attempts count the runs a job is responsible for: storage failures ([`Store::defer_job`])
//! and crashes that merely coincided with it (several jobs running, [`Store::requeue_orphans`])
//! give the attempt back; such a job is marked `suspect` and runs alone next time, so that a
//! job that really kills the process is counted and stopped.

use std::time::Duration;

use serde::Serialize;
use sqlx::Row;

use super::dialect::{StoreRow, WritePool, on_backend};
use super::faults::FaultPoint;
use super::flights::StoredFlight;
use super::installations::InstallationSettings;
use super::{Store, StoreError};
use crate::flight::AdjustmentDocument;

/// A job's id, as in `/v1/jobs/{job}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(transparent)]
pub struct JobId(pub i64);

impl std::fmt::Display for JobId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    Queued,
    Running,
    Succeeded,
    Failed,
}

impl JobState {
    fn parse(s: &str) -> Result<Self, StoreError> {
        Ok(match s {
            "queued" => Self::Queued,
            "running" => Self::Running,
            "succeeded" => Self::Succeeded,
            "failed" => Self::Failed,
            other => return Err(StoreError::corrupt("job state", other)),
        })
    }
}

/// A job as the API shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JobView {
    pub id: JobId,
    pub state: JobState,
    pub installation: String,
    pub flight_id: String,
    pub attempts: i64,
    pub error: Option<String>,
    /// A rerun with its own options (null for the ingest job).
    pub options_override: Option<serde_json::Value>,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
}

/// A job a worker has claimed, with everything it needs to run.
#[derive(Debug, Clone)]
pub struct ClaimedJob {
    pub id: JobId,
    /// Claims so far, this one included.
    pub attempts: i64,
    pub max_attempts: i64,
    pub options_override: Option<AdjustmentDocument>,
    pub flight: StoredFlight,
    pub installation_settings: InstallationSettings,
    /// The process ended while this job ran beside others: run it alone.
    pub suspect: bool,
    /// Storage failures this job met so far (for its next delay).
    pub transient_failures: i64,
}

/// The columns [`job_view`] reads, over `jobs j` and its flight `f`.
pub(super) const JOB_VIEW: &str = "select j.id, j.state, j.attempts, j.error, j.options_override,
        j.created_at, j.started_at, j.finished_at, f.installation, f.flight_id
    from jobs j join flights f on f.id = j.flight";

/// A job as the API shows it, from a row of [`JOB_VIEW`].
pub(super) fn job_view(r: &impl StoreRow) -> Result<JobView, StoreError> {
    let state: String = r.col("state")?;
    let options: Option<String> = r.col("options_override")?;
    Ok(JobView {
        id: JobId(r.col("id")?),
        state: JobState::parse(&state)?,
        installation: r.col("installation")?,
        flight_id: r.col("flight_id")?,
        attempts: r.col("attempts")?,
        error: r.col("error")?,
        options_override: options
            .map(|s| serde_json::from_str(&s))
            .transpose()
            .map_err(|e| StoreError::corrupt("rerun options", e))?,
        created_at: r.col("created_at")?,
        started_at: r.col("started_at")?,
        finished_at: r.col("finished_at")?,
    })
}

/// `attempts` less the one given back, never below 0 (`max` of two values is spelled
/// differently by the backends).
const ATTEMPT_BACK: &str = "case when attempts > 0 then attempts - 1 else 0 end";

/// Jobs per state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct QueueCounts {
    pub queued: i64,
    pub running: i64,
    pub succeeded: i64,
    pub failed: i64,
}

/// How long a claimed job stays a worker's without a heartbeat, by default
/// ([`Store::with_job_lease`], setting `job_lease_ms`): an instance that dies (or loses the
/// database) for longer loses its jobs to the others. Workers renew every third of it.
pub const JOB_LEASE: Duration = Duration::from_secs(30);

/// Whose a running job is: `lease_owner` is this process, `lease_until` not past. A job
/// re-queued from under a stalled instance is completed by the instance that claimed it next,
/// never by both.
const MINE: &str = "state = 'running' and lease_owner = $";

impl Store {
    /// Claims the oldest queued job that is due, or `None`. One statement: two workers (or two
    /// instances) can never claim the same job. The job is leased to this process for
    /// its lease ([`JOB_LEASE`] by default): renewed by [`Store::renew_leases`], taken back by
    /// [`Store::requeue_expired`] on any instance once it lapses.
    ///
    /// The claim commits before the job is handed out: in autocommit mode SQLite reports a
    /// failed commit (a full disk) only when the statement is reset, after `RETURNING` has
    /// produced the row, so a worker would run a job that is still `queued`.
    pub async fn claim_job(&self) -> Result<Option<ClaimedJob>, StoreError> {
        on_backend!(self, |pool, sql| {
            let mut tx = pool.begin_write().await?;
            let claimed = sqlx::query(sqlx::AssertSqlSafe(format!(
                "update jobs set state = 'running', attempts = attempts + 1, started_at = {now},
                     lease_owner = $1, lease_until = {lease_end}
                 where id = (select id from jobs where state = 'queued' and run_after <= {now}
                             order by id limit 1{skip_locked})
                 returning id, flight, attempts, max_attempts, options_override, suspect,
                           transient_failures",
                now = sql.now,
                lease_end = sql.now_plus("$2"),
                skip_locked = sql.skip_locked,
            )))
            .bind(&*self.instance)
            .bind(self.lease.as_secs_f64())
            .fetch_optional(&mut *tx)
            .await?;
            let Some(row) = claimed else {
                tx.rollback().await?;
                return Ok(None);
            };
            let id = JobId(row.try_get("id")?);
            let options_override = row
                .try_get::<Option<String>, _>("options_override")?
                .map(|s| serde_json::from_str(&s))
                .transpose()
                .map_err(|e| StoreError::corrupt("rerun options", e))?;
            let flight = sqlx::query(
                "select f.id, f.installation, f.flight_id, f.document, i.settings
                 from flights f join installations i on i.name = f.installation where f.id = $1",
            )
            .bind(row.try_get::<i64, _>("flight")?)
            .fetch_one(&mut *tx)
            .await?;
            self.faults.check(FaultPoint::Claim)?;
            tx.commit().await?;
            let settings: String = flight.try_get("settings")?;
            Ok(Some(ClaimedJob {
                id,
                attempts: row.try_get("attempts")?,
                max_attempts: row.try_get("max_attempts")?,
                options_override,
                flight: StoredFlight {
                    row_id: flight.try_get("id")?,
                    installation: flight.try_get("installation")?,
                    flight_id: flight.try_get("flight_id")?,
                    document: flight.try_get("document")?,
                },
                installation_settings: serde_json::from_str(&settings)
                    .map_err(|e| StoreError::corrupt("installation settings", e))?,
                suspect: row.try_get::<i64, _>("suspect")? != 0,
                transient_failures: row.try_get("transient_failures")?,
            }))
        })
    }

    /// Extends the lease of every job this process is running by a whole lease (the
    /// heartbeat, every [`Store::lease_renewal`]). Returns the jobs renewed.
    pub async fn renew_leases(&self) -> Result<u64, StoreError> {
        on_backend!(self, |pool, sql| {
            let done = sqlx::query(sqlx::AssertSqlSafe(format!(
                "update jobs set lease_until = {} where {MINE}1",
                sql.now_plus("$2")
            )))
            .bind(&*self.instance)
            .bind(self.lease.as_secs_f64())
            .execute(pool)
            .await?;
            Ok(done.rows_affected())
        })
    }

    /// Puts a running job that met a storage failure back in the queue, due after `delay`,
    /// giving back its attempt: the machine failed, not the job. Returns false where it was
    /// no longer this process's.
    pub async fn defer_job(
        &self,
        id: JobId,
        error: &str,
        delay: Duration,
    ) -> Result<bool, StoreError> {
        on_backend!(self, |pool, sql| {
            self.faults.check(FaultPoint::Fail)?;
            let done = sqlx::query(sqlx::AssertSqlSafe(format!(
                "update jobs set state = 'queued', started_at = null, lease_owner = null,
                     attempts = {attempts_back}, transient_failures = transient_failures + 1,
                     run_after = {due}, error = $3
                 where id = $1 and {MINE}4",
                attempts_back = ATTEMPT_BACK,
                due = sql.now_plus("$2"),
            )))
            .bind(id.0)
            .bind(delay.as_secs_f64())
            .bind(error)
            .bind(&*self.instance)
            .execute(pool)
            .await?;
            Ok(done.rows_affected() == 1)
        })
    }

    /// Records a failure of a running job. With `retry_in`, and attempts left, the job goes
    /// back to the queue due after that delay; otherwise it is `failed` for good. Returns the
    /// job's new state, `None` where it was no longer this process's.
    pub async fn fail_job(
        &self,
        id: JobId,
        error: &str,
        retry_in: Option<Duration>,
    ) -> Result<Option<JobState>, StoreError> {
        on_backend!(self, |pool, sql| {
            self.faults.check(FaultPoint::Fail)?;
            let retry = "$2 is not null and attempts < max_attempts";
            let state: Option<String> = sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
                "update jobs set
                     state = case when {retry} then 'queued' else 'failed' end,
                     run_after = case when {retry} then {due} else run_after end,
                     finished_at = case when {retry} then null else {now} end,
                     lease_owner = null,
                     error = $3
                 where id = $1 and {MINE}4
                 returning state",
                due = sql.now_plus("$2"),
                now = sql.now,
            )))
            .bind(id.0)
            .bind(retry_in.map(|d| d.as_secs_f64()))
            .bind(error)
            .bind(&*self.instance)
            .fetch_optional(pool)
            .await?;
            state.as_deref().map(JobState::parse).transpose()
        })
    }

    /// Puts a running job back in the queue (shutdown past the drain timeout), giving back
    /// its attempt: the shutdown interrupted it, not a fault of its own.
    pub async fn release_job(&self, id: JobId) -> Result<bool, StoreError> {
        on_backend!(self, |pool, sql| {
            let done = sqlx::query(sqlx::AssertSqlSafe(format!(
                "update jobs set state = 'queued', started_at = null, lease_owner = null,
                     attempts = {ATTEMPT_BACK}
                 where id = $1 and {MINE}2"
            )))
            .bind(id.0)
            .bind(&*self.instance)
            .execute(pool)
            .await?;
            Ok(done.rows_affected() == 1)
        })
    }

    /// At start-up. SQLite, one process per database: every job left `running` is an
    /// orphan of the previous process. PostgreSQL, where other instances may be running
    /// their jobs: only jobs whose lease has lapsed ([`Store::requeue_expired`]).
    /// Returns (re-queued, failed).
    pub async fn requeue_orphans(&self) -> Result<(u64, u64), StoreError> {
        match self.backend {
            super::Backend::Sqlite(_) => self.requeue_running(false).await,
            super::Backend::Postgres(_) => self.requeue_expired().await,
        }
    }

    /// Takes back every running job whose lease has lapsed (its instance died, or lost the
    /// database for longer than its lease); any instance may, any number of times.
    /// Returns (re-queued, failed).
    pub async fn requeue_expired(&self) -> Result<(u64, u64), StoreError> {
        self.requeue_running(true).await
    }

    /// Re-queues running jobs: all of them, or (`expired_only`) those whose lease lapsed. Where a
    /// job ran alone in its process, the crash counts as one of its attempts (a job that keeps
    /// killing the process must not loop) and it fails once they are used up; where several
    /// ran in one process, none is blamed: each gets its attempt back and is marked suspect,
    /// to run alone next time.
    async fn requeue_running(&self, expired_only: bool) -> Result<(u64, u64), StoreError> {
        on_backend!(self, |pool, sql| {
            let orphan = if expired_only {
                format!(
                    "state = 'running' and (lease_until is null or lease_until < {})",
                    sql.now
                )
            } else {
                "state = 'running'".to_string()
            };
            // Jobs per process: a job that ran alone is to blame for the crash.
            let alone = "(select count(*) from jobs o where o.state = 'running'
                  and o.lease_owner is not distinct from jobs.lease_owner) = 1";
            let mut tx = pool.begin_write().await?;
            let failed = sqlx::query(sqlx::AssertSqlSafe(format!(
                "update jobs set state = 'failed', finished_at = {now}, lease_owner = null,
                     error = 'the process ended ' || attempts || ' times while this job ran \
                              alone (interrupted; it is taken to be the cause)'
                 where {orphan} and {alone} and attempts >= max_attempts",
                now = sql.now
            )))
            .execute(&mut *tx)
            .await?
            .rows_affected();
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "update jobs set attempts = {ATTEMPT_BACK}, suspect = 1
                 where {orphan} and not {alone}"
            )))
            .execute(&mut *tx)
            .await?;
            let requeued = sqlx::query(sqlx::AssertSqlSafe(format!(
                "update jobs set state = 'queued', started_at = null, lease_owner = null
                 where {orphan}"
            )))
            .execute(&mut *tx)
            .await?
            .rows_affected();
            tx.commit().await?;
            Ok((requeued, failed))
        })
    }

    /// Lets every lease lapse, as if their instances had died a lease ago (tests).
    #[doc(hidden)]
    pub async fn lapse_leases(&self) -> Result<u64, StoreError> {
        on_backend!(self, |pool, sql| {
            let done = sqlx::query(
                "update jobs set lease_until = '2000-01-01T00:00:00.000Z' where state = 'running'",
            )
            .execute(pool)
            .await?;
            Ok(done.rows_affected())
        })
    }

    pub async fn get_job(&self, id: JobId) -> Result<Option<JobView>, StoreError> {
        on_backend!(self, |pool, sql| {
            let row = sqlx::query(sqlx::AssertSqlSafe(format!("{JOB_VIEW} where j.id = $1")))
                .bind(id.0)
                .fetch_optional(pool)
                .await?;
            row.as_ref().map(job_view).transpose()
        })
    }

    pub async fn queue_counts(&self) -> Result<QueueCounts, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query("select state, count(*) as n from jobs group by state")
                .fetch_all(pool)
                .await?;
            let mut counts = QueueCounts::default();
            for r in rows {
                let n: i64 = r.try_get("n")?;
                match JobState::parse(&r.try_get::<String, _>("state")?)? {
                    JobState::Queued => counts.queued = n,
                    JobState::Running => counts.running = n,
                    JobState::Succeeded => counts.succeeded = n,
                    JobState::Failed => counts.failed = n,
                }
            }
            Ok(counts)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::IngestOutcome;
    use crate::store::flights::tests::new_flight;
    use crate::store::testing::temp_store;

    async fn queue(store: &Store, n: usize, max_attempts: u32) -> Vec<JobId> {
        let mut jobs = Vec::new();
        for i in 0..n {
            let id = format!("f{i}");
            let flight = new_flight(&id, "2001-01-29", id.as_bytes(), &id);
            let IngestOutcome::Queued(job) = store
                .ingest_flight(&flight, 100, max_attempts)
                .await
                .unwrap()
            else {
                panic!()
            };
            jobs.push(job);
        }
        jobs
    }

    #[tokio::test]
    async fn claims_in_order_and_never_twice_under_concurrency() {
        let (store, _dir) = temp_store().await;
        let jobs = queue(&store, 20, 3).await;
        let mut tasks = tokio::task::JoinSet::new();
        for _ in 0..6 {
            let store = store.clone();
            tasks.spawn(async move {
                let mut mine = Vec::new();
                while let Some(job) = store.claim_job().await.unwrap() {
                    assert_eq!(job.attempts, 1);
                    assert_eq!(job.flight.installation, "top30");
                    mine.push(job.id);
                }
                mine
            });
        }
        let mut claimed: Vec<JobId> = tasks.join_all().await.into_iter().flatten().collect();
        claimed.sort();
        assert_eq!(claimed, jobs);
        assert_eq!(
            store.queue_counts().await.unwrap(),
            QueueCounts {
                running: 20,
                ..Default::default()
            }
        );
    }

    #[tokio::test]
    async fn retryable_failures_requeue_until_attempts_run_out() {
        let (store, _dir) = temp_store().await;
        let [job] = queue(&store, 1, 2).await[..] else {
            panic!()
        };
        let claimed = store.claim_job().await.unwrap().unwrap();
        assert_eq!(claimed.id, job);
        let retry = Some(Duration::ZERO);
        assert_eq!(
            store.fail_job(job, "busy", retry).await.unwrap(),
            Some(JobState::Queued)
        );
        let again = store.claim_job().await.unwrap().unwrap();
        assert_eq!(again.attempts, 2);
        assert_eq!(
            store.fail_job(job, "busy", retry).await.unwrap(),
            Some(JobState::Failed)
        );
        let view = store.get_job(job).await.unwrap().unwrap();
        assert_eq!(
            (view.state, view.error.as_deref(), view.attempts),
            (JobState::Failed, Some("busy"), 2)
        );
        assert!(view.finished_at.is_some());
        // Not running any more: nothing changes.
        assert_eq!(store.fail_job(job, "late", None).await.unwrap(), None);
        assert!(store.claim_job().await.unwrap().is_none());
    }

    #[tokio::test]
    async fn a_delayed_retry_is_not_claimed_before_it_is_due() {
        let (store, _dir) = temp_store().await;
        let [job] = queue(&store, 1, 3).await[..] else {
            panic!()
        };
        store.claim_job().await.unwrap().unwrap();
        store
            .fail_job(job, "busy", Some(Duration::from_secs(3600)))
            .await
            .unwrap();
        assert!(store.claim_job().await.unwrap().is_none());
        assert_eq!(store.queue_counts().await.unwrap().queued, 1);
    }

    /// The process "dies": its leases lapse, and the next start (or, on PostgreSQL, any
    /// instance's sweep) takes its jobs back.
    async fn orphans(store: &Store) -> (u64, u64) {
        store.lapse_leases().await.unwrap();
        store.requeue_orphans().await.unwrap()
    }

    #[tokio::test]
    async fn fatal_failures_are_not_retried_and_orphans_are_requeued() {
        let (store, _dir) = temp_store().await;
        let jobs = queue(&store, 3, 2).await;
        for _ in 0..3 {
            store.claim_job().await.unwrap().unwrap();
        }
        assert_eq!(
            store
                .fail_job(jobs[0], "engine refused", None)
                .await
                .unwrap(),
            Some(JobState::Failed)
        );
        // The process "dies" with jobs 1 and 2 running: neither is blamed, both run alone
        // next time, and however often such crashes coincide, no attempt is used up.
        for _ in 0..5 {
            assert_eq!(orphans(&store).await, (2, 0));
            for _ in 0..2 {
                let job = store.claim_job().await.unwrap().unwrap();
                assert_eq!((job.attempts, job.suspect), (1, true));
            }
        }
        assert_eq!(orphans(&store).await, (2, 0));
        // Job 1 runs alone and the process dies: that counts, twice is its end.
        let alone = store.claim_job().await.unwrap().unwrap();
        assert_eq!(alone.id, jobs[1]);
        assert_eq!(orphans(&store).await, (1, 0));
        assert_eq!(store.claim_job().await.unwrap().unwrap().attempts, 2);
        assert_eq!(orphans(&store).await, (0, 1));
        let view = store.get_job(jobs[1]).await.unwrap().unwrap();
        assert_eq!(view.state, JobState::Failed);
        assert!(
            view.error
                .unwrap()
                .contains("2 times while this job ran alone")
        );
        // Job 2 is untouched by job 1's verdict.
        let view = store.get_job(jobs[2]).await.unwrap().unwrap();
        assert_eq!((view.state, view.attempts), (JobState::Queued, 0));
        assert!(
            store
                .release_job(jobs[1])
                .await
                .is_ok_and(|released| !released)
        );
    }

    /// Two instances on one database: a live lease is left alone, a lapsed one is taken back
    /// by the other instance, and the stalled owner can then neither complete, fail, defer
    /// nor renew the job it lost: each job's result is stored once.
    #[tokio::test]
    async fn a_lapsed_lease_moves_the_job_to_another_instance_and_the_old_owner_loses_it() {
        let (a, b, _dir) = crate::store::testing::temp_store_pair().await;
        assert_ne!(a.instance(), b.instance());
        let jobs = queue(&a, 1, 3).await;
        let claimed = a.claim_job().await.unwrap().unwrap();
        assert_eq!(claimed.id, jobs[0]);
        assert_eq!(b.requeue_expired().await.unwrap(), (0, 0), "a live lease");
        assert_eq!(a.renew_leases().await.unwrap(), 1);
        assert_eq!(b.renew_leases().await.unwrap(), 0, "not b's");
        a.lapse_leases().await.unwrap();
        // One job ran alone on the dead instance: the crash counts as its attempt.
        assert_eq!(b.requeue_expired().await.unwrap(), (1, 0));
        let again = b.claim_job().await.unwrap().unwrap();
        assert_eq!(
            (again.id, again.attempts, again.suspect),
            (jobs[0], 2, false)
        );
        let r = crate::store::results::tests::sample_result(1.0);
        let columns = crate::store::ResultColumns::from_result(&r).unwrap();
        let json = serde_json::to_string(&r).unwrap();
        assert!(!a.complete_job(claimed.id, &columns, &json).await.unwrap());
        assert_eq!(a.fail_job(claimed.id, "late", None).await.unwrap(), None);
        assert!(
            !a.defer_job(claimed.id, "late", Duration::ZERO)
                .await
                .unwrap()
        );
        assert!(!a.release_job(claimed.id).await.unwrap());
        assert_eq!(a.renew_leases().await.unwrap(), 0);
        assert!(b.complete_job(again.id, &columns, &json).await.unwrap());
        assert_eq!(
            b.get_job(again.id).await.unwrap().unwrap().state,
            JobState::Succeeded
        );
        assert_eq!(b.result_history("top30", "f0").await.unwrap().len(), 1);
    }

    #[tokio::test]
    async fn a_claim_whose_commit_fails_is_an_error_and_leaves_the_job_queued() {
        let (store, _dir) = temp_store().await;
        let [job] = queue(&store, 1, 3).await[..] else {
            panic!()
        };
        store.faults().fail(FaultPoint::Claim, 13, 1);
        let e = store.claim_job().await.unwrap_err();
        assert!(e.is_retryable(), "SQLITE_FULL is transient: {e}");
        let view = store.get_job(job).await.unwrap().unwrap();
        assert_eq!((view.state, view.attempts), (JobState::Queued, 0));
        let claimed = store.claim_job().await.unwrap().unwrap();
        assert_eq!((claimed.id, claimed.attempts), (job, 1));
    }

    #[tokio::test]
    async fn a_deferred_job_keeps_its_attempts_and_waits() {
        let (store, _dir) = temp_store().await;
        let [job] = queue(&store, 1, 1).await[..] else {
            panic!()
        };
        for n in 1..=4 {
            let claimed = store.claim_job().await.unwrap().unwrap();
            assert_eq!((claimed.attempts, claimed.transient_failures), (1, n - 1));
            assert!(
                store
                    .defer_job(job, "database or disk is full", Duration::ZERO)
                    .await
                    .unwrap()
            );
        }
        let view = store.get_job(job).await.unwrap().unwrap();
        assert_eq!((view.state, view.attempts), (JobState::Queued, 0));
        store.claim_job().await.unwrap().unwrap();
        store
            .defer_job(job, "full", Duration::from_secs(3600))
            .await
            .unwrap();
        assert!(store.claim_job().await.unwrap().is_none(), "not due yet");
        assert!(!store.defer_job(job, "late", Duration::ZERO).await.unwrap());
    }
}
