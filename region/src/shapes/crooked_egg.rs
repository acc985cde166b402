//! The crooked egg, Eq. (11), with errata E3 and E4 corrected.
//!
//! In polar form r(θ) = c0 sin³θ + c1 cos³θ about the pole (cx, cy). Because sin³ and cos³ are odd,
//! r(θ + π) = −r(θ) names the same point, so θ = 2πs (as printed) traces the curve twice; we use
//! θ = πs, which traces it once, counter-clockwise. The enclosed area is then
//! ∫₀^π r²/2 dθ = 5π/32 (c0² + c1²), half the printed value.
//!
//! The form parameter q0 ∈ [−4, 4] moves (c0, c1) around the circle c0² + c1² = 2 (area
//! A_ref = 5π/16), with f(x) = √(2 − x²):
//!
//! | q0         | x       | c0          | c1        |
//! |------------|---------|-------------|-----------|
//! | [−4, −2)   | q0 + 3  | x           | f(x)      |
//! | [−2, 0)    | q0 + 1  | f(x)        | −x        |
//! | [0, 2)     | q0 − 1  | −x = 1 − q0 | −f(x)     |
//! | [2, 4]     | q0 − 3  | −f(x)       | x         |
//!
//! The printed last branch has c1 = −(q0 − 3), which jumps at q0 = 2; with +(q0 − 3) the path is
//! C¹ at every joint (both neighbours give (dc0, dc1) = (±1, ±1) there) and q0 = −4 meets
//! q0 = 4 at (−1, 1). For the requested area A, r is scaled by k = √(A / A_ref).
//!
//! Where c1 = 0 (q0 = −1, 3) the curve leaves the pole as r ∝ θ³ and ∂Φ/∂s vanishes at s = 0;
//! where c0 = 0 (q0 = −3, 1) the same happens at s = ½. Consumers of ∂Φ/∂s must allow for that.

use super::{Config, MAX_DOF, ShapeEval};
use nalgebra::Vector2;
use std::f64::consts::PI;

/// Largest |q0|.
pub const Q0_MAX: f64 = 4.0;

/// Area of the normalised egg (c0² + c1² = 2).
const AREA_REF: f64 = 5.0 * PI / 16.0;

/// Scale factor k on r that gives area `area`.
pub fn scale(area: f64) -> f64 {
    (area / AREA_REF).sqrt()
}

/// Normalised (c0, c1) and their derivatives with respect to q0.
pub fn coefficients(q0: f64) -> ((f64, f64), (f64, f64)) {
    let f = |x: f64| (2.0 - x * x).max(0.0).sqrt();
    if q0 < -2.0 {
        let x = q0 + 3.0;
        ((x, f(x)), (1.0, -x / f(x)))
    } else if q0 < 0.0 {
        let x = q0 + 1.0;
        ((f(x), -x), (-x / f(x), -1.0))
    } else if q0 < 2.0 {
        let x = q0 - 1.0;
        ((-x, -f(x)), (-1.0, x / f(x)))
    } else {
        let x = q0 - 3.0;
        ((-f(x), x), (x / f(x), 1.0))
    }
}

/// Polar profile g = c0 S³ + c1 C³ and its first two θ-derivatives.
fn profile(c0: f64, c1: f64, sin: f64, cos: f64) -> (f64, f64, f64) {
    let g = c0 * sin.powi(3) + c1 * cos.powi(3);
    let lin = c0 * sin - c1 * cos;
    let g1 = 3.0 * sin * cos * lin;
    let g2 = 3.0 * (cos * cos - sin * sin) * lin + 3.0 * sin * cos * (c0 * cos + c1 * sin);
    (g, g1, g2)
}

/// d/dθ of g·(cos θ, sin θ) given g and g'.
fn polar_tangent(g: f64, g1: f64, sin: f64, cos: f64) -> Vector2<f64> {
    Vector2::new(g1 * cos - g * sin, g1 * sin + g * cos)
}

/// Φ and its derivatives at the point whose angle θ = πs has sine and cosine `(sin, cos)`.
pub(super) fn eval_trig((sin, cos): (f64, f64), q: &Config, area: f64) -> ShapeEval {
    let k = scale(area);
    let ((c0, c1), (dc0, dc1)) = coefficients(q[0]);
    let (g, g1, g2) = profile(c0, c1, sin, cos);
    let radial = Vector2::new(cos, sin);

    let p = Vector2::new(q[1], q[2]) + radial * (k * g);
    let ds = polar_tangent(g, g1, sin, cos) * (k * PI);
    let dss = Vector2::new(
        g2 * cos - 2.0 * g1 * sin - g * cos,
        g2 * sin + 2.0 * g1 * cos - g * sin,
    ) * (k * PI * PI);

    // ∂/∂q0 is the same polar construction with (c0, c1) replaced by (dc0, dc1).
    let (h, h1, _) = profile(dc0, dc1, sin, cos);
    let mut dq = [Vector2::zeros(); MAX_DOF];
    let mut dsdq = [Vector2::zeros(); MAX_DOF];
    dq[0] = radial * (k * h);
    dq[1] = Vector2::new(1.0, 0.0);
    dq[2] = Vector2::new(0.0, 1.0);
    dsdq[0] = polar_tangent(h, h1, sin, cos) * (k * PI);
    ShapeEval {
        p,
        ds,
        dss,
        dq,
        dsdq,
    }
}

/// Centroid of the enclosed region: (1/A) ∫₀^π r³/3 (cos θ, sin θ) dθ, which with
/// ∫₀^π sin⁶cos⁴ = ∫₀^π sin⁴cos⁶ = 3π/256 and ∫₀^π cos¹⁰ = ∫₀^π sin¹⁰ = 63π/256 (the odd-power
/// terms vanish) is π/(256 A) · (C1 (3C0² + 21C1²), C0 (21C0² + 3C1²)) for the scaled C0, C1.
pub(super) fn centroid(q: &Config, area: f64) -> Vector2<f64> {
    let k = scale(area);
    let ((c0, c1), _) = coefficients(q[0]);
    let (c0, c1) = (k * c0, k * c1);
    let w = PI / (256.0 * area);
    Vector2::new(
        q[1] + w * c1 * (3.0 * c0 * c0 + 21.0 * c1 * c1),
        q[2] + w * c0 * (21.0 * c0 * c0 + 3.0 * c1 * c1),
    )
}
