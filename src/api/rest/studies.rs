//! `/v1/studies`: comparison studies over REST, thin over [`JobService`]'s study methods.

use axum::body::Bytes;
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use futures::{Stream, StreamExt};
use serde::{Deserialize, Serialize};
use std::convert::Infallible;
use utoipa::ToSchema;

use super::error::ErrorBody;
use super::views::SseEvent;
use super::{AppState, body_bytes, page, path_param, query, require_json};
use crate::domain::study::{StudyResult, StudySpec};
use crate::error::{ServiceError, parse_json};
use crate::jobs::study::{Study, StudyEvent, StudyStatus};
use crate::jobs::{Caller, IdempotencyKey};
use crate::store::model::{JobProgress, JobStatus};

/// A study: its document, where it stands, each candidate's job, and its ranking once it has succeeded.
#[derive(Debug, Serialize, ToSchema)]
pub struct StudyView {
    pub id: String,
    pub status: StudyStatus,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// The study document as accepted.
    pub spec: StudySpec,
    /// A cancellation was asked for.
    pub cancel_requested: bool,
    /// In the document's order.
    pub candidates: Vec<CandidateView>,
    /// The ranking, for `succeeded`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result: Option<StudyResult>,
}

/// One candidate's job as the study shows it (`GET /v1/jobs/{job}` has the whole job, its events its
/// progress live).
#[derive(Debug, Serialize, ToSchema)]
pub struct CandidateView {
    pub candidate: usize,
    pub robot: String,
    pub job: String,
    pub status: JobStatus,
    pub progress: JobProgress,
}

impl From<Study> for StudyView {
    fn from(s: Study) -> Self {
        let candidates = s
            .record
            .jobs
            .into_iter()
            .zip(&s.spec.candidates)
            .enumerate()
            .map(|(i, (j, c))| CandidateView {
                candidate: i,
                robot: c.robot_name(),
                job: j.id,
                status: j.status,
                progress: j.progress,
            })
            .collect();
        StudyView {
            id: s.record.id,
            status: s.status,
            created_at: s.record.created_at,
            cancel_requested: s.record.cancel_requested,
            spec: s.spec,
            candidates,
            result: s.result,
        }
    }
}

/// A study in a list: where it stands and its robots.
#[derive(Debug, Serialize, ToSchema)]
pub struct StudySummary {
    pub id: String,
    pub status: StudyStatus,
    pub created_at: String,
    pub robots: Vec<String>,
}

/// One page of studies, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct StudyList {
    pub studies: Vec<StudySummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub next_cursor: Option<String>,
}

/// Submit a comparison study: one job document and the candidate robots. Each candidate becomes a job
/// (queued before the answer), placed by the full method; once all have ended the study ranks them by
/// figures that compare across robots (docs/jobs.md, "Which robot").
#[utoipa::path(post, path = "/v1/studies", tag = "studies",
    params(("Idempotency-Key" = Option<String>, Header,
        description = "1 to 255 printable ASCII characters (a UUID); makes retrying the submission safe")),
    request_body(content = StudySpec, content_type = "application/json",
        example = json!({"job": {"epsilon": 0.001, "k": [0.5], "optimizer": {"max_cycles": 2, "seed": 7},
        "task": {"samples": 9, "points": [[0, 0.4, 0, 0.3], [1, 0.4, -0.1, 0.3], [2, 0.3, -0.1, 0.3]]}},
        "candidates": [{"robot": "ur5e"}, {"robot": "ur10e", "mount": "ceiling"}], "rank_by": "energy"})),
    responses(
        (status = 202, description = "Accepted; its jobs are queued", body = StudyView,
            headers(("Location" = String, description = "URL of the study")),
            links(
                ("GetStudy" = (operation_id = "get_study", parameters(("id" = "$response.body#/id")))),
                ("CancelStudy" = (operation_id = "cancel_study", parameters(("id" = "$response.body#/id"))))
            )),
        (status = 200, description = "Submitted before with this Idempotency-Key: the study it created", body = StudyView,
            headers(("Location" = String, description = "URL of the study"))),
        (status = 400, description = "Not JSON", body = ErrorBody),
        (status = 401, description = "No valid API key", body = ErrorBody),
        (status = 413, body = ErrorBody),
        (status = 415, body = ErrorBody),
        (status = 422, description = "Invalid study, naming the field (`candidates[1].robot`, `job.task…`); a \
            limit of this server", body = ErrorBody),
        (status = 429, description = "The queue has no room for its jobs", body = ErrorBody,
            headers(("Retry-After" = u64, description = "Seconds to wait"))),
        (status = 503, body = ErrorBody)
    ))]
pub(super) async fn submit_study(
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
    let spec: StudySpec = parse_json(&body)?;
    let (study, replayed) = s.jobs.submit_study(&caller, spec, key).await?;
    let location = format!("/v1/studies/{}", study.record.id);
    let status = if replayed { StatusCode::OK } else { StatusCode::ACCEPTED };
    Ok((status, [(header::LOCATION, location)], Json(StudyView::from(study))).into_response())
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct StudyListParams {
    /// `next_cursor` of the previous page.
    cursor: Option<String>,
    /// Studies per page, 1 to 200 (default 50).
    #[param(value_type = Option<u32>, minimum = 1, maximum = 200)]
    limit: Option<String>,
}

/// Studies, newest first, a page at a time.
#[utoipa::path(get, path = "/v1/studies", tag = "studies", params(StudyListParams),
    responses(
        (status = 200, body = StudyList),
        (status = 400, description = "A malformed query string", body = ErrorBody),
        (status = 401, body = ErrorBody),
        (status = 422, description = "An invalid parameter, naming it", body = ErrorBody),
        (status = 503, body = ErrorBody)
    ))]
pub(super) async fn list_studies(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    p: Result<Query<StudyListParams>, QueryRejection>,
) -> Result<Json<StudyList>, ServiceError> {
    let p = query(p)?;
    let (cursor, limit) = page(p.cursor.as_deref(), p.limit.as_deref())?;
    let (studies, next) = s.jobs.list_studies(&caller, cursor, limit).await?;
    Ok(Json(StudyList {
        studies: studies
            .into_iter()
            .map(|st| StudySummary {
                robots: st.spec.candidates.iter().map(|c| c.robot_name()).collect(),
                id: st.record.id,
                status: st.status,
                created_at: st.record.created_at,
            })
            .collect(),
        next_cursor: next.map(|c| c.to_string()),
    }))
}

/// One study: its candidates' jobs and, once every one has ended, the ranking.
#[utoipa::path(get, path = "/v1/studies/{id}", tag = "studies", params(("id" = String, Path, description = "Study id")),
    responses(
        (status = 200, body = StudyView),
        (status = 400, description = "The id is not UTF-8", body = ErrorBody),
        (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 503, body = ErrorBody)
    ))]
pub(super) async fn get_study(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    id: Result<Path<String>, PathRejection>,
) -> Result<Json<StudyView>, ServiceError> {
    let id = path_param(id)?;
    Ok(Json(s.jobs.get_study(&caller, &id).await?.into()))
}

/// Cancel a study: each of its jobs that has not ended. Idempotent.
#[utoipa::path(delete, path = "/v1/studies/{id}", tag = "studies", params(("id" = String, Path, description = "Study id")),
    responses(
        (status = 200, description = "Cancellation recorded; its jobs are cancelled or stopping", body = StudyView),
        (status = 400, description = "The id is not UTF-8", body = ErrorBody),
        (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 409, description = "Already succeeded", body = ErrorBody),
        (status = 503, body = ErrorBody)
    ))]
pub(super) async fn cancel_study(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    id: Result<Path<String>, PathRejection>,
) -> Result<Json<StudyView>, ServiceError> {
    let id = path_param(id)?;
    Ok(Json(s.jobs.cancel_study(&caller, &id).await?.into()))
}

/// Server-Sent Events of a study: each candidate's job events (`iteration`, `k_done`, `status`; `data` is
/// `{"candidate", "job", "data"}` with the job's own event data), each job's in its order, then `study`
/// (`data` is the StudyView, with its ranking) once every job has ended, and the stream ends. Each event's
/// `id` is the last sequence number seen of every candidate's job, comma-separated: `Last-Event-ID`
/// resumes from there.
#[utoipa::path(get, path = "/v1/studies/{id}/events", tag = "studies",
    params(("id" = String, Path, description = "Study id"),
        ("Last-Event-ID" = Option<String>, Header, description = "Resume after these positions (`3,0,12`)")),
    responses(
        (status = 200, description = "An event stream", content_type = "text/event-stream", body = SseEvent),
        (status = 400, description = "The id is not UTF-8", body = ErrorBody),
        (status = 401, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 422, description = "`Last-Event-ID` is not an id of this stream", body = ErrorBody),
        (status = 503, body = ErrorBody)
    ))]
pub(super) async fn study_events(
    State(s): State<AppState>,
    Extension(caller): Extension<Caller>,
    id: Result<Path<String>, PathRejection>,
    headers: HeaderMap,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ServiceError> {
    let id = path_param(id)?;
    let after: Vec<u64> = match headers.get("last-event-id") {
        None => Vec::new(),
        Some(v) => v
            .to_str()
            .ok()
            .and_then(|v| {
                v.split(',')
                    .map(|p| p.trim().parse::<u64>().ok())
                    .collect::<Option<Vec<_>>>()
            })
            .ok_or_else(|| {
                ServiceError::Invalid(crate::domain::SpecError::new(
                    "Last-Event-ID",
                    "must be the id of an earlier event of this stream (sequence numbers, comma-separated)",
                ))
            })?,
    };
    let mut seen = after.clone();
    let events = s.jobs.study_events(&caller, &id, &after).await?;
    let stream = events.map(move |r| {
        Ok(match r {
            Ok(StudyEvent::Job { candidate, event }) => {
                if seen.len() <= candidate {
                    seen.resize(candidate + 1, 0);
                }
                seen[candidate] = event.seq;
                let data = serde_json::json!({"candidate": candidate, "job": event.job_id, "data": event.data});
                Event::default()
                    .id(seen.iter().map(u64::to_string).collect::<Vec<_>>().join(","))
                    .event(event.kind.as_str())
                    .data(data.to_string())
            }
            Ok(StudyEvent::Ended(study)) => Event::default()
                .event("study")
                .data(serde_json::to_string(&StudyView::from(*study)).unwrap_or_default()),
            Err(e) => Event::default()
                .event("error")
                .data(serde_json::to_string(&super::error::body_of(&e)).unwrap_or_default()),
        })
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}
