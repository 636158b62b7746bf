//! Forward kinematics, the geometric Jacobian and the manipulability measure (Eqs. 1–2).
//!
//! Everything works on fixed-size stack arrays sized by [`MAX_JOINTS`]: no allocation, so the IK and the
//! objective can call it hundreds of thousands of times per job from many threads.

use nalgebra::{Matrix3, Matrix6, Vector3};
use serde::{Deserialize, Serialize};

use super::robot::{Chain, Convention, JointType, Link, MAX_JOINTS};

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

    #[inline]
    pub fn compose(&self, other: &Frame) -> Frame {
        Frame {
            rot: self.rot * other.rot,
            pos: self.pos + self.rot * other.pos,
        }
    }
}

/// The link transform A_i of joint i at joint value `q` (rotation from frame i−1 to frame i, and the
/// origin of frame i in frame i−1).
#[inline]
pub fn link_transform(convention: Convention, link: &Link, q: f64) -> Frame {
    let (theta, d) = match link.joint_type {
        JointType::Revolute => (q + link.theta, link.d),
        JointType::Prismatic => (link.theta, link.d + q),
    };
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = (link.sin_alpha, link.cos_alpha);
    match convention {
        // Rz(θ)·Tz(d)·Tx(a)·Rx(α)
        Convention::Standard => Frame {
            rot: Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca),
            pos: Vector3::new(link.a * ct, link.a * st, d),
        },
        // Rx(α)·Tx(a)·Rz(θ)·Tz(d)
        Convention::Modified => Frame {
            rot: Matrix3::new(ct, -st, 0.0, ca * st, ca * ct, -sa, sa * st, sa * ct, ca),
            pos: Vector3::new(link.a, -sa * d, ca * d),
        },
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

/// Forward kinematics: the tool point and every joint axis, in the world frame.
#[inline]
pub fn forward(chain: &Chain, q: &[f64]) -> Pose {
    let mut t = match &chain.base {
        Some(b) => Frame {
            rot: *b.rotation.to_rotation_matrix().matrix(),
            pos: b.translation.vector,
        },
        None => Frame::identity(),
    };
    let mut pose = Pose {
        axis: [Vector3::zeros(); MAX_JOINTS],
        origin: [Vector3::zeros(); MAX_JOINTS],
        tool: Vector3::zeros(),
        end_rot: Matrix3::identity(),
    };
    for (i, link) in chain.links.iter().enumerate() {
        let a = link_transform(chain.convention, link, q[i]);
        match chain.convention {
            Convention::Standard => {
                pose.axis[i] = t.rot.column(2).into_owned();
                pose.origin[i] = t.pos;
                t = t.compose(&a);
            }
            Convention::Modified => {
                t = t.compose(&a);
                pose.axis[i] = t.rot.column(2).into_owned();
                pose.origin[i] = t.pos;
            }
        }
    }
    pose.tool = t.pos + t.rot * chain.tool;
    pose.end_rot = t.rot;
    pose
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
    /// Jacobian of the tool point from a computed pose (Eq. 1).
    #[inline]
    pub fn from_pose(chain: &Chain, pose: &Pose) -> Self {
        let mut j = Jacobian {
            n: chain.dof(),
            linear: [Vector3::zeros(); MAX_JOINTS],
            angular: [Vector3::zeros(); MAX_JOINTS],
        };
        for (i, link) in chain.links.iter().enumerate() {
            let z = pose.axis[i];
            match link.joint_type {
                JointType::Revolute => {
                    j.linear[i] = z.cross(&(pose.tool - pose.origin[i]));
                    j.angular[i] = z;
                }
                JointType::Prismatic => {
                    j.linear[i] = z;
                }
            }
        }
        j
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

/// Which Jacobian the manipulability measure uses (METHOD §6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ManipulabilityKind {
    /// The 3×n translational Jacobian of the tool point (the default).
    #[default]
    Translational,
    /// The full 6×n geometric Jacobian (arms with at least 6 joints).
    Full,
}

/// Yoshikawa's manipulability w = sqrt(det(J·Jᵀ)) (Eq. 2).
#[inline]
pub fn manipulability(j: &Jacobian, kind: ManipulabilityKind) -> f64 {
    let det = match kind {
        ManipulabilityKind::Translational => j.linear_gram().determinant(),
        ManipulabilityKind::Full => j.full_gram().determinant(),
    };
    det.max(0.0).sqrt()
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
