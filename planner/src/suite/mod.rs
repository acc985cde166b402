//! The generated benchmark suite: rooms nobody tuned the planner for.
//!
//! Every scenario is drawn from a seed (ChaCha8, so the same seed gives the same files on every
//! machine) in one of five families — walls with gaps, corridor mazes, clutter, long rooms, hairpins — at an
//! arena scale from 1 m to 20 m, for one shape model. Sizes, speeds and margins are drawn
//! relative to the scale, so a 20 m room is not a stretched 1 m one but a room of the same kind.
//!
//! Solvable by construction: each generator builds its room around a *witness*, a chain of
//! configurations joined by straight rest-to-rest moves (the thinnest shape lined up with each
//! gap, parked where the whole region can deform), and the witness is checked by the plan
//! verifier (`verify::verify`) — swept clearance, speed bound, at rest at the goal — before the
//! scenario is kept, and so must the robots' fit on the region's shortest boundary
//! (`fit::check_scenario`). A draw that fails either is redrawn, so an unsolvable scenario is a
//! bug in the generator, never a planner failure.

mod clutter;
mod gaps;
mod geometry;
mod hairpin;
mod maze;

use crate::scenario::{ObstacleShape, Scenario};
use crate::steer;
use crate::verify;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use region::boundary::Segment;
use region::shapes::Config;
use std::fmt::Write as _;
use std::path::Path;

/// A family of generated rooms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// One or two walls across the room, each with a gap 1.05–1.6× the thinnest shape's width,
    /// vertical, horizontal or at any angle.
    Gaps,
    /// A serpentine corridor maze with 2, 4 or 6 right-angle corners.
    Maze,
    /// Random convex and non-convex obstacles around a narrow free tube.
    Clutter,
    /// A long room (aspect 3–6) with 2–4 gap walls between start and goal.
    Long,
    /// 180° turns: single and double hairpins, a dead-end bay to back out of, an inward spiral.
    Hairpin,
}

impl Family {
    /// Every family.
    pub const ALL: [Family; 5] = [
        Family::Gaps,
        Family::Maze,
        Family::Clutter,
        Family::Long,
        Family::Hairpin,
    ];

    /// Name used in file names and tables.
    pub fn name(self) -> &'static str {
        match self {
            Family::Gaps => "gaps",
            Family::Maze => "maze",
            Family::Clutter => "clutter",
            Family::Long => "long",
            Family::Hairpin => "hairpin",
        }
    }

    /// Parses a family name.
    pub fn parse(name: &str) -> Option<Family> {
        Family::ALL.into_iter().find(|f| f.name() == name)
    }

    /// Whether the family makes sense for a model. Axis-aligned ellipses cannot turn to a
    /// diagonal gap, so for them the gap walls are kept axis-aligned (see `gaps`); every model
    /// takes every family.
    pub fn models(self) -> &'static [&'static str] {
        &MODELS
    }
}

/// Shape models the suite draws, by scenario name.
pub const MODELS: [&str; 4] = [
    "rotated-ellipse",
    "crooked-egg",
    "constant-area-ellipse",
    "ellipse",
];

/// Arena scales (longer side, m) the suite uses by default.
pub const SCALES: [f64; 4] = [1.0, 3.0, 10.0, 20.0];

/// One generated scenario.
#[derive(Debug, Clone)]
pub struct Generated {
    /// File stem, e.g. `gaps-rotated-ellipse-10m-0`.
    pub name: String,
    /// Family.
    pub family: Family,
    /// Model name.
    pub model: &'static str,
    /// Arena scale (m).
    pub scale: f64,
    /// The scenario file's text.
    pub toml: String,
    /// The parsed scenario.
    pub scenario: Scenario,
    /// The verified witness motion.
    pub witness: Vec<Segment>,
}

/// Why generation failed (a generator bug: every draw is retried many times).
#[derive(Debug, thiserror::Error)]
#[error("{family} / {model} at {scale} m: no solvable room in {attempts} draws ({last})")]
pub struct GenError {
    family: &'static str,
    model: &'static str,
    scale: f64,
    attempts: usize,
    last: String,
}

/// What every family's layout produces before the common checks.
pub(crate) struct Room {
    /// Arena size (min is the origin).
    pub size: [f64; 2],
    /// Obstacles.
    pub obstacles: Vec<(String, ObstacleShape)>,
    /// Witness waypoints (full configurations); the first is the start, the last the goal.
    pub waypoints: Vec<Config>,
}

/// The draws that every family shares: region size, margins, speeds, dynamics.
pub(crate) struct Common {
    /// Scale (m).
    pub scale: f64,
    /// Clearance margin (m): body radius + tracking allowance.
    pub margin: f64,
    /// Robot speed (m/s).
    pub speed: f64,
    /// Shape model, bounds and helpers.
    pub kit: geometry::ShapeKit,
    /// Rate limit of length coordinates (m/s).
    pub length_rate: f64,
    /// Rate limit of angles and the egg's form parameter (1/s).
    pub form_rate: f64,
    /// Seconds to reach full rate.
    pub ramp_time: f64,
}

impl Common {
    /// `size`: the range of the region's equivalent-disc radius, as a fraction of the scale.
    /// `None` when the robots drawn are too fast to follow any form but the disc's.
    fn draw(model: &str, scale: f64, size: (f64, f64), rng: &mut ChaCha8Rng) -> Option<Common> {
        let margin = (0.005 * scale).clamp(0.02, 0.1);
        let speed = scale * rng.random_range(0.025..0.05);
        let r0 = scale * rng.random_range(size.0..size.1);
        let thin = rng.random_range(0.45..0.7);
        let (length_rate, form_rate, ramp_time) = (
            scale / 10.0 * rng.random_range(0.2..0.5),
            rng.random_range(0.1..0.5),
            rng.random_range(0.5..3.0),
        );
        // The scenario asks for the robots' own turn limit (`min_turn_radius = "robots"`).
        let turn = crate::turning::robot_turn_radius(
            scale * crate::scenario::EPUCK_WHEEL_BASE,
            scale * crate::scenario::EPUCK_TOP_SPEED,
            speed,
        );
        Some(Common {
            scale,
            margin,
            speed,
            kit: geometry::ShapeKit::new(model, r0, thin, turn)?,
            length_rate,
            form_rate,
            ramp_time,
        })
    }
}

fn fmt_f(x: f64) -> String {
    // Shortest text that reads back as the same f64.
    let s = format!("{x:?}");
    if s.contains('.') || s.contains('e') {
        s
    } else {
        format!("{s}.0")
    }
}

fn fmt_v(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|&x| fmt_f(x)).collect();
    format!("[{}]", items.join(", "))
}

/// The scenario file of a room.
fn to_toml(name: &str, description: &str, c: &Common, room: &Room) -> String {
    let kit = &c.kit;
    let dof = kit.model.dof();
    let start = &room.waypoints[0];
    let last = room.waypoints[room.waypoints.len() - 1];
    let goal = kit.model.centroid(&last);
    let (v, u) = kit.dynamics(c);
    let mut t = String::new();
    let _ = writeln!(t, "# {description}");
    let _ = writeln!(
        t,
        "# Generated by `planner suite`; solvable: a witness motion passes `planner verify`."
    );
    let _ = writeln!(t, "name = \"{name}\"\n");
    let _ = writeln!(
        t,
        "[arena]\nmin = [0.0, 0.0]\nmax = {}\n",
        fmt_v(&room.size)
    );
    for (oname, o) in &room.obstacles {
        let _ = writeln!(t, "[[obstacle]]\nname = \"{oname}\"");
        match o {
            ObstacleShape::Rectangle {
                center,
                size,
                angle_deg,
            } => {
                let _ = writeln!(
                    t,
                    "type = \"rectangle\"\ncenter = {}\nsize = {}\nangle_deg = {}",
                    fmt_v(center),
                    fmt_v(size),
                    fmt_f(*angle_deg)
                );
            }
            ObstacleShape::Circle { center, radius } => {
                let _ = writeln!(
                    t,
                    "type = \"circle\"\ncenter = {}\nradius = {}",
                    fmt_v(center),
                    fmt_f(*radius)
                );
            }
            ObstacleShape::Polygon { points } => {
                let pts: Vec<String> = points.iter().map(|p| fmt_v(p)).collect();
                let _ = writeln!(t, "type = \"polygon\"\npoints = [{}]", pts.join(", "));
            }
        }
        t.push('\n');
    }
    let _ = writeln!(t, "[shape]\nmodel = \"{}\"", kit.model.name());
    if let Some(area) = kit.model.area_constant() {
        let _ = writeln!(t, "area = {}", fmt_f(area));
    }
    let bounds = kit.bounds_toml();
    if !bounds.is_empty() {
        let _ = writeln!(t, "bounds = {{ {bounds} }}");
    }
    let _ = writeln!(t, "\n[start]\nq = {}\n", fmt_v(&start[..dof]));
    let _ = writeln!(
        t,
        "[goal]\ncenter = {}\ntolerance = {}\n",
        fmt_v(&[goal.x, goal.y]),
        fmt_f((0.015 * c.scale).max(0.02))
    );
    let _ = writeln!(
        t,
        "[dynamics]\nu_max = {}\nv_max = {}\n",
        fmt_v(&u[..dof]),
        fmt_v(&v[..dof])
    );
    // Four robots, or as many as leave a body's width or more between neighbours on the
    // shortest boundary the region can have (a tiny region in a small room holds fewer).
    let radius = 0.7 * c.margin;
    let shortest = match kit.model {
        region::shapes::ShapeModel::Ellipse => {
            2.0 * std::f64::consts::PI * kit.lo[0].min(kit.lo[1])
        }
        _ => 2.0 * std::f64::consts::PI * kit.r0,
    };
    let count = ((shortest / (4.0 * radius)).floor() as usize).clamp(1, 4);
    // Robots scaled with the room, an e-puck's top speed and wheel base per metre of scale: at
    // 1 m they are e-pucks, elsewhere differential-drive robots as fast for their room.
    let _ = writeln!(
        t,
        "[robots]\ncount = {count}\nspeed = {}\nradius = {}\nkind = \"differential-drive\"\ntop_speed = {}\nwheel_base = {}\n",
        fmt_f(c.speed),
        fmt_f(radius),
        fmt_f(c.scale * crate::scenario::EPUCK_TOP_SPEED),
        fmt_f(c.scale * crate::scenario::EPUCK_WHEEL_BASE)
    );
    let _ = writeln!(
        t,
        "[safety]\ntracking_allowance = {}\nspeed_margin = 0.1\nmin_turn_radius = \"robots\"",
        fmt_f(0.3 * c.margin)
    );
    t
}

/// The witness as segments: straight rest-to-rest moves between the waypoints.
fn witness_motion(scenario: &Scenario, waypoints: &[Config]) -> Result<Vec<Segment>, String> {
    let model = scenario.shape.model;
    let motion = crate::motion::MotionLimit::new(scenario);
    let mut out: Vec<Segment> = Vec::new();
    for w in waypoints.windows(2) {
        let moves = steer::straight_limited(
            &model,
            &w[0],
            &w[1],
            &scenario.u_max,
            &scenario.v_max,
            &motion,
        )
        .ok_or("a witness move has no rate to move with")?;
        let t0 = out.last().map_or(0.0, |s| s.t1());
        out.extend(moves.into_iter().map(|mut s| {
            s.t0 += t0;
            s
        }));
    }
    if out.is_empty() {
        return Err("the witness does not move".into());
    }
    Ok(out)
}

/// Generates one scenario of `family` for `model` at `scale`, the `index`-th of its kind under
/// `seed`.
pub fn generate(
    family: Family,
    model: &'static str,
    scale: f64,
    seed: u64,
    index: usize,
) -> Result<Generated, GenError> {
    // One stream per (family, model, scale, index), independent of which others are generated.
    let fold = |key: u64, bytes: &mut dyn Iterator<Item = u8>| {
        bytes.fold(key, |k, b| (k ^ b as u64).wrapping_mul(0x0100_0000_01b3))
    };
    let kind = fold(
        seed ^ 0x5355_4954_4500_0000,
        &mut family
            .name()
            .bytes()
            .chain(model.bytes())
            .chain(scale.to_bits().to_le_bytes()),
    );
    let key = fold(kind, &mut (index as u64).to_le_bytes().into_iter());
    // Families with several layouts take them in turn by index, from a start that differs by
    // model and scale, so that any `--per-family` draws them evenly.
    let variant = index.wrapping_add((kind >> 32) as usize);
    let mut rng = ChaCha8Rng::seed_from_u64(key);
    let name = format!("{}-{model}-{}m-{index}", family.name(), fmt_scale(scale));
    const ATTEMPTS: usize = 200;
    let mut last = String::new();
    for _ in 0..ATTEMPTS {
        // Long rooms hold smaller regions: they must park in a room a few times narrower.
        let size = if family == Family::Long {
            (0.02, 0.04)
        } else {
            (0.035, 0.07)
        };
        let Some(common) = Common::draw(model, scale, size, &mut rng) else {
            last = "the robots drawn cannot turn as tightly as any form but the disc's".into();
            continue;
        };
        let laid = match family {
            Family::Gaps => gaps::lay(&common, &mut rng, false),
            Family::Long => gaps::lay(&common, &mut rng, true),
            Family::Maze => maze::lay(&common, &mut rng),
            Family::Clutter => clutter::lay(&common, &mut rng),
            Family::Hairpin => hairpin::lay(&common, &mut rng, variant),
        };
        let (room, description) = match laid {
            Ok(r) => r,
            Err(why) => {
                last = why;
                continue;
            }
        };
        let toml = to_toml(&name, &description, &common, &room);
        let scenario = match Scenario::parse(&toml, Path::new(&format!("{name}.toml"))) {
            Ok(s) => s,
            Err(e) => {
                last = e.to_string();
                continue;
            }
        };
        // Solvable means the robots fit on the region too.
        if let Some(why) = crate::fit::check_scenario(&scenario) {
            last = why;
            continue;
        }
        let witness = match witness_motion(&scenario, &room.waypoints) {
            Ok(w) => w,
            Err(e) => {
                last = e;
                continue;
            }
        };
        let report = verify::verify(&scenario, &witness);
        if !report.passed() {
            last = format!("witness fails: {}", report.failures.join("; "));
            continue;
        }
        return Ok(Generated {
            name,
            family,
            model,
            scale,
            toml,
            scenario,
            witness,
        });
    }
    Err(GenError {
        family: family.name(),
        model,
        scale,
        attempts: ATTEMPTS,
        last,
    })
}

fn fmt_scale(scale: f64) -> String {
    if scale.fract() == 0.0 {
        format!("{scale:.0}")
    } else {
        format!("{scale}").replace('.', "p")
    }
}

/// The fixed members: the repository's own scenarios (which include the paper's two).
pub const FIXED: [(&str, &str); 3] = [
    ("epuck_lab", crate::scenario::EPUCK_LAB),
    (
        "paper_ellipse",
        include_str!("../../../scenarios/paper_ellipse.toml"),
    ),
    (
        "paper_egg_maze",
        include_str!("../../../scenarios/paper_egg_maze.toml"),
    ),
];

#[cfg(test)]
mod tests;
