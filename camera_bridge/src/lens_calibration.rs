//! Lens calibration (`camera_bridge calibrate-lens`): the lens of `lens.rs` from several views
//! of a flat board of tags whose corners are known (`tag_sheet::Board`), by Zhang's method
//! (Zhang 2000, "A flexible new technique for camera calibration"):
//!
//! 1. each view's homography H (board → pixels) by the normalised DLT;
//! 2. the focal length in closed form, the principal point at the image's centre and no skew:
//!    with pixels taken from the centre, ω = K⁻ᵀK⁻¹ = diag(1/f², 1/f², 1), and each view's
//!    h₁ᵀωh₂ = 0, h₁ᵀωh₁ = h₂ᵀωh₂ are linear in 1/f² (least squares over the views);
//! 3. each view's pose from K⁻¹H = [r₁ r₂ t] up to scale (`floor_map::plane_pose`);
//! 4. everything — fx, fy, cx, cy, k1, k2, p1, p2 and every view's rotation (a rotation
//!    vector) and translation — refined together by Levenberg–Marquardt on the pixel
//!    reprojection errors (k3 stays 0: the board does not reach far enough into a lens's
//!    corners to tell it from k2).
//!
//! The result checks itself: the RMS reprojection error must be within `max_error_px`, and the
//! views must determine the lens — the standard deviations of fx, fy, cx, cy from the fit's
//! covariance σ² (JᵀJ)⁻¹ within 1 % of the focal length (a board seen only face-on, or tilted
//! only one way, leaves them undetermined and is refused, saying how to fix it).

use crate::floor_map::plane_pose;
use crate::homography::{Correspondence, Homography};
use crate::lens::Lens;
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector2, Vector3};

/// One view of the board: board points (m) and the pixels that show them.
pub type View = Vec<([f64; 2], [f64; 2])>;

/// The intrinsics fitted (fx, fy, cx, cy, k1, k2, p1, p2).
const INTRINSICS: usize = 8;
/// Parameters of one view's pose (rotation vector, translation).
const POSE: usize = 6;

/// What the calibration found.
#[derive(Debug, Clone)]
pub struct Fit {
    /// The lens.
    pub lens: Lens,
    /// RMS reprojection error over every point (px).
    pub rms_px: f64,
    /// Each view's RMS reprojection error (px).
    pub per_view_px: Vec<f64>,
    /// Standard deviations of fx, fy, cx, cy, k1, k2, p1, p2.
    pub sigma: [f64; INTRINSICS],
    /// The share of the image (a grid of 10 × 10 cells) that holds a board point.
    pub coverage: f64,
}

fn lens_of(p: &[f64], width: u32, height: u32) -> Lens {
    Lens {
        width,
        height,
        fx: p[0],
        fy: p[1],
        cx: p[2],
        cy: p[3],
        k1: p[4],
        k2: p[5],
        k3: 0.0,
        p1: p[6],
        p2: p[7],
    }
}

/// The pixel board point `b` appears at in a view with pose `pose` (rotation vector, t).
fn project(lens: &Lens, pose: &[f64], b: [f64; 2]) -> Option<[f64; 2]> {
    let rot = Rotation3::from_scaled_axis(Vector3::new(pose[0], pose[1], pose[2]));
    let q = rot * Vector3::new(b[0], b[1], 0.0) + Vector3::new(pose[3], pose[4], pose[5]);
    (q.z > 1e-9).then(|| lens.project([q.x / q.z, q.y / q.z]))
}

fn residuals(params: &[f64], views: &[View], width: u32, height: u32) -> DVector<f64> {
    let lens = lens_of(params, width, height);
    let n: usize = views.iter().map(|v| v.len()).sum();
    let mut r = DVector::zeros(2 * n);
    let mut k = 0;
    for (i, view) in views.iter().enumerate() {
        let pose = &params[INTRINSICS + POSE * i..INTRINSICS + POSE * (i + 1)];
        for (b, px) in view {
            // A point behind the camera costs a large error (the solver backs away from it).
            let p = project(&lens, pose, *b).unwrap_or([1e6, 1e6]);
            r[k] = p[0] - px[0];
            r[k + 1] = p[1] - px[1];
            k += 2;
        }
    }
    r
}

/// The Jacobian by central differences, view by view: a view's residuals depend only on the
/// intrinsics and its own pose.
fn jacobian(params: &[f64], views: &[View], width: u32, height: u32) -> DMatrix<f64> {
    let n: usize = views.iter().map(|v| v.len()).sum();
    let mut j = DMatrix::zeros(2 * n, params.len());
    let mut row = 0;
    for (i, view) in views.iter().enumerate() {
        let own: Vec<usize> = (0..INTRINSICS)
            .chain(INTRINSICS + POSE * i..INTRINSICS + POSE * (i + 1))
            .collect();
        for &col in &own {
            let h = 1e-6 * params[col].abs().max(1e-3);
            let mut at = params.to_vec();
            at[col] += h;
            let plus = view_residuals(&at, i, view, width, height);
            at[col] -= 2.0 * h;
            let minus = view_residuals(&at, i, view, width, height);
            for k in 0..plus.len() {
                j[(row + k, col)] = (plus[k] - minus[k]) / (2.0 * h);
            }
        }
        row += 2 * view.len();
    }
    j
}

fn view_residuals(params: &[f64], i: usize, view: &View, width: u32, height: u32) -> Vec<f64> {
    let lens = lens_of(params, width, height);
    let pose = &params[INTRINSICS + POSE * i..INTRINSICS + POSE * (i + 1)];
    view.iter()
        .flat_map(|(b, px)| {
            let p = project(&lens, pose, *b).unwrap_or([1e6, 1e6]);
            [p[0] - px[0], p[1] - px[1]]
        })
        .collect()
}

/// The focal length from the views' homographies (pixels taken from the image's centre).
fn initial_focal(homographies: &[Matrix3<f64>]) -> Option<f64> {
    let (mut aa, mut ac) = (0.0, 0.0);
    for h in homographies {
        let h = h / h.column(0).norm().max(h.column(1).norm());
        let (h1, h2) = (h.column(0), h.column(1));
        // w (h1x h2x + h1y h2y) + h1z h2z = 0
        let rows = [
            (h1.x * h2.x + h1.y * h2.y, h1.z * h2.z),
            (
                h1.x * h1.x + h1.y * h1.y - h2.x * h2.x - h2.y * h2.y,
                h1.z * h1.z - h2.z * h2.z,
            ),
        ];
        for (a, c) in rows {
            aa += a * a;
            ac += a * c;
        }
    }
    let w = -ac / aa;
    (w > 0.0 && w.is_finite()).then(|| 1.0 / w.sqrt())
}

/// Calibrates from `views` of images `width` × `height`.
pub fn calibrate(
    views: &[View],
    width: u32,
    height: u32,
    max_error_px: f64,
) -> Result<Fit, String> {
    if views.len() < 3 {
        return Err(format!(
            "{} usable views of the board: at least 3 are needed (10–20 give a good lens), each showing at least 4 of its tags",
            views.len()
        ));
    }
    let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
    // Each view's homography board → pixels (centred), by the DLT of `homography.rs` (which
    // fits any plane-to-plane map: "image" is the board here, "floor" the pixels).
    let mut homographies = Vec::new();
    for (i, v) in views.iter().enumerate() {
        let pts: Vec<Correspondence> = v
            .iter()
            .map(|(b, px)| Correspondence {
                image: Vector2::new(b[0], b[1]),
                floor: Vector2::new(px[0] - cx, px[1] - cy),
            })
            .collect();
        let h = Homography::fit(&pts).map_err(|e| format!("view {}: {e}", i + 1))?;
        homographies.push(Matrix3::from_fn(|r, c| h.h[r][c]));
    }
    let f = initial_focal(&homographies).ok_or_else(|| {
        "the views do not determine the focal length: the board is seen face-on in all of them; tilt it by 20–45° in several directions".to_string()
    })?;
    let k_inv = Matrix3::new(1.0 / f, 0.0, 0.0, 0.0, 1.0 / f, 0.0, 0.0, 0.0, 1.0);
    let mut params = vec![f, f, cx, cy, 0.0, 0.0, 0.0, 0.0];
    for (i, h) in homographies.iter().enumerate() {
        let (rot, t) =
            plane_pose(&(k_inv * h)).ok_or_else(|| format!("view {}: no pose", i + 1))?;
        let r = Rotation3::from_matrix_unchecked(rot).scaled_axis();
        params.extend([r.x, r.y, r.z, t.x, t.y, t.z]);
    }
    let (params, jtj, cost) = levenberg_marquardt(params, views, width, height);
    let n: usize = views.iter().map(|v| v.len()).sum();
    let rms_px = (cost / n as f64).sqrt();
    let per_view_px = (0..views.len())
        .map(|i| {
            let r = view_residuals(&params, i, &views[i], width, height);
            (r.iter().map(|x| x * x).sum::<f64>() / views[i].len() as f64).sqrt()
        })
        .collect();
    let dof = (2 * n).saturating_sub(params.len()).max(1);
    let sigma2 = cost / dof as f64;
    let cov = jtj
        .try_inverse()
        .ok_or("the views do not determine the lens (singular normal equations): tilt the board in several directions")?;
    let mut sigma = [0.0; INTRINSICS];
    for (k, s) in sigma.iter_mut().enumerate() {
        *s = (cov[(k, k)] * sigma2).max(0.0).sqrt();
    }
    let lens = lens_of(&params, width, height);
    lens.check()
        .map_err(|e| format!("the fitted lens is not a lens: {e}"))?;
    let mut cells = [[false; 10]; 10];
    for v in views {
        for (_, [u, w]) in v {
            let (i, j) = (
                ((u / width as f64) * 10.0).clamp(0.0, 9.0) as usize,
                ((w / height as f64) * 10.0).clamp(0.0, 9.0) as usize,
            );
            cells[j][i] = true;
        }
    }
    let coverage = cells.iter().flatten().filter(|c| **c).count() as f64 / 100.0;
    let fit = Fit {
        lens,
        rms_px,
        per_view_px,
        sigma,
        coverage,
    };
    if rms_px > max_error_px {
        let mut worst: Vec<(usize, f64)> = fit.per_view_px.iter().copied().enumerate().collect();
        worst.sort_by(|a, b| b.1.total_cmp(&a.1));
        let named: Vec<String> = worst
            .iter()
            .take(3)
            .map(|(i, e)| format!("view {} {e:.2} px", i + 1))
            .collect();
        return Err(format!(
            "reprojection error rms {rms_px:.2} px exceeds {max_error_px} px (worst {}): blurred or moving views, a board that is not flat, or the wrong --size/--pitch",
            named.join(", ")
        ));
    }
    let limit = 0.01 * lens.fx;
    let names = ["fx", "fy", "cx", "cy"];
    if let Some(k) = (0..4).find(|k| sigma[*k] > limit) {
        return Err(format!(
            "the views do not determine the lens: σ({}) = {:.1} px, more than 1 % of the focal length; tilt the board by 20–45° in several directions and fill the image's corners",
            names[k], sigma[k]
        ));
    }
    Ok(fit)
}

/// Levenberg–Marquardt on the sum of squared residuals: the parameters, JᵀJ at them, the cost.
fn levenberg_marquardt(
    mut params: Vec<f64>,
    views: &[View],
    width: u32,
    height: u32,
) -> (Vec<f64>, DMatrix<f64>, f64) {
    let mut r = residuals(&params, views, width, height);
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    let mut j = jacobian(&params, views, width, height);
    for _ in 0..200 {
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        let mut a = jtj.clone();
        for k in 0..a.nrows() {
            a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
        }
        let Some(step) = a.cholesky().map(|c| c.solve(&(-&g))) else {
            lambda *= 10.0;
            continue;
        };
        let trial: Vec<f64> = params.iter().zip(step.iter()).map(|(p, s)| p + s).collect();
        let r_trial = residuals(&trial, views, width, height);
        let c_trial = r_trial.norm_squared();
        if c_trial < cost {
            let gain = (cost - c_trial) / cost.max(1e-300);
            params = trial;
            r = r_trial;
            cost = c_trial;
            lambda = (lambda / 10.0).max(1e-12);
            j = jacobian(&params, views, width, height);
            if gain < 1e-12 {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e12 {
                break;
            }
        }
    }
    let jtj = j.transpose() * &j;
    (params, jtj, cost)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// A 6 × 4 board of 4 cm tags at 5.5 cm pitch, seen from `n` places around it.
    fn views(truth: &Lens, n: usize, noise_px: f64, tilt: f64) -> Vec<View> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let board: Vec<[f64; 2]> = (0..24)
            .flat_map(|k| {
                let (x, y) = ((k % 6) as f64 * 0.055, (k / 6) as f64 * 0.055);
                [
                    [x - 0.02, y + 0.02],
                    [x + 0.02, y + 0.02],
                    [x + 0.02, y - 0.02],
                    [x - 0.02, y - 0.02],
                ]
            })
            .collect();
        (0..n)
            .map(|i| {
                // Tilted about an axis that turns from view to view, the board's centre 0.6 m
                // ahead, shifted about the image.
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                let axis = Vector3::new(a.cos(), a.sin(), 0.0);
                let rot = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), tilt)
                    * Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3 * i as f64);
                let centre = Vector3::new(0.1375, 0.0825, 0.0);
                let shift = Vector3::new(0.12 * (2.0 * a).sin(), 0.06 * (3.0 * a).cos(), 0.6);
                let t = shift - rot * centre;
                board
                    .iter()
                    .filter_map(|b| {
                        let q = rot * Vector3::new(b[0], b[1], 0.0) + t;
                        let mut px = truth.project([q.x / q.z, q.y / q.z]);
                        px[0] += noise_px * (rng.random::<f64>() - 0.5) * 3.46;
                        px[1] += noise_px * (rng.random::<f64>() - 0.5) * 3.46;
                        let inside = px[0] >= 0.0
                            && px[1] >= 0.0
                            && px[0] < truth.width as f64
                            && px[1] < truth.height as f64;
                        inside.then_some((*b, px))
                    })
                    .collect()
            })
            .collect()
    }

    fn truth() -> Lens {
        Lens {
            cx: 652.0,
            cy: 351.0,
            fy: 905.0,
            k1: -0.11,
            k2: 0.04,
            p1: 0.0008,
            p2: -0.0005,
            ..Lens::ideal(1280, 720, 900.0)
        }
    }

    #[test]
    fn a_lens_is_found_again_from_views_of_the_board() {
        let truth = truth();
        let fit = calibrate(&views(&truth, 12, 0.1, 0.5), 1280, 720, 1.0).unwrap();
        let l = fit.lens;
        assert!(fit.rms_px < 0.15, "{}", fit.rms_px);
        assert!(
            (l.fx - truth.fx).abs() < 2.0 && (l.fy - truth.fy).abs() < 2.0,
            "{l:?}"
        );
        assert!(
            (l.cx - truth.cx).abs() < 2.0 && (l.cy - truth.cy).abs() < 2.0,
            "{l:?}"
        );
        assert!((l.k1 - truth.k1).abs() < 0.01, "{l:?}");
        // What matters: where the lens puts a ray, over the whole image.
        for (u, v) in [(5.0, 5.0), (1275.0, 700.0), (640.0, 360.0), (100.0, 600.0)] {
            let (a, b) = (truth.undistort([u, v]), l.undistort([u, v]));
            let e = (a[0] - b[0]).hypot(a[1] - b[1]) * truth.fx;
            assert!(e < 1.5, "({u}, {v}): {e:.2} px");
        }
        // The σ the fit reports is of the size of its actual error.
        assert!(fit.sigma[0] > 0.0 && fit.sigma[0] < 2.0, "{:?}", fit.sigma);
    }

    #[test]
    fn views_that_cannot_say_what_the_lens_is_are_refused() {
        let truth = truth();
        let face_on = calibrate(&views(&truth, 6, 0.1, 0.0), 1280, 720, 1.0).unwrap_err();
        assert!(face_on.contains("tilt"), "{face_on}");
        let two = calibrate(&views(&truth, 2, 0.1, 0.5), 1280, 720, 1.0).unwrap_err();
        assert!(two.contains("at least 3"), "{two}");
        let noisy = calibrate(&views(&truth, 8, 3.0, 0.5), 1280, 720, 1.0).unwrap_err();
        assert!(noisy.contains("exceeds"), "{noisy}");
    }
}
