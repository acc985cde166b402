//! Hairpins: rooms where the region must turn 180°.
//!
//! Four layouts, in local (along, across) coordinates turned into the room by one of the eight
//! axis-aligned orientations:
//!
//! - `single` and `double`: two or three lanes side by side, separated by walls that leave a turn
//!   column at alternate ends. Lanes are 1.05–1.6× the thinnest shape lined up with them (plus
//!   margins), so the region runs them thin; the turn column is 1.05–1.6× the round shape's
//!   length along the lanes, so it must deform at the lane's end, cross the column and thin out
//!   again the other way.
//! - `bay`: the start lies at the closed end of a dead-end bay as narrow as the `single` lanes; the
//!   goal lies beyond the bay's closed end, reached only by backing out of the bay, turning through
//!   the column and coming back along a wider lane.
//! - `spiral`: a corridor 1.05–1.6× the round shape (plus margins) spiralling inward through 4–6
//!   right-angle corners, the goal at its inner end.
//!
//! The witness of the lane layouts runs each lane thin, pushed against the column's far wall,
//! deforms into the round shape in the column, crosses it, and thins out into the next lane; the
//! spiral's witness translates the round shape along the corridor's centre line. The suite's
//! verifier decides whether a draw is kept.

use super::geometry::{Form, Frame, ShapeKit};
use super::{Common, Room};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use region::shapes::{Config, ShapeModel};

/// Which hairpin layout a draw uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layout {
    Single,
    Double,
    Bay,
    Spiral,
}

impl Layout {
    fn name(self) -> &'static str {
        match self {
            Layout::Single => "single hairpin",
            Layout::Double => "double hairpin",
            Layout::Bay => "dead-end bay",
            Layout::Spiral => "inward spiral",
        }
    }
}

/// Extents of a form along the frame's axes: (along lo, along hi, across lo, across hi).
fn box_of(kit: &ShapeKit, frame: &Frame, f: &Form) -> [f64; 4] {
    let (a_lo, a_hi) = kit.extent(f, frame.ea);
    let (c_lo, c_hi) = kit.extent(f, frame.ec);
    [a_lo, a_hi, c_lo, c_hi]
}

/// `variant` picks the layout (the suite takes them in turn).
pub(super) fn lay(
    c: &Common,
    rng: &mut ChaCha8Rng,
    variant: usize,
) -> Result<(Room, String), String> {
    let layout = [Layout::Single, Layout::Double, Layout::Bay, Layout::Spiral][variant % 4];
    let frame = Frame::draw(rng);
    match layout {
        Layout::Spiral => spiral(c, rng, frame),
        _ => lanes(c, rng, frame, layout),
    }
}

/// Steps of a deformation in the witness: the egg's intermediate forms are not nested between
/// its end forms, so each step is placed by its own bounding box.
const MORPH_STEPS: usize = 8;

/// Appends the waypoints that deform `from` (form, along, across) into `to`, each intermediate
/// form's bounding box centred on the straight line between the two centres.
fn morph(
    kit: &ShapeKit,
    frame: &Frame,
    from: (Form, f64, f64),
    to: (Form, f64, f64),
    out: &mut Vec<Config>,
) {
    for i in 1..=MORPH_STEPS {
        let s = i as f64 / MORPH_STEPS as f64;
        let f = [
            from.0[0] + s * (to.0[0] - from.0[0]),
            from.0[1] + s * (to.0[1] - from.0[1]),
        ];
        out.push(frame.place(
            kit,
            &f,
            from.1 + s * (to.1 - from.1),
            from.2 + s * (to.2 - from.2),
        ));
    }
}

/// `single`, `double` and `bay`.
fn lanes(
    c: &Common,
    rng: &mut ChaCha8Rng,
    mut frame: Frame,
    layout: Layout,
) -> Result<(Room, String), String> {
    let kit = &c.kit;
    let m = c.margin;
    // Keep the witness's shapes a little off the walls: the verifier samples the motion.
    let keep = m + 0.03 * kit.r0;
    let thin = kit
        .thin(frame.ea)
        .ok_or("no shape lines up with the lanes")?;
    // The rotated ellipse keeps its heading through the turn: the round shape is a disc anyway.
    let round = match kit.model {
        ShapeModel::RotatedEllipse { .. } => [kit.r0, thin[1]],
        _ => kit.round(),
    };
    let tb = box_of(kit, &frame, &thin);
    let rb = box_of(kit, &frame, &round);
    let (thin_len, thin_w) = (tb[1] - tb[0], tb[3] - tb[2]);
    let (round_len, round_w) = (rb[1] - rb[0], rb[3] - rb[2]);

    let walls_n = if layout == Layout::Double { 2 } else { 1 };
    let thickness = c.scale * rng.random_range(0.01..0.03);
    let mut widths = Vec::new();
    let mut factors = Vec::new();
    for i in 0..=walls_n {
        let f = rng.random_range(1.05..1.6);
        // The bay's way back is a corridor for the round shape.
        let passing = if layout == Layout::Bay && i == 1 {
            round_w
        } else {
            thin_w
        };
        widths.push(f * (passing + 2.0 * m));
        factors.push(f);
    }
    let column_factor = rng.random_range(1.05..1.6);
    let column = column_factor * (round_len + 2.0 * m);
    let width = widths.iter().sum::<f64>() + walls_n as f64 * thickness;
    let length = c.scale;
    // Each turn column spans the two lanes beside its wall.
    if (0..walls_n).any(|k| widths[k] + thickness + widths[k + 1] < round_w + 2.0 * keep) {
        return Err("the lanes are too narrow for the round shape to turn".into());
    }
    if length < column + 2.5 * (thin_len + 2.0 * keep) || width > 1.5 * length {
        return Err("the lanes do not fit the room".into());
    }
    frame.room(length, width);

    // Lane i spans [lane_lo(i), lane_lo(i) + widths[i]] across.
    let lane_lo = |i: usize| widths[..i].iter().sum::<f64>() + i as f64 * thickness;
    let lane_mid = |i: usize| lane_lo(i) + widths[i] / 2.0;
    // The round shape in wall k's column, as near lane i as the column allows.
    let round_mid = |k: usize, i: usize| {
        let (lo, hi) = (lane_lo(k), lane_lo(k + 1) + widths[k + 1]);
        lane_mid(i).clamp(lo + round_w / 2.0 + keep, hi - round_w / 2.0 - keep)
    };
    // Thin, pushed against the wall at one end of the lanes (far: along = length).
    let pinned = |far: bool| {
        if far {
            length - keep - thin_len / 2.0
        } else {
            keep + thin_len / 2.0
        }
    };
    let deep = |rng: &mut ChaCha8Rng, far: bool| {
        let (lo, hi) = (pinned(false), pinned(true));
        let half = (lo + hi) / 2.0;
        if far {
            rng.random_range(half..hi.max(half + 1e-9))
        } else {
            rng.random_range(lo..half.max(lo + 1e-9))
        }
    };

    let mut obstacles = Vec::new();
    // Wall k's turn column is at the far end for even k.
    let start_along = deep(rng, false);
    let mut waypoints: Vec<Config> = vec![frame.place(kit, &thin, start_along, lane_mid(0))];
    for k in 0..walls_n {
        let far = k % 2 == 0;
        let (a0, a1) = if far {
            (0.0, length - column)
        } else {
            (column, length)
        };
        let b0 = lane_lo(k) + widths[k];
        obstacles.push((
            format!("hairpin wall {}", k + 1),
            frame.rect([a0, a1], [b0, b0 + thickness]),
        ));
        let turn = if far {
            length - column / 2.0
        } else {
            column / 2.0
        };
        let thin_in = (thin, pinned(far), lane_mid(k));
        let round_in = (round, turn, round_mid(k, k));
        let round_out = (round, turn, round_mid(k, k + 1));
        let thin_out = (thin, pinned(far), lane_mid(k + 1));
        waypoints.push(frame.place(kit, &thin, thin_in.1, thin_in.2));
        morph(kit, &frame, thin_in, round_in, &mut waypoints);
        waypoints.push(frame.place(kit, &round, round_out.1, round_out.2));
        morph(kit, &frame, round_out, thin_out, &mut waypoints);
    }
    // The goal lies at the last lane's closed end, away from the column it was entered by.
    let last_far = walls_n % 2 == 0;
    let goal_along = deep(rng, last_far);
    waypoints.push(frame.place(kit, &thin, goal_along, lane_mid(walls_n)));
    waypoints.dedup();
    let lanes: Vec<String> = factors.iter().map(|f| format!("{f:.2}×")).collect();
    let description = format!(
        "{} in a {:.2} × {:.2} m room: lanes {} the shape they pass (+ margins), turn column {column_factor:.2}× the round shape",
        layout.name(),
        frame.size[0],
        frame.size[1],
        lanes.join(", ")
    );
    Ok((
        Room {
            size: frame.size,
            obstacles,
            waypoints,
        },
        description,
    ))
}

/// A corridor spiralling inward: along the bottom, up the far side, back along the top, down
/// the near side and in again, one ring `pitch` further in each time round. Wall segment i is the
/// inner side of corridor leg i; the last leg has none and opens into the spiral's middle.
fn spiral(c: &Common, rng: &mut ChaCha8Rng, mut frame: Frame) -> Result<(Room, String), String> {
    let kit = &c.kit;
    let m = c.margin;
    let round = kit.round();
    let rb = box_of(kit, &frame, &round);
    let extent = (rb[1] - rb[0]).max(rb[3] - rb[2]);
    let factor = rng.random_range(1.05..1.6);
    let w = factor * (extent + 2.0 * m);
    let t = c.scale * rng.random_range(0.01..0.03);
    let corners = rng.random_range(4..=6usize);
    let length = c.scale;
    let width = c.scale * rng.random_range(0.7..1.0);
    let p = w + t;
    let ring = |i: usize| (i / 4) as f64 * p;
    // Wall segment i as [a0, a1] × [b0, b1] in local coordinates.
    let wall = |i: usize| -> ([f64; 2], [f64; 2]) {
        let r = ring(i);
        match i % 4 {
            0 => {
                let from = if i == 0 { 0.0 } else { r - p + w };
                ([from, length - r - w], [r + w, r + w + t])
            }
            1 => ([length - r - w - t, length - r - w], [r + w, width - r - w]),
            2 => ([r + w, length - r - w], [width - r - w - t, width - r - w]),
            _ => ([r + w, r + w + t], [r + p + w, width - r - w]),
        }
    };
    // The corridor's centre line turns at corner i, between legs i and i + 1.
    let corner = |i: usize| -> (f64, f64) {
        let (r, h) = (ring(i), w / 2.0);
        match i % 4 {
            0 => (length - r - h, r + h),
            1 => (length - r - h, width - r - h),
            2 => (r + h, width - r - h),
            _ => (r + h, r + p + h),
        }
    };
    for i in 0..corners {
        let (a0, b0) = corner(i);
        let (a1, b1) = corner(i + 1);
        let (a, b) = wall(i);
        if (a1 - a0).abs() + (b1 - b0).abs() < p || a[1] - a[0] < t || b[1] - b[0] < t {
            return Err("the spiral does not fit the room".into());
        }
    }
    frame.room(length, width);
    let obstacles = (0..corners)
        .map(|i| {
            let (a, b) = wall(i);
            (format!("spiral wall {}", i + 1), frame.rect(a, b))
        })
        .collect();
    let start_along = rng.random_range(w / 2.0..length / 2.0);
    let mut points = vec![(start_along, w / 2.0)];
    points.extend((0..corners).map(corner));
    let ((a0, b0), (a1, b1)) = (corner(corners - 1), corner(corners));
    points.push(((a0 + a1) / 2.0, (b0 + b1) / 2.0));
    let waypoints = points
        .into_iter()
        .map(|(a, b)| frame.place(kit, &round, a, b))
        .collect();
    let description = format!(
        "inward spiral of {corners} corners in a {:.2} × {:.2} m room, corridor {factor:.2}× the round shape (+ margins)",
        frame.size[0], frame.size[1]
    );
    Ok((
        Room {
            size: frame.size,
            obstacles,
            waypoints,
        },
        description,
    ))
}
