//! Serpentine corridor mazes: lanes side by side, separated by walls that leave an opening at
//! alternate ends, so the region turns two right-angle corners at every opening (2, 4 or 6 in
//! all). Lanes are 1.05–1.6× as wide as the round shape's extent across them plus twice the
//! margin, openings likewise along them. The witness translates the round shape along the lane
//! centres and through the openings; the maze is laid in local (along, across) coordinates and
//! turned into the room by one of the eight axis-aligned orientations.

use super::{Common, Room};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

pub(super) fn lay(c: &Common, rng: &mut ChaCha8Rng) -> Result<(Room, String), String> {
    let kit = &c.kit;
    let m = c.margin;
    let walls_n = rng.random_range(1..=3usize);
    let lanes = walls_n + 1;
    let mut frame = super::geometry::Frame::draw(rng);
    let (ea, ec) = (frame.ea, frame.ec);
    let round = kit.round();
    let (a_lo, a_hi) = kit.extent(&round, ea);
    let (c_lo, c_hi) = kit.extent(&round, ec);
    let lane_factor = rng.random_range(1.05..1.6);
    let open_factor = rng.random_range(1.05..1.6);
    let lane = lane_factor * (c_hi - c_lo + 2.0 * m);
    let opening = open_factor * (a_hi - a_lo + 2.0 * m);
    let thickness = c.scale * rng.random_range(0.01..0.03);
    let length = c.scale;
    let width = lanes as f64 * lane + walls_n as f64 * thickness;
    if width > 1.5 * length || length < 3.0 * opening {
        return Err("the maze does not fit the room".into());
    }
    frame.room(length, width);
    let world = |a: f64, b: f64| frame.world(a, b);
    let size = frame.size;

    // Reference-point coordinates that centre the round shape's extents on a lane and an
    // opening.
    let lane_centre = |k: usize| k as f64 * (lane + thickness) + lane / 2.0 - (c_lo + c_hi) / 2.0;
    let far = length - opening / 2.0 - (a_lo + a_hi) / 2.0;
    let near = opening / 2.0 - (a_lo + a_hi) / 2.0;
    let start_along = rng.random_range(near..(length / 2.0).max(near + 1e-9));

    let mut obstacles = Vec::new();
    let mut waypoints = vec![kit.config(&round, world(start_along, lane_centre(0)))];
    for k in 0..walls_n {
        // Wall k separates lanes k and k+1; its opening is at the far end for even k.
        let far_open = k % 2 == 0;
        let (a0, a1) = if far_open {
            (0.0, length - opening)
        } else {
            (opening, length)
        };
        let b0 = (k + 1) as f64 * lane + k as f64 * thickness;
        obstacles.push((
            format!("maze wall {}", k + 1),
            frame.rect([a0, a1], [b0, b0 + thickness]),
        ));
        let at = if far_open { far } else { near };
        waypoints.push(kit.config(&round, world(at, lane_centre(k))));
        waypoints.push(kit.config(&round, world(at, lane_centre(k + 1))));
    }
    // The goal lies towards the end of the last lane away from its opening.
    let last_far = walls_n % 2 == 0;
    let goal_along = if last_far {
        rng.random_range((length / 2.0).min(far)..far)
    } else {
        rng.random_range(near..(length / 2.0).max(near + 1e-9))
    };
    waypoints.push(kit.config(&round, world(goal_along, lane_centre(walls_n))));
    let description = format!(
        "serpentine maze of {lanes} lanes ({} corners) in a {:.2} × {:.2} m room, lanes {lane_factor:.2}× and openings {open_factor:.2}× the round shape (+ margins)",
        2 * walls_n,
        size[0],
        size[1]
    );
    Ok((
        Room {
            size,
            obstacles,
            waypoints,
        },
        description,
    ))
}
