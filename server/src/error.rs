//! Errors: [`ApiError`], what a request gets back (a gRPC status or an HTTP
//! status with a JSON body, both naming the offending field), and
//! [`ServerError`], why the server could not start or stopped.

use crate::store::StoreError;
use serde::Serialize;
use thiserror::Error;
use tonic::Code;

/// Longest message an error carries (bytes): a gRPC status message travels
/// in a header (`grpc-message`), and clients refuse headers over 8 to 16
/// KiB, so an error that echoed a large request value whole would reach
/// the client as `RESOURCE_EXHAUSTED` instead of itself.
pub const MAX_MESSAGE_BYTES: usize = 1024;
/// Longest field name an error carries (bytes).
pub const MAX_FIELD_BYTES: usize = 256;
/// Most bytes of a request value [`echo`] quotes.
const MAX_ECHO_BYTES: usize = 96;

/// `s` cut to at most `max` bytes on a character boundary, ending in
/// `"… (N bytes)"` (N: the length before the cut) when cut. The result is
/// never longer than `max`, so cutting it again changes nothing.
pub fn truncate(s: String, max: usize) -> String {
    if s.len() <= max {
        return s;
    }
    let suffix = format!("… ({} bytes)", s.len());
    let mut end = max.saturating_sub(suffix.len());
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}{suffix}", &s[..end])
}

/// A request value as an error quotes it: `{:?}` of at most 96 bytes of
/// it, then `… (N bytes)` when it was longer (`"aaaa…" (100000 bytes)`).
pub fn echo(s: &str) -> String {
    if s.len() <= MAX_ECHO_BYTES {
        return format!("{s:?}");
    }
    let mut end = MAX_ECHO_BYTES;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    format!("{:?}… ({} bytes)", &s[..end], s.len())
}

/// A request's error: a gRPC code, the field at fault (may be empty) and a
/// message that starts with that field (`"train.object: unknown object
/// \"hexagon\""`). The constructors, and the conversions to a gRPC status
/// and a REST body, cap the message at [`MAX_MESSAGE_BYTES`] and the field
/// at [`MAX_FIELD_BYTES`] ([`truncate`]), whatever a message echoes.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    pub code: Code,
    pub field: String,
    pub message: String,
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for ApiError {}

impl ApiError {
    /// An error of `field`; the message becomes `"{field}: {message}"`.
    pub fn new(code: Code, field: impl Into<String>, message: impl std::fmt::Display) -> ApiError {
        let field = field.into();
        let message = if field.is_empty() {
            message.to_string()
        } else {
            format!("{field}: {message}")
        };
        ApiError { code, field, message }.capped()
    }

    /// The same error with its message and field cut to
    /// [`MAX_MESSAGE_BYTES`] and [`MAX_FIELD_BYTES`].
    pub fn capped(self) -> ApiError {
        ApiError {
            code: self.code,
            field: truncate(self.field, MAX_FIELD_BYTES),
            message: truncate(self.message, MAX_MESSAGE_BYTES),
        }
    }

    pub fn invalid(field: impl Into<String>, message: impl std::fmt::Display) -> ApiError {
        ApiError::new(Code::InvalidArgument, field, message)
    }

    pub fn not_found(field: impl Into<String>, message: impl std::fmt::Display) -> ApiError {
        ApiError::new(Code::NotFound, field, message)
    }

    pub fn failed_precondition(field: impl Into<String>, message: impl std::fmt::Display) -> ApiError {
        ApiError::new(Code::FailedPrecondition, field, message)
    }

    pub fn internal(message: impl std::fmt::Display) -> ApiError {
        ApiError::new(Code::Internal, "", message)
    }

    /// A message that already starts with `field: ` (as core's errors do),
    /// kept as it is; `prefix` is put in front of the field (e.g. `train.`).
    pub fn from_prefixed(code: Code, prefix: &str, message: &str) -> ApiError {
        let field = message
            .split_once(": ")
            .map(|(f, _)| f)
            .filter(|f| !f.contains(' ') && !f.is_empty())
            .unwrap_or("");
        let field = format!("{prefix}{field}");
        let message = format!("{prefix}{message}");
        ApiError {
            code,
            field: field.trim_end_matches('.').to_string(),
            message,
        }
        .capped()
    }

    /// The same error with `prefix` in front of its field and message.
    pub fn prefixed(mut self, prefix: &str) -> ApiError {
        if !self.field.is_empty() {
            self.field = format!("{prefix}{}", self.field);
            self.message = format!("{prefix}{}", self.message);
        }
        self.capped()
    }

    /// The canonical name of the code (`INVALID_ARGUMENT`).
    pub fn code_name(&self) -> &'static str {
        code_name(self.code)
    }

    /// The HTTP status of the code (Google's mapping).
    pub fn http_status(&self) -> u16 {
        match self.code {
            Code::Ok => 200,
            Code::InvalidArgument | Code::FailedPrecondition | Code::OutOfRange => 400,
            Code::Unauthenticated => 401,
            Code::PermissionDenied => 403,
            Code::NotFound => 404,
            Code::AlreadyExists | Code::Aborted => 409,
            Code::ResourceExhausted => 429,
            Code::Cancelled => 499,
            Code::Unimplemented => 501,
            Code::Unavailable => 503,
            Code::DeadlineExceeded => 504,
            _ => 500,
        }
    }
}

/// The canonical upper-case name of a gRPC code.
pub fn code_name(code: Code) -> &'static str {
    match code {
        Code::Ok => "OK",
        Code::Cancelled => "CANCELLED",
        Code::Unknown => "UNKNOWN",
        Code::InvalidArgument => "INVALID_ARGUMENT",
        Code::DeadlineExceeded => "DEADLINE_EXCEEDED",
        Code::NotFound => "NOT_FOUND",
        Code::AlreadyExists => "ALREADY_EXISTS",
        Code::PermissionDenied => "PERMISSION_DENIED",
        Code::ResourceExhausted => "RESOURCE_EXHAUSTED",
        Code::FailedPrecondition => "FAILED_PRECONDITION",
        Code::Aborted => "ABORTED",
        Code::OutOfRange => "OUT_OF_RANGE",
        Code::Unimplemented => "UNIMPLEMENTED",
        Code::Internal => "INTERNAL",
        Code::Unavailable => "UNAVAILABLE",
        Code::DataLoss => "DATA_LOSS",
        Code::Unauthenticated => "UNAUTHENTICATED",
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> ApiError {
        match e {
            StoreError::NotFound { field, what } => ApiError::new(Code::NotFound, field, format!("{what} not found")),
            StoreError::Invalid { field, message } => ApiError::new(Code::InvalidArgument, field, message),
            StoreError::Conflict { field, message } => ApiError::new(Code::AlreadyExists, field, message),
            StoreError::FailedPrecondition { field, message } => {
                ApiError::new(Code::FailedPrecondition, field, message)
            }
            e @ (StoreError::StaleLease { .. } | StoreError::LapsedLease { .. }) => ApiError {
                code: Code::FailedPrecondition,
                field: "lease_id".into(),
                message: e.to_string(),
            },
            e @ StoreError::Corrupt { .. } => ApiError::new(Code::DataLoss, "", e),
            e => {
                tracing::error!(error = %e, "store error");
                ApiError::new(Code::Unavailable, "", e)
            }
        }
    }
}

impl From<ApiError> for tonic::Status {
    fn from(e: ApiError) -> tonic::Status {
        let e = e.capped();
        tonic::Status::new(e.code, e.message)
    }
}

/// The REST error body: `{"error": {"code", "field", "message"}}`.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

/// The REST error detail.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ErrorDetail {
    /// The gRPC code's name, e.g. `INVALID_ARGUMENT`.
    pub code: String,
    /// The field at fault (empty when none).
    pub field: String,
    pub message: String,
}

impl axum::response::IntoResponse for ApiError {
    fn into_response(self) -> axum::response::Response {
        let e = self.capped();
        let status =
            axum::http::StatusCode::from_u16(e.http_status()).unwrap_or(axum::http::StatusCode::INTERNAL_SERVER_ERROR);
        let body = ErrorBody {
            error: ErrorDetail {
                code: e.code_name().to_string(),
                field: e.field,
                message: e.message,
            },
        };
        let mut resp = (status, axum::Json(body)).into_response();
        // RFC 9110 §11.6.1 / RFC 6750 §3: a 401 says which scheme to use.
        if status == axum::http::StatusCode::UNAUTHORIZED {
            resp.headers_mut().insert(
                axum::http::header::WWW_AUTHENTICATE,
                axum::http::HeaderValue::from_static("Bearer realm=\"switchpush\""),
            );
        }
        resp
    }
}

/// Why the server could not start, or stopped with an error.
#[derive(Debug, Error)]
pub enum ServerError {
    /// Non-loopback listeners without tokens for a role.
    #[error(
        "{field}: the server listens on {addr}, which is not a loopback address, and no {field} are configured; \
         refusing to run without authentication"
    )]
    TokensRequired {
        field: &'static str,
        addr: std::net::SocketAddr,
    },
    /// A configuration value that cannot be used.
    #[error("{field}: {message}")]
    Config { field: &'static str, message: String },
    /// The store could not be opened (its message says why; it is not
    /// also given as the source, so a chained report says it once).
    #[error("store: {0}")]
    Store(StoreError),
    #[error("listener: {0}")]
    Io(#[from] std::io::Error),
    #[error("grpc: {0}")]
    Grpc(#[from] tonic::transport::Error),
    #[error("reflection: {0}")]
    Reflection(String),
    #[error("task: {0}")]
    Join(String),
}

impl From<StoreError> for ServerError {
    fn from(e: StoreError) -> ServerError {
        ServerError::Store(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_start_up_store_error_says_why_once() {
        let e = ServerError::from(StoreError::Location("postgres://u@h/db: connection refused".into()));
        assert_eq!(e.to_string(), "store: db: postgres://u@h/db: connection refused");
        // No source: a chained report ({:#}, anyhow) does not repeat it.
        assert!(std::error::Error::source(&e).is_none());
    }

    #[test]
    fn messages_and_echoes_are_cut_on_char_boundaries_and_say_the_size() {
        let e = ApiError::invalid("name", format!("got {}", "é".repeat(100_000)));
        assert!(e.message.len() <= MAX_MESSAGE_BYTES, "{}", e.message.len());
        assert!(e.message.starts_with("name: got éé"));
        assert!(
            e.message.ends_with("… (200010 bytes)"),
            "{}",
            &e.message[e.message.len() - 40..]
        );
        // Cutting again changes nothing.
        assert_eq!(e.clone().capped(), e);
        let status = tonic::Status::from(ApiError {
            code: Code::NotFound,
            field: "f".repeat(10_000),
            message: "x".repeat(1 << 20),
        });
        assert!(status.message().len() <= MAX_MESSAGE_BYTES);
        assert_eq!(echo("box"), "\"box\"");
        let long = echo(&"ü".repeat(1000));
        assert!(long.starts_with("\"üü") && long.ends_with("\"… (2000 bytes)"), "{long}");
        assert!(long.len() < 150, "{}", long.len());
        let short = ApiError::from_prefixed(Code::InvalidArgument, "train.", "object: unknown");
        assert_eq!(
            (short.field.as_str(), short.message.as_str()),
            ("train.object", "train.object: unknown")
        );
    }
}
