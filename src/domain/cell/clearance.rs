//! d_i of one sample: the least signed distance over the checked pairs at the sample's configuration.
//!
//! Each solid's world pose is its part's frame composed with its pose in that frame; a pair is measured
//! only where the capsules enclosing its solids come closer than the distance that matters (the
//! clearance, for a search; the least distance found so far, for a report), so most pairs of a sample
//! cost a subtraction. Allocation-free after [`CellScratch::new`].

use nalgebra::Vector3;
use parry3d_f64::math::Pose;
use parry3d_f64::query::{self, ClosestPoints};
use serde::{Deserialize, Serialize};

use super::Cell;
use super::shape::{Solid, rotation, vector};
use crate::domain::geometry::segment_distance;
use crate::domain::kinematics::Frame;
use crate::domain::task::Placement;

/// A solid where it is: its world pose and the segment of its enclosing capsule.
#[derive(Debug, Clone, Copy)]
struct Placed {
    pose: Pose,
    core: (Vector3<f64>, Vector3<f64>),
}

impl Placed {
    const NONE: Placed = Placed {
        pose: Pose::IDENTITY,
        core: (Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.0)),
    };

    #[inline]
    fn of(s: &Solid, f: &Frame, fp: &Pose) -> Placed {
        let at = |v: &Vector3<f64>| f.rot * v + f.pos;
        Placed {
            pose: fp * s.local,
            core: (at(&s.bound.0), at(&s.bound.1)),
        }
    }
}

/// The world poses of a cell's solids at one sample, and of its obstacles at one placement.
#[derive(Debug, Clone)]
pub struct CellScratch {
    /// Per robot solid (parts in order, each part's solids in order).
    robot: Vec<Placed>,
    /// Index of each part's first solid in `robot`.
    first: Vec<usize>,
    obstacles: Vec<Placed>,
    /// World normal and a point of each half-space obstacle (unused for the others).
    planes: Vec<(Vector3<f64>, Vector3<f64>)>,
}

/// Which pair was closest at a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Closest {
    /// No pair is checked, or none came within the distance that mattered.
    None,
    /// Two parts of the robot.
    SelfPair(usize, usize),
    /// A part and an obstacle.
    Obstacle(usize, usize),
}

/// The closest pair of a sample, for a person.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ClosestPair {
    /// The robot part: `base` or a link's name.
    pub link: String,
    /// The other: an obstacle's name, `base` or a link's name.
    pub other: String,
    /// Their signed distance (m; negative when they penetrate).
    pub distance: f64,
}

impl CellScratch {
    pub fn new(cell: &Cell) -> CellScratch {
        let mut first = Vec::new();
        let mut count = 0;
        if let Some(g) = &cell.geometry {
            for p in &g.parts {
                first.push(count);
                count += p.solids.len();
            }
        }
        CellScratch {
            robot: vec![Placed::NONE; count],
            first,
            obstacles: vec![Placed::NONE; cell.obstacles.len()],
            planes: vec![(Vector3::zeros(), Vector3::zeros()); cell.obstacles.len()],
        }
    }
}

/// A frame as parry's pose.
#[inline]
fn pose_of(f: &Frame) -> Pose {
    Pose::from_parts(vector(&f.pos), rotation(&f.rot))
}

impl Cell {
    /// Place the obstacles (task frame) where placement `x` puts the task: p' = Rz(β)·p + δ (Eq. 6).
    pub fn place(&self, x: &Placement, scratch: &mut CellScratch) {
        let a = Frame {
            rot: x.rotation(),
            pos: x.delta,
        };
        let pa = pose_of(&a);
        for (i, (_, s)) in self.obstacles.iter().enumerate() {
            let placed = Placed::of(s, &a, &pa);
            scratch.obstacles[i] = placed;
            if s.unbounded() {
                let n = s.shape.as_halfspace().expect("only a half-space is unbounded").normal;
                let n: Vector3<f64> = Vector3::new(n.x, n.y, n.z);
                scratch.planes[i] = (a.rot * n, placed.core.0);
            }
        }
    }

    /// d_i at the configuration whose part frames are `frames` (frame 0, then each link's), with the
    /// pair it was measured between. With `stop_at_collision`, stops at the first pair that collides
    /// ([`collides`]; a search needs no more) and reports its distance, 0 where they touch or penetrate;
    /// where none collides, +∞ and [`Closest::None`]. Without, the least signed distance over every
    /// checked pair.
    pub fn sample(&self, frames: &[Frame], scratch: &mut CellScratch, stop_at_collision: bool) -> (f64, Closest) {
        let Some(g) = &self.geometry else {
            return (f64::INFINITY, Closest::None);
        };
        for (p, part) in g.parts.iter().enumerate() {
            let (f, fp) = (&frames[p], pose_of(&frames[p]));
            for (k, s) in part.solids.iter().enumerate() {
                scratch.robot[scratch.first[p] + k] = Placed::of(s, f, &fp);
            }
        }
        let mut best = (f64::INFINITY, Closest::None);
        let consider = |best: &mut (f64, Closest), d: Option<f64>, pair: Closest| match d {
            Some(d) if !stop_at_collision && (d < best.0 || d.is_nan()) => {
                *best = (if d.is_nan() { f64::NEG_INFINITY } else { d }, pair);
                false
            }
            Some(d) if stop_at_collision && collides(d, self.clearance) => {
                *best = (if d.is_nan() { f64::NEG_INFINITY } else { d }, pair);
                true
            }
            _ => false,
        };
        for &[a, b] in &g.self_pairs {
            for (ka, sa) in g.parts[a].solids.iter().enumerate() {
                let pa = &scratch.robot[scratch.first[a] + ka];
                for (kb, sb) in g.parts[b].solids.iter().enumerate() {
                    let pb = &scratch.robot[scratch.first[b] + kb];
                    let d = self.pair(sa, pa, sb, pb, None, stop_at_collision, best.0);
                    if consider(&mut best, d, Closest::SelfPair(a, b)) {
                        return best;
                    }
                }
            }
        }
        for &[p, o] in &self.obstacle_pairs {
            let so = &self.obstacles[o].1;
            let po = &scratch.obstacles[o];
            let plane = so.unbounded().then_some(&scratch.planes[o]);
            for (k, sp) in g.parts[p].solids.iter().enumerate() {
                let pp = &scratch.robot[scratch.first[p] + k];
                let d = self.pair(sp, pp, so, po, plane, stop_at_collision, best.0);
                if consider(&mut best, d, Closest::Obstacle(p, o)) {
                    return best;
                }
            }
        }
        best
    }

    /// The signed distance of two placed solids where it matters: `None` where it is known to be at least
    /// the distance that matters (the clearance, with `stop_at_collision`; else `best`, the least so
    /// far). Spheres and capsules against each other and against a half-space are closed-form; the
    /// other pairs first compare the capsules enclosing them, then ask parry, within that distance.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn pair(
        &self,
        a: &Solid,
        pa: &Placed,
        b: &Solid,
        pb: &Placed,
        plane: Option<&(Vector3<f64>, Vector3<f64>)>,
        stop_at_collision: bool,
        best: f64,
    ) -> Option<f64> {
        let wanted = |lower: f64| {
            if stop_at_collision {
                collides(lower, self.clearance)
            } else {
                lower < best
            }
        };
        // The distance of the enclosing capsules (of the solid's capsule to a half-space): exact where
        // both solids are their capsules, else a lower bound.
        let (ra, rb) = (a.bound.2, b.bound.2);
        let capsules = match plane {
            Some((n, at)) => n.dot(&(pa.core.0 - at)).min(n.dot(&(pa.core.1 - at))) - ra,
            None => segment_distance(&pa.core.0, &pa.core.1, &pb.core.0, &pb.core.1) - ra - rb,
        };
        if a.exact && (b.exact || plane.is_some()) {
            return wanted(capsules).then_some(capsules);
        }
        if !wanted(capsules) {
            return None;
        }
        let margin = if stop_at_collision { self.clearance } else { best };
        if margin.is_finite() {
            // Within the margin only: GJK stops as soon as it proves the pair farther apart.
            let (p1, g1, p2, g2) = if b.unbounded() {
                (&pb.pose, &*b.shape, &pa.pose, &*a.shape)
            } else {
                (&pa.pose, &*a.shape, &pb.pose, &*b.shape)
            };
            match query::closest_points(p1, g1, p2, g2, margin.max(0.0)) {
                Ok(ClosestPoints::Disjoint) => return None,
                Ok(ClosestPoints::WithinMargin(x, y)) => return Some((x - y).length()),
                Ok(ClosestPoints::Intersecting) if stop_at_collision => return Some(0.0),
                Ok(ClosestPoints::Intersecting) => {}
                Err(_) => return Some(f64::NAN),
            }
        }
        Some(signed(&pa.pose, a, &pb.pose, b, !stop_at_collision))
    }

    /// The closest pair in a person's words.
    pub fn describe(&self, closest: Closest, distance: f64) -> Option<ClosestPair> {
        let g = self.geometry.as_ref()?;
        let (link, other) = match closest {
            Closest::None => return None,
            Closest::SelfPair(a, b) => (g.parts[b].name.clone(), g.parts[a].name.clone()),
            Closest::Obstacle(p, o) => (g.parts[p].name.clone(), self.obstacles[o].0.clone()),
        };
        Some(ClosestPair { link, other, distance })
    }
}

/// Whether two solids at distance `d` collide for clearance `c`: closer than it, or touching or
/// penetrating (d ≤ 0) whatever it is; a NaN distance collides.
#[inline]
pub fn collides(d: f64, c: f64) -> bool {
    !(d > 0.0 && d >= c)
}

/// A sample's term of s_C for its d_i: c − d_i where the pair collides (at least the smallest positive
/// number: touching collides even for a zero clearance), else 0; ∞ for a NaN.
#[inline]
pub fn collision_term(d: f64, c: f64) -> f64 {
    if d.is_nan() {
        f64::INFINITY
    } else if collides(d, c) {
        (c - d).max(f64::MIN_POSITIVE)
    } else {
        0.0
    }
}

/// The distance between two placed solids; where they touch or penetrate and `depth`, the (negative)
/// penetration depth. Without `depth` a penetration is 0: a search only asks whether a pair is closer
/// than the clearance, and the depth query (EPA) allocates.
#[inline]
fn signed(pa: &Pose, a: &Solid, pb: &Pose, b: &Solid, depth: bool) -> f64 {
    let d = query::distance(pa, &*a.shape, pb, &*b.shape).map_or(f64::NAN, |d| d.distance);
    if d > 0.0 || !depth {
        return d;
    }
    // A half-space goes first: with a ball first and the half-space second, parry 0.31 reports the
    // depth plus the ball's radius (−0.15 for a 0.1 m ball sunk 0.05 m; −0.05 the other way round,
    // `distances_match_closed_forms`).
    let contact = if b.unbounded() {
        query::contact(pb, &*b.shape, pa, &*a.shape, 0.0)
    } else {
        query::contact(pa, &*a.shape, pb, &*b.shape, 0.0)
    };
    match contact {
        Ok(Some(c)) => c.dist.min(0.0),
        Ok(None) => 0.0,
        Err(_) => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, Rotation3, Vector3};

    use super::*;
    use crate::domain::cell::Shape;

    /// The signed distance of two shapes placed by frames `fa`, `fb`, as the cell measures it.
    fn distance(a: &Shape, fa: &Frame, b: &Shape, fb: &Frame) -> f64 {
        let (sa, sb) = (a.solid().unwrap().moved(fa), b.solid().unwrap().moved(fb));
        signed(&sa.local, &sa, &sb.local, &sb, true)
    }

    fn at(x: f64, y: f64, z: f64) -> Frame {
        Frame {
            rot: Matrix3::identity(),
            pos: Vector3::new(x, y, z),
        }
    }

    fn sphere(r: f64) -> Shape {
        Shape::Sphere {
            center: [0.0; 3],
            radius: r,
        }
    }

    fn cube(size: [f64; 3]) -> Shape {
        Shape::Box {
            size,
            center: [0.0; 3],
            rpy: [0.0; 3],
        }
    }

    #[test]
    fn distances_match_closed_forms() {
        let close = |got: f64, want: f64| assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        // Sphere–sphere: |c1 − c2| − r1 − r2, negative when they overlap.
        close(
            distance(&sphere(0.1), &at(0.0, 0.0, 0.0), &sphere(0.2), &at(0.3, 0.4, 0.0)),
            0.2,
        );
        close(
            distance(&sphere(0.3), &at(0.0, 0.0, 0.0), &sphere(0.3), &at(0.5, 0.0, 0.0)),
            -0.1,
        );
        // Sphere–box: the distance from the centre to the box (a corner region here) less the radius.
        let b = cube([0.2, 0.4, 0.6]);
        let c = Vector3::new(0.4, 0.5, 0.0_f64);
        let outside = Vector3::new((c.x - 0.1).max(0.0), (c.y - 0.2).max(0.0), 0.0);
        close(
            distance(&sphere(0.05), &at(c.x, c.y, c.z), &b, &at(0.0, 0.0, 0.0)),
            outside.norm() - 0.05,
        );
        // Capsule–capsule: two skew segments along x (at z = 0) and y (at z = 0.5), radii 0.1 and 0.15.
        let along = |from: [f64; 3], to: [f64; 3], radius| Shape::Capsule { from, to, radius };
        close(
            distance(
                &along([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.1),
                &at(0.0, 0.0, 0.0),
                &along([0.0, -1.0, 0.5], [0.0, 1.0, 0.5], 0.15),
                &at(0.0, 0.0, 0.0),
            ),
            0.25,
        );
        // Box–box, axis-aligned: the gap along the separating axis; overlapping, minus the least overlap.
        close(
            distance(&b, &at(0.0, 0.0, 0.0), &cube([0.2, 0.2, 0.2]), &at(0.5, 0.0, 0.0)),
            0.3,
        );
        close(
            distance(&b, &at(0.0, 0.0, 0.0), &cube([0.2, 0.2, 0.2]), &at(0.15, 0.0, 0.0)),
            -0.05,
        );
        // Half-space (the floor at z = 0.1) against a sphere above it and one sunk into it.
        let floor = Shape::Halfspace {
            normal: [0.0, 0.0, 2.0],
            offset: 0.1,
        };
        close(
            distance(&sphere(0.1), &at(0.3, 0.0, 0.5), &floor, &at(0.0, 0.0, 0.0)),
            0.3,
        );
        close(
            distance(&sphere(0.1), &at(0.3, 0.0, 0.15), &floor, &at(0.0, 0.0, 0.0)),
            -0.05,
        );
    }

    /// Points on the surface of the shapes the brute-force check samples.
    fn surface(s: &Shape, n: usize) -> Vec<Vector3<f64>> {
        let mut out = Vec::new();
        match s {
            Shape::Cylinder {
                radius,
                length,
                center,
                rpy,
            } => {
                let r = Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]);
                for i in 0..n {
                    let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                    for j in 0..=n {
                        let z = length * (j as f64 / n as f64 - 0.5);
                        out.push(r * Vector3::new(radius * a.cos(), radius * a.sin(), z) + Vector3::from(*center));
                        // The caps.
                        let rho = radius * j as f64 / n as f64;
                        for zc in [-length / 2.0, length / 2.0] {
                            out.push(r * Vector3::new(rho * a.cos(), rho * a.sin(), zc) + Vector3::from(*center));
                        }
                    }
                }
            }
            Shape::Convex { points } => {
                // A tetrahedron's faces, sampled by barycentric coordinates.
                let p: Vec<Vector3<f64>> = points.iter().map(|p| Vector3::from(*p)).collect();
                for (a, b, c) in [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)] {
                    for i in 0..=n {
                        for j in 0..=n - i {
                            let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                            out.push(p[a] + (p[b] - p[a]) * u + (p[c] - p[a]) * v);
                        }
                    }
                }
            }
            _ => unreachable!("sampled shapes only"),
        }
        out
    }

    #[test]
    fn parry_agrees_with_brute_force_surface_sampling() {
        // A tilted cylinder and a tetrahedron, apart: the distance is the least over pairs of surface
        // points (from above, converging as the sampling gets finer).
        let cylinder = Shape::Cylinder {
            radius: 0.1,
            length: 0.4,
            center: [0.05, -0.02, 0.1],
            rpy: [0.4, -0.3, 0.2],
        };
        let tetra = Shape::Convex {
            points: vec![[0.5, 0.0, 0.0], [0.8, 0.1, 0.0], [0.6, 0.4, 0.1], [0.6, 0.1, 0.35]],
        };
        let d = distance(&cylinder, &Frame::identity(), &tetra, &Frame::identity());
        let (a, b) = (surface(&cylinder, 120), surface(&tetra, 60));
        let brute = a
            .iter()
            .flat_map(|p| b.iter().map(move |q| (p - q).norm()))
            .fold(f64::INFINITY, f64::min);
        assert!(
            d > 0.1 && d <= brute + 1e-12 && brute - d < 2e-3,
            "parry {d}, sampled {brute}"
        );
        // The cylinder's axis is its own z: lying along x (rpy pitch π/2), it reaches x = ±0.2.
        let lying = Shape::Cylinder {
            radius: 0.05,
            length: 0.4,
            center: [0.0; 3],
            rpy: [0.0, std::f64::consts::FRAC_PI_2, 0.0],
        };
        let d = distance(&lying, &Frame::identity(), &sphere(0.1), &at(0.5, 0.0, 0.0));
        assert!((d - 0.2).abs() < 1e-9, "{d}");
    }

    #[test]
    fn bad_shapes_name_the_field() {
        let field = |s: Shape| s.solid().unwrap_err().field;
        assert_eq!(field(sphere(0.0)), "sphere.radius");
        assert_eq!(field(sphere(f64::NAN)), "sphere.radius");
        assert_eq!(field(cube([0.1, -1.0, 0.1])), "box.size[1]");
        let flat = Shape::Convex {
            points: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]],
        };
        assert_eq!(field(flat), "convex.points");
        let three = Shape::Convex {
            points: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        };
        assert_eq!(field(three), "convex.points");
        let zero = Shape::Halfspace {
            normal: [0.0; 3],
            offset: 0.0,
        };
        assert_eq!(field(zero), "halfspace.normal");
    }
}
