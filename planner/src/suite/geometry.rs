//! What the generators need to know of a shape model: its admissible bounds at a given size, the
//! roundest and the thinnest shape for a direction of travel, extents, and rate limits.
//!
//! Every shape is placed by its reference point, q's centre coordinates (the ellipse's centre,
//! the egg's pole), so a generator can park a region, deform it in place and translate it.

use super::Common;
use crate::turning;
use nalgebra::Vector2;
use region::shapes::crooked_egg::Q0_MAX;
use region::shapes::{Config, MAX_DOF, ShapeModel};
use std::f64::consts::PI;

/// Points used to measure extents (the verifier, not this, decides validity).
const OUTLINE: usize = 256;
/// Egg form values scanned for the roundest and thinnest egg.
const EGG_SCAN: usize = 161;

/// A shape model at one size.
#[derive(Debug, Clone)]
pub struct ShapeKit {
    /// The model.
    pub model: ShapeModel,
    /// Radius of the disc of the same area (m).
    pub r0: f64,
    /// Lower bound of every form parameter.
    pub lo: Config,
    /// Upper bound of every form parameter.
    pub hi: Config,
    /// Largest distance of any admissible boundary point from the reference point (m).
    pub reach: f64,
}

/// The form parameters of a model: q without the centre coordinates.
pub type Form = [f64; 2];

impl ShapeKit {
    /// The model `name` with area π r0²; ellipses may thin to `thin` · r0 across. With a turn
    /// limit (`turn` > 0, the smallest radius of curvature the robots can follow) the ellipses
    /// thin only as far as it allows (an ellipse thinned to t · r0 turns with radius r0 t³ at its
    /// ends) and the egg keeps the window of forms between two of its pointed ones that holds
    /// its roundest admissible form; `None` when no form but the disc's would do.
    pub fn new(name: &str, r0: f64, thin: f64, turn: f64) -> Option<ShapeKit> {
        let area = PI * r0 * r0;
        let thin = thin.max((turn / r0).cbrt() * (1.0 + 1e-6));
        if thin >= 0.95 {
            return None;
        }
        let (a_lo, a_hi) = (r0 * thin, r0 / thin);
        let (model, lo, hi) = match name {
            "rotated-ellipse" => (
                ShapeModel::RotatedEllipse { area },
                [a_lo, 0.0, 0.0, -6.3],
                [a_hi, 0.0, 0.0, 6.3],
            ),
            "constant-area-ellipse" => (
                ShapeModel::ConstantAreaEllipse { area },
                [a_lo, 0.0, 0.0, 0.0],
                [a_hi, 0.0, 0.0, 0.0],
            ),
            "ellipse" => (
                ShapeModel::Ellipse,
                [a_lo, a_lo, 0.0, 0.0],
                [a_hi, a_hi, 0.0, 0.0],
            ),
            _ => (
                ShapeModel::CrookedEgg { area },
                [-Q0_MAX, 0.0, 0.0, 0.0],
                [Q0_MAX, 0.0, 0.0, 0.0],
            ),
        };
        let mut kit = ShapeKit {
            model,
            r0,
            lo,
            hi,
            reach: 0.0,
        };
        if matches!(model, ShapeModel::CrookedEgg { .. }) && turn > 0.0 {
            // The roundest form that keeps the limit, and the window around it; not the one at
            // q0 = ±4, which the bounds cut in half (q0 does not wrap round).
            let admissible = |f: &Form| {
                f[0].abs() < Q0_MAX - 1.0
                    && model.curvature_radius(&kit.config(f, Vector2::zeros())) >= turn
            };
            let round = kit.round_among(&|f| admissible(f))?;
            let start = kit.config(&round, Vector2::zeros());
            let (wlo, whi) = turning::narrow(&model, &lo, &hi, &start, turn).ok()?;
            // The validity check bounds the radius over q0 by a table every 0.01 with a
            // neighbour on either side: keep the witness's forms that far inside the window.
            let inside = 0.025;
            (kit.lo[0], kit.hi[0]) = (wlo[0] + inside, whi[0] - inside);
            if kit.lo[0] >= kit.hi[0] {
                return None;
            }
        }
        kit.reach = match model {
            ShapeModel::CrookedEgg { .. } => (0..EGG_SCAN)
                .map(|i| kit.radius(&kit.egg_form(i)))
                .fold(0.0, f64::max),
            _ => a_hi,
        };
        Some(kit)
    }

    /// The egg's forms scanned, evenly over its q0 bounds.
    fn egg_form(&self, i: usize) -> Form {
        let (lo, hi) = (self.lo[0], self.hi[0]);
        [lo + (hi - lo) * i as f64 / (EGG_SCAN - 1) as f64, 0.0]
    }

    /// The full configuration of form `f` with its reference point at `p`.
    pub fn config(&self, f: &Form, p: Vector2<f64>) -> Config {
        match self.model {
            ShapeModel::Ellipse => [f[0], f[1], p.x, p.y],
            ShapeModel::ConstantAreaEllipse { .. } => [f[0], p.x, p.y, 0.0],
            ShapeModel::RotatedEllipse { .. } => [f[0], p.x, p.y, f[1]],
            ShapeModel::CrookedEgg { .. } => [f[0], p.x, p.y, 0.0],
        }
    }

    fn outline(&self, f: &Form) -> Vec<Vector2<f64>> {
        self.model
            .polygon(&self.config(f, Vector2::zeros()), OUTLINE)
    }

    fn radius(&self, f: &Form) -> f64 {
        self.outline(f).iter().map(|p| p.norm()).fold(0.0, f64::max)
    }

    /// Range of (boundary point − reference point)·dir.
    pub fn extent(&self, f: &Form, dir: Vector2<f64>) -> (f64, f64) {
        self.outline(f)
            .iter()
            .map(|p| p.dot(&dir))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(x), hi.max(x))
            })
    }

    fn width(&self, f: &Form, dir: Vector2<f64>) -> f64 {
        let (lo, hi) = self.extent(f, dir);
        hi - lo
    }

    /// The shape that translates everywhere: a disc for ellipses, the egg with the smallest
    /// bounding box.
    pub fn round(&self) -> Form {
        match self.model {
            ShapeModel::Ellipse => [self.r0, self.r0],
            ShapeModel::ConstantAreaEllipse { .. } | ShapeModel::RotatedEllipse { .. } => {
                [self.r0, 0.0]
            }
            ShapeModel::CrookedEgg { .. } => {
                self.round_among(&|_| true).expect("scan is not empty")
            }
        }
    }

    /// The egg with the smallest bounding box among the scanned forms that pass `keep`.
    fn round_among(&self, keep: &dyn Fn(&Form) -> bool) -> Option<Form> {
        let box_size = |f: &Form| self.width(f, Vector2::x()).max(self.width(f, Vector2::y()));
        (0..EGG_SCAN)
            .map(|i| self.egg_form(i))
            .filter(|f| keep(f))
            .min_by(|a, b| box_size(a).total_cmp(&box_size(b)))
    }

    /// The admissible shape narrowest across `dir` (the direction of travel through a gap).
    /// Axis-aligned ellipses can only line up with an axis: they return `None` for a diagonal
    /// direction.
    pub fn thin(&self, dir: Vector2<f64>) -> Option<Form> {
        let along_x = dir.x.abs() > dir.y.abs();
        let axis_aligned = dir.x.abs().min(dir.y.abs()) < 1e-9;
        match self.model {
            ShapeModel::RotatedEllipse { .. } => Some([self.hi[0], dir.y.atan2(dir.x)]),
            ShapeModel::ConstantAreaEllipse { .. } => {
                axis_aligned.then(|| [if along_x { self.hi[0] } else { self.lo[0] }, 0.0])
            }
            ShapeModel::Ellipse => axis_aligned.then(|| {
                if along_x {
                    [self.hi[0], self.lo[1]]
                } else {
                    [self.lo[0], self.hi[1]]
                }
            }),
            ShapeModel::CrookedEgg { .. } => {
                let across = Vector2::new(-dir.y, dir.x);
                (0..EGG_SCAN)
                    .map(|i| self.egg_form(i))
                    .min_by(|a, b| self.width(a, across).total_cmp(&self.width(b, across)))
            }
        }
    }

    /// `[shape] bounds` entries for the form parameters (the centre defaults to the arena).
    pub fn bounds_toml(&self) -> String {
        let names = self.model.parameter_names();
        let (ci, cj) = self.model.centre_indices();
        (0..self.model.dof())
            .filter(|&j| j != ci && j != cj)
            .filter(|&j| !matches!(self.model, ShapeModel::CrookedEgg { .. }) || j != 0)
            .map(|j| format!("{} = [{:?}, {:?}]", names[j], self.lo[j], self.hi[j]))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Rate and acceleration limits (v_max, u_max), drawn as a user would write them: lengths
    /// at `c.length_rate` (m/s, a few tenths at 10 m), angles and the egg's form at
    /// `c.form_rate` (1/s), with no regard for the boundary speed limit they imply — keeping
    /// within it is the planner's job.
    pub fn dynamics(&self, c: &Common) -> (Config, Config) {
        let mut v = [0.0; MAX_DOF];
        for (j, name) in self.model.parameter_names().iter().enumerate() {
            v[j] = match *name {
                "phi" | "q0" => c.form_rate,
                _ => c.length_rate,
            };
        }
        let u = v.map(|x| x / c.ramp_time);
        (v, u)
    }
}

/// A room laid in local (along, across) coordinates and turned into the arena by one of the
/// eight axis-aligned orientations: `ea` along, `ec` across, each possibly reversed.
pub struct Frame {
    /// The local along axis in the world.
    pub ea: Vector2<f64>,
    /// The local across axis in the world.
    pub ec: Vector2<f64>,
    along_x: bool,
    origin: Vector2<f64>,
    /// Arena size (min is the origin).
    pub size: [f64; 2],
}

impl Frame {
    /// Draws an orientation (three coin flips, in this order: along x, along sign, across sign).
    pub fn draw(rng: &mut rand_chacha::ChaCha8Rng) -> Frame {
        use rand::RngExt;
        let along_x = rng.random_bool(0.5);
        let (sa, sc) = (
            if rng.random_bool(0.5) { 1.0 } else { -1.0 },
            if rng.random_bool(0.5) { 1.0 } else { -1.0 },
        );
        let (ea, ec) = if along_x {
            (Vector2::x() * sa, Vector2::y() * sc)
        } else {
            (Vector2::y() * sa, Vector2::x() * sc)
        };
        Frame {
            ea,
            ec,
            along_x,
            origin: Vector2::zeros(),
            size: [0.0; 2],
        }
    }

    /// Fixes the room's extent: `length` along, `width` across; the room lies in [0, size].
    pub fn room(&mut self, length: f64, width: f64) {
        let (lx, ly) = if self.along_x {
            (length, width)
        } else {
            (width, length)
        };
        let flipped = |a: f64, c: f64| a < 0.0 || c < 0.0;
        self.origin = Vector2::new(
            if flipped(self.ea.x, self.ec.x) {
                lx
            } else {
                0.0
            },
            if flipped(self.ea.y, self.ec.y) {
                ly
            } else {
                0.0
            },
        );
        self.size = [lx, ly];
    }

    /// The world point at local (a, b).
    pub fn world(&self, a: f64, b: f64) -> Vector2<f64> {
        self.origin + self.ea * a + self.ec * b
    }

    /// The axis-aligned rectangle [a0, a1] × [b0, b1] in local coordinates.
    pub fn rect(&self, a: [f64; 2], b: [f64; 2]) -> crate::scenario::ObstacleShape {
        let centre = self.world((a[0] + a[1]) / 2.0, (b[0] + b[1]) / 2.0);
        let extent = self.ea * (a[1] - a[0]) + self.ec * (b[1] - b[0]);
        crate::scenario::ObstacleShape::Rectangle {
            center: [centre.x, centre.y],
            size: [extent.x.abs(), extent.y.abs()],
            angle_deg: 0.0,
        }
    }

    /// The configuration of form `f` whose bounding box is centred on local (a, b).
    pub fn place(&self, kit: &ShapeKit, f: &Form, a: f64, b: f64) -> Config {
        let (a_lo, a_hi) = kit.extent(f, self.ea);
        let (b_lo, b_hi) = kit.extent(f, self.ec);
        kit.config(
            f,
            self.world(a - (a_lo + a_hi) / 2.0, b - (b_lo + b_hi) / 2.0),
        )
    }
}
