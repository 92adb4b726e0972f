//! Webhooks and their durable outbox (migration 0005): subscriptions per installation, events
//! fanned out to the subscribed webhooks in the transaction that raised them, due deliveries
//! leased to one dispatcher at a time, and every attempt logged.

use serde::{Deserialize, Serialize};
use sqlx::Row;

use super::dialect::{Column, StoreRow, WritePool, on_backend};
use super::{Store, StoreError};

/// What an alert is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum AlertKind {
    /// A day with a flag that excludes it (and no reviewer's decision yet).
    DayFlagged,
    /// A CUSUM or χ² change test alarmed: the calibration may have moved.
    ChangePoint,
    /// The recommended calibration changed.
    RecommendationChanged,
    /// An adjustment job failed for good.
    JobFailed,
    /// Sent by `POST …/webhooks/{id}/test`.
    Test,
}

impl AlertKind {
    pub const SUBSCRIBABLE: [AlertKind; 4] = [
        Self::DayFlagged,
        Self::ChangePoint,
        Self::RecommendationChanged,
        Self::JobFailed,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::DayFlagged => "day_flagged",
            Self::ChangePoint => "change_point",
            Self::RecommendationChanged => "recommendation_changed",
            Self::JobFailed => "job_failed",
            Self::Test => "test",
        }
    }
}

/// Retry policy of a webhook: the n-th retry waits initial · 2^(n−1), at most `max_delay_ms`;
/// after `max_attempts` attempts the delivery is `failed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RetryPolicy {
    pub initial_delay_ms: u32,
    pub max_delay_ms: u32,
    pub max_attempts: u32,
}

impl Default for RetryPolicy {
    /// 10 s doubling to at most 1 h, 16 attempts: about 9 hours of a receiver being down.
    fn default() -> Self {
        Self {
            initial_delay_ms: 10_000,
            max_delay_ms: 3_600_000,
            max_attempts: 16,
        }
    }
}

impl RetryPolicy {
    /// The wait after the `attempt`-th failed attempt (1-based), ms.
    pub fn delay_ms(&self, attempt: u32) -> u64 {
        let doubled = u64::from(self.initial_delay_ms)
            .saturating_mul(1u64 << attempt.saturating_sub(1).min(40));
        doubled.min(u64::from(self.max_delay_ms))
    }
}

/// A webhook as the API shows it (without its secret).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Webhook {
    pub id: i64,
    pub installation: String,
    pub url: String,
    pub events: Vec<AlertKind>,
    pub retry: RetryPolicy,
    pub active: bool,
    pub created_by: String,
    pub created_at: String,
}

/// A webhook to create.
#[derive(Debug, Clone)]
pub struct NewWebhook<'a> {
    pub installation: &'a str,
    pub url: &'a str,
    pub secret: &'a str,
    pub events: &'a [AlertKind],
    pub retry: RetryPolicy,
    pub created_by: &'a str,
}

/// One outbox row as the delivery log shows it, with its attempts.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Delivery {
    pub id: i64,
    pub event: AlertKind,
    pub state: String,
    pub attempts: i64,
    pub next_attempt_at: Option<String>,
    pub last_error: Option<String>,
    pub created_at: String,
    pub delivered_at: Option<String>,
    #[schema(value_type = Object)]
    pub payload: serde_json::Value,
    pub log: Vec<DeliveryAttempt>,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct DeliveryAttempt {
    pub attempt: i64,
    pub at: String,
    pub status: Option<i64>,
    pub error: Option<String>,
    pub duration_ms: i64,
}

/// A due delivery leased to this dispatcher.
#[derive(Debug, Clone)]
pub struct DueDelivery {
    pub id: i64,
    pub event: String,
    pub payload: String,
    /// Attempts before this one.
    pub attempts: u32,
    pub url: String,
    pub secret: String,
    pub retry: RetryPolicy,
}

/// An alert to raise once per key.
#[derive(Debug, Clone, PartialEq)]
pub struct Alert {
    pub kind: AlertKind,
    /// Unique per installation: an alert with a key raised before is dropped.
    pub key: String,
    /// The event's `data`.
    pub data: serde_json::Value,
}

fn decode_kind(text: &str) -> Result<AlertKind, StoreError> {
    serde_json::from_value(serde_json::Value::String(text.to_string()))
        .map_err(|e| StoreError::corrupt("alert kind", e))
}

fn decode_webhook(r: &impl StoreRow) -> Result<Webhook, StoreError> {
    let events: String = r.col("events")?;
    let u32_of = |name: &str| -> Result<u32, StoreError> {
        let v: i64 = r.col(name)?;
        u32::try_from(v).map_err(|e| StoreError::corrupt("webhook retry policy", e))
    };
    Ok(Webhook {
        id: r.col("id")?,
        installation: r.col("installation")?,
        url: r.col("url")?,
        events: serde_json::from_str(&events)
            .map_err(|e| StoreError::corrupt("webhook events", e))?,
        retry: RetryPolicy {
            initial_delay_ms: u32_of("initial_delay_ms")?,
            max_delay_ms: u32_of("max_delay_ms")?,
            max_attempts: u32_of("max_attempts")?,
        },
        active: Column::<i64>::col(r, "active")? != 0,
        created_by: r.col("created_by")?,
        created_at: r.col("created_at")?,
    })
}

/// The body of one event, as posted and signed.
pub(crate) fn payload(
    id_hint: &str,
    installation: &str,
    kind: AlertKind,
    data: &serde_json::Value,
) -> String {
    serde_json::json!({
        "event": kind.as_str(),
        "key": id_hint,
        "installation": installation,
        "raised_at": chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true),
        "data": data,
    })
    .to_string()
}

/// Fans `$kind` out to the installation's active webhooks subscribed to it, inside the
/// caller's transaction `$conn` (`$sql` its [`super::dialect::Dialect`]). Returns the rows
/// written. A macro: one text for both backends' connections.
macro_rules! enqueue_alert {
    ($conn:expr, $sql:expr, $installation:expr, $kind:expr, $key:expr, $data:expr $(,)?) => {
        async {
            let kind: $crate::store::webhooks::AlertKind = $kind;
            let body = $crate::store::webhooks::payload($key, $installation, kind, $data);
            let done = sqlx::query(sqlx::AssertSqlSafe(format!(
                "insert into webhook_outbox (webhook, event, payload)
                 select w.id, $2, $3 from webhooks w
                 where w.installation = $1 and w.active = 1 and {}",
                $sql.json_array_contains("w.events", "$2")
            )))
            .bind($installation)
            .bind(kind.as_str())
            .bind(body)
            .execute(&mut *$conn)
            .await?;
            Ok::<u64, StoreError>(done.rows_affected())
        }
    };
}
pub(crate) use enqueue_alert;

impl Store {
    pub async fn create_webhook(&self, new: &NewWebhook<'_>) -> Result<Webhook, StoreError> {
        on_backend!(self, |pool, sql| {
            let events = serde_json::to_string(new.events)
                .map_err(|e| StoreError::corrupt("webhook events", e))?;
            let row = sqlx::query(
                "insert into webhooks (installation, url, secret, events, initial_delay_ms,
                 max_delay_ms, max_attempts, created_by)
             values ($1, $2, $3, $4, $5, $6, $7, $8)
             returning id, installation, url, events, initial_delay_ms, max_delay_ms,
                 max_attempts, active, created_by, created_at",
            )
            .bind(new.installation)
            .bind(new.url)
            .bind(new.secret)
            .bind(events)
            .bind(i64::from(new.retry.initial_delay_ms))
            .bind(i64::from(new.retry.max_delay_ms))
            .bind(i64::from(new.retry.max_attempts))
            .bind(new.created_by)
            .fetch_one(pool)
            .await?;
            decode_webhook(&row)
        })
    }

    /// The installation's webhooks, active or not, oldest first.
    pub async fn webhooks(&self, installation: &str) -> Result<Vec<Webhook>, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query(
            "select id, installation, url, events, initial_delay_ms, max_delay_ms, max_attempts,
                    active, created_by, created_at
             from webhooks where installation = $1 order by id",
        )
        .bind(installation)
        .fetch_all(pool)
        .await?;
            rows.iter().map(decode_webhook).collect()
        })
    }

    pub async fn webhook(
        &self,
        installation: &str,
        id: i64,
    ) -> Result<Option<Webhook>, StoreError> {
        Ok(self
            .webhooks(installation)
            .await?
            .into_iter()
            .find(|w| w.id == id))
    }

    /// Deactivates a webhook (kept with its delivery log); pending deliveries are dropped as
    /// `failed`. Returns whether it was active.
    pub async fn deactivate_webhook(
        &self,
        installation: &str,
        id: i64,
    ) -> Result<bool, StoreError> {
        on_backend!(self, |pool, sql| {
            let mut tx = pool.begin_write().await?;
            let done = sqlx::query(
                "update webhooks set active = 0 where installation = $1 and id = $2 and active = 1",
            )
            .bind(installation)
            .bind(id)
            .execute(&mut *tx)
            .await?;
            sqlx::query(
                "update webhook_outbox set state = 'failed', last_error = 'webhook deleted'
             where webhook = $1 and state = 'pending'",
            )
            .bind(id)
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(done.rows_affected() == 1)
        })
    }

    /// Queues a `test` event for one webhook, whatever it subscribes to.
    pub async fn enqueue_test(&self, webhook: &Webhook) -> Result<i64, StoreError> {
        on_backend!(self, |pool, sql| {
            let body = payload(
                "test",
                &webhook.installation,
                AlertKind::Test,
                &serde_json::json!({"message": "a test delivery from dgcal"}),
            );
            Ok(sqlx::query_scalar(
            "insert into webhook_outbox (webhook, event, payload) values ($1, 'test', $2) returning id",
        )
        .bind(webhook.id)
        .bind(body)
        .fetch_one(pool)
        .await?)
        })
    }

    /// Raises each alert whose key is new for the installation, fanning it out to the
    /// subscribed webhooks, all in one transaction. Returns the alerts raised.
    pub async fn raise_alerts(
        &self,
        installation: &str,
        alerts: &[Alert],
    ) -> Result<usize, StoreError> {
        if alerts.is_empty() {
            return Ok(0);
        }
        on_backend!(self, |pool, sql| {
            let mut tx = pool.begin_write().await?;
            let mut raised = 0;
            for alert in alerts {
                let new = sqlx::query(
                    "insert into alerts_raised (installation, key) values ($1, $2)
                 on conflict do nothing",
                )
                .bind(installation)
                .bind(&alert.key)
                .execute(&mut *tx)
                .await?
                .rows_affected()
                    == 1;
                if new {
                    enqueue_alert!(tx, sql, installation, alert.kind, &alert.key, &alert.data)
                        .await?;
                    raised += 1;
                }
            }
            tx.commit().await?;
            Ok(raised)
        })
    }

    /// Raises `job_failed` for every job that failed for good since the last call (all
    /// installations): the cursor is the alert keys themselves, so a crash re-raises nothing
    /// and loses nothing. Returns the alerts raised.
    pub async fn raise_job_failures(&self) -> Result<usize, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query(
                "select j.id, j.error, j.finished_at, f.installation, f.flight_id
             from jobs j join flights f on f.id = j.flight
             where j.state = 'failed'
               and exists (select 1 from webhooks w where w.installation = f.installation
                           and w.active = 1 and j.finished_at >= w.created_at)
               and not exists (select 1 from alerts_raised a where a.installation = f.installation
                               and a.key = 'job_failed/' || j.id)
             order by j.id limit 100",
            )
            .fetch_all(pool)
            .await?;
            let mut raised = 0;
            for r in rows {
                let id: i64 = r.try_get("id")?;
                let installation: String = r.try_get("installation")?;
                let alert = Alert {
                    kind: AlertKind::JobFailed,
                    key: format!("job_failed/{id}"),
                    data: serde_json::json!({
                        "job": id,
                        "flight_id": r.try_get::<String, _>("flight_id")?,
                        "error": r.try_get::<Option<String>, _>("error")?,
                        "finished_at": r.try_get::<Option<String>, _>("finished_at")?,
                        "status_url": format!("/v1/jobs/{id}"),
                    }),
                };
                raised += self.raise_alerts(&installation, &[alert]).await?;
            }
            Ok(raised)
        })
    }

    /// Leases up to `limit` due deliveries for `lease_ms` (oldest first).
    pub async fn lease_due_deliveries(
        &self,
        limit: u32,
        lease_ms: u64,
    ) -> Result<Vec<DueDelivery>, StoreError> {
        on_backend!(self, |pool, sql| {
            let lease = lease_ms as f64 / 1000.0;
            // Several instances lease from one outbox: rows another one is leasing are skipped.
            let rows = sqlx::query(sqlx::AssertSqlSafe(format!(
                "update webhook_outbox set leased_until = {lease_end}
             where id in (select id from webhook_outbox
                          where state = 'pending' and next_attempt_at <= {now}
                            and (leased_until is null or leased_until <= {now})
                          order by next_attempt_at, id limit $2{skip_locked})
             returning id, webhook, event, payload, attempts",
                lease_end = sql.now_plus("$1"),
                now = sql.now,
                skip_locked = sql.skip_locked,
            )))
            .bind(lease)
            .bind(i64::from(limit))
            .fetch_all(pool)
            .await?;
            let mut due = Vec::with_capacity(rows.len());
            for r in rows {
                let webhook: i64 = r.try_get("webhook")?;
                let w = sqlx::query(
                    "select url, secret, initial_delay_ms, max_delay_ms, max_attempts from webhooks
                 where id = $1",
                )
                .bind(webhook)
                .fetch_one(pool)
                .await?;
                let attempts: i64 = r.try_get("attempts")?;
                let as_u32 = |v: i64| u32::try_from(v).unwrap_or(u32::MAX);
                due.push(DueDelivery {
                    id: r.try_get("id")?,
                    event: r.try_get("event")?,
                    payload: r.try_get("payload")?,
                    attempts: as_u32(attempts),
                    url: w.try_get("url")?,
                    secret: w.try_get("secret")?,
                    retry: RetryPolicy {
                        initial_delay_ms: as_u32(w.try_get("initial_delay_ms")?),
                        max_delay_ms: as_u32(w.try_get("max_delay_ms")?),
                        max_attempts: as_u32(w.try_get("max_attempts")?),
                    },
                });
            }
            Ok(due)
        })
    }

    /// Logs one attempt and moves the delivery on: `delivered`, retried after the policy's
    /// delay, or `failed` past its attempts.
    pub async fn record_attempt(
        &self,
        delivery: &DueDelivery,
        status: Option<u16>,
        error: Option<&str>,
        duration_ms: u64,
    ) -> Result<(), StoreError> {
        on_backend!(self, |pool, sql| {
            let attempt = delivery.attempts + 1;
            let ok = status.is_some_and(|s| (200..300).contains(&s));
            let mut tx = pool.begin_write().await?;
            sqlx::query(
                "insert into webhook_attempts (outbox, attempt, status, error, duration_ms)
             values ($1, $2, $3, $4, $5)",
            )
            .bind(delivery.id)
            .bind(i64::from(attempt))
            .bind(status.map(i64::from))
            .bind(error)
            .bind(i64::try_from(duration_ms).unwrap_or(i64::MAX))
            .execute(&mut *tx)
            .await?;
            if ok {
                sqlx::query(sqlx::AssertSqlSafe(format!(
                "update webhook_outbox set state = 'delivered', attempts = $2, leased_until = null,
                     delivered_at = {}, last_error = null where id = $1",
                sql.now
            )))
                .bind(delivery.id)
                .bind(i64::from(attempt))
                .execute(&mut *tx)
                .await?;
            } else {
                let last = error.map_or_else(
                    || format!("HTTP {}", status.unwrap_or_default()),
                    str::to_string,
                );
                let give_up = attempt >= delivery.retry.max_attempts;
                let delay = delivery.retry.delay_ms(attempt) as f64 / 1000.0;
                sqlx::query(sqlx::AssertSqlSafe(format!(
                    "update webhook_outbox set attempts = $2, leased_until = null, last_error = $3,
                     state = case when $4 then 'failed' else 'pending' end,
                     next_attempt_at = {}
                 where id = $1",
                    sql.now_plus("$5")
                )))
                .bind(delivery.id)
                .bind(i64::from(attempt))
                .bind(last)
                .bind(give_up)
                .bind(delay)
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await?;
            Ok(())
        })
    }

    /// The delivery log of one webhook, newest first, at most `limit` deliveries.
    pub async fn deliveries(&self, webhook: i64, limit: u32) -> Result<Vec<Delivery>, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query(
                "select id, event, state, attempts, next_attempt_at, last_error, created_at,
                    delivered_at, payload
             from webhook_outbox where webhook = $1 order by id desc limit $2",
            )
            .bind(webhook)
            .bind(i64::from(limit))
            .fetch_all(pool)
            .await?;
            let mut out = Vec::with_capacity(rows.len());
            for r in rows {
                let id: i64 = r.try_get("id")?;
                let state: String = r.try_get("state")?;
                let event: String = r.try_get("event")?;
                let payload: String = r.try_get("payload")?;
                let log = sqlx::query(
                    "select attempt, at, status, error, duration_ms from webhook_attempts
                 where outbox = $1 order by id",
                )
                .bind(id)
                .fetch_all(pool)
                .await?
                .iter()
                .map(|a| {
                    Ok(DeliveryAttempt {
                        attempt: a.try_get("attempt")?,
                        at: a.try_get("at")?,
                        status: a.try_get("status")?,
                        error: a.try_get("error")?,
                        duration_ms: a.try_get("duration_ms")?,
                    })
                })
                .collect::<Result<Vec<_>, StoreError>>()?;
                out.push(Delivery {
                    id,
                    event: decode_kind(&event)?,
                    next_attempt_at: (state == "pending")
                        .then(|| r.try_get("next_attempt_at"))
                        .transpose()?,
                    state,
                    attempts: r.try_get("attempts")?,
                    last_error: r.try_get("last_error")?,
                    created_at: r.try_get("created_at")?,
                    delivered_at: r.try_get("delivered_at")?,
                    payload: serde_json::from_str(&payload)
                        .map_err(|e| StoreError::corrupt("webhook payload", e))?,
                    log,
                });
            }
            Ok(out)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_its_ceiling() {
        let p = RetryPolicy {
            initial_delay_ms: 100,
            max_delay_ms: 1000,
            max_attempts: 10,
        };
        assert_eq!(
            (1..=6).map(|n| p.delay_ms(n)).collect::<Vec<_>>(),
            [100, 200, 400, 800, 1000, 1000]
        );
        assert_eq!(RetryPolicy::default().delay_ms(100), 3_600_000);
    }
}
