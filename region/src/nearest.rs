//! The point of γ(t, ·) nearest a given point: where a robot stands on the boundary (the
//! guard's gaps, the live view, where a robot back from a loss rejoins).
//!
//! γ is smooth but not convex in general (the crooked egg), so a coarse scan over s picks the
//! basin and a ternary search refines it; the scan's step is far finer than any boundary
//! feature a robot can follow.

use crate::boundary::Boundary;
use nalgebra::Vector2;

/// Samples of the coarse scan.
const SCAN: usize = 256;

/// The parameter s ∈ [0, 1) of the boundary point nearest `p` at time `t`, and its distance.
pub fn nearest(boundary: &Boundary, t: f64, p: Vector2<f64>) -> (f64, f64) {
    let d2 = |s: f64| (boundary.point(t, s) - p).norm_squared();
    let mut best = (f64::INFINITY, 0.0);
    for i in 0..SCAN {
        let s = i as f64 / SCAN as f64;
        let d = d2(s);
        if d < best.0 {
            best = (d, s);
        }
    }
    let step = 1.0 / SCAN as f64;
    let (mut lo, mut hi) = (best.1 - step, best.1 + step);
    for _ in 0..40 {
        let (a, b) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
        if d2(a) < d2(b) {
            hi = b;
        } else {
            lo = a;
        }
    }
    let s = 0.5 * (lo + hi);
    let s = s - s.floor();
    (s, d2(s).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ShapeModel;

    /// On an ellipse, the nearest point found is no farther than any of a dense sampling, and
    /// on a circle it is the radial projection (closed form).
    #[test]
    fn the_nearest_point_beats_dense_sampling_and_is_radial_on_a_circle() {
        let ellipse = Boundary::still(ShapeModel::Ellipse, [0.3, 0.5, 1.0, 2.0], 1.0).unwrap();
        for (x, y) in [(1.9, 2.1), (1.0, 2.0), (0.1, 1.2), (1.3, 2.05), (3.0, 3.0)] {
            let p = Vector2::new(x, y);
            let (_, d) = nearest(&ellipse, 0.5, p);
            let dense = (0..20_000)
                .map(|i| (ellipse.point(0.5, i as f64 / 20_000.0) - p).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(d <= dense + 1e-9, "({x}, {y}): {d} > {dense}");
        }
        let circle = Boundary::still(ShapeModel::Ellipse, [0.4, 0.4, 0.0, 0.0], 1.0).unwrap();
        let r = 0.4;
        for k in 0..12 {
            let a = k as f64 * 0.5;
            let p = Vector2::new(0.7 * a.cos(), 0.7 * a.sin());
            let (s, d) = nearest(&circle, 0.0, p);
            assert!((d - (0.7 - r)).abs() < 1e-9, "{d}");
            let q = circle.point(0.0, s);
            assert!((q.normalize() - p.normalize()).norm() < 1e-6);
        }
    }
}
