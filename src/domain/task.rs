//! The task (Eq. 5): the tool-point path to follow, as N timed samples, and its placement (Eq. 6); and
//! the tool orientation a task may require at every sample (beyond the paper; docs/method.md §9.15).

use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use super::error::SpecError;
use super::spline::{CubicSpline, TaskSpline};

/// Most samples a task may have.
pub const MAX_SAMPLES: usize = 10_000;
/// Most reference points a task may have.
pub const MAX_POINTS: usize = 10_000;

/// A task as a JSON document: reference points interpolated to `samples` points, or the samples themselves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// Reference points `[t, x, y, z]` (s, m), t strictly increasing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub points: Option<Vec<[f64; 4]>>,
    /// N, the number of equally spaced samples from t₀ to t_f (with `points`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<usize>,
    /// How the reference points are interpolated (with `points`).
    #[serde(default)]
    pub spline: TaskSpline,
    /// The samples `[t, x, y, z]` given directly, used as they are (instead of `points` and `samples`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<Vec<[f64; 4]>>,
    /// The tool orientation required at every sample, in the task frame (beyond the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation: Option<OrientationSpec>,
}

/// A tool-orientation requirement: exactly one of `axis`, `axes` and `rotations`, and the tolerance.
/// Directions and rotations are in the task frame, so they turn with β like the points (Eq. 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct OrientationSpec {
    /// The direction the tool axis must point along at every sample; rotation about it is free (5-DOF).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<[f64; 3]>,
    /// One tool-axis direction per reference point (per sample with `path`), interpolated between
    /// neighbouring points along the great circle by the sample time's fraction between theirs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axes: Option<Vec<[f64; 3]>>,
    /// One tool-frame rotation per reference point (per sample with `path`) as a unit quaternion
    /// `[qw, qx, qy, qz]`, interpolated by slerp in the same way (6-DOF task).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotations: Option<Vec<[f64; 4]>>,
    /// Largest accepted angular miss (degrees, in (0, 180)): the angle between the reached and the
    /// required tool axis, or the rotation angle between the reached and the required tool frame.
    pub tolerance_deg: f64,
}

/// What a sample requires of the tool's orientation, in the task frame before placement.
#[derive(Debug, Clone)]
pub enum Required {
    /// The tool axis's direction (unit vectors), one per sample.
    Axes(Vec<Vector3<f64>>),
    /// The tool frame's rotation, one per sample.
    Rotations(Vec<UnitQuaternion<f64>>),
}

/// A validated orientation requirement.
#[derive(Debug, Clone)]
pub struct Orientation {
    pub required: Required,
    /// Tolerance on the angular miss (rad).
    pub tolerance: f64,
}

impl Orientation {
    /// Rows of the task's Jacobian for the orientation part: 2 for an axis, 3 for a full rotation.
    pub fn rows(&self) -> usize {
        match self.required {
            Required::Axes(_) => 2,
            Required::Rotations(_) => 3,
        }
    }
}

/// A validated task: sample times and tool-point targets in the world frame before placement.
#[derive(Debug, Clone)]
pub struct Task {
    pub times: Vec<f64>,
    pub points: Vec<Vector3<f64>>,
    /// The tool orientation every sample requires; `None`: the paper's position-only task.
    pub orientation: Option<Orientation>,
}

impl Task {
    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Interpolate reference points `(t, x, y, z)` with a cubic spline per coordinate and sample it at
    /// `n` equally spaced times (docs/method.md §2).
    pub fn from_points(points: &[[f64; 4]], n: usize, spline: TaskSpline) -> Task {
        let t: Vec<f64> = points.iter().map(|p| p[0]).collect();
        let fits: Vec<CubicSpline> = (1..4)
            .map(|c| {
                let y: Vec<f64> = points.iter().map(|p| p[c]).collect();
                CubicSpline::fit(&t, &y, spline.end_condition())
            })
            .collect();
        let times = sample_times(t[0], t[t.len() - 1], n);
        let points = times
            .iter()
            .map(|&ti| Vector3::new(fits[0].eval(ti).0, fits[1].eval(ti).0, fits[2].eval(ti).0))
            .collect();
        Task {
            times,
            points,
            orientation: None,
        }
    }
}

/// `n` equally spaced times from t0 to tf, the last one tf exactly.
fn sample_times(t0: f64, tf: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| {
            if i + 1 == n {
                tf
            } else {
                t0 + (tf - t0) * i as f64 / (n - 1) as f64
            }
        })
        .collect()
}

/// The unit vector a fraction `f` of the way from unit `a` to unit `b` along their great circle (slerp);
/// `a` and `b` must not be antipodal.
pub fn slerp_axis(a: &Vector3<f64>, b: &Vector3<f64>, f: f64) -> Vector3<f64> {
    let omega = a.cross(b).norm().atan2(a.dot(b));
    if omega < 1e-12 {
        return *a;
    }
    let v = (a * ((1.0 - f) * omega).sin() + b * (f * omega).sin()) / omega.sin();
    v / v.norm()
}

/// Quaternion slerp along the shorter arc (q and −q are the same rotation).
pub fn slerp_rotation(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, f: f64) -> UnitQuaternion<f64> {
    let (va, mut vb) = (a.coords, b.coords);
    if va.dot(&vb) < 0.0 {
        vb = -vb;
    }
    let omega = (va - vb).norm().atan2((va + vb).norm()) * 2.0;
    let v: Vector4<f64> = if omega < 1e-12 {
        va
    } else {
        (va * ((1.0 - f) * omega).sin() + vb * (f * omega).sin()) / omega.sin()
    };
    UnitQuaternion::new_normalize(Quaternion::from(v))
}

/// For each sample time, the index k of the reference interval [t_k, t_{k+1}] holding it and the
/// fraction of the way through it.
fn brackets(ref_times: &[f64], times: &[f64]) -> Vec<(usize, f64)> {
    let last = ref_times.len() - 2;
    times
        .iter()
        .map(|&t| {
            let k = ref_times[1..=last].partition_point(|&tk| tk <= t);
            let f = ((t - ref_times[k]) / (ref_times[k + 1] - ref_times[k])).clamp(0.0, 1.0);
            (k, f)
        })
        .collect()
}

/// Angle of the shorter arc between unit vectors (rad), accurate near 0 and π alike.
pub fn angle_between(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

/// A finite, non-zero direction, normalised.
fn unit_axis(field: &str, a: &[f64; 3]) -> Result<Vector3<f64>, SpecError> {
    let v = Vector3::from(*a);
    let norm = v.norm();
    if !a.iter().all(|c| c.is_finite()) {
        return Err(SpecError::new(field, format!("{a:?} is not a finite vector")));
    }
    if norm < 1e-9 {
        return Err(SpecError::new(
            field,
            format!("{a:?} has length {norm}: a direction needs a non-zero vector"),
        ));
    }
    Ok(v / norm)
}

/// Largest departure from unit length accepted of a quaternion.
pub const QUATERNION_UNIT_TOLERANCE: f64 = 1e-6;

fn unit_quaternion(field: &str, q: &[f64; 4]) -> Result<UnitQuaternion<f64>, SpecError> {
    if !q.iter().all(|c| c.is_finite()) {
        return Err(SpecError::new(field, format!("{q:?} is not a finite quaternion")));
    }
    let norm = Vector4::from(*q).norm();
    if (norm - 1.0).abs() > QUATERNION_UNIT_TOLERANCE {
        return Err(SpecError::new(
            field,
            format!(
                "[qw, qx, qy, qz] = {q:?} has norm {norm}: a rotation needs a unit quaternion (within \
                 {QUATERNION_UNIT_TOLERANCE}); divide it by its norm"
            ),
        ));
    }
    Ok(UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3])))
}

impl OrientationSpec {
    /// Check the requirement and give it per sample: `ref_times` are the times of the reference points
    /// (one requirement each) and `times` the sample times, or `None` when the requirements are per
    /// sample already (a `path`). Field names are relative to the task.
    fn validate(&self, ref_times: Option<&[f64]>, times: &[f64]) -> Result<Orientation, SpecError> {
        let tol = self.tolerance_deg;
        if !(tol.is_finite() && tol > 0.0 && tol < 180.0) {
            return Err(SpecError::new(
                "orientation.tolerance_deg",
                format!("must be a number of degrees in (0, 180), got {tol}"),
            ));
        }
        let given = [self.axis.is_some(), self.axes.is_some(), self.rotations.is_some()];
        if given.iter().filter(|g| **g).count() != 1 {
            return Err(SpecError::new(
                "orientation",
                "give exactly one of `axis`, `axes` (one per point) and `rotations` (one per point)",
            ));
        }
        let (what, count) = match ref_times {
            Some(t) => ("reference points (`points`)", t.len()),
            None => ("samples (`path`)", times.len()),
        };
        let check_count = |field: &str, n: usize| {
            if n != count {
                Err(SpecError::new(
                    format!("orientation.{field}"),
                    format!("has {n} entries, the task has {count} {what}: give one per point"),
                ))
            } else {
                Ok(())
            }
        };
        let required = if let Some(a) = &self.axis {
            let a = unit_axis("orientation.axis", a)?;
            Required::Axes(vec![a; times.len()])
        } else if let Some(axes) = &self.axes {
            check_count("axes", axes.len())?;
            let mut unit = Vec::with_capacity(axes.len());
            for (i, a) in axes.iter().enumerate() {
                let field = format!("orientation.axes[{i}]");
                let a = unit_axis(&field, a)?;
                if let Some(prev) = unit.last() {
                    // Antipodal neighbours have no unique great circle between them.
                    if angle_between(prev, &a) > std::f64::consts::PI - 1e-6 {
                        return Err(SpecError::new(
                            field,
                            format!(
                                "points the opposite way to axes[{}]: the great circle between them is \
                                 undefined; add a point in between",
                                i - 1
                            ),
                        ));
                    }
                }
                unit.push(a);
            }
            Required::Axes(match ref_times {
                None => unit,
                Some(rt) => brackets(rt, times)
                    .into_iter()
                    .map(|(k, f)| slerp_axis(&unit[k], &unit[k + 1], f))
                    .collect(),
            })
        } else {
            let rotations = self.rotations.as_deref().unwrap_or_default();
            check_count("rotations", rotations.len())?;
            let quats = rotations
                .iter()
                .enumerate()
                .map(|(i, q)| unit_quaternion(&format!("orientation.rotations[{i}]"), q))
                .collect::<Result<Vec<_>, _>>()?;
            let per_sample = match ref_times {
                None => quats,
                Some(rt) => brackets(rt, times)
                    .into_iter()
                    .map(|(k, f)| slerp_rotation(&quats[k], &quats[k + 1], f))
                    .collect(),
            };
            Required::Rotations(per_sample)
        };
        Ok(Orientation {
            required,
            tolerance: tol.to_radians(),
        })
    }
}

fn check_timed_points(field: &str, pts: &[[f64; 4]], max: usize) -> Result<(), SpecError> {
    if pts.len() < 2 {
        return Err(SpecError::new(
            field,
            format!("needs at least 2 points, got {}", pts.len()),
        ));
    }
    if pts.len() > max {
        return Err(SpecError::new(
            field,
            format!("at most {max} points are accepted, got {}", pts.len()),
        ));
    }
    for (i, p) in pts.iter().enumerate() {
        for (c, v) in p.iter().enumerate() {
            if !v.is_finite() {
                return Err(SpecError::new(
                    format!("{field}[{i}][{c}]"),
                    format!("{v} is not a finite number"),
                ));
            }
        }
        if i > 0 && p[0] <= pts[i - 1][0] {
            return Err(SpecError::new(
                format!("{field}[{i}][0]"),
                format!(
                    "times must be strictly increasing: t = {} follows t = {}",
                    p[0],
                    pts[i - 1][0]
                ),
            ));
        }
    }
    Ok(())
}

impl TaskSpec {
    pub fn validate(&self) -> Result<Task, SpecError> {
        match (&self.points, &self.path) {
            (Some(_), Some(_)) => Err(SpecError::new(
                "path",
                "give either `points` (with `samples`) or `path`, not both",
            )),
            (None, None) => Err(SpecError::new(
                "points",
                "a task needs `points` (with `samples`) or `path`",
            )),
            (None, Some(path)) => {
                if self.samples.is_some() {
                    return Err(SpecError::new(
                        "samples",
                        "`samples` goes with `points`; a `path` is used as given",
                    ));
                }
                check_timed_points("path", path, MAX_SAMPLES)?;
                let times: Vec<f64> = path.iter().map(|p| p[0]).collect();
                let orientation = match &self.orientation {
                    Some(o) => Some(o.validate(None, &times)?),
                    None => None,
                };
                Ok(Task {
                    points: path.iter().map(|p| Vector3::new(p[1], p[2], p[3])).collect(),
                    times,
                    orientation,
                })
            }
            (Some(points), None) => {
                check_timed_points("points", points, MAX_POINTS)?;
                let n = self
                    .samples
                    .ok_or_else(|| SpecError::new("samples", "required with `points`"))?;
                if !(2..=MAX_SAMPLES).contains(&n) {
                    return Err(SpecError::new(
                        "samples",
                        format!("must be between 2 and {MAX_SAMPLES}, got {n}"),
                    ));
                }
                let mut task = Task::from_points(points, n, self.spline);
                if let Some(o) = &self.orientation {
                    let ref_times: Vec<f64> = points.iter().map(|p| p[0]).collect();
                    task.orientation = Some(o.validate(Some(&ref_times), &task.times)?);
                }
                Ok(task)
            }
        }
    }
}

/// The design vector x = (β, δx, δy, δz) of Eq. 6: the task is turned by β about the world z axis and
/// moved by δ.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "[f64; 4]", into = "[f64; 4]")]
pub struct Placement {
    pub beta: f64,
    pub delta: Vector3<f64>,
}

impl From<[f64; 4]> for Placement {
    fn from(x: [f64; 4]) -> Self {
        Placement {
            beta: x[0],
            delta: Vector3::new(x[1], x[2], x[3]),
        }
    }
}

impl From<Placement> for [f64; 4] {
    fn from(p: Placement) -> Self {
        [p.beta, p.delta.x, p.delta.y, p.delta.z]
    }
}

/// OpenAPI schema: a placement is the JSON array `[β, δx, δy, δz]` (rad, m).
impl utoipa::PartialSchema for Placement {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        utoipa::openapi::schema::ArrayBuilder::new()
            .items(utoipa::openapi::ObjectBuilder::new().schema_type(utoipa::openapi::schema::Type::Number))
            .min_items(Some(4))
            .max_items(Some(4))
            .description(Some(
                "Design vector [β, δx, δy, δz]: rotation about z (rad) and translation (m)",
            ))
            .into()
    }
}
impl utoipa::ToSchema for Placement {}

impl Placement {
    #[inline]
    pub fn rotation(&self) -> Matrix3<f64> {
        let (s, c) = self.beta.sin_cos();
        Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    }

    /// p' = Rz(β)·p + δ (Eq. 6).
    #[inline]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation() * p + self.delta
    }

    /// The equivalent move of the robot base for a task that cannot move: the exact inverse transform,
    /// Rz(−β) and −Rz(−β)·δ (docs/method.md §3; the paper's (−β, −δ) holds only for β = 0), for a robot whose
    /// frame 0 is the world frame.
    pub fn base_pose(&self) -> BasePose {
        self.base_pose_from(None)
    }

    /// The same for a robot whose frame 0 sits at `robot_base` in the world (its model's `base`): the
    /// robot, turned by −β about the world's vertical axis and moved by −Rz(−β)·δ, gets frame 0 at
    /// T⁻¹·B, which sees the unmoved task as frame B saw the placed one.
    pub fn base_pose_from(&self, robot_base: Option<&Isometry3<f64>>) -> BasePose {
        let inv = Rotation3::from_axis_angle(&Vector3::z_axis(), -self.beta);
        let to_origin = -(inv * self.delta);
        // T⁻¹·B as a rotation matrix and a translation (without a base, T⁻¹ itself, bit for bit).
        let (r, t) = match robot_base {
            Some(b) => (
                inv.matrix() * b.rotation.to_rotation_matrix().matrix(),
                inv * b.translation.vector + to_origin,
            ),
            None => (*inv.matrix(), to_origin),
        };
        BasePose {
            rotation_z: -self.beta,
            translation: [t.x, t.y, t.z],
            matrix: [
                [r[(0, 0)], r[(0, 1)], r[(0, 2)], t.x],
                [r[(1, 0)], r[(1, 1)], r[(1, 2)], t.y],
                [r[(2, 0)], r[(2, 1)], r[(2, 2)], t.z],
                [0.0, 0.0, 0.0, 1.0],
            ],
        }
    }
}

/// Where the robot base goes, in the task's frame, to see the task as placed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct BasePose {
    /// Rotation of the base about the vertical axis (rad).
    pub rotation_z: f64,
    /// Position of the base origin (m).
    pub translation: [f64; 3],
    /// The same as a row-major homogeneous transform.
    pub matrix: [[f64; 4]; 4],
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(points: Vec<[f64; 4]>, n: usize) -> TaskSpec {
        TaskSpec {
            points: Some(points),
            samples: Some(n),
            spline: TaskSpline::NotAKnot,
            path: None,
            orientation: None,
        }
    }

    #[test]
    fn samples_are_equally_spaced_and_pass_through_the_ends() {
        let t = spec(
            vec![
                [0.0, 0.4, 0.1, 0.0],
                [1.0, 0.4, 0.0, 0.0],
                [2.0, 0.4, 0.0, -0.4],
                [3.0, 0.4, -0.3, -0.4],
            ],
            7,
        )
        .validate()
        .unwrap();
        assert_eq!(t.len(), 7);
        assert_eq!(t.times[0], 0.0);
        assert_eq!(t.times[6], 3.0);
        assert!((t.times[3] - 1.5).abs() < 1e-15);
        assert!((t.points[0] - Vector3::new(0.4, 0.1, 0.0)).norm() < 1e-15);
        assert!((t.points[6] - Vector3::new(0.4, -0.3, -0.4)).norm() < 1e-15);
        assert!((t.points[2] - Vector3::new(0.4, 0.0, 0.0)).norm() < 1e-14);
    }

    #[test]
    fn validation_names_the_field() {
        let e = spec(vec![[0.0, 0.0, 0.0, 0.0]], 10).validate().unwrap_err();
        assert_eq!(e.field, "points");
        let e = spec(vec![[0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]], 10)
            .validate()
            .unwrap_err();
        assert_eq!(e.field, "points[1][0]");
        let e = spec(vec![[0.0, 0.0, 0.0, 0.0], [1.0, f64::INFINITY, 0.0, 0.0]], 10)
            .validate()
            .unwrap_err();
        assert_eq!(e.field, "points[1][1]");
        let e = spec(vec![[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]], 1)
            .validate()
            .unwrap_err();
        assert_eq!(e.field, "samples");
        let e = spec(vec![[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]], MAX_SAMPLES + 1)
            .validate()
            .unwrap_err();
        assert!(e.message.contains("10000"), "{e}");
        let mut s = spec(vec![[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]], 5);
        s.samples = None;
        assert_eq!(s.validate().unwrap_err().field, "samples");
        let direct = TaskSpec {
            points: None,
            samples: None,
            spline: TaskSpline::NotAKnot,
            path: Some(vec![[0.0, 0.1, 0.2, 0.3], [0.5, 0.1, 0.2, 0.4], [0.7, 0.1, 0.2, 0.5]]),
            orientation: None,
        };
        assert_eq!(direct.validate().unwrap().len(), 3);
    }

    #[test]
    fn base_pose_is_the_exact_inverse_of_the_placement() {
        let x = Placement::from([0.391, 0.101, 0.169, 0.418]);
        let b = x.base_pose();
        let m = nalgebra::Matrix4::from_fn(|r, c| b.matrix[r][c]);
        let p = Vector3::new(0.3, -0.2, 0.1);
        let moved = x.apply(&p);
        let back = m * nalgebra::Vector4::new(moved.x, moved.y, moved.z, 1.0);
        assert!((back.xyz() - p).norm() < 1e-15);
        // The paper's (−β, −δ) is only right without rotation.
        let naive = Rotation3::from_axis_angle(&Vector3::z_axis(), -x.beta) * moved - x.delta;
        assert!((naive - p).norm() > 1e-3);
    }

    #[test]
    fn base_pose_of_a_moved_robot_sees_the_task_as_the_placed_one() {
        // A robot standing at B (turned and lifted): after the base move, the unmoved task is where the
        // placed task was, seen from the robot's frame 0: B'⁻¹·p = B⁻¹·T·p.
        let x = Placement::from([0.7, -0.2, 0.35, 0.05]);
        let b = Isometry3::from_parts(
            nalgebra::Translation3::new(0.4, -0.1, 0.8),
            nalgebra::UnitQuaternion::from_euler_angles(0.1, -0.2, 1.3),
        );
        let pose = x.base_pose_from(Some(&b));
        let m = nalgebra::Matrix4::from_fn(|r, c| pose.matrix[r][c]);
        let p = Vector3::new(0.3, -0.2, 0.1);
        let seen_after = m.try_inverse().unwrap() * nalgebra::Vector4::new(p.x, p.y, p.z, 1.0);
        let seen_before = b.inverse() * nalgebra::Point3::from(x.apply(&p));
        assert!((seen_after.xyz() - seen_before.coords).norm() < 1e-14);
        assert_eq!(pose.translation, [m[(0, 3)], m[(1, 3)], m[(2, 3)]]);
        // Without a base it is the plain inverse.
        assert_eq!(x.base_pose_from(None), x.base_pose());
    }

    fn with_orientation(o: serde_json::Value) -> Result<Task, SpecError> {
        let mut s = spec(
            vec![[0.0, 0.4, 0.0, 0.0], [1.0, 0.4, 0.1, 0.0], [3.0, 0.4, 0.2, 0.0]],
            7,
        );
        s.orientation = Some(serde_json::from_value(o).unwrap());
        s.validate()
    }

    #[test]
    fn axes_follow_the_great_circle_by_the_time_fraction() {
        // Samples at t = 0, 0.5, …, 3; reference axes at t = 0, 1, 3: x, then y, then z.
        let t = with_orientation(serde_json::json!({
            "axes": [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 3.0]], "tolerance_deg": 1.0
        }))
        .unwrap();
        let o = t.orientation.unwrap();
        assert!((o.tolerance - 1f64.to_radians()).abs() < 1e-15);
        let Required::Axes(a) = o.required else { panic!() };
        let h = std::f64::consts::FRAC_1_SQRT_2;
        // Half way from x to y at t = 0.5; a quarter of the way from y to z at t = 1.5 (22.5°).
        let (s22, c22) = (std::f64::consts::FRAC_PI_8.sin(), std::f64::consts::FRAC_PI_8.cos());
        let want = [
            Vector3::x(),
            Vector3::new(h, h, 0.0),
            Vector3::y(),
            Vector3::new(0.0, c22, s22),
            Vector3::new(0.0, h, h),
        ];
        for (i, w) in want.iter().enumerate() {
            assert!((a[i] - w).norm() < 1e-15, "sample {i}: {} vs {w}", a[i]);
        }
        assert!((a[6] - Vector3::z()).norm() < 1e-15);
    }

    #[test]
    fn rotations_are_slerped_along_the_shorter_arc() {
        // 0 about z, then 90° about z given as the negated quaternion (the same rotation).
        let (c, s) = (std::f64::consts::FRAC_PI_4.cos(), std::f64::consts::FRAC_PI_4.sin());
        let t = with_orientation(serde_json::json!({
            "rotations": [[1.0, 0.0, 0.0, 0.0], [-c, 0.0, 0.0, -s], [-c, 0.0, 0.0, -s]], "tolerance_deg": 1.0
        }))
        .unwrap();
        let Required::Rotations(r) = t.orientation.unwrap().required else {
            panic!()
        };
        let want = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_4);
        assert!(r[1].angle_to(&want) < 1e-12, "{:?}", r[1]);
        assert!(
            r[4].angle_to(&UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                2.0 * std::f64::consts::FRAC_PI_4
            )) < 1e-12
        );
    }

    #[test]
    fn orientation_errors_name_the_field() {
        let field = |o: serde_json::Value| with_orientation(o).unwrap_err().field;
        assert_eq!(
            field(serde_json::json!({"axis": [0.0, 0.0, 0.0], "tolerance_deg": 2.0})),
            "orientation.axis"
        );
        assert_eq!(
            field(
                serde_json::json!({"axes": [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]], "tolerance_deg": 2.0})
            ),
            "orientation.axes[2]"
        );
        assert_eq!(
            field(serde_json::json!({"axes": [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]], "tolerance_deg": 2.0})),
            "orientation.axes"
        );
        // Antipodal neighbours: no great circle.
        assert_eq!(
            field(
                serde_json::json!({"axes": [[0.0, 0.0, 1.0], [0.0, 0.0, -2.0], [1.0, 0.0, 0.0]], "tolerance_deg": 2.0})
            ),
            "orientation.axes[1]"
        );
        let e = with_orientation(serde_json::json!({
            "rotations": [[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [1.0, 0.01, 0.0, 0.0]], "tolerance_deg": 2.0
        }))
        .unwrap_err();
        assert_eq!(e.field, "orientation.rotations[2]");
        assert!(e.message.contains("unit quaternion"), "{e}");
        assert_eq!(
            field(serde_json::json!({"rotations": [[1.0, 0.0, 0.0, 0.0]], "tolerance_deg": 2.0})),
            "orientation.rotations"
        );
        for tol in [0.0, -1.0, 180.0, 200.0] {
            assert_eq!(
                field(serde_json::json!({"axis": [0.0, 0.0, 1.0], "tolerance_deg": tol})),
                "orientation.tolerance_deg"
            );
        }
        assert_eq!(
            field(
                serde_json::json!({"axis": [0.0, 0.0, 1.0], "axes": [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]], "tolerance_deg": 2.0})
            ),
            "orientation"
        );
        assert_eq!(field(serde_json::json!({"tolerance_deg": 2.0})), "orientation");
        let mut s = spec(vec![[0.0, 0.4, 0.0, 0.0], [1.0, 0.4, 0.1, 0.0]], 3);
        s.orientation = Some(OrientationSpec {
            axis: None,
            axes: Some(vec![[0.0, 0.0, 1.0], [f64::NAN, 0.0, 1.0]]),
            rotations: None,
            tolerance_deg: 2.0,
        });
        assert_eq!(s.validate().unwrap_err().field, "orientation.axes[1]");
        // A unit quaternion within 1e-6 passes.
        with_orientation(serde_json::json!({
            "rotations": [[1.0, 0.0, 0.0, 0.0], [1.0 + 5e-7, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]], "tolerance_deg": 2.0
        }))
        .unwrap();
    }
}
