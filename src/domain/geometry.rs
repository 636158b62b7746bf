//! Small geometric helpers that know nothing of robots.

use nalgebra::Vector3;

/// An orthonormal pair u, v spanning the plane perpendicular to unit `z`, with u × v = z (the rows of
/// an axis task, and of its manipulability).
#[inline]
pub fn perpendicular_basis(z: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    // Cross with the world axis least aligned with z: well conditioned for every z.
    let helper = if z.x.abs() <= z.y.abs() && z.x.abs() <= z.z.abs() {
        Vector3::x()
    } else if z.y.abs() <= z.z.abs() {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let u = z.cross(&helper).normalize();
    (u, z.cross(&u))
}

/// The least distance between segments p1–q1 and p2–q2 (either may be a point): the closest points'
/// parameters in closed form, clamped to the segments (Ericson, *Real-Time Collision Detection*, §5.1.9).
#[inline]
pub fn segment_distance(p1: &Vector3<f64>, q1: &Vector3<f64>, p2: &Vector3<f64>, q2: &Vector3<f64>) -> f64 {
    // Below this squared length a segment is a point.
    const POINT: f64 = 1e-24;
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.dot(&d1), d2.dot(&d2), d2.dot(&r));
    let (s, t) = if a <= POINT && e <= POINT {
        (0.0, 0.0)
    } else if a <= POINT {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= POINT {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let s = if denom > 0.0 {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let t = (b * s + f) / e;
            if t < 0.0 {
                ((-c / a).clamp(0.0, 1.0), 0.0)
            } else if t > 1.0 {
                (((b - c) / a).clamp(0.0, 1.0), 1.0)
            } else {
                (s, t)
            }
        }
    };
    ((p1 + d1 * s) - (p2 + d2 * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_distances_match_brute_force() {
        // Crossing, skew, parallel overlapping, end to end, and a point against a segment.
        let v = Vector3::new;
        let cases = [
            (
                v(-1.0, 0.0, 0.0),
                v(1.0, 0.0, 0.0),
                v(0.0, -1.0, 0.5),
                v(0.0, 1.0, 0.5),
                0.5,
            ),
            (
                v(0.0, 0.0, 0.0),
                v(1.0, 0.0, 0.0),
                v(0.5, 0.3, 0.0),
                v(1.5, 0.3, 0.0),
                0.3,
            ),
            (
                v(0.0, 0.0, 0.0),
                v(1.0, 0.0, 0.0),
                v(2.0, 0.0, 0.0),
                v(3.0, 1.0, 0.0),
                1.0,
            ),
            (
                v(0.2, 0.7, -0.1),
                v(0.2, 0.7, -0.1),
                v(0.0, 0.0, 0.0),
                v(1.0, 0.0, 0.0),
                (0.49f64 + 0.01).sqrt(),
            ),
        ];
        for (p1, q1, p2, q2, want) in cases {
            assert!((segment_distance(&p1, &q1, &p2, &q2) - want).abs() < 1e-12);
            assert!((segment_distance(&p2, &q2, &p1, &q1) - want).abs() < 1e-12);
        }
        // Random segments against a fine sampling of both.
        let mut x = 0.37_f64;
        let mut next = || {
            x = (x * 3.7 + 0.13).fract();
            x - 0.5
        };
        for _ in 0..50 {
            let (p1, q1, p2, q2) = (
                v(next(), next(), next()),
                v(next(), next(), next()),
                v(next(), next(), next()),
                v(next(), next(), next()),
            );
            let sampled = (0..=400)
                .flat_map(|i| (0..=400).map(move |j| (i as f64 / 400.0, j as f64 / 400.0)))
                .map(|(s, t)| ((p1 + (q1 - p1) * s) - (p2 + (q2 - p2) * t)).norm())
                .fold(f64::INFINITY, f64::min);
            let d = segment_distance(&p1, &q1, &p2, &q2);
            assert!(d <= sampled + 1e-12 && sampled - d < 5e-3, "{d} vs {sampled}");
        }
    }

    #[test]
    fn perpendicular_basis_is_orthonormal() {
        for z in [
            Vector3::x(),
            -Vector3::z(),
            Vector3::new(0.3, -0.4, 0.5).normalize(),
            Vector3::new(1e-9, 1.0, 0.0).normalize(),
        ] {
            let (u, v) = perpendicular_basis(&z);
            for (a, b) in [(u, z), (v, z), (u, v)] {
                assert!(a.dot(&b).abs() < 1e-15);
            }
            assert!((u.norm() - 1.0).abs() < 1e-15 && (v.norm() - 1.0).abs() < 1e-15);
            assert!((u.cross(&v) - z).norm() < 1e-15);
        }
    }
}
