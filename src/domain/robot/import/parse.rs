//! The URDF document as parsed by `urdf-rs`, checked element by element: its links' inertials and its
//! joints, with the rigid transforms and composite bodies the chain is built from.

use nalgebra::{Matrix3, Vector3};

use super::UrdfError;
use crate::domain::robot::check_inertia;
use crate::domain::robot::urdf::rpy_matrix;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Kind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
    Other(&'static str),
}

impl Kind {
    pub(super) fn movable(self) -> bool {
        matches!(self, Kind::Revolute | Kind::Continuous | Kind::Prismatic)
    }
}

/// A rigid transform.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pose {
    pub(super) rot: Matrix3<f64>,
    pub(super) pos: Vector3<f64>,
}

impl Pose {
    pub(super) fn identity() -> Self {
        Pose {
            rot: Matrix3::identity(),
            pos: Vector3::zeros(),
        }
    }

    pub(super) fn of(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        Pose {
            rot: rpy_matrix(&rpy),
            pos: Vector3::from(xyz),
        }
    }

    pub(super) fn then(&self, o: &Pose) -> Pose {
        Pose {
            rot: self.rot * o.rot,
            pos: self.pos + self.rot * o.pos,
        }
    }
}

/// A link's inertial: mass, centre of mass and inertia about it, in some frame.
#[derive(Debug, Clone, Copy)]
pub(super) struct Body {
    pub(super) mass: f64,
    pub(super) com: Vector3<f64>,
    pub(super) inertia: Matrix3<f64>,
}

impl Body {
    pub(super) fn zero() -> Self {
        Body {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia: Matrix3::zeros(),
        }
    }

    /// This body seen from a frame in which its own frame has pose `p`.
    pub(super) fn moved(&self, p: &Pose) -> Body {
        Body {
            mass: self.mass,
            com: p.pos + p.rot * self.com,
            inertia: p.rot * self.inertia * p.rot.transpose(),
        }
    }

    /// The composite of two bodies in the same frame: masses add, the centre of mass is the weighted
    /// mean, and each inertia moves to it by the parallel-axis theorem I + m(|d|²·1 − d·dᵀ).
    pub(super) fn plus(&self, o: &Body) -> Body {
        let mass = self.mass + o.mass;
        let com = if mass > 0.0 {
            (self.com * self.mass + o.com * o.mass) / mass
        } else {
            Vector3::zeros()
        };
        let shift = |b: &Body| {
            let d = b.com - com;
            b.inertia + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * b.mass
        };
        Body {
            mass,
            com,
            inertia: shift(self) + shift(o),
        }
    }
}

#[derive(Debug, Clone)]
pub(super) struct ULink {
    pub(super) name: String,
    pub(super) body: Body,
}

#[derive(Debug, Clone)]
pub(super) struct UJoint {
    pub(super) name: String,
    pub(super) kind: Kind,
    pub(super) parent: String,
    pub(super) child: String,
    pub(super) origin: Pose,
    pub(super) axis: Vector3<f64>,
    pub(super) lower: f64,
    pub(super) upper: f64,
    pub(super) velocity: f64,
    pub(super) effort: f64,
    pub(super) mimic: Option<String>,
}

fn finite(element: String, values: &[f64]) -> Result<(), UrdfError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(UrdfError::NonFinite { element, value }),
        None => Ok(()),
    }
}

/// Read the document with `urdf-rs` into the plain model above, checking every number.
pub(super) fn parse(text: &str, max_bytes: usize) -> Result<(String, Vec<ULink>, Vec<UJoint>), UrdfError> {
    if text.len() > max_bytes {
        return Err(UrdfError::TooLarge {
            size: text.len(),
            limit: max_bytes,
        });
    }
    // xacro's own output keeps the `xmlns:xacro` declaration on <robot> (example-robot-data's UR and
    // Panda files do): only macro elements and unexpanded `${…}` properties mean xacro was not run.
    if text.contains("<xacro:") || text.contains("${") {
        return Err(UrdfError::Xacro);
    }
    let trimmed = text.trim_start_matches('\u{feff}').trim_start();
    if !trimmed.starts_with('<') {
        return Err(UrdfError::NotXml);
    }
    if !text.contains("<robot") {
        return Err(UrdfError::NoRobot);
    }
    let doc = urdf_rs::read_from_string(text).map_err(|e| UrdfError::Parse(e.to_string()))?;
    let mut links = Vec::with_capacity(doc.links.len());
    for l in &doc.links {
        let el = |part: &str| format!("link[{}].inertial.{part}", l.name);
        let i = &l.inertial;
        let xyz: [f64; 3] = *i.origin.xyz;
        let rpy: [f64; 3] = *i.origin.rpy;
        finite(el("origin.xyz"), &xyz)?;
        finite(el("origin.rpy"), &rpy)?;
        finite(el("mass"), &[i.mass.value])?;
        let t = &i.inertia;
        finite(el("inertia"), &[t.ixx, t.iyy, t.izz, t.ixy, t.iyz, t.ixz])?;
        if i.mass.value < 0.0 {
            return Err(UrdfError::NegativeMass {
                link: l.name.clone(),
                mass: i.mass.value,
            });
        }
        let tensor = Matrix3::new(t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz);
        if check_inertia(&tensor, i.mass.value, false).is_err() {
            return Err(UrdfError::InertiaNotPsd(l.name.clone()));
        }
        // The inertial frame's pose in the link frame: the tensor is given in its orientation.
        let body = Body {
            mass: i.mass.value,
            com: Vector3::zeros(),
            inertia: tensor,
        }
        .moved(&Pose::of(xyz, rpy));
        links.push(ULink {
            name: l.name.clone(),
            body,
        });
    }
    let mut joints = Vec::with_capacity(doc.joints.len());
    for j in &doc.joints {
        let el = |part: &str| format!("joint[{}].{part}", j.name);
        let xyz: [f64; 3] = *j.origin.xyz;
        let rpy: [f64; 3] = *j.origin.rpy;
        let axis: [f64; 3] = *j.axis.xyz;
        finite(el("origin.xyz"), &xyz)?;
        finite(el("origin.rpy"), &rpy)?;
        finite(el("axis"), &axis)?;
        let lim = &j.limit;
        finite(el("limit"), &[lim.lower, lim.upper, lim.velocity, lim.effort])?;
        let kind = match j.joint_type {
            urdf_rs::JointType::Revolute => Kind::Revolute,
            urdf_rs::JointType::Continuous => Kind::Continuous,
            urdf_rs::JointType::Prismatic => Kind::Prismatic,
            urdf_rs::JointType::Fixed => Kind::Fixed,
            urdf_rs::JointType::Floating => Kind::Other("floating"),
            urdf_rs::JointType::Planar => Kind::Other("planar"),
            urdf_rs::JointType::Spherical => Kind::Other("spherical"),
        };
        let axis = Vector3::from(axis);
        if kind.movable() && axis.norm() < 1e-12 {
            return Err(UrdfError::ZeroAxis(j.name.clone()));
        }
        if matches!(kind, Kind::Revolute | Kind::Prismatic) && lim.lower > lim.upper {
            return Err(UrdfError::BadLimits {
                joint: j.name.clone(),
                lower: lim.lower,
                upper: lim.upper,
            });
        }
        joints.push(UJoint {
            name: j.name.clone(),
            kind,
            parent: j.parent.link.clone(),
            child: j.child.link.clone(),
            origin: Pose::of(xyz, rpy),
            axis: if kind.movable() { axis.normalize() } else { axis },
            lower: lim.lower,
            upper: lim.upper,
            velocity: lim.velocity,
            effort: lim.effort,
            mimic: j.mimic.as_ref().map(|m| m.joint.clone()),
        });
    }
    Ok((doc.name.clone(), links, joints))
}
