//! Floor calibration: the image → floor homography from point correspondences, by the
//! normalised direct linear transform (Hartley 1997): both point sets are moved to their centroid
//! and scaled to mean distance √2, each correspondence gives two rows of A h = 0, h is the right
//! singular vector of A's smallest singular value (faer's SVD), and the normalisation is undone.
//! Headings in the image are mapped through the homography's Jacobian at the marker, because a
//! perspective map does not preserve angles.

use faer::Mat;
use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// An image point (pixels) and the floor point it shows (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Image coordinates (px).
    pub image: Vector2<f64>,
    /// Floor coordinates (m).
    pub floor: Vector2<f64>,
}

/// Why a calibration cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// Fewer than 4 correspondences.
    #[error("a homography needs at least 4 correspondences, got {0}")]
    TooFew(usize),
    /// The image or floor points are (nearly) on one line.
    #[error("the {0} points are collinear: no homography is determined")]
    Collinear(&'static str),
    /// The system has no unique solution (e.g. three of four points on a line).
    #[error("the correspondences do not determine a unique homography (degenerate layout)")]
    Degenerate,
    /// A value is NaN or infinite.
    #[error("correspondence {0} has a non-finite coordinate")]
    NotFinite(usize),
}

/// An image → floor homography.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Homography {
    /// Row-major 3 × 3 matrix, H[2][2] = 1.
    pub h: [[f64; 3]; 3],
}

fn normaliser(points: &[Vector2<f64>]) -> Matrix3<f64> {
    let n = points.len() as f64;
    let c = points.iter().sum::<Vector2<f64>>() / n;
    let mean = points.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    let s = if mean > 0.0 { 2f64.sqrt() / mean } else { 1.0 };
    Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0)
}

/// Smallest / largest eigenvalue of the points' scatter: ~0 when they lie on a line.
fn flatness(points: &[Vector2<f64>]) -> f64 {
    let n = points.len() as f64;
    let c = points.iter().sum::<Vector2<f64>>() / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p - c;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let tr = sxx + syy;
    let det = sxx * syy - sxy * sxy;
    let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
    let (lo, hi) = (tr / 2.0 - disc, tr / 2.0 + disc);
    if hi > 0.0 { lo / hi } else { 0.0 }
}

impl Homography {
    /// Fits the homography to ≥ 4 correspondences.
    pub fn fit(points: &[Correspondence]) -> Result<Homography, CalibrationError> {
        if points.len() < 4 {
            return Err(CalibrationError::TooFew(points.len()));
        }
        if let Some(i) = points
            .iter()
            .position(|c| !(c.image.iter().chain(c.floor.iter()).all(|x| x.is_finite())))
        {
            return Err(CalibrationError::NotFinite(i));
        }
        let img: Vec<Vector2<f64>> = points.iter().map(|c| c.image).collect();
        let flr: Vec<Vector2<f64>> = points.iter().map(|c| c.floor).collect();
        if flatness(&img) < 1e-9 {
            return Err(CalibrationError::Collinear("image"));
        }
        if flatness(&flr) < 1e-9 {
            return Err(CalibrationError::Collinear("floor"));
        }
        let (ti, tf) = (normaliser(&img), normaliser(&flr));
        let apply = |t: &Matrix3<f64>, p: Vector2<f64>| {
            let q = t * Vector3::new(p.x, p.y, 1.0);
            Vector2::new(q.x / q.z, q.y / q.z)
        };
        let n = points.len();
        let a = Mat::<f64>::from_fn(2 * n, 9, |row, col| {
            let k = row / 2;
            let (u, x) = (apply(&ti, img[k]), apply(&tf, flr[k]));
            let p = [u.x, u.y, 1.0];
            if row % 2 == 0 {
                // x·(h3·p) − (h1·p) = 0
                match col {
                    0..=2 => -p[col],
                    6..=8 => x.x * p[col - 6],
                    _ => 0.0,
                }
            } else {
                match col {
                    3..=5 => -p[col - 3],
                    6..=8 => x.y * p[col - 6],
                    _ => 0.0,
                }
            }
        });
        let svd = a.svd().map_err(|_| CalibrationError::Degenerate)?;
        let s = svd.S().column_vector();
        let k = s.nrows();
        // A unique solution needs an 8-dimensional row space: the 8th singular value must be
        // clearly non-zero (with 4 points, one with 3 of them on a line, it vanishes).
        if k < 8 || s[7] < 1e-9 * s[0] {
            return Err(CalibrationError::Degenerate);
        }
        let v = svd.V();
        let hn = Matrix3::from_fn(|i, j| v[(3 * i + j, 8)]);
        let tf_inv = tf.try_inverse().ok_or(CalibrationError::Degenerate)?;
        let h = tf_inv * hn * ti;
        if h[(2, 2)].abs() < 1e-300 {
            return Err(CalibrationError::Degenerate);
        }
        let h = h / h[(2, 2)];
        Ok(Homography {
            h: [
                [h[(0, 0)], h[(0, 1)], h[(0, 2)]],
                [h[(1, 0)], h[(1, 1)], h[(1, 2)]],
                [h[(2, 0)], h[(2, 1)], h[(2, 2)]],
            ],
        })
    }

    fn matrix(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.h[i][j])
    }

    /// Floor point of image point (u, v); `None` on the horizon line (w = 0).
    pub fn map(&self, image: Vector2<f64>) -> Option<Vector2<f64>> {
        let q = self.matrix() * Vector3::new(image.x, image.y, 1.0);
        (q.z.abs() > 1e-12).then(|| Vector2::new(q.x / q.z, q.y / q.z))
    }

    /// Floor heading of an image direction `angle` (rad, image axes) at image point `image`:
    /// the direction is pushed through the Jacobian ∂(x, y)/∂(u, v) of the map there.
    pub fn map_heading(&self, image: Vector2<f64>, angle: f64) -> Option<f64> {
        let h = self.matrix();
        let q = h * Vector3::new(image.x, image.y, 1.0);
        if q.z.abs() < 1e-12 {
            return None;
        }
        // x = q.x / q.z: ∂x/∂u = (h00 − x h20)/q.z, and likewise for the other entries.
        let (x, y) = (q.x / q.z, q.y / q.z);
        let j = [
            [
                (h[(0, 0)] - x * h[(2, 0)]) / q.z,
                (h[(0, 1)] - x * h[(2, 1)]) / q.z,
            ],
            [
                (h[(1, 0)] - y * h[(2, 0)]) / q.z,
                (h[(1, 1)] - y * h[(2, 1)]) / q.z,
            ],
        ];
        let (du, dv) = (angle.cos(), angle.sin());
        let d = Vector2::new(j[0][0] * du + j[0][1] * dv, j[1][0] * du + j[1][1] * dv);
        (d.norm() > 0.0).then(|| d.y.atan2(d.x))
    }

    /// Floor distance between the mapped image point and the measured floor point, per point.
    pub fn residuals(&self, points: &[Correspondence]) -> Vec<f64> {
        points
            .iter()
            .map(|c| {
                self.map(c.image)
                    .map(|p| (p - c.floor).norm())
                    .unwrap_or(f64::INFINITY)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn truth() -> Homography {
        // A camera looking down at an angle: a genuine perspective map (non-zero bottom row).
        Homography {
            h: [
                [0.0021, 0.0003, -0.35],
                [-0.0001, -0.0024, 1.55],
                [0.00002, 0.00011, 1.0],
            ],
        }
    }

    fn grid(noise: f64, seed: u64) -> Vec<Correspondence> {
        let t = truth();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::new();
        for i in 0..5 {
            for j in 0..4 {
                let image = Vector2::new(80.0 + 120.0 * i as f64, 60.0 + 110.0 * j as f64);
                let floor = t.map(image).unwrap()
                    + Vector2::new(
                        rng.random_range(-1.0f64..1.0),
                        rng.random_range(-1.0f64..1.0),
                    ) * noise;
                out.push(Correspondence { image, floor });
            }
        }
        out
    }

    #[test]
    fn recovers_a_known_homography_from_noisy_points() {
        let pts = grid(0.001, 3);
        let h = Homography::fit(&pts).unwrap();
        let rms = (h.residuals(&pts).iter().map(|r| r * r).sum::<f64>() / pts.len() as f64).sqrt();
        assert!(rms < 0.001, "rms {rms}");
        // Maps fresh points (not used in the fit) to within 1.5 mm of the truth.
        for (u, v) in [(100.0, 100.0), (500.0, 400.0), (333.0, 222.0)] {
            let p = Vector2::new(u, v);
            let err = (h.map(p).unwrap() - truth().map(p).unwrap()).norm();
            assert!(err < 0.0015, "{err} at {p:?}");
        }
        // Exact points give the exact matrix.
        let exact = Homography::fit(&grid(0.0, 3)).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                assert!(
                    (exact.h[i][j] - truth().h[i][j]).abs() < 1e-9 * (1.0 + truth().h[i][j].abs())
                );
            }
        }
    }

    #[test]
    fn headings_follow_the_jacobian() {
        let h = truth();
        let p = Vector2::new(300.0, 200.0);
        for angle in [0.0f64, 1.0, 2.5, -2.0] {
            // Independent check: map a point a small step along the image direction.
            let step = p + Vector2::new(angle.cos(), angle.sin()) * 1e-4;
            let d = h.map(step).unwrap() - h.map(p).unwrap();
            let want = d.y.atan2(d.x);
            let got = h.map_heading(p, angle).unwrap();
            assert!(
                ((got - want + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI)
                    .abs()
                    < 1e-6
            );
        }
    }

    #[test]
    fn refuses_degenerate_input() {
        let pts = grid(0.0, 1);
        assert_eq!(Homography::fit(&pts[..3]), Err(CalibrationError::TooFew(3)));
        let line: Vec<Correspondence> = (0..6)
            .map(|i| Correspondence {
                image: Vector2::new(i as f64, 2.0 * i as f64),
                floor: Vector2::new(i as f64, 0.5),
            })
            .collect();
        assert!(matches!(
            Homography::fit(&line),
            Err(CalibrationError::Collinear(_))
        ));
        // Four points, three of them on a line.
        let mut bad = vec![pts[0], pts[1], pts[2], pts[7]];
        bad[2].image = (bad[0].image + bad[1].image) / 2.0;
        bad[2].floor = truth().map(bad[2].image).unwrap();
        assert_eq!(Homography::fit(&bad), Err(CalibrationError::Degenerate));
        let mut nan = pts.clone();
        nan[4].floor.x = f64::NAN;
        assert_eq!(Homography::fit(&nan), Err(CalibrationError::NotFinite(4)));
    }
}
