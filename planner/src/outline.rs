//! The region's polygon for the validity checks: the points Φ(i/n, q), i < n, bit for bit as
//! [`ShapeModel::point`] computes them, without the derivatives and with the angles' sines and
//! cosines computed once per checker ([`ring`]) instead of once per point and configuration.

use nalgebra::Vector2;
use region::shapes::crooked_egg;
use region::{Config, ShapeModel};
use std::f64::consts::PI;

/// (sin, cos) of the curve's angle at s = i/n for i < n: 2πs for ellipses, πs for the egg
/// (θ = πs traces the egg once, docs/math.md).
pub fn ring(model: &ShapeModel, n: usize) -> Vec<(f64, f64)> {
    let w = match model {
        ShapeModel::CrookedEgg { .. } => PI,
        _ => 2.0 * PI,
    };
    (0..n)
        .map(|i| (w * (i as f64 / n as f64)).sin_cos())
        .collect()
}

/// The polygon at s = i/n from a [`ring`] of n entries, into `out`: the same points as
/// [`ShapeModel::point`], computed by the same operations in the same order.
pub fn trace(model: &ShapeModel, q: &Config, ring: &[(f64, f64)], out: &mut Vec<Vector2<f64>>) {
    out.clear();
    match *model {
        ShapeModel::CrookedEgg { area } => {
            let k = crooked_egg::scale(area);
            let ((c0, c1), _) = crooked_egg::coefficients(q[0]);
            let centre = Vector2::new(q[1], q[2]);
            out.extend(ring.iter().map(|&(sin, cos)| {
                let g = c0 * sin.powi(3) + c1 * cos.powi(3);
                centre + Vector2::new(cos, sin) * (k * g)
            }));
        }
        _ => {
            let (a, b, centre, phi) = match *model {
                ShapeModel::Ellipse => (q[0], q[1], Vector2::new(q[2], q[3]), 0.0),
                ShapeModel::ConstantAreaEllipse { area } => {
                    (q[0], area / (PI * q[0]), Vector2::new(q[1], q[2]), 0.0)
                }
                ShapeModel::RotatedEllipse { area } => {
                    (q[0], area / (PI * q[0]), Vector2::new(q[1], q[2]), q[3])
                }
                ShapeModel::CrookedEgg { .. } => unreachable!("handled above"),
            };
            let (sin_p, cos_p) = phi.sin_cos();
            out.extend(ring.iter().map(|&(sin_t, cos_t)| {
                let (x, y) = (a * cos_t, b * sin_t);
                centre + Vector2::new(cos_p * x - sin_p * y, sin_p * x + cos_p * y)
            }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ring's entries are the sines of the model's own angles, so an evaluation from one
    /// (`ShapeModel::eval_trig`) is `eval_unchecked` at s = i/n bit for bit.
    #[test]
    fn ring_entries_are_the_models_angles_sines() {
        for model in [
            ShapeModel::Ellipse,
            ShapeModel::RotatedEllipse { area: 0.4 },
            ShapeModel::CrookedEgg { area: 0.3 },
        ] {
            for n in [97, 512] {
                for (i, &entry) in ring(&model, n).iter().enumerate() {
                    assert_eq!(
                        entry,
                        model.angle(i as f64 / n as f64).sin_cos(),
                        "{model:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn traced_ring_is_the_shape_polygon_bit_for_bit() {
        let cases = [
            (ShapeModel::Ellipse, [0.3, 0.2, 1.0, -2.0]),
            (
                ShapeModel::ConstantAreaEllipse { area: 0.4 },
                [0.5, 1.0, 2.0, 0.0],
            ),
            (
                ShapeModel::RotatedEllipse { area: 0.4 },
                [0.5, 1.0, 2.0, 0.7],
            ),
            (ShapeModel::CrookedEgg { area: 0.3 }, [-2.5, 1.0, 2.0, 0.0]),
            (ShapeModel::CrookedEgg { area: 0.3 }, [3.9, -1.0, 0.5, 0.0]),
        ];
        for (model, q) in cases {
            let ring = ring(&model, 97);
            let mut out = Vec::new();
            trace(&model, &q, &ring, &mut out);
            assert_eq!(out, model.polygon(&q, 97), "{model:?}");
        }
    }
}
