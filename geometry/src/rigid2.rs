//! Planar rigid transforms and the least-squares rigid alignment of two point sets (the 2D
//! Kabsch/Umeyama solution without scale), used to compare a SLAM trajectory with GPS in a
//! frame-independent way.

use glam::DVec2;
use thiserror::Error;

/// x -> R(theta) x + t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid2 {
    pub theta: f64,
    pub t: DVec2,
}

impl Rigid2 {
    pub const IDENTITY: Rigid2 = Rigid2 { theta: 0.0, t: DVec2::ZERO };

    pub fn apply(&self, p: DVec2) -> DVec2 {
        DVec2::from_angle(self.theta).rotate(p) + self.t
    }

    pub fn inverse(&self) -> Rigid2 {
        Rigid2 { theta: -self.theta, t: -DVec2::from_angle(-self.theta).rotate(self.t) }
    }
}

#[derive(Debug, Error, PartialEq)]
pub enum AlignError {
    #[error("alignment needs point pairs: got {src} source and {dst} target points")]
    Mismatch { src: usize, dst: usize },
    #[error("alignment needs at least 2 point pairs, got {0}")]
    TooFew(usize),
    #[error("alignment input holds a non-finite coordinate")]
    NonFinite,
}

/// The best-fit transform and its residuals.
#[derive(Clone, Debug)]
pub struct Alignment2 {
    pub transform: Rigid2,
    /// Root mean square of |T(src_i) - dst_i|.
    pub rms: f64,
}

/// The rigid transform T minimising sum |T(src_i) - dst_i|^2 (closed form: the rotation angle
/// is atan2 of the cross and dot sums of the centred sets).
pub fn align_rigid_2d(src: &[DVec2], dst: &[DVec2]) -> Result<Alignment2, AlignError> {
    if src.len() != dst.len() {
        return Err(AlignError::Mismatch { src: src.len(), dst: dst.len() });
    }
    if src.len() < 2 {
        return Err(AlignError::TooFew(src.len()));
    }
    if !src.iter().chain(dst).all(|p| p.is_finite()) {
        return Err(AlignError::NonFinite);
    }
    let n = src.len() as f64;
    let cs = src.iter().sum::<DVec2>() / n;
    let cd = dst.iter().sum::<DVec2>() / n;
    let (mut dot, mut cross) = (0.0, 0.0);
    for (a, b) in src.iter().zip(dst) {
        let (a, b) = (*a - cs, *b - cd);
        dot += a.dot(b);
        cross += a.perp_dot(b);
    }
    let theta = cross.atan2(dot);
    let t = cd - DVec2::from_angle(theta).rotate(cs);
    let transform = Rigid2 { theta, t };
    let sq: f64 = src.iter().zip(dst).map(|(a, b)| transform.apply(*a).distance_squared(*b)).sum();
    Ok(Alignment2 { transform, rms: (sq / n).sqrt() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_transform_exactly() {
        let src: Vec<DVec2> = (0..50).map(|i| DVec2::new(i as f64, (i as f64 * 0.3).sin() * 10.0)).collect();
        let truth = Rigid2 { theta: 2.5, t: DVec2::new(-70.0, 12.0) };
        let dst: Vec<DVec2> = src.iter().map(|&p| truth.apply(p)).collect();
        let a = align_rigid_2d(&src, &dst).unwrap();
        assert!((a.transform.theta - 2.5).abs() < 1e-12);
        assert!((a.transform.t - truth.t).length() < 1e-9);
        assert!(a.rms < 1e-9);
        let back = truth.inverse().apply(truth.apply(DVec2::new(3.0, -4.0)));
        assert!((back - DVec2::new(3.0, -4.0)).length() < 1e-12);
    }

    #[test]
    fn residual_of_noisy_pairs_is_their_rms() {
        let src = [DVec2::new(0.0, 0.0), DVec2::new(10.0, 0.0), DVec2::new(0.0, 10.0), DVec2::new(10.0, 10.0)];
        // Perturb symmetrically so the best fit stays the identity.
        let d = [DVec2::new(1.0, 0.0), DVec2::new(-1.0, 0.0), DVec2::new(-1.0, 0.0), DVec2::new(1.0, 0.0)];
        let dst: Vec<DVec2> = src.iter().zip(d).map(|(a, b)| *a + b).collect();
        let a = align_rigid_2d(&src, &dst).unwrap();
        assert!(a.rms <= 1.0 + 1e-12);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert_eq!(align_rigid_2d(&[DVec2::ZERO], &[DVec2::ZERO]).unwrap_err(), AlignError::TooFew(1));
        assert!(matches!(align_rigid_2d(&[DVec2::ZERO; 3], &[DVec2::ZERO; 2]), Err(AlignError::Mismatch { .. })));
        assert_eq!(align_rigid_2d(&[DVec2::NAN; 2], &[DVec2::ZERO; 2]).unwrap_err(), AlignError::NonFinite);
    }
}
