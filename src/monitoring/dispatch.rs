//! Webhook deliveries from the durable outbox: due rows are leased, posted with an HMAC-SHA256
//! signature, and logged; failures are retried with the webhook's exponential backoff. Job
//! failures are turned into alerts here too (they change no stability report). Delivery is at
//! least once: a crash between the post and its log line posts again after the lease.

use std::time::{Duration, Instant};

use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;
use tokio_util::sync::CancellationToken;

use crate::store::Store;
use crate::store::webhooks::DueDelivery;

/// Header carrying `sha256=<hex HMAC-SHA256 of the body under the webhook's secret>`.
pub const SIGNATURE_HEADER: &str = "x-dgcal-signature-256";
/// Header carrying the event kind.
pub const EVENT_HEADER: &str = "x-dgcal-event";
/// Header carrying the delivery id (the outbox row): the same on every retry, for receivers to
/// deduplicate.
pub const DELIVERY_HEADER: &str = "x-dgcal-delivery";

/// How often the outbox is looked at, and how long one post may take.
const POLL: Duration = Duration::from_millis(200);
const TIMEOUT: Duration = Duration::from_secs(10);
/// Deliveries leased per look; a lease outlives the post's timeout.
const BATCH: u32 = 16;
const LEASE_MS: u64 = 60_000;

/// `sha256=` and the lower-case hex HMAC-SHA256 of `body` under `secret`.
pub fn signature(secret: &str, body: &[u8]) -> String {
    // HMAC takes keys of any length: this cannot fail.
    let mut mac = <Hmac<Sha256> as KeyInit>::new_from_slice(secret.as_bytes())
        .unwrap_or_else(|_| unreachable!("HMAC accepts any key length"));
    mac.update(body);
    format!("sha256={}", hex::encode(mac.finalize().into_bytes()))
}

/// The background task that posts the outbox.
#[derive(Debug, Clone)]
pub struct AlertDispatcher {
    store: Store,
    client: reqwest::Client,
}

impl AlertDispatcher {
    pub fn new(store: Store) -> Self {
        let client = reqwest::Client::builder()
            .timeout(TIMEOUT)
            .build()
            .unwrap_or_default();
        Self { store, client }
    }

    /// Delivers until `cancel` fires.
    pub async fn run(self, cancel: CancellationToken) {
        loop {
            if let Err(e) = self.once().await {
                tracing::warn!(error = %e, "webhook dispatch failed; retrying");
            }
            tokio::select! {
                () = cancel.cancelled() => return,
                () = tokio::time::sleep(POLL) => {}
            }
        }
    }

    /// One look: job failures raised, due deliveries posted. Returns the deliveries tried.
    pub async fn once(&self) -> Result<usize, crate::store::StoreError> {
        self.store.raise_job_failures().await?;
        let due = self.store.lease_due_deliveries(BATCH, LEASE_MS).await?;
        let tried = due.len();
        for delivery in due {
            self.deliver(&delivery).await?;
        }
        Ok(tried)
    }

    async fn deliver(&self, delivery: &DueDelivery) -> Result<(), crate::store::StoreError> {
        let started = Instant::now();
        let sent = self
            .client
            .post(&delivery.url)
            .header(reqwest::header::CONTENT_TYPE, "application/json")
            .header(
                SIGNATURE_HEADER,
                signature(&delivery.secret, delivery.payload.as_bytes()),
            )
            .header(EVENT_HEADER, &delivery.event)
            .header(DELIVERY_HEADER, delivery.id.to_string())
            .body(delivery.payload.clone())
            .send()
            .await;
        let duration_ms = started.elapsed().as_millis() as u64;
        let (status, error) = match &sent {
            Ok(response) => (Some(response.status().as_u16()), None),
            Err(e) => (None, Some(e.to_string())),
        };
        let ok = status.is_some_and(|s| (200..300).contains(&s));
        metrics::counter!("dgcal_webhook_attempts_total",
            "outcome" => if ok { "delivered" } else { "failed" })
        .increment(1);
        if !ok {
            tracing::info!(delivery = delivery.id, attempt = delivery.attempts + 1, status = ?status,
                error = ?error, "webhook delivery failed; retried with backoff");
        }
        self.store
            .record_attempt(delivery, status, error.as_deref(), duration_ms)
            .await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signature_is_rfc_4231_hmac_sha256() {
        // RFC 4231 test case 2.
        assert_eq!(
            signature("Jefe", b"what do ya want for nothing?"),
            "sha256=5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
    }
}
