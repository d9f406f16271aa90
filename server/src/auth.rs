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
}

impl Role {
    fn name(self) -> &'static str {
        match self {
            Role::Client => "client",
            Role::Worker => "worker",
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
}

/// Comparison that takes the same time wherever the first difference is.
fn same(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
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
            inner: Arc::new(Tokens { client, worker }),
        })
    }

    fn tokens(&self, role: Role) -> &[String] {
        match role {
            Role::Client => &self.inner.client,
            Role::Worker => &self.inner.worker,
        }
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
                Role::Client => "client_tokens",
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
            Role::Client => Role::Worker,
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
pub async fn rest_guard(
    axum::extract::State(auth): axum::extract::State<Auth>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    let header = req
        .headers()
        .get(axum::http::header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    match auth.check(Role::Client, header) {
        Ok(()) => next.run(req).await,
        Err(e) => e.into_response(),
    }
}
