//! Scenario files (TOML): the room, the shape, start and goal, dynamics, robots and planner
//! settings. The format is documented in docs/planner.md ("Scenario files").

use crate::turning::TurnRadius;
use region::shapes::{Config, MAX_DOF, ShapeError, ShapeModel};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The tree search that finds the motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
pub enum Algorithm {
    /// Guided bidirectional search with exact steering (`connect`): the default.
    #[serde(rename = "connect")]
    Connect,
    /// The paper's Algorithm 1: random constant controls, goal-biased vertex choice (`rrt`).
    #[serde(rename = "rrt")]
    Paper,
}

/// Arena rectangle [x_min, x_max] × [y_min, y_max] in metres.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Arena {
    /// Lower-left corner.
    #[serde(default)]
    pub min: [f64; 2],
    /// Upper-right corner.
    pub max: [f64; 2],
}

impl Arena {
    /// Its corners, counter-clockwise from the lower left.
    pub fn corners(&self) -> [nalgebra::Vector2<f64>; 4] {
        let (a, b) = (self.min, self.max);
        [a, [b[0], a[1]], b, [a[0], b[1]]].map(|[x, y]| nalgebra::Vector2::new(x, y))
    }
}

/// One obstacle's geometry.
#[derive(Debug, Clone, PartialEq)]
pub enum ObstacleShape {
    /// A rectangle of `size` (width, height) centred at `center`, rotated by `angle_deg`
    /// counter-clockwise.
    Rectangle {
        /// Centre (m).
        center: [f64; 2],
        /// Width and height (m).
        size: [f64; 2],
        /// Rotation in degrees.
        angle_deg: f64,
    },
    /// A disc.
    Circle {
        /// Centre (m).
        center: [f64; 2],
        /// Radius (m).
        radius: f64,
    },
    /// A simple polygon, convex or not, vertices in either orientation.
    Polygon {
        /// Vertices (m).
        points: Vec<[f64; 2]>,
    },
}

/// `[[obstacle]]` as written: a flat table, so that toml's errors keep the line of the field.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObstacleRecord {
    name: Option<String>,
    #[serde(rename = "type")]
    kind: String,
    center: Option<[f64; 2]>,
    size: Option<[f64; 2]>,
    #[serde(default)]
    angle_deg: f64,
    radius: Option<f64>,
    points: Option<Vec<[f64; 2]>>,
}

impl ObstacleRecord {
    fn shape(self) -> Result<ObstacleShape, String> {
        let need = |what: &str| format!("a {} needs `{what}`", self.kind);
        let unused = |fields: &[(&str, bool)]| match fields.iter().find(|(_, present)| *present) {
            Some((f, _)) => Err(format!("`{f}` does not apply to a {}", self.kind)),
            None => Ok(()),
        };
        match self.kind.as_str() {
            "rectangle" => {
                unused(&[
                    ("radius", self.radius.is_some()),
                    ("points", self.points.is_some()),
                ])?;
                Ok(ObstacleShape::Rectangle {
                    center: self.center.ok_or_else(|| need("center"))?,
                    size: self.size.ok_or_else(|| need("size"))?,
                    angle_deg: self.angle_deg,
                })
            }
            "circle" => {
                unused(&[
                    ("size", self.size.is_some()),
                    ("points", self.points.is_some()),
                    ("angle_deg", self.angle_deg != 0.0),
                ])?;
                Ok(ObstacleShape::Circle {
                    center: self.center.ok_or_else(|| need("center"))?,
                    radius: self.radius.ok_or_else(|| need("radius"))?,
                })
            }
            "polygon" => {
                unused(&[
                    ("center", self.center.is_some()),
                    ("size", self.size.is_some()),
                    ("radius", self.radius.is_some()),
                ])?;
                Ok(ObstacleShape::Polygon {
                    points: self.points.clone().ok_or_else(|| need("points"))?,
                })
            }
            other => Err(format!(
                "unknown obstacle type `{other}`, expected rectangle, circle or polygon"
            )),
        }
    }
}

/// The deformable shape and its admissible parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeSpec {
    /// Model and constants.
    pub model: ShapeModel,
    /// Lower bound of every parameter.
    pub lower: Config,
    /// Upper bound of every parameter.
    pub upper: Config,
}

/// Where the shape must end (at rest): its centroid near a point, chosen coordinates near
/// values, or both. Coordinates without a goal are free.
#[derive(Debug, Clone, PartialEq)]
pub struct Goal {
    /// Goal for the region's centroid (m), if the centroid is constrained.
    pub centroid: Option<[f64; 2]>,
    /// Allowed distance of the centroid from `centroid` (m).
    pub tolerance: f64,
    /// Per-coordinate goals (value, tolerance); `None` leaves a coordinate free.
    pub coordinates: [Option<(f64, f64)>; MAX_DOF],
}

impl Goal {
    /// The point the region heads for: the centroid goal, else the goal of q's centre
    /// coordinates (e.g. the egg's pole). Parsing guarantees one of them.
    pub fn point(&self, model: &ShapeModel) -> [f64; 2] {
        let (ci, cj) = model.centre_indices();
        match (self.centroid, self.coordinates[ci], self.coordinates[cj]) {
            (Some(c), _, _) => c,
            (None, Some((x, _)), Some((y, _))) => [x, y],
            _ => unreachable!("a goal has a centroid or both centre coordinates"),
        }
    }

    /// How far q is from the goal point, measured on what the goal constrains (m).
    pub fn distance(&self, model: &ShapeModel, q: &Config) -> f64 {
        let [x, y] = self.point(model);
        let p = match self.centroid {
            Some(_) => model.centroid(q),
            None => {
                let (ci, cj) = model.centre_indices();
                nalgebra::Vector2::new(q[ci], q[cj])
            }
        };
        (p - nalgebra::Vector2::new(x, y)).norm()
    }

    /// Whether q meets every part of the goal.
    pub fn contains(&self, model: &ShapeModel, q: &Config) -> bool {
        let centroid_ok = self
            .centroid
            .is_none_or(|_| self.distance(model, q) <= self.tolerance * (1.0 + 1e-9));
        centroid_ok
            && self
                .coordinates
                .iter()
                .zip(q)
                .all(|(g, x)| g.is_none_or(|(v, tol)| (x - v).abs() <= tol * (1.0 + 1e-9) + 1e-12))
    }

    /// The single goal configuration when every coordinate has a goal.
    pub fn full(&self, model: &ShapeModel) -> Option<Config> {
        let mut q = [0.0; MAX_DOF];
        for j in 0..model.dof() {
            q[j] = self.coordinates[j]?.0;
        }
        Some(q)
    }
}

/// Robots that will patrol the boundary.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Robots {
    /// How many.
    pub count: usize,
    /// Patrol speed v (m/s).
    pub speed: f64,
    /// Body radius (m).
    #[serde(default = "default_radius")]
    pub radius: f64,
    /// Tracking gain k of eq. (7) (1/s).
    #[serde(default = "default_gain")]
    pub k: f64,
    /// Offset d of eq. (12) (m).
    #[serde(default = "default_offset")]
    pub d: f64,
    /// How the robots share the boundary; the planner bounds what that asks of them.
    #[serde(default)]
    pub spacing: Spacing,
    /// What the robots are: `e-puck` (default) or `differential-drive` (any other, with its
    /// own `top_speed` and `wheel_base`; simulated by the lab, while the driver speaks only the
    /// e-puck's protocols).
    #[serde(default)]
    pub kind: RobotKind,
    /// The robots' top speed (m/s); default the e-puck's, 1000 steps/s on 41 mm wheels.
    #[serde(default = "default_top_speed")]
    pub top_speed: f64,
    /// Distance between the wheels (m); default the e-puck's 53 mm.
    #[serde(default = "default_wheel_base")]
    pub wheel_base: f64,
    /// Open spacing: plan so that robots can run this many times as fast (k ≥ 1) through the
    /// boundary a wall guards — the region then moves slower, leaving that headroom below the
    /// top speed. Unset: the region moves as in even spacing, and k is what its motion leaves.
    #[serde(default)]
    pub protected_speedup: Option<f64>,
}

/// What the robots are (`[robots] kind`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RobotKind {
    /// The e-puck (its top speed and wheel base, or a lower top speed).
    #[default]
    EPuck,
    /// Another differential-drive robot: `top_speed` and `wheel_base` are its own.
    DifferentialDrive,
}

/// The e-puck's wheel base (m).
pub const EPUCK_WHEEL_BASE: f64 = 0.053;

fn default_wheel_base() -> f64 {
    EPUCK_WHEEL_BASE
}

/// How the robots share the boundary (`[robots] spacing`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Spacing {
    /// Equal arc length at all times, circulating at `speed` relative to the boundary's own
    /// arc-length-preserving motion: every robot's speed varies (docs/math.md, "Even spacing").
    #[default]
    Even,
    /// Every robot at constant speed `speed` (the paper's eq. 5): the gaps breathe.
    ConstantSpeed,
    /// Even spacing in a length that counts the boundary a wall guards 1/k: robots keep equal
    /// arc length on the open boundary and run k times as fast where a wall or an obstacle
    /// guards it (docs/math.md, "Open spacing"). Planned as even spacing, then k and the
    /// profile's smoothing are chosen to keep every robot below its top speed.
    Open,
}

impl Spacing {
    /// The name in scenario files and on command lines.
    pub fn name(self) -> &'static str {
        match self {
            Spacing::Even => "even",
            Spacing::ConstantSpeed => "constant-speed",
            Spacing::Open => "open",
        }
    }

    /// Whether the robots keep shares of the perimeter (even or open spacing), whose speeds the
    /// planner bounds with the redistribution of arc length.
    pub fn shares(self) -> bool {
        matches!(self, Spacing::Even | Spacing::Open)
    }

    /// The plan header's code.
    pub fn kind(self) -> bus::SpacingKind {
        match self {
            Spacing::Even => bus::SpacingKind::Even,
            Spacing::ConstantSpeed => bus::SpacingKind::ConstantSpeed,
            Spacing::Open => bus::SpacingKind::Open,
        }
    }
}

impl std::str::FromStr for Spacing {
    type Err = String;

    fn from_str(s: &str) -> Result<Spacing, String> {
        match s {
            "even" | "even-spacing" => Ok(Spacing::Even),
            "constant-speed" => Ok(Spacing::ConstantSpeed),
            "open" => Ok(Spacing::Open),
            _ => Err(format!(
                "unknown spacing `{s}`: expected `even`, `open` or `constant-speed`"
            )),
        }
    }
}

/// The built-in scenario: the e-puck lab (`scenarios/epuck_lab.toml`), which `lab run` plans
/// without a `--scenario`.
pub const EPUCK_LAB: &str = include_str!("../../scenarios/epuck_lab.toml");

/// The e-puck's top speed: 1000 steps/s, 1000 steps a turn of a 41 mm wheel (docs/epuck.md).
pub const EPUCK_TOP_SPEED: f64 = std::f64::consts::PI * 0.041;

fn default_top_speed() -> f64 {
    EPUCK_TOP_SPEED
}

fn default_radius() -> f64 {
    0.035
}
fn default_gain() -> f64 {
    2.0
}
fn default_offset() -> f64 {
    0.02
}

/// Safety margins.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Safety {
    /// Tracking allowance added to the robot radius to give the clearance margin (m).
    #[serde(default = "default_allowance")]
    pub tracking_allowance: f64,
    /// ε: constant speed keeps the boundary below (1 − ε)·v anywhere; even spacing keeps every
    /// robot below (1 − ε) × the top speed.
    #[serde(default = "default_speed_margin")]
    pub speed_margin: f64,
    /// Smallest radius of curvature the boundary may have anywhere: metres (0: no limit), or
    /// `"robots"` for the tightest turn the robots make at their speed (`turning.rs`).
    #[serde(default)]
    pub min_turn_radius: TurnRadius,
    /// A boundary point this close to an obstacle or wall is protected by it (m; default the
    /// robot's diameter plus the tracking allowance; `protect.rs`).
    #[serde(default)]
    pub protect_within: Option<f64>,
    /// Protected stretches shorter than this count as open (m; default two robot diameters).
    #[serde(default)]
    pub protect_min_length: Option<f64>,
}

fn default_allowance() -> f64 {
    0.02
}
fn default_speed_margin() -> f64 {
    0.1
}

impl Default for Safety {
    fn default() -> Self {
        Safety {
            tracking_allowance: default_allowance(),
            speed_margin: default_speed_margin(),
            min_turn_radius: TurnRadius::default(),
            protect_within: None,
            protect_min_length: None,
        }
    }
}

/// Planner settings.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerSettings {
    /// Search algorithm: `connect` (default) or `rrt` (the paper's Algorithm 1).
    pub algorithm: Algorithm,
    /// Seed of the ChaCha8 generator.
    pub seed: u64,
    /// Iteration cap of the tree search; none by default, so that `max_time` alone ends it.
    pub max_iterations: Option<usize>,
    /// Wall-clock budget of the tree search (s).
    pub max_time: f64,
    /// Duration of one random control (s).
    pub step: f64,
    /// Probability of expanding a uniformly random vertex (else one of the k best).
    pub alpha: f64,
    /// How many of the vertices nearest the goal (geodesically) to choose among.
    pub k: usize,
    /// Random controls sampled per expansion; the best by heuristic that is valid is kept
    /// (1 = the paper's single random control).
    pub controls: usize,
    /// Try exact steering to the goal from vertices this close (m); default 4 × goal tolerance.
    pub connect_radius: Option<f64>,
    /// Shortcut attempts on the found path.
    pub shortcut_iterations: usize,
    /// Points of the boundary polygon used for collision checks.
    pub polygon_points: usize,
    /// Cell size of the distance field (m); default: 1/200 of the arena's longer side.
    pub grid_cell: Option<f64>,
    /// β of the improvement's cost J = T + β ∫ open fraction dt: seconds of duration the plan
    /// may give for one second of the whole boundary guarded by walls (0: duration alone;
    /// `crate::walls`).
    pub wall_preference: f64,
}

impl Default for PlannerSettings {
    fn default() -> Self {
        PlannerSettings {
            algorithm: Algorithm::Connect,
            seed: 1,
            max_iterations: None,
            max_time: 10.0,
            step: 0.5,
            alpha: 0.1,
            k: 6,
            controls: 1,
            connect_radius: None,
            shortcut_iterations: 600,
            polygon_points: 128,
            grid_cell: None,
            wall_preference: 0.0,
        }
    }
}

/// A loaded and checked scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Free text name.
    pub name: String,
    /// The file it came from.
    pub path: PathBuf,
    /// FNV-1a 64-bit hash of the file's bytes, hex.
    pub hash: String,
    /// Arena.
    pub arena: Arena,
    /// Obstacles with their display names.
    pub obstacles: Vec<(String, ObstacleShape)>,
    /// Shape model and bounds.
    pub shape: ShapeSpec,
    /// Start configuration (at rest).
    pub start: Config,
    /// Goal.
    pub goal: Goal,
    /// |u_j| ≤ u_max_j.
    pub u_max: Config,
    /// |q̇_j| ≤ v_max_j.
    pub v_max: Config,
    /// Robots.
    pub robots: Robots,
    /// Safety settings.
    pub safety: Safety,
    /// Planner settings.
    pub planner: PlannerSettings,
}

impl Scenario {
    /// Clearance the boundary keeps from obstacles and walls: body radius + tracking allowance.
    pub fn margin(&self) -> f64 {
        self.robots.radius + self.safety.tracking_allowance
    }

    /// The smallest radius of curvature the boundary may have (m; 0: no limit).
    pub fn min_turn_radius(&self) -> f64 {
        self.safety.min_turn_radius.metres(&self.robots)
    }

    /// The limit on the plan's motion bound ([`crate::motion::MotionLimit`]): constant speed,
    /// (1 − ε)·v on the boundary's speed; even spacing, (1 − ε)·V − v on the speed of the
    /// boundary plus the redistribution of its arc length, so that a robot circulating at v on
    /// top of both stays below (1 − ε) × the top speed V.
    pub fn speed_limit(&self) -> f64 {
        let eps = self.safety.speed_margin;
        match self.robots.spacing {
            Spacing::ConstantSpeed => (1.0 - eps) * self.robots.speed,
            Spacing::Even => (1.0 - eps) * self.robots.top_speed - self.robots.speed,
            Spacing::Open => {
                (1.0 - eps) * self.robots.top_speed
                    - self.robots.protected_speedup.unwrap_or(1.0) * self.robots.speed
            }
        }
    }

    /// The scenario with the robots sharing the boundary by `spacing` instead of its own
    /// `[robots] spacing` (a command line's choice), checked the same way.
    pub fn with_spacing(mut self, spacing: Spacing) -> Result<Scenario, ScenarioError> {
        self.robots.spacing = spacing;
        check_speeds(&self.robots, &self.safety).map_err(|message| ScenarioError::Invalid {
            path: self.path.clone(),
            message: format!("with --spacing {}: {message}", spacing.name()),
        })?;
        Ok(self)
    }

    /// Radius within which exact goal steering is tried.
    pub fn connect_radius(&self) -> f64 {
        self.planner
            .connect_radius
            .unwrap_or(4.0 * self.goal.tolerance)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ShapeRecord {
    model: String,
    area: Option<f64>,
    #[serde(default)]
    bounds: std::collections::BTreeMap<String, [f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StartRecord {
    q: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GoalRecord {
    center: Option<[f64; 2]>,
    tolerance: Option<f64>,
    q: Option<Coordinates>,
    q_tolerance: Option<Coordinates>,
}

/// Goal coordinates: every one in order (`[..]`), or some by name (`{ q0 = 1.0 }`).
#[derive(Deserialize)]
#[serde(untagged)]
enum Coordinates {
    List(Vec<f64>),
    Table(std::collections::BTreeMap<String, f64>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DynamicsRecord {
    u_max: Vec<f64>,
    v_max: Vec<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioRecord {
    #[serde(default)]
    name: String,
    #[serde(default)]
    description: String,
    arena: Arena,
    #[serde(default, rename = "obstacle")]
    obstacles: Vec<ObstacleRecord>,
    shape: ShapeRecord,
    start: StartRecord,
    goal: GoalRecord,
    dynamics: DynamicsRecord,
    robots: Robots,
    #[serde(default)]
    safety: Safety,
    #[serde(default)]
    planner: PlannerSettings,
}

/// Why a scenario file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// TOML syntax or a field of the wrong type (the message has line, column and what was expected).
    #[error("{}: {message}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// toml's message.
        message: String,
    },
    /// A value that parses but makes no sense.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// FNV-1a, 64 bit: a stable fingerprint of the scenario bytes recorded in plans.
pub fn fnv1a(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

impl Scenario {
    /// Reads and checks a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|error| ScenarioError::Io {
            path: path.into(),
            error,
        })?;
        Scenario::parse(&text, path)
    }

    /// Parses scenario text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Scenario, ScenarioError> {
        let record: ScenarioRecord = toml::from_str(text).map_err(|e| ScenarioError::Syntax {
            path: path.into(),
            message: e.to_string().trim_end().to_string(),
        })?;
        let invalid = |message: String| ScenarioError::Invalid {
            path: path.into(),
            message,
        };
        let model = parse_model(&record.shape).map_err(invalid)?;
        model
            .check_model()
            .map_err(|e| invalid(format!("[shape]: {e}")))?;
        let names = model.parameter_names();
        let vector = |field: &str, values: &[f64]| -> Result<Config, ScenarioError> {
            let q = model
                .pad(values)
                .map_err(|e| invalid(format!("{field}: {e} ({})", names.join(", "))))?;
            if q.iter().any(|x| !x.is_finite()) {
                return Err(invalid(format!(
                    "{field}: every entry must be a finite number"
                )));
            }
            Ok(q)
        };

        let arena = record.arena;
        if !(arena.max[0] > arena.min[0] && arena.max[1] > arena.min[1])
            || arena.min.iter().chain(&arena.max).any(|x| !x.is_finite())
        {
            return Err(invalid(
                "[arena]: `max` must be finite and above `min` in both x and y".into(),
            ));
        }

        // Parameter bounds: centre bounds default to the arena, the rest must be given unless
        // the model has a natural range (crooked egg q0 ∈ [−4, 4]).
        let (ci, cj) = model.centre_indices();
        let mut lower = [0.0; MAX_DOF];
        let mut upper = [0.0; MAX_DOF];
        for (j, name) in names.iter().enumerate() {
            let default = if j == ci {
                Some([arena.min[0], arena.max[0]])
            } else if j == cj {
                Some([arena.min[1], arena.max[1]])
            } else if matches!(model, ShapeModel::CrookedEgg { .. }) && j == 0 {
                Some([-4.0, 4.0])
            } else {
                None
            };
            let [lo, hi] = record
                .shape
                .bounds
                .get(*name)
                .copied()
                .or(default)
                .ok_or_else(|| {
                    invalid(format!(
                        "[shape.bounds]: missing `{name} = [lower, upper]` (parameters: {})",
                        names.join(", ")
                    ))
                })?;
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(invalid(format!(
                    "[shape.bounds]: `{name}` = [{lo}, {hi}] must be finite with lower ≤ upper"
                )));
            }
            (lower[j], upper[j]) = (lo, hi);
        }
        if let Some(extra) = record
            .shape
            .bounds
            .keys()
            .find(|k| !names.contains(&k.as_str()))
        {
            return Err(invalid(format!(
                "[shape.bounds]: unknown parameter `{extra}` (parameters: {})",
                names.join(", ")
            )));
        }
        for q in [&lower, &upper] {
            model
                .check(q)
                .map_err(|e| invalid(format!("[shape.bounds]: {e}")))?;
        }

        let start = vector("[start] q", &record.start.q)?;
        check_in_bounds(&model, &start, &lower, &upper)
            .map_err(|m| invalid(format!("[start] q: {m}")))?;

        let u_max = vector("[dynamics] u_max", &record.dynamics.u_max)?;
        let v_max = vector("[dynamics] v_max", &record.dynamics.v_max)?;
        if u_max[..model.dof()]
            .iter()
            .chain(&v_max[..model.dof()])
            .any(|&x| x < 0.0)
        {
            return Err(invalid("[dynamics]: u_max and v_max must be ≥ 0".into()));
        }

        let r = record.robots;
        if r.count == 0
            || !positive(r.speed)
            || !non_negative(r.radius)
            || !positive(r.k)
            || !positive(r.d)
        {
            return Err(invalid(
                "[robots]: need count ≥ 1, speed > 0, radius ≥ 0, k > 0, d > 0".into(),
            ));
        }
        if r.count > bus::MAX_ROBOTS {
            return Err(invalid(format!(
                "[robots]: count = {}: a plan carries at most {} robots",
                r.count,
                bus::MAX_ROBOTS
            )));
        }
        if !positive(r.top_speed) || !positive(r.wheel_base) {
            return Err(invalid(
                "[robots]: top_speed and wheel_base must be > 0 (m/s, m)".into(),
            ));
        }
        if r.kind == RobotKind::EPuck
            && (r.top_speed > EPUCK_TOP_SPEED * (1.0 + 1e-9) || r.wheel_base != EPUCK_WHEEL_BASE)
        {
            return Err(invalid(format!(
                "[robots]: e-pucks have a {EPUCK_WHEEL_BASE} m wheel base and reach {EPUCK_TOP_SPEED:.4} m/s (a lower top_speed may be set); for other robots set kind = \"differential-drive\" with their top_speed and wheel_base"
            )));
        }
        let s = record.safety;
        if !non_negative(s.tracking_allowance)
            || !(0.0..1.0).contains(&s.speed_margin)
            || s.min_turn_radius.metres(&r).is_nan()
            || s.min_turn_radius.metres(&r) < 0.0
            || s.protect_within.is_some_and(|x| !non_negative(x))
            || s.protect_min_length.is_some_and(|x| !non_negative(x))
        {
            return Err(invalid(
                "[safety]: tracking_allowance, min_turn_radius, protect_within and protect_min_length must be ≥ 0 and speed_margin in [0, 1)".into(),
            ));
        }
        check_speeds(&r, &s).map_err(invalid)?;
        let turn = s.min_turn_radius.metres(&r);
        if turn.is_infinite() {
            return Err(invalid(format!(
                "[safety] min_turn_radius = \"robots\": robots at speed {} m/s, their top speed, cannot turn at all",
                r.speed
            )));
        }
        let (lower, upper) = crate::turning::narrow(&model, &lower, &upper, &start, turn)
            .map_err(|m| invalid(format!("[safety] min_turn_radius: {m}")))?;
        let goal = parse_goal(record.goal, &model, &lower, &upper).map_err(invalid)?;
        let p = record.planner;
        if !positive(p.step)
            || !(0.0..=1.0).contains(&p.alpha)
            || p.k == 0
            || p.polygon_points < 16
            || !positive(p.max_time)
        {
            return Err(invalid("[planner]: need step > 0, alpha in [0, 1], k ≥ 1, controls ≥ 1, polygon_points ≥ 16, max_time > 0".into()));
        }
        if p.max_iterations == Some(0) {
            return Err(invalid(
                "[planner]: max_iterations must be ≥ 1 (leave it out for no cap)".into(),
            ));
        }
        if !non_negative(p.wall_preference) {
            return Err(invalid(format!(
                "[planner]: wall_preference must be a finite number ≥ 0 (seconds of duration per second of boundary guarded), got {}",
                p.wall_preference
            )));
        }
        if p.grid_cell.is_some_and(|c| !positive(c))
            || p.connect_radius.is_some_and(|c| !positive(c))
        {
            return Err(invalid(
                "[planner]: grid_cell and connect_radius must be positive".into(),
            ));
        }

        let mut obstacles = Vec::new();
        for (i, o) in record.obstacles.into_iter().enumerate() {
            let name = o
                .name
                .clone()
                .unwrap_or_else(|| format!("obstacle {}", i + 1));
            let shape = o
                .shape()
                .map_err(|m| invalid(format!("[[obstacle]] '{name}': {m}")))?;
            check_obstacle(&shape).map_err(|m| invalid(format!("[[obstacle]] '{name}': {m}")))?;
            obstacles.push((name, shape));
        }

        let name = if record.name.is_empty() {
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        } else {
            record.name
        };
        let _ = record.description;
        Ok(Scenario {
            name,
            path: path.into(),
            hash: fnv1a(text.as_bytes()),
            arena,
            obstacles,
            shape: ShapeSpec {
                model,
                lower,
                upper,
            },
            start,
            goal,
            u_max,
            v_max,
            robots: r,
            safety: s,
            planner: p,
        })
    }
}

/// Refused before anything moves: robots asked to go faster than they can.
fn check_speeds(r: &Robots, s: &Safety) -> Result<(), String> {
    let room = (1.0 - s.speed_margin) * r.top_speed;
    match r.spacing {
        Spacing::ConstantSpeed if r.speed > r.top_speed => Err(format!(
            "[robots]: speed = {} m/s is above the robots' top speed {:.4} m/s (set `top_speed` for robots faster than an e-puck)",
            r.speed, r.top_speed
        )),
        _ if r
            .protected_speedup
            .is_some_and(|k| !(k.is_finite() && k >= 1.0)) =>
        {
            Err(format!(
                "[robots]: protected_speedup = {} must be a number ≥ 1 (how many times as fast robots run where a wall guards the boundary)",
                r.protected_speedup.unwrap_or(f64::NAN)
            ))
        }
        Spacing::Open if r.speed * r.protected_speedup.unwrap_or(1.0) >= room => Err(format!(
            "[robots]: open spacing with protected_speedup = {} runs robots at {:.4} m/s where a wall guards the boundary, but (1 − speed_margin) × top_speed = {room:.4} m/s leaves no room for the region to move: lower `speed` or `protected_speedup`",
            r.protected_speedup.unwrap_or(1.0),
            r.speed * r.protected_speedup.unwrap_or(1.0)
        )),
        Spacing::Even | Spacing::Open if r.speed >= room => Err(format!(
            "[robots]: {} spacing circulates at speed = {} m/s on top of the boundary's motion, but (1 − speed_margin) × top_speed = {room:.4} m/s leaves no room for it: lower `speed`, or set `top_speed` for robots faster than an e-puck",
            r.spacing.name(),
            r.speed
        )),
        _ => Ok(()),
    }
}

/// `[goal]`: a centroid goal (`center`, `tolerance`), coordinate goals (`q`, `q_tolerance`:
/// all of them as a list or some by name), or both.
fn parse_goal(
    g: GoalRecord,
    model: &ShapeModel,
    lower: &Config,
    upper: &Config,
) -> Result<Goal, String> {
    let names = model.parameter_names();
    let mut coordinates = [None; MAX_DOF];
    let to_map = |field: &str, c: Coordinates| -> Result<Vec<(usize, f64)>, String> {
        match c {
            Coordinates::List(v) => {
                if v.len() != model.dof() {
                    return Err(format!(
                        "[goal] {field}: {} takes {} values ({}), got {}; name a subset as {field} = {{ {} = … }}",
                        model.name(),
                        model.dof(),
                        names.join(", "),
                        v.len(),
                        names[0]
                    ));
                }
                Ok(v.into_iter().enumerate().collect())
            }
            Coordinates::Table(t) => t
                .into_iter()
                .map(|(k, x)| {
                    names
                        .iter()
                        .position(|n| *n == k)
                        .map(|j| (j, x))
                        .ok_or_else(|| {
                            format!(
                                "[goal] {field}: unknown parameter `{k}` (parameters: {})",
                                names.join(", ")
                            )
                        })
                })
                .collect(),
        }
    };
    match (g.q, g.q_tolerance) {
        (Some(q), Some(tol)) => {
            let (q, tol) = (to_map("q", q)?, to_map("q_tolerance", tol)?);
            let given: Vec<usize> = q.iter().map(|(j, _)| *j).collect();
            let tolerated: Vec<usize> = tol.iter().map(|(j, _)| *j).collect();
            if given != tolerated {
                return Err("[goal]: `q` and `q_tolerance` must name the same parameters".into());
            }
            for ((j, x), (_, t)) in q.into_iter().zip(tol) {
                if !(x.is_finite() && t.is_finite() && t >= 0.0) {
                    return Err(format!(
                        "[goal] {}: the value must be finite and its tolerance ≥ 0",
                        names[j]
                    ));
                }
                if x < lower[j] || x > upper[j] {
                    return Err(format!(
                        "[goal] q: {} = {x} is outside its bounds [{}, {}]",
                        names[j], lower[j], upper[j]
                    ));
                }
                coordinates[j] = Some((x, t));
            }
        }
        (None, None) => {}
        _ => return Err("[goal]: `q` and `q_tolerance` must be given together".into()),
    }
    let centroid = match (g.center, g.tolerance) {
        (Some(c), Some(t)) => {
            if !(t.is_finite() && t > 0.0 && c.iter().all(|x| x.is_finite())) {
                return Err(
                    "[goal]: `center` must be finite and `tolerance` a positive number of metres"
                        .into(),
                );
            }
            Some(c)
        }
        (None, None) => None,
        _ => return Err("[goal]: `center` and `tolerance` must be given together".into()),
    };
    let (ci, cj) = model.centre_indices();
    if centroid.is_none() && (coordinates[ci].is_none() || coordinates[cj].is_none()) {
        return Err(format!(
            "[goal]: give the centroid's `center` and `tolerance`, or goals for both centre coordinates `{}` and `{}` in `q`",
            names[ci], names[cj]
        ));
    }
    if let Some(q) = (0..model.dof())
        .map(|j| coordinates[j].map(|c| c.0))
        .collect::<Option<Vec<f64>>>()
    {
        model
            .check(&model.pad(&q).map_err(|e| e.to_string())?)
            .map_err(|e| format!("[goal] q: {e}"))?;
    }
    Ok(Goal {
        centroid,
        tolerance: g.tolerance.unwrap_or(0.0),
        coordinates,
    })
}

/// A positive finite number (false for NaN).
fn positive(x: f64) -> bool {
    x > 0.0 && x.is_finite()
}

/// A non-negative finite number (false for NaN).
fn non_negative(x: f64) -> bool {
    x >= 0.0 && x.is_finite()
}

fn parse_model(record: &ShapeRecord) -> Result<ShapeModel, String> {
    let area = || {
        record
            .area
            .ok_or_else(|| format!("[shape]: model `{}` needs `area` (m²)", record.model))
    };
    Ok(match record.model.as_str() {
        "ellipse" => ShapeModel::Ellipse,
        "constant-area-ellipse" => ShapeModel::ConstantAreaEllipse { area: area()? },
        "rotated-ellipse" => ShapeModel::RotatedEllipse { area: area()? },
        "crooked-egg" => ShapeModel::CrookedEgg { area: area()? },
        other => {
            return Err(format!(
                "[shape]: unknown model `{other}`, expected one of ellipse, constant-area-ellipse, rotated-ellipse, crooked-egg"
            ));
        }
    })
}

fn check_in_bounds(
    model: &ShapeModel,
    q: &Config,
    lower: &Config,
    upper: &Config,
) -> Result<(), String> {
    model.check(q).map_err(|e: ShapeError| e.to_string())?;
    for (j, name) in model.parameter_names().iter().enumerate() {
        if q[j] < lower[j] || q[j] > upper[j] {
            return Err(format!(
                "{name} = {} is outside its bounds [{}, {}]",
                q[j], lower[j], upper[j]
            ));
        }
    }
    Ok(())
}

fn check_obstacle(o: &ObstacleShape) -> Result<(), String> {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    match o {
        ObstacleShape::Rectangle {
            center,
            size,
            angle_deg,
            ..
        } => {
            if !(finite(center)
                && angle_deg.is_finite()
                && size[0] > 0.0
                && size[1] > 0.0
                && finite(size))
            {
                return Err(
                    "a rectangle needs a finite centre and angle and a positive size".into(),
                );
            }
        }
        ObstacleShape::Circle { center, radius, .. } => {
            if !(finite(center) && *radius > 0.0 && radius.is_finite()) {
                return Err("a circle needs a finite centre and a positive radius".into());
            }
        }
        ObstacleShape::Polygon { points, .. } => {
            if points.len() < 3 || !points.iter().all(|p| finite(p)) {
                return Err("a polygon needs at least 3 finite points".into());
            }
            if crate::polygon::self_intersects(points) {
                return Err("the polygon's edges cross: it must be simple".into());
            }
        }
    }
    Ok(())
}
