//! Forward kinematics, the geometric Jacobian and the manipulability measure (Eqs. 1–2).
//!
//! Everything works on fixed-size stack arrays sized by [`MAX_JOINTS`]: no allocation, so the IK and the
//! objective can call it hundreds of thousands of times per job from many threads.

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3};
use serde::{Deserialize, Serialize};

use super::geometry::perpendicular_basis;
use super::robot::{Chain, Form, Link, MAX_JOINTS, Motion};

/// Rigid transform as rotation and translation (cheaper to compose than a 4×4 matrix).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub rot: Matrix3<f64>,
    pub pos: Vector3<f64>,
}

impl Frame {
    pub fn identity() -> Self {
        Self {
            rot: Matrix3::identity(),
            pos: Vector3::zeros(),
        }
    }

    /// self · A_i, exploiting that A_i is two elementary rotations and two translations (DH: about 30
    /// multiplications instead of a general 3×3 product's 45) or a constant transform and one rotation
    /// about z (URDF).
    #[inline]
    pub fn then_link(&self, form: Form, link: &Link, q: f64, st: f64, ct: f64) -> Frame {
        let d = link.d_at(q);
        let (sa, ca) = (link.sin_alpha, link.cos_alpha);
        match form {
            // R·Rz(θ)·Rx(α); origin += R·(a cos θ, a sin θ, d)
            Form::StandardDh => {
                let r0 = self.rot.column(0).into_owned();
                let r1 = self.rot.column(1).into_owned();
                let r2 = self.rot.column(2).into_owned();
                let c0 = r0 * ct + r1 * st;
                let c1 = r1 * ct - r0 * st;
                let n1 = c1 * ca + r2 * sa;
                let n2 = r2 * ca - c1 * sa;
                Frame {
                    rot: Matrix3::from_columns(&[c0, n1, n2]),
                    pos: self.pos + c0 * link.a + r2 * d,
                }
            }
            // R·Rx(α)·Rz(θ); origin += R·(a, −d sin α, d cos α)
            Form::ModifiedDh => {
                let r0 = self.rot.column(0).into_owned();
                let r1 = self.rot.column(1).into_owned();
                let r2 = self.rot.column(2).into_owned();
                let c1 = r1 * ca + r2 * sa;
                let c2 = r2 * ca - r1 * sa;
                let n0 = r0 * ct + c1 * st;
                let n1 = c1 * ct - r0 * st;
                Frame {
                    rot: Matrix3::from_columns(&[n0, n1, c2]),
                    pos: self.pos + r0 * link.a + c2 * d,
                }
            }
            // (R·C)·Rz(θ); origin += (R·C)·(0, 0, d)
            Form::Urdf => self.compose(&link.fixed).then_z(d, st, ct),
        }
    }

    /// self · Rz(θ) · Tz(d).
    #[inline(always)]
    fn then_z(&self, d: f64, st: f64, ct: f64) -> Frame {
        let r0 = self.rot.column(0).into_owned();
        let r1 = self.rot.column(1).into_owned();
        let r2 = self.rot.column(2).into_owned();
        Frame {
            rot: Matrix3::from_columns(&[r0 * ct + r1 * st, r1 * ct - r0 * st, r2]),
            pos: self.pos + r2 * d,
        }
    }

    #[inline]
    pub fn compose(&self, other: &Frame) -> Frame {
        Frame {
            rot: self.rot * other.rot,
            pos: self.pos + self.rot * other.pos,
        }
    }
}

/// sin θ_i and cos θ_i of every joint, kept between calls: joints whose value did not change (the wrist
/// during position-only IK; every joint between the IK and the torques of a sample) cost no
/// trigonometry, which is most of the price of a link transform. Reused values are the very values a
/// fresh computation would give, so results do not depend on the cache's history.
#[derive(Debug, Clone, Copy)]
pub struct JointTrig {
    q: [f64; MAX_JOINTS],
    sin: [f64; MAX_JOINTS],
    cos: [f64; MAX_JOINTS],
}

impl Default for JointTrig {
    fn default() -> Self {
        Self::new()
    }
}

impl JointTrig {
    pub fn new() -> Self {
        Self {
            q: [f64::NAN; MAX_JOINTS],
            sin: [0.0; MAX_JOINTS],
            cos: [0.0; MAX_JOINTS],
        }
    }

    /// Bring the cache up to date for configuration `q`.
    #[inline]
    pub fn update(&mut self, chain: &Chain, q: &[f64]) {
        for (i, link) in chain.links.iter().enumerate() {
            if self.q[i].to_bits() != q[i].to_bits() {
                (self.sin[i], self.cos[i]) = link.theta_at(q[i]).sin_cos();
                self.q[i] = q[i];
            }
        }
    }

    #[inline]
    pub fn sin_cos(&self, i: usize) -> (f64, f64) {
        (self.sin[i], self.cos[i])
    }
}

/// The link transform A_i of joint i at joint value `q` (rotation from frame i−1 to frame i, and the
/// origin of frame i in frame i−1).
#[inline]
pub fn link_transform(form: Form, link: &Link, q: f64) -> Frame {
    let (st, ct) = link.theta_at(q).sin_cos();
    link_transform_trig(form, link, q, st, ct)
}

/// [`link_transform`] with sin θ and cos θ given.
#[inline]
pub fn link_transform_trig(form: Form, link: &Link, q: f64, st: f64, ct: f64) -> Frame {
    let d = link.d_at(q);
    let (sa, ca) = (link.sin_alpha, link.cos_alpha);
    match form {
        // Rz(θ)·Tz(d)·Tx(a)·Rx(α)
        Form::StandardDh => Frame {
            rot: Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca),
            pos: Vector3::new(link.a * ct, link.a * st, d),
        },
        // Rx(α)·Tx(a)·Rz(θ)·Tz(d)
        Form::ModifiedDh => Frame {
            rot: Matrix3::new(ct, -st, 0.0, ca * st, ca * ct, -sa, sa * st, sa * ct, ca),
            pos: Vector3::new(link.a, -sa * d, ca * d),
        },
        // C·Rz(θ)·Tz(d)
        Form::Urdf => link.fixed.then_z(d, st, ct),
    }
}

/// Joint axes and the tool point in the world frame for one configuration.
#[derive(Debug, Clone, Copy)]
pub struct Pose {
    /// Unit direction of joint i's axis.
    pub axis: [Vector3<f64>; MAX_JOINTS],
    /// A point on joint i's axis.
    pub origin: [Vector3<f64>; MAX_JOINTS],
    /// The tool point.
    pub tool: Vector3<f64>,
    /// Orientation of the last link frame.
    pub end_rot: Matrix3<f64>,
}

impl Pose {
    pub fn new() -> Self {
        Pose {
            axis: [Vector3::zeros(); MAX_JOINTS],
            origin: [Vector3::zeros(); MAX_JOINTS],
            tool: Vector3::zeros(),
            end_rot: Matrix3::identity(),
        }
    }
}

impl Default for Pose {
    fn default() -> Self {
        Self::new()
    }
}

/// Forward kinematics: the tool point and every joint axis, in the world frame.
#[inline]
pub fn forward(chain: &Chain, q: &[f64]) -> Pose {
    let mut pose = Pose::new();
    forward_into(chain, q, &mut JointTrig::new(), &mut pose);
    pose
}

/// [`forward`] into a caller's buffer, reusing the trigonometry of unchanged joints.
#[inline]
pub fn forward_into(chain: &Chain, q: &[f64], trig: &mut JointTrig, pose: &mut Pose) {
    trig.update(chain, q);
    let mut t = chain.base_frame;
    for (i, link) in chain.links.iter().enumerate() {
        let (st, ct) = trig.sin_cos(i);
        if chain.form.joint_after_transform() {
            t = t.then_link(chain.form, link, q[i], st, ct);
            pose.axis[i] = t.rot.column(2).into_owned();
            pose.origin[i] = t.pos;
        } else {
            pose.axis[i] = t.rot.column(2).into_owned();
            pose.origin[i] = t.pos;
            t = t.then_link(chain.form, link, q[i], st, ct);
        }
    }
    pose.tool = t.pos + t.rot * chain.tool;
    pose.end_rot = match &chain.end_post {
        Some(r) => t.rot * r,
        None => t.rot,
    };
}

/// The frame of every part at `q`: `frames[0]` is frame 0 (the base), `frames[i + 1]` link i's frame
/// (the frame its joint's `com` and `collision` are given in).
#[inline]
pub fn link_frames(chain: &Chain, q: &[f64], trig: &mut JointTrig, frames: &mut [Frame]) {
    trig.update(chain, q);
    let mut t = chain.base_frame;
    frames[0] = t;
    for (i, link) in chain.links.iter().enumerate() {
        let (st, ct) = trig.sin_cos(i);
        t = t.then_link(chain.form, link, q[i], st, ct);
        frames[i + 1] = t;
    }
}

/// The tool point alone.
#[inline]
pub fn tool_point(chain: &Chain, q: &[f64]) -> Vector3<f64> {
    forward(chain, q).tool
}

/// Geometric Jacobian of the tool point, columns per joint: linear part Jv and angular part Jω.
#[derive(Debug, Clone, Copy)]
pub struct Jacobian {
    pub n: usize,
    pub linear: [Vector3<f64>; MAX_JOINTS],
    pub angular: [Vector3<f64>; MAX_JOINTS],
}

impl Jacobian {
    pub fn new(n: usize) -> Self {
        Jacobian {
            n,
            linear: [Vector3::zeros(); MAX_JOINTS],
            angular: [Vector3::zeros(); MAX_JOINTS],
        }
    }

    /// Jacobian of the tool point from a computed pose (Eq. 1).
    #[inline]
    pub fn from_pose(chain: &Chain, pose: &Pose) -> Self {
        let mut j = Jacobian::new(chain.dof());
        j.fill(chain, pose);
        j
    }

    /// [`Jacobian::from_pose`] in place.
    #[inline]
    pub fn fill(&mut self, chain: &Chain, pose: &Pose) {
        self.n = chain.dof();
        for (i, link) in chain.links.iter().enumerate() {
            let z = pose.axis[i];
            match link.motion {
                Motion::Revolute => {
                    self.linear[i] = z.cross(&(pose.tool - pose.origin[i]));
                    self.angular[i] = z;
                }
                Motion::Prismatic => {
                    self.linear[i] = z;
                    self.angular[i] = Vector3::zeros();
                }
            }
        }
    }

    /// Jv·Jvᵀ (3×3).
    #[inline]
    pub fn linear_gram(&self) -> Matrix3<f64> {
        let mut g = Matrix3::zeros();
        for c in &self.linear[..self.n] {
            g += c * c.transpose();
        }
        g
    }

    /// J·Jᵀ for the full 6×n Jacobian.
    pub fn full_gram(&self) -> Matrix6<f64> {
        let mut g = Matrix6::zeros();
        for i in 0..self.n {
            let mut c = nalgebra::Vector6::zeros();
            c.fixed_rows_mut::<3>(0).copy_from(&self.linear[i]);
            c.fixed_rows_mut::<3>(3).copy_from(&self.angular[i]);
            g += c * c.transpose();
        }
        g
    }
}

/// Which Jacobian the manipulability measure uses (docs/method.md §6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ManipulabilityKind {
    /// The 3×n translational Jacobian of the tool point (the default).
    #[default]
    Translational,
    /// The full 6×n geometric Jacobian (arms with at least 6 joints).
    Full,
    /// The rows of the task's own Jacobian (beyond the paper): the 3 position rows without an
    /// orientation requirement, 5 with a tool axis (position, and the two angular rows perpendicular to
    /// the tool axis), 6 with a full rotation. The default for a task with an orientation requirement.
    Task,
}

/// Yoshikawa's manipulability w = sqrt(det(J·Jᵀ)) (Eq. 2).
#[inline]
pub fn manipulability(j: &Jacobian, kind: ManipulabilityKind) -> f64 {
    let det = match kind {
        // A position-only task's rows are Jv's: `task` is then `translational` (an axis task goes
        // through axis_task_manipulability, which needs the reached tool axis).
        ManipulabilityKind::Translational | ManipulabilityKind::Task => j.linear_gram().determinant(),
        ManipulabilityKind::Full => j.full_gram().determinant(),
    };
    det.max(0.0).sqrt()
}

/// sqrt(det(Jt·Jtᵀ)) of an axis task's 5 rows: Jv, and u·Jω, v·Jω for an orthonormal u, v ⊥ the reached
/// tool axis `z` (the rows ik::solve_pose drives, unweighted; the value does not depend on which u, v).
#[inline]
pub fn axis_task_manipulability(j: &Jacobian, z: &Vector3<f64>) -> f64 {
    let (u, v) = perpendicular_basis(z);
    let mut g = SMatrix::<f64, 5, 5>::zeros();
    for i in 0..j.n {
        let a = j.angular[i];
        let c = nalgebra::Vector5::new(j.linear[i].x, j.linear[i].y, j.linear[i].z, u.dot(&a), v.dot(&a));
        g += c * c.transpose();
    }
    g.determinant().max(0.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::robot::Robot;
    use std::f64::consts::PI;

    fn puma() -> Chain {
        Robot::builtin("puma560").unwrap().validate().unwrap()
    }

    #[test]
    fn puma_manipulability_matches_corkes_toolbox() {
        let c = puma();
        let q = [0.0, PI / 4.0, PI, 0.0, PI / 4.0, 0.0];
        let pose = forward(&c, &q);
        let j = Jacobian::from_pose(&c, &pose);
        let wt = manipulability(&j, ManipulabilityKind::Translational);
        let wf = manipulability(&j, ManipulabilityKind::Full);
        assert!((wt - 0.111181).abs() < 5e-7, "translational {wt}");
        assert!((wf - 0.0786172).abs() < 5e-8, "full {wf}");
    }

    #[test]
    fn puma_zero_pose_is_where_the_dh_table_puts_it() {
        // At q = 0 the standard-DH Puma's wrist centre is at (a2 + a3, −d3, d4)·… = (0.4521, −0.15005, 0.4318).
        let p = tool_point(&puma(), &[0.0; 6]);
        assert!((p - Vector3::new(0.4521, -0.15005, 0.4318)).norm() < 1e-12, "{p}");
    }

    fn fd_check(chain: &Chain, q: &[f64]) {
        let n = chain.dof();
        let pose = forward(chain, q);
        let j = Jacobian::from_pose(chain, &pose);
        let h = 1e-6;
        for i in 0..n {
            let mut qp = q.to_vec();
            let mut qm = q.to_vec();
            qp[i] += h;
            qm[i] -= h;
            let (fp, fm) = (forward(chain, &qp), forward(chain, &qm));
            let dp = (fp.tool - fm.tool) / (2.0 * h);
            assert!(
                (dp - j.linear[i]).norm() < 1e-8,
                "{}: joint {i}: {dp} vs {}",
                chain.name,
                j.linear[i]
            );
            // Angular column: skew part of dR·Rᵀ.
            let dr = (fp.end_rot - fm.end_rot) / (2.0 * h) * pose.end_rot.transpose();
            let w = Vector3::new(dr[(2, 1)], dr[(0, 2)], dr[(1, 0)]);
            assert!((w - j.angular[i]).norm() < 1e-8, "{}: joint {i} angular", chain.name);
        }
    }

    #[test]
    fn jacobian_equals_finite_differences_of_forward_kinematics() {
        let mut robot = Robot::builtin("puma560").unwrap();
        robot.tool = Some([0.01, -0.02, 0.1]);
        fd_check(&robot.validate().unwrap(), &[0.3, -0.7, 0.4, 1.1, -0.5, 0.8]);
        let scara = Robot::builtin("scara").unwrap().validate().unwrap();
        fd_check(&scara, &[0.3, 1.2, 0.25, -0.4]);
        // The same arm in modified DH with a base transform and a tool offset.
        let mut m = crate::domain::dynamics::tests::planar_two_link_modified();
        m.base = Some([
            [0.0, -1.0, 0.0, 0.1],
            [1.0, 0.0, 0.0, 0.2],
            [0.0, 0.0, 1.0, 0.3],
            [0.0, 0.0, 0.0, 1.0],
        ]);
        m.tool = Some([0.05, 0.01, 0.02]);
        fd_check(&m.validate().unwrap(), &[0.4, -1.3]);
        // URDF joints: tilted frames and axes, a prismatic and a continuous joint, a tool offset.
        let tilted = crate::domain::robot::urdf_tests::tilted_arm().validate().unwrap();
        fd_check(&tilted, &[0.4, -1.1, 0.12, 2.3]);
    }

    #[test]
    fn structured_link_product_equals_the_general_one() {
        let mut r = crate::domain::dynamics::tests::planar_two_link_modified();
        r.joints[1].alpha = Some(0.7);
        r.joints[1].d = Some(0.2);
        for chain in [
            puma(),
            r.validate().unwrap(),
            Robot::builtin("scara").unwrap().validate().unwrap(),
            crate::domain::robot::urdf_tests::tilted_arm().validate().unwrap(),
        ] {
            let t = Frame {
                rot: *nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 1.1).matrix(),
                pos: Vector3::new(0.1, 0.2, -0.3),
            };
            for (i, l) in chain.links.iter().enumerate() {
                let q = 0.4 + i as f64 * 0.1;
                let theta = l.theta_at(q);
                let fast = t.then_link(chain.form, l, q, theta.sin(), theta.cos());
                let slow = t.compose(&link_transform(chain.form, l, q));
                assert!((fast.rot - slow.rot).abs().max() < 1e-15 && (fast.pos - slow.pos).norm() < 1e-15);
            }
        }
    }

    #[test]
    fn scara_translational_manipulability_is_a1_a2_sin_q2() {
        let c = Robot::builtin("scara").unwrap().validate().unwrap();
        for q2 in [0.3, 1.0, 2.2, -1.7] {
            let q = [0.4, q2, 0.2, 0.1];
            let j = Jacobian::from_pose(&c, &forward(&c, &q));
            let w = manipulability(&j, ManipulabilityKind::Translational);
            assert!((w - 0.4 * 0.3 * f64::sin(q2).abs()).abs() < 1e-14);
        }
    }
}
