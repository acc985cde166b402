//! Poses that jump (docs/camera.md "Poses that jump"): a robot cannot move farther between two
//! frames than its top speed × the time between their capture stamps, plus the detector's noise.
//! A pose beyond that is not published: it is held, and the robot is reported not visible in its
//! frame, until [`CONFIRM_FRAMES`] consecutive frames agree on the new place (each within reach
//! of the one before). A stray datagram or a misread marker thus never reaches a tracker, while
//! a robot really carried elsewhere is back after a few frames.

use clap::Args;

/// The e-puck's top speed (m/s): 1000 steps/s of 0.129 mm, as its firmware clamps.
pub const EPUCK_TOP_SPEED: f64 = 0.129;

/// Default noise allowance (m): a detector's jitter is millimetres; a marker misread by a
/// centimetre or two must not hold a robot.
pub const DEFAULT_ALLOWANCE: f64 = 0.05;

/// Frames that must agree on a new place, the first included, before it is published.
pub const CONFIRM_FRAMES: u32 = 3;

/// `--top-speed`, `--jump-allowance`: how far a robot can move between frames.
#[derive(Args, Debug, Clone, Copy)]
pub struct MotionArgs {
    /// Fastest a robot moves (m/s): a pose farther from the last than this × the time between
    /// capture stamps + --jump-allowance is held until the next frames confirm it (counted as
    /// `jumps`). Default: the e-puck's.
    #[arg(long, default_value_t = EPUCK_TOP_SPEED, value_parser = bus::args::positive, allow_negative_numbers = true)]
    pub top_speed: f64,
    /// Detector noise allowed on top of the reach (m).
    #[arg(long, default_value_t = DEFAULT_ALLOWANCE, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
    pub jump_allowance: f64,
}

impl Default for MotionArgs {
    fn default() -> MotionArgs {
        MotionArgs {
            top_speed: EPUCK_TOP_SPEED,
            jump_allowance: DEFAULT_ALLOWANCE,
        }
    }
}

impl MotionArgs {
    /// As command-line arguments (for `lab run`, which passes them on).
    pub fn to_args(&self) -> Vec<String> {
        vec![
            "--top-speed".into(),
            self.top_speed.to_string(),
            "--jump-allowance".into(),
            self.jump_allowance.to_string(),
        ]
    }
}

#[derive(Clone, Copy)]
struct Place {
    x: f64,
    y: f64,
    t_ns: u64,
}

struct Robot {
    id: u32,
    published: Place,
    /// A new place being confirmed, and how many frames agreed on it.
    candidate: Option<(Place, u32)>,
}

/// The last published place of every robot.
pub struct Jumps {
    motion: MotionArgs,
    robots: Vec<Robot>,
}

impl Jumps {
    /// Robots move at most `motion.top_speed`.
    pub fn new(motion: MotionArgs) -> Jumps {
        Jumps {
            motion,
            robots: Vec::new(),
        }
    }

    fn within(&self, from: Place, to: Place) -> bool {
        let dt = to.t_ns.saturating_sub(from.t_ns) as f64 * 1e-9;
        let reach = self.motion.top_speed * dt + self.motion.jump_allowance;
        (to.x - from.x).hypot(to.y - from.y) <= reach
    }

    /// Whether robot `id` seen at (`x`, `y`) in the frame captured at `t_ns` is published;
    /// false: held.
    pub fn check(&mut self, id: u32, x: f64, y: f64, t_ns: u64) -> bool {
        let here = Place { x, y, t_ns };
        let Some(k) = self.robots.iter().position(|r| r.id == id) else {
            // The first sighting has nothing to be compared with.
            self.robots.push(Robot {
                id,
                published: here,
                candidate: None,
            });
            return true;
        };
        let r = &self.robots[k];
        if self.within(r.published, here) {
            let r = &mut self.robots[k];
            (r.published, r.candidate) = (here, None);
            return true;
        }
        let agreed = match r.candidate {
            Some((c, n)) if self.within(c, here) => n + 1,
            _ => 1,
        };
        let r = &mut self.robots[k];
        if agreed >= CONFIRM_FRAMES {
            (r.published, r.candidate) = (here, None);
            true
        } else {
            r.candidate = Some((here, agreed));
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn epuck() -> Jumps {
        Jumps::new(MotionArgs {
            top_speed: EPUCK_TOP_SPEED,
            jump_allowance: DEFAULT_ALLOWANCE,
        })
    }

    #[test]
    fn motion_within_reach_passes_and_a_one_metre_jump_is_held() {
        let mut j = epuck();
        // 30 fps at top speed, with noise.
        for k in 0..30u64 {
            let x =
                0.2 + EPUCK_TOP_SPEED * (k as f64 / 30.0) + if k % 2 == 0 { 0.01 } else { -0.01 };
            assert!(j.check(0, x, 0.5, k * 33 * MS), "frame {k}");
        }
        // One stray frame 1 m away, then the true place again: the stray is never published.
        assert!(!j.check(0, 1.5, 0.5, 30 * 33 * MS));
        assert!(j.check(0, 0.33, 0.5, 31 * 33 * MS));
        // Another robot is its own.
        assert!(j.check(1, 1.0, 1.0, 31 * 33 * MS));
    }

    #[test]
    fn a_robot_really_carried_elsewhere_is_published_once_frames_agree() {
        let mut j = epuck();
        assert!(j.check(0, 0.2, 0.2, 0));
        let t = |k: u64| 1000 * MS + k * 33 * MS;
        assert!(!j.check(0, 1.2, 0.2, t(0)));
        assert!(!j.check(0, 1.2, 0.2, t(1)));
        assert!(j.check(0, 1.2, 0.2, t(2)), "the third frame confirms");
        assert!(j.check(0, 1.201, 0.2, t(3)));
        // Frames that disagree with each other never confirm.
        for k in 4..20 {
            let x = if k % 2 == 0 { 0.2 } else { 0.6 };
            assert!(!j.check(0, x, 0.8, t(k)), "frame {k}");
        }
        // Long unseen: the reach grows with the time since.
        assert!(j.check(0, 0.2, 0.2, t(20) + 10_000 * MS));
    }
}
