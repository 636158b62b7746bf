//! The server: REST and gRPC on one port over one job service and one store. Tests start it on an
//! ephemeral port with [`Server::bind`]; `taskplace serve` runs it until a signal.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use thiserror::Error;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tonic_health::ServingStatus;
use tonic_health::server::HealthReporter;
use utoipa_swagger_ui::SwaggerUi;

use crate::api::auth::{ApiKeys, Auth, KeysFileError};
use crate::api::grpc::{TaskplaceService, pb};
use crate::api::rest::{self, AppState};
use crate::jobs::{Caller, JobService, JobsConfig};
use crate::store::{Store, StoreOptions};

/// The default store: an SQLite file under `./data/`, created with its folder on first start.
pub const DEFAULT_DATABASE_URL: &str = "sqlite://data/taskplace.db";

/// How long a graceful shutdown waits for open connections to finish their responses. A client that
/// stopped reading an event stream never lets its response finish (the socket buffers stay full), and
/// would otherwise hold the shutdown forever. Connections still open then are left to the runtime, which
/// closes them when the process exits.
pub const DRAIN_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub addr: SocketAddr,
    /// `sqlite://PATH` (the file is created if missing) or `postgres://…` (shared by replicas).
    pub database_url: String,
    pub store: StoreOptions,
    pub jobs: JobsConfig,
    /// The API keys file; `None` serves without keys (every caller sees every job).
    pub api_keys_file: Option<std::path::PathBuf>,
    /// How long an event-stream ticket opens streams (whole seconds, at least one).
    pub ticket_ttl: std::time::Duration,
    /// Origins browsers may call from (`https://planner.example.com`, or `*`); empty: no CORS headers.
    pub cors_origins: Vec<String>,
    /// Largest request body (REST) or message (gRPC), in bytes.
    pub max_body_bytes: usize,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            database_url: DEFAULT_DATABASE_URL.into(),
            store: StoreOptions::default(),
            jobs: JobsConfig::default(),
            api_keys_file: None,
            ticket_ttl: crate::api::auth::TICKET_TTL,
            cors_origins: Vec::new(),
            max_body_bytes: rest::MAX_BODY_BYTES,
        }
    }
}

#[derive(Debug, Error)]
pub enum ServerError {
    #[error("store: {0}")]
    Store(#[from] crate::store::StoreError),
    #[error("{0}")]
    Service(#[from] crate::error::ServiceError),
    #[error("listening on {addr}: {source}")]
    Bind { addr: SocketAddr, source: std::io::Error },
    #[error("gRPC reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    #[error("serving: {0}")]
    Serve(std::io::Error),
    #[error("{0}")]
    Keys(#[from] KeysFileError),
    #[error("configuration: {0}")]
    Config(String),
}

/// The CORS layer for the configured origins.
fn cors(origins: &[String]) -> Result<tower_http::cors::CorsLayer, ServerError> {
    use axum::http::{HeaderName, HeaderValue, Method, header};
    use tower_http::cors::{AllowOrigin, CorsLayer};
    let allow = if origins.iter().any(|o| o == "*") {
        AllowOrigin::any()
    } else {
        let list = origins
            .iter()
            .map(|o| {
                HeaderValue::from_str(o.trim_end_matches('/'))
                    .map_err(|_| ServerError::Config(format!("--cors-origins: `{o}` is not a valid origin")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        AllowOrigin::list(list)
    };
    Ok(CorsLayer::new()
        .allow_origin(allow)
        .allow_methods([Method::GET, Method::POST, Method::DELETE])
        .allow_headers([
            header::AUTHORIZATION,
            header::CONTENT_TYPE,
            HeaderName::from_static("idempotency-key"),
            HeaderName::from_static("last-event-id"),
        ])
        .expose_headers([
            header::LOCATION,
            header::RETRY_AFTER,
            HeaderName::from_static("idempotent-replayed"),
        ])
        .max_age(std::time::Duration::from_secs(600)))
}

/// One line per request: method, path (never the query, which may hold an event-stream ticket), status,
/// milliseconds, and the API key's name (never the key).
async fn access_log(req: axum::extract::Request, next: axum::middleware::Next) -> axum::response::Response {
    let method = req.method().clone();
    let path = req.uri().path().to_string();
    let start = std::time::Instant::now();
    let resp = next.run(req).await;
    let caller = match resp.extensions().get::<Caller>() {
        Some(Caller::Key(name)) => name.as_str(),
        _ => "-",
    };
    tracing::info!(target: "taskplace::access", %method, %path, status = resp.status().as_u16(),
        ms = start.elapsed().as_secs_f64() * 1e3, key = %caller);
    resp
}

/// A database URL for the log: a password in it is replaced by `***`.
fn redacted(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(scheme), Some(at)) if at > scheme => {
            let creds = &url[scheme + 3..at];
            match creds.split_once(':') {
                Some((user, _)) => format!("{}{user}:***{}", &url[..scheme + 3], &url[at..]),
                None => url.to_string(),
            }
        }
        _ => url.to_string(),
    }
}

/// A running server.
pub struct Server {
    local_addr: SocketAddr,
    token: CancellationToken,
    serving: Arc<AtomicBool>,
    health: HealthReporter,
    jobs: JobService,
    store: Arc<dyn Store>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl Server {
    /// Open the store (running migrations), recover interrupted jobs, and start serving.
    pub async fn bind(config: ServerConfig) -> Result<Server, ServerError> {
        config.jobs.limits.validate().map_err(ServerError::Config)?;
        if config.max_body_bytes < 1024 {
            return Err(ServerError::Config("--max-body-bytes must be at least 1024".into()));
        }
        let cors = (!config.cors_origins.is_empty())
            .then(|| cors(&config.cors_origins))
            .transpose()?;
        let token = CancellationToken::new();
        let auth = match &config.api_keys_file {
            None => Auth::Open,
            Some(path) => {
                let keys = Arc::new(ApiKeys::load(path)?.with_ticket_ttl(config.ticket_ttl));
                tracing::info!(keys = ?keys.keys().names(), file = %path.display(), "API keys loaded");
                tokio::spawn(keys.clone().watch(token.clone()));
                Auth::Keys(keys)
            }
        };
        let store = crate::store::connect(&config.database_url, config.store).await?;
        let replica = config.jobs.replica_id.clone();
        let jobs = JobService::start(store.clone(), config.jobs, token.clone()).await?;
        let serving = Arc::new(AtomicBool::new(true));

        let (rest_router, api) = rest::router(AppState {
            jobs: jobs.clone(),
            serving: serving.clone(),
            auth: auth.clone(),
            max_body_bytes: config.max_body_bytes,
        });

        let health = HealthReporter::new();
        let health_service = crate::api::grpc::health::StoppingHealth::server(health.clone(), token.clone());
        health
            .set_serving::<pb::taskplace_server::TaskplaceServer<TaskplaceService>>()
            .await;
        health.set_service_status("", ServingStatus::Serving).await;
        let reflection = || {
            tonic_reflection::server::Builder::configure()
                .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
                .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        };
        let grpc = tonic::service::Routes::new(TaskplaceService::server(jobs.clone(), auth, config.max_body_bytes))
            .add_service(health_service)
            .add_service(reflection().build_v1()?)
            .add_service(reflection().build_v1alpha()?)
            .into_axum_router();

        let app = rest_router
            .merge(SwaggerUi::new("/docs").url("/openapi.json", api))
            .merge(crate::api::console::router())
            .merge(grpc)
            .fallback(rest::not_found)
            .method_not_allowed_fallback(rest::method_not_allowed)
            .layer(axum::middleware::from_fn(access_log));
        let app = match cors {
            Some(c) => app.layer(c),
            None => app,
        };

        let listener = TcpListener::bind(config.addr)
            .await
            .map_err(|source| ServerError::Bind {
                addr: config.addr,
                source,
            })?;
        let local_addr = listener.local_addr().map_err(ServerError::Serve)?;
        // Without TCP_NODELAY, an event written while the previous one waits for its ACK is held back
        // by Nagle's algorithm until the client's delayed ACK (40 ms on Linux): every live event of a
        // stream, and the answer after it, would be that late.
        let listener = axum::serve::ListenerExt::tap_io(listener, |tcp| {
            if let Err(e) = tcp.set_nodelay(true) {
                tracing::warn!(error = %e, "cannot set TCP_NODELAY on a connection");
            }
        });
        let t = token.clone();
        let task = tokio::spawn(async move {
            axum::serve(listener, app)
                .with_graceful_shutdown(t.cancelled_owned())
                .await
        });
        tracing::info!(%local_addr, database = %redacted(&config.database_url), replica = %replica,
            "taskplace serving REST and gRPC");
        Ok(Server {
            local_addr,
            token,
            serving,
            health,
            jobs,
            store,
            task,
        })
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The job service behind the transports.
    pub fn jobs(&self) -> &JobService {
        &self.jobs
    }

    /// Graceful shutdown: readiness and gRPC health go NOT_SERVING, the listener stops accepting, open
    /// event streams end (connections still busy after [`DRAIN_TIMEOUT`] are no longer waited for), running
    /// jobs are stopped and put back in the queue (they resume on the next start), and the store is closed.
    pub async fn shutdown(self) -> Result<(), ServerError> {
        self.serving.store(false, Ordering::Relaxed);
        self.health
            .set_not_serving::<pb::taskplace_server::TaskplaceServer<TaskplaceService>>()
            .await;
        self.health.set_service_status("", ServingStatus::NotServing).await;
        self.token.cancel();
        let mut task = self.task;
        let served = match tokio::time::timeout(DRAIN_TIMEOUT, &mut task).await {
            Ok(served) => served,
            Err(_) => {
                tracing::warn!(
                    "connections still busy {DRAIN_TIMEOUT:?} after the shutdown began; not waiting for them"
                );
                task.abort();
                Ok(Ok(()))
            }
        };
        self.jobs.wait_stopped().await;
        self.store.close().await;
        tracing::info!("taskplace stopped");
        match served {
            Ok(r) => r.map_err(ServerError::Serve),
            Err(e) => Err(ServerError::Serve(std::io::Error::other(e))),
        }
    }

    /// Serve until `signal` completes, then shut down gracefully.
    pub async fn run_until(self, signal: impl std::future::Future<Output = ()>) -> Result<(), ServerError> {
        signal.await;
        self.shutdown().await
    }
}

/// SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
    tracing::info!("shutdown signal received");
}

/// `GET /readyz` over a plain TCP connection (for a container health check without curl).
pub async fn healthcheck(addr: &str) -> Result<(), String> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let fut = async {
        let mut s = tokio::net::TcpStream::connect(addr)
            .await
            .map_err(|e| format!("connecting to {addr}: {e}"))?;
        let req = format!("GET /readyz HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
        s.write_all(req.as_bytes()).await.map_err(|e| e.to_string())?;
        let mut buf = Vec::new();
        s.read_to_end(&mut buf).await.map_err(|e| e.to_string())?;
        let text = String::from_utf8_lossy(&buf);
        let status = text.lines().next().unwrap_or("").to_string();
        if status.split_whitespace().nth(1) == Some("200") {
            Ok(())
        } else {
            Err(format!("not ready: {status}"))
        }
    };
    tokio::time::timeout(std::time::Duration::from_secs(5), fut)
        .await
        .map_err(|_| format!("no answer from {addr} within 5 s"))?
}
