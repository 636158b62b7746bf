//! Standard multimodal test functions with known global minima.

use std::f64::consts::PI;

use super::Sample;

pub fn free(value: f64) -> Sample {
    Sample { value, violation: 0.0 }
}

/// Six-hump camel on [−3, 3] × [−2, 2]: global minimum −1.0316284535 at (±0.0898420, ∓0.7126564).
pub fn six_hump_camel(x: &[f64; 2]) -> f64 {
    let (a, b) = (x[0], x[1]);
    (4.0 - 2.1 * a * a + a.powi(4) / 3.0) * a * a + a * b + (-4.0 + 4.0 * b * b) * b * b
}
pub const CAMEL_MIN: f64 = -1.031_628_453_489_877;

/// Levy on [−10, 10]^D: global minimum 0 at (1, …, 1).
pub fn levy<const D: usize>(x: &[f64; D]) -> f64 {
    let w: [f64; D] = std::array::from_fn(|i| 1.0 + (x[i] - 1.0) / 4.0);
    let mut f = (PI * w[0]).sin().powi(2);
    for i in 0..D - 1 {
        f += (w[i] - 1.0).powi(2) * (1.0 + 10.0 * (PI * w[i] + 1.0).sin().powi(2));
    }
    f + (w[D - 1] - 1.0).powi(2) * (1.0 + (2.0 * PI * w[D - 1]).sin().powi(2))
}

/// Rastrigin on [−5.12, 5.12]^D: global minimum 0 at the origin, a local minimum near every integer point.
pub fn rastrigin<const D: usize>(x: &[f64; D]) -> f64 {
    10.0 * D as f64 + x.iter().map(|v| v * v - 10.0 * (2.0 * PI * v).cos()).sum::<f64>()
}

/// Styblinski–Tang: per coordinate (t⁴ − 16t² + 5t)/2, local minima at t ≈ 2.7468 (−25.03) and
/// t ≈ −2.9035 (−39.17). On [−2.5, 5]^D the latter is cut off and the minimum is the corner (−2.5, …),
/// −36.71875 per coordinate: on the bound.
pub fn styblinski_tang<const D: usize>(x: &[f64; D]) -> f64 {
    x.iter().map(|t| 0.5 * (t.powi(4) - 16.0 * t * t + 5.0 * t)).sum()
}
