//! REST (axum): JSON over HTTP, Server-Sent Events for progress, OpenAPI generated from these handlers.

pub mod error;
mod studies;
pub mod views;

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use axum::body::Bytes;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::middleware::Next;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use futures::{Stream, StreamExt};
use serde::Deserialize;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::api::auth::{Auth, KeyId};
use crate::domain::report::EvaluateReport;
use crate::domain::robot::Robot;
use crate::domain::robot::import::{ImportOptions, Imported};
use crate::domain::spec::JobSpec;
use crate::domain::task::Placement;
use crate::error::{ServiceError, parse_json};
use crate::jobs::{Caller, Cancelled, IdempotencyKey, JobService};
use crate::store::model::{JobStatus, StoredEvent};
use error::ErrorBody;
use views::{EventTicket, HealthBody, JobList, JobSummary, JobView, QueueView, RobotList, RobotSummary, SseEvent};

/// Default largest request body (`--max-body-bytes`).
pub const MAX_BODY_BYTES: usize = 4 * 1024 * 1024;

/// What the handlers share.
#[derive(Clone)]
pub struct AppState {
    pub jobs: JobService,
    /// False once shutdown has begun.
    pub serving: Arc<AtomicBool>,
    pub auth: Auth,
    /// Largest accepted request body.
    pub max_body_bytes: usize,
}

/// Paths that answer without an API key (probes of orchestrators and load balancers).
const OPEN_PATHS: [&str; 2] = ["/healthz", "/readyz"];

/// The job id of `GET /v1/jobs/{id}/events?ticket=…` and its ticket.
fn events_ticket(req: &axum::extract::Request) -> Option<(String, String)> {
    if req.method() != axum::http::Method::GET {
        return None;
    }
    let id = req.uri().path().strip_prefix("/v1/jobs/")?.strip_suffix("/events")?;
    if id.is_empty() || id.contains('/') {
        return None;
    }
    let Query(q) = Query::<std::collections::HashMap<String, String>>::try_from_uri(req.uri()).ok()?;
    Some((id.to_string(), q.get("ticket")?.clone()))
}

/// Every route but the probes needs a valid key (when the server has keys); the caller goes into the
/// request for the handlers and into the response for the access log.
async fn authenticate(State(auth): State<Auth>, mut req: axum::extract::Request, next: Next) -> Response {
    if OPEN_PATHS.contains(&req.uri().path()) {
        return next.run(req).await;
    }
    let header = req.headers().get(header::AUTHORIZATION).map(|v| v.as_bytes());
    let caller = match (header, events_ticket(&req)) {
        (None, Some((job, ticket))) => auth.ticket_caller(&ticket, &job).map(|c| (c, None)),
        _ => auth.identify(header),
    };
    match caller {
        Ok((c, key)) => {
            if let Some(key) = key {
                req.extensions_mut().insert(key);
            }
            req.extensions_mut().insert(c.clone());
            let mut resp = next.run(req).await;
            resp.extensions_mut().insert(c);
            resp
        }
        Err(e) => e.into_response(),
    }
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "taskplace",
        description = "Optimal task placement of a serial robot for manipulability and mechanical power: \
                       robots, one-placement evaluation, and optimisation jobs with live progress.",
        license(name = "MIT OR Apache-2.0")
    ),
    modifiers(&BearerScheme),
    security(("api_key" = [])),
    components(schemas(
        crate::domain::solve::IterationEvent,
        crate::domain::solve::KOptimum,
        crate::store::model::StatusChange,
        crate::store::model::EventKind
    )),
    tags(
        (name = "robots", description = "Built-in robot models"),
        (name = "evaluate", description = "One placement"),
        (name = "jobs", description = "Optimisation jobs"),
        (name = "studies", description = "Which robot: one task, several candidate robots, ranked"),
        (name = "ops", description = "Health, readiness and metrics")
    )
)]
struct ApiDoc;

/// The `api_key` security scheme: `Authorization: Bearer <key>` (required when the server has keys).
struct BearerScheme;

impl utoipa::Modify for BearerScheme {
    fn modify(&self, api: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let components = api.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "api_key",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some(
                        "An API key of the server's keys file (`--api-keys-file`); not needed when the server \
                         runs without one. `/healthz` and `/readyz` never need it.",
                    ))
                    .build(),
            ),
        );
    }
}

/// The REST router and its OpenAPI document. `/openapi.json` and `/docs` are added by the server.
pub fn router(state: AppState) -> (axum::Router, utoipa::openapi::OpenApi) {
    let (router, mut api) = OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(healthz))
        .routes(routes!(readyz))
        .routes(routes!(metrics))
        .routes(routes!(queue))
        .routes(routes!(list_robots))
        .routes(routes!(get_robot))
        .routes(routes!(import_robot))
        .routes(routes!(evaluate))
        .routes(routes!(submit_job, list_jobs))
        .routes(routes!(get_job, cancel_job))
        .routes(routes!(job_events))
        .routes(routes!(event_ticket))
        .routes(routes!(studies::submit_study, studies::list_studies))
        .routes(routes!(studies::get_study, studies::cancel_study))
        .routes(routes!(studies::study_events))
        .split_for_parts();
    api.info.version = env!("CARGO_PKG_VERSION").to_string();
    let auth = state.auth.clone();
    let router = router
        .layer(DefaultBodyLimit::max(state.max_body_bytes))
        .with_state(state)
        .layer(axum::middleware::from_fn_with_state(auth, authenticate));
    (router, api)
}

/// The answer to a known path with another method.
pub async fn method_not_allowed() -> ServiceError {
    ServiceError::MethodNotAllowed
}

/// A request body, or the reason it could not be read.
fn body_bytes(
    s: &AppState,
    body: Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Result<Bytes, ServiceError> {
    body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ServiceError::TooLarge {
                limit: s.max_body_bytes,
            }
        } else {
            ServiceError::Malformed {
                field: None,
                message: e.body_text(),
            }
        }
    })
}

/// A query string that does not fit the operation's parameters (a parameter given twice, say), as the
/// documented error body rather than axum's plain-text rejection.
fn query<T>(q: Result<Query<T>, QueryRejection>) -> Result<T, ServiceError> {
    q.map(|Query(v)| v).map_err(|e| ServiceError::Malformed {
        field: None,
        message: e.body_text(),
    })
}

/// A path parameter that cannot be read (not UTF-8 once percent-decoded), as the documented error body.
fn path_param(p: Result<Path<String>, PathRejection>) -> Result<String, ServiceError> {
    p.map(|Path(v)| v).map_err(|e| ServiceError::Malformed {
        field: None,
        message: e.body_text(),
    })
}

/// The answer to a path no route knows.
pub async fn not_found() -> ServiceError {
    ServiceError::NotFound {
        what: "route",
        id: "this path".into(),
    }
}

fn require_json(headers: &HeaderMap) -> Result<(), ServiceError> {
    let Some(ct) = headers.get(header::CONTENT_TYPE) else {
        return Ok(());
    };
    let ct = ct.to_str().unwrap_or("").to_ascii_lowercase();
    let essence = ct.split(';').next().unwrap_or("").trim();
    if essence == "application/json" || essence.ends_with("+json") {
        Ok(())
    } else {
        Err(ServiceError::UnsupportedMediaType {
            got: essence.to_string(),
            expected: "`application/json`",
        })
    }
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "ops", security(()), responses((status = 200, body = HealthBody)))]
async fn healthz() -> Json<HealthBody> {
    Json(HealthBody { status: "ok".into() })
}

/// Readiness: the store answers and the server is not shutting down.
#[utoipa::path(get, path = "/readyz", tag = "ops", security(()), responses(
    (status = 200, body = HealthBody),
    (status = 503, description = "The store is unreachable or the server is stopping", body = ErrorBody)
))]
async fn readyz(State(s): State<AppState>) -> Result<Json<HealthBody>, ServiceError> {
    if !s.serving.load(Ordering::Relaxed) {
        return Err(ServiceError::Unavailable("the server is shutting down".into()));
    }
    s.jobs.ready().await?;
    Ok(Json(HealthBody { status: "ready".into() }))
}

/// Prometheus metrics: jobs by state, queue depth, running jobs, evaluations, job durations.
#[utoipa::path(get, path = "/metrics", tag = "ops", responses(
    (status = 401, description = "No valid API key", body = ErrorBody),
    (status = 200, description = "Prometheus text exposition format", body = String, content_type = "text/plain"),
    (status = 503, body = ErrorBody)
))]
async fn metrics(State(s): State<AppState>) -> Result<Response, ServiceError> {
    let text = s.jobs.metrics_text().await?;
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], text).into_response())
}

/// The queue: jobs waiting and running, the server's capacity, and how many jobs ended how (the
/// `/metrics` gauges, as JSON).
#[utoipa::path(get, path = "/v1/queue", tag = "ops", responses(
    (status = 200, body = QueueView),
    (status = 401, description = "No valid API key", body = ErrorBody),
    (status = 503, body = ErrorBody)
))]
async fn queue(State(s): State<AppState>) -> Result<Json<QueueView>, ServiceError> {
    let c = s.jobs.counts().await?;
    let config = s.jobs.config();
    Ok(Json(QueueView {
        queued: c.queued,
        running: c.running,
        queue_capacity: config.queue_capacity,
        max_running: config.max_running as u64,
        succeeded: c.succeeded,
        failed: c.failed,
        cancelled: c.cancelled,
    }))
}

/// The built-in robots.
#[utoipa::path(get, path = "/v1/robots", tag = "robots", responses(
    (status = 200, body = RobotList),
    (status = 401, description = "No valid API key", body = ErrorBody)))]
async fn list_robots() -> Json<RobotList> {
    Json(RobotList {
        robots: Robot::builtins().iter().map(RobotSummary::from).collect(),
    })
}

/// One built-in robot's full model, as a job may give it inline.
#[utoipa::path(get, path = "/v1/robots/{name}", tag = "robots",
    params(("name" = String, Path, description = "Robot name, e.g. `puma560`")),
    responses(
        (status = 200, body = Robot),
        (status = 400, description = "The name is not UTF-8", body = ErrorBody),
        (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody)
    ))]
async fn get_robot(name: Result<Path<String>, PathRejection>) -> Result<Json<Robot>, ServiceError> {
    let name = path_param(name)?;
    Robot::builtin(&name)
        .map(Json)
        .map_err(|_| ServiceError::not_found("robot", name))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct ImportParams {
    /// The tip link; default the one leaf reached through the most movable joints.
    tip: Option<String>,
    /// The base link; default the root link.
    base: Option<String>,
    /// The robot's name; default the URDF's.
    name: Option<String>,
}

/// The body must be sent as XML.
fn require_xml(headers: &HeaderMap) -> Result<(), ServiceError> {
    let ct = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_ascii_lowercase();
    let essence = ct.split(';').next().unwrap_or("").trim().to_string();
    if essence == "application/xml" || essence == "text/xml" || essence.ends_with("+xml") {
        Ok(())
    } else {
        Err(ServiceError::UnsupportedMediaType {
            got: essence,
            expected: "`application/xml` or `text/xml`",
        })
    }
}

/// Import a URDF document (expanded: no xacro) as a robot model, which a job can carry inline as its
/// `robot`. Fixed joints and off-chain subtrees are merged into the links they hang from; the report
/// says what was merged, held and left out.
#[utoipa::path(post, path = "/v1/robots/import", tag = "robots", params(ImportParams),
    request_body(content = String, content_type = "application/xml",
        example = json!("<robot name=\"arm\"><link name=\"base\"/><link name=\"l1\"><inertial><mass value=\"1\"/>\
<inertia ixx=\"0.01\" iyy=\"0.01\" izz=\"0.01\" ixy=\"0\" ixz=\"0\" iyz=\"0\"/></inertial></link>\
<joint name=\"j1\" type=\"continuous\"><parent link=\"base\"/><child link=\"l1\"/><axis xyz=\"0 0 1\"/></joint></robot>")),
    responses(
        (status = 200, body = Imported),
        (status = 400, description = "The body is not UTF-8, or a malformed query string", body = ErrorBody),
        (status = 401, description = "No valid API key", body = ErrorBody),
        (status = 413, body = ErrorBody),
        (status = 415, description = "Not sent as application/xml or text/xml", body = ErrorBody),
        (status = 422, description = "Not a URDF that can be imported, naming the element", body = ErrorBody)
    ))]
async fn import_robot(
    State(s): State<AppState>,
    p: Result<Query<ImportParams>, QueryRejection>,
    headers: HeaderMap,
    body: Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Result<Json<Imported>, ServiceError> {
    let p = query(p)?;
    require_xml(&headers)?;
    let body = body_bytes(&s, body)?;
    let text = String::from_utf8(body.to_vec()).map_err(|e| ServiceError::Malformed {
        field: None,
        message: format!("the body is not UTF-8: {e}"),
    })?;
    let opts = ImportOptions {
        tip: p.tip,
        base: p.base,
        name: p.name,
        max_bytes: s.max_body_bytes,
        // No mesh files reach the service: meshes become fitted capsules, and the report says so.
        meshes: None,
    };
    Ok(Json(s.jobs.import_robot(text, opts).await?))
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct EvaluateParams {
    /// The placement `β,δx,δy,δz` (rad, m); default the job's initial placement.
    placement: Option<String>,
}

fn parse_placement(s: &str) -> Result<Placement, ServiceError> {
    let bad = |m: String| ServiceError::Invalid(crate::domain::SpecError::new("placement", m));
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| bad(format!("takes four numbers β,δx,δy,δz: {e}")))?;
    let a = <[f64; 4]>::try_from(v.as_slice())
        .map_err(|_| bad(format!("takes four numbers β,δx,δy,δz, got {}", v.len())))?;
    Ok(Placement::from(a))
}

/// Evaluate one placement of a job: the same output as `taskplace evaluate`. The body is the job document.
/// Evaluations run on threads of their own, never behind running jobs; beyond `--max-evaluates` at once
/// the answer is 429 with `Retry-After`.
#[utoipa::path(post, path = "/v1/evaluate", tag = "evaluate", params(EvaluateParams),
    request_body(content = JobSpec, content_type = "application/json",
        example = json!({"robot": "scara", "epsilon": 0.001, "k": [0.5], "optimizer": {"max_cycles": 1, "seed": 7},
        "task": {"samples": 9, "points": [[0, 0.4, 0, -0.3], [1, 0.4, -0.1, -0.3], [2, 0.2, -0.1, -0.3]]}})),
    responses(
        (status = 200, body = EvaluateReport),
        (status = 400, description = "Not JSON, or a malformed query string", body = ErrorBody),
        (status = 401, description = "No valid API key", body = ErrorBody),
        (status = 413, body = ErrorBody),
        (status = 415, body = ErrorBody),
        (status = 422, description = "Invalid document, naming the field, or a limit of this server", body = ErrorBody),
        (status = 429, description = "As many evaluations compute as this server allows at once (`busy`, \
            `--max-evaluates`)", body = ErrorBody,
            headers(("Retry-After" = u64, description = "Seconds to wait")))
    ))]
async fn evaluate(
    State(s): State<AppState>,
    p: Result<Query<EvaluateParams>, QueryRejection>,
    headers: HeaderMap,
    body: Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Result<Json<EvaluateReport>, ServiceError> {
    let p = query(p)?;
    require_json(&headers)?;
    let body = body_bytes(&s, body)?;
    let spec: JobSpec = parse_json(&body)?;
    let placement = p.placement.as_deref().map(parse_placement).transpose()?;
    Ok(Json(s.jobs.evaluate(spec, placement).await?))
}

/// Submit an optimisation job. It is stored as `queued` before the answer. With an `Idempotency-Key`, a
/// retried submission (same key, same document, same API key) answers 200 with the job the first one
/// created, instead of creating another.
#[utoipa::path(post, path = "/v1/jobs", tag = "jobs",
    params(("Idempotency-Key" = Option<String>, Header,
        description = "1 to 255 printable ASCII characters (a UUID); makes retrying the submission safe")),
    request_body(content = JobSpec, content_type = "application/json",
        example = json!({"robot": "scara", "epsilon": 0.001, "k": [0.5], "optimizer": {"max_cycles": 1, "seed": 7},
        "task": {"samples": 9, "points": [[0, 0.4, 0, -0.3], [1, 0.4, -0.1, -0.3], [2, 0.2, -0.1, -0.3]]}})),
    responses(
        (status = 202, description = "Accepted and queued", body = JobView,
            headers(("Location" = String, description = "URL of the job")),
            links(
                ("GetJob" = (operation_id = "get_job", parameters(("id" = "$response.body#/id")))),
                ("CancelJob" = (operation_id = "cancel_job", parameters(("id" = "$response.body#/id")))),
                ("JobEvents" = (operation_id = "job_events", parameters(("id" = "$response.body#/id"))))
            )),
        (status = 200, description = "Submitted before with this Idempotency-Key: the job it created", body = JobView,
            headers(("Location" = String, description = "URL of the job"),
                ("Idempotent-Replayed" = String, description = "`true`"))),
        (status = 400, description = "Not JSON", body = ErrorBody),
        (status = 401, description = "No valid API key", body = ErrorBody),
        (status = 413, body = ErrorBody),
        (status = 415, body = ErrorBody),
        (status = 422, description = "Invalid job, naming the field; a limit of this server (`limit_exceeded`); \
            an Idempotency-Key reused with another document", body = ErrorBody),
        (status = 429, description = "The queue is full (`queue_full`), or this API key has its most jobs \
            queued (`quota_exceeded`)", body = ErrorBody,
            headers(("Retry-After" = u64, description = "Seconds to wait"))),
        (status = 503, body = ErrorBody)
    ))]
async fn submit_job(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    headers: HeaderMap,
    body: Result<Bytes, axum::extract::rejection::BytesRejection>,
) -> Result<Response, ServiceError> {
    require_json(&headers)?;
    let key = match headers.get("idempotency-key") {
        Some(v) => Some(IdempotencyKey::parse("Idempotency-Key", v.to_str().unwrap_or("\u{0}"))?),
        None => None,
    };
    let body = body_bytes(&s, body)?;
    let spec: JobSpec = parse_json(&body)?;
    let sub = s.jobs.submit(&caller, spec, key).await?;
    let location = format!("/v1/jobs/{}", sub.job.id);
    let view = Json(JobView::from(sub.job));
    Ok(if sub.replayed {
        (
            StatusCode::OK,
            [
                (header::LOCATION, location),
                (header::HeaderName::from_static("idempotent-replayed"), "true".into()),
            ],
            view,
        )
            .into_response()
    } else {
        (StatusCode::ACCEPTED, [(header::LOCATION, location)], view).into_response()
    })
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct ListParams {
    /// Only jobs with this status: `queued`, `running`, `succeeded`, `failed` or `cancelled`.
    #[param(value_type = Option<JobStatus>)]
    status: Option<String>,
    /// `next_cursor` of the previous page.
    cursor: Option<String>,
    /// Jobs per page, 1 to 200 (default 50).
    #[param(value_type = Option<u32>, minimum = 1, maximum = 200)]
    limit: Option<String>,
}

/// Jobs, newest first, a page at a time.
#[utoipa::path(get, path = "/v1/jobs", tag = "jobs", params(ListParams),
    responses(
        (status = 200, body = JobList),
        (status = 400, description = "A malformed query string", body = ErrorBody),
        (status = 401, body = ErrorBody),
        (status = 422, description = "An invalid parameter, naming it", body = ErrorBody),
        (status = 503, body = ErrorBody)
    ))]
async fn list_jobs(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    p: Result<Query<ListParams>, QueryRejection>,
) -> Result<Json<JobList>, ServiceError> {
    let p = query(p)?;
    let invalid = |f: &str, m: String| ServiceError::Invalid(crate::domain::SpecError::new(f, m));
    let status = p
        .status
        .as_deref()
        .map(|v| JobStatus::parse(v).ok_or_else(|| invalid("status", format!("unknown status `{v}`"))))
        .transpose()?;
    let (cursor, limit) = page(p.cursor.as_deref(), p.limit.as_deref())?;
    let (jobs, next) = s.jobs.list(&caller, status, cursor, limit).await?;
    Ok(Json(JobList {
        jobs: jobs.into_iter().map(JobSummary::from).collect(),
        next_cursor: next.map(|c| c.to_string()),
    }))
}

/// A list's `cursor` and `limit` query parameters, checked (50 a page by default).
fn page(cursor: Option<&str>, limit: Option<&str>) -> Result<(Option<i64>, u32), ServiceError> {
    let invalid = |f: &str, m: String| ServiceError::Invalid(crate::domain::SpecError::new(f, m));
    let cursor = cursor
        .map(|v| {
            v.parse::<i64>()
                .map_err(|_| invalid("cursor", format!("`{v}` is not a cursor of this list")))
        })
        .transpose()?;
    let limit = match limit {
        None => 50,
        Some(v) => match v.parse::<u32>() {
            Ok(n) if (1..=crate::jobs::MAX_PAGE).contains(&n) => n,
            _ => {
                return Err(invalid(
                    "limit",
                    format!("must be an integer from 1 to {}", crate::jobs::MAX_PAGE),
                ));
            }
        },
    };
    Ok((cursor, limit))
}

/// One job: its document, status, progress, and its result or failure once finished.
#[utoipa::path(get, path = "/v1/jobs/{id}", tag = "jobs", params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, body = JobView),
        (status = 400, description = "The id is not UTF-8", body = ErrorBody),
        (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 503, body = ErrorBody)
    ))]
async fn get_job(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    id: Result<Path<String>, PathRejection>,
) -> Result<Json<JobView>, ServiceError> {
    let id = path_param(id)?;
    Ok(Json(s.jobs.get(&caller, &id).await?.into()))
}

/// Cancel a job. Idempotent: a cancelled job stays cancelled (200); a running one is stopped promptly (202).
#[utoipa::path(delete, path = "/v1/jobs/{id}", tag = "jobs", params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "Cancelled", body = JobView),
        (status = 202, description = "Running; cancellation requested", body = JobView),
        (status = 400, description = "The id is not UTF-8", body = ErrorBody),
        (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 409, description = "Already succeeded or failed", body = ErrorBody),
        (status = 503, body = ErrorBody)
    ))]
async fn cancel_job(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    id: Result<Path<String>, PathRejection>,
) -> Result<Response, ServiceError> {
    let id = path_param(id)?;
    Ok(match s.jobs.cancel(&caller, &id).await? {
        Cancelled::Done(r) => (StatusCode::OK, Json(JobView::from(r))).into_response(),
        Cancelled::Requested(r) => (StatusCode::ACCEPTED, Json(JobView::from(r))).into_response(),
    })
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct EventsParams {
    /// Start after this event id (like the `Last-Event-ID` header, which wins when both are given).
    #[param(value_type = Option<u64>)]
    after: Option<String>,
    /// An event-stream ticket (`POST /v1/jobs/{id}/events/ticket`), for clients that cannot send an
    /// `Authorization` header, such as a browser's EventSource.
    // Declared for the OpenAPI document; the authentication middleware reads it, before the handler.
    #[allow(dead_code)]
    ticket: Option<String>,
}

/// Server-Sent Events of a job: `iteration` (accepted steps of the minimisation and tunneling phases, at
/// most about 20 a second per job, and every tunneling cycle's end, marked `cycle_end`), `k_done` (one per
/// finished k) and `status`. Every event has an `id` (its sequence number); a late subscriber first gets the events so far;
/// `Last-Event-ID` resumes; the stream ends after the terminal status.
#[utoipa::path(get, path = "/v1/jobs/{id}/events", tag = "jobs",
    params(("id" = String, Path, description = "Job id"), EventsParams,
        ("Last-Event-ID" = Option<u64>, Header, description = "Resume after this event id")),
    responses(
        (status = 200, description = "An event stream; each `data` is the JSON of an IterationEvent, a KOptimum \
            or a StatusChange, as the event name says", content_type = "text/event-stream", body = SseEvent),
        (status = 400, description = "The id is not UTF-8, or a malformed query string", body = ErrorBody),
        (status = 401, description = "No valid API key or ticket", body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 422, description = "`Last-Event-ID` or `after` is not an event id", body = ErrorBody),
        (status = 503, body = ErrorBody)
    ))]
async fn job_events(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    id: Result<Path<String>, PathRejection>,
    p: Result<Query<EventsParams>, QueryRejection>,
    headers: HeaderMap,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ServiceError> {
    let id = path_param(id)?;
    let p = query(p)?;
    let event_id = |field: &str, v: Option<&str>| {
        v.and_then(|v| v.trim().parse::<u64>().ok()).ok_or_else(|| {
            ServiceError::Invalid(crate::domain::SpecError::new(
                field,
                "must be the id of an earlier event (a non-negative integer)",
            ))
        })
    };
    let after = match (headers.get("last-event-id"), p.after.as_deref()) {
        (Some(v), _) => event_id("Last-Event-ID", v.to_str().ok())?,
        (None, Some(v)) => event_id("after", Some(v))?,
        (None, None) => 0,
    };
    let events = s.jobs.events(&caller, &id, after).await?;
    let stream = events.map(|r| {
        Ok(match r {
            Ok(ev) => sse_event(&ev),
            Err(e) => Event::default()
                .event("error")
                .data(serde_json::to_string(&error::body_of(&e)).unwrap_or_default()),
        })
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

/// A ticket that opens this job's event stream for five minutes (`--ticket-ttl`) without an `Authorization` header:
/// `new EventSource(url)` with the answer's `events_url`. It is bound to the job and to the API key that
/// asked for it (removing that key revokes it; removing another key of the same name does not), it only
/// reads, and it is never logged.
#[utoipa::path(post, path = "/v1/jobs/{id}/events/ticket", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 201, body = EventTicket),
        (status = 400, description = "The id is not UTF-8", body = ErrorBody),
        (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 503, body = ErrorBody)
    ))]
async fn event_ticket(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    key: Option<Extension<KeyId>>,
    id: Result<Path<String>, PathRejection>,
) -> Result<Response, ServiceError> {
    let id = path_param(id)?;
    s.jobs.get(&caller, &id).await?;
    let (ticket, expires) = match (&s.auth, key) {
        (Auth::Keys(keys), Some(Extension(key))) => keys
            .ticket(&key, &id)
            .ok_or_else(|| ServiceError::Unauthenticated("the API key was removed".into()))?,
        (Auth::Keys(_), None) => {
            return Err(ServiceError::Unauthenticated(
                "a ticket is asked for with an API key".into(),
            ));
        }
        // Without keys the stream is open; the ticket is accepted and ignored.
        (Auth::Open, _) => ("open".to_string(), 0),
    };
    let body = EventTicket {
        events_url: format!("/v1/jobs/{id}/events?ticket={ticket}"),
        ticket,
        expires_at: (expires > 0).then(|| {
            humantime::format_rfc3339(std::time::UNIX_EPOCH + std::time::Duration::from_secs(expires)).to_string()
        }),
    };
    Ok((StatusCode::CREATED, Json(body)).into_response())
}

fn sse_event(ev: &StoredEvent) -> Event {
    Event::default()
        .id(ev.seq.to_string())
        .event(ev.kind.as_str())
        .data(ev.data.to_string())
}
