//! From an image point to the floor, for a tag at its own height.
//!
//! Without a lens model the floor is a homography of the pixels, and every tag is placed as if
//! it lay on the floor. A tag h above the floor, seen by a camera whose optical centre is C
//! (height C_z over the floor point C_xy), shows where its ray meets the floor, at p; the tag
//! itself is on the same ray at height h:
//!
//! ```text
//! q = p + (C_xy − p) · h / C_z
//! ```
//!
//! — an error of h/(C_z − h) × |q − C_xy| if left out: 2.5 cm for a 5 cm tag 1 m from the
//! point under a camera 2 m up. Finding C needs the lens: with the pixels undistorted to
//! normalised points (x, y) = (X/Z, Y/Z), the floor fit H maps them to the floor, and its
//! inverse is [r1 r2 t] up to scale (the first two columns of the camera's rotation and its
//! translation; Zhang 2000). Normalised so that r1 and r2 are unit vectors on average, R made
//! orthonormal (the nearest rotation, by SVD) and t scaled with it, C = −Rᵀ t. An error δ in C
//! moves q by δ · h / C_z only (0.025 δ above): the decomposition of a good floor fit is ample.

use crate::homography::Homography;
use crate::lens::Lens;
use nalgebra::{Matrix3, Vector2, Vector3};

/// Height of a tag on an e-puck's top above the floor (m): the robot's body, about 5 cm.
pub const DEFAULT_TAG_HEIGHT: f64 = 0.05;

/// How image points become floor points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorMap {
    /// The lens: image points are undistorted before `homography`, which then maps normalised
    /// points. `None`: `homography` maps pixels.
    lens: Option<Lens>,
    homography: Homography,
    /// The camera's optical centre over the floor (m), when the lens says where it is.
    camera: Option<Vector3<f64>>,
}

impl FloorMap {
    /// Pixels straight to the floor (every tag as if on the floor).
    pub fn flat(homography: Homography) -> FloorMap {
        FloorMap {
            lens: None,
            homography,
            camera: None,
        }
    }

    /// Through `lens`, `homography` mapping its normalised points: the camera's centre follows,
    /// `None` when the fit does not decompose into a camera above the floor.
    pub fn through(lens: Lens, homography: Homography) -> Option<FloorMap> {
        let camera = camera_centre(&homography)?;
        Some(FloorMap {
            lens: Some(lens),
            homography,
            camera: Some(camera),
        })
    }

    /// The camera's optical centre over the floor (m), if known.
    pub fn camera(&self) -> Option<[f64; 3]> {
        self.camera.map(|c| [c.x, c.y, c.z])
    }

    /// The homography's input for image point `px`.
    fn input(&self, [u, v]: [f64; 2]) -> Vector2<f64> {
        match &self.lens {
            Some(l) => {
                let [x, y] = l.undistort([u, v]);
                Vector2::new(x, y)
            }
            None => Vector2::new(u, v),
        }
    }

    /// The point `height` above the floor that pixel `px` shows (without a known camera, the
    /// floor point).
    pub fn map(&self, px: [f64; 2], height: f64) -> Option<Vector2<f64>> {
        let p = self.homography.map(self.input(px))?;
        Some(match self.camera {
            Some(c) if height != 0.0 => p + (c.xy() - p) * (height / c.z),
            _ => p,
        })
    }

    /// Floor heading of image direction `angle` at `px`, for a map that is a plain homography.
    pub fn map_heading(&self, px: [f64; 2], angle: f64) -> Option<f64> {
        match self.lens {
            None => self
                .homography
                .map_heading(Vector2::new(px[0], px[1]), angle),
            // Through a lens, the direction is followed a pixel along instead.
            Some(_) => {
                let a = self.map(px, 0.0)?;
                let b = self.map([px[0] + angle.cos(), px[1] + angle.sin()], 0.0)?;
                let d = b - a;
                (d.norm() > 0.0).then(|| d.y.atan2(d.x))
            }
        }
    }

    /// Whether image points are undistorted first (and normalised points go to the homography).
    pub fn has_lens(&self) -> bool {
        self.lens.is_some()
    }
}

/// The optical centre of the camera whose normalised image points `h` maps to the floor.
fn camera_centre(h: &Homography) -> Option<Vector3<f64>> {
    let m = Matrix3::from_fn(|i, j| h.h[i][j]);
    let (rot, t) = plane_pose(&m.try_inverse()?)?;
    let c = -rot.transpose() * t;
    // Floor coordinates may be mirrored as the camera sees them (x right, y up from above is a
    // left-handed view from below): the mirror image of the camera through the floor is as
    // good, and its height the same.
    let c = Vector3::new(c.x, c.y, c.z.abs());
    (c.iter().all(|x| x.is_finite()) && c.z > 1e-3).then_some(c)
}

/// The pose of a plane before a camera from `g`, which maps the plane's points (x, y, 1) to
/// normalised image points up to scale: (R, t) with camera point = R (x, y, 0) + t, the plane in
/// front of the camera (positive depth where the optical axis meets it).
pub fn plane_pose(g: &Matrix3<f64>) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let (g1, g2, g3) = (g.column(0), g.column(1), g.column(2));
    let mut scale = 2.0 / (g1.norm() + g2.norm());
    // The plane point on the optical axis is g⁻¹ e₃ (homogeneous); g maps it to e₃ / its w, so
    // its depth has the sign of scale / w.
    let w = (g.try_inverse()? * Vector3::z()).z;
    if scale / w < 0.0 {
        scale = -scale;
    }
    if !scale.is_finite() {
        return None;
    }
    let (r1, r2) = (g1 * scale, g2 * scale);
    let r = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    // The nearest rotation: U Vᵀ of the SVD (its determinant is +1 since r3 = r1 × r2).
    let svd = r.svd(true, true);
    let rot = svd.u? * svd.v_t?;
    Some((rot, g3 * scale))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::homography::Correspondence;

    /// A camera `height` over (0.75, 0.6), tilted `tilt` about the floor's x axis, looking down.
    fn camera(tilt: f64, height: f64) -> (Matrix3<f64>, Vector3<f64>) {
        let (s, c) = tilt.sin_cos();
        let right = Vector3::new(1.0, 0.0, 0.0);
        let down = Vector3::new(0.0, -c, -s);
        let axis = Vector3::new(0.0, s, -c);
        let rot = Matrix3::from_rows(&[right.transpose(), down.transpose(), axis.transpose()]);
        let centre = Vector3::new(0.75, 0.6, 0.0) - axis * (height / c);
        (rot, centre)
    }

    fn image_of(
        lens: &Lens,
        (rot, centre): &(Matrix3<f64>, Vector3<f64>),
        p: Vector3<f64>,
    ) -> [f64; 2] {
        let q = rot * (p - centre);
        lens.project([q.x / q.z, q.y / q.z])
    }

    #[test]
    fn a_tag_above_the_floor_lands_where_it_is_and_the_camera_is_found() {
        let lens = Lens {
            k1: -0.05,
            p2: 0.0004,
            ..Lens::ideal(1280, 720, 700.0)
        };
        for tilt in [0.0f64, 0.25, -0.4] {
            let cam = camera(tilt, 2.0);
            // Floor tags: six points on the floor, undistorted and fitted.
            let floor = [
                (0.05, 0.05),
                (1.45, 0.05),
                (1.45, 1.2),
                (0.05, 1.2),
                (0.05, 0.5),
                (1.45, 0.75),
            ];
            let pts: Vec<Correspondence> = floor
                .iter()
                .map(|&(x, y)| {
                    let [u, v] = lens.undistort(image_of(&lens, &cam, Vector3::new(x, y, 0.0)));
                    Correspondence {
                        image: Vector2::new(u, v),
                        floor: Vector2::new(x, y),
                    }
                })
                .collect();
            let map = FloorMap::through(lens, Homography::fit(&pts).unwrap()).unwrap();
            let c = map.camera().unwrap();
            assert!(
                (Vector3::from(c) - cam.1).norm() < 1e-6,
                "tilt {tilt}: {c:?} against {:?}",
                cam.1
            );
            // Tags 5 cm up, everywhere on the floor: the flat map is centimetres off, this one
            // on them.
            let flat = FloorMap::flat(Homography::fit(&pts).unwrap());
            let mut worst_flat: f64 = 0.0;
            for i in 0..=6 {
                for j in 0..=5 {
                    let q = Vector3::new(0.1 + 0.2 * i as f64, 0.1 + 0.2 * j as f64, 0.05);
                    let px = image_of(&lens, &cam, q);
                    let got = map.map(px, 0.05).unwrap();
                    assert!((got - q.xy()).norm() < 1e-6, "{q:?}: {got:?}");
                    let f = flat.map(lens.undistort(px), 0.05).unwrap();
                    worst_flat = worst_flat.max((f - q.xy()).norm());
                }
            }
            assert!(worst_flat > 0.015, "{worst_flat}");
        }
    }

    #[test]
    fn mirrored_floor_coordinates_find_the_same_camera() {
        let lens = Lens::ideal(640, 480, 500.0);
        let cam = camera(0.2, 1.8);
        // The floor's y measured the other way: (x, y) listed as (x, −y).
        let pts: Vec<Correspondence> = [(0.1, 0.1), (1.4, 0.1), (1.4, 1.1), (0.1, 1.1)]
            .iter()
            .map(|&(x, y)| {
                let [u, v] = lens.undistort(image_of(&lens, &cam, Vector3::new(x, y, 0.0)));
                Correspondence {
                    image: Vector2::new(u, v),
                    floor: Vector2::new(x, -y),
                }
            })
            .collect();
        let map = FloorMap::through(lens, Homography::fit(&pts).unwrap()).unwrap();
        let c = map.camera().unwrap();
        let want = Vector3::new(cam.1.x, -cam.1.y, cam.1.z);
        assert!(
            (Vector3::from(c) - want).norm() < 1e-6,
            "{c:?} against {want:?}"
        );
    }
}
