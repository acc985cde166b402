//! Bounds over a box of configurations [lo, hi] (per-parameter intervals), used by the planner's
//! swept-motion check and distance field. Each bound is an analytic upper (or, for the
//! inscribed radius, lower) bound, derived in the comments.

use super::{Config, ShapeModel, crooked_egg};
use std::f64::consts::PI;

impl ShapeModel {
    /// Upper bound of |Φ_q(s, q)·q̇| over every s, every q in [lo, hi] and |q̇_j| ≤ rate_j:
    /// a bound on how fast any boundary point moves.
    pub fn speed_bound(&self, lo: &Config, hi: &Config, rate: &Config) -> f64 {
        match *self {
            // Φ_a = (cos, 0), Φ_b = (0, sin): |ȧ Φ_a + ḃ Φ_b| ≤ max(|ȧ|, |ḃ|).
            ShapeModel::Ellipse => rate[0].max(rate[1]) + rate[2].hypot(rate[3]),
            // Φ_a = R(φ)(cos, −(b/a) sin) with b/a = A/(πa²), largest at the smallest a;
            // Φ_φ = R'(φ)(a cos, b sin), of norm ≤ max(a, b).
            ShapeModel::ConstantAreaEllipse { area } | ShapeModel::RotatedEllipse { area } => {
                let b_max = area / (PI * lo[0]);
                let axis = rate[0] * (b_max / lo[0]).max(1.0);
                let spin = if matches!(self, ShapeModel::RotatedEllipse { .. }) {
                    rate[3] * hi[0].max(b_max)
                } else {
                    0.0
                };
                axis + spin + rate[1].hypot(rate[2])
            }
            // Φ_q0 = k (c0' S³ + c1' C³)(C, S) with c0'² + c1'² ≤ 2 on every branch and
            // S⁶ + C⁶ ≤ 1, so |Φ_q0| ≤ √2 k (Cauchy–Schwarz).
            ShapeModel::CrookedEgg { area } => {
                2f64.sqrt() * crooked_egg::scale(area) * rate[0] + rate[1].hypot(rate[2])
            }
        }
    }

    /// Upper bound of |Φ_ss| over every s and q in [lo, hi]. The chord error of an n-point
    /// polygon (uniform in s) is at most this / (8 n²).
    pub fn curvature_bound(&self, lo: &Config, hi: &Config) -> f64 {
        let w2 = 4.0 * PI * PI;
        match *self {
            // Φ_ss = −(2π)² R(φ)(a cos, b sin): norm ≤ (2π)² max(a, b).
            ShapeModel::Ellipse => w2 * hi[0].max(hi[1]),
            ShapeModel::ConstantAreaEllipse { area } | ShapeModel::RotatedEllipse { area } => {
                w2 * hi[0].max(area / (PI * lo[0]))
            }
            // d²P/dθ² = (g'' − g)(C, S) + 2g'(−S, C) with |g| ≤ √2, |g'| ≤ 3/2·√2,
            // |g''| ≤ 9/2·√2 on c0² + c1² = 2: norm ≤ √((11/2·√2)² + (3√2)²) < 8.9; d/ds = π d/dθ.
            ShapeModel::CrookedEgg { area } => 8.9 * crooked_egg::scale(area) * PI * PI,
        }
    }

    /// Radius of the largest disc around the centroid inside the region of q: the semi-minor
    /// axis for ellipses; for the crooked egg the centroid-to-boundary distance on a fine polygon
    /// less its chord error (so never an overestimate). 0 if the centroid lies outside.
    pub fn inscribed_radius(&self, q: &Config) -> f64 {
        match *self {
            ShapeModel::Ellipse => q[0].min(q[1]),
            ShapeModel::ConstantAreaEllipse { area } | ShapeModel::RotatedEllipse { area } => {
                q[0].min(area / (PI * q[0]))
            }
            ShapeModel::CrookedEgg { .. } => {
                let n = 512;
                let chord = self.curvature_bound(q, q) / (8.0 * (n * n) as f64);
                let c = self.centroid(q);
                let poly = self.polygon(q, n);
                if crate::map::winding_number(&poly, c) == 0 {
                    return 0.0;
                }
                let mut best = f64::INFINITY;
                for k in 0..n {
                    let (a, b) = (poly[k], poly[(k + 1) % n]);
                    let t = ((c - a).dot(&(b - a)) / (b - a).norm_squared().max(1e-300))
                        .clamp(0.0, 1.0);
                    best = best.min((a + (b - a) * t - c).norm());
                }
                (best - chord).max(0.0)
            }
        }
    }

    /// The boundary's smallest radius of curvature at q (where robots turn tightest):
    /// min(a, b)²/max(a, b) for ellipses (at the ends of the long axis); for the egg the
    /// smallest |Φ_s|³/|Φ_s × Φ_ss| over 2048 points, which include the pole (s = 0, ½) where
    /// the egg sharpens into a point as q0 → ±1, ±3 (radius → 0).
    pub fn curvature_radius(&self, q: &Config) -> f64 {
        let axes = |a: f64, b: f64| a.min(b).powi(2) / a.max(b);
        match *self {
            ShapeModel::Ellipse => axes(q[0], q[1]),
            ShapeModel::ConstantAreaEllipse { area } | ShapeModel::RotatedEllipse { area } => {
                axes(q[0], area / (PI * q[0]))
            }
            ShapeModel::CrookedEgg { .. } => (0..2048)
                .map(|i| {
                    let e = self.eval_unchecked(i as f64 / 2048.0, q);
                    let cross = e.ds.perp(&e.dss).abs();
                    if cross > 0.0 {
                        e.ds.norm().powi(3) / cross
                    } else if e.ds.norm() > 0.0 {
                        f64::INFINITY
                    } else {
                        0.0
                    }
                })
                .fold(f64::INFINITY, f64::min),
        }
    }

    /// Smallest and largest `inscribed_radius` over the box [lo, hi] (only the form parameters
    /// matter: a and b, or q0). Closed form for ellipses, a 401-point scan for the egg.
    pub fn inscribed_radius_range(&self, lo: &Config, hi: &Config) -> (f64, f64) {
        match *self {
            ShapeModel::Ellipse => (lo[0].min(lo[1]), hi[0].min(hi[1])),
            ShapeModel::ConstantAreaEllipse { area } | ShapeModel::RotatedEllipse { area } => {
                // min(a, A/(πa)) rises to √(A/π) at a = √(A/π) and falls after it.
                let peak = (area / PI).sqrt().clamp(lo[0], hi[0]);
                let r = |a: f64| a.min(area / (PI * a));
                (r(lo[0]).min(r(hi[0])), r(peak))
            }
            ShapeModel::CrookedEgg { .. } => {
                (0..=400).fold((f64::INFINITY, 0.0f64), |(mn, mx), i| {
                    let mut q = *lo;
                    q[0] = lo[0] + (hi[0] - lo[0]) * i as f64 / 400.0;
                    let r = self.inscribed_radius(&q);
                    (mn.min(r), mx.max(r))
                })
            }
        }
    }

    /// A lower bound on the radius of the disc around the centroid that every admissible region
    /// (q in [lo, hi]) contains: the centroid must keep this far from obstacles.
    pub fn min_inscribed_radius(&self, lo: &Config, hi: &Config) -> f64 {
        self.inscribed_radius_range(lo, hi).0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each bound holds on a dense sample of its box.
    #[test]
    fn bounds_hold_on_samples() {
        let cases = [
            (
                ShapeModel::Ellipse,
                [0.2, 0.1, 0.0, 0.0],
                [0.4, 0.3, 1.0, 1.0],
                [0.05, 0.02, 0.1, 0.1],
            ),
            (
                ShapeModel::ConstantAreaEllipse { area: 0.1 },
                [0.1, 0.0, 0.0, 0.0],
                [0.4, 1.0, 1.0, 0.0],
                [0.03, 0.1, 0.1, 0.0],
            ),
            (
                ShapeModel::RotatedEllipse { area: 0.1 },
                [0.1, 0.0, 0.0, -3.0],
                [0.4, 1.0, 1.0, 3.0],
                [0.03, 0.1, 0.1, 0.2],
            ),
            (
                ShapeModel::CrookedEgg { area: 0.1 },
                [-4.0, 0.0, 0.0, 0.0],
                [4.0, 1.0, 1.0, 0.0],
                [0.3, 0.1, 0.1, 0.0],
            ),
        ];
        for (model, lo, hi, rate) in cases {
            let (v_bound, c_bound) = (
                model.speed_bound(&lo, &hi, &rate),
                model.curvature_bound(&lo, &hi),
            );
            let r_in = model.min_inscribed_radius(&lo, &hi);
            let (mut v_max, mut c_max, mut r_min) = (0.0f64, 0.0f64, f64::INFINITY);
            for i in 0..=40 {
                let mut q = lo;
                for j in 0..model.dof() {
                    q[j] = lo[j] + (hi[j] - lo[j]) * ((i * (j + 3)) % 41) as f64 / 40.0;
                }
                let c = model.centroid(&q);
                for k in 0..256 {
                    let e = model.eval(k as f64 / 256.0, &q).unwrap();
                    for signs in 0..16u32 {
                        let mut g = nalgebra::Vector2::zeros();
                        for j in 0..model.dof() {
                            g += e.dq[j]
                                * if signs >> j & 1 == 1 {
                                    rate[j]
                                } else {
                                    -rate[j]
                                };
                        }
                        v_max = v_max.max(g.norm());
                    }
                    c_max = c_max.max(e.dss.norm());
                    r_min = r_min.min((e.p - c).norm());
                }
            }
            assert!(
                v_max <= v_bound * (1.0 + 1e-12),
                "{model:?}: speed {v_max} > bound {v_bound}"
            );
            assert!(
                v_max > 0.5 * v_bound,
                "{model:?}: speed bound {v_bound} is loose ({v_max})"
            );
            assert!(
                c_max <= c_bound,
                "{model:?}: curvature {c_max} > bound {c_bound}"
            );
            assert!(
                r_in <= r_min + 1e-12 && r_in > 0.8 * r_min,
                "{model:?}: inscribed {r_in} vs sampled {r_min}"
            );
        }
    }
}
