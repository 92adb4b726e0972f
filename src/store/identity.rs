//! The database's identity on disk: the file opened (device and inode, checked while the
//! service runs) and a marker beside it in the data directory naming the database created
//! there, so that a restart after the file was lost refuses instead of starting empty.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::StoreError;

/// The database file as opened: a deletion or a replacement changes what its path names.
#[derive(Debug)]
pub struct FileIdentity {
    path: PathBuf,
    #[cfg(unix)]
    dev_ino: (u64, u64),
}

impl FileIdentity {
    pub fn of(path: &Path) -> std::io::Result<Self> {
        let meta = std::fs::metadata(path)?;
        #[cfg(not(unix))]
        let _ = meta;
        Ok(Self {
            path: path.to_path_buf(),
            #[cfg(unix)]
            dev_ino: {
                use std::os::unix::fs::MetadataExt;
                (meta.dev(), meta.ino())
            },
        })
    }

    /// Fails where the path no longer names the file opened.
    pub fn check(&self) -> Result<(), StoreError> {
        let now = match Self::of(&self.path) {
            Ok(now) => now,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(StoreError::Unavailable(format!(
                    "the database file {} was deleted while the service ran: nothing more is \
                     accepted; restore it from backup and restart",
                    self.path.display()
                )));
            }
            Err(e) => {
                return Err(StoreError::Unavailable(format!(
                    "the database file {}: {e}",
                    self.path.display()
                )));
            }
        };
        #[cfg(unix)]
        if now.dev_ino != self.dev_ino {
            return Err(StoreError::Unavailable(format!(
                "the database file {} was replaced while the service ran: nothing more is \
                 accepted; restart to open the new file",
                self.path.display()
            )));
        }
        let _ = now;
        Ok(())
    }
}

/// What the marker file holds.
#[derive(Debug, Serialize, Deserialize)]
struct MarkerContent {
    /// `service_identity.uuid` of the database created here.
    uuid: String,
    database: String,
    written_at: String,
}

/// The identity marker: `<database file>.identity` in the data directory.
#[derive(Debug, Clone)]
pub struct Marker {
    path: PathBuf,
    database: PathBuf,
}

impl Marker {
    pub fn beside(database: &Path) -> Self {
        let mut name = database.file_name().unwrap_or_default().to_os_string();
        name.push(".identity");
        Self {
            path: database.with_file_name(name),
            database: database.to_path_buf(),
        }
    }

    fn read(&self) -> Result<Option<MarkerContent>, StoreError> {
        match std::fs::read(&self.path) {
            Ok(bytes) => serde_json::from_slice(&bytes).map(Some).map_err(|e| {
                StoreError::Refused(format!(
                    "the identity marker {} does not decode ({e}); remove it only if {} is the \
                     right database",
                    self.path.display(),
                    self.database.display()
                ))
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(StoreError::Refused(format!(
                "reading the identity marker {}: {e}",
                self.path.display()
            ))),
        }
    }

    /// Accepts the opened database whose identity is `uuid`: writes the marker where there is
    /// none (first start, or an install from before markers) or where `replace` (the operator
    /// asked for a new database); refuses a database that is not the marker's.
    pub fn check_or_write(&self, uuid: &str, replace: bool) -> Result<(), StoreError> {
        if !replace && let Some(marker) = self.read()? {
            if marker.uuid != uuid {
                return Err(StoreError::Refused(format!(
                    "{} is not the database this data directory belongs to (its identity {uuid}, \
                     the marker {} names {} written {}): restore the right file, or set \
                     database.create_if_missing = true to adopt this one",
                    self.database.display(),
                    self.path.display(),
                    marker.uuid,
                    marker.written_at
                )));
            }
            return Ok(());
        }
        self.write(uuid)
    }

    /// Writes the marker durably (temporary file, fsync, rename).
    fn write(&self, uuid: &str) -> Result<(), StoreError> {
        let content = MarkerContent {
            uuid: uuid.to_string(),
            database: self.database.display().to_string(),
            written_at: chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true),
        };
        let tmp = self.path.with_extension("identity.tmp");
        let io = |e: std::io::Error| {
            StoreError::Unavailable(format!(
                "writing the identity marker {}: {e}",
                self.path.display()
            ))
        };
        let mut file = std::fs::File::create(&tmp).map_err(io)?;
        file.write_all(&serde_json::to_vec_pretty(&content).unwrap_or_default())
            .map_err(io)?;
        file.sync_all().map_err(io)?;
        std::fs::rename(&tmp, &self.path).map_err(io)?;
        Ok(())
    }
}

/// Whether the database at `path` may be opened under `create_if_missing` (see
/// [`super::OpenOptions`]). Returns whether the marker is to be replaced (a new database the
/// operator asked for).
pub fn may_open(
    path: &Path,
    marker: &Marker,
    create_if_missing: Option<bool>,
) -> Result<bool, StoreError> {
    if path.exists() {
        return Ok(false);
    }
    match create_if_missing {
        Some(true) => Ok(true),
        Some(false) => Err(StoreError::Refused(format!(
            "the database {} does not exist and database.create_if_missing = false",
            path.display()
        ))),
        None => match marker.read()? {
            Some(m) => Err(StoreError::Refused(format!(
                "the database {} is missing, but {} says database {} was created here (marker \
                 written {}): acknowledged flights would be lost. Restore the file from backup, \
                 or set database.create_if_missing = true to start an empty one",
                path.display(),
                marker.path.display(),
                m.uuid,
                m.written_at
            ))),
            None => Ok(false),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_deleted_or_replaced_file_is_noticed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db");
        std::fs::write(&path, b"x").unwrap();
        // Held open as SQLite holds it: its inode cannot be reused by the replacement.
        let _open = std::fs::File::open(&path).unwrap();
        let id = FileIdentity::of(&path).unwrap();
        id.check().unwrap();
        let other = dir.path().join("other");
        std::fs::write(&other, b"y").unwrap();
        std::fs::rename(&other, &path).unwrap();
        let e = id.check().unwrap_err();
        assert!(
            e.is_retryable() && e.to_string().contains("replaced"),
            "{e}"
        );
        std::fs::remove_file(&path).unwrap();
        let e = id.check().unwrap_err();
        assert!(e.is_retryable() && e.to_string().contains("deleted"), "{e}");
    }

    #[test]
    fn the_marker_decides_whether_a_missing_database_may_be_created() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dgcal.sqlite3");
        let marker = Marker::beside(&path);
        assert_eq!(marker.path, dir.path().join("dgcal.sqlite3.identity"));
        // Fresh install: allowed, and the explicit settings win.
        assert!(!may_open(&path, &marker, None).unwrap());
        assert!(may_open(&path, &marker, Some(true)).unwrap());
        assert!(matches!(
            may_open(&path, &marker, Some(false)),
            Err(StoreError::Refused(_))
        ));
        marker.check_or_write("aaaa", false).unwrap();
        // After the first start the database must exist.
        let e = may_open(&path, &marker, None).unwrap_err();
        assert!(
            e.to_string().contains("is missing") && e.to_string().contains("aaaa"),
            "{e}"
        );
        // Another database is refused unless the operator adopts it.
        marker.check_or_write("aaaa", false).unwrap();
        assert!(matches!(
            marker.check_or_write("bbbb", false),
            Err(StoreError::Refused(_))
        ));
        marker.check_or_write("bbbb", true).unwrap();
        marker.check_or_write("bbbb", false).unwrap();
    }
}
