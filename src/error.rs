//! The one error type of the service layer. The transports map it once each: to an HTTP status with
//! `{"error": {"code", "message", "field"?}}` (`api::rest::error`) and to a gRPC status (`api::grpc`).

use thiserror::Error;

use crate::domain::SpecError;
use crate::domain::robot::import::UrdfError;
use crate::store::StoreError;

#[derive(Debug, Error)]
pub enum ServiceError {
    /// The request body is not JSON at all (syntax, truncation, wrong content type) → 400.
    #[error("malformed request: {message}")]
    Malformed { field: Option<String>, message: String },
    /// The body is larger than the limit → 413.
    #[error("the request body exceeds the limit of {limit} bytes")]
    TooLarge { limit: usize },
    /// The route exists but not with this method → 405.
    #[error("method not allowed on this path")]
    MethodNotAllowed,
    /// The body is not sent as the route's media type → 415.
    #[error("unsupported media type `{got}`; send {expected}")]
    UnsupportedMediaType { got: String, expected: &'static str },
    /// The document is JSON but not a valid job / placement → 422 (INVALID_ARGUMENT), naming the field.
    #[error("invalid input: {0}")]
    Invalid(SpecError),
    /// A limit of this server's configuration → 422 (INVALID_ARGUMENT), naming the field and the limit.
    #[error("limit exceeded: {field} {message}")]
    LimitExceeded { field: String, message: String },
    /// No valid API key → 401 (UNAUTHENTICATED). The message never contains the key.
    #[error("unauthenticated: {0}")]
    Unauthenticated(String),
    /// No such job or robot → 404.
    #[error("{what} `{id}` not found")]
    NotFound { what: &'static str, id: String },
    /// The request contradicts the resource's state → 409 (FAILED_PRECONDITION).
    #[error("{0}")]
    Conflict(String),
    /// The queue is full → 429 with Retry-After (RESOURCE_EXHAUSTED).
    #[error("the queue is full ({capacity} jobs waiting); retry in {retry_after_secs} s")]
    QueueFull { capacity: u64, retry_after_secs: u64 },
    /// This API key has as many jobs queued as it may → 429 with Retry-After (RESOURCE_EXHAUSTED).
    #[error("this API key already has {limit} jobs queued (--max-queued-per-key); retry in {retry_after_secs} s")]
    QuotaExceeded { limit: u64, retry_after_secs: u64 },
    /// As many requests of this kind run as the server allows at once (`evaluate`: `--max-evaluates`) →
    /// 429 with Retry-After (RESOURCE_EXHAUSTED).
    #[error("this server already computes {limit} {what} at once ({flag}); retry in {retry_after_secs} s")]
    Busy {
        what: &'static str,
        limit: usize,
        flag: &'static str,
        retry_after_secs: u64,
    },
    /// The store is down or the server is shutting down → 503 (UNAVAILABLE).
    #[error("unavailable: {0}")]
    Unavailable(String),
    /// A bug → 500 (INTERNAL).
    #[error("internal error: {0}")]
    Internal(String),
}

impl ServiceError {
    /// A stable machine-readable code.
    pub fn code(&self) -> &'static str {
        match self {
            ServiceError::Malformed { .. } => "malformed_request",
            ServiceError::UnsupportedMediaType { .. } => "unsupported_media_type",
            ServiceError::TooLarge { .. } => "too_large",
            ServiceError::MethodNotAllowed => "method_not_allowed",
            ServiceError::Invalid(_) => "invalid_input",
            ServiceError::LimitExceeded { .. } => "limit_exceeded",
            ServiceError::Unauthenticated(_) => "unauthenticated",
            ServiceError::QuotaExceeded { .. } => "quota_exceeded",
            ServiceError::NotFound { .. } => "not_found",
            ServiceError::Conflict(_) => "conflict",
            ServiceError::QueueFull { .. } => "queue_full",
            ServiceError::Busy { .. } => "busy",
            ServiceError::Unavailable(_) => "unavailable",
            ServiceError::Internal(_) => "internal",
        }
    }

    /// The offending field, for bad input.
    pub fn field(&self) -> Option<&str> {
        match self {
            ServiceError::Malformed { field, .. } => field.as_deref(),
            ServiceError::Invalid(e) if !e.field.is_empty() => Some(&e.field),
            ServiceError::LimitExceeded { field, .. } => Some(field),
            _ => None,
        }
    }

    /// The message without the code's prefix.
    pub fn message(&self) -> String {
        match self {
            ServiceError::Malformed { message, .. } => message.clone(),
            ServiceError::Invalid(e) => e.message.clone(),
            ServiceError::LimitExceeded { message, .. } => message.clone(),
            ServiceError::Unauthenticated(m) => m.clone(),
            other => other.to_string(),
        }
    }

    /// Seconds a client refused for load should wait before retrying.
    pub fn retry_after_secs(&self) -> Option<u64> {
        match self {
            ServiceError::QueueFull { retry_after_secs, .. }
            | ServiceError::QuotaExceeded { retry_after_secs, .. }
            | ServiceError::Busy { retry_after_secs, .. } => Some(*retry_after_secs),
            _ => None,
        }
    }

    pub fn not_found(what: &'static str, id: impl Into<String>) -> Self {
        ServiceError::NotFound { what, id: id.into() }
    }
}

impl From<SpecError> for ServiceError {
    fn from(e: SpecError) -> Self {
        ServiceError::Invalid(e)
    }
}

/// A URDF that cannot be imported is invalid input naming its element (`joint[elbow].type`), except one
/// over the size limit.
impl From<UrdfError> for ServiceError {
    fn from(e: UrdfError) -> Self {
        match e {
            UrdfError::TooLarge { limit, .. } => ServiceError::TooLarge { limit },
            other => ServiceError::Invalid(SpecError::new(other.element(), other.to_string())),
        }
    }
}

impl From<StoreError> for ServiceError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::Unavailable(m) => ServiceError::Unavailable(format!("store: {m}")),
            StoreError::Corrupt(m) => ServiceError::Internal(m),
        }
    }
}

/// Parse a JSON request body: syntax errors are [`ServiceError::Malformed`] (400), type and shape errors
/// [`ServiceError::Invalid`] (422) naming the field. A syntax error inside the document names the field
/// it was found in too: serde_json refuses a number beyond f64 (`1e999`) as a syntax error.
pub fn parse_json<T: serde::de::DeserializeOwned>(body: &[u8]) -> Result<T, ServiceError> {
    let malformed = |field: Option<String>, e: serde_json::Error| ServiceError::Malformed {
        field,
        message: format!("the body is not valid JSON: {e}"),
    };
    let mut de = serde_json::Deserializer::from_slice(body);
    let value: serde_json::Value = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        // `?` is a key the parser had not read yet (`{` and then the end).
        let path = e.path().to_string();
        let path = path.trim_end_matches(".?");
        let field = (!matches!(path, "." | "?")).then(|| path.to_string());
        malformed(field, e.into_inner())
    })?;
    de.end().map_err(|e| malformed(None, e))?;
    crate::domain::error::from_json_value(value).map_err(ServiceError::Invalid)
}
