//! Arc length along the boundary at a fixed time: σ(t, s) = ∫₀^s |γ_s(t, u)| du, its inverse,
//! and its time derivative σ_t = ∫₀^s γ_s·γ_st / |γ_s| du (for spacing that must hold while the
//! curve deforms). Not in the paper, which only gives each robot some start s_i: equal arc
//! length, not equal steps in s, is what spaces robots evenly (docs/math.md, "Arc length").
//!
//! Composite 8-point Gauss–Legendre over equal panels in s; the inverse is Newton's method
//! safeguarded by bisection inside one panel, because |γ_s| may vanish (crooked egg).

use crate::boundary::Boundary;

/// Panels per lap. 64 × 8 points integrate an ellipse's |γ_s| to ~1e-14 relative.
const PANELS: usize = 64;

/// 8-point Gauss–Legendre nodes and weights on [−1, 1].
const GL_NODES: [f64; 8] = [
    -0.960_289_856_497_536_3,
    -0.796_666_477_413_626_7,
    -0.525_532_409_916_329,
    -0.183_434_642_495_649_8,
    0.183_434_642_495_649_8,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_3,
];
const GL_WEIGHTS: [f64; 8] = [
    0.101_228_536_290_376_26,
    0.222_381_034_453_374_47,
    0.313_706_645_877_887_3,
    0.362_683_783_378_362,
    0.362_683_783_378_362,
    0.313_706_645_877_887_3,
    0.222_381_034_453_374_47,
    0.101_228_536_290_376_26,
];

/// Arc-length tables of γ(t, ·) at one time t.
#[derive(Debug, Clone)]
pub struct ArcLength<'a> {
    boundary: &'a Boundary,
    t: f64,
    /// σ at panel starts, PANELS + 1 entries (last = L).
    sigma: [f64; PANELS + 1],
    /// σ_t at panel starts.
    sigma_t: [f64; PANELS + 1],
}

/// (|γ_s|, γ_s·γ_st/|γ_s|) at (t, s); the second is d|γ_s|/dt, taken as 0 where |γ_s| = 0.
fn speeds(boundary: &Boundary, t: f64, s: f64) -> (f64, f64) {
    let e = boundary.eval(t, s);
    let n = e.ds.norm();
    (n, if n > 0.0 { e.ds.dot(&e.dst) / n } else { 0.0 })
}

fn integrate(boundary: &Boundary, t: f64, a: f64, b: f64) -> (f64, f64) {
    let (mid, half) = ((a + b) / 2.0, (b - a) / 2.0);
    let mut acc = (0.0, 0.0);
    for (x, w) in GL_NODES.iter().zip(GL_WEIGHTS) {
        let (n, nt) = speeds(boundary, t, mid + half * x);
        acc.0 += w * n;
        acc.1 += w * nt;
    }
    (acc.0 * half, acc.1 * half)
}

/// The perimeter L(t) alone, by the same quadrature as [`ArcLength::length`] (half the work:
/// no σ_t).
pub fn perimeter(boundary: &Boundary, t: f64) -> f64 {
    let h = 1.0 / PANELS as f64;
    let mut total = 0.0;
    for j in 0..PANELS {
        let (mid, half) = ((j as f64 + 0.5) * h, 0.5 * h);
        for (x, w) in GL_NODES.iter().zip(GL_WEIGHTS) {
            total += w * half * boundary.eval(t, mid + half * x).ds.norm();
        }
    }
    total
}

impl<'a> ArcLength<'a> {
    /// Tabulates the curve γ(t, ·).
    pub fn new(boundary: &'a Boundary, t: f64) -> Self {
        let mut sigma = [0.0; PANELS + 1];
        let mut sigma_t = [0.0; PANELS + 1];
        let h = 1.0 / PANELS as f64;
        for j in 0..PANELS {
            let (l, lt) = integrate(boundary, t, j as f64 * h, (j + 1) as f64 * h);
            sigma[j + 1] = sigma[j] + l;
            sigma_t[j + 1] = sigma_t[j] + lt;
        }
        ArcLength {
            boundary,
            t,
            sigma,
            sigma_t,
        }
    }

    /// Perimeter L(t).
    pub fn length(&self) -> f64 {
        self.sigma[PANELS]
    }

    /// dL/dt.
    pub fn length_rate(&self) -> f64 {
        self.sigma_t[PANELS]
    }

    fn split(s: f64) -> (f64, usize, f64) {
        let laps = s.floor();
        let frac = s - laps;
        let j = ((frac * PANELS as f64) as usize).min(PANELS - 1);
        (laps, j, frac)
    }

    /// σ(s) for any real s (unwrapped: adds L per lap).
    pub fn sigma(&self, s: f64) -> f64 {
        let (laps, j, frac) = Self::split(s);
        let start = j as f64 / PANELS as f64;
        laps * self.length() + self.sigma[j] + integrate(self.boundary, self.t, start, frac).0
    }

    /// ∂σ/∂t at s (unwrapped like `sigma`).
    pub fn sigma_rate(&self, s: f64) -> f64 {
        let (laps, j, frac) = Self::split(s);
        let start = j as f64 / PANELS as f64;
        laps * self.length_rate()
            + self.sigma_t[j]
            + integrate(self.boundary, self.t, start, frac).1
    }

    /// The s with σ(s) = `arc` (any real `arc`, unwrapped), to ~1e-13 in s.
    pub fn inverse(&self, arc: f64) -> f64 {
        let length = self.length();
        let laps = (arc / length).floor();
        let target = arc - laps * length;
        let j = self
            .sigma
            .partition_point(|&x| x <= target)
            .clamp(1, PANELS)
            - 1;
        let h = 1.0 / PANELS as f64;
        let (mut lo, mut hi) = (j as f64 * h, (j + 1) as f64 * h);
        let f =
            |s: f64| self.sigma[j] + integrate(self.boundary, self.t, j as f64 * h, s).0 - target;
        let mut s = lo
            + (target - self.sigma[j]) / (self.sigma[j + 1] - self.sigma[j]).max(f64::MIN_POSITIVE)
                * h;
        for _ in 0..60 {
            let r = f(s);
            if r.abs() <= 1e-15 * length.max(1.0) {
                break;
            }
            if r > 0.0 {
                hi = s;
            } else {
                lo = s;
            }
            let slope = speeds(self.boundary, self.t, s).0;
            let newton = s - r / slope;
            s = if slope > 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if hi - lo < 1e-16 {
                break;
            }
        }
        laps + s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::Segment;
    use crate::shapes::ShapeModel;
    use std::f64::consts::PI;

    fn still(model: ShapeModel, q: [f64; 4]) -> Boundary {
        Boundary::still(model, q, 1.0).unwrap()
    }

    #[test]
    fn circle_and_ellipse_perimeters() {
        let circle = still(ShapeModel::Ellipse, [0.5, 0.5, 1.0, 1.0]);
        let arc = ArcLength::new(&circle, 0.0);
        assert!((arc.length() - PI).abs() < 1e-13);
        assert!((arc.sigma(0.25) - PI / 4.0).abs() < 1e-13);
        assert!((arc.sigma(2.25) - 2.25 * PI).abs() < 1e-12);
        assert!((arc.inverse(PI / 3.0) - 1.0 / 3.0).abs() < 1e-13);
        assert!((arc.inverse(-PI / 4.0) + 0.25).abs() < 1e-13);
        // Ramanujan's second approximation is accurate to ~1e-10 at this aspect ratio.
        let (a, b) = (0.3, 0.2);
        let ellipse = still(ShapeModel::Ellipse, [a, b, 0.0, 0.0]);
        let h = ((a - b) / (a + b)).powi(2);
        let ramanujan = PI * (a + b) * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt()));
        assert!((ArcLength::new(&ellipse, 0.0).length() - ramanujan).abs() < 1e-9);
    }

    #[test]
    fn inverse_inverts_even_through_the_eggs_zero_speed_point() {
        let egg = still(ShapeModel::CrookedEgg { area: 0.1 }, [1.0, 0.0, 0.0, 0.0]);
        let arc = ArcLength::new(&egg, 0.0);
        for i in 0..40 {
            let s = i as f64 / 40.0 + 0.0123;
            assert!((arc.inverse(arc.sigma(s)) - s).abs() < 1e-11, "s = {s}");
        }
        assert!((arc.inverse(arc.sigma(0.5)) - 0.5).abs() < 1e-9);
    }

    #[test]
    fn sigma_rate_matches_time_differences() {
        let seg = Segment {
            t0: 0.0,
            duration: 4.0,
            q: [0.3, 0.0, 0.0, 0.2],
            qd: [0.05, 0.1, 0.0, 0.3],
            u: [-0.02, 0.0, 0.0, 0.0],
        };
        let b = Boundary::new(ShapeModel::RotatedEllipse { area: 0.2 }, vec![seg]).unwrap();
        let h = 1e-5;
        for s in [0.1, 0.37, 0.8, 1.0] {
            let fd = (ArcLength::new(&b, 1.0 + h).sigma(s) - ArcLength::new(&b, 1.0 - h).sigma(s))
                / (2.0 * h);
            assert!(
                (ArcLength::new(&b, 1.0).sigma_rate(s) - fd).abs() < 1e-8,
                "s = {s}"
            );
        }
    }
}
