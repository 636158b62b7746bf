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

#[cfg(test)]
mod tests {
    use super::*;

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
