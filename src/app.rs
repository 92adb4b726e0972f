//! The buildable application: binds first (port 0 in tests), then runs the API and the worker
//! pool side by side until a cancellation token fires.

use std::net::SocketAddr;

use anyhow::Context;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use crate::http::server::{ConnectionLimits, serve};
use crate::http::{AppState, app};
use crate::monitoring::{AlertDispatcher, ForecastRefresher, ReportCache};
use crate::queue::{PoolOptions, WorkerPool};
use crate::settings::Settings;
use crate::store::{OpenOptions, Store};

/// A bound, migrated, ready-to-run service.
#[derive(Debug)]
pub struct Application {
    listener: TcpListener,
    store: Store,
    pool: WorkerPool,
    forecasts: ForecastRefresher,
    reports: ReportCache,
    settings: Settings,
}

impl Application {
    /// Opens the database (creating and migrating it), re-queues jobs a previous process left
    /// running, and binds the listener.
    pub async fn build(settings: Settings) -> anyhow::Result<Self> {
        settings.check()?;
        let options = OpenOptions {
            create_if_missing: settings.database.create_if_missing,
        };
        let store = Store::open(&settings.database_url, options)
            .await
            .with_context(|| format!("opening the database {}", settings.database_url))?
            .with_job_lease(settings.job_lease());
        tracing::info!(
            backend = store.backend_name(),
            instance = store.instance(),
            "store opened"
        );
        let (requeued, failed) = store.requeue_orphans().await?;
        if requeued + failed > 0 {
            tracing::warn!(requeued, failed, "jobs left running by a previous process");
        }
        let backfilled = store.backfill_day_records().await?;
        if backfilled > 0 {
            tracing::info!(
                results = backfilled,
                "stability records of earlier results filled in"
            );
        }
        let reports = ReportCache::default();
        let forecasts = ForecastRefresher::new(
            store.clone(),
            settings.defaults.flight_defaults(),
            reports.clone(),
        );
        // Forecasts of a database written by an earlier version, or left half-done by a crash.
        for installation in store.list_installations().await? {
            forecasts.request(&installation.name);
        }
        let listener = TcpListener::bind(settings.listen)
            .await
            .with_context(|| format!("binding {}", settings.listen))?;
        let pool = WorkerPool::new(
            store.clone(),
            settings.defaults.flight_defaults(),
            PoolOptions {
                workers: settings.worker_count(),
                poll_interval: settings.poll_interval(),
                drain_timeout: settings.drain_timeout(),
                retry_base: std::time::Duration::from_secs(1),
                retry_cap: std::time::Duration::from_secs(300),
            },
        )
        .with_refresher(forecasts.clone());
        Ok(Self {
            listener,
            store,
            pool,
            forecasts,
            reports,
            settings,
        })
    }

    /// The bound address (the real port where 0 was asked for).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    pub fn store(&self) -> &Store {
        &self.store
    }

    /// Serves until `shutdown` fires: then stops accepting, finishes open requests, lets
    /// running jobs finish within the drain timeout and leaves the rest queued.
    pub async fn run(self, shutdown: CancellationToken) -> anyhow::Result<()> {
        let addr = self.local_addr()?;
        if self.settings.auth.tokens.is_empty() {
            tracing::warn!(%addr, "no auth tokens configured: the API is open to anyone who can reach this address");
        }
        let state = AppState::new(
            self.store.clone(),
            self.settings.clone(),
            self.pool.waker(),
            self.forecasts.clone(),
            self.reports.clone(),
        );
        let refresher = tokio::spawn(self.forecasts.clone().run(shutdown.clone()));
        let alerts = tokio::spawn(AlertDispatcher::new(self.store.clone()).run(shutdown.clone()));
        let workers = if self.settings.start_workers {
            let notifications = self
                .store
                .clone()
                .forward_job_notifications(self.pool.waker(), shutdown.clone());
            tokio::spawn(notifications);
            tokio::spawn(self.pool.run(shutdown.clone()))
        } else {
            tracing::warn!("start_workers = false: jobs are queued but not run by this process");
            tokio::spawn(async {})
        };
        tracing::info!(%addr, workers = self.settings.worker_count(), "dgcal listening");
        let limits = ConnectionLimits {
            max_connections: self.settings.max_connections,
            header_read_timeout: self.settings.header_read_timeout(),
            idle_timeout: self.settings.idle_timeout(),
        };
        let served = serve(self.listener, app(state), limits, shutdown.clone()).await;
        // The server may also end on an error: stop the workers in either case.
        shutdown.cancel();
        workers.await.context("worker pool task")?;
        refresher.await.context("forecast task")?;
        alerts.await.context("alert dispatcher")?;
        self.store.close().await;
        served.context("http server")?;
        tracing::info!("dgcal stopped");
        Ok(())
    }
}
