//! Angles on the circle.

use std::f64::consts::{PI, TAU};

/// `a` wrapped to (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

/// f32 version, as the kernels use.
pub fn wrap_f32(a: f32) -> f32 {
    wrap(f64::from(a)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_the_half_open_interval() {
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap(-PI) - PI).abs() < 1e-12);
        assert!((wrap(0.5 + 4.0 * TAU) - 0.5).abs() < 1e-12);
        assert!((wrap(-0.5 - 2.0 * TAU) + 0.5).abs() < 1e-12);
    }
}
