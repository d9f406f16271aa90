//! Bearer-token authentication with two roles: client tokens for the public
//! services (objects, tasks, models, plan; the REST API) and worker tokens
//! for `WorkerService` (which also serves the object and model reads a task
//! needs, so a worker needs no client token). A token of the other role is
//! `PERMISSION_DENIED`; a missing or unknown one `UNAUTHENTICATED`.
//!
//! A role with no tokens configured is open; [`Auth::check_startup`] allows
//! that only on loopback addresses (and the server logs a warning), and
//! refuses to start otherwise. Health, reflection, `/healthz` and
//! `/api/v1/openapi.json` need no token.

use crate::error::{ApiError, ServerError};
use std::net::SocketAddr;
use std::sync::Arc;
use tonic::Code;

/// Who may call a service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Client,
    Worker,
    /// May HALT a lab cell from the dashboard (when operator tokens are
    /// configured; without them any client may).
    Operator,
}

impl Role {
    fn name(self) -> &'static str {
        match self {
            Role::Client => "client",
            Role::Worker => "worker",
            Role::Operator => "operator",
        }
    }
}

/// The configured tokens.
#[derive(Debug, Clone, Default)]
pub struct Auth {
    inner: Arc<Tokens>,
}

#[derive(Debug, Default)]
struct Tokens {
    client: Vec<String>,
    worker: Vec<String>,
    operator: Vec<String>,
}

/// Whether two secrets are equal, compared in constant time.
pub fn same_token(a: &str, b: &str) -> bool {
    same(a, b)
}

/// Comparison that takes the same time wherever the first difference is.
fn same(a: &str, b: &str) -> bool {
    // Digests first, so neither the content nor the length of a token
    // shows in the time a comparison takes.
    use sha2::{Digest, Sha256};
    let (a, b) = (Sha256::digest(a.as_bytes()), Sha256::digest(b.as_bytes()));
    a.iter().zip(b.iter()).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Auth {
    /// Tokens must be non-empty, without whitespace, and not in both lists.
    pub fn new(client: Vec<String>, worker: Vec<String>) -> Result<Auth, ServerError> {
        for (field, list) in [("client_tokens", &client), ("worker_tokens", &worker)] {
            if let Some(bad) = list
                .iter()
                .position(|t| t.is_empty() || t.chars().any(char::is_whitespace))
            {
                return Err(ServerError::Config {
                    field,
                    message: format!("token {bad} is empty or contains whitespace"),
                });
            }
        }
        if client.iter().any(|c| worker.iter().any(|w| same(c, w))) {
            return Err(ServerError::Config {
                field: "worker_tokens",
                message: "a token cannot be both a client and a worker token".into(),
            });
        }
        Ok(Auth {
            inner: Arc::new(Tokens {
                client,
                worker,
                operator: Vec::new(),
            }),
        })
    }

    fn tokens(&self, role: Role) -> &[String] {
        match role {
            Role::Client => &self.inner.client,
            Role::Worker => &self.inner.worker,
            Role::Operator => &self.inner.operator,
        }
    }

    /// The same tokens with these operator tokens (empty: any client may
    /// HALT a cell). An operator token is one typed on the dashboard's HALT
    /// form; it may not also be a client or worker token.
    pub fn with_operators(self, operator: Vec<String>) -> Result<Auth, ServerError> {
        if let Some(bad) = operator
            .iter()
            .position(|t| t.is_empty() || t.chars().any(char::is_whitespace))
        {
            return Err(ServerError::Config {
                field: "operator_tokens",
                message: format!("token {bad} is empty or contains whitespace"),
            });
        }
        if operator
            .iter()
            .any(|o| self.inner.worker.iter().chain(&self.inner.client).any(|w| same(o, w)))
        {
            return Err(ServerError::Config {
                field: "operator_tokens",
                message: "a token cannot be both an operator and a client or worker token".into(),
            });
        }
        Ok(Auth {
            inner: Arc::new(Tokens {
                client: self.inner.client.clone(),
                worker: self.inner.worker.clone(),
                operator,
            }),
        })
    }

    /// The tokens of `role` (the dashboard derives its sessions from them).
    pub(crate) fn tokens_for(&self, role: Role) -> &[String] {
        self.tokens(role)
    }

    /// Whether `token` is one of `role`'s (compared in constant time).
    pub fn is_token(&self, role: Role, token: &str) -> bool {
        self.tokens(role).iter().any(|t| same(t, token))
    }

    /// Whether a role runs without tokens.
    pub fn is_open(&self, role: Role) -> bool {
        self.tokens(role).is_empty()
    }

    /// Refuses open roles on non-loopback addresses; warns about them on
    /// loopback.
    pub fn check_startup(&self, addrs: &[SocketAddr]) -> Result<(), ServerError> {
        for role in [Role::Client, Role::Worker] {
            if !self.is_open(role) {
                continue;
            }
            let field = match role {
                Role::Client | Role::Operator => "client_tokens",
                Role::Worker => "worker_tokens",
            };
            if let Some(addr) = addrs.iter().find(|a| !a.ip().is_loopback()) {
                return Err(ServerError::TokensRequired { field, addr: *addr });
            }
            tracing::warn!(
                role = role.name(),
                "no {field} configured: the {} API runs WITHOUT authentication (allowed only on loopback addresses)",
                role.name()
            );
        }
        Ok(())
    }

    /// Checks an `authorization` header value for `role`.
    pub fn check(&self, role: Role, header: Option<&str>) -> Result<(), ApiError> {
        if self.is_open(role) {
            return Ok(());
        }
        let Some(header) = header else {
            return Err(ApiError::new(
                Code::Unauthenticated,
                "authorization",
                "missing bearer token (send `authorization: Bearer <token>`)",
            ));
        };
        let token = header
            .strip_prefix("Bearer ")
            .or_else(|| header.strip_prefix("bearer "))
            .map(str::trim)
            .ok_or_else(|| ApiError::new(Code::Unauthenticated, "authorization", "expected `Bearer <token>`"))?;
        if self.tokens(role).iter().any(|t| same(t, token)) {
            return Ok(());
        }
        let other = match role {
            Role::Client | Role::Operator => Role::Worker,
            Role::Worker => Role::Client,
        };
        if self.tokens(other).iter().any(|t| same(t, token)) {
            return Err(ApiError::new(
                Code::PermissionDenied,
                "authorization",
                format!("a {} token cannot call the {} API", other.name(), role.name()),
            ));
        }
        Err(ApiError::new(Code::Unauthenticated, "authorization", "unknown token"))
    }
}

/// A tonic interceptor for one role.
#[derive(Debug, Clone)]
pub struct RoleGuard {
    pub auth: Auth,
    pub role: Role,
}

impl tonic::service::Interceptor for RoleGuard {
    fn call(&mut self, req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        let header = req.metadata().get("authorization").and_then(|v| v.to_str().ok());
        self.auth.check(self.role, header)?;
        Ok(req)
    }
}

/// The axum middleware: client role.
/// Whether the request names a loopback host (`127.0.0.1`, `localhost`,
/// `[::1]`, any port), or none. An open server (no client tokens, so
/// loopback only) answers HTTP only on those: a web page on another domain
/// that a DNS rebinding points at 127.0.0.1 sends its own domain as
/// `Host`, and is refused.
pub fn loopback_host(headers: &axum::http::HeaderMap) -> bool {
    let Some(host) = headers.get(axum::http::header::HOST) else {
        return true;
    };
    let Ok(host) = host.to_str() else {
        return false;
    };
    let name = if let Some(rest) = host.strip_prefix('[') {
        rest.split(']').next().unwrap_or("")
    } else {
        host.rsplit_once(':').map_or(host, |(h, _)| h)
    };
    name.eq_ignore_ascii_case("localhost") || name.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

pub async fn rest_guard(
    axum::extract::State(auth): axum::extract::State<Auth>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    if auth.is_open(Role::Client) && !loopback_host(req.headers()) {
        return ApiError::new(
            Code::PermissionDenied,
            "host",
            "this server has no client tokens, so it answers only on a loopback host (127.0.0.1, localhost, \
             [::1]); configure client tokens to serve other names",
        )
        .into_response();
    }
    let header = req
        .headers()
        .get(axum::http::header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    match auth.check(Role::Client, header) {
        Ok(()) => next.run(req).await,
        Err(e) => e.into_response(),
    }
}
