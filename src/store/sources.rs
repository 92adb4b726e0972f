//! The native files a flight was converted from (multipart ingest), kept for audit beside its
//! document: written in the flight's ingest transaction, read back byte for byte.

use serde::Serialize;
use sqlx::Row;

use super::dialect::{StoreRow, on_backend};
use super::{Store, StoreError};

/// One posted file: the part's role, its file name, the format family it was read as.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceFile {
    pub role: String,
    pub file_name: String,
    pub format: String,
    pub bytes: Vec<u8>,
}

/// A stored source without its bytes.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct SourceSummary {
    /// 0, 1, … in the order the parts were posted; `…/sources/{position}` has the bytes.
    pub position: i64,
    /// The part's name (`eo`, `measurements`, `control`, `camera`, `project`, `profile`,
    /// `geoid`), or `notes`: what the readers reported of the conversion (last, where any).
    pub role: String,
    pub file_name: String,
    pub format: String,
    pub size_bytes: i64,
    /// Lower-case hex SHA-256 of the bytes as received.
    pub sha256: String,
}

/// Stores `$sources` (`&[SourceFile]`) of flight row `$flight` in the caller's transaction
/// `$conn`; a macro so that one text serves both backends' connections.
macro_rules! insert_sources {
    ($conn:expr, $flight:expr, $sources:expr) => {
        async {
            for (position, s) in $sources.iter().enumerate() {
                sqlx::query(
                    "insert into flight_sources
                         (flight, position, role, file_name, format, bytes, sha256)
                     values ($1, $2, $3, $4, $5, $6, $7)",
                )
                .bind($flight)
                .bind(position as i64)
                .bind(&s.role)
                .bind(&s.file_name)
                .bind(&s.format)
                .bind(&s.bytes)
                .bind($crate::settings::sha256_hex(&s.bytes))
                .execute(&mut *$conn)
                .await?;
            }
            Ok::<(), StoreError>(())
        }
    };
}
pub(super) use insert_sources;

fn summary(row: &impl StoreRow) -> Result<SourceSummary, StoreError> {
    Ok(SourceSummary {
        position: row.col("position")?,
        role: row.col("role")?,
        file_name: row.col("file_name")?,
        format: row.col("format")?,
        size_bytes: row.col("size_bytes")?,
        sha256: row.col("sha256")?,
    })
}

impl Store {
    /// The sources of a flight in posting order (empty for a JSON ingest); `None` where the
    /// flight does not exist.
    pub async fn flight_sources(
        &self,
        installation: &str,
        flight_id: &str,
    ) -> Result<Option<Vec<SourceSummary>>, StoreError> {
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
            "select position, role, file_name, format, cast(length(bytes) as bigint) as size_bytes, sha256
             from flight_sources where flight = $1 order by position",
        )
        .bind(flight)
        .fetch_all(pool)
        .await?;
            rows.iter().map(summary).collect::<Result<_, _>>().map(Some)
        })
    }

    /// One source with its bytes; `None` where the flight or the position does not exist.
    pub async fn flight_source(
        &self,
        installation: &str,
        flight_id: &str,
        position: i64,
    ) -> Result<Option<(SourceSummary, Vec<u8>)>, StoreError> {
        on_backend!(self, |pool, sql| {
            let row = sqlx::query(
            "select s.position, s.role, s.file_name, s.format, cast(length(s.bytes) as bigint) as size_bytes,
                    s.sha256, s.bytes
             from flight_sources s join flights f on f.id = s.flight
             where f.installation = $1 and f.flight_id = $2 and s.position = $3",
        )
        .bind(installation)
        .bind(flight_id)
        .bind(position)
        .fetch_optional(pool)
        .await?;
            row.map(|r| Ok((summary(&r)?, r.try_get("bytes")?)))
                .transpose()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::sha256_hex;
    use crate::store::IngestOutcome;
    use crate::store::flights::tests::new_flight;
    use crate::store::testing::temp_store;

    #[tokio::test]
    async fn sources_are_stored_with_their_flight_and_read_back_byte_for_byte() {
        let (store, _dir) = temp_store().await;
        let sources = vec![
            SourceFile {
                role: "project".into(),
                file_name: "doc.xml".into(),
                format: "metashape".into(),
                bytes: b"<document/>".to_vec(),
            },
            SourceFile {
                role: "eo".into(),
                file_name: "eo.txt".into(),
                format: "eo-table".into(),
                bytes: vec![0, 159, 146, 150],
            },
        ];
        let outcome = store
            .ingest_flight_with_sources(
                &new_flight("f1", "2001-01-29", b"{}", "aa"),
                &sources,
                None,
                10,
                3,
            )
            .await
            .unwrap();
        assert!(matches!(outcome, IngestOutcome::Queued(_)));
        let listed = store.flight_sources("top30", "f1").await.unwrap().unwrap();
        assert_eq!(listed.len(), 2);
        assert_eq!(
            (
                listed[1].position,
                listed[1].role.as_str(),
                listed[1].size_bytes
            ),
            (1, "eo", 4)
        );
        assert_eq!(listed[0].sha256, sha256_hex(b"<document/>"));
        let (s, bytes) = store
            .flight_source("top30", "f1", 1)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(s, listed[1]);
        assert_eq!(bytes, vec![0, 159, 146, 150]);
        assert!(
            store
                .flight_source("top30", "f1", 2)
                .await
                .unwrap()
                .is_none()
        );
        assert!(
            store
                .flight_sources("top30", "nope")
                .await
                .unwrap()
                .is_none()
        );
        // A JSON ingest has none; a repeat keeps the first sources.
        store
            .ingest_flight(&new_flight("f2", "2001-01-30", b"{}", "bb"), 10, 3)
            .await
            .unwrap();
        assert!(
            store
                .flight_sources("top30", "f2")
                .await
                .unwrap()
                .unwrap()
                .is_empty()
        );
        let again = store
            .ingest_flight_with_sources(
                &new_flight("f1", "2001-01-29", b"{}", "aa"),
                &sources[..1],
                None,
                10,
                3,
            )
            .await
            .unwrap();
        assert!(matches!(again, IngestOutcome::Repeat(_)));
        assert_eq!(
            store
                .flight_sources("top30", "f1")
                .await
                .unwrap()
                .unwrap()
                .len(),
            2
        );
    }
}
