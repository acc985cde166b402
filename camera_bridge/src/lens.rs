//! The camera's lens: intrinsics and distortion in OpenCV's pinhole model, so that a lens
//! calibrated with OpenCV's `calibrateCamera` or ROS's `camera_calibration` is written down as
//! it comes out (`fx fy cx cy`, `k1 k2 p1 p2 k3`). A pixel (u, v) — the centre of the top-left
//! pixel is (0, 0), as in OpenCV — shows the normalised point (x, y) = (X/Z, Y/Z) of the camera
//! frame through
//!
//! ```text
//! r² = x² + y²,  radial = 1 + k1 r² + k2 r⁴ + k3 r⁶
//! x_d = x radial + 2 p1 x y + p2 (r² + 2 x²)
//! y_d = y radial + p1 (r² + 2 y²) + 2 p2 x y
//! u = fx x_d + cx,  v = fy y_d + cy
//! ```
//!
//! Detected corners are undistorted back to (x, y) before anything is fitted: straight lines are
//! straight there, so the floor is a homography of them and the tags' diagonals cross at their
//! centres.
//!
//! ```toml
//! # the lens file (`capture --lens FILE`)
//! width = 1280
//! height = 720
//! fx = 1012.4
//! fy = 1011.9
//! cx = 639.1
//! cy = 361.7
//! k1 = -0.051      # k2, k3, p1, p2: 0 when left out
//! ```

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Intrinsics and distortion of one camera at one resolution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lens {
    /// Image columns the lens was calibrated at.
    pub width: u32,
    /// Image rows.
    pub height: u32,
    /// Focal length along columns (px).
    pub fx: f64,
    /// Focal length along rows (px).
    pub fy: f64,
    /// Principal point column (px).
    pub cx: f64,
    /// Principal point row (px).
    pub cy: f64,
    /// Radial distortion, r² term.
    #[serde(default)]
    pub k1: f64,
    /// Radial distortion, r⁴ term.
    #[serde(default)]
    pub k2: f64,
    /// Radial distortion, r⁶ term.
    #[serde(default)]
    pub k3: f64,
    /// Tangential distortion.
    #[serde(default)]
    pub p1: f64,
    /// Tangential distortion.
    #[serde(default)]
    pub p2: f64,
}

impl Lens {
    /// A lens without distortion, its principal point at the image's centre.
    pub fn ideal(width: u32, height: u32, focal_px: f64) -> Lens {
        Lens {
            width,
            height,
            fx: focal_px,
            fy: focal_px,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            k1: 0.0,
            k2: 0.0,
            k3: 0.0,
            p1: 0.0,
            p2: 0.0,
        }
    }

    /// What is wrong with it, if anything.
    pub fn check(&self) -> Result<(), String> {
        let all = [
            self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.k3, self.p1, self.p2,
        ];
        if all.iter().any(|x| !x.is_finite()) {
            return Err("every number must be finite".into());
        }
        if self.width == 0 || self.height == 0 {
            return Err("width and height must be positive".into());
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(format!(
                "fx = {} and fy = {} must be positive (px)",
                self.fx, self.fy
            ));
        }
        let (w, h) = (self.width as f64, self.height as f64);
        if !(0.0..w).contains(&self.cx) || !(0.0..h).contains(&self.cy) {
            return Err(format!(
                "the principal point ({}, {}) is outside the {}×{} image",
                self.cx, self.cy, self.width, self.height
            ));
        }
        // Undistortion must be one-to-one over the image: the distorted radius has to grow with
        // the radius out to the image's corners (a sign error in k1 of a wide lens breaks it).
        let corner =
            ((w.max(self.cx) / self.fx).powi(2) + (h.max(self.cy) / self.fy).powi(2)).sqrt() * 1.2;
        let mut last = 0.0;
        for i in 1..=200 {
            let r = corner * i as f64 / 200.0;
            let d = r * self.radial(r * r);
            if d <= last {
                return Err(format!(
                    "the distortion folds the image over at radius {r:.2} (k1 = {}, k2 = {}, k3 = {}): not a lens",
                    self.k1, self.k2, self.k3
                ));
            }
            last = d;
        }
        Ok(())
    }

    fn radial(&self, r2: f64) -> f64 {
        1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
    }

    fn distort(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        let r2 = x * x + y * y;
        let radial = self.radial(r2);
        [
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        ]
    }

    /// The pixel that shows normalised point (x, y).
    pub fn project(&self, p: [f64; 2]) -> [f64; 2] {
        let [xd, yd] = self.distort(p);
        [self.fx * xd + self.cx, self.fy * yd + self.cy]
    }

    /// The normalised point pixel (u, v) shows: the distortion inverted by Newton's method
    /// (a few steps from the distorted point itself reach 1e-12 for any real lens).
    pub fn undistort(&self, [u, v]: [f64; 2]) -> [f64; 2] {
        let target = [(u - self.cx) / self.fx, (v - self.cy) / self.fy];
        let mut p = target;
        for _ in 0..20 {
            let d = self.distort(p);
            let e = [d[0] - target[0], d[1] - target[1]];
            if e[0].abs() < 1e-14 && e[1].abs() < 1e-14 {
                break;
            }
            // The Jacobian by central differences: the model is a polynomial, smooth enough.
            let h = 1e-7;
            let dx0 = self.distort([p[0] + h, p[1]]);
            let dx1 = self.distort([p[0] - h, p[1]]);
            let dy0 = self.distort([p[0], p[1] + h]);
            let dy1 = self.distort([p[0], p[1] - h]);
            let j = [
                [(dx0[0] - dx1[0]) / (2.0 * h), (dy0[0] - dy1[0]) / (2.0 * h)],
                [(dx0[1] - dx1[1]) / (2.0 * h), (dy0[1] - dy1[1]) / (2.0 * h)],
            ];
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            if det.abs() < 1e-12 {
                break;
            }
            p[0] -= (j[1][1] * e[0] - j[0][1] * e[1]) / det;
            p[1] -= (j[0][0] * e[1] - j[1][0] * e[0]) / det;
        }
        p
    }

    /// Reads a lens file; errors name the file and what is wrong.
    pub fn load(path: &Path) -> Result<Lens> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let lens: Lens = toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.to_string().trim_end()))?;
        if let Err(e) = lens.check() {
            bail!("{}: {e}", path.display());
        }
        Ok(lens)
    }

    /// Writes it.
    pub fn save(&self, path: &Path, comment: &str) -> Result<()> {
        let text = format!("# {comment}\n{}", toml::to_string(self)?);
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn wide() -> Lens {
        Lens {
            k1: -0.12,
            k2: 0.03,
            p1: 0.001,
            p2: -0.0007,
            ..Lens::ideal(1280, 720, 900.0)
        }
    }

    #[test]
    fn undistortion_inverts_the_model_over_the_whole_image() {
        let lens = wide();
        lens.check().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..500 {
            let px = [rng.random_range(0.0..1280.0), rng.random_range(0.0..720.0)];
            let back = lens.project(lens.undistort(px));
            assert!(
                (back[0] - px[0]).abs() < 1e-6 && (back[1] - px[1]).abs() < 1e-6,
                "{px:?} → {back:?}"
            );
        }
        // No distortion: the plain pinhole.
        let ideal = Lens::ideal(640, 480, 500.0);
        assert_eq!(ideal.undistort([319.5 + 50.0, 239.5]), [0.1, 0.0]);
    }

    #[test]
    fn lens_files_round_trip_and_bad_ones_are_refused() {
        let dir = std::env::temp_dir().join(format!("lens-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("lens.toml");
        wide().save(&path, "test").unwrap();
        assert_eq!(Lens::load(&path).unwrap(), wide());
        // Only the pinhole numbers: the distortion defaults to none.
        std::fs::write(
            &path,
            "width = 640\nheight = 480\nfx = 500\nfy = 500\ncx = 320\ncy = 240\n",
        )
        .unwrap();
        assert_eq!(Lens::load(&path).unwrap().k1, 0.0);
        for (text, says) in [
            (
                "width = 640\nheight = 480\nfx = 500\nfy = 500\ncx = 320\n",
                "cy",
            ),
            (
                "width = 640\nheight = 480\nfx = -5\nfy = 500\ncx = 320\ncy = 240\n",
                "positive",
            ),
            (
                "width = 640\nheight = 480\nfx = 500\nfy = 500\ncx = 900\ncy = 240\n",
                "outside",
            ),
            (
                "width = 640\nheight = 480\nfx = 500\nfy = 500\ncx = 320\ncy = 240\nk1 = -2.0\n",
                "folds",
            ),
            (
                "width = 640\nheight = 480\nfx = 500\nfy = 500\ncx = 320\ncy = 240\nk9 = 1\n",
                "k9",
            ),
        ] {
            std::fs::write(&path, text).unwrap();
            let e = format!("{:#}", Lens::load(&path).unwrap_err());
            assert!(e.contains(says) && e.contains("lens.toml"), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
