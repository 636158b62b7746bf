//! The one mapping of [`ServiceError`] to HTTP.

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::error::ServiceError;

/// The body of every error response.
#[derive(Debug, Serialize, serde::Deserialize, ToSchema)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Serialize, serde::Deserialize, ToSchema)]
pub struct ErrorDetail {
    /// Stable machine-readable code: `malformed_request`, `unsupported_media_type`, `invalid_input`,
    /// `limit_exceeded`, `unauthenticated`, `too_large`, `method_not_allowed`, `not_found`, `conflict`,
    /// `queue_full`, `quota_exceeded`, `busy`, `unavailable`, `internal`.
    pub code: String,
    pub message: String,
    /// JSON path of the offending value of the request, for bad input (e.g. `task.points[2][0]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

pub fn status_of(e: &ServiceError) -> StatusCode {
    match e {
        ServiceError::Malformed { .. } => StatusCode::BAD_REQUEST,
        ServiceError::UnsupportedMediaType { .. } => StatusCode::UNSUPPORTED_MEDIA_TYPE,
        ServiceError::TooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
        ServiceError::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
        ServiceError::Invalid(_) | ServiceError::LimitExceeded { .. } => StatusCode::UNPROCESSABLE_ENTITY,
        ServiceError::Unauthenticated(_) => StatusCode::UNAUTHORIZED,
        ServiceError::QuotaExceeded { .. } => StatusCode::TOO_MANY_REQUESTS,
        ServiceError::NotFound { .. } => StatusCode::NOT_FOUND,
        ServiceError::Conflict(_) => StatusCode::CONFLICT,
        ServiceError::QueueFull { .. } | ServiceError::Busy { .. } => StatusCode::TOO_MANY_REQUESTS,
        ServiceError::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
        ServiceError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

pub fn body_of(e: &ServiceError) -> ErrorBody {
    ErrorBody {
        error: ErrorDetail {
            code: e.code().to_string(),
            message: e.message(),
            field: e.field().map(str::to_string),
        },
    }
}

impl IntoResponse for ServiceError {
    fn into_response(self) -> Response {
        if matches!(self, ServiceError::Internal(_)) {
            tracing::error!(error = %self, "internal error");
        }
        let mut resp = (status_of(&self), Json(body_of(&self))).into_response();
        if let Some(secs) = self.retry_after_secs() {
            resp.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(secs));
        }
        if let ServiceError::Unauthenticated(_) = &self {
            resp.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"taskplace\""),
            );
        }
        resp
    }
}
