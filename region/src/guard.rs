//! The guard profile of a plan: how much of the boundary a wall or an obstacle guards, where and
//! when, smoothed so that robots can follow it (docs/math.md, "Open spacing").
//!
//! P(λ, t) ∈ [0, 1] is the protected degree of the boundary point at perimeter fraction λ at plan
//! time t: a tensor-product uniform cubic B-spline, periodic in λ with `cells` control points
//! (centred at λ = j / cells) and in t with control points every `dt` from `t0` (the first and
//! last repeated beyond the ends, so P is C² everywhere and constant long before and after the
//! plan). B-spline weights are positive and sum to one, so P stays within its control values.
//!
//! Open spacing gives the boundary the density w(λ, t) = 1 − (1 − 1/k) P(λ, t): robots are evenly
//! spaced in the weighted length Ω(λ, t) = ∫₀^λ w, so on open boundary (w = 1) they keep equal arc
//! length between them and on protected boundary (w = 1/k) k times as much: they run through it k
//! times as fast. With no protection anywhere w ≡ 1 and this is even spacing.

use serde::{Deserialize, Serialize};

/// A plan's guard profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuardProfile {
    /// k ≥ 1: how many times as fast as on open boundary robots circulate where it is protected.
    pub speedup: f64,
    /// Plan time of the first row of control values (s).
    pub t0: f64,
    /// Time between rows (s).
    pub dt: f64,
    /// Control values per row (around the boundary).
    pub cells: usize,
    /// Rows of `cells` control values each, row-major, each in [0, 1].
    pub values: Vec<f64>,
}

/// Why a guard profile is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GuardError {
    /// A field out of its range.
    #[error("guard profile: {0}")]
    Invalid(String),
}

/// The uniform cubic B-spline B(x), support [−2, 2].
fn basis(x: f64) -> f64 {
    let a = x.abs();
    if a <= 1.0 {
        (4.0 - 6.0 * a * a + 3.0 * a * a * a) / 6.0
    } else if a < 2.0 {
        let b = 2.0 - a;
        b * b * b / 6.0
    } else {
        0.0
    }
}

/// B'(x).
fn basis_rate(x: f64) -> f64 {
    let a = x.abs();
    let d = if a <= 1.0 {
        (-12.0 * a + 9.0 * a * a) / 6.0
    } else if a < 2.0 {
        let b = 2.0 - a;
        -0.5 * b * b
    } else {
        0.0
    };
    d * x.signum()
}

/// ∫_{−∞}^{x} B: 0 below −2, 1 above 2.
fn basis_integral(x: f64) -> f64 {
    if x <= -2.0 {
        0.0
    } else if x <= -1.0 {
        let b = 2.0 + x;
        b * b * b * b / 24.0
    } else if x <= 0.0 {
        1.0 / 24.0 + (4.0 * x - 2.0 * x * x * x - 0.75 * x * x * x * x + 2.75) / 6.0
    } else {
        1.0 - basis_integral(-x)
    }
}

/// The profile at one time: the control values around the boundary and their time rates, and
/// the weighted lengths at the cells' ends.
#[derive(Debug, Clone)]
pub struct GuardAt {
    /// 1 − 1/k.
    depth: f64,
    /// Control values c_j(t) and ċ_j(t).
    c: Vec<f64>,
    c_rate: Vec<f64>,
    /// Ω and Ω_t at λ = i / cells, i = 0..=cells.
    omega: Vec<f64>,
    omega_rate: Vec<f64>,
}

impl GuardProfile {
    /// A profile that protects nothing (open spacing is then even spacing).
    pub fn open(t0: f64) -> GuardProfile {
        GuardProfile {
            speedup: 1.0,
            t0,
            dt: 1.0,
            cells: 4,
            values: vec![0.0; 4],
        }
    }

    /// Checks the fields (from a file: never trusted).
    pub fn validate(&self) -> Result<(), GuardError> {
        let bad = |why: String| Err(GuardError::Invalid(why));
        if !(self.speedup.is_finite() && self.speedup >= 1.0) {
            return bad(format!("speedup {} is not a number ≥ 1", self.speedup));
        }
        if !(self.t0.is_finite() && self.dt.is_finite() && self.dt > 0.0) {
            return bad(format!(
                "t0 {} / dt {} are not a time and a positive step",
                self.t0, self.dt
            ));
        }
        if self.cells < 4 {
            return bad(format!("{} cells: at least 4 are needed", self.cells));
        }
        if self.values.is_empty() || !self.values.len().is_multiple_of(self.cells) {
            return bad(format!(
                "{} values do not make whole rows of {} cells",
                self.values.len(),
                self.cells
            ));
        }
        if let Some(v) = self.values.iter().find(|v| !(0.0..=1.0).contains(*v)) {
            return bad(format!("value {v} is outside [0, 1]"));
        }
        Ok(())
    }

    /// Whether nothing is ever protected (or protection changes nothing).
    pub fn is_open(&self) -> bool {
        self.speedup == 1.0 || self.values.iter().all(|&v| v == 0.0)
    }

    fn rows(&self) -> usize {
        self.values.len() / self.cells
    }

    /// The profile at plan time t.
    pub fn at(&self, t: f64) -> GuardAt {
        let n = self.cells;
        let rows = self.rows() as i64;
        let x = (t - self.t0) / self.dt;
        let k0 = x.floor() as i64;
        let mut c = vec![0.0; n];
        let mut c_rate = vec![0.0; n];
        for k in (k0 - 1)..=(k0 + 2) {
            let (b, db) = (basis(x - k as f64), basis_rate(x - k as f64) / self.dt);
            if b == 0.0 && db == 0.0 {
                continue;
            }
            let row = k.clamp(0, rows - 1) as usize * n;
            for j in 0..n {
                c[j] += b * self.values[row + j];
                c_rate[j] += db * self.values[row + j];
            }
        }
        let depth = 1.0 - 1.0 / self.speedup;
        // Over the cell [i, i+1] (in units of cells) the active bases are i−1 … i+2, which
        // contribute 1/24, 11/24, 11/24, 1/24 of their value.
        let cell_integral = |v: &[f64], i: usize| {
            let at = |d: i64| v[(i as i64 + d).rem_euclid(n as i64) as usize];
            (at(-1) + 11.0 * at(0) + 11.0 * at(1) + at(2)) / (24.0 * n as f64)
        };
        let mut omega = Vec::with_capacity(n + 1);
        let mut omega_rate = Vec::with_capacity(n + 1);
        let (mut o, mut r) = (0.0, 0.0);
        omega.push(0.0);
        omega_rate.push(0.0);
        for i in 0..n {
            o += 1.0 / n as f64 - depth * cell_integral(&c, i);
            r -= depth * cell_integral(&c_rate, i);
            omega.push(o);
            omega_rate.push(r);
        }
        GuardAt {
            depth,
            c,
            c_rate,
            omega,
            omega_rate,
        }
    }
}

impl GuardAt {
    fn cells(&self) -> usize {
        self.c.len()
    }

    /// Cell index and the position within it (in cells) of λ ∈ [0, 1).
    fn locate(&self, lam: f64) -> (usize, f64) {
        let n = self.cells();
        let x = (lam - lam.floor()) * n as f64;
        let i = (x.floor() as usize).min(n - 1);
        (i, x - i as f64)
    }

    /// A periodic spline with control values `v` at λ (cell i, offset f), with bases (from
    /// `f`'s point of view) of B or its integral.
    fn spline(v: &[f64], i: usize, f: f64, b: impl Fn(f64) -> f64) -> f64 {
        let n = v.len() as i64;
        (-1i64..=2)
            .map(|d| v[(i as i64 + d).rem_euclid(n) as usize] * b(f - d as f64))
            .sum()
    }

    /// P(λ): the protected degree.
    pub fn protected(&self, lam: f64) -> f64 {
        let (i, f) = self.locate(lam);
        GuardAt::spline(&self.c, i, f, basis)
    }

    /// w(λ) = 1 − (1 − 1/k) P(λ).
    pub fn weight(&self, lam: f64) -> f64 {
        1.0 - self.depth * self.protected(lam)
    }

    /// Ω(λ) = ∫₀^λ w for λ ∈ [0, 1] (and Ω(λ + 1) = Ω(λ) + Ω(1)), with its time rate Ω_t.
    pub fn omega(&self, lam: f64) -> (f64, f64) {
        let n = self.cells();
        let laps = lam.floor();
        let (i, f) = self.locate(lam);
        // Within the cell: ∫ from its start, each basis contributing I(f − d) − I(−d).
        let part = |v: &[f64]| {
            GuardAt::spline(v, i, f, basis_integral) - GuardAt::spline(v, i, 0.0, basis_integral)
        };
        let total = self.omega[n];
        let total_rate = self.omega_rate[n];
        let o = self.omega[i] + f / n as f64 - self.depth * part(&self.c) / n as f64;
        let r = self.omega_rate[i] - self.depth * part(&self.c_rate) / n as f64;
        (o + laps * total, r + laps * total_rate)
    }

    /// Ω(1), the mean weight, and its time rate.
    pub fn total(&self) -> (f64, f64) {
        let n = self.cells();
        (self.omega[n], self.omega_rate[n])
    }

    /// The λ ∈ [0, 1) at which Ω(λ) = `share` · Ω(1) (share taken modulo 1).
    pub fn inverse(&self, share: f64) -> f64 {
        let n = self.cells();
        let target = (share - share.floor()) * self.omega[n];
        // The cell, then Newton in it (Ω' = w ≥ 1/k), kept inside the cell by bisection.
        let i = self.omega.partition_point(|&o| o <= target).clamp(1, n) - 1;
        let (mut lo, mut hi) = (i as f64 / n as f64, (i + 1) as f64 / n as f64);
        let mut lam = lo
            + (target - self.omega[i]) / (self.omega[i + 1] - self.omega[i]).max(1e-300)
                * (hi - lo);
        for _ in 0..60 {
            let err = self.omega(lam).0 - target;
            if err.abs() <= 1e-15 {
                break;
            }
            if err > 0.0 {
                hi = lam;
            } else {
                lo = lam;
            }
            let next = lam - err / self.weight(lam);
            lam = if next > lo && next < hi {
                next
            } else {
                0.5 * (lo + hi)
            };
            if hi - lo <= 1e-16 {
                break;
            }
        }
        lam.clamp(0.0, 1.0 - f64::EPSILON)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A profile with a bump of protection moving round the boundary, random-ish elsewhere.
    fn sample_profile() -> GuardProfile {
        let (cells, rows) = (16, 12);
        let values = (0..rows * cells)
            .map(|k| {
                let (r, j) = (k / cells, k % cells);
                let bump = ((j as f64 - r as f64 * 0.7).rem_euclid(cells as f64) - 5.0).abs();
                if bump < 3.0 {
                    1.0 - bump / 3.0
                } else {
                    ((k * 7919) % 13) as f64 / 40.0
                }
            })
            .collect();
        GuardProfile {
            speedup: 2.5,
            t0: 1.0,
            dt: 0.5,
            cells,
            values,
        }
    }

    #[test]
    fn the_basis_is_a_partition_of_unity_and_its_integral_and_rate_match_quadrature() {
        for k in 0..100 {
            let x = -0.5 + k as f64 / 100.0;
            let sum: f64 = (-3..=3).map(|d| basis(x - d as f64)).sum();
            assert!((sum - 1.0).abs() < 1e-14);
            let h = 1e-6;
            let fd = (basis(x + h) - basis(x - h)) / (2.0 * h);
            assert!((fd - basis_rate(x)).abs() < 1e-8, "B' at {x}");
        }
        // The integral against Simpson's rule from −2.
        for k in 0..=40 {
            let x = -2.0 + k as f64 / 10.0;
            let m = 4000;
            let h = (x + 2.0) / m as f64;
            let simpson: f64 = (0..m)
                .map(|i| {
                    let a = -2.0 + i as f64 * h;
                    h / 6.0 * (basis(a) + 4.0 * basis(a + 0.5 * h) + basis(a + h))
                })
                .sum();
            assert!((simpson - basis_integral(x)).abs() < 1e-12, "I({x})");
        }
    }

    #[test]
    fn omega_is_the_integral_of_the_weight_and_its_rate_the_time_derivative() {
        let p = sample_profile();
        for t in [0.0, 1.3, 2.74, 4.0, 7.1, 9.0] {
            let g = p.at(t);
            let m = 20_000;
            let mut acc = 0.0;
            for i in 0..m {
                let (a, b) = (i as f64 / m as f64, (i + 1) as f64 / m as f64);
                acc += (b - a) / 6.0 * (g.weight(a) + 4.0 * g.weight(0.5 * (a + b)) + g.weight(b));
                if i % 997 == 0 {
                    let o = g.omega(b).0;
                    assert!((o - acc).abs() < 1e-12, "Ω({b}) at t = {t}: {o} vs {acc}");
                }
            }
            assert!((g.total().0 - acc).abs() < 1e-12);
            // The weight stays between 1/k and 1.
            assert!(acc >= 1.0 / p.speedup - 1e-12 && acc <= 1.0 + 1e-12);
            let h = 1e-6;
            for lam in [0.0, 0.13, 0.5, 0.77, 1.0, 1.4] {
                let fd = (p.at(t + h).omega(lam).0 - p.at(t - h).omega(lam).0) / (2.0 * h);
                assert!((fd - g.omega(lam).1).abs() < 1e-7, "Ω_t({lam}) at {t}");
            }
        }
    }

    #[test]
    fn inverse_finds_the_share() {
        let p = sample_profile();
        let g = p.at(3.3);
        for k in 0..=500 {
            let share = k as f64 / 500.0 * 0.999_999;
            let lam = g.inverse(share);
            let got = g.omega(lam).0 / g.total().0;
            assert!(
                (got - share).abs() < 1e-13,
                "share {share}: λ {lam} gives {got}"
            );
        }
    }

    #[test]
    fn no_protection_is_plain_arc_length() {
        let g = GuardProfile::open(0.0).at(2.0);
        for lam in [0.0, 0.25, 0.6] {
            let (o, rate) = g.omega(lam);
            assert!((o - lam).abs() < 1e-15 && rate == 0.0);
            assert!((g.inverse(lam) - lam).abs() < 1e-15);
        }
    }

    #[test]
    fn bad_profiles_are_refused() {
        let mut p = sample_profile();
        p.values[3] = 1.5;
        assert!(p.validate().is_err());
        let mut p = sample_profile();
        p.values.pop();
        assert!(p.validate().is_err());
        let mut p = sample_profile();
        p.speedup = 0.5;
        assert!(p.validate().is_err());
        assert!(sample_profile().validate().is_ok());
    }
}
