//! The rendered overhead camera: grayscale frames of the floor as a camera would see it, with
//! every robot's tag at its true pose and the fixed floor tags, through `Lens`. What makes it a
//! camera rather than a plot: each pixel integrates 4 × 4 samples of the scene (edges fall
//! between pixels as they do on a sensor), the lens blurs (Gaussian, σ in px), the lighting is
//! uneven (a linear gradient across the image and vignetting toward its corners), a robot that
//! moves during the exposure is smeared along its path (its pose sampled over the exposure),
//! and the sensor adds noise (approximately Gaussian, σ in grey levels, seeded).
//!
//! The floor, its tags and the lighting do not change, so they are drawn and blurred once; a
//! frame redraws and reblurs only the neighbourhood of each robot, then adds noise everywhere.

use super::lens::Lens;
use camera_bridge::tags::{Family, Pattern, pattern};

/// Reflectances (0 black, 1 white).
const FLOOR: f32 = 0.62;
const WHITE: f32 = 0.92;
const BLACK: f32 = 0.06;
const BODY: f32 = 0.22;
/// Samples per pixel side.
const SUPERSAMPLE: usize = 4;

/// What the camera sees and how.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The camera.
    pub lens: Lens,
    /// Tag family of every tag.
    pub family: Family,
    /// Fixed floor tags: id, centre (m), size of the black square (m), where its top edge
    /// faces (rad from +x).
    pub floor_tags: Vec<(u32, [f64; 2], f64, f64)>,
    /// Size of a robot tag's black square (m).
    pub robot_tag: f64,
    /// Height of the robots' tops, where their tags are, above the floor (m).
    pub tag_height: f64,
    /// Radius of a robot's body (m), drawn dark around its tag.
    pub body_radius: f64,
    /// Lens blur σ (px).
    pub blur_px: f64,
    /// Sensor noise σ (grey levels).
    pub noise: f64,
    /// Brightness change from the image's left edge to its right (fraction).
    pub gradient: f64,
    /// Brightness lost in the image's corners (fraction).
    pub vignetting: f64,
    /// Exposure time (s): motion blur.
    pub exposure: f64,
    /// Full-white level (grey levels).
    pub gain: f64,
    /// Noise seed.
    pub seed: u64,
}

/// One robot as the camera sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Its tag id.
    pub tag: u32,
    /// Pose at the middle of the exposure (x, y m; θ rad).
    pub pose: [f64; 3],
    /// Forward speed (m/s).
    pub v: f64,
    /// Turn rate (rad/s).
    pub omega: f64,
}

struct Tag {
    centre: [f64; 2],
    /// Sine and cosine of its heading (the top edge's direction), computed once: `at` runs for
    /// every sample of every pixel near it.
    sin_cos: (f64, f64),
    size: f64,
    pattern: Pattern,
}

impl Tag {
    fn new(centre: [f64; 2], theta: f64, size: f64, pattern: Pattern) -> Tag {
        Tag {
            centre,
            sin_cos: theta.sin_cos(),
            size,
            pattern,
        }
    }

    /// Reflectance at floor point p, if p is on the tag (quiet zone included).
    fn at(&self, p: [f64; 2]) -> Option<f32> {
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        let (s, c) = self.sin_cos;
        // Tag axes on the floor: up (its top edge) along θ, right (its columns) at θ − 90°.
        let up = dx * c + dy * s;
        let right = dx * s - dy * c;
        let cell = self.size / self.pattern.border_cells as f64;
        let half = cell * self.pattern.cells as f64 / 2.0;
        if up.abs() >= half || right.abs() >= half {
            return None;
        }
        let col = ((right + half) / cell) as usize;
        let row = ((half - up) / cell) as usize;
        let n = self.pattern.cells;
        Some(if self.pattern.black[row.min(n - 1) * n + col.min(n - 1)] {
            BLACK
        } else {
            WHITE
        })
    }

    fn reach(&self) -> f64 {
        self.size / self.pattern.border_cells as f64 * self.pattern.cells as f64 * 0.75
    }
}

/// The renderer: the scene and its precomputed static parts.
pub struct Renderer {
    scene: Scene,
    /// Unblurred and blurred static image (reflectance × lighting, 0..1).
    sharp: Vec<f32>,
    blurred: Vec<f32>,
    lighting: Vec<f32>,
    floor_tags: Vec<Tag>,
    patterns: Vec<(u32, Pattern)>,
    kernel: Vec<f32>,
    rng: u64,
    scratch: Vec<f32>,
    composite: Vec<f32>,
}

fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 {
        return vec![1.0];
    }
    let r = (3.0 * sigma).ceil() as i32;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = k.iter().sum();
    k.iter().map(|x| (x / sum) as f32).collect()
}

/// Separable Gaussian blur of `src` into `dst` (both `w × h`) over the rectangle
/// `[u0, v0, u1, v1)`, reading beyond it up to the kernel's reach (clamped at the image's edges).
fn blur(
    kernel: &[f32],
    scratch: &mut Vec<f32>,
    (w, h): (usize, usize),
    src: &[f32],
    dst: &mut [f32],
    [u0, v0, u1, v1]: [usize; 4],
) {
    let r = (kernel.len() / 2) as isize;
    let (ev0, ev1) = (
        (v0 as isize - r).max(0) as usize,
        ((v1 as isize + r) as usize).min(h),
    );
    let rw = u1 - u0;
    scratch.clear();
    scratch.resize(rw * (ev1 - ev0), 0.0);
    for v in ev0..ev1 {
        for u in u0..u1 {
            let mut s = 0.0;
            for (k, c) in kernel.iter().enumerate() {
                let x = (u as isize + k as isize - r).clamp(0, w as isize - 1) as usize;
                s += c * src[v * w + x];
            }
            scratch[(v - ev0) * rw + (u - u0)] = s;
        }
    }
    for v in v0..v1 {
        for u in u0..u1 {
            let mut s = 0.0;
            for (k, c) in kernel.iter().enumerate() {
                let y =
                    (v as isize + k as isize - r).clamp(ev0 as isize, ev1 as isize - 1) as usize;
                s += c * scratch[(y - ev0) * rw + (u - u0)];
            }
            dst[v * w + u] = s;
        }
    }
}

impl Renderer {
    /// Prepares the scene (draws the static floor once).
    pub fn new(scene: Scene) -> Result<Renderer, String> {
        let (w, h) = (scene.lens.width, scene.lens.height);
        let floor_tags = scene
            .floor_tags
            .iter()
            .map(|&(id, centre, size, heading)| {
                Ok(Tag::new(
                    centre,
                    heading,
                    size,
                    pattern(scene.family, id).ok_or_else(|| {
                        format!("floor tag {id} is not a tag of {:?}", scene.family)
                    })?,
                ))
            })
            .collect::<Result<Vec<_>, String>>()?;
        let mut lighting = vec![0f32; w * h];
        let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let r2max = cx * cx + cy * cy;
        for v in 0..h {
            for u in 0..w {
                let g = 1.0 + scene.gradient * (u as f64 / (w as f64 - 1.0).max(1.0) - 0.5);
                let r2 = ((u as f64 - cx).powi(2) + (v as f64 - cy).powi(2)) / r2max;
                lighting[v * w + u] = (g * (1.0 - scene.vignetting * r2)) as f32;
            }
        }
        let kernel = gaussian_kernel(scene.blur_px);
        let mut r = Renderer {
            rng: scene.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1,
            sharp: vec![0.0; w * h],
            blurred: vec![0.0; w * h],
            lighting,
            floor_tags,
            patterns: Vec::new(),
            kernel,
            scratch: Vec::new(),
            composite: Vec::new(),
            scene,
        };
        r.draw_region(&[], [0, 0, w, h]);
        blur(
            &r.kernel,
            &mut r.scratch,
            (w, h),
            &r.sharp,
            &mut r.blurred,
            [0, 0, w, h],
        );
        Ok(r)
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    fn static_at(&self, p: [f64; 2]) -> f32 {
        self.floor_tags
            .iter()
            .find_map(|t| t.at(p))
            .unwrap_or(FLOOR)
    }

    /// Draws reflectance × lighting into `sharp` over the pixel rectangle, with `robots`
    /// (each given as its sub-exposure tags).
    fn draw_region(&mut self, robots: &[Vec<Tag>], [u0, v0, u1, v1]: [usize; 4]) {
        let w = self.scene.lens.width;
        let n = SUPERSAMPLE;
        for v in v0..v1 {
            for u in u0..u1 {
                let mut sum = 0.0f32;
                for j in 0..n {
                    for i in 0..n {
                        let su = u as f64 + (i as f64 + 0.5) / n as f64 - 0.5;
                        let sv = v as f64 + (j as f64 + 0.5) / n as f64 - 0.5;
                        let lens = &self.scene.lens;
                        let Some(ray) = lens.ray(su, sv) else {
                            continue;
                        };
                        let Some(p) = lens.meets(&ray, 0.0) else {
                            continue;
                        };
                        let top = if robots.is_empty() {
                            p
                        } else {
                            match lens.meets(&ray, self.scene.tag_height) {
                                Some(q) => q,
                                None => continue,
                            }
                        };
                        sum += self.reflectance(robots, p, top);
                    }
                }
                self.sharp[v * w + u] = sum / (n * n) as f32 * self.lighting[v * w + u];
            }
        }
    }

    /// What the sample whose ray meets the floor at `p` and the robots' top plane at `top`
    /// shows: a robot's top (its tag, or its dark body round it), a robot's side (the ray
    /// passes through its body on the way down: it ends on the footprint), or the floor.
    fn reflectance(&self, robots: &[Vec<Tag>], p: [f64; 2], top: [f64; 2]) -> f32 {
        let r2 = self.scene.body_radius * self.scene.body_radius;
        let mut on_robot = false;
        let mut total = 0.0f32;
        // The floor under the sample, looked up once: a moving robot's sub-exposure poses that
        // miss the sample all show it.
        let mut floor: Option<f32> = None;
        for poses in robots {
            let mut acc = 0.0f32;
            let mut hit = false;
            for t in poses {
                let d2 = |q: [f64; 2]| (q[0] - t.centre[0]).powi(2) + (q[1] - t.centre[1]).powi(2);
                let here = match t.at(top) {
                    Some(x) => Some(x),
                    None if d2(top) <= r2 || d2(p) <= r2 => Some(BODY),
                    None => None,
                };
                if let Some(x) = here {
                    acc += x;
                    hit = true;
                } else {
                    acc += *floor.get_or_insert_with(|| self.static_at(p));
                }
            }
            if hit {
                on_robot = true;
                total = acc / poses.len() as f32;
                break;
            }
        }
        if on_robot {
            total
        } else {
            floor.unwrap_or_else(|| self.static_at(p))
        }
    }

    fn pattern(&mut self, id: u32) -> Option<Pattern> {
        if let Some((_, p)) = self.patterns.iter().find(|(k, _)| *k == id) {
            return Some(p.clone());
        }
        let p = pattern(self.scene.family, id)?;
        self.patterns.push((id, p.clone()));
        Some(p)
    }

    /// Renders one frame of `bodies` into `out` (width × height grey levels).
    pub fn render(&mut self, bodies: &[Body], out: &mut [u8]) {
        let (w, h) = (self.scene.lens.width, self.scene.lens.height);
        let mut frame = std::mem::take(&mut self.composite);
        frame.clear();
        frame.extend_from_slice(&self.blurred);
        let reach_px = self.kernel.len() / 2 + 2;
        // Robots whose regions overlap are drawn together, so neither erases the other.
        let mut regions: Vec<([usize; 4], Vec<Vec<Tag>>)> = Vec::new();
        for b in bodies {
            let Some(p) = self.pattern(b.tag) else {
                continue;
            };
            // Sub-exposure poses: enough that the smear's steps are under half a pixel.
            let travel = b.v.abs() * self.scene.exposure
                + b.omega.abs() * self.scene.exposure * self.scene.body_radius;
            let px = self.metres_per_pixel(b.pose);
            let k = ((travel / (0.5 * px)).ceil() as usize).clamp(1, 12);
            let poses: Vec<Tag> = (0..k)
                .map(|i| {
                    let tau = if k == 1 {
                        0.0
                    } else {
                        self.scene.exposure * (i as f64 / (k - 1) as f64 - 0.5)
                    };
                    let theta = b.pose[2] + b.omega * tau;
                    let mid = b.pose[2] + b.omega * tau / 2.0;
                    Tag::new(
                        [
                            b.pose[0] + b.v * tau * mid.cos(),
                            b.pose[1] + b.v * tau * mid.sin(),
                        ],
                        theta,
                        self.scene.robot_tag,
                        p.clone(),
                    )
                })
                .collect();
            let reach = poses[0].reach().max(self.scene.body_radius) + travel;
            let mut bbox = [usize::MAX, usize::MAX, 0, 0];
            for (dx, dy, z) in [
                (-1.0, -1.0, 0.0),
                (1.0, -1.0, 0.0),
                (1.0, 1.0, 0.0),
                (-1.0, 1.0, 0.0),
                (-1.0, -1.0, self.scene.tag_height),
                (1.0, -1.0, self.scene.tag_height),
                (1.0, 1.0, self.scene.tag_height),
                (-1.0, 1.0, self.scene.tag_height),
            ] {
                if let Some([u, v]) = self
                    .scene
                    .lens
                    .project_at([b.pose[0] + dx * reach, b.pose[1] + dy * reach], z)
                {
                    bbox[0] = bbox[0].min((u.floor() as isize - reach_px as isize).max(0) as usize);
                    bbox[1] = bbox[1].min((v.floor() as isize - reach_px as isize).max(0) as usize);
                    bbox[2] = bbox[2].max(((u.ceil() as usize) + reach_px).min(w));
                    bbox[3] = bbox[3].max(((v.ceil() as usize) + reach_px).min(h));
                }
            }
            if bbox[0] >= bbox[2] || bbox[1] >= bbox[3] {
                continue;
            }
            match regions
                .iter_mut()
                .find(|(r, _)| r[0] < bbox[2] && bbox[0] < r[2] && r[1] < bbox[3] && bbox[1] < r[3])
            {
                Some((r, tags)) => {
                    *r = [
                        r[0].min(bbox[0]),
                        r[1].min(bbox[1]),
                        r[2].max(bbox[2]),
                        r[3].max(bbox[3]),
                    ];
                    tags.push(poses);
                }
                None => regions.push((bbox, vec![poses])),
            }
        }
        let r = self.kernel.len() / 2;
        for (rect, robots) in &regions {
            // Draw over the region plus the kernel's reach, blur the region itself into the
            // frame, then put the static image back for the next frame.
            let [u0, v0, u1, v1] = *rect;
            let ext = [
                u0.saturating_sub(r),
                v0.saturating_sub(r),
                (u1 + r).min(w),
                (v1 + r).min(h),
            ];
            let n = ext[2] - ext[0];
            let saved: Vec<f32> = (ext[1]..ext[3])
                .flat_map(|v| self.sharp[v * w + ext[0]..v * w + ext[2]].iter().copied())
                .collect();
            self.draw_region(robots, ext);
            blur(
                &self.kernel,
                &mut self.scratch,
                (w, h),
                &self.sharp,
                &mut frame,
                *rect,
            );
            for (row, v) in (ext[1]..ext[3]).enumerate() {
                self.sharp[v * w + ext[0]..v * w + ext[2]]
                    .copy_from_slice(&saved[row * n..(row + 1) * n]);
            }
        }
        let (gain, noise) = (self.scene.gain as f32, self.scene.noise as f32);
        for (o, x) in out.iter_mut().zip(&frame) {
            let n = if noise > 0.0 {
                noise * self.normal()
            } else {
                0.0
            };
            // Rounded by adding a half and truncating (the value is clamped non-negative first):
            // `round` is a library call, this is one instruction, for every pixel of every frame.
            *o = ((x * gain + n).clamp(0.0, 255.0) + 0.5) as u8;
        }
        self.composite = frame;
    }

    /// Floor metres one pixel spans near floor point p.
    fn metres_per_pixel(&self, p: [f64; 3]) -> f64 {
        match (
            self.scene.lens.project([p[0], p[1]]),
            self.scene.lens.project([p[0] + 0.01, p[1]]),
        ) {
            (Some(a), Some(b)) => 0.01 / ((a[0] - b[0]).hypot(a[1] - b[1])).max(1e-9),
            _ => 0.001,
        }
    }

    /// An approximately standard normal number: the sum of four uniform bytes of one xorshift
    /// draw, centred and scaled (Irwin–Hall), cheap enough for every pixel of every frame.
    fn normal(&mut self) -> f32 {
        let mut x = self.rng;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.rng = x;
        let b = x.to_le_bytes();
        let sum = b[0] as f32 + b[1] as f32 + b[2] as f32 + b[3] as f32;
        // Four uniforms on 0..=255: mean 510, variance 4 × (256² − 1)/12.
        (sum - 510.0) / 147.8
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use camera_bridge::gray::GrayFrame;
    use camera_bridge::tags::Detector;

    /// An 800 × 600 camera 2 m above the e-puck lab's floor, tilted 0.15 rad, with the scene's
    /// imperfections on; the robots' tags 5 cm up.
    pub(crate) fn scene(noise: f64) -> Scene {
        Scene {
            lens: Lens::framing(800, 600, [0.0, 0.0, 1.5, 1.25], 2.0, 0.15, 0.0, 0.04),
            family: Family::Tag36h11,
            floor_tags: vec![
                (100, [0.05, 0.05], 0.06, std::f64::consts::FRAC_PI_2),
                (101, [1.45, 0.05], 0.06, std::f64::consts::FRAC_PI_2),
                (102, [1.45, 1.20], 0.06, std::f64::consts::FRAC_PI_2),
                (103, [0.05, 1.20], 0.06, std::f64::consts::FRAC_PI_2),
            ],
            robot_tag: 0.05,
            tag_height: 0.05,
            body_radius: 0.035,
            blur_px: 0.7,
            noise,
            gradient: 0.2,
            vignetting: 0.25,
            exposure: 0.008,
            gain: 255.0,
            seed: 3,
        }
    }

    fn corners_on_floor(pose: [f64; 3], size: f64) -> [[f64; 2]; 4] {
        let (s, c) = pose[2].sin_cos();
        let (up, right) = ([c, s], [s, -c]);
        let h = size / 2.0;
        // Printed top-left, top-right, bottom-right, bottom-left.
        [(h, -h), (h, h), (-h, h), (-h, -h)].map(|(a, b)| {
            [
                pose[0] + a * up[0] + b * right[0],
                pose[1] + a * up[1] + b * right[1],
            ]
        })
    }

    #[test]
    fn rendered_tags_decode_with_their_ids_corners_and_headings() {
        let mut r = Renderer::new(scene(2.0)).unwrap();
        let bodies = [
            Body {
                tag: 0,
                pose: [0.4, 0.4, 0.3],
                v: 0.0,
                omega: 0.0,
            },
            Body {
                tag: 1,
                pose: [1.1, 0.5, 2.0],
                v: 0.1,
                omega: 0.5,
            },
            Body {
                tag: 2,
                pose: [0.7, 0.9, -1.2],
                v: 0.0,
                omega: 0.0,
            },
            Body {
                tag: 3,
                pose: [1.2, 1.0, 3.1],
                v: 0.05,
                omega: 0.0,
            },
        ];
        let (w, h) = (800, 600);
        let mut pixels = vec![0u8; w * h];
        r.render(&bodies, &mut pixels);
        let frame = GrayFrame {
            sequence: 1,
            capture_ns: 1,
            width: w,
            height: h,
            pixels,
        };
        let mut detector = Detector::new(Family::Tag36h11, 1, 1).unwrap();
        let mut seen = detector.detect(&frame).unwrap();
        seen.sort_by_key(|s| s.id);
        let ids: Vec<u32> = seen.iter().map(|s| s.id).collect();
        assert_eq!(ids, [0, 1, 2, 3, 100, 101, 102, 103]);
        let lens = r.scene().lens;
        for b in &bodies {
            let s = seen.iter().find(|s| s.id == b.tag).unwrap();
            // Where the tag is: on the robot's top, 5 cm up.
            let truth = corners_on_floor(b.pose, 0.05).map(|p| lens.project_at(p, 0.05).unwrap());
            for k in 0..4 {
                let e = (s.corners[k][0] - truth[k][0]).hypot(s.corners[k][1] - truth[k][1]);
                // Sub-pixel, moving robots (motion blur) included.
                assert!(e < 0.3, "tag {} corner {k}: {e:.3} px off", b.tag);
            }
            // The heading from the corners, through the true camera: front edge minus back.
            let back = |k: usize| {
                lens.unproject_at(s.corners[k][0], s.corners[k][1], 0.05)
                    .unwrap()
            };
            let (c0, c1, c2, c3) = (back(0), back(1), back(2), back(3));
            let d = [c0[0] + c1[0] - c2[0] - c3[0], c0[1] + c1[1] - c2[1] - c3[1]];
            let err = (d[1].atan2(d[0]) - b.pose[2] + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            assert!(
                err.abs() < 0.02,
                "tag {} heading off by {err:.4} rad",
                b.tag
            );
            assert!(s.hamming == 0 && s.quality() > 0.5, "{s:?}");
        }
    }
}
