//! Bearer tokens with scopes. Tokens are configured as SHA-256 digests; a presented token is
//! hashed and compared with every configured digest in constant time, so neither the secret
//! nor a timing difference leaks. The token itself is never logged: the holder's name is.

use axum::extract::FromRequestParts;
use axum::http::header::AUTHORIZATION;
use axum::http::request::Parts;
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

use super::AppState;
use super::error::ApiError;
use crate::settings::{AuthSettings, Scope};

struct Token {
    name: String,
    digest: [u8; 32],
    scopes: Vec<Scope>,
}

/// The configured tokens, decoded once.
pub struct Authenticator {
    tokens: Vec<Token>,
    anonymous_read: bool,
}

impl std::fmt::Debug for Authenticator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Authenticator")
            .field("tokens", &self.tokens.len())
            .finish_non_exhaustive()
    }
}

/// Who made a request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Principal {
    /// No tokens are configured: the service is open (loopback only unless allowed).
    Open,
    Anonymous,
    Token(String),
}

impl Authenticator {
    /// Decodes the configured digests (checked by `Settings::check`).
    pub fn new(settings: &AuthSettings) -> Self {
        let tokens = settings
            .tokens
            .iter()
            .filter_map(|t| {
                let mut digest = [0u8; 32];
                hex::decode_to_slice(&t.sha256, &mut digest).ok()?;
                Some(Token {
                    name: t.name.clone(),
                    digest,
                    scopes: t.scopes.clone(),
                })
            })
            .collect();
        Self {
            tokens,
            anonymous_read: settings.anonymous_read,
        }
    }

    /// No token configured: everything is open.
    pub fn is_open(&self) -> bool {
        self.tokens.is_empty()
    }

    /// Decides whether `authorization` (the header's value, if any) grants `scope`.
    /// `admin` implies every scope.
    pub fn authorize(
        &self,
        authorization: Option<&str>,
        scope: Scope,
    ) -> Result<Principal, ApiError> {
        if self.is_open() {
            return Ok(Principal::Open);
        }
        let Some(header) = authorization else {
            if scope == Scope::Read && self.anonymous_read {
                return Ok(Principal::Anonymous);
            }
            return Err(ApiError::Unauthorized);
        };
        let presented = header
            .strip_prefix("Bearer ")
            .or_else(|| header.strip_prefix("bearer "))
            .map(str::trim)
            .ok_or(ApiError::Unauthorized)?;
        let digest: [u8; 32] = Sha256::digest(presented.as_bytes()).into();
        // Compare with every token, not stopping at the first match.
        let mut found: Option<&Token> = None;
        for token in &self.tokens {
            if bool::from(token.digest.ct_eq(&digest)) {
                found = Some(token);
            }
        }
        let token = found.ok_or(ApiError::Unauthorized)?;
        if token.scopes.contains(&scope) || token.scopes.contains(&Scope::Admin) {
            Ok(Principal::Token(token.name.clone()))
        } else {
            Err(ApiError::Forbidden(scope_name(scope)))
        }
    }
}

fn scope_name(scope: Scope) -> &'static str {
    match scope {
        Scope::Ingest => "ingest",
        Scope::Read => "read",
        Scope::Admin => "admin",
    }
}

/// A scope as a type, for the [`Authorized`] extractor.
pub trait RequiredScope {
    const SCOPE: Scope;
}

/// Marker: the `ingest` scope.
#[derive(Debug)]
pub struct Ingest;
/// Marker: the `read` scope.
#[derive(Debug)]
pub struct Read;
/// Marker: the `admin` scope.
#[derive(Debug)]
pub struct Admin;

impl RequiredScope for Ingest {
    const SCOPE: Scope = Scope::Ingest;
}
impl RequiredScope for Read {
    const SCOPE: Scope = Scope::Read;
}
impl RequiredScope for Admin {
    const SCOPE: Scope = Scope::Admin;
}

/// Extractor: the request carries a token with scope `S` (or needs none). Rejects with
/// 401/403 problem+json.
#[derive(Debug)]
pub struct Authorized<S>(pub Principal, std::marker::PhantomData<S>);

impl<S: RequiredScope + Send> FromRequestParts<AppState> for Authorized<S> {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &AppState,
    ) -> Result<Self, Self::Rejection> {
        let header = parts
            .headers
            .get(AUTHORIZATION)
            .and_then(|v| v.to_str().ok());
        let principal = state.auth.authorize(header, S::SCOPE)?;
        if let Principal::Token(name) = &principal {
            tracing::Span::current().record("principal", name.as_str());
        }
        Ok(Self(principal, std::marker::PhantomData))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::{TokenSettings, sha256_hex};

    fn auth(anonymous_read: bool) -> Authenticator {
        Authenticator::new(&AuthSettings {
            tokens: vec![
                TokenSettings {
                    name: "pipeline".into(),
                    sha256: sha256_hex(b"ingest-token"),
                    scopes: vec![Scope::Ingest],
                },
                TokenSettings {
                    name: "ops".into(),
                    sha256: sha256_hex(b"admin-token"),
                    scopes: vec![Scope::Admin],
                },
            ],
            anonymous_read,
            allow_open: false,
        })
    }

    #[test]
    fn scopes_are_enforced_and_admin_implies_all() {
        let a = auth(false);
        assert_eq!(
            a.authorize(Some("Bearer ingest-token"), Scope::Ingest)
                .unwrap(),
            Principal::Token("pipeline".into())
        );
        assert!(matches!(
            a.authorize(Some("Bearer ingest-token"), Scope::Read),
            Err(ApiError::Forbidden("read"))
        ));
        assert!(matches!(
            a.authorize(Some("Bearer wrong"), Scope::Ingest),
            Err(ApiError::Unauthorized)
        ));
        assert!(matches!(
            a.authorize(Some("ingest-token"), Scope::Ingest),
            Err(ApiError::Unauthorized)
        ));
        assert!(matches!(
            a.authorize(None, Scope::Read),
            Err(ApiError::Unauthorized)
        ));
        for scope in [Scope::Ingest, Scope::Read, Scope::Admin] {
            assert_eq!(
                a.authorize(Some("Bearer admin-token"), scope).unwrap(),
                Principal::Token("ops".into())
            );
        }
    }

    #[test]
    fn anonymous_read_opens_reads_only() {
        let a = auth(true);
        assert_eq!(
            a.authorize(None, Scope::Read).unwrap(),
            Principal::Anonymous
        );
        assert!(matches!(
            a.authorize(None, Scope::Ingest),
            Err(ApiError::Unauthorized)
        ));
    }

    #[test]
    fn no_tokens_means_open() {
        let a = Authenticator::new(&AuthSettings::default());
        assert_eq!(a.authorize(None, Scope::Admin).unwrap(), Principal::Open);
    }
}
