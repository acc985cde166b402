//! How fast even spacing slides points along the curve while the shape changes form.
//!
//! In even spacing a robot sits at a fixed fraction λ of the perimeter, σ(t, s) = λ L(t), and
//! circulates by changing λ. The point at fixed λ moves with the curve (γ_t) and, because the
//! arc length is redistributed as the shape deforms, also along it, at the tangential speed
//!
//!   D(t, s) = λ L_t − σ_t(s),  λ = σ(s)/L.
//!
//! D is linear in q̇ and vanishes for rigid motions (translation, rotation keep every arc
//! length), so D = Σ_j q̇_j D_j over the form parameters only (a, b of the free ellipse; a of
//! the constant-area ellipses; q0 of the egg), with
//!
//!   D_j(s, q) = (σ(s)/L) ∂L/∂q_j − ∂σ(s)/∂q_j,  ∂σ(s)/∂q_j = ∫₀^s Φ_s·Φ_{s q_j}/|Φ_s| du.
//!
//! sup_s |D_j| depends on the form alone: on a (constant-area ellipses, the area fixed), on q0
//! (the egg), and on a/b only for the free ellipse (σ is homogeneous of degree 1 in (a, b), so
//! D_j is of degree 0). [`Redistribution`] tabulates it over the scenario's range of that one
//! form coordinate, so a box of configurations gets its bound from a few table entries — the
//! planner's even-spacing check (docs/math.md, "Even spacing's speed bound").

use super::{Config, MAX_DOF, ShapeModel};

/// Table entries over the form coordinate's range (the egg's whole q0 ∈ [−4, 4]; a narrower
/// window gets entries as far apart, at least [`FEWEST`]).
const ENTRIES: usize = 257;
/// Fewest entries of a table.
const FEWEST: usize = 17;
/// Panels in s of the quadrature at one table entry.
const PANELS: usize = 512;
/// 4-point Gauss–Legendre nodes and weights on [−1, 1].
const GL_NODES: [f64; 4] = [
    -0.861_136_311_594_052_6,
    -0.339_981_043_584_856_3,
    0.339_981_043_584_856_3,
    0.861_136_311_594_052_6,
];
const GL_WEIGHTS: [f64; 4] = [
    0.347_854_845_137_453_9,
    0.652_145_154_862_546_1,
    0.652_145_154_862_546_1,
    0.347_854_845_137_453_9,
];

/// The form coordinate a table runs over.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Axis {
    /// q[0] itself (a of the constant-area ellipses, q0 of the egg).
    First,
    /// ln(a/b) of the free ellipse.
    LogRatio,
}

/// sup_s |D_j(s, q)| tabulated over the form coordinate, for the planner's bound of even
/// spacing's tangential speed over a box of configurations.
#[derive(Debug, Clone, PartialEq)]
pub struct Redistribution {
    model: ShapeModel,
    axis: Axis,
    x0: f64,
    dx: f64,
    /// Per entry, sup_s |D_j| of form parameter j (j = 0, and 1 for the free ellipse).
    entries: Vec<[f64; 2]>,
    /// Largest change of an entry to its neighbour, per parameter: what the function can add
    /// between two entries (it is smooth in the form coordinate).
    step: [f64; 2],
}

/// sup over s of |D_j(s, q)| for j = 0, 1 (the second is 0 unless the model has two form
/// parameters). D_j is sampled at the panel ends; inside a panel of width h where |∂D_j/∂s| ≤ M
/// (the largest value at its quadrature nodes, ∂D_j/∂s = (|Φ_s|/L) ∂L/∂q_j − ∂|Φ_s|/∂q_j),
/// |D_j| ≤ (|D_j(a)| + |D_j(b)| + M h) / 2, where the two slopes from the ends meet, so a peak
/// between samples is covered.
pub fn sup_redistribution(model: &ShapeModel, q: &Config) -> [f64; 2] {
    sup_at_nodes(model, q, &nodes(model))
}

/// The sines and cosines of the quadrature nodes' angles, panel by panel over the part of the
/// curve [`symmetry`] leaves to integrate: the same for every form, so a table computes them
/// once.
fn nodes(model: &ShapeModel) -> Vec<(f64, f64)> {
    nodes_of_panels(model, PANELS / symmetry(model))
}

/// The nodes' sines and cosines over the first `panels` panels.
fn nodes_of_panels(model: &ShapeModel, panels: usize) -> Vec<(f64, f64)> {
    let h = 1.0 / PANELS as f64;
    (0..panels)
        .flat_map(|k| {
            let mid = (k as f64 + 0.5) * h;
            GL_NODES.map(|x| model.angle(mid + 0.5 * h * x).sin_cos())
        })
        .collect()
}

/// [`sup_redistribution`] with the nodes' [`nodes`] given.
fn sup_at_nodes(model: &ShapeModel, q: &Config, trig: &[(f64, f64)]) -> [f64; 2] {
    let forms = form_parameters(model);
    let h = 1.0 / PANELS as f64;
    // The nodes cover one of `parts` congruent parts of the curve (or all of it).
    let panels = trig.len() / GL_NODES.len();
    let parts = PANELS / panels;
    // σ and ∂σ/∂q_j at the panel ends.
    let mut sigma = vec![0.0; panels + 1];
    let mut sigma_q = vec![[0.0; 2]; panels + 1];
    // At every node: |Φ_s| and ∂|Φ_s|/∂q_j.
    let mut nodes = Vec::with_capacity(panels * GL_NODES.len());
    for k in 0..panels {
        let (mut l, mut lq) = (0.0, [0.0; 2]);
        for (&angle, w) in trig[k * GL_NODES.len()..].iter().zip(GL_WEIGHTS) {
            let e = model.eval_trig(angle, q);
            let n = e.ds.norm();
            let mut d = [0.0; 2];
            for (slot, &j) in forms.iter().enumerate() {
                d[slot] = if n > 0.0 {
                    e.ds.dot(&e.dsdq[j]) / n
                } else {
                    0.0
                };
                lq[slot] += w * d[slot];
            }
            l += w * n;
            nodes.push((n, d));
        }
        sigma[k + 1] = sigma[k] + 0.5 * h * l;
        for slot in 0..forms.len() {
            sigma_q[k + 1][slot] = sigma_q[k][slot] + 0.5 * h * lq[slot];
        }
    }
    let length = parts as f64 * sigma[panels];
    let mut out = [0.0; 2];
    for slot in 0..forms.len() {
        let length_q = parts as f64 * sigma_q[panels][slot];
        let d = |k: usize| (sigma[k] / length * length_q - sigma_q[k][slot]).abs();
        out[slot] = nodes
            .chunks(GL_NODES.len())
            .enumerate()
            .map(|(k, panel)| {
                let slope = panel
                    .iter()
                    .map(|(n, dq)| (n / length * length_q - dq[slot]).abs())
                    .fold(0.0, f64::max);
                (0.5 * (d(k) + d(k + 1) + slope * h))
                    .max(d(k))
                    .max(d(k + 1))
            })
            .fold(0.0, f64::max);
    }
    out
}

/// Into how many congruent parts the curve's symmetries cut [0, 1), for every form, so that
/// sup_s |D_j| over the first is sup_s |D_j| over all. An ellipse (θ = 2πs) has four quarters:
/// each is a quarter of L and of ∂L/∂q_j, so D_j vanishes at their ends, is odd about s = 1/4
/// (the mirror in the minor axis) and repeats after 1/2 (the half turn). The egg has no such
/// symmetry for every q0.
fn symmetry(model: &ShapeModel) -> usize {
    match model {
        ShapeModel::CrookedEgg { .. } => 1,
        _ => 4,
    }
}

/// The parameters that change the curve's form (the rest move it rigidly).
fn form_parameters(model: &ShapeModel) -> &'static [usize] {
    match model {
        ShapeModel::Ellipse => &[0, 1],
        _ => &[0],
    }
}

impl Redistribution {
    /// Tabulates sup_s |D_j| over the form coordinate's range in the box [lower, upper] (a
    /// scenario's parameter bounds).
    pub fn new(model: &ShapeModel, lower: &Config, upper: &Config) -> Redistribution {
        let (axis, lo, hi) = match model {
            ShapeModel::Ellipse => (
                Axis::LogRatio,
                (lower[0] / upper[1]).ln(),
                (upper[0] / lower[1]).ln(),
            ),
            ShapeModel::CrookedEgg { .. } => (Axis::First, lower[0].max(-4.0), upper[0].min(4.0)),
            _ => (Axis::First, lower[0], upper[0]),
        };
        let count = match model {
            ShapeModel::CrookedEgg { .. } => {
                (((hi - lo) / 8.0 * (ENTRIES - 1) as f64).ceil() as usize + 1)
                    .clamp(FEWEST, ENTRIES)
            }
            _ => ENTRIES,
        };
        let dx = (hi - lo) / (count - 1) as f64;
        // Rotation keeps every arc length: the rotated ellipse's table is the constant-area
        // ellipse's (the same q[0] = a), without an angle's sine and cosine per evaluation.
        let form = match *model {
            ShapeModel::RotatedEllipse { area } => ShapeModel::ConstantAreaEllipse { area },
            other => other,
        };
        let trig = nodes(&form);
        let entries: Vec<[f64; 2]> = (0..count)
            .map(|k| {
                let x = lo + k as f64 * dx;
                let mut q: Config = [0.0; MAX_DOF];
                match axis {
                    Axis::First => q[0] = x,
                    Axis::LogRatio => (q[0], q[1]) = ((0.5 * x).exp(), (-0.5 * x).exp()),
                }
                sup_at_nodes(&form, &q, &trig)
            })
            .collect();
        let mut step = [0.0f64; 2];
        for w in entries.windows(2) {
            for j in 0..2 {
                step[j] = step[j].max((w[1][j] - w[0][j]).abs());
            }
        }
        Redistribution {
            model: *model,
            axis,
            x0: lo,
            dx,
            entries,
            step,
        }
    }

    /// Upper bound of sup_s |D(s, q, q̇)| = sup_s |Σ_j q̇_j D_j| over every q in [lo, hi] and
    /// |q̇_j| ≤ rate_j: the largest table entry over the box's form range (one entry beyond on
    /// either side) plus the largest change between neighbouring entries, per form parameter.
    pub fn bound(&self, lo: &Config, hi: &Config, rate: &Config) -> f64 {
        let (a, b) = match self.axis {
            Axis::First => (lo[0], hi[0]),
            Axis::LogRatio => ((lo[0] / hi[1]).ln(), (hi[0] / lo[1]).ln()),
        };
        let last = self.entries.len() - 1;
        let index = |x: f64| {
            if self.dx > 0.0 {
                ((x - self.x0) / self.dx).clamp(0.0, last as f64)
            } else {
                0.0
            }
        };
        let i0 = (index(a).floor() as usize).saturating_sub(1);
        let i1 = (index(b).ceil() as usize + 1).min(last);
        let mut sup = [0.0f64; 2];
        for e in &self.entries[i0.min(i1)..=i1] {
            for j in 0..2 {
                sup[j] = sup[j].max(e[j]);
            }
        }
        form_parameters(&self.model)
            .iter()
            .enumerate()
            .map(|(slot, &j)| rate[j] * (sup[slot] + self.step[slot]))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// D_j by finite differences of arc length in q, from dense sums of chord lengths: nothing in
    /// common with the quadrature of Φ_s·Φ_sq above.
    fn sup_by_differences(model: &ShapeModel, q: &Config, j: usize) -> f64 {
        let m = 20_000;
        let chords = |q: &Config| -> Vec<f64> {
            let mut out = Vec::with_capacity(m + 1);
            let mut acc = 0.0;
            out.push(0.0);
            let mut prev = model.point(0.0, q);
            for k in 1..=m {
                let p = model.point(k as f64 / m as f64, q);
                acc += (p - prev).norm();
                out.push(acc);
                prev = p;
            }
            out
        };
        let h = 1e-6 * (1.0 + q[j].abs());
        let (mut up, mut down) = (*q, *q);
        up[j] += h;
        down[j] -= h;
        let (c, cu, cd) = (chords(q), chords(&up), chords(&down));
        let (l, lq) = (c[m], (cu[m] - cd[m]) / (2.0 * h));
        (0..=m)
            .map(|k| (c[k] / l * lq - (cu[k] - cd[k]) / (2.0 * h)).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn sup_matches_finite_differences_of_arc_length() {
        let cases: [(ShapeModel, Config); 5] = [
            (
                ShapeModel::ConstantAreaEllipse { area: 0.06 },
                [0.138, 0.0, 0.0, 0.0],
            ),
            (
                ShapeModel::RotatedEllipse { area: 0.06 },
                [0.3, 0.0, 0.0, 0.4],
            ),
            (ShapeModel::Ellipse, [0.4, 0.1, 0.0, 0.0]),
            (ShapeModel::CrookedEgg { area: 0.05 }, [0.3, 0.0, 0.0, 0.0]),
            (ShapeModel::CrookedEgg { area: 0.05 }, [-2.2, 0.1, 0.0, 0.0]),
        ];
        for (model, q) in cases {
            let sup = sup_redistribution(&model, &q);
            for (slot, &j) in form_parameters(&model).iter().enumerate() {
                let fd = sup_by_differences(&model, &q, j);
                // An upper bound, and a tight one: the allowance for peaks between samples is
                // at most half a panel's slope (a fraction of a per cent on the cases here, where |Φ_s|
                // changes fastest).
                assert!(
                    sup[slot] >= fd * (1.0 - 1e-4),
                    "{model:?} q{j}: {} < {fd}",
                    sup[slot]
                );
                assert!(
                    sup[slot] <= fd * 1.01 + 1e-9,
                    "{model:?} q{j}: {} ≫ {fd}",
                    sup[slot]
                );
            }
        }
    }

    /// A circle stretched into a constant-area ellipse: ∂σ/∂a = −½ sin 4πs and ∂L/∂a = 0 at
    /// a = b, so sup |D_a| = ½ (closed form).
    /// The quarter the ellipses integrate gives what the whole curve gives.
    #[test]
    fn a_quarter_of_an_ellipse_bounds_it_all() {
        let cases: [(ShapeModel, Config); 3] = [
            (
                ShapeModel::ConstantAreaEllipse { area: 0.06 },
                [0.21, 0.0, 0.0, 0.0],
            ),
            (
                ShapeModel::RotatedEllipse { area: 0.03 },
                [0.05, 0.0, 0.0, 1.1],
            ),
            (ShapeModel::Ellipse, [0.1, 0.37, 0.0, 0.0]),
        ];
        for (model, q) in cases {
            assert_eq!(symmetry(&model), 4);
            let quarter = sup_at_nodes(&model, &q, &nodes(&model));
            let whole = sup_at_nodes(&model, &q, &nodes_of_panels(&model, PANELS));
            for j in 0..2 {
                assert!(
                    (quarter[j] - whole[j]).abs() <= 1e-12 * whole[j].max(1.0),
                    "{model:?}: {quarter:?} against {whole:?}"
                );
            }
        }
    }

    #[test]
    fn circle_closed_form() {
        let area = 0.06;
        let r = (area / PI).sqrt();
        let sup = sup_redistribution(
            &ShapeModel::ConstantAreaEllipse { area },
            &[r, 0.0, 0.0, 0.0],
        );
        assert!((sup[0] - 0.5).abs() < 0.01, "{sup:?}");
    }

    #[test]
    fn table_bounds_every_configuration_of_a_box() {
        let model = ShapeModel::RotatedEllipse { area: 0.06 };
        let (lower, upper) = ([0.09, -1.0, -1.0, -7.0], [0.32, 2.0, 2.0, 7.0]);
        let table = Redistribution::new(&model, &lower, &upper);
        let rate = [0.02, 0.0, 0.0, 0.0];
        for k in 0..40 {
            let a0 = 0.09 + 0.23 * k as f64 / 40.0;
            let (lo, hi) = ([a0, 0.0, 0.0, 0.0], [a0 + 0.004, 0.0, 0.0, 0.0]);
            let b = table.bound(&lo, &hi, &rate);
            for a in [a0, a0 + 0.002, a0 + 0.004] {
                let exact = rate[0] * sup_redistribution(&model, &[a, 0.0, 0.0, 0.0])[0];
                assert!(b >= exact, "a = {a}: bound {b} < {exact}");
            }
        }
        // Rigid motions redistribute nothing.
        assert_eq!(table.bound(&lower, &upper, &[0.0, 0.5, 0.5, 1.0]), 0.0);
    }

    #[test]
    fn free_ellipse_depends_on_the_ratio_only() {
        let m = ShapeModel::Ellipse;
        let (x, y) = (
            sup_redistribution(&m, &[0.4, 0.1, 0.0, 0.0]),
            sup_redistribution(&m, &[0.8, 0.2, 3.0, 0.0]),
        );
        assert!(
            (x[0] - y[0]).abs() < 1e-9 && (x[1] - y[1]).abs() < 1e-9,
            "{x:?} {y:?}"
        );
    }
}
