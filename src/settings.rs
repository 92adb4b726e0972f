//! Typed, layered configuration: the embedded `config/default.toml`, then an optional
//! `--config` file, then `DGCAL_…` environment variables (`DGCAL_AUTH__ANONYMOUS_READ=true`
//! sets `auth.anonymous_read`), then the command line. Every field is documented in
//! `config/default.toml`.

use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use figment::Figment;
use figment::providers::{Env, Format, Toml};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::flight::{AdjustmentDocument, AngleUnit, FlightDefaults, PriorSigmas};

/// The defaults compiled into the binary, so that it starts without any file around it.
pub const DEFAULT_TOML: &str = include_str!("../config/default.toml");

/// The whole service configuration.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Settings {
    /// Address the HTTP API binds to.
    pub listen: SocketAddr,
    /// `sqlite://path` (created on first start), `sqlite::memory:`, or
    /// `postgres://user:password@host/database` (an existing database; docs/scale-out.md).
    pub database_url: String,
    /// What start-up does about the database file.
    #[serde(default)]
    pub database: DatabaseSettings,
    /// Worker count; 0 means one per available core.
    pub workers: usize,
    /// Run the worker pool in this process; false serves the API alone (jobs stay queued
    /// until a process with workers runs on the same database).
    pub start_workers: bool,
    /// Queued jobs past which ingest answers 503.
    pub queue_bound: u64,
    /// Largest accepted request body (bytes).
    pub body_limit_bytes: usize,
    /// Time limit of one request (ms) before it answers 503.
    pub request_timeout_ms: u64,
    /// Requests handled at once; past it the service sheds load with 503 (`/healthz` and
    /// `/readyz` are outside this limit).
    pub max_concurrent_requests: usize,
    /// Open connections at most; further ones are closed at once.
    pub max_connections: usize,
    /// A client must send a request's headers within this time (ms).
    pub header_read_timeout_ms: u64,
    /// A connection on which nothing moves (no byte read or written) this long is closed (ms):
    /// idle keep-alive connections and stalled uploads alike.
    pub idle_timeout_ms: u64,
    /// Bytes that request bodies being read may hold in memory together; a body that would
    /// pass it waits its turn (and answers 503 if it waits past the request timeout).
    pub body_memory_budget_bytes: usize,
    /// How long shutdown waits for running jobs (ms) before leaving them queued.
    pub drain_timeout_ms: u64,
    /// Idle workers look for new jobs at least this often (ms).
    pub poll_interval_ms: u64,
    /// How long a running job stays its process's without a renewal (ms); renewed every
    /// third of it.
    pub job_lease_ms: u64,
    /// Attempts of a job whose failures are retryable (storage errors) before it fails.
    pub max_attempts: u32,
    /// Logs as JSON lines instead of human-readable text.
    pub json_logs: bool,
    /// `tracing_subscriber::EnvFilter` directive; `RUST_LOG` wins where set.
    pub log_filter: String,
    /// What flights fall back on where neither they nor their installation say.
    pub defaults: DefaultSettings,
    pub auth: AuthSettings,
}

/// Start-up's treatment of the database file.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct DatabaseSettings {
    /// Create the database where its file is missing: `true` always, `false` never; unset,
    /// only on the first start of a fresh install (no identity marker beside the file yet).
    #[serde(default)]
    pub create_if_missing: Option<bool>,
}

/// Service-wide a priori sigmas and adjustment options.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DefaultSettings {
    /// A priori σ of the GNSS positions (m).
    pub sigma_position_m: [f64; 3],
    /// A priori σ of the INS attitudes, in `sigma_attitude_unit`.
    pub sigma_attitude: [f64; 3],
    pub sigma_attitude_unit: AngleUnit,
    /// The `adjustment` block of `flight-v1.md`, every field optional.
    #[serde(default)]
    pub adjustment: AdjustmentDocument,
}

impl DefaultSettings {
    /// As the engine's validation wants them (radians).
    pub fn flight_defaults(&self) -> FlightDefaults {
        let to_rad = self.sigma_attitude_unit.to_rad();
        FlightDefaults {
            priors: PriorSigmas {
                position_m: self.sigma_position_m,
                attitude_rad: self.sigma_attitude.map(|s| s * to_rad),
            },
            adjustment: self.adjustment.clone(),
            frame: None,
        }
    }
}

/// What a bearer token may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scope {
    /// Post flights (into installations that exist) and request reruns.
    Ingest,
    /// Read jobs, results, listings, metrics.
    Read,
    /// Create an installation by posting its first flight.
    CreateInstallations,
    /// Import per-day calibrations computed by other software.
    ImportCalibrations,
    /// Configure installations (and everything else).
    Admin,
}

/// One API token. Only its SHA-256 is configured: the file never holds the secret.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TokenSettings {
    /// Who holds it; logged on each request instead of the token.
    pub name: String,
    /// Lower-case hex SHA-256 of the token (`printf %s TOKEN | sha256sum`).
    pub sha256: String,
    pub scopes: Vec<Scope>,
    /// Installations the token may act on, as glob patterns (`*` any run of characters,
    /// `?` one); unset: all.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub installations: Option<Vec<String>>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AuthSettings {
    #[serde(default)]
    pub tokens: Vec<TokenSettings>,
    /// Reads (`read` scope) need no token.
    #[serde(default)]
    pub anonymous_read: bool,
    /// Allow listening on a non-loopback address with no tokens configured (everything open).
    #[serde(default)]
    pub allow_open: bool,
}

/// Why the configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    #[error("configuration: {0}")]
    Load(#[from] Box<figment::Error>),
    #[error("configuration: {field}: {message}")]
    Invalid { field: String, message: String },
}

/// Overrides from the command line, applied last.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    pub listen: Option<SocketAddr>,
    pub database_url: Option<String>,
}

impl Settings {
    /// Loads default.toml → `file` → `DGCAL_` environment → `overrides`, then checks it.
    pub fn load(file: Option<&Path>, overrides: &Overrides) -> Result<Self, SettingsError> {
        let mut figment = Figment::from(Toml::string(DEFAULT_TOML));
        if let Some(file) = file {
            if !file.exists() {
                return Err(SettingsError::Invalid {
                    field: "--config".into(),
                    message: format!("{} does not exist", file.display()),
                });
            }
            figment = figment.merge(Toml::file(file));
        }
        figment = figment.merge(Env::prefixed("DGCAL_").split("__"));
        let mut settings: Settings = figment.extract().map_err(Box::new)?;
        if let Some(listen) = overrides.listen {
            settings.listen = listen;
        }
        if let Some(url) = &overrides.database_url {
            settings.database_url.clone_from(url);
        }
        settings.check()?;
        Ok(settings)
    }

    /// The embedded defaults alone (tests start from these).
    pub fn defaults() -> Self {
        Figment::from(Toml::string(DEFAULT_TOML))
            .extract()
            .expect("config/default.toml is valid")
    }

    /// Rules that serde cannot express; also the safe default for open access.
    pub fn check(&self) -> Result<(), SettingsError> {
        let invalid = |field: &str, message: &str| {
            Err(SettingsError::Invalid {
                field: field.into(),
                message: message.into(),
            })
        };
        if self.queue_bound == 0 {
            return invalid("queue_bound", "must be > 0");
        }
        if self.body_limit_bytes == 0 {
            return invalid("body_limit_bytes", "must be > 0");
        }
        if self.max_concurrent_requests == 0 {
            return invalid("max_concurrent_requests", "must be > 0");
        }
        if self.max_connections == 0 {
            return invalid("max_connections", "must be > 0");
        }
        if self.header_read_timeout_ms == 0 || self.idle_timeout_ms == 0 {
            return invalid(
                "header_read_timeout_ms",
                "header_read_timeout_ms and idle_timeout_ms must be > 0",
            );
        }
        if self.body_memory_budget_bytes < self.body_limit_bytes {
            return invalid(
                "body_memory_budget_bytes",
                "must be at least body_limit_bytes (one largest body must fit)",
            );
        }
        if self.max_attempts == 0 {
            return invalid("max_attempts", "must be > 0");
        }
        if self.job_lease_ms < 300 {
            return invalid(
                "job_lease_ms",
                "must be at least 300 (a renewal every third of it)",
            );
        }
        let sigmas = self
            .defaults
            .sigma_position_m
            .iter()
            .chain(&self.defaults.sigma_attitude);
        if !sigmas.clone().all(|s| s.is_finite() && *s > 0.0) {
            return invalid(
                "defaults",
                "every a priori sigma must be a finite number > 0",
            );
        }
        for (i, token) in self.auth.tokens.iter().enumerate() {
            let ok = token.sha256.len() == 64
                && token
                    .sha256
                    .chars()
                    .all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase());
            if !ok {
                return invalid(
                    &format!("auth.tokens[{i}].sha256"),
                    "must be 64 lower-case hex digits (the SHA-256 of the token, not the token)",
                );
            }
            if token.scopes.is_empty() {
                return invalid(
                    &format!("auth.tokens[{i}].scopes"),
                    "must name at least one scope",
                );
            }
            if token
                .installations
                .as_ref()
                .is_some_and(|p| p.is_empty() || p.iter().any(String::is_empty))
            {
                return invalid(
                    &format!("auth.tokens[{i}].installations"),
                    "must list at least one non-empty pattern (leave it out for all installations)",
                );
            }
        }
        if self.auth.tokens.is_empty() && !self.listen.ip().is_loopback() && !self.auth.allow_open {
            return invalid(
                "listen",
                "no auth.tokens configured: refusing a non-loopback address \
                 (configure tokens, or set auth.allow_open = true to run open)",
            );
        }
        Ok(())
    }

    /// Workers to start: `workers`, or one per core where it is 0.
    pub fn worker_count(&self) -> usize {
        if self.workers > 0 {
            self.workers
        } else {
            std::thread::available_parallelism().map_or(1, usize::from)
        }
    }

    pub fn request_timeout(&self) -> Duration {
        Duration::from_millis(self.request_timeout_ms)
    }

    pub fn header_read_timeout(&self) -> Duration {
        Duration::from_millis(self.header_read_timeout_ms)
    }

    pub fn idle_timeout(&self) -> Duration {
        Duration::from_millis(self.idle_timeout_ms)
    }

    pub fn drain_timeout(&self) -> Duration {
        Duration::from_millis(self.drain_timeout_ms)
    }

    pub fn job_lease(&self) -> Duration {
        Duration::from_millis(self.job_lease_ms)
    }

    pub fn poll_interval(&self) -> Duration {
        Duration::from_millis(self.poll_interval_ms.max(1))
    }
}

/// Lower-case hex SHA-256, the form tokens are configured and documents fingerprinted in.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_defaults_load_and_are_safe() {
        let s = Settings::defaults();
        s.check().unwrap();
        assert!(s.listen.ip().is_loopback());
        assert!(s.auth.tokens.is_empty());
        assert!(s.worker_count() >= 1);
        let d = s.defaults.flight_defaults();
        // 0.005 gon = 7.854e-5 rad (flight-v1.md's default).
        assert!((d.priors.attitude_rad[0] - 0.005 * std::f64::consts::PI / 200.0).abs() < 1e-15);
    }

    #[test]
    fn open_non_loopback_is_refused_unless_allowed() {
        let mut s = Settings::defaults();
        s.listen = "0.0.0.0:8080".parse().unwrap();
        assert!(
            matches!(s.check(), Err(SettingsError::Invalid { field, .. }) if field == "listen")
        );
        s.auth.allow_open = true;
        s.check().unwrap();
        s.auth.allow_open = false;
        s.auth.tokens.push(TokenSettings {
            name: "pipeline".into(),
            sha256: sha256_hex(b"secret"),
            scopes: vec![Scope::Ingest],
            installations: None,
        });
        s.check().unwrap();
    }

    #[test]
    fn a_plain_token_instead_of_its_hash_is_refused() {
        let mut s = Settings::defaults();
        s.auth.tokens.push(TokenSettings {
            name: "x".into(),
            sha256: "secret".into(),
            scopes: vec![Scope::Read],
            installations: None,
        });
        assert!(s.check().is_err());
    }

    #[test]
    fn file_layer_overrides_defaults() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dgcal.toml");
        std::fs::write(&path, "workers = 3\n[auth]\nanonymous_read = true\n").unwrap();
        let s = Settings::load(Some(&path), &Overrides::default()).unwrap();
        assert_eq!(s.workers, 3);
        assert!(s.auth.anonymous_read);
        assert_eq!(s.queue_bound, Settings::defaults().queue_bound);
        let s = Settings::load(
            Some(&path),
            &Overrides {
                listen: Some("127.0.0.1:9".parse().unwrap()),
                database_url: Some("sqlite::memory:".into()),
            },
        )
        .unwrap();
        assert_eq!(s.listen.port(), 9);
        assert_eq!(s.database_url, "sqlite::memory:");
    }

    #[test]
    fn sha256_hex_matches_a_known_digest() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
