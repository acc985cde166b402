//! Calibration files: the points users measure (`u,v,x,y` per line, CSV) and the fitted
//! homography (`CAL.toml`).
//!
//! ```text
//! # u_px, v_px, x_m, y_m   (comments and a header line are allowed)
//! 102.0, 655.5, 0.00, 0.00
//! 1180.2, 648.0, 1.50, 0.00
//! ```
//!
//! ```toml
//! # written by camera_bridge calibrate
//! points = 6
//! rms_m = 0.0012
//! [homography]
//! h = [[0.0021, 0.0003, -0.35], [-0.0001, -0.0024, 1.55], [0.00002, 0.00011, 1.0]]
//! ```
//!
//! Fitted through a lens (`calibrate --lens`), the points' pixels are undistorted first and the
//! homography maps the lens's normalised points; the file then keeps the lens's intrinsics
//! (`lens = [fx, fy, cx, cy]`), and `run` takes it only with the same `--lens`, which also says
//! where the camera is, so that each tag is placed at its own height.

use crate::floor_map::FloorMap;
use crate::homography::{Correspondence, Homography};
use crate::lens::Lens;
use anyhow::{Context, Result, bail};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A fitted calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Correspondences used.
    pub points: usize,
    /// Root-mean-square reprojection error on the floor (m).
    pub rms_m: f64,
    /// Image → floor (pixels, or with `lens` the lens's normalised points).
    pub homography: Homography,
    /// The intrinsics [fx, fy, cx, cy] of the lens the points went through, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lens: Option<[f64; 4]>,
}

/// Reads correspondences; errors name the line.
pub fn read_points(path: &Path) -> Result<Vec<Correspondence>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let nums: Option<Vec<f64>> = fields
            .iter()
            .map(|f| f.parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect();
        match nums {
            Some(n) if n.len() == 4 => out.push(Correspondence {
                image: Vector2::new(n[0], n[1]),
                floor: Vector2::new(n[2], n[3]),
            }),
            // A header line before any data is fine.
            None if out.is_empty()
                && fields.iter().any(|f| f.parse::<f64>().is_err())
                && i == 0 => {}
            _ => bail!(
                "{}:{}: expected four numbers `u, v, x, y`, got `{line}`",
                path.display(),
                i + 1
            ),
        }
    }
    Ok(out)
}

/// `camera_bridge calibrate`: fits the points file (through `lens`, if given), prints every
/// point's reprojection error and the RMS, and writes the calibration file.
pub fn calibrate(points: &Path, out: &Path, lens: Option<&Lens>) -> Result<()> {
    let pts = read_points(points)?;
    let c = Calibration::fit(&pts, lens).with_context(|| format!("{}", points.display()))?;
    let fitted = through(&pts, lens);
    let residuals = c.homography.residuals(&fitted);
    for (i, (p, r)) in pts.iter().zip(&residuals).enumerate() {
        println!(
            "point {:<3} ({:8.1}, {:8.1}) px → ({:7.4}, {:7.4}) m: error {:.2} mm",
            i + 1,
            p.image.x,
            p.image.y,
            p.floor.x,
            p.floor.y,
            r * 1e3
        );
    }
    println!(
        "rms        {:.2} mm over {} points",
        c.rms_m * 1e3,
        pts.len()
    );
    if let Some([x, y, z]) = lens
        .and_then(|l| c.floor_map(Some(l)).ok())
        .and_then(|map| map.camera())
    {
        println!("camera     optical centre {z:.3} m above the floor point ({x:.3}, {y:.3})");
    }
    c.save(out)?;
    println!("wrote      {}", out.display());
    Ok(())
}

/// The points as the homography sees them: pixels, or through `lens` normalised points.
fn through(points: &[Correspondence], lens: Option<&Lens>) -> Vec<Correspondence> {
    points
        .iter()
        .map(|p| Correspondence {
            image: match lens {
                Some(l) => {
                    let [x, y] = l.undistort([p.image.x, p.image.y]);
                    Vector2::new(x, y)
                }
                None => p.image,
            },
            floor: p.floor,
        })
        .collect()
}

fn intrinsics(lens: &Lens) -> [f64; 4] {
    [lens.fx, lens.fy, lens.cx, lens.cy]
}

impl Calibration {
    /// Fits `points` (through `lens`, if given).
    pub fn fit(points: &[Correspondence], lens: Option<&Lens>) -> Result<Calibration> {
        let fitted = through(points, lens);
        let h = Homography::fit(&fitted)?;
        let residuals = h.residuals(&fitted);
        let rms = (residuals.iter().map(|r| r * r).sum::<f64>() / residuals.len() as f64).sqrt();
        Ok(Calibration {
            points: points.len(),
            rms_m: rms,
            homography: h,
            lens: lens.map(intrinsics),
        })
    }

    /// How image points become floor points: flat without a lens; through `lens`, which must
    /// be the one the points were fitted through, with the camera's centre for tags above the
    /// floor.
    pub fn floor_map(&self, lens: Option<&Lens>) -> Result<FloorMap> {
        match (lens, self.lens) {
            (None, None) => Ok(FloorMap::flat(self.homography)),
            (None, Some(_)) => bail!(
                "the calibration was fitted through a lens (its points undistorted): give the same --lens"
            ),
            (Some(_), None) => bail!(
                "the calibration maps pixels: fit it again with `calibrate --lens` to use a lens"
            ),
            (Some(l), Some(k)) => {
                let same = intrinsics(l)
                    .iter()
                    .zip(k)
                    .all(|(a, b)| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0));
                if !same {
                    bail!(
                        "the calibration was fitted through another lens (fx, fy, cx, cy = {k:?}, this one {:?})",
                        intrinsics(l)
                    );
                }
                FloorMap::through(*l, self.homography).ok_or_else(|| {
                    anyhow::anyhow!(
                        "the calibration puts no camera above the floor through this lens: check the points and the lens"
                    )
                })
            }
        }
    }

    /// Reads a calibration file.
    pub fn load(path: &Path) -> Result<Calibration> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.to_string().trim_end()))
    }

    /// Writes it.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = format!(
            "# written by camera_bridge calibrate\n{}",
            toml::to_string(self)?
        );
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    /// A camera 2 m above (0.75, 0.6), looking straight down: (x, y) on the floor appear at
    /// image (right, down).
    fn pixel(lens: &Lens, p: Vector3<f64>) -> [f64; 2] {
        let rot = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        let q = rot * (p - Vector3::new(0.75, 0.6, 2.0));
        lens.project([q.x / q.z, q.y / q.z])
    }

    #[test]
    fn points_fitted_through_a_lens_place_tags_at_their_height_and_need_that_lens() {
        let lens = Lens {
            k1: -0.05,
            ..Lens::ideal(1280, 720, 700.0)
        };
        let points: Vec<Correspondence> = [
            (0.05, 0.05),
            (1.45, 0.05),
            (1.45, 1.2),
            (0.05, 1.2),
            (0.75, 0.1),
            (0.1, 0.7),
        ]
        .iter()
        .map(|&(x, y)| {
            let [u, v] = pixel(&lens, Vector3::new(x, y, 0.0));
            Correspondence {
                image: Vector2::new(u, v),
                floor: Vector2::new(x, y),
            }
        })
        .collect();
        let c = Calibration::fit(&points, Some(&lens)).unwrap();
        assert!(c.rms_m < 1e-9, "{}", c.rms_m);
        // Written and read back, it keeps its lens.
        let dir = std::env::temp_dir().join(format!("cal-lens-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        c.save(&dir.join("cal.toml")).unwrap();
        let c = Calibration::load(&dir.join("cal.toml")).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        let map = c.floor_map(Some(&lens)).unwrap();
        let [x, y, z] = map.camera().unwrap();
        assert!((x - 0.75).abs() < 1e-6 && (y - 0.6).abs() < 1e-6 && (z - 2.0).abs() < 1e-6);
        // A tag 5 cm up, 0.7 m from the point under the camera: on it through the lens; the
        // same points fitted on pixels put it about 2 cm off (parallax and distortion).
        let tag = Vector3::new(1.4, 0.4, 0.05);
        let px = pixel(&lens, tag);
        let got = map.map(px, 0.05).unwrap();
        assert!((got - tag.xy()).norm() < 1e-6, "{got:?}");
        let flat = Calibration::fit(&points, None).unwrap();
        let off = flat.floor_map(None).unwrap().map(px, 0.05).unwrap();
        assert!((off - tag.xy()).norm() > 0.015, "{off:?}");

        // The lens must be the one it was fitted through, and a pixel fit takes none.
        let e = c.floor_map(None).unwrap_err().to_string();
        assert!(e.contains("give the same --lens"), "{e}");
        let other = Lens { fx: 650.0, ..lens };
        let e = c.floor_map(Some(&other)).unwrap_err().to_string();
        assert!(e.contains("another lens"), "{e}");
        let e = flat.floor_map(Some(&lens)).unwrap_err().to_string();
        assert!(e.contains("calibrate --lens"), "{e}");
    }
}
