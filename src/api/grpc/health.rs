//! `grpc.health.v1.Health` whose `Watch` streams end at shutdown. tonic-health's own streams last as long
//! as the service, and graceful shutdown waits for open streams: one watching load balancer would hold
//! the process up forever.

use std::pin::Pin;
use std::time::Duration;

use futures::{Stream, StreamExt};
use tokio_util::sync::CancellationToken;
use tonic::{Request, Response, Status};
use tonic_health::pb::health_server::{Health, HealthServer};
use tonic_health::pb::{HealthCheckRequest, HealthCheckResponse};
use tonic_health::server::{HealthReporter, HealthService};

pub struct StoppingHealth {
    inner: HealthService,
    stop: CancellationToken,
}

impl StoppingHealth {
    pub fn server(reporter: HealthReporter, stop: CancellationToken) -> HealthServer<StoppingHealth> {
        HealthServer::new(StoppingHealth {
            inner: HealthService::from_health_reporter(reporter),
            stop,
        })
    }
}

#[tonic::async_trait]
impl Health for StoppingHealth {
    async fn check(&self, request: Request<HealthCheckRequest>) -> Result<Response<HealthCheckResponse>, Status> {
        self.inner.check(request).await
    }

    type WatchStream = Pin<Box<dyn Stream<Item = Result<HealthCheckResponse, Status>> + Send + 'static>>;

    async fn watch(&self, request: Request<HealthCheckRequest>) -> Result<Response<Self::WatchStream>, Status> {
        let inner = self.inner.watch(request).await?.into_inner();
        let stop = self.stop.clone();
        // The server reports NOT_SERVING before it stops; give the stream a moment to deliver it.
        let end = async move {
            stop.cancelled().await;
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        Ok(Response::new(Box::pin(inner.take_until(end))))
    }
}
