//! The task (Eq. 5): the tool-point path to follow, as N timed samples, and its placement (Eq. 6).

use nalgebra::{Isometry3, Matrix3, Rotation3, Vector3};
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
}

/// A validated task: sample times and tool-point targets in the world frame before placement.
#[derive(Debug, Clone)]
pub struct Task {
    pub times: Vec<f64>,
    pub points: Vec<Vector3<f64>>,
}

impl Task {
    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Interpolate reference points `(t, x, y, z)` with a cubic spline per coordinate and sample it at
    /// `n` equally spaced times (METHOD §2).
    pub fn from_points(points: &[[f64; 4]], n: usize, spline: TaskSpline) -> Task {
        let t: Vec<f64> = points.iter().map(|p| p[0]).collect();
        let fits: Vec<CubicSpline> = (1..4)
            .map(|c| {
                let y: Vec<f64> = points.iter().map(|p| p[c]).collect();
                CubicSpline::fit(&t, &y, spline.end_condition())
            })
            .collect();
        let (t0, tf) = (t[0], t[t.len() - 1]);
        let times: Vec<f64> = (0..n)
            .map(|i| {
                if i + 1 == n {
                    tf
                } else {
                    t0 + (tf - t0) * i as f64 / (n - 1) as f64
                }
            })
            .collect();
        let points = times
            .iter()
            .map(|&ti| Vector3::new(fits[0].eval(ti).0, fits[1].eval(ti).0, fits[2].eval(ti).0))
            .collect();
        Task { times, points }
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
                Ok(Task {
                    times: path.iter().map(|p| p[0]).collect(),
                    points: path.iter().map(|p| Vector3::new(p[1], p[2], p[3])).collect(),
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
                Ok(Task::from_points(points, n, self.spline))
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
    /// Rz(−β) and −Rz(−β)·δ (METHOD §3; the paper's (−β, −δ) holds only for β = 0), for a robot whose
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
}
