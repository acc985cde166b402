//! Ellipses: Eq. (1), Eq. (9) and Eq. (10) with erratum E2 corrected.
//!
//! All three are Φ = c + R(φ)·(a cos 2πs, b sin 2πs): a rotation of an axis-aligned ellipse.
//! The paper's Eq. (10) y-row, (A/πa) sin 2πs + a sin 2πs cos φ, is not a rotation (at φ = 0 it
//! gives (a + b) sin 2πs); the correct row is y = c_y + a cos 2πs sin φ + b sin 2πs cos φ.

use super::{Config, MAX_DOF, ShapeEval};
use nalgebra::Vector2;
use std::f64::consts::PI;

/// How q maps to (a, b, c, φ).
#[derive(Debug, Clone, Copy)]
pub(super) enum Layout {
    /// q = [a, b, cx, cy], φ = 0.
    FreeAxes,
    /// q = [a, cx, cy], b = A/(πa), φ = 0.
    ConstantArea,
    /// q = [a, cx, cy, φ], b = A/(πa).
    Rotated,
}

/// Φ and its derivatives at the point whose angle 2πs has sine and cosine `(sin_t, cos_t)`.
#[inline]
pub(super) fn eval_trig(
    (sin_t, cos_t): (f64, f64),
    q: &Config,
    layout: Layout,
    area: f64,
) -> ShapeEval {
    let (a, b, centre, phi) = match layout {
        Layout::FreeAxes => (q[0], q[1], Vector2::new(q[2], q[3]), 0.0),
        Layout::ConstantArea => (q[0], area / (PI * q[0]), Vector2::new(q[1], q[2]), 0.0),
        Layout::Rotated => (q[0], area / (PI * q[0]), Vector2::new(q[1], q[2]), q[3]),
    };
    let w = 2.0 * PI;
    let (sin_p, cos_p) = phi.sin_cos();
    let rot = |v: Vector2<f64>| Vector2::new(cos_p * v.x - sin_p * v.y, sin_p * v.x + cos_p * v.y);
    // d/dφ of R(φ)v is R(φ + π/2)v.
    let rot_d =
        |v: Vector2<f64>| Vector2::new(-sin_p * v.x - cos_p * v.y, cos_p * v.x - sin_p * v.y);

    let local = Vector2::new(a * cos_t, b * sin_t);
    let local_s = Vector2::new(-a * w * sin_t, b * w * cos_t);
    let local_ss = -w * w * local;

    let mut dq = [Vector2::zeros(); MAX_DOF];
    let mut dsdq = [Vector2::zeros(); MAX_DOF];
    let ex = Vector2::new(1.0, 0.0);
    let ey = Vector2::new(0.0, 1.0);
    match layout {
        Layout::FreeAxes => {
            dq[0] = rot(Vector2::new(cos_t, 0.0));
            dq[1] = rot(Vector2::new(0.0, sin_t));
            dq[2] = ex;
            dq[3] = ey;
            dsdq[0] = rot(Vector2::new(-w * sin_t, 0.0));
            dsdq[1] = rot(Vector2::new(0.0, w * cos_t));
        }
        Layout::ConstantArea | Layout::Rotated => {
            // b = A/(πa) so db/da = −b/a.
            let db_da = -b / a;
            dq[0] = rot(Vector2::new(cos_t, db_da * sin_t));
            dq[1] = ex;
            dq[2] = ey;
            dsdq[0] = rot(Vector2::new(-w * sin_t, db_da * w * cos_t));
            if let Layout::Rotated = layout {
                dq[3] = rot_d(local);
                dsdq[3] = rot_d(local_s);
            }
        }
    }
    ShapeEval {
        p: centre + rot(local),
        ds: rot(local_s),
        dss: rot(local_ss),
        dq,
        dsdq,
    }
}
