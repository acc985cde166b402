//! Shared scenario builders for the planner's tests.

use planner::scenario::Scenario;
use std::path::{Path, PathBuf};

/// A scenario file from `scenarios/`.
pub fn scenario_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name)
}

/// Loads a scenario from `scenarios/`.
pub fn load(name: &str) -> Scenario {
    Scenario::load(&scenario_file(name)).unwrap()
}

/// A 2 × 2 m room with a constant-area ellipse (0.05 m², start a disc of radius 0.126 m at
/// (0.4, 0.4)), robots circulating at 0.2 m/s (0.5 m/s differential-drive robots, evenly
/// spaced) and the given extra TOML (obstacles, overrides).
pub fn room(extra: &str, goal: [f64; 2]) -> Scenario {
    let text = format!(
        r#"
[arena]
max = [2.0, 2.0]
{extra}
[shape]
model = "rotated-ellipse"
area = 0.05
bounds = {{ a = [0.06, 0.3], phi = [-7.0, 7.0] }}
[start]
q = [0.126, 0.4, 0.4, 0.0]
[goal]
center = [{}, {}]
tolerance = 0.05
[dynamics]
u_max = [0.02, 0.05, 0.05, 0.2]
v_max = [0.03, 0.08, 0.08, 0.3]
[robots]
count = 4
speed = 0.2
kind = "differential-drive"
top_speed = 0.5
wheel_base = 0.05
[planner]
max_iterations = 20000
max_time = 20.0
controls = 3
polygon_points = 64
"#,
        goal[0], goal[1]
    );
    Scenario::parse(&text, Path::new("room.toml")).unwrap()
}
