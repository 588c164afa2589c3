//! The one API error type: each case names an `ErrorCode`, whose table gives its HTTP status, and
//! answers with the JSON body `{"error": {"code", "message"}}`. Extractor rejections (bad JSON, wrong types, oversized bodies,
//! bad query strings) are mapped here too, and `json_errors` gives the same shape to errors produced
//! outside handlers (body limit, timeout, unknown route), so a client only ever parses one format.

use axum::extract::rejection::{JsonRejection, QueryRejection};
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::openapi::schema::{Object, ObjectBuilder, Type};

use crate::episode::{EpisodeError, ErrorCode};
use crate::metric_names;

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ErrorDetail {
    /// One of `ErrorCode::rest()`; a string in the schema, its list in the description.
    #[schema(schema_with = rest_code)]
    pub code: ErrorCode,
    pub message: String,
}

/// `error.code` in the OpenAPI document: a string, the codes listed from the table.
fn rest_code() -> Object {
    ObjectBuilder::new()
        .schema_type(Type::String)
        .description(Some(format!(
            "Stable, machine-readable: one of {}.",
            ErrorCode::listed(ErrorCode::rest())
        )))
        .build()
}

#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("{0}")]
    BadJson(String),
    #[error("{0}")]
    BadRequest(String),
    #[error("{0}")]
    Invalid(String),
    /// An episode's refusal under its own code (each is a 422).
    #[error("{message}")]
    Unprocessable { code: ErrorCode, message: String },
    #[error("request body is larger than the limit")]
    TooLarge,
    #[error("expected Content-Type: application/json")]
    UnsupportedMediaType,
    #[error("{0}")]
    Unauthorized(&'static str),
    #[error("this token does not grant access to this resource")]
    Forbidden,
    /// Forbidden, saying why.
    #[error("{0}")]
    Refused(String),
    #[error("{0}")]
    NotFound(String),
    #[error("{0}")]
    Conflict(String),
    #[error("{0}")]
    Unavailable(String),
    /// The episode cannot take this now (its feedback queue is full); try again shortly.
    #[error("{0}")]
    Busy(String),
    #[error("{message}")]
    TooManyRequests { message: String, retry_after_s: u64 },
    /// Another replica runs the episode: 307 to `url` (the same path and query there) when it is
    /// known, else 503.
    #[error("{message}")]
    Elsewhere { message: String, url: Option<String> },
    #[error("{0}")]
    Internal(String),
}

/// Marks a response as a redirect to another replica; `locate_redirects` adds the `Location`.
#[derive(Debug, Clone)]
struct RedirectTo(String);

impl ApiError {
    /// The code's status from `ErrorCode`'s table; `elsewhere` without a known address is 503.
    pub fn status(&self) -> StatusCode {
        if let ApiError::Elsewhere { url: None, .. } = self {
            return StatusCode::SERVICE_UNAVAILABLE;
        }
        let status = self.code().http_status().and_then(|s| StatusCode::from_u16(s).ok());
        status.unwrap_or(StatusCode::INTERNAL_SERVER_ERROR)
    }

    pub fn code(&self) -> ErrorCode {
        match self {
            ApiError::BadJson(_) => ErrorCode::BadJson,
            ApiError::BadRequest(_) => ErrorCode::BadRequest,
            ApiError::Invalid(_) => ErrorCode::Invalid,
            ApiError::Unprocessable { code, .. } => *code,
            ApiError::TooLarge => ErrorCode::TooLarge,
            ApiError::UnsupportedMediaType => ErrorCode::UnsupportedMediaType,
            ApiError::Unauthorized(_) => ErrorCode::Unauthorized,
            ApiError::Forbidden | ApiError::Refused(_) => ErrorCode::Forbidden,
            ApiError::NotFound(_) => ErrorCode::NotFound,
            ApiError::Conflict(_) => ErrorCode::EpisodeEnded,
            ApiError::Unavailable(_) => ErrorCode::Unavailable,
            ApiError::Busy(_) => ErrorCode::Busy,
            ApiError::TooManyRequests { .. } => ErrorCode::RateLimited,
            ApiError::Elsewhere { .. } => ErrorCode::Elsewhere,
            ApiError::Internal(_) => ErrorCode::Internal,
        }
    }
}

pub fn body(code: ErrorCode, message: impl Into<String>) -> ErrorBody {
    ErrorBody { error: ErrorDetail { code, message: message.into() } }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let message = match &self {
            ApiError::Internal(detail) => {
                tracing::error!(error = %detail, "internal error");
                INTERNAL_MESSAGE.to_string()
            }
            other => other.to_string(),
        };
        metrics::counter!(metric_names::HTTP_ERRORS, "code" => self.code().as_str()).increment(1);
        let status = self.status();
        let mut resp = (status, axum::Json(body(self.code(), message))).into_response();
        if let ApiError::TooManyRequests { retry_after_s, .. } = &self
            && let Ok(v) = header::HeaderValue::from_str(&retry_after_s.to_string())
        {
            resp.headers_mut().insert(header::RETRY_AFTER, v);
        }
        if let ApiError::Busy(_) = &self {
            // Busy is brief by nature (a queue, a handover, the active limit): a second is a fair wait.
            resp.headers_mut().insert(header::RETRY_AFTER, header::HeaderValue::from_static("1"));
        }
        if let ApiError::Elsewhere { url: Some(url), .. } = &self {
            resp.extensions_mut().insert(RedirectTo(url.trim_end_matches('/').to_string()));
        }
        if status == StatusCode::UNAUTHORIZED {
            resp.headers_mut().insert(header::WWW_AUTHENTICATE, header::HeaderValue::from_static("Bearer"));
        }
        resp
    }
}

pub use crate::episode::INTERNAL_MESSAGE;

/// Codes from `EpisodeError::code`, so REST and WebSocket name an error alike.
impl From<EpisodeError> for ApiError {
    fn from(e: EpisodeError) -> Self {
        match e {
            EpisodeError::NotFound(_) => ApiError::NotFound(e.to_string()),
            EpisodeError::Ended(_) => ApiError::Conflict(e.to_string()),
            EpisodeError::Invalid(_) => ApiError::Invalid(e.to_string()),
            EpisodeError::UnknownMethod(_)
            | EpisodeError::UnknownLlm { .. }
            | EpisodeError::Sentence(_)
            | EpisodeError::TimeWentBack { .. }
            | EpisodeError::HeadingRequired => {
                ApiError::Unprocessable { code: e.code(), message: e.to_string() }
            }
            EpisodeError::Busy(_) | EpisodeError::Moving(_) => ApiError::Busy(e.to_string()),
            EpisodeError::Forbidden => ApiError::Refused(e.to_string()),
            EpisodeError::ClientLimit(_) => {
                ApiError::TooManyRequests { message: e.to_string(), retry_after_s: 60 }
            }
            EpisodeError::RateLimited { retry_after_s } => ApiError::TooManyRequests {
                message: e.to_string(),
                retry_after_s: retry_after_s.ceil().clamp(1.0, 3600.0) as u64,
            },
            EpisodeError::Elsewhere { ref url, .. } => {
                ApiError::Elsewhere { url: url.clone(), message: e.to_string() }
            }
            EpisodeError::Store(_) | EpisodeError::Recording(_) => ApiError::Internal(e.to_string()),
        }
    }
}

impl From<JsonRejection> for ApiError {
    fn from(r: JsonRejection) -> Self {
        match r {
            JsonRejection::JsonSyntaxError(e) => ApiError::BadJson(e.body_text()),
            JsonRejection::JsonDataError(e) => ApiError::Invalid(e.body_text()),
            JsonRejection::MissingJsonContentType(_) => ApiError::UnsupportedMediaType,
            JsonRejection::BytesRejection(e) if e.status() == StatusCode::PAYLOAD_TOO_LARGE => {
                ApiError::TooLarge
            }
            other => ApiError::BadRequest(other.body_text()),
        }
    }
}

impl From<QueryRejection> for ApiError {
    fn from(r: QueryRejection) -> Self {
        ApiError::BadRequest(r.body_text())
    }
}

/// `axum::Json` whose rejections are `ApiError`s.
pub struct Json<T>(pub T);

impl<S: Send + Sync, T: serde::de::DeserializeOwned> FromRequest<S> for Json<T> {
    type Rejection = ApiError;
    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        let axum::Json(v) = axum::Json::<T>::from_request(req, state).await?;
        Ok(Json(v))
    }
}

/// `axum::extract::Query` whose rejections are `ApiError`s.
pub struct Query<T>(pub T);

impl<S: Send + Sync, T: serde::de::DeserializeOwned> FromRequestParts<S> for Query<T> {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut axum::http::request::Parts, state: &S) -> Result<Self, ApiError> {
        let axum::extract::Query(v) = axum::extract::Query::<T>::from_request_parts(parts, state).await?;
        Ok(Query(v))
    }
}

/// Completes a redirect to another replica: `Location` is that replica's base URL with this
/// request's path and query.
pub async fn locate_redirects(req: Request, next: axum::middleware::Next) -> Response {
    let target = req.uri().path_and_query().map(|pq| pq.as_str().to_string()).unwrap_or_default();
    let mut resp = next.run(req).await;
    if let Some(RedirectTo(base)) = resp.extensions_mut().remove::<RedirectTo>()
        && let Ok(v) = header::HeaderValue::from_str(&format!("{base}{target}"))
    {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    resp
}

/// Gives errors made outside the handlers (413 from the body limit, 408 from the timeout, 404 and
/// 405 from routing) the JSON error shape.
pub async fn json_errors(resp: Response) -> Response {
    let status = resp.status();
    let is_json = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return resp;
    }
    let code = match status {
        StatusCode::PAYLOAD_TOO_LARGE => ErrorCode::TooLarge,
        StatusCode::REQUEST_TIMEOUT => ErrorCode::Timeout,
        StatusCode::NOT_FOUND => ErrorCode::NotFound,
        StatusCode::METHOD_NOT_ALLOWED => ErrorCode::MethodNotAllowed,
        s if s.is_client_error() => ErrorCode::BadRequest,
        _ => ErrorCode::Internal,
    };
    let message = status.canonical_reason().unwrap_or("error").to_string();
    let (mut parts, _) = resp.into_parts();
    parts.headers.remove(header::CONTENT_LENGTH);
    parts.headers.insert(header::CONTENT_TYPE, header::HeaderValue::from_static("application/json"));
    let text = serde_json::to_string(&body(code, message)).unwrap_or_default();
    Response::from_parts(parts, axum::body::Body::from(text))
}
