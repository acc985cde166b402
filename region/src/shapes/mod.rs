//! Parametric shapes Φ(s, q) (the paper's Definition 1; Eq. (1), (9), (10), (11)), with the
//! paper's errata corrected.
//!
//! Every shape maps s ∈ [0, 1) counter-clockwise once around a closed curve. Besides the point
//! itself, each shape gives the analytic derivatives the rest of the system needs: ∂Φ/∂s (robot
//! ODE), ∂²Φ/∂s² (chord-error bounds of polygons), ∂Φ/∂q (boundary velocity γ_t = Φ_q·τ̇) and
//! ∂²Φ/∂s∂q (time derivative of arc length, for even spacing).
//!
//! `ShapeModel::eval` checks q and returns a typed error for anything outside the model's domain;
//! `eval_unchecked` is for callers that validated q once (a `Boundary` validates every segment).

mod bounds;
pub mod crooked_egg;
mod ellipse;
pub mod redistribution;

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Largest number of shape parameters over all models.
pub const MAX_DOF: usize = 4;

/// A configuration vector, padded with zeros past the model's `dof()`.
pub type Config = [f64; MAX_DOF];

/// Which shape, with its constants. Serialised as `{"model": "...", "area": ...}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ShapeModel {
    /// Eq. (1): axis-aligned ellipse, q = [a, b, cx, cy] (semi-axes, centre).
    Ellipse,
    /// Eq. (9): axis-aligned ellipse of fixed area, q = [a, cx, cy], b = A/(πa).
    ConstantAreaEllipse {
        /// Enclosed area A in m².
        area: f64,
    },
    /// Eq. (10), corrected (erratum E2): rotated ellipse of fixed area, q = [a, cx, cy, φ].
    RotatedEllipse {
        /// Enclosed area A in m².
        area: f64,
    },
    /// Eq. (11), corrected (errata E3, E4): q = [q0, cx, cy], q0 ∈ [−4, 4], scaled to area A.
    CrookedEgg {
        /// Enclosed area A in m².
        area: f64,
    },
}

/// Φ and its derivatives at one (s, q).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeEval {
    /// Φ(s, q).
    pub p: Vector2<f64>,
    /// ∂Φ/∂s.
    pub ds: Vector2<f64>,
    /// ∂²Φ/∂s².
    pub dss: Vector2<f64>,
    /// ∂Φ/∂q_j, j < dof (zero past it).
    pub dq: [Vector2<f64>; MAX_DOF],
    /// ∂²Φ/∂s∂q_j.
    pub dsdq: [Vector2<f64>; MAX_DOF],
}

/// A configuration or model constant outside the model's domain.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ShapeError {
    /// A parameter or constant is NaN or infinite.
    #[error("shape parameter q{index} is not finite ({value})")]
    NotFinite {
        /// Index into q.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A semi-axis is zero or negative.
    #[error("semi-axis q{index} = {value} must be positive")]
    NonPositiveAxis {
        /// Index into q.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// The crooked egg's form parameter is outside [−4, 4].
    #[error("crooked-egg form parameter q0 = {value} is outside [-4, 4]")]
    EggFormOutOfRange {
        /// The offending value.
        value: f64,
    },
    /// The model's area constant is not a positive finite number.
    #[error("shape area {value} must be positive and finite")]
    BadArea {
        /// The offending value.
        value: f64,
    },
    /// q has the wrong number of entries for the model.
    #[error("{model} takes {expected} parameters, got {got}")]
    WrongDof {
        /// Model name.
        model: &'static str,
        /// The model's dof.
        expected: usize,
        /// Entries given.
        got: usize,
    },
}

impl ShapeModel {
    /// Number of configuration parameters.
    pub fn dof(&self) -> usize {
        match self {
            ShapeModel::Ellipse | ShapeModel::RotatedEllipse { .. } => 4,
            ShapeModel::ConstantAreaEllipse { .. } | ShapeModel::CrookedEgg { .. } => 3,
        }
    }

    /// The model's name as written in plan and scenario files.
    pub fn name(&self) -> &'static str {
        match self {
            ShapeModel::Ellipse => "ellipse",
            ShapeModel::ConstantAreaEllipse { .. } => "constant-area-ellipse",
            ShapeModel::RotatedEllipse { .. } => "rotated-ellipse",
            ShapeModel::CrookedEgg { .. } => "crooked-egg",
        }
    }

    /// Names of the configuration parameters, for messages and reports.
    pub fn parameter_names(&self) -> &'static [&'static str] {
        match self {
            ShapeModel::Ellipse => &["a", "b", "cx", "cy"],
            ShapeModel::ConstantAreaEllipse { .. } => &["a", "cx", "cy"],
            ShapeModel::RotatedEllipse { .. } => &["a", "cx", "cy", "phi"],
            ShapeModel::CrookedEgg { .. } => &["q0", "cx", "cy"],
        }
    }

    /// Index of the centre coordinates (cx, cy) in q.
    pub fn centre_indices(&self) -> (usize, usize) {
        match self {
            ShapeModel::Ellipse => (2, 3),
            _ => (1, 2),
        }
    }

    /// The model's area constant, if it has one.
    pub fn area_constant(&self) -> Option<f64> {
        match *self {
            ShapeModel::Ellipse => None,
            ShapeModel::ConstantAreaEllipse { area }
            | ShapeModel::RotatedEllipse { area }
            | ShapeModel::CrookedEgg { area } => Some(area),
        }
    }

    /// Checks the model constants (called once when a model is loaded).
    pub fn check_model(&self) -> Result<(), ShapeError> {
        match self.area_constant() {
            Some(area) if !(area.is_finite() && area > 0.0) => {
                Err(ShapeError::BadArea { value: area })
            }
            _ => Ok(()),
        }
    }

    /// Checks that q lies in the model's domain.
    pub fn check(&self, q: &Config) -> Result<(), ShapeError> {
        self.check_model()?;
        for (index, &value) in q.iter().enumerate().take(self.dof()) {
            if !value.is_finite() {
                return Err(ShapeError::NotFinite { index, value });
            }
        }
        match self {
            ShapeModel::Ellipse => {
                for (index, &value) in q.iter().enumerate().take(2) {
                    if value <= 0.0 {
                        return Err(ShapeError::NonPositiveAxis { index, value });
                    }
                }
            }
            ShapeModel::ConstantAreaEllipse { .. } | ShapeModel::RotatedEllipse { .. } => {
                if q[0] <= 0.0 {
                    return Err(ShapeError::NonPositiveAxis {
                        index: 0,
                        value: q[0],
                    });
                }
            }
            ShapeModel::CrookedEgg { .. } => {
                if q[0].abs() > crooked_egg::Q0_MAX {
                    return Err(ShapeError::EggFormOutOfRange { value: q[0] });
                }
            }
        }
        Ok(())
    }

    /// Builds a padded `Config` from a slice of exactly `dof()` values and checks it.
    pub fn config(&self, values: &[f64]) -> Result<Config, ShapeError> {
        let q = self.pad(values)?;
        self.check(&q)?;
        Ok(q)
    }

    /// Pads a slice of exactly `dof()` values to a `Config` without checking the domain
    /// (velocities and accelerations have no domain).
    pub fn pad(&self, values: &[f64]) -> Result<Config, ShapeError> {
        if values.len() != self.dof() {
            return Err(ShapeError::WrongDof {
                model: self.name(),
                expected: self.dof(),
                got: values.len(),
            });
        }
        let mut q = [0.0; MAX_DOF];
        q[..values.len()].copy_from_slice(values);
        Ok(q)
    }

    /// Φ and its derivatives, after checking q.
    pub fn eval(&self, s: f64, q: &Config) -> Result<ShapeEval, ShapeError> {
        self.check(q)?;
        Ok(self.eval_unchecked(s, q))
    }

    /// Φ and its derivatives for a q already checked with [`ShapeModel::check`].
    pub fn eval_unchecked(&self, s: f64, q: &Config) -> ShapeEval {
        self.eval_trig(self.angle(s).sin_cos(), q)
    }

    /// The angle whose sine and cosine an evaluation at s starts from: 2πs for the ellipses,
    /// πs for the egg (θ = πs traces it once).
    pub fn angle(&self, s: f64) -> f64 {
        match self {
            ShapeModel::CrookedEgg { .. } => std::f64::consts::PI * s,
            _ => 2.0 * std::f64::consts::PI * s,
        }
    }

    /// [`ShapeModel::eval_unchecked`] at the s whose [`ShapeModel::angle`] has sine and cosine
    /// `trig`: for tables that evaluate many forms at the same points.
    #[inline]
    pub fn eval_trig(&self, trig: (f64, f64), q: &Config) -> ShapeEval {
        match *self {
            ShapeModel::Ellipse => ellipse::eval_trig(trig, q, ellipse::Layout::FreeAxes, 0.0),
            ShapeModel::ConstantAreaEllipse { area } => {
                ellipse::eval_trig(trig, q, ellipse::Layout::ConstantArea, area)
            }
            ShapeModel::RotatedEllipse { area } => {
                ellipse::eval_trig(trig, q, ellipse::Layout::Rotated, area)
            }
            ShapeModel::CrookedEgg { area } => crooked_egg::eval_trig(trig, q, area),
        }
    }

    /// Φ(s, q) alone, for a checked q.
    pub fn point(&self, s: f64, q: &Config) -> Vector2<f64> {
        self.eval_unchecked(s, q).p
    }

    /// Enclosed area (closed form).
    pub fn area(&self, q: &Config) -> f64 {
        match *self {
            ShapeModel::Ellipse => PI * q[0] * q[1],
            ShapeModel::ConstantAreaEllipse { area }
            | ShapeModel::RotatedEllipse { area }
            | ShapeModel::CrookedEgg { area } => area,
        }
    }

    /// Centroid of the enclosed region (closed form).
    pub fn centroid(&self, q: &Config) -> Vector2<f64> {
        match *self {
            ShapeModel::Ellipse => Vector2::new(q[2], q[3]),
            ShapeModel::ConstantAreaEllipse { .. } | ShapeModel::RotatedEllipse { .. } => {
                Vector2::new(q[1], q[2])
            }
            ShapeModel::CrookedEgg { area } => crooked_egg::centroid(q, area),
        }
    }

    /// Closed polygon of `n` points at s = i/n, counter-clockwise (the last point is not repeated).
    pub fn polygon(&self, q: &Config, n: usize) -> Vec<Vector2<f64>> {
        (0..n).map(|i| self.point(i as f64 / n as f64, q)).collect()
    }
}

#[cfg(test)]
mod tests;
