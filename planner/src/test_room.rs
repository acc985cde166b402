//! A room shared by the unit tests: 10 × 10 m, a constant-area ellipse, the given obstacles
//! (TOML), robots faster than e-pucks so its motions are not what limits the tests.

use crate::map::Map;
use crate::scenario::Scenario;
use std::path::Path;

/// The room's map with `obstacles` (TOML `[[obstacle]]` tables) in it.
pub fn room(obstacles: &str) -> Map {
    let text = format!(
        r#"
[arena]
max = [10.0, 10.0]
{obstacles}
[shape]
model = "constant-area-ellipse"
area = 0.5
bounds = {{ a = [0.3, 1.0] }}
[start]
q = [0.5, 1.0, 1.0]
[goal]
center = [9.0, 9.0]
tolerance = 0.2
[dynamics]
u_max = [0.1, 0.1, 0.1]
v_max = [0.1, 0.1, 0.1]
[robots]
count = 4
speed = 0.4
kind = "differential-drive"
top_speed = 1.0
wheel_base = 0.1
"#
    );
    Map::new(&Scenario::parse(&text, Path::new("test.toml")).unwrap())
}
