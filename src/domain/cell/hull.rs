//! A convex hull whose support point is found by climbing its edges. parry's `ConvexPolyhedron` finds
//! it by scanning every vertex, and GJK asks for a support point several times per query: with the
//! hulls of real collision meshes (hundreds of vertices) those scans are most of a cell's cost. A linear
//! function over a convex polytope has no local maximum on the polytope's graph of vertices and edges
//! that is not the global one, so a climb from any vertex along edges that raise `p · dir` ends at a
//! support point; it starts from the best of a few vertices extreme along fixed directions, so that it
//! takes a few steps. Start and path depend only on the hull and `dir`: the same query gives the same
//! bits whatever ran before it.

use parry3d_f64::bounding_volume::{Aabb, BoundingSphere};
use parry3d_f64::mass_properties::MassProperties;
use parry3d_f64::math::{Real, Vector};
use parry3d_f64::query::details::{
    local_point_projection_on_support_map, local_ray_intersection_with_support_map_with_params,
};
use parry3d_f64::query::gjk::VoronoiSimplex;
use parry3d_f64::query::{PointProjection, PointQuery, Ray, RayCast, RayIntersection};
use parry3d_f64::shape::{ConvexPolyhedron, FeatureId, Shape, ShapeType, SupportMap, TypedShape};

/// The directions whose extreme vertices a climb may start from: the 6 axes and the 8 diagonals.
const START_DIRECTIONS: usize = 14;

/// A convex hull with its vertices' neighbours along its edges.
#[derive(Clone, Debug)]
pub struct ClimbingHull {
    hull: ConvexPolyhedron,
    /// Vertex i's neighbours are `neighbours[first[i]..first[i + 1]]`.
    first: Vec<u32>,
    neighbours: Vec<u32>,
    /// The vertex farthest along each start direction, with that direction.
    starts: [(Vector, u32); START_DIRECTIONS],
}

impl ClimbingHull {
    pub fn new(hull: ConvexPolyhedron) -> ClimbingHull {
        let n = hull.points().len();
        let mut degree = vec![0u32; n + 1];
        for e in hull.edges() {
            degree[e.vertices[0] as usize] += 1;
            degree[e.vertices[1] as usize] += 1;
        }
        let mut first = vec![0u32; n + 1];
        for i in 0..n {
            first[i + 1] = first[i] + degree[i];
        }
        let mut fill = first.clone();
        let mut neighbours = vec![0u32; first[n] as usize];
        for e in hull.edges() {
            let [a, b] = e.vertices;
            neighbours[fill[a as usize] as usize] = b;
            fill[a as usize] += 1;
            neighbours[fill[b as usize] as usize] = a;
            fill[b as usize] += 1;
        }
        let points = hull.points();
        let mut starts = [(Vector::ZERO, 0u32); START_DIRECTIONS];
        let mut k = 0;
        for axis in [Vector::X, Vector::Y, Vector::Z] {
            for s in [1.0, -1.0] {
                starts[k].0 = axis * s;
                k += 1;
            }
        }
        for sx in [1.0, -1.0] {
            for sy in [1.0, -1.0] {
                for sz in [1.0, -1.0] {
                    starts[k].0 = Vector::new(sx, sy, sz) / 3f64.sqrt();
                    k += 1;
                }
            }
        }
        for (d, v) in &mut starts {
            // Only vertices with edges: a vertex parry kept inside a merged face has none and would end
            // every climb where it starts.
            *v = (0..n)
                .filter(|&i| degree[i] > 0)
                .max_by(|&i, &j| points[i].dot(*d).total_cmp(&points[j].dot(*d)).then(j.cmp(&i)))
                .unwrap_or(0) as u32;
        }
        ClimbingHull {
            hull,
            first,
            neighbours,
            starts,
        }
    }

    pub fn hull(&self) -> &ConvexPolyhedron {
        &self.hull
    }

    /// The index of a vertex farthest along `dir`.
    #[inline]
    pub fn support_index(&self, dir: Vector) -> usize {
        let mut best = self.starts[0].1 as usize;
        let mut best_start = self.starts[0].0.dot(dir);
        for &(d, v) in &self.starts[1..] {
            let along = d.dot(dir);
            if along > best_start {
                best_start = along;
                best = v as usize;
            }
        }
        self.climb(dir, best)
    }

    /// A vertex farthest along `dir`, climbing from vertex `from` where it is one the hull's climbs
    /// reach (a start, or where a climb ended: a vertex with edges), else from the usual start. Along
    /// a path a pair's direction barely turns from one sample to the next, so the climb from where the
    /// last one ended takes a step or none. Which vertex it ends on may depend on `from` where several
    /// tie, `p · dir` there does not: it is the hull's support value along `dir`.
    #[inline]
    pub fn support_index_from(&self, dir: Vector, from: u32) -> usize {
        let from = from as usize;
        if from < self.hull.points().len() && self.first[from] < self.first[from + 1] {
            self.climb(dir, from)
        } else {
            self.support_index(dir)
        }
    }

    /// Climb from vertex `best` along edges that raise `p · dir` to where none does.
    #[inline]
    fn climb(&self, dir: Vector, mut best: usize) -> usize {
        let points = self.hull.points();
        let mut best_dot = points[best].dot(dir);
        loop {
            let mut moved = false;
            for &j in &self.neighbours[self.first[best] as usize..self.first[best + 1] as usize] {
                let d = points[j as usize].dot(dir);
                if d > best_dot {
                    best_dot = d;
                    best = j as usize;
                    moved = true;
                }
            }
            if !moved {
                return best;
            }
        }
    }
}

impl SupportMap for ClimbingHull {
    #[inline]
    fn local_support_point(&self, dir: Vector) -> Vector {
        self.hull.points()[self.support_index(dir)]
    }
}

impl PointQuery for ClimbingHull {
    #[inline]
    fn project_local_point(&self, point: Vector, solid: bool) -> PointProjection {
        local_point_projection_on_support_map(self, &mut VoronoiSimplex::new(), point, solid)
    }

    fn project_local_point_and_get_feature(&self, point: Vector) -> (PointProjection, FeatureId) {
        self.hull.project_local_point_and_get_feature(point)
    }
}

impl RayCast for ClimbingHull {
    fn cast_local_ray_and_get_normal(
        &self,
        ray: &Ray,
        max_time_of_impact: Real,
        solid: bool,
    ) -> Option<RayIntersection> {
        local_ray_intersection_with_support_map_with_params(
            self,
            &mut VoronoiSimplex::new(),
            ray,
            max_time_of_impact,
            solid,
        )
    }
}

impl Shape for ClimbingHull {
    fn compute_local_aabb(&self) -> Aabb {
        self.hull.compute_local_aabb()
    }

    fn compute_local_bounding_sphere(&self) -> BoundingSphere {
        self.hull.compute_local_bounding_sphere()
    }

    fn clone_dyn(&self) -> Box<dyn Shape> {
        Box::new(self.clone())
    }

    fn scale_dyn(&self, scale: Vector, _num_subdivisions: u32) -> Option<Box<dyn Shape>> {
        Some(Box::new(ClimbingHull::new(self.hull.clone().scaled(scale)?)))
    }

    fn mass_properties(&self, density: Real) -> MassProperties {
        self.hull.mass_properties(density)
    }

    fn is_convex(&self) -> bool {
        true
    }

    fn shape_type(&self) -> ShapeType {
        ShapeType::Custom
    }

    fn as_typed_shape(&self) -> TypedShape<'_> {
        TypedShape::Custom(self)
    }

    fn ccd_thickness(&self) -> Real {
        self.hull.ccd_thickness()
    }

    fn ccd_angular_thickness(&self) -> Real {
        self.hull.ccd_angular_thickness()
    }

    fn as_support_map(&self) -> Option<&dyn SupportMap> {
        Some(self as &dyn SupportMap)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::math::Pose;
    use parry3d_f64::query;
    use parry3d_f64::shape::Ball;

    /// Deterministic points: a Weyl sequence on each axis.
    fn cloud(n: usize, salt: f64) -> Vec<Vector> {
        let f = |i: usize, a: f64| ((i as f64 + salt) * a).fract() * 2.0 - 1.0;
        (0..n)
            .map(|i| {
                // A squashed, rounded cloud: most points on or near the hull, as a mesh's are.
                let v = Vector::new(f(i, 0.754877666), f(i, 0.569840291), f(i, 0.362437433));
                let v = v / v.length().max(0.3);
                Vector::new(v.x * 0.3, v.y * 0.1, v.z * 0.05 + 0.02 * v.x * v.x)
            })
            .collect()
    }

    fn directions(n: usize) -> impl Iterator<Item = Vector> {
        // A spiral over the sphere, and the axes themselves (ties along them on boxes).
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        (0..n)
            .map(move |i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).sqrt();
                Vector::new(r * (golden * i as f64).cos(), r * (golden * i as f64).sin(), z)
            })
            .chain([Vector::X, -Vector::Y, Vector::Z, Vector::new(1.0, 1.0, 0.0)])
    }

    #[test]
    fn the_climb_ends_where_a_scan_of_every_vertex_does() {
        let boxy: Vec<Vector> = (0..27)
            .map(|i| Vector::new((i % 3) as f64 - 1.0, ((i / 3) % 3) as f64 - 1.0, (i / 9) as f64 - 1.0))
            .collect();
        for points in [cloud(40, 0.1), cloud(600, 0.3), cloud(3000, 0.7), boxy] {
            let hull = ClimbingHull::new(ConvexPolyhedron::from_convex_hull(&points).unwrap());
            for dir in directions(2000) {
                let climbed = hull.local_support_point(dir).dot(dir);
                let scanned = hull.hull().local_support_point(dir).dot(dir);
                // From where an earlier climb ended (any vertex a climb reaches), or from no vertex.
                for from in [
                    hull.support_index(-dir),
                    hull.support_index(Vector::new(dir.y, dir.z, dir.x)),
                ] {
                    let warm = hull.hull().points()[hull.support_index_from(dir, from as u32)].dot(dir);
                    assert_eq!(warm, scanned, "from {from}, along {dir:?}");
                }
                let nowhere = hull.hull().points()[hull.support_index_from(dir, u32::MAX)].dot(dir);
                assert_eq!(nowhere, scanned);
                assert_eq!(
                    climbed,
                    scanned,
                    "{} vertices, along {dir:?}",
                    hull.hull().points().len()
                );
            }
        }
    }

    #[test]
    fn queries_give_what_they_give_on_the_scanned_hull() {
        let hull = ConvexPolyhedron::from_convex_hull(&cloud(600, 0.3)).unwrap();
        let climbing = ClimbingHull::new(hull.clone());
        let other = ConvexPolyhedron::from_convex_hull(&cloud(200, 0.9)).unwrap();
        let ball = Ball::new(0.05);
        for i in 0..200 {
            let t = i as f64 * 0.05;
            let at = Pose::from_translation(Vector::new(0.5 * t.cos(), 0.3 * t.sin(), 0.1 * (2.0 * t).sin()));
            let d = query::distance(&Pose::IDENTITY, &hull, &at, &other).unwrap().distance;
            let c = query::distance(&Pose::IDENTITY, &climbing, &at, &other)
                .unwrap()
                .distance;
            assert!((d - c).abs() < 1e-9, "hull–hull {d} vs {c}");
            let d = query::distance(&Pose::IDENTITY, &hull, &at, &ball).unwrap().distance;
            let c = query::distance(&Pose::IDENTITY, &climbing, &at, &ball)
                .unwrap()
                .distance;
            assert!((d - c).abs() < 1e-9, "hull–ball {d} vs {c}");
        }
    }
}
