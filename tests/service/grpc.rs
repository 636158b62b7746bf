//! gRPC on the same port: typed service, WatchJob, errors, health and reflection.

use futures::StreamExt;
use serde_json::{Value, json};
use taskplace::api::grpc::pb;
use taskplace::api::grpc::pb::taskplace_client::TaskplaceClient;
use tonic::Code;
use tonic::transport::Channel;

use crate::common::*;

async fn watch(c: &mut TaskplaceClient<Channel>, id: &str, after: u64) -> Vec<pb::JobEvent> {
    let mut stream = c
        .watch_job(pb::WatchJobRequest {
            id: id.into(),
            after_sequence: after,
        })
        .await
        .unwrap()
        .into_inner();
    let mut out = Vec::new();
    tokio::time::timeout(GUARD, async {
        while let Some(ev) = stream.next().await {
            out.push(ev.expect("event"));
        }
    })
    .await
    .expect("the watch ends");
    out
}

fn status(e: &pb::JobEvent) -> Option<pb::JobStatus> {
    match &e.event {
        Some(pb::job_event::Event::Status(s)) => pb::JobStatus::try_from(s.status).ok(),
        _ => None,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robots_evaluate_and_errors() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let mut c = client(&s).await;
    let robots = c.list_robots(pb::ListRobotsRequest {}).await.unwrap().into_inner();
    assert_eq!(
        robots.robots.iter().map(|r| r.name.as_str()).collect::<Vec<_>>(),
        taskplace::domain::robot::BUILTIN_NAMES
    );
    for summary in &robots.robots {
        let robot = taskplace::domain::robot::Robot::builtin(&summary.name).unwrap();
        let mass: f64 = robot.joints.iter().map(|j| j.mass).sum();
        assert_eq!(
            (summary.joints as usize, summary.reach, summary.mass),
            (robot.joints.len(), robot.reach(), mass),
            "{}",
            summary.name
        );
        assert_eq!(
            (&summary.vendor, summary.payload),
            (&robot.vendor, robot.payload),
            "{}",
            summary.name
        );
        assert_eq!(summary.vendor.is_none(), summary.name == "scara", "{}", summary.name);
    }
    let puma = c
        .get_robot(pb::GetRobotRequest { name: "puma560".into() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(puma.joints.len(), 6);
    let e = c
        .get_robot(pb::GetRobotRequest { name: "kuka".into() })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);

    // An inline robot round-trips through the typed messages: the same evaluation as REST.
    let mut job = small_job();
    job["robot"] = serde_json::to_value(taskplace::domain::robot::Robot::builtin("scara").unwrap()).unwrap();
    let got = c
        .evaluate(pb::EvaluateRequest {
            job: Some(pb_job(&job)),
            placement: None,
        })
        .await
        .unwrap()
        .into_inner();
    let rest: serde_json::Value = http()
        .post(format!("{}/v1/evaluate", s.base))
        .json(&job)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(got.f1, rest["f1"].as_f64().unwrap());
    assert_eq!(got.f2, rest["f2"].as_f64().unwrap());
    assert_eq!(got.samples.len(), rest["samples"].as_array().unwrap().len());

    // Bad input: INVALID_ARGUMENT naming the field, in the message and in metadata.
    let mut bad = pb_job(&small_job());
    bad.robot = Some(pb::job_spec::Robot::RobotName("kuka".into()));
    let e = c
        .submit_job(pb::SubmitJobRequest {
            job: Some(bad),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("robot:"), "{}", e.message());
    assert_eq!(e.metadata().get("taskplace-field").unwrap(), "robot");
    let mut bad = pb_job(&small_job());
    bad.k = vec![0.2, 7.0];
    let e = c
        .submit_job(pb::SubmitJobRequest {
            job: Some(bad),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(e.metadata().get("taskplace-field").unwrap(), "k[1]");
    let mut bad = pb_job(&small_job());
    bad.task = None;
    let e = c
        .submit_job(pb::SubmitJobRequest {
            job: Some(bad),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(e.metadata().get("taskplace-field").unwrap(), "task");
    let e = c
        .submit_job(pb::SubmitJobRequest {
            job: None,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    let e = c.get_job(pb::GetJobRequest { id: "nope".into() }).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let e = c
        .cancel_job(pb::CancelJobRequest { id: "nope".into() })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    s.server.shutdown().await.unwrap();
}

/// Evaluate of a task with one tool axis per point: each sample's required axis, the same over REST and
/// gRPC, is the great-circle interpolation between its two points' axes (evaluated here from the angle
/// between them) turned by β, and the angle from it to the reached axis is the reported miss. A task
/// without a requirement reports none.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_required_axis_of_an_axes_task_is_reported_over_rest_and_grpc() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let mut c = client(&s).await;
    let mut job = example("ur5e-glue-bead");
    let axes = [[-0.3, 0.0, -1.0], [0.0, 0.0, -1.0], [0.0, 0.3, -1.0], [0.2, 0.2, -1.0]];
    job["task"]["orientation"] = json!({"axes": axes, "tolerance_deg": 2.0});
    // A placement turned by β that lifts the path partly out of reach: the axes turn, and most samples
    // miss them by up to a radian.
    let x = [0.7, 0.5, 0.0, 0.3];
    let url = format!(
        "{}/v1/evaluate?placement={}",
        s.base,
        x.map(|v| v.to_string()).join(",")
    );
    let (_, rest) = post_json(&url, &job).await;
    let got = c
        .evaluate(pb::EvaluateRequest {
            job: Some(pb_job(&job)),
            placement: Some(pb::Placement {
                beta: x[0],
                dx: x[1],
                dy: x[2],
                dz: x[3],
            }),
        })
        .await
        .unwrap()
        .into_inner();
    let samples = rest["samples"].as_array().unwrap();
    assert_eq!(got.samples.len(), samples.len());
    let times: Vec<f64> = job["task"]["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p[0].as_f64().unwrap())
        .collect();
    let unit = |a: [f64; 3]| {
        let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        a.map(|v| v / n)
    };
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let vec3 = |v: &Value| -> [f64; 3] { serde_json::from_value(v.clone()).unwrap() };
    let mut missed = 0;
    for (a, b) in got.samples.iter().zip(samples) {
        let t = b["t"].as_f64().unwrap();
        let k = times.windows(2).position(|w| t <= w[1]).unwrap();
        let f = (t - times[k]) / (times[k + 1] - times[k]);
        let (p, q) = (unit(axes[k]), unit(axes[k + 1]));
        let theta = dot(p, q).clamp(-1.0, 1.0).acos();
        let (wp, wq) = (((1.0 - f) * theta).sin() / theta.sin(), (f * theta).sin() / theta.sin());
        let along = [0, 1, 2].map(|i| wp * p[i] + wq * q[i]);
        let (sb, cb) = x[0].sin_cos();
        let want = [cb * along[0] - sb * along[1], sb * along[0] + cb * along[1], along[2]];
        let reported = vec3(&b["required_axis"]);
        let err = [0, 1, 2].map(|i| reported[i] - want[i]);
        assert!(
            dot(err, err).sqrt() < 1e-12,
            "t = {t}: required axis {reported:?}, want {want:?}"
        );
        let w = a.required_axis.as_ref().unwrap();
        assert_eq!([w.x, w.y, w.z], reported, "t = {t}: gRPC and REST");
        let reached = vec3(&b["tool_axis"]);
        let angle = dot(reached, reported).clamp(-1.0, 1.0).acos();
        let miss = b["orientation_error"].as_f64().unwrap();
        assert!(
            (angle - miss).abs() < 1e-7,
            "t = {t}: {angle} rad from the required axis, miss {miss}"
        );
        if miss > 2f64.to_radians() {
            missed += 1;
        }
    }
    assert!(
        missed > 0,
        "every sample within the tolerance: the angle check is trivial"
    );
    // No requirement, no required axis.
    let (_, plain) = post_json(&format!("{}/v1/evaluate", s.base), &small_job()).await;
    assert!(
        plain["samples"]
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s.get("required_axis").is_none())
    );
    s.server.shutdown().await.unwrap();
}

/// SubmitJob, WatchJob from the start and from a sequence number, GetJob and ListJobs, whatever the
/// solver answers.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_watch_get_list() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let mut c = client(&s).await;
    let job = c
        .submit_job(pb::SubmitJobRequest {
            job: Some(pb_job(&small_job())),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(job.status, pb::JobStatus::Queued as i32);
    assert!(job.created_at.is_some());
    assert_eq!(job.spec.as_ref().unwrap().k, vec![0.5]);
    let evs = watch(&mut c, &job.id, 0).await;
    for (i, e) in evs.iter().enumerate() {
        assert_eq!(e.sequence, i as u64 + 1);
        assert_eq!(e.job_id, job.id);
        assert!(e.event.is_some(), "typed event: {e:?}");
    }
    assert_eq!(status(&evs[0]), Some(pb::JobStatus::Queued));
    assert_eq!(status(&evs[1]), Some(pb::JobStatus::Running));
    let last = status(evs.last().unwrap()).expect("ends with a status");
    assert!(matches!(
        last,
        pb::JobStatus::Succeeded | pb::JobStatus::Failed | pb::JobStatus::Cancelled
    ));
    assert_eq!(watch(&mut c, &job.id, 1).await, evs[1..].to_vec());
    // The same events as SSE.
    let sse = follow(&s.base, &job.id).await;
    assert_eq!(sse.len(), evs.len());

    let got = c
        .get_job(pb::GetJobRequest { id: job.id.clone() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(got.status, last as i32);
    assert!(got.finished_at.is_some());
    let list = c
        .list_jobs(pb::ListJobsRequest {
            status: last as i32,
            cursor: String::new(),
            limit: 10,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(list.jobs.len(), 1);
    assert_eq!(list.jobs[0].id, job.id);
    assert!(list.next_cursor.is_empty());
    let e = c.cancel_job(pb::CancelJobRequest { id: job.id.clone() }).await;
    if last != pb::JobStatus::Cancelled {
        assert_eq!(e.unwrap_err().code(), Code::FailedPrecondition);
    }
    let e = c
        .watch_job(pb::WatchJobRequest {
            id: "nope".into(),
            after_sequence: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    s.server.shutdown().await.unwrap();
}

/// Needs the optimiser: the typed result of a small job.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn job_result_is_typed() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let mut c = client(&s).await;
    let job = c
        .submit_job(pb::SubmitJobRequest {
            job: Some(pb_job(&small_job())),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let evs = watch(&mut c, &job.id, 0).await;
    assert_eq!(status(evs.last().unwrap()), Some(pb::JobStatus::Succeeded));
    assert!(
        evs.iter()
            .any(|e| matches!(e.event, Some(pb::job_event::Event::Iteration(_))))
    );
    assert!(
        evs.iter()
            .any(|e| matches!(e.event, Some(pb::job_event::Event::KDone(_))))
    );
    let rest = get_job(&s.base, &job.id).await;
    let got = c.get_job(pb::GetJobRequest { id: job.id }).await.unwrap().into_inner();
    let result = got.result.expect("a result");
    assert_eq!(result.per_k.len(), 1);
    assert!(result.best.unwrap().optimum.unwrap().placement.is_some());
    // The iteration events carry their step numbers (rising) and mark every cycle's end; each k says why
    // it stopped, as over REST.
    let its: Vec<&pb::IterationEvent> = evs
        .iter()
        .filter_map(|e| match &e.event {
            Some(pb::job_event::Event::Iteration(i)) => Some(i),
            _ => None,
        })
        .collect();
    assert!(its.windows(2).all(|w| w[1].step > w[0].step), "{its:?}");
    assert_eq!(
        its.iter().filter(|i| i.cycle_end).count() as u32,
        result.per_k[0].cycles
    );
    let termination = match rest["result"]["per_k"][0]["termination"].as_str().unwrap() {
        "patience" => pb::Termination::Patience,
        "no_tunnel_point" => pb::Termination::NoTunnelPoint,
        "max_cycles" => pb::Termination::MaxCycles,
        "max_evaluations" => pb::Termination::MaxEvaluations,
        other => panic!("{other}"),
    };
    assert_eq!(result.per_k[0].termination, termination as i32);
    s.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queue_full_is_resource_exhausted() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&dir.path().join("t.db"));
    cfg.jobs.run_jobs = false;
    cfg.jobs.queue_capacity = 1;
    let s = start(cfg).await;
    let mut c = client(&s).await;
    let req = || pb::SubmitJobRequest {
        job: Some(pb_job(&small_job())),
        ..Default::default()
    };
    let first = c.submit_job(req()).await.unwrap().into_inner();
    let e = c.submit_job(req()).await.unwrap_err();
    assert_eq!(e.code(), Code::ResourceExhausted);
    assert_eq!(e.metadata().get("retry-after").unwrap(), "7");
    let cancelled = c
        .cancel_job(pb::CancelJobRequest { id: first.id.clone() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(cancelled.status, pb::JobStatus::Cancelled as i32);
    let again = c
        .cancel_job(pb::CancelJobRequest { id: first.id })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again.status, pb::JobStatus::Cancelled as i32);
    c.submit_job(req()).await.unwrap();
    s.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_reflection() {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::health_client::HealthClient;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1::{ServerReflectionRequest, ServerReflectionResponse};

    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let channel = Channel::from_shared(s.base.clone()).unwrap().connect().await.unwrap();
    let mut health = HealthClient::new(channel.clone());
    for service in ["", "taskplace.v1.Taskplace"] {
        let r = health
            .check(tonic_health::pb::HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(r.status, ServingStatus::Serving as i32, "{service:?}");
    }
    let e = health
        .check(tonic_health::pb::HealthCheckRequest { service: "nope".into() })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);

    let mut refl = ServerReflectionClient::new(channel);
    let ask = |m: MessageRequest| ServerReflectionRequest {
        host: String::new(),
        message_request: Some(m),
    };
    let reqs = vec![
        ask(MessageRequest::ListServices(String::new())),
        ask(MessageRequest::FileContainingSymbol("taskplace.v1.Taskplace".into())),
    ];
    let mut answers = refl
        .server_reflection_info(futures::stream::iter(reqs))
        .await
        .unwrap()
        .into_inner();
    let mut got: Vec<ServerReflectionResponse> = Vec::new();
    while let Some(a) = answers.next().await {
        got.push(a.unwrap());
    }
    let Some(MessageResponse::ListServicesResponse(list)) = &got[0].message_response else {
        panic!("{:?}", got[0]);
    };
    let names: Vec<&str> = list.service.iter().map(|s| s.name.as_str()).collect();
    for want in ["taskplace.v1.Taskplace", "grpc.health.v1.Health"] {
        assert!(names.contains(&want), "{names:?}");
    }
    assert!(matches!(
        got[1].message_response,
        Some(MessageResponse::FileDescriptorResponse(_))
    ));
    s.server.shutdown().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_ends_open_watches() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&dir.path().join("t.db"));
    cfg.jobs.run_jobs = false;
    let s = start(cfg).await;
    let mut c = client(&s).await;
    let job = c
        .submit_job(pb::SubmitJobRequest {
            job: Some(pb_job(&small_job())),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let mut stream = c
        .watch_job(pb::WatchJobRequest {
            id: job.id.clone(),
            after_sequence: 0,
        })
        .await
        .unwrap()
        .into_inner();
    let first = tokio::time::timeout(GUARD, stream.next())
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(status(&first), Some(pb::JobStatus::Queued));
    let reader = tokio::spawn(async move {
        let mut n = 0;
        while let Some(Ok(_)) = stream.next().await {
            n += 1;
        }
        n
    });
    tokio::time::timeout(GUARD, s.server.shutdown())
        .await
        .expect("shutdown completes with a watch open")
        .unwrap();
    assert_eq!(tokio::time::timeout(GUARD, reader).await.unwrap().unwrap(), 0);
}

/// A load balancer watching gRPC health sees NOT_SERVING, then its stream ends: it does not hold the
/// shutdown up.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_ends_open_health_watches() {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::health_client::HealthClient;
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let channel = Channel::from_shared(s.base.clone()).unwrap().connect().await.unwrap();
    let mut health = HealthClient::new(channel);
    let mut stream = health
        .watch(tonic_health::pb::HealthCheckRequest { service: String::new() })
        .await
        .unwrap()
        .into_inner();
    let first = tokio::time::timeout(GUARD, stream.next())
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(first.status, ServingStatus::Serving as i32);
    let reader = tokio::spawn(async move {
        let mut seen = Vec::new();
        while let Some(Ok(m)) = stream.next().await {
            seen.push(m.status);
        }
        seen
    });
    tokio::time::timeout(GUARD, s.server.shutdown())
        .await
        .expect("shutdown completes with a health watch open")
        .unwrap();
    let seen = tokio::time::timeout(GUARD, reader).await.unwrap().unwrap();
    assert_eq!(seen, vec![ServingStatus::NotServing as i32]);
}
