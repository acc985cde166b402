//! The disc around the centroid that the region always contains: the centroid must keep this
//! far from obstacles, which lets the distance field and the heuristic work on the centroid
//! alone.

use crate::polygon;
use region::{Config, ShapeModel};
use std::f64::consts::PI;

/// Radius of the largest disc around the centroid inside the region of q: the semi-minor axis
/// for ellipses; for the crooked egg the centroid-to-boundary distance on a fine polygon less
/// its chord error (so never an overestimate). 0 if the centroid lies outside.
pub fn radius(model: &ShapeModel, q: &Config) -> f64 {
    match *model {
        ShapeModel::Ellipse => q[0].min(q[1]),
        ShapeModel::ConstantAreaEllipse { area } | ShapeModel::RotatedEllipse { area } => {
            q[0].min(area / (PI * q[0]))
        }
        ShapeModel::CrookedEgg { .. } => {
            let n = 512;
            let chord = model.curvature_bound(q, q) / (8.0 * (n * n) as f64);
            let c = model.centroid(q);
            let poly = model.polygon(q, n);
            if polygon::winding_number(&poly, c) == 0 {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for k in 0..n {
                let (a, b) = (poly[k], poly[(k + 1) % n]);
                let t =
                    ((c - a).dot(&(b - a)) / (b - a).norm_squared().max(1e-300)).clamp(0.0, 1.0);
                best = best.min((a + (b - a) * t - c).norm());
            }
            (best - chord).max(0.0)
        }
    }
}

/// The egg's forms scanned over [lo, hi]: steps of at most 0.02 in q0, 400 over the whole
/// [−4, 4], and a handful over the narrow window a turn limit leaves.
pub fn egg_scan(lo: &Config, hi: &Config) -> usize {
    ((hi[0] - lo[0]) / 0.02).ceil().clamp(2.0, 400.0) as usize
}

/// Smallest and largest [`radius`] over the box [lo, hi] (only the form parameters matter: a
/// and b, or q0). Closed form for ellipses, a scan for the egg ([`egg_scan`] steps).
pub fn radius_range(model: &ShapeModel, lo: &Config, hi: &Config) -> (f64, f64) {
    match *model {
        ShapeModel::Ellipse => (lo[0].min(lo[1]), hi[0].min(hi[1])),
        ShapeModel::ConstantAreaEllipse { area } | ShapeModel::RotatedEllipse { area } => {
            // min(a, A/(πa)) rises to √(A/π) at a = √(A/π) and falls after it.
            let peak = (area / PI).sqrt().clamp(lo[0], hi[0]);
            let r = |a: f64| a.min(area / (PI * a));
            (r(lo[0]).min(r(hi[0])), r(peak))
        }
        ShapeModel::CrookedEgg { .. } => {
            let steps = egg_scan(lo, hi);
            (0..=steps).fold((f64::INFINITY, 0.0f64), |(mn, mx), i| {
                let mut q = *lo;
                q[0] = lo[0] + (hi[0] - lo[0]) * i as f64 / steps as f64;
                let r = radius(model, &q);
                (mn.min(r), mx.max(r))
            })
        }
    }
}

/// A lower bound on the radius of the disc around the centroid that every admissible region
/// (q in [lo, hi]) contains.
pub fn min_radius(model: &ShapeModel, lo: &Config, hi: &Config) -> f64 {
    radius_range(model, lo, hi).0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bound never exceeds, and stays close to, the smallest centroid-to-boundary distance
    /// on a dense sample of its box.
    #[test]
    fn min_radius_holds_on_samples() {
        let cases = [
            (
                ShapeModel::Ellipse,
                [0.2, 0.1, 0.0, 0.0],
                [0.4, 0.3, 1.0, 1.0],
            ),
            (
                ShapeModel::ConstantAreaEllipse { area: 0.1 },
                [0.1, 0.0, 0.0, 0.0],
                [0.4, 1.0, 1.0, 0.0],
            ),
            (
                ShapeModel::RotatedEllipse { area: 0.1 },
                [0.1, 0.0, 0.0, -3.0],
                [0.4, 1.0, 1.0, 3.0],
            ),
            (
                ShapeModel::CrookedEgg { area: 0.1 },
                [-4.0, 0.0, 0.0, 0.0],
                [4.0, 1.0, 1.0, 0.0],
            ),
        ];
        for (model, lo, hi) in cases {
            let r_in = min_radius(&model, &lo, &hi);
            let mut r_min = f64::INFINITY;
            for i in 0..=40 {
                let mut q = lo;
                for j in 0..model.dof() {
                    q[j] = lo[j] + (hi[j] - lo[j]) * ((i * (j + 3)) % 41) as f64 / 40.0;
                }
                let c = model.centroid(&q);
                for k in 0..256 {
                    r_min = r_min.min((model.point(k as f64 / 256.0, &q) - c).norm());
                }
            }
            assert!(
                r_in <= r_min + 1e-12 && r_in > 0.8 * r_min,
                "{model:?}: inscribed {r_in} vs sampled {r_min}"
            );
        }
    }
}
