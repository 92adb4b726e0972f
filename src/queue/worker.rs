//! The worker pool: a semaphore of N permits, a `JoinSet` of running jobs, a cancellation
//! token, and a drain timeout after which what still runs is put back in the queue.
//!
//! Storage trouble (a full disk, a read-only file) is waited out, never spun on: a failing
//! claim backs the pool off exponentially (capped), a result that cannot be stored is kept
//! and stored again later, a job that met a storage failure is deferred without using up an
//! attempt, and each change between failing and healthy is logged once. A `suspect` job (the
//! process ended while it ran beside others) runs alone.

use std::collections::HashSet;
use std::panic::AssertUnwindSafe;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::{Notify, Semaphore};
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;
use tracing::Instrument;

use super::backoff::{Backoff, StorageHealth};
use super::runner::{JobError, panic_message, run_engine};
use crate::adjust::AdjustmentResult;
use crate::flight::FlightDefaults;
use crate::monitoring::ForecastRefresher;
use crate::store::{ClaimedJob, JobId, JobState, ResultColumns, Store};
use crate::telemetry::spawn_blocking_in_span;

/// How the pool runs.
#[derive(Debug, Clone)]
pub struct PoolOptions {
    pub workers: usize,
    /// Idle workers look for due jobs at least this often (retries become due silently).
    pub poll_interval: Duration,
    /// On cancellation, how long running jobs may finish.
    pub drain_timeout: Duration,
    /// First retry delay; doubled on each further attempt (and storage failure).
    pub retry_base: Duration,
    /// Longest wait after storage failures.
    pub retry_cap: Duration,
}

/// What runs a claimed job: [`run_engine`] in the service, a stand-in in the pool's tests.
pub type Engine =
    Arc<dyn Fn(&ClaimedJob, &FlightDefaults) -> Result<AdjustmentResult, JobError> + Send + Sync>;

/// Runs queued jobs until cancelled.
#[derive(Clone)]
pub struct WorkerPool {
    store: Store,
    defaults: Arc<FlightDefaults>,
    options: PoolOptions,
    wake: Arc<Notify>,
    engine: Engine,
    refresher: Option<ForecastRefresher>,
    health: Arc<Mutex<StorageHealth>>,
    /// Fires on shutdown (set by [`WorkerPool::run`]): ends waits for storage to recover.
    stop: CancellationToken,
}

impl std::fmt::Debug for WorkerPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorkerPool")
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

impl WorkerPool {
    /// `defaults`: the service's fallback sigmas and options (installation settings win).
    pub fn new(store: Store, defaults: FlightDefaults, options: PoolOptions) -> Self {
        Self::with_engine(store, defaults, options, Arc::new(run_engine))
    }

    /// A pool that runs `engine` instead of the adjustment.
    pub fn with_engine(
        store: Store,
        defaults: FlightDefaults,
        options: PoolOptions,
        engine: Engine,
    ) -> Self {
        Self {
            store,
            defaults: Arc::new(defaults),
            options,
            wake: Arc::new(Notify::new()),
            engine,
            refresher: None,
            health: Arc::default(),
            stop: CancellationToken::new(),
        }
    }

    fn backoff(&self) -> Backoff {
        Backoff {
            base: self.options.retry_base,
            cap: self.options.retry_cap.max(self.options.retry_base),
        }
    }

    fn storage_failed(&self, what: &str, error: &dyn std::fmt::Display) -> Duration {
        let failures = self
            .health
            .lock()
            .expect("not poisoned")
            .failed(what, error);
        metrics::counter!("dgcal_storage_failures_total", "operation" => what.to_string())
            .increment(1);
        self.backoff().delay(failures)
    }

    fn storage_ok(&self) {
        self.health.lock().expect("not poisoned").recovered();
    }

    /// Sleeps `delay` unless shutdown comes first; false on shutdown.
    async fn pause(&self, delay: Duration) -> bool {
        tokio::select! {
            () = self.stop.cancelled() => false,
            () = tokio::time::sleep(delay) => true,
        }
    }

    /// Has `refresher` bring the installation's DG forecasts up to date after each result.
    pub fn with_refresher(mut self, refresher: ForecastRefresher) -> Self {
        self.refresher = Some(refresher);
        self
    }

    /// Wakes an idle pool at once (after an ingest) instead of at the next poll.
    pub fn waker(&self) -> Arc<Notify> {
        self.wake.clone()
    }

    /// Claims and runs jobs, at most `workers` at once, until `cancel` fires; then lets
    /// running jobs finish within the drain timeout and re-queues the rest.
    pub async fn run(mut self, cancel: CancellationToken) {
        self.stop = cancel.clone();
        let workers = self.options.workers.max(1);
        let permits = Arc::new(Semaphore::new(workers));
        let in_flight: Arc<Mutex<HashSet<JobId>>> = Arc::default();
        let mut running = JoinSet::new();
        let leases = tokio::spawn(self.clone().keep_leases(cancel.clone()));
        tracing::info!(workers = self.options.workers, "worker pool started");
        loop {
            while running.try_join_next().is_some() {}
            let mut permit = tokio::select! {
                () = cancel.cancelled() => break,
                permit = permits.clone().acquire_owned() => permit.expect("the semaphore is never closed"),
            };
            let job = match self.store.claim_job().await {
                Ok(job) => {
                    self.storage_ok();
                    job
                }
                Err(e) => {
                    drop(permit);
                    let delay = self.storage_failed("claim", &e);
                    if !self.pause(delay).await {
                        break;
                    }
                    continue;
                }
            };
            let Some(job) = job else {
                drop(permit);
                tokio::select! {
                    () = cancel.cancelled() => break,
                    () = self.wake.notified() => {}
                    () = tokio::time::sleep(self.options.poll_interval) => {}
                }
                continue;
            };
            if job.suspect && workers > 1 {
                // Alone: wait for every other job to end, and start none beside it.
                tracing::info!(job.id = %job.id, "suspect job (the process ended while it ran beside others): running it alone");
                let rest = u32::try_from(workers - 1).unwrap_or(u32::MAX);
                tokio::select! {
                    () = cancel.cancelled() => {
                        let _ = self.store.release_job(job.id).await;
                        break;
                    }
                    others = permits.clone().acquire_many_owned(rest) => {
                        permit.merge(others.expect("the semaphore is never closed"));
                    }
                }
            }
            in_flight.lock().expect("not poisoned").insert(job.id);
            let this = self.clone();
            let in_flight = in_flight.clone();
            running.spawn(async move {
                let id = job.id;
                this.process(job).await;
                in_flight.lock().expect("not poisoned").remove(&id);
                drop(permit);
            });
        }
        self.drain(running, in_flight).await;
        leases.abort();
    }

    /// The heartbeat: renews the leases of this process's running jobs every
    /// [`Store::lease_renewal`] and takes back jobs whose lease lapsed (an instance that died: on
    /// PostgreSQL any live instance re-queues its jobs within a lease).
    async fn keep_leases(self, cancel: CancellationToken) {
        loop {
            tokio::select! {
                () = cancel.cancelled() => return,
                () = tokio::time::sleep(self.store.lease_renewal()) => {}
            }
            if let Err(e) = self.store.renew_leases().await {
                tracing::warn!(error = %e, "could not renew the job leases");
                continue;
            }
            match self.store.requeue_expired().await {
                Ok((0, 0)) => {}
                Ok((requeued, failed)) => {
                    tracing::warn!(requeued, failed, "jobs whose lease lapsed taken back");
                    self.wake.notify_one();
                }
                Err(e) => tracing::warn!(error = %e, "could not take back lapsed jobs"),
            }
        }
    }

    async fn drain(&self, mut running: JoinSet<()>, in_flight: Arc<Mutex<HashSet<JobId>>>) {
        let pending = running.len();
        if pending > 0 {
            tracing::info!(
                jobs = pending,
                drain_timeout_ms = self.options.drain_timeout.as_millis() as u64,
                "draining"
            );
        }
        let drained = tokio::time::timeout(self.options.drain_timeout, async {
            while running.join_next().await.is_some() {}
        })
        .await;
        if drained.is_err() {
            running.abort_all();
            let left: Vec<JobId> = in_flight.lock().expect("not poisoned").drain().collect();
            for id in left {
                match self.store.release_job(id).await {
                    Ok(_) => tracing::warn!(job.id = %id, "drain timeout: job left queued"),
                    Err(e) => {
                        tracing::error!(job.id = %id, error = %e, "could not re-queue; it is re-queued at the next start")
                    }
                }
            }
        }
        tracing::info!("worker pool stopped");
    }

    /// Runs one claimed job and records its outcome; never panics.
    async fn process(&self, job: ClaimedJob) {
        let span = tracing::info_span!(
            "job",
            job.id = %job.id,
            installation = %job.flight.installation,
            flight_id = %job.flight.flight_id,
            attempt = job.attempts,
        );
        async move {
            let started = Instant::now();
            let id = job.id;
            let attempts = u32::try_from(job.attempts).unwrap_or(u32::MAX);
            let transient_failures = job.transient_failures;
            let outcome = self.adjust_and_store(job).await;
            let duration = started.elapsed();
            let duration_ms = duration.as_millis() as u64;
            metrics::histogram!("dgcal_job_duration_seconds").record(duration.as_secs_f64());
            let error = match outcome {
                Ok(()) => {
                    metrics::counter!("dgcal_jobs_total", "outcome" => "succeeded").increment(1);
                    tracing::info!(duration_ms, "job succeeded");
                    return;
                }
                Err(error) => error,
            };
            metrics::counter!("dgcal_job_failures_total", "kind" => error.kind()).increment(1);
            let message = error.to_string();
            let storage = matches!(&error, JobError::Store(e) if e.is_retryable());
            let recorded = if storage {
                // The machine failed, not the job: wait, without using up an attempt.
                let failures = u32::try_from(transient_failures + 1).unwrap_or(u32::MAX);
                let delay = self.backoff().delay(failures);
                self.storage_failed("job", &error);
                self.persist("defer", || self.store.defer_job(id, &message, delay))
                    .await
                    .map(|deferred| deferred.then_some(JobState::Queued))
            } else {
                let retry_in = error.is_retryable().then(|| {
                    self.options.retry_base * 2u32.saturating_pow(attempts.saturating_sub(1))
                });
                self.persist("fail", || self.store.fail_job(id, &message, retry_in))
                    .await
            };
            match recorded {
                Some(Some(JobState::Queued)) => {
                    metrics::counter!("dgcal_jobs_total", "outcome" => "retried").increment(1);
                    tracing::warn!(duration_ms, error = %error, "job failed, will retry");
                }
                Some(_) => {
                    metrics::counter!("dgcal_jobs_total", "outcome" => "failed").increment(1);
                    tracing::warn!(duration_ms, error = %error, "job failed");
                }
                // Left `running`: the next start re-queues it.
                None => tracing::error!(error = %error, "job failed and its failure could not be recorded; it runs again after the next start"),
            }
        }
        .instrument(span)
        .await;
    }

    async fn adjust_and_store(&self, job: ClaimedJob) -> Result<(), JobError> {
        let id = job.id;
        let installation = job.flight.installation.clone();
        let defaults = self.defaults.clone();
        let run = self.engine.clone();
        let engine = spawn_blocking_in_span(move || {
            std::panic::catch_unwind(AssertUnwindSafe(|| run(&job, &defaults)))
        });
        let result = match engine.await {
            Ok(Ok(result)) => result?,
            Ok(Err(panic)) => return Err(JobError::Panic(panic_message(panic.as_ref()))),
            Err(join) => return Err(JobError::Interrupted(join.to_string())),
        };
        metrics::histogram!("dgcal_adjustment_iterations").record(f64::from(result.iterations));
        tracing::info!(
            adjust.iterations = result.iterations,
            adjust.converged = result.converged,
            adjust.sigma0 = result.sigma0,
            "adjusted"
        );
        let columns = ResultColumns::from_result(&result)?;
        let json = serde_json::to_string(&result).map_err(|e| {
            JobError::Store(crate::store::StoreError::Constraint(format!(
                "result does not serialise: {e}"
            )))
        })?;
        let _change = self.refresher.as_ref().map(|r| r.change(&installation));
        // The result is kept and stored again while storage fails: recomputing it would
        // only meet the same full disk.
        match self
            .persist("complete", || self.store.complete_job(id, &columns, &json))
            .await
        {
            Some(true) => {}
            Some(false) => {
                tracing::warn!("job was no longer running; result discarded (it runs again)");
            }
            None => tracing::error!(
                "the result could not be stored; the job runs again after the next start"
            ),
        }
        Ok(())
    }

    /// Runs a store write until it succeeds, waiting out transient failures (capped
    /// exponential backoff, logged once per change of state). `None` on shutdown or on a
    /// permanent failure (logged).
    async fn persist<T, F, Fut>(&self, what: &str, mut write: F) -> Option<T>
    where
        F: FnMut() -> Fut,
        Fut: std::future::Future<Output = Result<T, crate::store::StoreError>>,
    {
        loop {
            match write().await {
                Ok(value) => {
                    self.storage_ok();
                    return Some(value);
                }
                Err(e) if e.is_retryable() => {
                    let delay = self.storage_failed(what, &e);
                    if !self.pause(delay).await {
                        return None;
                    }
                }
                Err(e) => {
                    tracing::error!(error = %e, "storing the job's outcome ({what}) failed");
                    return None;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::testing::temp_store;
    use crate::store::{IngestOutcome, NewFlight};

    fn options(workers: usize) -> PoolOptions {
        PoolOptions {
            workers,
            poll_interval: Duration::from_millis(20),
            drain_timeout: Duration::from_secs(5),
            retry_base: Duration::from_millis(10),
            retry_cap: Duration::from_millis(200),
        }
    }

    async fn ingest(store: &Store, flight_id: &str, document: &[u8]) -> JobId {
        let sha = crate::settings::sha256_hex(document);
        let flight = NewFlight {
            installation: "inst",
            flight_id,
            day: "2001-01-29".parse().unwrap(),
            angle_unit: "gon",
            document,
            sha256: &sha,
        };
        let IngestOutcome::Queued(job) = store.ingest_flight(&flight, 100, 3).await.unwrap() else {
            panic!()
        };
        job
    }

    async fn wait_until_settled(store: &Store, n: i64) -> crate::store::QueueCounts {
        for _ in 0..500 {
            let c = store.queue_counts().await.unwrap();
            if c.succeeded + c.failed == n {
                return c;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        panic!(
            "jobs did not settle: {:?}",
            store.queue_counts().await.unwrap()
        );
    }

    #[tokio::test]
    async fn fatal_failures_end_failed_once_with_their_error_and_the_pool_drains() {
        let (store, _dir) = temp_store().await;
        let mut jobs = Vec::new();
        for i in 0..5 {
            // Not a flight document: the runner refuses it without retrying.
            jobs.push(
                ingest(
                    &store,
                    &format!("f{i}"),
                    format!("{{\"n\": {i}}}").as_bytes(),
                )
                .await,
            );
        }
        let pool = WorkerPool::new(store.clone(), FlightDefaults::default(), options(2));
        let cancel = CancellationToken::new();
        let task = tokio::spawn(pool.run(cancel.clone()));
        let counts = wait_until_settled(&store, 5).await;
        assert_eq!(counts.failed, 5);
        for job in jobs {
            let view = store.get_job(job).await.unwrap().unwrap();
            assert_eq!(view.attempts, 1, "not retried");
            assert!(view.error.unwrap().contains("flight document refused"));
        }
        cancel.cancel();
        tokio::time::timeout(Duration::from_secs(5), task)
            .await
            .unwrap()
            .unwrap();
    }

    #[tokio::test]
    async fn a_panic_fails_only_its_job_and_results_are_committed_once() {
        let (store, _dir) = temp_store().await;
        let mut jobs = Vec::new();
        for i in 0..6 {
            jobs.push(ingest(&store, &format!("f{i}"), format!("{i}").as_bytes()).await);
        }
        // Job documents "3" panic; the others succeed with a result naming their flight.
        let engine: Engine = Arc::new(|job: &ClaimedJob, _: &FlightDefaults| {
            if job.flight.document == b"3" {
                panic!("engine bug on {}", job.flight.flight_id);
            }
            let mut r = crate::store::results::tests::sample_result(1.0);
            r.flight_id.clone_from(&job.flight.flight_id);
            Ok(r)
        });
        let pool =
            WorkerPool::with_engine(store.clone(), FlightDefaults::default(), options(3), engine);
        let cancel = CancellationToken::new();
        let task = tokio::spawn(pool.run(cancel.clone()));
        let counts = wait_until_settled(&store, 6).await;
        assert_eq!((counts.succeeded, counts.failed), (5, 1));
        let failed = store.get_job(jobs[3]).await.unwrap().unwrap();
        assert_eq!(
            failed.error.as_deref(),
            Some("the engine panicked: engine bug on f3")
        );
        for (i, job) in jobs.iter().enumerate().filter(|(i, _)| *i != 3) {
            let json: serde_json::Value =
                serde_json::from_str(&store.job_result(*job).await.unwrap().unwrap()).unwrap();
            assert_eq!(json["flight_id"], format!("f{i}"));
            assert_eq!(
                store
                    .result_history("inst", &format!("f{i}"))
                    .await
                    .unwrap()
                    .len(),
                1
            );
        }
        cancel.cancel();
        task.await.unwrap();
    }

    #[tokio::test]
    async fn shutdown_past_the_drain_timeout_leaves_the_running_job_queued() {
        let (store, _dir) = temp_store().await;
        let job = ingest(&store, "slow", b"slow").await;
        let engine: Engine = Arc::new(|_: &ClaimedJob, _: &FlightDefaults| {
            std::thread::sleep(Duration::from_millis(600));
            Ok(crate::store::results::tests::sample_result(1.0))
        });
        let mut opts = options(1);
        opts.drain_timeout = Duration::from_millis(50);
        let pool = WorkerPool::with_engine(store.clone(), FlightDefaults::default(), opts, engine);
        let cancel = CancellationToken::new();
        let task = tokio::spawn(pool.run(cancel.clone()));
        while store.queue_counts().await.unwrap().running == 0 {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        cancel.cancel();
        task.await.unwrap();
        assert_eq!(
            store.get_job(job).await.unwrap().unwrap().state,
            JobState::Queued
        );
        // The abandoned computation finishes later and must not store a result.
        tokio::time::sleep(Duration::from_millis(800)).await;
        assert!(store.job_result(job).await.unwrap().is_none());
        assert_eq!(
            store.get_job(job).await.unwrap().unwrap().state,
            JobState::Queued
        );
    }

    #[tokio::test]
    async fn suspect_jobs_run_alone_and_the_others_side_by_side() {
        // Jobs 0 and 1 ran side by side when the process died: both come back suspect (no
        // attempt used up) and must each run with nothing beside them; the plain ones may
        // share the two workers. The engine counts what runs at once.
        let (store, _dir) = temp_store().await;
        let mut jobs = Vec::new();
        for i in 0..6 {
            jobs.push(ingest(&store, &format!("f{i}"), format!("{i}").as_bytes()).await);
        }
        for _ in 0..2 {
            store.claim_job().await.unwrap().unwrap();
        }
        // The process dies: its leases lapse.
        store.lapse_leases().await.unwrap();
        assert_eq!(store.requeue_orphans().await.unwrap(), (2, 0));
        let running = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let beside_suspect = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let most_at_once = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let engine: Engine = {
            use std::sync::atomic::Ordering::SeqCst;
            let (running, beside_suspect, most) = (
                running.clone(),
                beside_suspect.clone(),
                most_at_once.clone(),
            );
            Arc::new(move |job: &ClaimedJob, _: &FlightDefaults| {
                let now = running.fetch_add(1, SeqCst) + 1;
                most.fetch_max(now, SeqCst);
                for _ in 0..10 {
                    if job.suspect && running.load(SeqCst) > 1 {
                        beside_suspect.fetch_add(1, SeqCst);
                    }
                    std::thread::sleep(Duration::from_millis(8));
                }
                running.fetch_sub(1, SeqCst);
                Ok(crate::store::results::tests::sample_result(1.0))
            })
        };
        let pool =
            WorkerPool::with_engine(store.clone(), FlightDefaults::default(), options(2), engine);
        let cancel = CancellationToken::new();
        let task = tokio::spawn(pool.run(cancel.clone()));
        let counts = wait_until_settled(&store, 6).await;
        assert_eq!(counts.succeeded, 6);
        use std::sync::atomic::Ordering::SeqCst;
        assert_eq!(
            beside_suspect.load(SeqCst),
            0,
            "a suspect job ran beside another"
        );
        // The plain jobs did use both workers, so "alone" is the pool's doing.
        assert_eq!(most_at_once.load(SeqCst), 2);
        for job in &jobs[..2] {
            assert_eq!(store.get_job(*job).await.unwrap().unwrap().attempts, 1);
        }
        cancel.cancel();
        task.await.unwrap();
    }

    #[tokio::test]
    async fn the_real_document_reaches_the_engine() {
        let Ok(document) = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../shared/external/sxb/sxb-w-op0.flight.json"
        )) else {
            panic!("the shared sxb flight is missing");
        };
        let (store, _dir) = temp_store().await;
        let job = ingest(&store, "sxb", &document).await;
        let pool = WorkerPool::new(store.clone(), FlightDefaults::default(), options(1));
        let cancel = CancellationToken::new();
        let task = tokio::spawn(pool.run(cancel.clone()));
        wait_until_settled(&store, 1).await;
        let view = store.get_job(job).await.unwrap().unwrap();
        assert_eq!(view.state, JobState::Succeeded, "{view:?}");
        // The service stores exactly what the engine computes from the document.
        let direct = crate::flight::parse_flight(&document, &FlightDefaults::default())
            .map(|f| crate::adjust::adjust(&f).unwrap())
            .unwrap();
        let stored: AdjustmentResult =
            serde_json::from_str(&store.job_result(job).await.unwrap().unwrap()).unwrap();
        assert_eq!(stored, direct);
        // DBAT's σ0 for this variant (sxb/README.md: 0.984904, check.py's 1 %).
        assert!(
            (stored.sigma0 - 0.984904).abs() < 0.01 * 0.984904,
            "σ0 {}",
            stored.sigma0
        );
        assert_eq!(stored.redundancy, 64);
        cancel.cancel();
        task.await.unwrap();
    }
}
