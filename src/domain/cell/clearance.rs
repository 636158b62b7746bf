//! d_i of one sample: the least signed distance over the checked pairs at the sample's configuration.
//!
//! Each solid's place is its part's frame composed with its place in that frame. A pair is measured only
//! where lower bounds of its distance come below the distance that matters (the clearance, for a
//! search; the least distance found so far, for a report), so most pairs of a sample cost a few
//! multiplications: the spheres enclosing the two solids, then their enclosing capsules, then the
//! separating axes of their enclosing boxes. Spheres and capsules against each other, and spheres,
//! capsules, boxes and cylinders against a half-space, are closed-form; the other pairs that pass the
//! bounds are parry's. Between the samples of one placement, a pair found far apart is not measured
//! again until its solids could have moved close enough (docs/method.md §9.19, `CellScratch::keys`), and
//! a report measures first the pair that was closest at the sample before, so that the bounds cut the
//! others against a small distance. Allocation-free after [`CellScratch::new`].

use nalgebra::Vector3;
use parry3d_f64::math::{Pose, Vector};
use parry3d_f64::query::details::closest_points_support_map_support_map_with_params;
use parry3d_f64::query::gjk::{self, CsoPoint, GJKResult, VoronoiSimplex};
use parry3d_f64::query::{self, ClosestPoints};
use parry3d_f64::shape::{Ball, Capsule, Segment, Shape as ParryShape};
use serde::{Deserialize, Serialize};

use super::hull::ClimbingHull;
use super::shape::{FrameBox, Kind, Solid, rotation, vector};
use super::{Cell, RobotGeometry};
use crate::domain::geometry::segment_distance;
use crate::domain::kinematics::Frame;
use crate::domain::task::Placement;

/// A solid where it is: the segment of its enclosing capsule, a sphere enclosing it, its enclosing box,
/// and (where it is not round: parry measures it) its pose.
#[derive(Debug, Clone, Copy)]
struct Placed {
    core: (Vector3<f64>, Vector3<f64>),
    /// The centre and radius of a sphere enclosing the capsule.
    ball: (Vector3<f64>, f64),
    frame_box: Option<FrameBox>,
    pose: Pose,
}

impl Placed {
    const NONE: Placed = Placed {
        core: (Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.0)),
        ball: (Vector3::new(0.0, 0.0, 0.0), 0.0),
        frame_box: None,
        pose: Pose::IDENTITY,
    };

    /// `s` in the frame `f`; `fp` gives `f` as parry's pose, asked for only where the solid is not round
    /// (a rotation matrix into a quaternion costs more than the rest).
    #[inline]
    fn of(s: &Solid, f: &Frame, fp: &mut impl FnMut() -> Pose) -> Placed {
        let mut p = Placed::NONE;
        p.update(s, f, fp);
        p
    }

    /// Move to `s` in the frame `f` (as [`Placed::of`]), writing only what the solid uses; returns how
    /// far the ends of its capsule's segment moved (the larger).
    #[inline]
    fn update(&mut self, s: &Solid, f: &Frame, fp: &mut impl FnMut() -> Pose) -> f64 {
        let core = (f.rot * s.bound.0 + f.pos, f.rot * s.bound.1 + f.pos);
        let moved = (core.0 - self.core.0).norm().max((core.1 - self.core.1).norm());
        self.core = core;
        self.ball = ((core.0 + core.1) * 0.5, s.ball_radius);
        if !s.round() {
            self.frame_box = s.frame_box.map(|b| b.moved(f));
            self.pose = fp() * s.local;
        }
        moved
    }

    /// The solid as parry measures it: a round one by its core (its segment, or its centre as a
    /// segment of one point) where `core`, else whole (a ball or a capsule built where it is, in world
    /// coordinates: no pose to compose); any other its shape at its pose.
    #[inline]
    fn parry<R>(&self, s: &Solid, core: bool, f: impl FnOnce(&Pose, &dyn ParryShape) -> R) -> R {
        if !s.round() {
            return f(&self.pose, &*s.shape);
        }
        let (a, b, r) = (vector(&self.core.0), vector(&self.core.1), s.bound.2);
        match (core, a == b) {
            (true, _) => f(&Pose::IDENTITY, &Segment::new(a, b)),
            (false, true) => f(&Pose::from_translation(a), &Ball::new(r)),
            (false, false) => f(&Pose::IDENTITY, &Capsule::new(a, b, r)),
        }
    }
}

/// What measuring a cell's samples needs, allocated once per workspace: where the robot's solids are at
/// the sample and the obstacles at the placement, the pairs to measure, and the bounds carried from one
/// sample to the next.
#[derive(Debug, Clone)]
pub struct CellScratch {
    /// Per robot solid (parts in order, each part's solids in order).
    robot: Vec<Placed>,
    /// Index of each part's first solid in `robot`.
    first: Vec<usize>,
    obstacles: Vec<Placed>,
    /// World normal and a point of each half-space obstacle (unused for the others).
    planes: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// Each robot solid's part and place in it.
    owner: Vec<(usize, usize)>,
    /// Every pair of solids checked, grouped by their pair of parts (the self pairs, then the obstacle
    /// pairs, in the cell's order): each group's parts and its range in `pairs`.
    pairs: Vec<SolidPair>,
    groups: Vec<(Closest, std::ops::Range<usize>)>,
    /// The group closest at the sample measured before, since the placement was placed.
    last: Option<usize>,
    /// Frame 0 where the base's solids were placed: it does not move with the joints.
    base_at: Option<Frame>,
    /// Per robot solid, how far any of its points may have moved since the placement was placed: the
    /// sum over samples of its largest displacement from one to the next.
    travel: Vec<f64>,
    /// Per part, its frame's rotation at the sample before (for the displacement of its solids).
    turned: Vec<nalgebra::Matrix3<f64>>,
    /// Per solid pair, a lower bound ℓ of its distance where it was last measured, plus both solids'
    /// `travel` then: ℓ − (their travel since) bounds its distance now, so a pair that stays far from
    /// the distance that matters is not measured again (−∞: measure it).
    keys: Vec<f64>,
    /// Per solid pair, the direction that separated it where it was last measured (see [`Warm`]).
    warm: Vec<Warm>,
}

/// What a pair's last measurement leaves for the next: a unit vector `dir` (world) from its first solid
/// towards its second along which GJK last found them apart, and the hull vertices where the climbs
/// along `dir` and `−dir` last ended. Along a path the pair's relative pose changes little from one
/// sample to the next, so the gap between the solids' projections on `dir` stays near their distance
/// and bounds it from below (see [`support_value`]): a pair close by the arm's build is then settled by
/// two short climbs where it needed a GJK query. What is carried only chooses which pairs are measured,
/// never what a measurement gives, and [`Cell::place`] clears it: an evaluation's bits do not depend
/// on what the workspace evaluated before.
#[derive(Debug, Clone, Copy)]
struct Warm {
    /// NaN: no direction yet.
    dir: Vector3<f64>,
    from: [u32; 2],
    /// The points of both solids (each in its own shape's frame) that made GJK's simplex when it
    /// ended, `corners` of them: the next query at the next sample starts from them (see
    /// [`pair_distance`]).
    simplex: [(Vector, Vector); 3],
    corners: usize,
}

impl Warm {
    const NONE: Warm = Warm {
        dir: Vector3::new(f64::NAN, f64::NAN, f64::NAN),
        from: [u32::MAX; 2],
        simplex: [(Vector::ZERO, Vector::ZERO); 3],
        corners: 0,
    };
}

/// Two solids to measure: a robot solid `a` (index into `CellScratch::robot`) and `b`, a robot solid
/// or an `obstacle`.
#[derive(Debug, Clone, Copy)]
struct SolidPair {
    a: usize,
    b: usize,
    obstacle: bool,
    /// Its parts.
    parts: Closest,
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
        let (mut first, mut owner) = (Vec::new(), Vec::new());
        let (mut pairs, mut groups) = (Vec::new(), Vec::new());
        if let Some(g) = &cell.geometry {
            for (p, part) in g.parts.iter().enumerate() {
                first.push(owner.len());
                owner.extend((0..part.solids.len()).map(|k| (p, k)));
            }
            let mut group = |pair: Closest, solids: &mut dyn Iterator<Item = SolidPair>| {
                let start = pairs.len();
                pairs.extend(solids);
                groups.push((pair, start..pairs.len()));
            };
            for &[a, b] in &g.self_pairs {
                let (na, nb) = (g.parts[a].solids.len(), g.parts[b].solids.len());
                let (fa, fb) = (first[a], first[b]);
                group(
                    Closest::SelfPair(a, b),
                    &mut (0..na).flat_map(|ka| {
                        (0..nb).map(move |kb| SolidPair {
                            a: fa + ka,
                            b: fb + kb,
                            obstacle: false,
                            parts: Closest::SelfPair(a, b),
                        })
                    }),
                );
            }
            for &[p, o] in &cell.obstacle_pairs {
                let fp = first[p];
                group(
                    Closest::Obstacle(p, o),
                    &mut (0..g.parts[p].solids.len()).map(|k| SolidPair {
                        a: fp + k,
                        b: o,
                        obstacle: true,
                        parts: Closest::Obstacle(p, o),
                    }),
                );
            }
        }
        let parts = first.len();
        CellScratch {
            robot: vec![Placed::NONE; owner.len()],
            first,
            obstacles: vec![Placed::NONE; cell.obstacles.len()],
            planes: vec![(Vector3::zeros(), Vector3::zeros()); cell.obstacles.len()],
            last: None,
            base_at: None,
            travel: vec![0.0; owner.len()],
            turned: vec![nalgebra::Matrix3::identity(); parts],
            keys: vec![f64::NEG_INFINITY; pairs.len()],
            warm: vec![Warm::NONE; pairs.len()],
            owner,
            pairs,
            groups,
        }
    }
}

/// A frame as parry's pose.
#[inline]
fn pose_of(f: &Frame) -> Pose {
    Pose::from_parts(vector(&f.pos), rotation(&f.rot))
}

/// How a sample's pairs are measured: stopping at the first that collides (a search), or all of them
/// for the least distance (a report).
#[derive(Clone, Copy)]
struct Measure {
    clearance: f64,
    stop_at_collision: bool,
}

impl Measure {
    /// Whether a pair whose distance is at least `lower` still matters.
    #[inline]
    fn wanted(self, lower: f64, best: f64) -> bool {
        if self.stop_at_collision {
            collides(lower, self.clearance)
        } else {
            lower < best
        }
    }

    /// Take a pair's distance `d` into `best`; true where the search may stop: the pair collides. A
    /// NaN distance (parry failed) counts as −∞: it collides.
    #[inline]
    fn consider(self, best: &mut (f64, Closest), d: f64, pair: Closest) -> bool {
        let taken = if self.stop_at_collision {
            collides(d, self.clearance)
        } else {
            d < best.0 || d.is_nan()
        };
        if taken {
            *best = (if d.is_nan() { f64::NEG_INFINITY } else { d }, pair);
        }
        taken && self.stop_at_collision
    }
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
            let placed = Placed::of(s, &a, &mut || pa);
            scratch.obstacles[i] = placed;
            if s.unbounded() {
                let n = s.shape.as_halfspace().expect("only a half-space is unbounded").normal;
                let n: Vector3<f64> = Vector3::new(n.x, n.y, n.z);
                scratch.planes[i] = (a.rot * n, placed.core.0);
            }
        }
        scratch.last = None;
        scratch.keys.fill(f64::NEG_INFINITY);
        scratch.warm.fill(Warm::NONE);
    }

    /// d_i at the configuration whose part frames are `frames` (frame 0, then each link's), with the
    /// pair it was measured between. With `stop_at_collision`, stops at the first pair that collides
    /// ([`collides`]; a search needs no more) and reports its distance, 0 where they touch or penetrate
    /// and parry measured them; where none collides, +∞ and [`Closest::None`]. Without, the least
    /// signed distance over every checked pair.
    pub fn sample(&self, frames: &[Frame], scratch: &mut CellScratch, stop_at_collision: bool) -> (f64, Closest) {
        let Some(g) = &self.geometry else {
            return (f64::INFINITY, Closest::None);
        };
        // The base (frame 0) stays where it is along the path: placed again only where it moved (and
        // then no bound carried from before holds).
        let moved = scratch.base_at != Some(frames[0]);
        if moved {
            scratch.base_at = Some(frames[0]);
            scratch.keys.fill(f64::NEG_INFINITY);
        }
        for (p, part) in g.parts.iter().enumerate().skip(usize::from(!moved)) {
            let f = &frames[p];
            let mut fp = None;
            let mut pose = || *fp.get_or_insert_with(|| pose_of(f));
            // A point of a solid is a point of its capsule's segment plus a vector of length at most its
            // radius turned with the part: it moves by at most the segment's ends' largest move plus the
            // radius times ‖R − R_before‖ (the Frobenius norm bounds the spectral one). A round solid's
            // distances follow its segment alone.
            let turn = (f.rot - scratch.turned[p]).norm();
            scratch.turned[p] = f.rot;
            let first = scratch.first[p];
            let placed = &mut scratch.robot[first..first + part.solids.len()];
            let travel = &mut scratch.travel[first..first + part.solids.len()];
            for ((s, at), t) in part.solids.iter().zip(placed).zip(travel) {
                let ends = at.update(s, f, &mut pose);
                *t += if s.round() { ends } else { ends + s.bound.2 * turn };
            }
        }
        let m = Measure {
            clearance: self.clearance,
            stop_at_collision,
        };
        let mut best = (f64::INFINITY, Closest::None);
        // A report starts from the pair closest at the sample before: its distance cuts the others.
        let first = match scratch.last {
            Some(i) if !stop_at_collision => scratch.groups[i].1.clone(),
            _ => 0..0,
        };
        let all = scratch.pairs.len();
        let stopped = self.measure(g, first.clone(), scratch, m, &mut best)
            || self.measure(g, 0..first.start, scratch, m, &mut best)
            || self.measure(g, first.end..all, scratch, m, &mut best);
        if !stopped && !stop_at_collision {
            scratch.last = scratch.groups.iter().position(|(pair, _)| *pair == best.1);
        }
        best
    }

    /// Measure the solid pairs `range` into `best`; true where the search may stop (a pair collides).
    #[inline]
    fn measure(
        &self,
        g: &RobotGeometry,
        range: std::ops::Range<usize>,
        scratch: &mut CellScratch,
        m: Measure,
        best: &mut (f64, Closest),
    ) -> bool {
        let CellScratch {
            robot,
            obstacles,
            planes,
            owner,
            pairs,
            travel,
            keys,
            warm,
            ..
        } = scratch;
        let (keys, warm) = (&mut keys[range.clone()], &mut warm[range.clone()]);
        for ((sp, key), warm) in pairs[range].iter().zip(keys).zip(warm) {
            let moved = travel[sp.a] + if sp.obstacle { 0.0 } else { travel[sp.b] };
            // Far from the distance that matters when last measured, and not moved enough since.
            if !m.wanted(*key - moved, best.0) {
                continue;
            }
            let pa = &robot[sp.a];
            let pb = if sp.obstacle { &obstacles[sp.b] } else { &robot[sp.b] };
            // The enclosing spheres (a half-space's is infinite).
            let reach = pa.ball.1 + pb.ball.1 + if m.stop_at_collision { m.clearance } else { best.0 };
            let apart = (pa.ball.0 - pb.ball.0).norm_squared();
            if reach >= 0.0 && apart > reach * reach {
                *key = apart.sqrt() - pa.ball.1 - pb.ball.1 + moved;
                continue;
            }
            let (part_a, ka) = owner[sp.a];
            let sa = &g.parts[part_a].solids[ka];
            let (sb, plane) = if sp.obstacle {
                let sb = &self.obstacles[sp.b].1;
                (sb, sb.unbounded().then_some(&planes[sp.b]))
            } else {
                let (part_b, kb) = owner[sp.b];
                (&g.parts[part_b].solids[kb], None)
            };
            match pair_distance(sa, pa, sb, pb, plane, m, best.0, warm) {
                Measured::AtLeast(lower) => *key = lower + moved,
                Measured::Distance(d) => {
                    // A depth bounds nothing once it is measured without EPA (a search's 0): pairs that
                    // touch or penetrate are measured again.
                    *key = if d > 0.0 { d + moved } else { f64::NEG_INFINITY };
                    if m.consider(best, d, sp.parts) {
                        return true;
                    }
                }
            }
        }
        false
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

/// What [`pair_distance`] found: the signed distance, or a lower bound of it that is at least the
/// distance that matters.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Measured {
    Distance(f64),
    AtLeast(f64),
}

/// The signed distance of two placed solids where it matters, else a lower bound of it at least the
/// distance that matters (the clearance, for a search; else `best`, the least so far). `plane` is
/// the world normal and a point of `b` where `b` is a half-space; `warm` what the pair's measurement
/// at the sample before left, updated.
#[allow(clippy::too_many_arguments)]
#[inline]
fn pair_distance(
    a: &Solid,
    pa: &Placed,
    b: &Solid,
    pb: &Placed,
    plane: Option<&(Vector3<f64>, Vector3<f64>)>,
    m: Measure,
    best: f64,
    warm: &mut Warm,
) -> Measured {
    let wanted = |lower: f64| m.wanted(lower, best);
    let ra = a.bound.2;
    if let Some((n, at)) = plane {
        // Against a half-space: the least of n·(p − at) over the solid, from its support point.
        let height = |p: &Vector3<f64>| n.dot(&(p - at));
        let (d, exact) = match (a.kind, &pa.frame_box) {
            (Kind::Round, _) => (height(&pa.core.0).min(height(&pa.core.1)) - ra, true),
            (Kind::Cylinder, _) => {
                // An end disc's lowest point: its centre less r times the part of n across the axis.
                let axis = (pa.core.1 - pa.core.0).normalize();
                let across = (1.0 - n.dot(&axis).powi(2)).max(0.0).sqrt();
                (height(&pa.core.0).min(height(&pa.core.1)) - ra * across, true)
            }
            (kind, Some(bx)) => (height(&bx.center) - support(bx, n), kind == Kind::Box),
            (_, None) => (height(&pa.core.0).min(height(&pa.core.1)) - ra, false),
        };
        if exact {
            return Measured::Distance(d);
        }
        if !wanted(d) {
            return Measured::AtLeast(d);
        }
    } else {
        // The enclosing capsules (the caller compared the enclosing spheres): exact where both solids
        // are round.
        let rb = b.bound.2;
        let capsules = segment_distance(&pa.core.0, &pa.core.1, &pb.core.0, &pb.core.1) - ra - rb;
        if a.round() && b.round() {
            return Measured::Distance(capsules);
        }
        if !wanted(capsules) {
            return Measured::AtLeast(capsules);
        }
        // Separating axes: each enclosing box's own three.
        for (bx, s, p) in [(&pa.frame_box, b, pb), (&pb.frame_box, a, pa)] {
            if let Some(bx) = bx {
                let gap = box_gap(bx, s, p);
                if !wanted(gap) {
                    return Measured::AtLeast(gap);
                }
            }
        }
        // The axis that separated them at the sample before.
        if !warm.dir.x.is_nan() {
            let u = warm.dir;
            let gap = -support_value(a, pa, &u, &mut warm.from[0]) - support_value(b, pb, &-u, &mut warm.from[1]);
            if !wanted(gap) {
                return Measured::AtLeast(gap);
            }
        }
    }
    // parry measures the round solid of the two (at most one is) by its core, and its radius comes off
    // after: GJK between polytopes ends on the exact distance, about a rounded shape only within some
    // µm (a box to a capsule: 3e-6 m off). Where the cores themselves meet, the whole shapes' depth.
    let r = if a.round() {
        ra
    } else if b.round() {
        b.bound.2
    } else {
        0.0
    };
    // A half-space goes first (see `signed`).
    let both = |core: bool, f: &mut PairQuery<'_>| {
        pa.parry(a, core, |p1, g1| {
            pb.parry(b, core, |p2, g2| {
                if b.unbounded() {
                    f(p2, g2, p1, g1)
                } else {
                    f(p1, g1, p2, g2)
                }
            })
        })
    };
    let margin = if m.stop_at_collision { m.clearance } else { best };
    let cores = if !b.unbounded() {
        // Both bounded: parry's GJK between their support maps, called as its query dispatcher does
        // (the same iterations, within the margin where it is finite) for the direction it ends on.
        let prediction = if margin.is_finite() {
            (margin + r).max(0.0)
        } else {
            f64::MAX
        };
        // Two solids that are not round keep their shapes' frames from one sample to the next, so the
        // points of each that ended GJK's last query are points of it still: their differences are
        // points of the pair's Minkowski difference now, a simplex GJK may start from (its bounds
        // hold from any simplex of such points). Where the pair's closest features are those of the
        // sample before, that ends the query at its first support point; the distance is GJK's, to
        // its tolerance, either way. A round solid is measured by its core, built where it is at
        // each sample: its points of the sample before are not its points now.
        let keeps = !a.round() && !b.round();
        let (d, dir) = pa.parry(a, true, |p1, g1| {
            pb.parry(b, true, |p2, g2| {
                let (Some(s1), Some(s2)) = (g1.as_support_map(), g2.as_support_map()) else {
                    return (f64::NAN, None);
                };
                let pos12 = p1.inv_mul(p2);
                let mut simplex = VoronoiSimplex::new();
                let corners = &warm.simplex[..if keeps { warm.corners } else { 0 }];
                let result = if let Some(((a0, b0), rest)) = corners.split_first() {
                    simplex.reset(CsoPoint::new(*a0, pos12.transform_point(*b0)));
                    for (a1, b1) in rest {
                        simplex.add_point(CsoPoint::new(*a1, pos12.transform_point(*b1)));
                    }
                    gjk::closest_points(&pos12, s1, s2, prediction, true, &mut simplex)
                } else {
                    closest_points_support_map_support_map_with_params(&pos12, s1, s2, prediction, &mut simplex, None)
                };
                warm.corners = 0;
                if keeps && simplex.dimension() < 3 && !matches!(result, GJKResult::Intersection) {
                    for i in 0..=simplex.dimension() {
                        let p = simplex.point(i);
                        warm.simplex[i] = (p.orig1, pos12.inverse_transform_point(p.orig2));
                    }
                    warm.corners = simplex.dimension() + 1;
                }
                match result {
                    GJKResult::ClosestPoints(x, y, dir) => ((x - y).length(), Some(p1.rotation * dir)),
                    // Farther than the margin; without one, GJK did not converge (parry's distance
                    // then says 0).
                    GJKResult::NoIntersection(dir) => (
                        if margin.is_finite() { f64::INFINITY } else { 0.0 },
                        Some(p1.rotation * dir),
                    ),
                    GJKResult::Intersection => (0.0, None),
                    GJKResult::Proximity(_) => (f64::NAN, None),
                }
            })
        });
        if let Some(dir) = dir.filter(|d| d.is_finite()) {
            warm.dir = Vector3::new(dir.x, dir.y, dir.z);
        }
        d
    } else if margin.is_finite() {
        // Within the margin only: GJK stops as soon as it proves the pair farther apart.
        let mut within = f64::NAN;
        both(true, &mut |p1, g1, p2, g2| {
            within = match query::closest_points(p1, g1, p2, g2, (margin + r).max(0.0)) {
                Ok(ClosestPoints::Disjoint) => f64::INFINITY,
                Ok(ClosestPoints::WithinMargin(x, y)) => (x - y).length(),
                Ok(ClosestPoints::Intersecting) => 0.0,
                Err(_) => f64::NAN,
            };
            0.0
        });
        within
    } else {
        both(true, &mut |p1, g1, p2, g2| {
            query::distance(p1, g1, p2, g2).map_or(f64::NAN, |d| d.distance)
        })
    };
    if cores == f64::INFINITY {
        // Farther than the margin.
        return Measured::AtLeast(margin);
    }
    if cores > 0.0 || cores.is_nan() || m.stop_at_collision {
        // Apart (or the search, which needs no depth): the distance less the radius, negative where
        // the rounding alone overlaps (then its depth exactly).
        return Measured::Distance(cores - r);
    }
    // `both` put a half-space first already.
    Measured::Distance(both(false, &mut |p1, g1, p2, g2| signed(p1, g1, false, p2, g2, true)))
}

/// A query on two shapes at their poses.
type PairQuery<'a> = dyn FnMut(&Pose, &dyn ParryShape, &Pose, &dyn ParryShape) -> f64 + 'a;

/// The support value h(u) = max over the solid's points x of u·x, `u` a unit vector (world), for a
/// bounded solid: for any unit u and solids A, B, every a ∈ A and b ∈ B have |b − a| ≥ u·(b − a) ≥
/// −h_A(u) − h_B(−u), so that gap bounds their distance from below whatever u is. Exact for each kind:
/// a capsule's is its segment's farther end plus the radius, a cylinder's its farther end disc's
/// centre plus r·√(1 − (u·axis)²), a box's its centre plus its half extent along u, a hull's its
/// vertex farthest along u, climbed to from `from` (then where the climb ended).
#[inline]
fn support_value(s: &Solid, p: &Placed, u: &Vector3<f64>, from: &mut u32) -> f64 {
    let ends = || u.dot(&p.core.0).max(u.dot(&p.core.1));
    match (s.kind, &p.frame_box) {
        (Kind::Round, _) => ends() + s.bound.2,
        (Kind::Cylinder, _) => {
            let axis = p.core.1 - p.core.0;
            let along = u.dot(&axis) / axis.norm();
            ends() + s.bound.2 * (1.0 - along * along).max(0.0).sqrt()
        }
        (Kind::Box, Some(bx)) => u.dot(&bx.center) + support(bx, u),
        _ => {
            let local = p.pose.rotation.inverse() * vector(u);
            let at = u.dot(&Vector3::new(
                p.pose.translation.x,
                p.pose.translation.y,
                p.pose.translation.z,
            ));
            if let Some(hull) = s.shape.as_shape::<ClimbingHull>() {
                let i = hull.support_index_from(local, *from);
                *from = i as u32;
                at + local.dot(hull.hull().points()[i])
            } else if let Some(map) = s.shape.as_support_map() {
                at + local.dot(map.local_support_point(local))
            } else {
                f64::INFINITY
            }
        }
    }
}

/// Half the extent of a box along the unit vector `u`: Σ_j h_j |u·e_j|.
#[inline]
fn support(bx: &FrameBox, u: &Vector3<f64>) -> f64 {
    (0..3).map(|j| bx.half[j] * u.dot(&bx.axes.column(j)).abs()).sum()
}

/// A lower bound of the distance between a box and a placed solid: the largest gap between their
/// projections on the box's three axes (a round solid projects as its capsule, another solid as its
/// own box).
#[inline]
fn box_gap(bx: &FrameBox, s: &Solid, p: &Placed) -> f64 {
    let mut gap = f64::NEG_INFINITY;
    for k in 0..3 {
        let u = bx.axes.column(k).into_owned();
        let (lo, hi) = match (&p.frame_box, s.round()) {
            (Some(other), false) => {
                let (c, h) = (u.dot(&other.center), support(other, &u));
                (c - h, c + h)
            }
            _ => {
                let (x, y) = (u.dot(&p.core.0), u.dot(&p.core.1));
                (x.min(y) - s.bound.2, x.max(y) + s.bound.2)
            }
        };
        let c = u.dot(&bx.center);
        gap = gap.max(lo - (c + bx.half[k])).max((c - bx.half[k]) - hi);
    }
    gap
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

/// The distance between two shapes at their poses; where they touch or penetrate and `depth`, the
/// (negative) penetration depth. Without `depth` a penetration is 0: a search only asks whether a pair
/// is closer than the clearance, and the depth query (EPA) allocates. `b_unbounded`: the second is a
/// half-space.
#[inline]
fn signed(pa: &Pose, a: &dyn ParryShape, b_unbounded: bool, pb: &Pose, b: &dyn ParryShape, depth: bool) -> f64 {
    let d = query::distance(pa, a, pb, b).map_or(f64::NAN, |d| d.distance);
    if d > 0.0 || !depth {
        return d;
    }
    // A half-space goes first: with a ball first and the half-space second, parry 0.31 reports the
    // depth plus the ball's radius (−0.15 for a 0.1 m ball sunk 0.05 m; −0.05 the other way round,
    // `distances_match_closed_forms`).
    let contact = if b_unbounded {
        query::contact(pb, b, pa, a, 0.0)
    } else {
        query::contact(pa, a, pb, b, 0.0)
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
    use crate::domain::cell::{Part, RobotGeometry, Shape};
    use parry3d_f64::shape::SharedShape;

    /// The signed distance of two shapes placed by frames `fa`, `fb`, as the cell measures it.
    fn distance(a: &Shape, fa: &Frame, b: &Shape, fb: &Frame) -> f64 {
        let (sa, sb) = (a.solid().unwrap().moved(fa), b.solid().unwrap().moved(fb));
        signed(&sa.local, &*sa.shape, sb.unbounded(), &sb.local, &*sb.shape, true)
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

    /// A small deterministic generator (xorshift), for the randomised checks below.
    struct Rng(u64);

    impl Rng {
        fn unit(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn within(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.unit()
        }
        fn point(&mut self, r: f64) -> [f64; 3] {
            [self.within(-r, r), self.within(-r, r), self.within(-r, r)]
        }
        fn frame(&mut self) -> Frame {
            let [a, b, c] = self.point(std::f64::consts::PI);
            Frame {
                rot: *Rotation3::from_euler_angles(a, b, c).matrix(),
                pos: Vector3::from(self.point(0.4)),
            }
        }
        /// One bounded shape of each kind in turn, sized 2 cm to 30 cm.
        fn shape(&mut self, i: usize) -> Shape {
            let size = |g: &mut Rng| g.within(0.02, 0.3);
            match i % 5 {
                0 => Shape::Sphere {
                    center: self.point(0.1),
                    radius: size(self),
                },
                1 => Shape::Capsule {
                    from: self.point(0.2),
                    to: self.point(0.2),
                    radius: size(self) / 2.0,
                },
                2 => Shape::Box {
                    size: [size(self), size(self), size(self)],
                    center: self.point(0.1),
                    rpy: self.point(3.0),
                },
                3 => Shape::Cylinder {
                    radius: size(self) / 2.0,
                    length: size(self),
                    center: self.point(0.1),
                    rpy: self.point(3.0),
                },
                _ => Shape::Convex {
                    points: (0..8).map(|_| self.point(0.15)).collect(),
                },
            }
        }
        fn halfspace(&mut self) -> Shape {
            Shape::Halfspace {
                normal: self.point(1.0),
                offset: self.within(-0.3, 0.3),
            }
        }
    }

    fn placed(s: &Solid, f: &Frame) -> Placed {
        Placed::of(s, f, &mut || pose_of(f))
    }

    /// The signed distance by parry alone, every pair measured (the depth where they penetrate). Round
    /// solids apart: parry's distance of their cores (segments, or centres) less their radii, which is
    /// the signed distance of the rounded solids; parry's GJK about a rounded solid itself ends some µm
    /// off (checked against it within 5e-5 m where they are apart).
    fn truth(a: &Solid, fa: &Frame, b: &Solid, fb: &Frame) -> f64 {
        let (sa, sb) = (a.moved(fa), b.moved(fb));
        let whole = signed(&sa.local, &*sa.shape, sb.unbounded(), &sb.local, &*sb.shape, true);
        if sb.unbounded() || !(sa.round() || sb.round()) {
            return whole;
        }
        let core = |s: &Solid| -> (Pose, SharedShape, f64) {
            if s.round() {
                let seg = Segment::new(vector(&s.bound.0), vector(&s.bound.1));
                (Pose::IDENTITY, SharedShape::new(seg), s.bound.2)
            } else {
                (s.local, s.shape.clone(), 0.0)
            }
        };
        let ((p1, g1, r1), (p2, g2, r2)) = (core(&sa), core(&sb));
        let d = query::distance(&p1, &*g1, &p2, &*g2).unwrap().distance;
        if d <= 0.0 {
            return whole;
        }
        let d = d - r1 - r2;
        // Apart, the two agree to GJK's accuracy; where the roundings overlap, parry's EPA depth is
        // an approximation and the cores' the exact depth.
        assert!(d < 0.0 || (d - whole).abs() < 5e-5, "cores {d} vs whole {whole}");
        d
    }

    /// A pair measured for the first time.
    fn fresh() -> Warm {
        Warm::NONE
    }

    const REPORT: Measure = Measure {
        clearance: 0.0,
        stop_at_collision: false,
    };

    #[test]
    fn bounds_never_exceed_the_distance_and_closed_forms_agree_with_parry() {
        let mut g = Rng(0x9e3779b97f4a7c15);
        let mut apart = 0;
        for i in 0..4000 {
            let (a, fa) = (g.shape(i).solid().unwrap(), g.frame());
            let b = if i % 7 == 6 { g.halfspace() } else { g.shape(i / 5 + 1) }
                .solid()
                .unwrap();
            let fb = g.frame();
            let (pa, pb) = (placed(&a, &fa), placed(&b, &fb));
            let t = truth(&a, &fa, &b, &fb);
            apart += usize::from(t > 0.0);
            // Every lower bound the cell cuts with is at most the distance (where that is positive).
            let at_most =
                |bound: f64, what: &str| assert!(bound <= t.max(0.0) + 1e-12, "{what} {bound} > {t} for {a:?} / {b:?}");
            if !b.unbounded() {
                at_most((pa.ball.0 - pb.ball.0).norm() - pa.ball.1 - pb.ball.1, "spheres");
                at_most(
                    segment_distance(&pa.core.0, &pa.core.1, &pb.core.0, &pb.core.1) - a.bound.2 - b.bound.2,
                    "capsules",
                );
                if let Some(bx) = &pa.frame_box {
                    at_most(box_gap(bx, &b, &pb), "box of a");
                }
                if let Some(bx) = &pb.frame_box {
                    at_most(box_gap(bx, &a, &pa), "box of b");
                }
            }
            // A report measures the pair as parry does: closed forms where they apply (depths too).
            let plane = b.unbounded().then(|| {
                let n = b.shape.as_halfspace().unwrap().normal;
                (fb.rot * Vector3::new(n.x, n.y, n.z), pb.core.0)
            });
            let Measured::Distance(d) =
                pair_distance(&a, &pa, &b, &pb, plane.as_ref(), REPORT, f64::INFINITY, &mut fresh())
            else {
                panic!("a report measures every pair while nothing is known");
            };
            if let (Some(bx), true) = (&pa.frame_box, a.kind == Kind::Box && b.round() && t > 0.0) {
                // The box's distance to the capsule's segment, less its radius: the point-to-box distance
                // is convex along the segment, so a ternary search finds its least.
                let to_box = |p: Vector3<f64>| {
                    let l = bx.axes.transpose() * (p - bx.center);
                    Vector3::from_fn(|k, _| (l[k].abs() - bx.half[k]).max(0.0)).norm()
                };
                let at = |u: f64| pb.core.0 + (pb.core.1 - pb.core.0) * u;
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..200 {
                    let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
                    if to_box(at(m1)) < to_box(at(m2)) {
                        hi = m2
                    } else {
                        lo = m1
                    }
                }
                let exact = to_box(at(lo)) - b.bound.2;
                assert!((d - exact).abs() < 1e-9, "box to capsule {d}, exactly {exact}");
            }
            let tol = if t > 0.0 { 1e-9 } else { 1e-6 };
            assert!(
                (d - t).abs() < tol,
                "{d} vs parry {t} for {a:?} at {fa:?} / {b:?} at {fb:?}"
            );
            // A search agrees on whether the pair collides, for any clearance.
            let c = g.within(0.0, 0.1);
            let search = Measure {
                clearance: c,
                stop_at_collision: true,
            };
            if (t - c).abs() > 1e-9 && t.abs() > 1e-9 {
                let d = pair_distance(&a, &pa, &b, &pb, plane.as_ref(), search, f64::INFINITY, &mut fresh());
                let found = match d {
                    Measured::Distance(d) => collides(d, c),
                    Measured::AtLeast(lower) => {
                        assert!(lower <= t.max(0.0) + 1e-12, "bound {lower} > {t}");
                        false
                    }
                };
                assert_eq!(found, collides(t, c), "{d:?} vs {t}, c = {c}");
            }
        }
        assert!(
            (1000..3600).contains(&apart),
            "{apart} of 4000 apart: both sides are exercised"
        );
    }

    #[test]
    fn a_sample_measures_the_least_distance_of_its_pairs() {
        let mut g = Rng(0x2545f4914f6cdd1d);
        for round in 0..200 {
            // Five parts of one or two solids, every non-adjacent pair checked; three obstacles and a
            // half-space.
            let parts: Vec<Part> = (0..5)
                .map(|p| Part {
                    name: format!("p{p}"),
                    solids: (0..1 + (round + p) % 2)
                        .map(|k| g.shape(round + p + k).solid().unwrap())
                        .collect(),
                })
                .collect();
            let self_pairs = (0..5).flat_map(|a| (a + 2..5).map(move |b| [a, b])).collect();
            let mut obstacles: Vec<(String, Solid)> = (0..3)
                .map(|o| (format!("o{o}"), g.shape(round + o + 2).solid().unwrap()))
                .collect();
            obstacles.push(("floor".into(), g.halfspace().solid().unwrap()));
            let obstacle_pairs = (0..5).flat_map(|p| (0..4).map(move |o| [p, o])).collect();
            let cell = Cell {
                clearance: g.within(0.0, 0.05),
                obstacles,
                geometry: Some(std::sync::Arc::new(RobotGeometry {
                    parts,
                    self_pairs,
                    disabled: Vec::new(),
                })),
                obstacle_pairs,
                base_region: None,
            };
            let mut scratch = CellScratch::new(&cell);
            cell.place(&Placement::from([0.0; 4]), &mut scratch);
            let geometry = cell.geometry.as_ref().unwrap();
            // Several configurations far apart, then a walk of small steps (as along a path): each
            // starts from the pair closest at the one before, and the bounds carried from the samples
            // before cut pairs that stay far.
            let mut frames: Vec<Frame> = (0..5).map(|_| g.frame()).collect();
            for step in 0..44 {
                if step < 4 {
                    frames = (0..5).map(|_| g.frame()).collect();
                } else {
                    for f in frames.iter_mut().skip(1) {
                        let [a, b, c] = g.point(0.03);
                        f.rot = Rotation3::from_euler_angles(a, b, c).matrix() * f.rot;
                        f.pos += Vector3::from(g.point(0.01));
                    }
                }
                let mut least = f64::INFINITY;
                for [a, b] in &geometry.self_pairs {
                    for sa in &geometry.parts[*a].solids {
                        for sb in &geometry.parts[*b].solids {
                            least = least.min(truth(sa, &frames[*a], sb, &frames[*b]));
                        }
                    }
                }
                for [p, o] in &cell.obstacle_pairs {
                    for sp in &geometry.parts[*p].solids {
                        least = least.min(truth(sp, &frames[*p], &cell.obstacles[*o].1, &Frame::identity()));
                    }
                }
                let (d, closest) = cell.sample(&frames, &mut scratch, false);
                let tol = if least > 0.0 { 1e-9 } else { 1e-6 };
                assert!((d - least).abs() < tol, "round {round}: {d} vs {least}");
                assert_ne!(closest, Closest::None);
                if (least - cell.clearance).abs() > 1e-9 && least.abs() > 1e-9 {
                    let (d, _) = cell.sample(&frames, &mut scratch, true);
                    assert_eq!(
                        collides(d, cell.clearance),
                        collides(least, cell.clearance),
                        "round {round}"
                    );
                }
            }
        }
    }

    /// `n` points of a squashed, rounded cloud `size` across (most on or near their hull, as a mesh's
    /// are): a hull of hundreds of vertices, where a climb takes several steps and GJK many iterations.
    fn mesh(n: usize, salt: f64, size: f64) -> Vec<[f64; 3]> {
        let f = |i: usize, a: f64| ((i as f64 + salt) * a).fract() * 2.0 - 1.0;
        (0..n)
            .map(|i| {
                let v = Vector3::new(f(i, 0.754877666), f(i, 0.569840291), f(i, 0.362437433));
                let v = v / v.norm().max(0.3);
                [size * v.x, size * 0.4 * v.y, size * (0.3 * v.z + 0.1 * v.x * v.x)]
            })
            .collect()
    }

    /// A unit vector, uniform enough over the sphere.
    fn direction(g: &mut Rng) -> Vector3<f64> {
        loop {
            let v = Vector3::from(g.point(1.0));
            if (0.1..=1.0).contains(&v.norm()) {
                return v.normalize();
            }
        }
    }

    #[test]
    fn support_values_are_the_solids_farthest_points_along_the_direction() {
        let mut g = Rng(0x853c49e6748fea9b);
        for i in 0..2000 {
            let shape = if i % 6 == 5 {
                Shape::Convex {
                    points: mesh(300, i as f64 * 0.01, 0.2),
                }
            } else {
                g.shape(i)
            };
            let (s, f) = (shape.solid().unwrap(), g.frame());
            let p = placed(&s, &f);
            // The solid's farthest point along u, by brute force over points that span it: a convex
            // shape's own points (its hull's vertices among them), a box's corners, a sphere's or a
            // capsule's segment ends pushed out by the radius, a cylinder's rims sampled finely.
            let world = |q: Vector3<f64>| f.rot * q + f.pos;
            let u = direction(&mut g);
            let (brute, slack) = match &shape {
                Shape::Convex { points } => (
                    points
                        .iter()
                        .map(|q| u.dot(&world(Vector3::from(*q))))
                        .fold(f64::NEG_INFINITY, f64::max),
                    0.0,
                ),
                Shape::Box { size, center, rpy } => {
                    let r = Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]);
                    let corners = (0..8).map(|k| {
                        let sign = |b: usize| if k >> b & 1 == 1 { 0.5 } else { -0.5 };
                        let local = Vector3::new(sign(0) * size[0], sign(1) * size[1], sign(2) * size[2]);
                        u.dot(&world(r * local + Vector3::from(*center)))
                    });
                    (corners.fold(f64::NEG_INFINITY, f64::max), 0.0)
                }
                Shape::Sphere { center, radius } => (u.dot(&world(Vector3::from(*center))) + radius, 0.0),
                Shape::Capsule { from, to, radius } => (
                    u.dot(&world(Vector3::from(*from)))
                        .max(u.dot(&world(Vector3::from(*to))))
                        + radius,
                    0.0,
                ),
                Shape::Cylinder {
                    radius,
                    length,
                    center,
                    rpy,
                } => {
                    // Its farthest point is on one of its two rims, sampled 2π/n apart: the sampled
                    // best is short of the true one by at most r(1 − cos(π/n)).
                    let (r, n) = (Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]), 4000);
                    let rims = (0..n).flat_map(|k| {
                        let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                        [-0.5, 0.5].map(|z| {
                            let local = Vector3::new(radius * a.cos(), radius * a.sin(), z * length);
                            u.dot(&world(r * local + Vector3::from(*center)))
                        })
                    });
                    let slack = radius * (1.0 - (std::f64::consts::PI / n as f64).cos());
                    (rims.fold(f64::NEG_INFINITY, f64::max), slack)
                }
                Shape::Halfspace { .. } => unreachable!("bounded shapes only"),
            };
            // Cold, and warm from wherever: the same value.
            let mut from = u32::MAX;
            let h = support_value(&s, &p, &u, &mut from);
            let mut elsewhere = (i as u32 * 7919) % 300;
            let again = support_value(&s, &p, &u, &mut elsewhere);
            assert_eq!(h, again, "{shape:?} along {u:?}");
            assert!(
                h >= brute - 1e-12 && h <= brute + slack + 1e-12,
                "{} along {u:?}: {h} vs {brute}",
                shape.kind()
            );
        }
    }

    #[test]
    fn the_gap_along_any_direction_is_at_most_the_distance_and_along_gjk_s_the_distance() {
        let mut g = Rng(0xda3e39cb94b95bdb);
        let mut tight = 0;
        for i in 0..1500 {
            let a = Shape::Convex {
                points: mesh(200 + i % 300, i as f64 * 0.013, 0.25),
            };
            let b = if i % 3 == 0 {
                Shape::Convex {
                    points: mesh(150, 0.5 + i as f64 * 0.007, 0.15),
                }
            } else {
                g.shape(i)
            };
            let (sa, sb) = (a.solid().unwrap(), b.solid().unwrap());
            let (fa, fb) = (g.frame(), g.frame());
            let (pa, pb) = (placed(&sa, &fa), placed(&sb, &fb));
            let t = truth(&sa, &fa, &sb, &fb);
            for _ in 0..4 {
                let u = direction(&mut g);
                let cold = &mut [u32::MAX; 2];
                let gap = -support_value(&sa, &pa, &u, &mut cold[0]) - support_value(&sb, &pb, &-u, &mut cold[1]);
                assert!(gap <= t.max(0.0) + 1e-12, "gap {gap} > {t}");
            }
            // The direction a measurement leaves separates the pair by nearly its distance (GJK's last
            // direction, not the exact normal).
            let mut warm = Warm::NONE;
            let Measured::Distance(d) = pair_distance(&sa, &pa, &sb, &pb, None, REPORT, f64::INFINITY, &mut warm)
            else {
                panic!("a report measures every pair while nothing is known");
            };
            if d > 1e-3 {
                let u = warm.dir;
                let gap =
                    -support_value(&sa, &pa, &u, &mut warm.from[0]) - support_value(&sb, &pb, &-u, &mut warm.from[1]);
                assert!(gap <= d + 1e-12 && d - gap < 1e-4 * d, "gap {gap} vs {d}");
                tight += 1;
            }
        }
        assert!(tight > 300, "{tight} pairs apart");
    }

    #[test]
    fn queries_warm_from_the_sample_before_agree_with_parry_on_the_plain_hulls() {
        // Two meshes of hundreds of vertices, one turning and moving about the other in small steps
        // (as along a path) with a jump now and then, passing close, apart and through each other.
        let (pa_points, pb_points) = (mesh(500, 0.31, 0.3), mesh(300, 0.77, 0.2));
        let convex = |p: &[[f64; 3]]| Shape::Convex { points: p.to_vec() }.solid().unwrap();
        let (sa, sb) = (convex(&pa_points), convex(&pb_points));
        let plain = |p: &[[f64; 3]]| {
            let v: Vec<_> = p.iter().map(|q| vector(&Vector3::from(*q))).collect();
            parry3d_f64::shape::ConvexPolyhedron::from_convex_hull(&v).unwrap()
        };
        let (ha, hb) = (plain(&pa_points), plain(&pb_points));
        let mut g = Rng(0x94d049bb133111eb);
        let fa = Frame::identity();
        let mut fb = Frame {
            rot: Matrix3::identity(),
            pos: Vector3::new(0.4, 0.1, 0.0),
        };
        let (mut report, mut search, mut cut) = (Warm::NONE, Warm::NONE, Warm::NONE);
        let (mut apart, mut within) = (0, 0);
        for step in 0..3000 {
            if step % 200 == 0 {
                fb = g.frame();
                fb.pos *= 1.5;
            }
            let [x, y, z] = g.point(0.03);
            fb.rot = Rotation3::from_euler_angles(x, y, z).matrix() * fb.rot;
            // Drawn towards the other mesh, so that most steps are near it.
            fb.pos += Vector3::from(g.point(0.01)) - fb.pos * 0.01;
            let t = query::distance(&pose_of(&fa), &ha, &pose_of(&fb), &hb)
                .unwrap()
                .distance;
            let (pa, pb) = (placed(&sa, &fa), placed(&sb, &fb));
            // A report with nothing found yet: the distance, to GJK's tolerance (the depth's own test is
            // above).
            if t > 1e-6 {
                apart += 1;
                let Measured::Distance(d) = pair_distance(&sa, &pa, &sb, &pb, None, REPORT, f64::INFINITY, &mut report)
                else {
                    panic!("measured");
                };
                assert!((d - t).abs() < 1e-9, "step {step}: {d} vs parry {t}");
                // A report that has found 5 cm elsewhere: the distance where it is less, else a bound
                // at least that.
                match pair_distance(&sa, &pa, &sb, &pb, None, REPORT, 0.05, &mut cut) {
                    Measured::Distance(d) => assert!((d - t).abs() < 1e-9, "step {step}: {d} vs {t}"),
                    Measured::AtLeast(lower) => {
                        assert!(lower >= 0.05 && lower <= t + 1e-12, "step {step}: {lower} vs {t}")
                    }
                }
            }
            // A search with a clearance of 2 cm agrees on whether the pair collides.
            let c = 0.02;
            if (t - c).abs() > 1e-9 {
                let m = Measure {
                    clearance: c,
                    stop_at_collision: true,
                };
                let found = match pair_distance(&sa, &pa, &sb, &pb, None, m, f64::INFINITY, &mut search) {
                    Measured::Distance(d) => collides(d, c),
                    Measured::AtLeast(lower) => {
                        assert!(lower <= t.max(0.0) + 1e-12, "step {step}: bound {lower} > {t}");
                        false
                    }
                };
                assert_eq!(found, collides(t, c), "step {step}: distance {t}");
                within += usize::from(found && t > 0.0);
            }
        }
        assert!(
            apart > 1000 && within > 100,
            "{apart} apart, {within} within the clearance"
        );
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
