//! A job in a cell over REST and gRPC: the same result both ways, the cell stored with the job, each
//! sample's clearance and closest pair from Evaluate, and the server's obstacle limit.

use serde_json::{Value, json};
use taskplace::api::grpc::pb;
use taskplace::domain::cell::CellSpec;

use crate::cell_robot::puma_with_geometry;
use crate::common::*;

/// Experiment 3's Puma with geometry, one k, two cycles, in a cell with a post, the floor it stands on and
/// a base region.
fn cell_job() -> Value {
    let mut v: Value = serde_json::from_str(include_str!("../../examples/experiment3.json")).unwrap();
    v["robot"] = puma_with_geometry();
    v["k"] = json!([0.5]);
    v["optimizer"] = json!({"seed": 2, "max_cycles": 2});
    v["cell"] = json!({
        "obstacles": [{"name": "post", "box": {"size": [0.1, 0.1, 0.6], "center": [0.6, 0.3, -0.2]}},
                      {"name": "floor", "halfspace": {"normal": [0, 0, 1], "offset": -0.7}}],
        "clearance": 0.01,
        "base_contacts": ["floor"],
        "base_region": {"polygon": [[-0.3, -0.3], [0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]]}
    });
    v
}

/// Needs the optimiser.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cell_job_gives_the_same_result_over_rest_and_grpc() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let job = cell_job();
    let id = submit_ok(&s.base, &job).await;
    let rest = wait_finished(&s.base, &id).await;
    assert_eq!(rest["status"], "succeeded", "{rest}");
    let cell = |v: &Value| serde_json::from_value::<CellSpec>(v["cell"].clone()).unwrap();
    assert_eq!(cell(&rest["spec"]), cell(&job), "the cell is stored as sent");
    let k = &rest["result"]["per_k"][0];
    assert_eq!((k["s_c"].as_f64(), k["s_b"].as_f64()), (Some(0.0), Some(0.0)), "{k}");

    let mut g = client(&s).await;
    let submitted = g
        .submit_job(pb::SubmitJobRequest {
            job: Some(pb_job(&job)),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    let via_grpc = wait_finished(&s.base, &submitted.id).await;
    assert_eq!(cell(&via_grpc["spec"]), cell(&job));
    assert_eq!(via_grpc["result"]["per_k"], rest["result"]["per_k"]);
    let got = g
        .get_job(pb::GetJobRequest { id: submitted.id })
        .await
        .unwrap()
        .into_inner();
    let pk = &got.result.unwrap().per_k[0];
    assert_eq!((pk.s_c, pk.s_b), (Some(0.0), Some(0.0)));
    // The margins, the pair closest between samples and the warnings, as REST gives them.
    let between = pk.clearance_between_samples.as_ref().unwrap();
    assert_eq!(
        between.distance,
        k["clearance_between_samples"]["distance"].as_f64().unwrap()
    );
    assert_eq!(between.link, k["clearance_between_samples"]["link"].as_str().unwrap());
    assert_eq!(pk.warnings.len(), k["warnings"].as_array().map_or(0, Vec::len));
    let (m, rm) = (pk.margins.as_ref().unwrap(), &k["margins"]);
    assert_eq!(m.base_region, rm["base_region"].as_f64());
    assert_eq!(
        m.clearance.as_ref().map(|c| (c.margin, c.sample as u64)),
        Some((
            rm["clearance"]["margin"].as_f64().unwrap(),
            rm["clearance"]["sample"].as_u64().unwrap()
        ))
    );
    assert_eq!(
        m.binding,
        serde_json::from_value::<Vec<String>>(rm["binding"].clone()).unwrap()
    );

    // Evaluate at the optimum: every sample's clearance and closest pair, the same over gRPC.
    let x = k["placement"].clone();
    let q = x
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",");
    let r = http()
        .post(format!("{}/v1/evaluate?placement={q}", s.base))
        .json(&job)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let e: Value = r.json().await.unwrap();
    assert_eq!(e["feasible"], true, "{}", e["summary"]);
    let samples = e["samples"].as_array().unwrap();
    for smp in samples {
        let d = smp["clearance"].as_f64().unwrap();
        assert!(d >= 0.01, "{smp}");
        assert_eq!(smp["closest"]["distance"].as_f64(), Some(d));
    }
    let place = |v: &Value| pb::Placement {
        beta: v[0].as_f64().unwrap(),
        dx: v[1].as_f64().unwrap(),
        dy: v[2].as_f64().unwrap(),
        dz: v[3].as_f64().unwrap(),
    };
    let ge = g
        .evaluate(pb::EvaluateRequest {
            job: Some(pb_job(&job)),
            placement: Some(place(&x)),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(ge.s_c, e["s_c"].as_f64());
    assert_eq!(ge.samples.len(), samples.len());
    for (a, b) in ge.samples.iter().zip(samples) {
        let c = a.closest.as_ref().unwrap();
        assert_eq!(Some(c.link.as_str()), b["closest"]["link"].as_str());
        assert_eq!(Some(c.other.as_str()), b["closest"]["other"].as_str());
        assert_eq!(a.clearance, b["clearance"].as_f64());
        let points: Vec<[f64; 3]> = a.closest_points.iter().map(|p| [p.x, p.y, p.z]).collect();
        assert_eq!(
            serde_json::to_value(&points).unwrap(),
            b["closest_points"],
            "gRPC and REST"
        );
    }
    check_closest_points(&job, &x, samples);

    // A ball round the first target, which the wrist must enter: where a pair penetrates, the points
    // are the deepest of each in the other, as far apart as the penetration is deep.
    let mut entered = job.clone();
    let first = &job["task"]["points"][0];
    let obstacles = entered["cell"]["obstacles"].as_array_mut().unwrap();
    obstacles.push(json!({"name": "ball", "sphere": {"center": [first[1], first[2], first[3]], "radius": 0.08}}));
    let (_, e) = post_json(&format!("{}/v1/evaluate?placement={q}", s.base), &entered).await;
    let samples = e["samples"].as_array().unwrap();
    assert!(
        samples.iter().any(|s| s["clearance"].as_f64().unwrap() < 0.0),
        "nothing enters the ball"
    );
    check_closest_points(&entered, &x, samples);
}

/// Each sample's `closest_points` as distance apart as its clearance (1e-9 m) and each on its own shape's
/// surface (1e-9 m), by signed distances written here from the job's shapes (closed forms: spheres,
/// capsules, boxes, cylinders, half-spaces), the links placed by the library's forward kinematics.
fn check_closest_points(job: &Value, x: &Value, samples: &[Value]) {
    use nalgebra::{Matrix3, Rotation3, Vector3};
    use taskplace::domain::kinematics::{Frame, JointTrig, link_frames};
    let spec = taskplace::domain::spec::JobSpec::from_json(&job.to_string()).unwrap();
    let chain = spec.problem().unwrap().chain;
    let v = |a: &Value| Vector3::new(a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap());
    let num = |a: &Value| a.as_f64().unwrap();
    let rpy = |s: &Value| match s.get("rpy") {
        Some(r) => *Rotation3::from_euler_angles(num(&r[0]), num(&r[1]), num(&r[2])).matrix(),
        None => Matrix3::identity(),
    };
    // The signed distance from world point p to a shape of the document in the frame `f`.
    let sdf = |shape: &Value, f: &Frame, p: &Vector3<f64>| -> f64 {
        let (kind, s) = shape.as_object().unwrap().iter().find(|(k, _)| *k != "name").unwrap();
        let local = f.rot.transpose() * (p - f.pos);
        match kind.as_str() {
            "sphere" => (local - v(&s["center"])).norm() - num(&s["radius"]),
            "capsule" => {
                let (a, b) = (v(&s["from"]), v(&s["to"]));
                let t = ((local - a).dot(&(b - a)) / (b - a).norm_squared()).clamp(0.0, 1.0);
                (local - (a + t * (b - a))).norm() - num(&s["radius"])
            }
            "box" => {
                let r = rpy(s).transpose() * (local - v(&s["center"]));
                let q = r.abs() - v(&s["size"]) / 2.0;
                q.sup(&Vector3::zeros()).norm() + q.max().min(0.0)
            }
            "cylinder" => {
                let r = rpy(s).transpose() * (local - v(&s["center"]));
                let d = [r.xy().norm() - num(&s["radius"]), r.z.abs() - num(&s["length"]) / 2.0];
                d[0].max(d[1]).min(0.0) + d[0].max(0.0).hypot(d[1].max(0.0))
            }
            "halfspace" => {
                let n = v(&s["normal"]);
                local.dot(&n) / n.norm() - num(&s["offset"])
            }
            other => panic!("no closed form here for a {other}"),
        }
    };
    let robot = &job["robot"];
    let part_shapes = |name: &str| -> (usize, Vec<Value>) {
        if name == "base" {
            return (0, robot["base_collision"].as_array().unwrap().clone());
        }
        let joints = robot["joints"].as_array().unwrap();
        let i = joints.iter().position(|j| j["link"] == name).unwrap();
        (i + 1, joints[i]["collision"].as_array().unwrap().clone())
    };
    let (sb, cb) = num(&x[0]).sin_cos();
    let placed = Frame {
        rot: Matrix3::new(cb, -sb, 0.0, sb, cb, 0.0, 0.0, 0.0, 1.0),
        pos: Vector3::new(num(&x[1]), num(&x[2]), num(&x[3])),
    };
    for (i, smp) in samples.iter().enumerate() {
        let d = num(&smp["clearance"]);
        let points = &smp["closest_points"];
        let (p, q) = (v(&points[0]), v(&points[1]));
        assert!(
            ((p - q).norm() - d.abs()).abs() < 1e-9,
            "sample {i}: points {} apart, clearance {d}",
            (p - q).norm()
        );
        let joints: Vec<f64> = serde_json::from_value(smp["q"].clone()).unwrap();
        let mut frames = [Frame::identity(); 8];
        link_frames(&chain, &joints, &mut JointTrig::new(), &mut frames);
        let on_part = |name: &str, at: &Vector3<f64>| {
            let (k, shapes) = part_shapes(name);
            shapes
                .iter()
                .map(|s| sdf(s, &frames[k], at))
                .fold(f64::INFINITY, f64::min)
        };
        let (link, other) = (
            smp["closest"]["link"].as_str().unwrap(),
            smp["closest"]["other"].as_str().unwrap(),
        );
        let on_link = on_part(link, &p);
        assert!(
            on_link.abs() < 1e-9,
            "sample {i}: {link}'s point {on_link} m off its surface"
        );
        let obstacle = job["cell"]["obstacles"]
            .as_array()
            .unwrap()
            .iter()
            .find(|o| o["name"] == other);
        let on_other = match obstacle {
            Some(o) => sdf(o, &placed, &q),
            None => on_part(other, &q),
        };
        assert!(
            on_other.abs() < 1e-9,
            "sample {i}: {other}'s point {on_other} m off its surface"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn more_obstacles_than_the_server_allows_are_refused_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let mut c = config(&dir.path().join("t.db"));
    c.jobs.run_jobs = false;
    c.jobs.limits.max_obstacles = 1;
    let s = start(c).await;
    let r = submit(&s.base, &cell_job()).await;
    assert_eq!(r.status(), 422);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["error"]["code"], "limit_exceeded", "{v}");
    assert_eq!(v["error"]["field"], "cell.obstacles", "{v}");
    assert!(
        v["error"]["message"].as_str().unwrap().contains("--max-obstacles"),
        "{v}"
    );
}
