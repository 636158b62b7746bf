//! Between the protobuf messages and the domain. Incoming job documents become the equivalent JSON
//! document and go through the same parser and validation as REST, so errors name the same fields.

use serde_json::{Map, Value, json};

use super::pb;
use crate::domain::SpecError;
use crate::domain::cell::{CellSpec, Shape};
use crate::domain::dynamics::DynamicsModel;
use crate::domain::kinematics::ManipulabilityKind;
use crate::domain::report::{EvaluateReport, ReferenceReport};
use crate::domain::robot::import::Imported;
use crate::domain::robot::{Convention, JointType, Kinematics, Mount, MountName, Robot, ToolSpec};
use crate::domain::solve::{BestResult, IterationEvent, KOptimum, PathFigures, Phase, SolveResult, Termination};
use crate::domain::spec::{JobSpec, RobotRef};
use crate::domain::spline::TaskSpline;
use crate::domain::study::{RankBy, StudySpec};
use crate::domain::task::{BasePose, Placement};
use crate::domain::violations::{Violation, ViolationKind, ViolationSummary};
use crate::jobs::study::{Study, StudyStatus};
use crate::store::model::{EventKind, JobFailure, JobProgress, JobRecord, JobStatus, StatusChange, StoredEvent};

// ---------------------------------------------------------------------------------------------- input

/// A double of a message as JSON. JSON has no NaN or ∞ (serde_json would write `null`, which reads back
/// as "absent" for an optional field), so a non-finite double becomes the string `"NaN"`, `"inf"` or
/// `"-inf"`: the document parser then refuses it, naming the field, like any wrong type.
fn num(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { json!(v.to_string()) }
}

fn nums(v: &[f64]) -> Value {
    Value::Array(v.iter().copied().map(num).collect())
}

fn points(v: &[pb::TimedPoint]) -> Value {
    Value::Array(v.iter().map(|p| nums(&[p.t, p.x, p.y, p.z])).collect())
}

fn range(r: &pb::Range) -> Value {
    nums(&[r.lower, r.upper])
}

fn vec3(v: &pb::Vec3) -> Value {
    nums(&[v.x, v.y, v.z])
}

fn unknown_enum(field: &str, v: i32) -> SpecError {
    SpecError::new(field, format!("unknown enum value {v}"))
}

fn robot_json(r: &pb::Robot) -> Result<Value, SpecError> {
    let mut m = Map::new();
    m.insert("name".into(), json!(r.name));
    if let Some(d) = &r.description {
        m.insert("description".into(), json!(d));
    }
    if let Some(s) = &r.source {
        m.insert("source".into(), json!(s));
    }
    if let Some(v) = &r.vendor {
        m.insert("vendor".into(), json!(v));
    }
    if let Some(p) = r.payload {
        m.insert("payload".into(), json!(p));
    }
    let urdf = match pb::Kinematics::try_from(r.kinematics) {
        Ok(pb::Kinematics::Unspecified | pb::Kinematics::Dh) => false,
        Ok(pb::Kinematics::Urdf) => {
            m.insert("kinematics".into(), json!("urdf"));
            true
        }
        Err(_) => return Err(unknown_enum("robot.kinematics", r.kinematics)),
    };
    match pb::Convention::try_from(r.convention) {
        Ok(pb::Convention::Standard) => {
            m.insert("convention".into(), json!("standard"));
        }
        Ok(pb::Convention::Modified) => {
            m.insert("convention".into(), json!("modified"));
        }
        Ok(pb::Convention::Unspecified) if urdf => {}
        Ok(pb::Convention::Unspecified) => return Err(SpecError::new("robot.convention", "required")),
        Err(_) => return Err(unknown_enum("robot.convention", r.convention)),
    }
    if let Some(g) = &r.gravity {
        m.insert("gravity".into(), vec3(g));
    }
    if !r.base.is_empty() {
        if r.base.len() != 16 {
            return Err(SpecError::new(
                "robot.base",
                format!("needs 16 values (a row-major 4×4 matrix), got {}", r.base.len()),
            ));
        }
        let rows: Vec<Value> = r.base.chunks(4).map(nums).collect();
        m.insert("base".into(), Value::Array(rows));
    }
    if let Some(t) = &r.tool {
        m.insert("tool".into(), vec3(t));
    }
    if let Some(a) = &r.tool_axis {
        m.insert("tool_axis".into(), vec3(a));
    }
    m.insert("home".into(), nums(&r.home));
    let mut joints = Vec::with_capacity(r.joints.len());
    for (i, j) in r.joints.iter().enumerate() {
        let f = |name: &str| format!("robot.joints[{i}].{name}");
        let mut jm = Map::new();
        let ty = match pb::JointType::try_from(j.r#type) {
            Ok(pb::JointType::Revolute) => "revolute",
            Ok(pb::JointType::Continuous) => "continuous",
            Ok(pb::JointType::Prismatic) => "prismatic",
            Ok(pb::JointType::Unspecified) => return Err(SpecError::new(f("type"), "required")),
            Err(_) => return Err(unknown_enum(&f("type"), j.r#type)),
        };
        jm.insert("type".into(), json!(ty));
        if urdf {
            if !j.name.is_empty() {
                jm.insert("name".into(), json!(j.name));
            }
            if let Some(o) = &j.origin {
                let zero = pb::Vec3::default();
                jm.insert(
                    "origin".into(),
                    json!({"xyz": vec3(o.xyz.as_ref().unwrap_or(&zero)), "rpy": vec3(o.rpy.as_ref().unwrap_or(&zero))}),
                );
            }
            if let Some(a) = &j.axis {
                jm.insert("axis".into(), vec3(a));
            }
            if let Some(rpy) = &j.inertia_rpy {
                jm.insert("inertia_rpy".into(), vec3(rpy));
            }
        } else {
            jm.insert("a".into(), num(j.a));
            jm.insert("alpha".into(), num(j.alpha));
            jm.insert("d".into(), num(j.d));
            jm.insert("theta".into(), num(j.theta));
        }
        if let Some(limits) = &j.limits {
            jm.insert("limits".into(), range(limits));
        }
        for (name, v) in [("velocity", j.velocity), ("effort", j.effort)] {
            if let Some(v) = v {
                jm.insert(name.into(), num(v));
            }
        }
        jm.insert("mass".into(), num(j.mass));
        jm.insert("com".into(), j.com.as_ref().map_or(json!([0.0, 0.0, 0.0]), vec3));
        let inertia = j
            .inertia
            .as_ref()
            .ok_or_else(|| SpecError::new(f("inertia"), "required"))?;
        jm.insert(
            "inertia".into(),
            nums(&[
                inertia.ixx,
                inertia.iyy,
                inertia.izz,
                inertia.ixy,
                inertia.iyz,
                inertia.ixz,
            ]),
        );
        if let Some(a) = &j.actuator {
            jm.insert(
                "actuator".into(),
                json!({"jm": num(a.jm), "g": num(a.g), "b": num(a.b), "tc": nums(&[a.tc_positive, a.tc_negative])}),
            );
        }
        if let Some(l) = &j.link {
            jm.insert("link".into(), json!(l));
        }
        if !j.collision.is_empty() {
            jm.insert("collision".into(), shapes_json(&j.collision, &f("collision"))?);
        }
        joints.push(Value::Object(jm));
    }
    m.insert("joints".into(), Value::Array(joints));
    if !r.base_collision.is_empty() {
        m.insert(
            "base_collision".into(),
            shapes_json(&r.base_collision, "base_collision")?,
        );
    }
    if !r.collision_ignore.is_empty() {
        let pairs = r.collision_ignore.iter().map(|p| json!([p.first, p.second])).collect();
        m.insert("collision_ignore".into(), Value::Array(pairs));
    }
    if let Some(e) = r.enforce_triangle_inequality {
        m.insert("enforce_triangle_inequality".into(), json!(e));
    }
    Ok(Value::Object(m))
}

/// A shape as the JSON document gives it (`field` names it in errors).
fn shape_json(s: &pb::Shape, field: &str) -> Result<Value, SpecError> {
    use pb::shape::Shape as S;
    let zero = pb::Vec3::default();
    let or_zero = |v: &Option<pb::Vec3>| vec3(v.as_ref().unwrap_or(&zero));
    Ok(match &s.shape {
        Some(S::Sphere(b)) => json!({"sphere": {"center": or_zero(&b.center), "radius": num(b.radius)}}),
        Some(S::Capsule(c)) => {
            json!({"capsule": {"from": or_zero(&c.from), "to": or_zero(&c.to), "radius": num(c.radius)}})
        }
        Some(S::Box(b)) => {
            json!({"box": {"size": or_zero(&b.size), "center": or_zero(&b.center), "rpy": or_zero(&b.rpy)}})
        }
        Some(S::Cylinder(c)) => json!({"cylinder": {
            "radius": num(c.radius), "length": num(c.length), "center": or_zero(&c.center), "rpy": or_zero(&c.rpy)
        }}),
        Some(S::Convex(c)) => json!({"convex": {"points": Value::Array(c.points.iter().map(vec3).collect())}}),
        Some(S::Halfspace(h)) => json!({"halfspace": {"normal": or_zero(&h.normal), "offset": num(h.offset)}}),
        None => {
            return Err(SpecError::new(
                field,
                "required: one of sphere, capsule, box, cylinder, convex, halfspace",
            ));
        }
    })
}

fn shapes_json(shapes: &[pb::Shape], field: &str) -> Result<Value, SpecError> {
    let out: Result<Vec<Value>, SpecError> = shapes
        .iter()
        .enumerate()
        .map(|(i, s)| shape_json(s, &format!("{field}[{i}]")))
        .collect();
    Ok(Value::Array(out?))
}

fn points2(ps: &[pb::Point2]) -> Value {
    Value::Array(ps.iter().map(|p| nums(&[p.x, p.y])).collect())
}

fn cell_json(c: &pb::Cell) -> Result<Value, SpecError> {
    let mut m = Map::new();
    let mut obstacles = Vec::with_capacity(c.obstacles.len());
    for (i, o) in c.obstacles.iter().enumerate() {
        let field = format!("cell.obstacles[{i}]");
        let shape = o
            .shape
            .as_ref()
            .ok_or_else(|| SpecError::new(format!("{field}.shape"), "required"))?;
        let mut v = shape_json(shape, &format!("{field}.shape"))?;
        v["name"] = json!(o.name);
        obstacles.push(v);
    }
    m.insert("obstacles".into(), Value::Array(obstacles));
    m.insert("clearance".into(), num(c.clearance));
    m.insert("base_contacts".into(), json!(c.base_contacts));
    if let Some(r) = &c.base_region {
        let mut rm = Map::new();
        rm.insert("polygon".into(), points2(&r.polygon));
        rm.insert(
            "exclude".into(),
            Value::Array(r.exclude.iter().map(|p| points2(&p.points)).collect()),
        );
        if let Some(z) = &r.z {
            rm.insert("z".into(), range(z));
        }
        m.insert("base_region".into(), Value::Object(rm));
    }
    Ok(Value::Object(m))
}

/// The JSON document equivalent to a protobuf job.
pub fn job_json(j: &pb::JobSpec) -> Result<Value, SpecError> {
    job_document(j, true)
}

/// [`job_json`], where a study's job may leave its robot to the candidates.
fn job_document(j: &pb::JobSpec, robot_required: bool) -> Result<Value, SpecError> {
    let mut m = Map::new();
    match &j.robot {
        Some(pb::job_spec::Robot::RobotName(n)) => {
            m.insert("robot".into(), json!(n));
        }
        Some(pb::job_spec::Robot::RobotModel(r)) => {
            m.insert("robot".into(), robot_json(r)?);
        }
        None if !robot_required => {}
        None => return Err(SpecError::new("robot", "required: give robot_name or robot_model")),
    }
    let t = j.task.as_ref().ok_or_else(|| SpecError::new("task", "required"))?;
    let mut tm = Map::new();
    if !t.points.is_empty() {
        tm.insert("points".into(), points(&t.points));
    }
    if let Some(n) = t.samples {
        tm.insert("samples".into(), json!(n));
    }
    match pb::TaskSpline::try_from(t.spline) {
        Ok(pb::TaskSpline::Unspecified) => {}
        Ok(pb::TaskSpline::NotAKnot) => {
            tm.insert("spline".into(), json!("not_a_knot"));
        }
        Ok(pb::TaskSpline::Natural) => {
            tm.insert("spline".into(), json!("natural"));
        }
        Ok(pb::TaskSpline::RestToRest) => {
            tm.insert("spline".into(), json!("rest_to_rest"));
        }
        Err(_) => return Err(unknown_enum("task.spline", t.spline)),
    }
    if !t.path.is_empty() {
        tm.insert("path".into(), points(&t.path));
    }
    if let Some(o) = &t.orientation {
        let mut om = Map::new();
        if let Some(a) = &o.axis {
            om.insert("axis".into(), vec3(a));
        }
        if !o.axes.is_empty() {
            om.insert("axes".into(), Value::Array(o.axes.iter().map(vec3).collect()));
        }
        if !o.rotations.is_empty() {
            let qs = o.rotations.iter().map(|q| nums(&[q.w, q.x, q.y, q.z])).collect();
            om.insert("rotations".into(), Value::Array(qs));
        }
        om.insert("tolerance_deg".into(), num(o.tolerance_deg));
        tm.insert("orientation".into(), Value::Object(om));
    }
    m.insert("task".into(), Value::Object(tm));
    m.insert("epsilon".into(), num(j.epsilon));
    if !j.q0.is_empty() {
        m.insert("q0".into(), nums(&j.q0));
    }
    match pb::DynamicsModel::try_from(j.dynamics) {
        Ok(pb::DynamicsModel::Unspecified) => {}
        Ok(pb::DynamicsModel::Rigid) => {
            m.insert("dynamics".into(), json!("rigid"));
        }
        Ok(pb::DynamicsModel::Actuated) => {
            m.insert("dynamics".into(), json!("actuated"));
        }
        Err(_) => return Err(unknown_enum("dynamics", j.dynamics)),
    }
    match pb::Manipulability::try_from(j.manipulability) {
        Ok(pb::Manipulability::Unspecified) => {}
        Ok(pb::Manipulability::Translational) => {
            m.insert("manipulability".into(), json!("translational"));
        }
        Ok(pb::Manipulability::Full) => {
            m.insert("manipulability".into(), json!("full"));
        }
        Ok(pb::Manipulability::Task) => {
            m.insert("manipulability".into(), json!("task"));
        }
        Err(_) => return Err(unknown_enum("manipulability", j.manipulability)),
    }
    if !j.k.is_empty() {
        m.insert("k".into(), nums(&j.k));
    }
    if let Some(p) = &j.initial {
        m.insert("initial".into(), nums(&[p.beta, p.dx, p.dy, p.dz]));
    }
    if let Some(b) = &j.bounds {
        let mut bm = Map::new();
        for (name, r) in [("beta", &b.beta), ("dx", &b.dx), ("dy", &b.dy), ("dz", &b.dz)] {
            if let Some(r) = r {
                bm.insert(name.into(), range(r));
            }
        }
        m.insert("bounds".into(), Value::Object(bm));
    }
    if let Some(o) = &j.optimizer {
        let mut om = Map::new();
        if let Some(v) = o.patience {
            om.insert("patience".into(), json!(v));
        }
        if let Some(v) = o.max_cycles {
            om.insert("max_cycles".into(), json!(v));
        }
        if let Some(v) = o.max_evaluations {
            om.insert("max_evaluations".into(), json!(v));
        }
        if let Some(v) = o.seed {
            om.insert("seed".into(), json!(v));
        }
        if let Some(v) = o.eta {
            om.insert("eta".into(), num(v));
        }
        if let Some(v) = o.directions {
            om.insert("directions".into(), json!(v));
        }
        if let Some(v) = o.share_k {
            om.insert("share_k".into(), json!(v));
        }
        if let Some(v) = o.restarts {
            om.insert("restarts".into(), json!(v));
        }
        m.insert("optimizer".into(), Value::Object(om));
    }
    if let Some(l) = &j.limits {
        m.insert("limits".into(), json!({"velocity": l.velocity, "effort": l.effort}));
    }
    if let Some(c) = &j.cell {
        m.insert("cell".into(), cell_json(c)?);
    }
    if let Some(mount) = &j.mount {
        m.insert("mount".into(), mount_json(mount)?);
    }
    if let Some(t) = &j.tool {
        m.insert("tool".into(), tool_json(t)?);
    }
    Ok(Value::Object(m))
}

fn tool_json(t: &pb::Tool) -> Result<Value, SpecError> {
    let point = t
        .point
        .as_ref()
        .ok_or_else(|| SpecError::new("tool.point", "required"))?;
    let mut tm = Map::new();
    tm.insert("point".into(), vec3(point));
    if let Some(a) = &t.axis {
        tm.insert("axis".into(), vec3(a));
    }
    Ok(Value::Object(tm))
}

fn mount_json(m: &pb::Mount) -> Result<Value, SpecError> {
    match &m.mount {
        Some(pb::mount::Mount::Name(n)) => match pb::MountName::try_from(*n) {
            Ok(pb::MountName::Floor) => Ok(json!("floor")),
            Ok(pb::MountName::Ceiling) => Ok(json!("ceiling")),
            Ok(pb::MountName::Wall) => Ok(json!("wall")),
            Ok(pb::MountName::Unspecified) => Err(SpecError::new("mount.name", "required: floor, ceiling or wall")),
            Err(_) => Err(unknown_enum("mount.name", *n)),
        },
        Some(pb::mount::Mount::Pose(p)) => {
            let mut pm = Map::new();
            if let Some(v) = &p.rpy {
                pm.insert("rpy".into(), vec3(v));
            }
            if let Some(v) = &p.xyz {
                pm.insert("xyz".into(), vec3(v));
            }
            Ok(Value::Object(pm))
        }
        None => Err(SpecError::new("mount", "give a name or a pose")),
    }
}

/// The study document equivalent to a protobuf study.
pub fn study_spec(s: Option<&pb::StudySpec>) -> Result<StudySpec, SpecError> {
    let s = s.ok_or_else(|| SpecError::new("study", "required"))?;
    let job = s.job.as_ref().ok_or_else(|| SpecError::new("job", "required"))?;
    let job = job_document(job, false).map_err(|e| e.within("job"))?;
    let candidates = s
        .candidates
        .iter()
        .map(|c| {
            let mut m = Map::new();
            match &c.robot {
                Some(pb::candidate::Robot::RobotName(n)) => {
                    m.insert("robot".into(), json!(n));
                }
                Some(pb::candidate::Robot::RobotModel(r)) => {
                    m.insert("robot".into(), robot_json(r).map_err(|e| e.within("robot"))?);
                }
                None => return Err(SpecError::new("robot", "required: give robot_name or robot_model")),
            }
            if let Some(mount) = &c.mount {
                m.insert("mount".into(), mount_json(mount)?);
            }
            if let Some(t) = &c.tool {
                m.insert("tool".into(), tool_json(t)?);
            }
            Ok(Value::Object(m))
        })
        .enumerate()
        .map(|(i, r)| r.map_err(|e: SpecError| e.within(&format!("candidates[{i}]"))))
        .collect::<Result<Vec<_>, _>>()?;
    let rank_by = match pb::RankBy::try_from(s.rank_by) {
        Ok(pb::RankBy::Unspecified | pb::RankBy::Energy) => "energy",
        Ok(pb::RankBy::PeakPower) => "peak_power",
        Ok(pb::RankBy::MinManipulability) => "min_manipulability",
        Ok(pb::RankBy::TorqueUtilisation) => "torque_utilisation",
        Err(_) => return Err(unknown_enum("rank_by", s.rank_by)),
    };
    crate::domain::error::from_json_value(json!({"job": job, "candidates": candidates, "rank_by": rank_by}))
}

pub fn job_spec(j: Option<&pb::JobSpec>) -> Result<JobSpec, SpecError> {
    let j = j.ok_or_else(|| SpecError::new("job", "required"))?;
    crate::domain::error::from_json_value(job_json(j)?)
}

pub fn placement_in(p: &pb::Placement) -> Placement {
    Placement::from([p.beta, p.dx, p.dy, p.dz])
}

// --------------------------------------------------------------------------------------------- output

fn pb_vec3(v: [f64; 3]) -> pb::Vec3 {
    pb::Vec3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

fn pb_range(r: [f64; 2]) -> pb::Range {
    pb::Range {
        lower: r[0],
        upper: r[1],
    }
}

fn pb_points(v: &[[f64; 4]]) -> Vec<pb::TimedPoint> {
    v.iter()
        .map(|p| pb::TimedPoint {
            t: p[0],
            x: p[1],
            y: p[2],
            z: p[3],
        })
        .collect()
}

pub fn pb_placement(p: &Placement) -> pb::Placement {
    let a: [f64; 4] = (*p).into();
    pb::Placement {
        beta: a[0],
        dx: a[1],
        dy: a[2],
        dz: a[3],
    }
}

pub fn pb_robot(r: &Robot) -> pb::Robot {
    pb::Robot {
        name: r.name.clone(),
        description: r.description.clone(),
        source: r.source.clone(),
        vendor: r.vendor.clone(),
        payload: r.payload,
        kinematics: match r.kinematics {
            Kinematics::Dh => pb::Kinematics::Dh,
            Kinematics::Urdf => pb::Kinematics::Urdf,
        } as i32,
        convention: match r.convention {
            None => pb::Convention::Unspecified,
            Some(Convention::Standard) => pb::Convention::Standard,
            Some(Convention::Modified) => pb::Convention::Modified,
        } as i32,
        gravity: Some(pb_vec3(r.gravity)),
        base: r
            .base
            .map(|b| b.iter().flatten().copied().collect())
            .unwrap_or_default(),
        tool: r.tool.map(pb_vec3),
        tool_axis: r.tool_axis.map(pb_vec3),
        home: r.home.clone(),
        joints: r
            .joints
            .iter()
            .map(|j| pb::Joint {
                r#type: match j.joint_type {
                    JointType::Revolute => pb::JointType::Revolute,
                    JointType::Continuous => pb::JointType::Continuous,
                    JointType::Prismatic => pb::JointType::Prismatic,
                } as i32,
                a: j.a.unwrap_or(0.0),
                alpha: j.alpha.unwrap_or(0.0),
                d: j.d.unwrap_or(0.0),
                theta: j.theta.unwrap_or(0.0),
                limits: j.limits.map(pb_range),
                mass: j.mass,
                com: Some(pb_vec3(j.com)),
                inertia: Some(pb::Inertia {
                    ixx: j.inertia[0],
                    iyy: j.inertia[1],
                    izz: j.inertia[2],
                    ixy: j.inertia[3],
                    iyz: j.inertia[4],
                    ixz: j.inertia[5],
                }),
                actuator: j.actuator.as_ref().map(|a| pb::Actuator {
                    jm: a.jm,
                    g: a.g,
                    b: a.b,
                    tc_positive: a.tc[0],
                    tc_negative: a.tc[1],
                }),
                name: j.name.clone().unwrap_or_default(),
                origin: j.origin.map(|o| pb::Origin {
                    xyz: Some(pb_vec3(o.xyz)),
                    rpy: Some(pb_vec3(o.rpy)),
                }),
                axis: j.axis.map(pb_vec3),
                velocity: j.velocity,
                effort: j.effort,
                inertia_rpy: j.inertia_rpy.map(pb_vec3),
                link: j.link.clone(),
                collision: j.collision.iter().map(pb_shape).collect(),
            })
            .collect(),
        enforce_triangle_inequality: Some(r.enforce_triangle_inequality),
        base_collision: r.base_collision.iter().map(pb_shape).collect(),
        collision_ignore: r
            .collision_ignore
            .iter()
            .map(|[a, b]| pb::PartPair {
                first: a.clone(),
                second: b.clone(),
            })
            .collect(),
    }
}

fn pb_shape(s: &Shape) -> pb::Shape {
    use pb::shape::Shape as S;
    pb::Shape {
        shape: Some(match s {
            Shape::Sphere { center, radius } => S::Sphere(pb::Sphere {
                center: Some(pb_vec3(*center)),
                radius: *radius,
            }),
            Shape::Capsule { from, to, radius } => S::Capsule(pb::Capsule {
                from: Some(pb_vec3(*from)),
                to: Some(pb_vec3(*to)),
                radius: *radius,
            }),
            Shape::Box { size, center, rpy } => S::Box(pb::Box {
                size: Some(pb_vec3(*size)),
                center: Some(pb_vec3(*center)),
                rpy: Some(pb_vec3(*rpy)),
            }),
            Shape::Cylinder {
                radius,
                length,
                center,
                rpy,
            } => S::Cylinder(pb::Cylinder {
                radius: *radius,
                length: *length,
                center: Some(pb_vec3(*center)),
                rpy: Some(pb_vec3(*rpy)),
            }),
            Shape::Convex { points } => S::Convex(pb::Convex {
                points: points.iter().map(|p| pb_vec3(*p)).collect(),
            }),
            Shape::Halfspace { normal, offset } => S::Halfspace(pb::Halfspace {
                normal: Some(pb_vec3(*normal)),
                offset: *offset,
            }),
        }),
    }
}

fn pb_points2(ps: &[[f64; 2]]) -> Vec<pb::Point2> {
    ps.iter().map(|p| pb::Point2 { x: p[0], y: p[1] }).collect()
}

fn pb_cell(c: &CellSpec) -> pb::Cell {
    pb::Cell {
        obstacles: c
            .obstacles
            .iter()
            .map(|o| pb::Obstacle {
                name: o.name.clone(),
                shape: Some(pb_shape(&o.shape)),
            })
            .collect(),
        clearance: c.clearance,
        base_contacts: c.base_contacts.clone(),
        base_region: c.base_region.as_ref().map(|r| pb::BaseRegion {
            polygon: pb_points2(&r.polygon),
            exclude: r
                .exclude
                .iter()
                .map(|p| pb::Polygon { points: pb_points2(p) })
                .collect(),
            z: r.z.map(pb_range),
        }),
    }
}

fn pb_spline(s: TaskSpline) -> pb::TaskSpline {
    match s {
        TaskSpline::NotAKnot => pb::TaskSpline::NotAKnot,
        TaskSpline::Natural => pb::TaskSpline::Natural,
        TaskSpline::RestToRest => pb::TaskSpline::RestToRest,
    }
}

fn pb_manipulability(m: ManipulabilityKind) -> pb::Manipulability {
    match m {
        ManipulabilityKind::Translational => pb::Manipulability::Translational,
        ManipulabilityKind::Full => pb::Manipulability::Full,
        ManipulabilityKind::Task => pb::Manipulability::Task,
    }
}

fn pb_dynamics(d: DynamicsModel) -> pb::DynamicsModel {
    match d {
        DynamicsModel::Rigid => pb::DynamicsModel::Rigid,
        DynamicsModel::Actuated => pb::DynamicsModel::Actuated,
    }
}

pub fn pb_job_spec(s: &JobSpec) -> pb::JobSpec {
    pb::JobSpec {
        robot: Some(match &s.robot {
            RobotRef::Name(n) => pb::job_spec::Robot::RobotName(n.clone()),
            RobotRef::Inline(r) => pb::job_spec::Robot::RobotModel(pb_robot(r)),
        }),
        task: Some(pb::Task {
            points: s.task.points.as_deref().map(pb_points).unwrap_or_default(),
            samples: s.task.samples.map(|n| n as u32),
            spline: pb_spline(s.task.spline) as i32,
            path: s.task.path.as_deref().map(pb_points).unwrap_or_default(),
            orientation: s.task.orientation.as_ref().map(|o| pb::Orientation {
                axis: o.axis.map(pb_vec3),
                axes: o.axes.iter().flatten().copied().map(pb_vec3).collect(),
                rotations: o
                    .rotations
                    .iter()
                    .flatten()
                    .map(|q| pb::Quaternion {
                        w: q[0],
                        x: q[1],
                        y: q[2],
                        z: q[3],
                    })
                    .collect(),
                tolerance_deg: o.tolerance_deg,
            }),
        }),
        epsilon: s.epsilon,
        q0: s.q0.clone().unwrap_or_default(),
        dynamics: pb_dynamics(s.dynamics) as i32,
        manipulability: s
            .manipulability
            .map_or(pb::Manipulability::Unspecified, pb_manipulability) as i32,
        k: s.k.clone().unwrap_or_default(),
        initial: s.initial.map(|a| pb_placement(&Placement::from(a))),
        bounds: s.bounds.map(|b| pb::Bounds {
            beta: Some(pb_range(b.beta)),
            dx: Some(pb_range(b.dx)),
            dy: Some(pb_range(b.dy)),
            dz: Some(pb_range(b.dz)),
        }),
        optimizer: s.optimizer.map(|o| pb::Optimizer {
            patience: o.patience,
            max_cycles: o.max_cycles,
            max_evaluations: o.max_evaluations,
            seed: o.seed,
            eta: o.eta,
            directions: o.directions,
            share_k: o.share_k,
            restarts: o.restarts,
        }),
        limits: s.limits.map(|l| pb::Limits {
            velocity: l.velocity,
            effort: l.effort,
        }),
        cell: s.cell.as_ref().map(pb_cell),
        mount: s.mount.as_ref().map(pb_mount),
        tool: s.tool.as_ref().map(pb_tool),
    }
}

pub fn pb_path_figures(f: &PathFigures) -> pb::PathFigures {
    pb::PathFigures {
        energy: f.energy,
        peak_power: f.peak_power,
        min_manipulability: f.min_manipulability,
        torque_utilisation: f.torque_utilisation,
        speed_utilisation: f.speed_utilisation,
        reach_margin: f.reach_margin,
        clearance: f.clearance,
    }
}

fn pb_base_pose(b: &BasePose) -> pb::BasePose {
    pb::BasePose {
        rotation_z: b.rotation_z,
        translation: Some(pb_vec3(b.translation)),
        matrix: b.matrix.iter().flatten().copied().collect(),
    }
}

fn pb_closest_pair(c: &crate::domain::cell::ClosestPair) -> pb::ClosestPair {
    pb::ClosestPair {
        link: c.link.clone(),
        other: c.other.clone(),
        distance: c.distance,
    }
}

pub fn pb_k_optimum(k: &KOptimum) -> pb::KOptimum {
    pb::KOptimum {
        k_index: k.k_index as u32,
        k: k.k,
        placement: Some(pb_placement(&k.placement)),
        f1: k.f1,
        f2: k.f2,
        f3: k.f3,
        f4: k.f4,
        s_e: k.s_e,
        s_o: k.s_o,
        s_v: k.s_v,
        s_t: k.s_t,
        s_c: k.s_c,
        s_b: k.s_b,
        clearance_between_samples: k.clearance_between_samples.as_ref().map(pb_closest_pair),
        warnings: k.warnings.clone(),
        margins: k.margins.as_ref().map(|m| pb::CellMargins {
            clearance: m.clearance.as_ref().map(|c| pb::ClearanceMargin {
                margin: c.margin,
                sample: c.sample as u32,
                link: c.link.clone(),
                other: c.other.clone(),
            }),
            base_region: m.base_region,
            binding: m.binding.clone(),
        }),
        figures: k.figures.as_ref().map(pb_path_figures),
        cycles: k.cycles,
        evaluations: k.evaluations,
        history: k
            .history
            .iter()
            .map(|c| pb::CycleRecord {
                cycle: c.cycle,
                f3: c.f3,
                f4: c.f4,
            })
            .collect(),
        base_pose: Some(pb_base_pose(&k.base_pose)),
        shared_from: k.shared_from,
        rotations: k.rotations.map(|r| pb::RotationFamily {
            gamma_lower: r.gamma[0],
            gamma_upper: r.gamma[1],
        }),
        termination: match k.termination {
            Termination::Patience => pb::Termination::Patience,
            Termination::NoTunnelPoint => pb::Termination::NoTunnelPoint,
            Termination::MaxCycles => pb::Termination::MaxCycles,
            Termination::MaxEvaluations => pb::Termination::MaxEvaluations,
            Termination::Cancelled => pb::Termination::Cancelled,
            Termination::Timeout => pb::Termination::Timeout,
        } as i32,
    }
}

fn pb_best(b: &BestResult) -> pb::BestResult {
    pb::BestResult {
        optimum: Some(pb_k_optimum(&b.optimum)),
        trajectory: b
            .trajectory
            .iter()
            .map(|p| pb::TrajectoryPoint {
                t: p.t,
                q: p.q.clone(),
                qd: p.qd.clone(),
                tau: p.tau.clone(),
                manipulability: p.manipulability,
            })
            .collect(),
    }
}

fn pb_tool(t: &ToolSpec) -> pb::Tool {
    pb::Tool {
        point: Some(pb_vec3(t.point)),
        axis: t.axis.map(pb_vec3),
    }
}

fn pb_mount(m: &Mount) -> pb::Mount {
    pb::Mount {
        mount: Some(match m {
            Mount::Named(n) => pb::mount::Mount::Name(match n {
                MountName::Floor => pb::MountName::Floor,
                MountName::Ceiling => pb::MountName::Ceiling,
                MountName::Wall => pb::MountName::Wall,
            } as i32),
            Mount::Pose(p) => pb::mount::Mount::Pose(pb::MountPose {
                rpy: Some(pb_vec3(p.rpy)),
                xyz: Some(pb_vec3(p.xyz)),
            }),
        }),
    }
}

fn pb_rank_by(r: RankBy) -> pb::RankBy {
    match r {
        RankBy::Energy => pb::RankBy::Energy,
        RankBy::PeakPower => pb::RankBy::PeakPower,
        RankBy::MinManipulability => pb::RankBy::MinManipulability,
        RankBy::TorqueUtilisation => pb::RankBy::TorqueUtilisation,
    }
}

/// A study's job document as a message (without a robot where it leaves the robot to the candidates).
fn study_job(doc: &Value) -> Option<pb::JobSpec> {
    let has_robot = doc.get("robot").is_some();
    let mut d = doc.clone();
    if !has_robot {
        d["robot"] = json!("");
    }
    let j: JobSpec = crate::domain::error::from_json_value(d).ok()?;
    let mut m = pb_job_spec(&j);
    if !has_robot {
        m.robot = None;
    }
    Some(m)
}

pub fn pb_study(s: &Study) -> pb::Study {
    let spec = &s.spec;
    let job = study_job(&spec.job);
    pb::Study {
        id: s.record.id.clone(),
        status: match s.status {
            StudyStatus::Queued => pb::StudyStatus::Queued,
            StudyStatus::Running => pb::StudyStatus::Running,
            StudyStatus::Succeeded => pb::StudyStatus::Succeeded,
            StudyStatus::Cancelled => pb::StudyStatus::Cancelled,
        } as i32,
        created_at: s.record.created_at.clone(),
        spec: Some(pb::StudySpec {
            job,
            candidates: spec
                .candidates
                .iter()
                .map(|c| pb::Candidate {
                    robot: Some(match &c.robot {
                        RobotRef::Name(n) => pb::candidate::Robot::RobotName(n.clone()),
                        RobotRef::Inline(r) => pb::candidate::Robot::RobotModel(pb_robot(r)),
                    }),
                    mount: c.mount.as_ref().map(pb_mount),
                    tool: c.tool.as_ref().map(pb_tool),
                })
                .collect(),
            rank_by: pb_rank_by(spec.rank_by) as i32,
        }),
        cancel_requested: s.record.cancel_requested,
        candidates: s
            .record
            .jobs
            .iter()
            .zip(&spec.candidates)
            .enumerate()
            .map(|(i, (j, c))| pb::StudyCandidate {
                candidate: i as u32,
                robot: c.robot_name(),
                job: j.id.clone(),
                status: pb_status(j.status) as i32,
                progress: Some(pb_progress(&j.progress)),
            })
            .collect(),
        result: s.result.as_ref().map(|r| pb::StudyResult {
            rank_by: pb_rank_by(r.rank_by) as i32,
            ranking: r
                .ranking
                .iter()
                .map(|c| pb::RankedCandidate {
                    candidate: c.candidate as u32,
                    robot: c.robot.clone(),
                    mount: c.mount.as_ref().map(pb_mount),
                    feasible: c.feasible,
                    figures: c.figures.as_ref().map(pb_path_figures),
                    pareto: c.pareto,
                    best: c.best.as_ref().map(pb_best),
                    job: c.job.clone().unwrap_or_default(),
                    reason: c.reason.clone(),
                })
                .collect(),
            pareto: r.pareto.clone(),
        }),
    }
}

pub fn pb_result(r: &SolveResult) -> pb::JobResult {
    pb::JobResult {
        reference: Some(pb::ReferenceResult {
            placement: Some(pb_placement(&r.reference.placement)),
            f1: r.reference.f1,
            f2: r.reference.f2,
            searched: r.reference.searched,
        }),
        per_k: r.per_k.iter().map(pb_k_optimum).collect(),
        best: Some(pb_best(&r.best)),
        dynamics: pb_dynamics(r.dynamics) as i32,
        spline: r.spline.map_or(pb::TaskSpline::Unspecified, pb_spline) as i32,
        manipulability: pb_manipulability(r.manipulability) as i32,
    }
}

pub fn pb_evaluate(r: &EvaluateReport) -> pb::EvaluateResponse {
    pb::EvaluateResponse {
        placement: Some(pb_placement(&r.placement)),
        f1: r.f1,
        f2: r.f2,
        s_e: r.s_e,
        s_o: r.s_o,
        feasible: r.feasible,
        dynamics: pb_dynamics(r.dynamics) as i32,
        manipulability: pb_manipulability(r.manipulability) as i32,
        spline: r.spline.map_or(pb::TaskSpline::Unspecified, pb_spline) as i32,
        reference: r.reference.as_ref().map(|x: &ReferenceReport| pb::ReferenceReport {
            placement: Some(pb_placement(&x.placement)),
            f1: x.f1,
            f2: x.f2,
            s_e: x.s_e,
            s_o: x.s_o,
            feasible: x.feasible,
            f4: x.f4,
            s_v: x.s_v,
            s_t: x.s_t,
            s_c: x.s_c,
            s_b: x.s_b,
        }),
        s_v: r.s_v,
        s_t: r.s_t,
        s_c: r.s_c,
        s_b: r.s_b,
        summary: Some(pb_summary(&r.summary)),
        samples: r
            .samples
            .iter()
            .map(|s| pb::Sample {
                t: s.t,
                target: Some(pb_vec3(s.target)),
                q: s.q.clone(),
                qd: s.qd.clone(),
                qdd: s.qdd.clone(),
                tau: s.tau.clone(),
                manipulability: s.manipulability,
                ik_error: s.ik_error,
                tool_axis: Some(pb_vec3(s.tool_axis)),
                orientation_error: s.orientation_error,
                required_axis: s.required_axis.map(pb_vec3),
                violations: s.violations.iter().map(pb_violation).collect(),
                clearance: s.clearance,
                closest: s.closest.as_ref().map(pb_closest_pair),
                closest_points: s.closest_points.iter().flatten().map(|p| pb_vec3(*p)).collect(),
            })
            .collect(),
    }
}

fn pb_violation_kind(k: ViolationKind) -> pb::ViolationKind {
    match k {
        ViolationKind::Reach => pb::ViolationKind::Reach,
        ViolationKind::JointLimit => pb::ViolationKind::JointLimit,
        ViolationKind::Orientation => pb::ViolationKind::Orientation,
        ViolationKind::Velocity => pb::ViolationKind::Velocity,
        ViolationKind::Effort => pb::ViolationKind::Effort,
        ViolationKind::Collision => pb::ViolationKind::Collision,
        ViolationKind::BaseRegion => pb::ViolationKind::BaseRegion,
    }
}

fn pb_violation(v: &Violation) -> pb::Violation {
    pb::Violation {
        kind: pb_violation_kind(v.kind) as i32,
        joint: v.joint.map(|j| j as u32),
        value: v.value,
        limit: v.limit,
        link: v.link.clone(),
        other: v.other.clone(),
    }
}

fn pb_summary(s: &ViolationSummary) -> pb::ViolationSummary {
    let c = &s.by_kind;
    pb::ViolationSummary {
        failing_samples: s.failing_samples as u32,
        by_kind: Some(pb::ViolationCounts {
            reach: c.reach as u32,
            joint_limit: c.joint_limit as u32,
            orientation: c.orientation as u32,
            velocity: c.velocity as u32,
            effort: c.effort as u32,
            collision: c.collision as u32,
            base_region: c.base_region as u32,
        }),
        worst: s.worst.as_ref().map(|w| pb::WorstViolation {
            sample: w.sample as u32,
            t: w.t,
            kind: pb_violation_kind(w.kind) as i32,
            joint: w.joint.map(|j| j as u32),
            value: w.value,
            limit: w.limit,
            relative_excess: w.relative_excess,
            link: w.link.clone(),
            other: w.other.clone(),
        }),
    }
}

pub fn pb_status(s: JobStatus) -> pb::JobStatus {
    match s {
        JobStatus::Queued => pb::JobStatus::Queued,
        JobStatus::Running => pb::JobStatus::Running,
        JobStatus::Succeeded => pb::JobStatus::Succeeded,
        JobStatus::Failed => pb::JobStatus::Failed,
        JobStatus::Cancelled => pb::JobStatus::Cancelled,
    }
}

pub fn status_in(s: i32) -> Result<Option<JobStatus>, SpecError> {
    Ok(
        match pb::JobStatus::try_from(s).map_err(|_| unknown_enum("status", s))? {
            pb::JobStatus::Unspecified => None,
            pb::JobStatus::Queued => Some(JobStatus::Queued),
            pb::JobStatus::Running => Some(JobStatus::Running),
            pb::JobStatus::Succeeded => Some(JobStatus::Succeeded),
            pb::JobStatus::Failed => Some(JobStatus::Failed),
            pb::JobStatus::Cancelled => Some(JobStatus::Cancelled),
        },
    )
}

fn pb_failure(f: &JobFailure) -> pb::JobFailure {
    pb::JobFailure {
        code: f.code.clone(),
        message: f.message.clone(),
        field: f.field.clone().unwrap_or_default(),
        best_so_far: f.best_so_far.as_ref().map(|b| pb::BestSoFar {
            per_k: b.per_k.iter().map(pb_k_optimum).collect(),
            best: b.best.as_ref().map(|p| pb::BestPlacement {
                k_index: p.k_index as u32,
                k: p.k,
                placement: Some(pb_placement(&p.placement)),
                f3: p.f3,
                f4: p.f4,
            }),
        }),
    }
}

fn pb_progress(p: &JobProgress) -> pb::JobProgress {
    pb::JobProgress {
        k_total: p.k_total,
        k_done: p.k_done,
        cycles: p.cycles,
        evaluations: p.evaluations,
        best_f4: p.best_f4,
    }
}

pub fn timestamp(s: &str) -> Option<prost_types::Timestamp> {
    humantime::parse_rfc3339(s).ok().map(prost_types::Timestamp::from)
}

/// A job; `full` includes its document and result (not in lists).
pub fn pb_job(r: &JobRecord, full: bool) -> pb::Job {
    let spec = full
        .then(|| serde_json::from_value::<JobSpec>(r.spec.clone()).ok())
        .flatten()
        .map(|s| pb_job_spec(&s));
    let result = full
        .then(|| {
            r.result
                .as_ref()
                .and_then(|v| serde_json::from_value::<SolveResult>(v.clone()).ok())
        })
        .flatten()
        .map(|s| pb_result(&s));
    pb::Job {
        id: r.id.clone(),
        status: pb_status(r.status) as i32,
        spec,
        created_at: timestamp(&r.created_at),
        started_at: r.started_at.as_deref().and_then(timestamp),
        finished_at: r.finished_at.as_deref().and_then(timestamp),
        progress: Some(pb_progress(&r.progress)),
        result,
        error: r.error.as_ref().map(pb_failure),
        cancel_requested: r.cancel_requested,
        attempts: r.attempts,
        idempotency_key: r.idempotency_key.clone().unwrap_or_default(),
    }
}

pub fn pb_event(e: &StoredEvent) -> pb::JobEvent {
    use pb::job_event::Event;
    let event = match e.kind {
        EventKind::Iteration => serde_json::from_value::<IterationEvent>(e.data.clone()).ok().map(|i| {
            Event::Iteration(pb::IterationEvent {
                k_index: i.k_index as u32,
                k: i.k,
                cycle: i.cycle,
                phase: match i.phase {
                    Phase::Feasibility => pb::Phase::Feasibility,
                    Phase::Minimization => pb::Phase::Minimization,
                    Phase::Tunneling => pb::Phase::Tunneling,
                } as i32,
                f3: i.f3,
                f4: i.f4,
                best_f4: i.best_f4,
                placement: Some(pb_placement(&i.placement)),
                evaluations: i.evaluations,
                step: i.step,
                cycle_end: i.cycle_end,
            })
        }),
        EventKind::KDone => serde_json::from_value::<KOptimum>(e.data.clone())
            .ok()
            .map(|k| Event::KDone(pb_k_optimum(&k))),
        EventKind::Status => serde_json::from_value::<StatusChange>(e.data.clone()).ok().map(|s| {
            Event::Status(pb::StatusEvent {
                status: pb_status(s.status) as i32,
                reason: s.reason.unwrap_or_default(),
                error: s.error.as_ref().map(pb_failure),
            })
        }),
    };
    pb::JobEvent {
        job_id: e.job_id.clone(),
        sequence: e.seq,
        time: timestamp(&e.created_at),
        event,
    }
}

pub fn pb_imported(i: &Imported) -> pb::ImportRobotResponse {
    let r = &i.report;
    pb::ImportRobotResponse {
        robot: Some(pb_robot(&i.robot)),
        report: Some(pb::ImportReport {
            base: r.base.clone(),
            tip: r.tip.clone(),
            joints: r.joints.clone(),
            merged_links: r
                .merged_links
                .iter()
                .map(|[link, into]| pb::MergedLink {
                    link: link.clone(),
                    into: into.clone(),
                })
                .collect(),
            held_joints: r.held_joints.clone(),
            massless_links: r.massless_links.clone(),
            ignored_links: r.ignored_links.clone(),
            notes: r.notes.clone(),
            collision: r
                .collision
                .iter()
                .map(|c| pb::CollisionImport {
                    link: c.link.clone(),
                    index: c.index as u32,
                    part: c.part.clone(),
                    shape: c.shape.clone(),
                    file: c.file.clone().unwrap_or_default(),
                    vertices: c.vertices.map(|v| v as u32),
                    note: c.note.clone().unwrap_or_default(),
                })
                .collect(),
            disabled_pairs: r
                .disabled_pairs
                .iter()
                .map(|d| pb::DisabledPair {
                    first: d.links[0].clone(),
                    second: d.links[1].clone(),
                    reason: d.reason.clone(),
                })
                .collect(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::report::evaluate_report;

    fn glue(orientation: Value) -> JobSpec {
        let mut v: Value = serde_json::from_str(include_str!("../../../examples/ur5e-glue-bead.json")).unwrap();
        v["task"]["orientation"] = orientation;
        let mut ur = serde_json::to_value(Robot::builtin("ur5e").unwrap()).unwrap();
        ur["tool_axis"] = json!([0.0, 0.6, 0.8]);
        v["robot"] = ur;
        v["manipulability"] = json!("task");
        crate::domain::error::from_json_value(v).unwrap()
    }

    #[test]
    fn orientation_fields_survive_the_protobuf_round_trip() {
        for o in [
            json!({"axis": [0.0, 0.0, -1.0], "tolerance_deg": 2.0}),
            json!({"axes": [[0.0, 0.0, -1.0], [0.1, 0.0, -1.0], [0.0, 0.1, -1.0], [0.0, 0.0, -1.0]], "tolerance_deg": 3.0}),
            json!({"rotations": [[0.0, 1.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.6, 0.8, 0.0], [0.0, 0.6, 0.8, 0.0]], "tolerance_deg": 1.0}),
        ] {
            let spec = glue(o);
            assert_eq!(job_spec(Some(&pb_job_spec(&spec))).unwrap(), spec);
        }
        // Without the field, `manipulability` stays unset (its default depends on the task).
        let mut spec = glue(json!({"axis": [0.0, 0.0, -1.0], "tolerance_deg": 2.0}));
        spec.manipulability = None;
        let back = job_spec(Some(&pb_job_spec(&spec))).unwrap();
        assert_eq!(back.manipulability, None);
    }

    #[test]
    fn a_protobuf_job_with_a_bad_quaternion_names_the_field() {
        let spec = glue(json!({"axis": [0.0, 0.0, -1.0], "tolerance_deg": 2.0}));
        let mut m = pb_job_spec(&spec);
        let o = m.task.as_mut().unwrap().orientation.as_mut().unwrap();
        o.axis = None;
        o.rotations = vec![
            pb::Quaternion {
                w: 0.9,
                x: 0.0,
                y: 0.0,
                z: 0.0
            };
            4
        ];
        let e = job_spec(Some(&m)).unwrap().problem().unwrap_err();
        assert_eq!(e.field, "task.orientation.rotations[0]");
    }

    #[test]
    fn the_evaluate_response_carries_s_o_and_the_tool_axes() {
        let spec = glue(json!({"axis": [0.0, 0.0, -1.0], "tolerance_deg": 2.0}));
        let report = evaluate_report(&spec, None).unwrap();
        let r = pb_evaluate(&report);
        assert_eq!(r.s_o, report.s_o);
        assert_eq!(r.manipulability, pb::Manipulability::Task as i32);
        for (a, b) in r.samples.iter().zip(&report.samples) {
            let t = a.tool_axis.as_ref().unwrap();
            assert_eq!([t.x, t.y, t.z], b.tool_axis);
            assert_eq!(a.orientation_error, b.orientation_error);
            assert!(a.orientation_error.is_some());
            let w = a.required_axis.as_ref().unwrap();
            assert_eq!(Some([w.x, w.y, w.z]), b.required_axis);
        }
    }
}
