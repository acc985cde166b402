//! The plan file: a boundary function as JSON (documented in docs/math.md, "Plan files").
//!
//! ```json
//! { "format": "perimeter-plan", "version": 1,
//!   "shape": { "model": "rotated-ellipse", "area": 0.15 },
//!   "segments": [ { "t0": 0.0, "duration": 4.0, "q": [..], "qd": [..], "u": [..] } ],
//!   "metadata": { "generator": "hand-written" } }
//! ```

use crate::boundary::{Boundary, BoundaryError, Segment};
use crate::guard::GuardProfile;
use crate::shapes::{ShapeError, ShapeModel};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Value of the `format` field.
pub const FORMAT: &str = "perimeter-plan";
/// Current version of the format.
pub const VERSION: u32 = 1;

/// Where a plan came from and how good it is.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanMetadata {
    /// What wrote the plan (e.g. "hand-written", "planner 0.1.0").
    pub generator: String,
    /// Free text.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Scenario file the plan was made for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scenario: Option<String>,
    /// Planner seed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// True when the planner ran out of budget and this plan stops short of the goal.
    pub approximate: bool,
    /// Remaining distance to the goal for an approximate plan (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub goal_distance: Option<f64>,
    /// FNV-1a 64 hash of the scenario file's bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scenario_hash: Option<String>,
    /// How the robots share the boundary on this plan, which bounds its speeds: `even`, `open`
    /// or `constant-speed`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spacing: Option<String>,
    /// How the planner got there.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stats: Option<PlanStats>,
}

/// Planner statistics recorded in a plan. Wall-clock planning time is deliberately not stored,
/// so that the same scenario and seed give byte-identical files; `planner plan` prints it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanStats {
    /// Tree-search iterations.
    pub iterations: usize,
    /// Vertices in the tree.
    pub tree_size: usize,
    /// Configuration validity checks (clearance evaluations).
    pub validity_checks: u64,
    /// Edges checked and edges found valid.
    pub edges_checked: u64,
    /// Edges found valid.
    pub edges_valid: u64,
    /// Why the search stopped: "solved", "iterations" or "time".
    pub termination: String,
    /// Plan duration before shortcut smoothing (s).
    pub duration_before_smoothing: f64,
    /// Plan duration t_f (s).
    pub duration: f64,
    /// Duration of the first solution after its smoothing, when anytime improvement went on
    /// from there (s); `duration` is what it improved to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_first: Option<f64>,
    /// Smallest clearance found by verification (m).
    pub min_clearance: f64,
    /// Largest boundary speed max |γ_t| found by verification (m/s).
    pub max_boundary_speed: f64,
    /// Even spacing: the largest speed verification found a robot needs (m/s).
    #[serde(default)]
    pub max_robot_speed: f64,
    /// A lower bound on the duration of any plan for the scenario (s; docs/planner.md): absent
    /// when it is 0 (and in plans written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_bound: Option<f64>,
    /// `duration` / `duration_bound`: how far the plan is from the fastest possible (≥ 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_over_bound: Option<f64>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentRecord {
    t0: f64,
    duration: f64,
    q: Vec<f64>,
    qd: Vec<f64>,
    u: Vec<f64>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanRecord {
    format: String,
    version: u32,
    shape: ShapeModel,
    segments: Vec<SegmentRecord>,
    #[serde(default)]
    metadata: PlanMetadata,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    guard: Option<GuardProfile>,
}

/// A loaded plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The boundary function.
    pub boundary: Boundary,
    /// Its metadata.
    pub metadata: PlanMetadata,
    /// Open spacing: the guard profile the robots share the boundary by.
    pub guard: Option<GuardProfile>,
}

/// Why a plan file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum PlanFileError {
    /// The file could not be read or written.
    #[error("{}: {reason}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        reason: std::io::Error,
    },
    /// Not JSON of the expected shape (serde's message names what was expected).
    #[error("{}:{line}:{column}: {message}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What was expected.
        message: String,
    },
    /// Valid JSON, but not a plan this version reads.
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A segment has the wrong number of parameters for the shape.
    #[error("{}: segment {segment}, field `{field}`: {reason}", path.display())]
    Dof {
        /// The file.
        path: PathBuf,
        /// Segment index.
        segment: usize,
        /// Field name.
        field: &'static str,
        /// The mismatch.
        reason: ShapeError,
    },
    /// The segments do not make a valid boundary.
    #[error("{}: {reason}", path.display())]
    Boundary {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: BoundaryError,
    },
}

impl Plan {
    /// Reads and validates a plan file.
    pub fn load(path: &Path) -> Result<Plan, PlanFileError> {
        let text = std::fs::read_to_string(path).map_err(|reason| PlanFileError::Io {
            path: path.into(),
            reason,
        })?;
        Plan::parse(&text, path)
    }

    /// Parses and validates plan text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<Plan, PlanFileError> {
        let record: PlanRecord = serde_json::from_str(text).map_err(|e| PlanFileError::Syntax {
            path: origin.into(),
            line: e.line(),
            column: e.column(),
            message: e
                .to_string()
                .split(" at line ")
                .next()
                .unwrap_or_default()
                .to_string(),
        })?;
        let format_error = |message: String| PlanFileError::Format {
            path: origin.into(),
            message,
        };
        if record.format != FORMAT {
            return Err(format_error(format!(
                "`format` is {:?}, expected {FORMAT:?}",
                record.format
            )));
        }
        if record.version != VERSION {
            return Err(format_error(format!(
                "version {} is not supported (this build reads version {VERSION})",
                record.version
            )));
        }
        let model = record.shape;
        let mut segments = Vec::with_capacity(record.segments.len());
        for (i, s) in record.segments.iter().enumerate() {
            let pad = |field: &'static str, v: &[f64]| {
                model.pad(v).map_err(|reason| PlanFileError::Dof {
                    path: origin.into(),
                    segment: i,
                    field,
                    reason,
                })
            };
            segments.push(Segment {
                t0: s.t0,
                duration: s.duration,
                q: pad("q", &s.q)?,
                qd: pad("qd", &s.qd)?,
                u: pad("u", &s.u)?,
            });
        }
        let boundary =
            Boundary::new(model, segments).map_err(|reason| PlanFileError::Boundary {
                path: origin.into(),
                reason,
            })?;
        if let Some(g) = &record.guard {
            g.validate().map_err(|e| format_error(e.to_string()))?;
        }
        Ok(Plan {
            boundary,
            metadata: record.metadata,
            guard: record.guard,
        })
    }

    /// The plan as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        let dof = self.boundary.model().dof();
        let record = PlanRecord {
            format: FORMAT.into(),
            version: VERSION,
            shape: *self.boundary.model(),
            segments: self
                .boundary
                .segments()
                .iter()
                .map(|s| SegmentRecord {
                    t0: s.t0,
                    duration: s.duration,
                    q: s.q[..dof].to_vec(),
                    qd: s.qd[..dof].to_vec(),
                    u: s.u[..dof].to_vec(),
                })
                .collect(),
            metadata: self.metadata.clone(),
            guard: self.guard.clone(),
        };
        // Serialising plain numbers and strings cannot fail.
        serde_json::to_string_pretty(&record).unwrap_or_default()
    }

    /// Writes the plan to `path`.
    pub fn save(&self, path: &Path) -> Result<(), PlanFileError> {
        std::fs::write(path, self.to_json() + "\n").map_err(|reason| PlanFileError::Io {
            path: path.into(),
            reason,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{
  "format": "perimeter-plan", "version": 1,
  "shape": { "model": "constant-area-ellipse", "area": 0.2 },
  "segments": [
    { "t0": 0.0, "duration": 2.0, "q": [0.3, 0.0, 0.0], "qd": [0.0, 0.0, 0.0], "u": [0.0, 0.1, 0.0] },
    { "t0": 2.0, "duration": 2.0, "q": [0.3, 0.2, 0.0], "qd": [0.0, 0.2, 0.0], "u": [0.0, -0.1, 0.0] }
  ],
  "metadata": { "generator": "test" }
}"#;

    #[test]
    fn round_trips() {
        let plan = Plan::parse(GOOD, Path::new("good.json")).unwrap();
        assert_eq!(plan.boundary.t_end(), 4.0);
        assert_eq!(plan.metadata.generator, "test");
        let again = Plan::parse(&plan.to_json(), Path::new("again.json")).unwrap();
        assert_eq!(again, plan);
    }

    /// An open-spacing plan's profile round-trips; a profile out of its ranges, the wrong size
    /// or with an unknown field is refused with the file and the reason, not followed.
    #[test]
    fn guard_profiles_are_read_and_bad_ones_refused() {
        let guard = |body: &str| {
            GOOD.replace(
                "\"metadata\": { \"generator\": \"test\" }",
                &format!("\"metadata\": {{ \"generator\": \"test\" }}, \"guard\": {{ {body} }}"),
            )
        };
        let values = ["0.5"; 8].join(", ");
        let good = guard(&format!(
            "\"speedup\": 1.5, \"t0\": 0.0, \"dt\": 0.25, \"cells\": 4, \"values\": [{values}]"
        ));
        let plan = Plan::parse(&good, Path::new("open.json")).unwrap();
        let profile = plan.guard.clone().unwrap();
        assert_eq!(
            (profile.speedup, profile.cells, profile.values.len()),
            (1.5, 4, 8)
        );
        assert_eq!(
            Plan::parse(&plan.to_json(), Path::new("again.json")).unwrap(),
            plan
        );
        for (bad, expect) in [
            (
                good.replace("\"speedup\": 1.5", "\"speedup\": 0.5"),
                "speedup 0.5",
            ),
            (good.replace("\"cells\": 4", "\"cells\": 3"), "cells"),
            (good.replace("\"dt\": 0.25", "\"dt\": 0.0"), "guard profile"),
            (good.replace("[0.5, 0.5,", "[1.5, 0.5,"), "outside [0, 1]"),
            (good.replace(", 0.5]", "]"), "guard profile"),
            (
                good.replace("\"t0\": 0.0,", "\"t0\": 0.0, \"rows\": 2,"),
                "unknown field `rows`",
            ),
        ] {
            let msg = Plan::parse(&bad, Path::new("open.json"))
                .unwrap_err()
                .to_string();
            assert!(
                msg.starts_with("open.json") && msg.contains(expect),
                "{expect}: {msg}"
            );
        }
    }

    #[test]
    fn every_number_reads_back_to_the_same_bits() {
        // A plan is checked against its scenario by exact equality of the shape's area; a
        // number one ulp off on the way back (serde_json's fast float parser without
        // `float_roundtrip` misreads this one) made `planner verify` refuse a suite's own plan.
        let area = 0.011538333625603399_f64;
        let text = GOOD.replace("\"area\": 0.2", &format!("\"area\": {area:?}"));
        let plan = Plan::parse(&text, Path::new("ulp.json")).unwrap();
        let again = Plan::parse(&plan.to_json(), Path::new("again.json")).unwrap();
        for p in [&plan, &again] {
            let ShapeModel::ConstantAreaEllipse { area: read } = p.boundary.model() else {
                panic!("{:?}", p.boundary.model());
            };
            assert_eq!(read.to_bits(), area.to_bits());
        }
    }

    #[test]
    fn errors_name_file_line_and_what_was_expected() {
        let broken = GOOD.replace("\"u\": [0.0, -0.1, 0.0]", "\"u\": [0.0, -0.1, 0.0],");
        let msg = Plan::parse(&broken, Path::new("p.json"))
            .unwrap_err()
            .to_string();
        assert!(msg.starts_with("p.json:6:"), "{msg}");
        let missing = GOOD.replace(", \"u\": [0.0, 0.1, 0.0]", "");
        let msg = Plan::parse(&missing, Path::new("p.json"))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("p.json:5:") && msg.contains("missing field `u`"),
            "{msg}"
        );
        let dof = GOOD.replace("[0.3, 0.2, 0.0]", "[0.3, 0.2]");
        let msg = Plan::parse(&dof, Path::new("p.json"))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("segment 1, field `q`") && msg.contains("takes 3 parameters, got 2"),
            "{msg}"
        );
        let kink = GOOD.replace("\"qd\": [0.0, 0.2, 0.0]", "\"qd\": [0.0, 0.25, 0.0]");
        let msg = Plan::parse(&kink, Path::new("p.json"))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("knot 1"), "{msg}");
        let model = GOOD.replace("constant-area-ellipse", "hexagon");
        let msg = Plan::parse(&model, Path::new("p.json"))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("unknown variant `hexagon`"), "{msg}");
        let version = GOOD.replace("\"version\": 1", "\"version\": 7");
        assert!(
            Plan::parse(&version, Path::new("p.json"))
                .unwrap_err()
                .to_string()
                .contains("version 7")
        );
    }
}
