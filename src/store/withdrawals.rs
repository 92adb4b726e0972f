//! Withdrawn flights (issue 12, "Correcting mistakes"): a wrongly posted flight is withdrawn
//! with a reason, kept with its document and results for audit but out of every statistic, and
//! can be restored. A corrected document is posted under a new flight_id and the old flight
//! withdrawn as `superseded_by` it. Every withdrawal and restoration is a row of a history
//! (migration 0005); the latest row decides.

use serde::Serialize;
use sqlx::Row;

use super::dialect::{Column, StoreRow, WritePool, on_backend};
use super::{Store, StoreError};

/// One withdrawal or restoration, as kept.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Withdrawal {
    pub flight_id: String,
    /// `true`: withdrawn; `false`: restored.
    pub withdrawn: bool,
    pub reason: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub superseded_by: Option<String>,
    /// The token's name, or "anonymous" on an open service.
    pub actor: String,
    pub at: String,
}

/// What a withdrawal or restoration request came to.
#[derive(Debug, Clone, PartialEq)]
pub enum WithdrawalOutcome {
    Done(Withdrawal),
    UnknownFlight,
    /// `superseded_by` names no flight of the installation (or the flight itself).
    UnknownSuccessor,
    /// The flight already stands so (withdrawn, or not withdrawn): nothing was written.
    Unchanged,
}

/// A withdrawal or restoration to record.
#[derive(Debug, Clone, Copy)]
pub struct WithdrawalRequest<'a> {
    pub installation: &'a str,
    pub flight_id: &'a str,
    pub withdrawn: bool,
    pub reason: &'a str,
    pub superseded_by: Option<&'a str>,
    pub actor: &'a str,
}

/// Whether flight `f.id` is withdrawn, as an SQL expression over an alias `f` of `flights`.
pub(crate) const WITHDRAWN: &str = "coalesce((select w.withdrawn from flight_withdrawals w
        where w.flight = f.id order by w.id desc limit 1), 0)";

fn decode(r: &impl StoreRow) -> Result<Withdrawal, StoreError> {
    Ok(Withdrawal {
        flight_id: r.col("flight_id")?,
        withdrawn: Column::<i64>::col(r, "withdrawn")? != 0,
        reason: r.col("reason")?,
        superseded_by: r.col("superseded_by")?,
        actor: r.col("actor")?,
        at: r.col("at")?,
    })
}

/// A flight's row id, whether it is withdrawn now and, if so, its successor.
pub(super) struct Standing {
    pub flight: i64,
    pub withdrawn: bool,
    pub superseded_by: Option<String>,
}

/// The [`Standing`] of flight `$flight_id` of `$installation`, `None` where there is no such
/// flight, read in the caller's transaction `$tx` (a macro: one text for both backends).
macro_rules! standing {
    ($tx:expr, $installation:expr, $flight_id:expr) => {
        async {
            let row = sqlx::query(sqlx::AssertSqlSafe(format!(
                "select f.id, {} as withdrawn,
                   (select w.superseded_by from flight_withdrawals w where w.flight = f.id
                    order by w.id desc limit 1) as superseded_by
                 from flights f where f.installation = $1 and f.flight_id = $2",
                $crate::store::withdrawals::WITHDRAWN
            )))
            .bind($installation)
            .bind($flight_id)
            .fetch_optional(&mut *$tx)
            .await?;
            row.map(|r| {
                Ok::<_, StoreError>($crate::store::withdrawals::Standing {
                    flight: r.try_get("id")?,
                    withdrawn: r.try_get::<i64, _>("withdrawn")? != 0,
                    superseded_by: r.try_get("superseded_by")?,
                })
            })
            .transpose()
        }
    };
}
pub(super) use standing;

/// Appends one withdrawal (or restoration) row to flight row `$flight`'s history in the
/// caller's transaction `$tx`; its time.
macro_rules! record_withdrawal {
    ($tx:expr, $flight:expr, $withdrawn:expr, $reason:expr, $superseded_by:expr, $actor:expr $(,)?) => {
        async {
            let at: String = sqlx::query_scalar(
                "insert into flight_withdrawals (flight, withdrawn, reason, superseded_by, actor)
                 values ($1, $2, $3, $4, $5) returning at",
            )
            .bind($flight)
            .bind(i64::from($withdrawn))
            .bind($reason)
            .bind($superseded_by)
            .bind($actor)
            .fetch_one(&mut *$tx)
            .await?;
            Ok::<_, StoreError>(at)
        }
    };
}
pub(super) use record_withdrawal;

impl Store {
    /// Withdraws or restores a flight in one `BEGIN IMMEDIATE` transaction.
    pub async fn set_withdrawn(
        &self,
        request: &WithdrawalRequest<'_>,
    ) -> Result<WithdrawalOutcome, StoreError> {
        on_backend!(self, |pool, sql| {
            let mut tx = pool.begin_write().await?;
            let Some(Standing {
                flight, withdrawn, ..
            }) = standing!(tx, request.installation, request.flight_id).await?
            else {
                return Ok(WithdrawalOutcome::UnknownFlight);
            };
            if withdrawn == request.withdrawn {
                return Ok(WithdrawalOutcome::Unchanged);
            }
            if let Some(successor) = request.superseded_by {
                let exists: Option<i32> = sqlx::query_scalar(
                "select 1 from flights where installation = $1 and flight_id = $2 and flight_id <> $3",
            )
            .bind(request.installation)
            .bind(successor)
            .bind(request.flight_id)
            .fetch_optional(&mut *tx)
            .await?;
                if exists.is_none() {
                    return Ok(WithdrawalOutcome::UnknownSuccessor);
                }
            }
            let at = record_withdrawal!(
                tx,
                flight,
                request.withdrawn,
                request.reason,
                request.superseded_by,
                request.actor,
            )
            .await?;
            tx.commit().await?;
            Ok(WithdrawalOutcome::Done(Withdrawal {
                flight_id: request.flight_id.to_string(),
                withdrawn: request.withdrawn,
                reason: request.reason.to_string(),
                superseded_by: request.superseded_by.map(str::to_string),
                actor: request.actor.to_string(),
                at,
            }))
        })
    }

    /// The withdrawals and restorations of one flight, oldest first; `None` where the flight
    /// does not exist.
    pub async fn withdrawals(
        &self,
        installation: &str,
        flight_id: &str,
    ) -> Result<Option<Vec<Withdrawal>>, StoreError> {
        on_backend!(self, |pool, sql| {
            let flight: Option<i64> = sqlx::query_scalar(
                "select id from flights where installation = $1 and flight_id = $2",
            )
            .bind(installation)
            .bind(flight_id)
            .fetch_optional(pool)
            .await?;
            let Some(flight) = flight else {
                return Ok(None);
            };
            let rows = sqlx::query(
                "select f.flight_id, w.withdrawn, w.reason, w.superseded_by, w.actor, w.at
             from flight_withdrawals w join flights f on f.id = w.flight
             where w.flight = $1 order by w.id",
            )
            .bind(flight)
            .fetch_all(pool)
            .await?;
            rows.iter().map(decode).collect::<Result<_, _>>().map(Some)
        })
    }

    /// The flight ids of the installation that are withdrawn now.
    pub async fn withdrawn_flights(&self, installation: &str) -> Result<Vec<String>, StoreError> {
        on_backend!(self, |pool, sql| {
            Ok(sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
                "select f.flight_id from flights f where f.installation = $1 and {WITHDRAWN} = 1
             order by f.day, f.flight_id"
            )))
            .bind(installation)
            .fetch_all(pool)
            .await?)
        })
    }
}

#[cfg(test)]
mod tests {
    use chrono::NaiveDate;

    use super::*;
    use crate::store::testing::temp_store;
    use crate::store::{IngestOutcome, NewFlight};

    async fn post(store: &Store, flight_id: &str) {
        let flight = NewFlight {
            installation: "top30",
            flight_id,
            day: NaiveDate::from_ymd_opt(2001, 2, 18).unwrap(),
            angle_unit: "gon",
            document: flight_id.as_bytes(),
            sha256: flight_id,
        };
        let outcome = store.ingest_flight(&flight, 100, 1).await.unwrap();
        assert!(matches!(outcome, IngestOutcome::Queued(_)), "{outcome:?}");
    }

    #[tokio::test]
    async fn withdrawal_is_a_reversible_history_and_moves_the_stability_version() {
        let (store, _dir) = temp_store().await;
        post(&store, "a").await;
        post(&store, "b").await;
        let request = WithdrawalRequest {
            installation: "top30",
            flight_id: "a",
            withdrawn: true,
            reason: "wrong camera file",
            superseded_by: Some("b"),
            actor: "ops",
        };
        let before = store.stability_version("top30").await.unwrap();
        let WithdrawalOutcome::Done(w) = store.set_withdrawn(&request).await.unwrap() else {
            panic!("not withdrawn")
        };
        assert_eq!((w.withdrawn, w.superseded_by.as_deref()), (true, Some("b")));
        assert!(store.stability_version("top30").await.unwrap() > before);
        assert_eq!(store.withdrawn_flights("top30").await.unwrap(), ["a"]);
        assert_eq!(
            store.set_withdrawn(&request).await.unwrap(),
            WithdrawalOutcome::Unchanged
        );

        let restore = WithdrawalRequest {
            withdrawn: false,
            reason: "the camera file was right after all",
            superseded_by: None,
            actor: "lead",
            ..request
        };
        assert!(matches!(
            store.set_withdrawn(&restore).await.unwrap(),
            WithdrawalOutcome::Done(_)
        ));
        assert!(store.withdrawn_flights("top30").await.unwrap().is_empty());
        let history = store.withdrawals("top30", "a").await.unwrap().unwrap();
        assert_eq!(
            history
                .iter()
                .map(|w| (w.withdrawn, w.actor.as_str()))
                .collect::<Vec<_>>(),
            [(true, "ops"), (false, "lead")]
        );

        let unknown = WithdrawalRequest {
            flight_id: "zz",
            ..request
        };
        assert_eq!(
            store.set_withdrawn(&unknown).await.unwrap(),
            WithdrawalOutcome::UnknownFlight
        );
        let own = WithdrawalRequest {
            superseded_by: Some("a"),
            ..request
        };
        assert_eq!(
            store.set_withdrawn(&own).await.unwrap(),
            WithdrawalOutcome::UnknownSuccessor
        );
        assert!(store.withdrawals("top30", "zz").await.unwrap().is_none());
    }
}
