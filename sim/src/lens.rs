//! The rendered camera's geometry: a pinhole camera above the floor, its optical axis through
//! the floor's centre, tilted about the image's horizontal axis (0: looking straight down,
//! positive: set back toward −y and looking toward +y), with optional radial distortion
//! (x_d = x (1 + k1 r²) in normalised coordinates). Image columns run with floor +x and rows
//! against floor +y when the tilt is 0, as an overhead camera mounted square to the room sees.

use nalgebra::{Matrix3, Vector3};

/// A camera looking at the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lens {
    /// Image columns.
    pub width: usize,
    /// Image rows.
    pub height: usize,
    /// Focal length (px).
    pub focal_px: f64,
    /// Radial distortion coefficient k1 (0: none).
    pub k1: f64,
    /// Rows of R: camera axes (right, down, optical) in floor coordinates.
    rotation: Matrix3<f64>,
    /// Optical centre in floor coordinates (m; z up).
    centre: Vector3<f64>,
}

impl Lens {
    /// A camera `height_m` above the floor point `aim` (where its axis meets the floor),
    /// tilted by `tilt` (rad), with focal length `focal_px`.
    pub fn new(
        width: usize,
        height: usize,
        focal_px: f64,
        height_m: f64,
        tilt: f64,
        k1: f64,
        aim: [f64; 2],
    ) -> Lens {
        let (s, c) = tilt.sin_cos();
        let right = Vector3::new(1.0, 0.0, 0.0);
        let down = Vector3::new(0.0, -c, -s);
        let axis = Vector3::new(0.0, s, -c);
        let rotation = Matrix3::from_rows(&[right.transpose(), down.transpose(), axis.transpose()]);
        // The axis meets the floor at `aim` after height_m / cos(tilt) along it.
        let centre = Vector3::new(aim[0], aim[1], 0.0) - axis * (height_m / c);
        Lens {
            width,
            height,
            focal_px,
            k1,
            rotation,
            centre,
        }
    }

    /// A camera at `eye` (m, z up) looking at `target`, turned by `roll` (rad) about its axis,
    /// with focal length `focal_px` and distortion `k1`: any view of the floor, e.g. of a
    /// calibration board lying on it.
    pub fn looking_at(
        width: usize,
        height: usize,
        focal_px: f64,
        k1: f64,
        eye: [f64; 3],
        target: [f64; 3],
        roll: f64,
    ) -> Lens {
        let centre = Vector3::from(eye);
        let axis = (Vector3::from(target) - centre).normalize();
        // Image right: horizontal where possible (a camera looking straight down takes +x).
        let side = axis.cross(&Vector3::z());
        let right0 = if side.norm() > 1e-9 {
            side.normalize()
        } else {
            Vector3::x()
        };
        let down0 = axis.cross(&right0);
        let (s, c) = roll.sin_cos();
        let right = right0 * c + down0 * s;
        let down = axis.cross(&right);
        Lens {
            width,
            height,
            focal_px,
            k1,
            rotation: Matrix3::from_rows(&[right.transpose(), down.transpose(), axis.transpose()]),
            centre,
        }
    }

    /// The camera that sees the floor rectangle `[x0, y0, x1, y1]` with `margin` (a fraction of
    /// the frame) to spare: the focal length is the largest that keeps all four corners in.
    pub fn framing(
        width: usize,
        height: usize,
        floor: [f64; 4],
        height_m: f64,
        tilt: f64,
        k1: f64,
        margin: f64,
    ) -> Lens {
        let aim = [(floor[0] + floor[2]) / 2.0, (floor[1] + floor[3]) / 2.0];
        let unit = Lens::new(width, height, 1.0, height_m, tilt, 0.0, aim);
        let (mut mx, mut my) = (1e-9f64, 1e-9f64);
        for (x, y) in [
            (floor[0], floor[1]),
            (floor[2], floor[1]),
            (floor[2], floor[3]),
            (floor[0], floor[3]),
        ] {
            if let Some([xn, yn]) = unit.normalised([x, y]) {
                let d = 1.0 + k1 * (xn * xn + yn * yn);
                mx = mx.max((xn * d).abs());
                my = my.max((yn * d).abs());
            }
        }
        let focal = (width as f64 / 2.0 / mx).min(height as f64 / 2.0 / my) * (1.0 - margin);
        Lens::new(width, height, focal, height_m, tilt, k1, aim)
    }

    fn normalised(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        self.normalised_at(p, 0.0)
    }

    fn normalised_at(&self, p: [f64; 2], z: f64) -> Option<[f64; 2]> {
        let q = self.rotation * (Vector3::new(p[0], p[1], z) - self.centre);
        (q.z > 1e-9).then(|| [q.x / q.z, q.y / q.z])
    }

    /// The pixel (column, row; the centre of the top-left pixel is (0, 0)) that shows floor
    /// point `p`; `None` behind the camera.
    pub fn project(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        self.project_at(p, 0.0)
    }

    /// The pixel that shows point `p` at height `z` above the floor.
    pub fn project_at(&self, p: [f64; 2], z: f64) -> Option<[f64; 2]> {
        let [x, y] = self.normalised_at(p, z)?;
        let d = 1.0 + self.k1 * (x * x + y * y);
        Some([
            self.focal_px * x * d + (self.width as f64 - 1.0) / 2.0,
            self.focal_px * y * d + (self.height as f64 - 1.0) / 2.0,
        ])
    }

    /// The floor point that pixel (u, v) shows; `None` above the horizon.
    pub fn unproject(&self, u: f64, v: f64) -> Option<[f64; 2]> {
        self.unproject_at(u, v, 0.0)
    }

    /// Where the ray of pixel (u, v) meets the plane at height `z`; `None` if it does not.
    pub fn unproject_at(&self, u: f64, v: f64, z: f64) -> Option<[f64; 2]> {
        self.meets(&self.ray(u, v)?, z)
    }

    /// The direction (floor coordinates, pointing down) of the ray pixel (u, v) shows; `None`
    /// above the horizon.
    pub fn ray(&self, u: f64, v: f64) -> Option<Vector3<f64>> {
        let xd = (u - (self.width as f64 - 1.0) / 2.0) / self.focal_px;
        let yd = (v - (self.height as f64 - 1.0) / 2.0) / self.focal_px;
        // Undistort: the radius r with r (1 + k1 r²) = r_d, by Newton's method from r_d (a few
        // steps to 1e-12 for a real lens; the renderer does this for every sample).
        let (mut x, mut y) = (xd, yd);
        let rd = (xd * xd + yd * yd).sqrt();
        if self.k1 != 0.0 && rd > 0.0 {
            let mut r = rd;
            for _ in 0..8 {
                let step = (r + self.k1 * r * r * r - rd) / (1.0 + 3.0 * self.k1 * r * r);
                r -= step;
                if step.abs() < 1e-13 {
                    break;
                }
            }
            (x, y) = (xd * r / rd, yd * r / rd);
        }
        let ray = self.rotation.transpose() * Vector3::new(x, y, 1.0);
        (ray.z < -1e-9).then_some(ray)
    }

    /// Where `ray` (from `ray`) meets the plane at height `z`.
    pub fn meets(&self, ray: &Vector3<f64>, z: f64) -> Option<[f64; 2]> {
        let t = (z - self.centre.z) / ray.z;
        (t > 0.0).then(|| [self.centre.x + t * ray.x, self.centre.y + t * ray.y])
    }

    /// The camera's optical centre (m, z up).
    pub fn centre(&self) -> [f64; 3] {
        [self.centre.x, self.centre.y, self.centre.z]
    }

    /// The lens as `camera_bridge` reads it (`--lens`): what a lens calibration of this camera
    /// would find. Its distortion is radial k1 in the same normalised coordinates.
    pub fn intrinsics(&self) -> camera_bridge::lens::Lens {
        camera_bridge::lens::Lens {
            k1: self.k1,
            ..camera_bridge::lens::Lens::ideal(self.width as u32, self.height as u32, self.focal_px)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_and_unprojection_are_inverse_and_framing_keeps_the_floor_in() {
        for (tilt, k1) in [(0.0, 0.0), (0.3, 0.0), (0.2, -0.05)] {
            let lens = Lens::framing(640, 480, [0.0, 0.0, 1.5, 1.25], 2.0, tilt, k1, 0.05);
            for p in [[0.0, 0.0], [1.5, 1.25], [0.3, 0.9], [0.75, 0.625]] {
                let px = lens.project(p).unwrap();
                assert!(px[0] >= 0.0 && px[0] <= 639.0 && px[1] >= 0.0 && px[1] <= 479.0);
                let back = lens.unproject(px[0], px[1]).unwrap();
                assert!((back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9);
            }
            // Straight down: the floor's centre is the image's, +x is right, +y is up.
            if tilt == 0.0 {
                let c = lens.project([0.75, 0.625]).unwrap();
                assert!((c[0] - 319.5).abs() < 1e-9 && (c[1] - 239.5).abs() < 1e-9);
                let r = lens.project([0.85, 0.725]).unwrap();
                assert!(r[0] > c[0] && r[1] < c[1]);
            }
        }
    }
}
