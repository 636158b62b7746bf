//! DH rows → links, and the one place where a DH row's θ and d follow from the joint value.

use nalgebra::Vector3;

use super::{Joint, Link, Motion, absent, finite, inertia_matrix, validate_common};
use crate::domain::error::SpecError;
use crate::domain::kinematics::Frame;

const URDF_ONLY: &str = "is for URDF joints (\"kinematics\": \"urdf\"); a DH row has a, alpha, d, theta";

/// Check a DH row and build its link.
pub(super) fn link(j: &Joint, triangle: bool) -> Result<Link, SpecError> {
    absent("origin", &j.origin, URDF_ONLY)?;
    absent("axis", &j.axis, URDF_ONLY)?;
    absent("inertia_rpy", &j.inertia_rpy, URDF_ONLY)?;
    let required = |name: &str, v: Option<f64>| -> Result<f64, SpecError> {
        let v = v.ok_or_else(|| SpecError::new(name, "required for a DH row"))?;
        finite(name, v)?;
        Ok(v)
    };
    let a = required("a", j.a)?;
    let alpha = required("alpha", j.alpha)?;
    let d = required("d", j.d)?;
    let theta = j.theta.unwrap_or(0.0);
    finite("theta", theta)?;
    let (motion, lower, upper) = validate_common(j, triangle)?;
    let (sin_alpha, cos_alpha) = alpha.sin_cos();
    Ok(Link {
        motion,
        a,
        alpha,
        d,
        theta,
        sin_alpha,
        cos_alpha,
        fixed: Frame::identity(),
        lower,
        upper,
        mass: j.mass,
        com: Vector3::from(j.com),
        inertia: inertia_matrix(&j.inertia),
        actuator: j.actuator.clone(),
    })
}

impl Link {
    /// θ of the link at joint value q: the joint value plus the offset (revolute), the fixed angle
    /// (prismatic). In the URDF form the offset is zero, so θ = q.
    #[inline(always)]
    pub fn theta_at(&self, q: f64) -> f64 {
        match self.motion {
            Motion::Revolute => q + self.theta,
            Motion::Prismatic => self.theta,
        }
    }

    /// d of the link at joint value q: the fixed offset (revolute), the offset plus the joint value
    /// (prismatic). In the URDF form the offset is zero, so d = q.
    #[inline(always)]
    pub fn d_at(&self, q: f64) -> f64 {
        match self.motion {
            Motion::Revolute => self.d,
            Motion::Prismatic => self.d + q,
        }
    }
}
