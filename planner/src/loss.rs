//! Watching for lost robots while the plan runs, and confirming that a lost robot has stopped.
//!
//! A robot is lost when its link is down longer than the timeout (no `Active` status from the
//! driver, after it had one), when the camera keeps sending frames but not seeing it for longer
//! than the timeout, when the driver reports its battery low, or when an operator retires it.
//! Once lost, its tracker stops it; the fleet may re-space without it only when that stop is
//! confirmed: by the driver (a zero-speed command written after the loss, answered by the
//! robot), by the camera (it stands still for a second), or because it is outside the arena.
//! A robot whose link died while its wheels turn (the firmware keeps its last speeds) is none of
//! these, and the caller stops everyone.

use crate::scenario::Arena;
use bus::{LinkState, LinkStatus, LossCause, PoseFrame, RobotPose};
use nalgebra::Vector2;
use std::collections::{BTreeMap, VecDeque};

/// A robot standing still: the mean of its camera positions over the second half of
/// [`STILL_WINDOW`] is within this of the first half's (m). Four standard deviations of that
/// difference with 2 mm of camera noise at 30 Hz; a robot creeping at 6 mm/s moves it as much.
pub const STILL_DRIFT: f64 = 0.003;
/// How long the camera must see it still (s).
pub const STILL_WINDOW: f64 = 1.0;
/// A lost robot confirmed stopped, with no link to stop it again, that the camera then sees this
/// far from where it stopped is moving after all (m): one creeping below what [`STILL_DRIFT`]
/// tells from standing still goes on at its last wheel speeds. Ten times the camera's noise.
pub const BODY_DRIFT: f64 = 0.02;
/// A lost robot is back when it has been healthy this long (s): seen by the camera, its link
/// up, its battery not low and, retired by an operator, allowed back (`lab retire --rejoin`).
pub const BACK_HOLD: f64 = 2.0;
/// Frames further apart than this break a robot's being seen "all along" (s).
const SEEN_GAP: f64 = 0.3;
/// The camera counts as working when its newest frame is at most this old (s); a camera that
/// sends nothing loses every robot at once, which is the camera's fault (the trackers hold).
const CAMERA_ALIVE: f64 = 0.3;

/// How the planner watches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossSettings {
    /// Link down or robot unseen for longer than this loses the robot (s).
    pub timeout: f64,
    /// A lost robot not confirmed stopped within this stops everyone (s).
    pub confirm_timeout: f64,
}

impl Default for LossSettings {
    fn default() -> Self {
        LossSettings {
            timeout: 1.0,
            confirm_timeout: 3.0,
        }
    }
}

/// A robot found lost.
#[derive(Debug, Clone, PartialEq)]
pub struct Loss {
    /// Robot id.
    pub robot: u32,
    /// Why.
    pub cause: LossCause,
    /// In words, with the numbers.
    pub why: String,
}

/// How a lost robot is known to be harmless.
#[derive(Debug, Clone, PartialEq)]
pub enum Stopped {
    /// Standing at this centre (the driver or the camera says so).
    At(Option<Vector2<f64>>, String),
    /// Outside the arena: nothing to avoid.
    Outside(String),
}

#[derive(Debug, Default)]
struct Robot {
    last_seen_ns: Option<u64>,
    /// Since when the camera has seen it without a break longer than [`SEEN_GAP`].
    seen_since_ns: Option<u64>,
    /// Its newest visible pose.
    last_pose: Option<RobotPose>,
    last_active_ns: Option<u64>,
    /// Since when its link has been active without a break longer than the timeout.
    active_since_ns: Option<u64>,
    battery: Option<u32>,
    /// The driver's latest word on its battery.
    battery_low: bool,
    retire_asked: bool,
    rejoin_asked: bool,
    /// Why it was lost, while it is.
    lost: Option<LossCause>,
    /// Since when it has been healthy, while lost.
    healthy_since_ns: Option<u64>,
    /// Visible poses of the last two windows (capture ns, centre).
    poses: VecDeque<(u64, Vector2<f64>)>,
    /// The last zero-speed command the robot answered (wire write ns).
    last_stop_written_ns: Option<u64>,
}

/// The fleet as the planner sees it while the plan runs.
#[derive(Debug)]
pub struct Watch {
    settings: LossSettings,
    arena: Arena,
    robots: BTreeMap<u32, Robot>,
    newest_frame_ns: Option<u64>,
    /// Robots and links are timed from here (the plan's start), not from the start of time.
    since_ns: u64,
}

impl Watch {
    /// Watches robots `ids` from monotonic `since_ns`.
    pub fn new(ids: &[u32], settings: LossSettings, arena: Arena, since_ns: u64) -> Watch {
        Watch {
            settings,
            arena,
            robots: ids.iter().map(|&id| (id, Robot::default())).collect(),
            newest_frame_ns: None,
            since_ns,
        }
    }

    /// A pose frame.
    pub fn frame(&mut self, f: &PoseFrame) {
        self.newest_frame_ns = Some(self.newest_frame_ns.unwrap_or(0).max(f.capture_ns));
        let keep = (2.0 * STILL_WINDOW * 1e9) as u64;
        for (&id, r) in &mut self.robots {
            if let Some(p) = f.visible(id) {
                let gap = (SEEN_GAP * 1e9) as u64;
                if r.last_seen_ns.is_none_or(|s| f.capture_ns > s + gap) {
                    r.seen_since_ns = Some(f.capture_ns);
                }
                r.last_seen_ns = Some(r.last_seen_ns.unwrap_or(0).max(f.capture_ns));
                r.last_pose = Some(*p);
                r.poses.push_back((f.capture_ns, Vector2::new(p.x, p.y)));
                while r.poses.front().is_some_and(|q| q.0 + keep < f.capture_ns) {
                    r.poses.pop_front();
                }
            }
        }
    }

    /// A link status from the driver, received at monotonic `received_ns`.
    pub fn link(&mut self, l: &LinkStatus, received_ns: u64) {
        let Some(r) = self.robots.get_mut(&l.robot_id) else {
            return;
        };
        if l.state() == Ok(LinkState::Active) {
            let timeout = (self.settings.timeout * 1e9) as u64;
            if r.last_active_ns.is_none_or(|a| received_ns > a + timeout) {
                r.active_since_ns = Some(received_ns);
            }
            r.last_active_ns = Some(received_ns);
            if (l.left, l.right) == (0, 0) {
                r.last_stop_written_ns = Some(l.wire_write_ns);
            }
        }
        if l.battery_raw != 0 {
            r.battery = Some(l.battery_raw);
        }
        r.battery_low = l.battery_low != 0;
    }

    /// An operator's request to retire robot `id`; false when no such robot escorts.
    pub fn retire(&mut self, id: u32) -> bool {
        match self.robots.get_mut(&id) {
            Some(r) if r.lost.is_none() => {
                r.retire_asked = true;
                true
            }
            _ => false,
        }
    }

    /// An operator's word that robot `id`, which an operator retired, may come back; false when
    /// it is not such a robot.
    pub fn allow_back(&mut self, id: u32) -> bool {
        match self.robots.get_mut(&id) {
            Some(r) if r.lost == Some(LossCause::Operator) => {
                r.rejoin_asked = true;
                true
            }
            _ => false,
        }
    }

    /// The lost robots that have been back (healthy) for [`BACK_HOLD`] at monotonic `now_ns`,
    /// with their newest pose. Call it every tick: it is what times their health.
    pub fn back(&mut self, now_ns: u64) -> Vec<(u32, RobotPose)> {
        let hold = (BACK_HOLD * 1e9) as u64;
        let timeout = (self.settings.timeout * 1e9) as u64;
        let fresh = (SEEN_GAP * 1e9) as u64;
        let mut out = Vec::new();
        for (&id, r) in &mut self.robots {
            let Some(cause) = r.lost else { continue };
            let seen = r.last_seen_ns.is_some_and(|s| now_ns <= s + fresh);
            // A robot that never had a link (no driver reports on it) is judged by the camera.
            let linked = r.last_active_ns.is_none_or(|a| now_ns <= a + timeout);
            let allowed = cause != LossCause::Operator || r.rejoin_asked;
            if !(seen && linked && !r.battery_low && allowed) {
                r.healthy_since_ns = None;
                continue;
            }
            // Healthy from the latest of: seen again, link up again, allowed back.
            let since = *r.healthy_since_ns.get_or_insert(now_ns);
            let since = since.max(r.seen_since_ns.unwrap_or(0)).max(
                r.active_since_ns
                    .filter(|_| r.last_active_ns.is_some())
                    .unwrap_or(0),
            );
            if now_ns >= since + hold
                && let Some(p) = r.last_pose
            {
                out.push((id, p));
            }
        }
        out
    }

    /// Robot `id` escorts again: it may be lost again.
    pub fn rejoined(&mut self, id: u32) {
        if let Some(r) = self.robots.get_mut(&id) {
            r.lost = None;
            r.retire_asked = false;
            r.rejoin_asked = false;
            r.healthy_since_ns = None;
        }
    }

    /// The robots lost since the last call, at monotonic `now_ns` (each reported once).
    pub fn losses(&mut self, now_ns: u64) -> Vec<Loss> {
        let timeout_ns = (self.settings.timeout * 1e9) as u64;
        let camera_alive = self
            .newest_frame_ns
            .is_some_and(|t| now_ns.saturating_sub(t) as f64 * 1e-9 <= CAMERA_ALIVE);
        let since = self.since_ns;
        let timeout = self.settings.timeout;
        let mut out = Vec::new();
        for (&robot, r) in &mut self.robots {
            if r.lost.is_some() {
                continue;
            }
            let unseen = now_ns.saturating_sub(r.last_seen_ns.unwrap_or(since).max(since));
            let loss = if r.retire_asked {
                Some((LossCause::Operator, "retired by an operator".to_string()))
            } else if r.battery_low {
                Some((
                    LossCause::Battery,
                    format!(
                        "battery low (reads {})",
                        r.battery.map_or("nothing".into(), |b| b.to_string())
                    ),
                ))
            } else if let Some(active) = r.last_active_ns
                && now_ns.saturating_sub(active) > timeout_ns
            {
                Some((
                    LossCause::Link,
                    format!(
                        "link down for {:.1} s (timeout {timeout} s)",
                        now_ns.saturating_sub(active) as f64 * 1e-9
                    ),
                ))
            } else if camera_alive && unseen > timeout_ns {
                Some((
                    LossCause::Camera,
                    format!(
                        "not seen by the camera for {:.1} s (timeout {timeout} s)",
                        unseen as f64 * 1e-9
                    ),
                ))
            } else {
                None
            };
            if let Some((cause, why)) = loss {
                r.lost = Some(cause);
                out.push(Loss { robot, cause, why });
            }
        }
        out
    }

    /// Whether lost robot `id` is known to be stopped (or gone) since monotonic `lost_ns`.
    pub fn stopped(&self, id: u32, lost_ns: u64) -> Option<Stopped> {
        let r = self.robots.get(&id)?;
        let last = r.poses.back().copied();
        if let Some((_, p)) = last
            && !self.inside_arena(p)
        {
            return Some(Stopped::Outside(format!(
                "its centre ({:.3}, {:.3}) is outside the arena",
                p.x, p.y
            )));
        }
        if let Some(t) = r.last_stop_written_ns
            && t >= lost_ns
        {
            return Some(Stopped::At(
                last.map(|x| x.1),
                "the driver wrote it a stop and it answered".into(),
            ));
        }
        let window = (STILL_WINDOW * 1e9) as u64;
        let recent: Vec<Vector2<f64>> = r
            .poses
            .iter()
            .filter(|q| q.0 >= lost_ns && last.is_some_and(|l| q.0 + window >= l.0))
            .map(|q| q.1)
            .collect();
        let spans = r
            .poses
            .iter()
            .find(|q| q.0 >= lost_ns)
            .zip(last)
            .is_some_and(|(a, b)| b.0 - a.0 >= window);
        if spans && recent.len() >= 4 {
            let mean = |ps: &[Vector2<f64>]| ps.iter().sum::<Vector2<f64>>() / ps.len() as f64;
            let (a, b) = recent.split_at(recent.len() / 2);
            if (mean(b) - mean(a)).norm() <= STILL_DRIFT {
                return Some(Stopped::At(
                    Some(mean(&recent)),
                    format!("the camera sees it standing still for {STILL_WINDOW} s"),
                ));
            }
        }
        None
    }

    /// Where robot `id` stands now: the mean of its camera positions over the last half of
    /// [`STILL_WINDOW`] (noise averages out, as in [`Watch::stopped`]), when it was seen then.
    pub fn settled_position(&self, id: u32) -> Option<Vector2<f64>> {
        let r = self.robots.get(&id)?;
        let last = r.poses.back()?.0;
        let half = (0.5 * STILL_WINDOW * 1e9) as u64;
        let recent: Vec<Vector2<f64>> = r
            .poses
            .iter()
            .filter(|q| q.0 + half >= last)
            .map(|q| q.1)
            .collect();
        Some(recent.iter().sum::<Vector2<f64>>() / recent.len() as f64)
    }

    /// Whether the driver reports robot `id`'s link alive at `now_ns` (within the loss timeout),
    /// so that a stop written to it reaches it.
    pub fn linked(&self, id: u32, now_ns: u64) -> bool {
        let timeout = (self.settings.timeout * 1e9) as u64;
        self.robots
            .get(&id)
            .and_then(|r| r.last_active_ns)
            .is_some_and(|a| now_ns <= a + timeout)
    }

    /// Where the camera last saw robot `id`, when that is inside the arena.
    pub fn last_position(&self, id: u32) -> Option<Vector2<f64>> {
        let p = self.robots.get(&id)?.poses.back()?.1;
        self.inside_arena(p).then_some(p)
    }

    /// Whether lost robot `id` moved on the camera since `lost_ns` (for the log, when it cannot
    /// be confirmed stopped).
    pub fn travel_since(&self, id: u32, lost_ns: u64) -> Option<f64> {
        let r = self.robots.get(&id)?;
        let first = r.poses.iter().find(|q| q.0 >= lost_ns)?;
        let last = r.poses.back()?;
        Some((last.1 - first.1).norm())
    }

    fn inside_arena(&self, p: Vector2<f64>) -> bool {
        let a = self.arena;
        p.x >= a.min[0] && p.x <= a.max[0] && p.y >= a.min[1] && p.y <= a.max[1]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::RobotPose;

    const MS: u64 = 1_000_000;

    fn arena() -> Arena {
        Arena {
            min: [0.0, 0.0],
            max: [1.5, 1.25],
        }
    }

    /// Robots 0 and 1 at x0 and x1 (None: not visible), captured at `t`.
    fn frame(t: u64, at: [Option<f64>; 2]) -> PoseFrame {
        let mut f = PoseFrame {
            capture_ns: t,
            count: 2,
            ..Default::default()
        };
        for (i, x) in at.iter().enumerate() {
            f.robots[i] = RobotPose {
                id: i as u32,
                visible: u32::from(x.is_some()),
                x: x.unwrap_or(0.0),
                y: 0.5,
                ..Default::default()
            };
        }
        f
    }

    fn status(id: u32, state: LinkState, wheels: i16, written: u64) -> LinkStatus {
        LinkStatus {
            robot_id: id,
            state: state.code(),
            left: wheels,
            right: wheels,
            wire_write_ns: written,
            ..Default::default()
        }
    }

    #[test]
    fn a_robot_the_camera_stops_seeing_is_lost_after_the_timeout_and_only_then() {
        let mut w = Watch::new(&[0, 1], LossSettings::default(), arena(), 0);
        for k in 0..60 {
            let t = k * 33 * MS;
            // Robot 1 unseen from 0.5 s on.
            let one = (t < 500 * MS).then_some(0.6);
            w.frame(&frame(t, [Some(0.4), one]));
            let lost = w.losses(t);
            if t < 1_500 * MS {
                assert!(lost.is_empty(), "{t}: {lost:?}");
            } else if !lost.is_empty() {
                assert_eq!(lost[0].robot, 1);
                assert_eq!(lost[0].cause, LossCause::Camera);
                assert!(t <= 1_550 * MS);
                return;
            }
        }
        panic!("never lost");
    }

    #[test]
    fn a_silent_camera_loses_nobody() {
        let mut w = Watch::new(&[0, 1], LossSettings::default(), arena(), 0);
        w.frame(&frame(0, [Some(0.4), Some(0.6)]));
        assert!(w.losses(5_000 * MS).is_empty());
    }

    #[test]
    fn a_link_down_loses_the_robot_and_a_moving_one_is_not_confirmed_stopped() {
        let mut w = Watch::new(&[0, 1], LossSettings::default(), arena(), 0);
        w.link(&status(1, LinkState::Active, 300, 10 * MS), 10 * MS);
        w.link(&status(1, LinkState::Disconnected, 300, 10 * MS), 400 * MS);
        assert!(w.losses(900 * MS).is_empty());
        let lost = w.losses(1_100 * MS);
        assert_eq!(lost.len(), 1);
        assert_eq!(lost[0].cause, LossCause::Link);
        // Reported once.
        assert!(w.losses(1_200 * MS).is_empty());
        // The camera sees it driving on at 5 cm/s.
        for k in 0..60u64 {
            let t = 1_100 * MS + k * 33 * MS;
            w.frame(&frame(
                t,
                [Some(0.4), Some(0.6 + 0.05 * (k * 33) as f64 * 1e-3)],
            ));
        }
        assert_eq!(w.stopped(1, 1_100 * MS), None);
        assert!(w.travel_since(1, 1_100 * MS).unwrap() > 0.09);
        // Creeping at 1 cm/s is not standing still either.
        let mut w = Watch::new(&[0, 1], LossSettings::default(), arena(), 0);
        for k in 0..60u64 {
            let t = 1_100 * MS + k * 33 * MS;
            w.frame(&frame(
                t,
                [Some(0.4), Some(0.6 + 0.01 * (k * 33) as f64 * 1e-3)],
            ));
        }
        assert_eq!(w.stopped(1, 1_100 * MS), None);
    }

    #[test]
    fn a_stop_is_confirmed_by_the_driver_the_camera_or_the_arena_edge() {
        let lost = 1_000 * MS;
        // The driver: a zero command written after the loss.
        let mut w = Watch::new(&[0, 1], LossSettings::default(), arena(), 0);
        w.link(&status(1, LinkState::Active, 0, lost - MS), lost - MS);
        assert_eq!(w.stopped(1, lost), None, "a stop from before the loss");
        w.link(
            &status(1, LinkState::Active, 0, lost + 40 * MS),
            lost + 40 * MS,
        );
        assert!(matches!(w.stopped(1, lost), Some(Stopped::At(..))));
        // The camera: still (3 mm of noise, more than a real camera's) for a second.
        let mut w = Watch::new(&[0, 1], LossSettings::default(), arena(), 0);
        for k in 0..40u64 {
            let t = lost + k * 33 * MS;
            let noise = 0.003 * (k as f64 * 2.7).sin();
            w.frame(&frame(t, [Some(0.4), Some(0.6 + noise)]));
            let ok = w.stopped(1, lost);
            assert_eq!(ok.is_some(), k * 33 >= 1000, "{k}: {ok:?}");
        }
        // Outside the arena.
        let mut w = Watch::new(&[0, 1], LossSettings::default(), arena(), 0);
        w.frame(&frame(lost + MS, [Some(0.4), Some(1.6)]));
        assert!(matches!(w.stopped(1, lost), Some(Stopped::Outside(_))));
    }

    #[test]
    fn battery_and_operator_lose_at_once_and_unknown_robots_are_refused() {
        let mut w = Watch::new(&[0, 1, 2], LossSettings::default(), arena(), 0);
        let mut low = status(2, LinkState::Active, 100, MS);
        low.battery_raw = 2900;
        low.battery_low = 1;
        w.link(&low, MS);
        assert!(w.retire(0));
        assert!(!w.retire(7));
        let lost = w.losses(2 * MS);
        let causes: Vec<(u32, LossCause)> = lost.iter().map(|l| (l.robot, l.cause)).collect();
        assert_eq!(
            causes,
            vec![(0, LossCause::Operator), (2, LossCause::Battery)]
        );
        assert!(lost[1].why.contains("2900"));
        assert!(!w.retire(0), "already lost");
    }

    /// A lost robot is back once it has been seen, its link up and its battery not low for
    /// BACK_HOLD without a break; one an operator retired only once allowed back.
    #[test]
    fn a_lost_robot_is_back_after_two_healthy_seconds_and_a_retired_one_when_allowed() {
        let mut w = Watch::new(&[0, 1], LossSettings::default(), arena(), 0);
        // Robot 1 unseen from 0.5 s to 3 s: lost at 1.5 s.
        let mut lost_at = None;
        let mut back_at = None;
        for k in 0..200u64 {
            let t = k * 33 * MS;
            let one = !(500 * MS..3_000 * MS).contains(&t);
            w.frame(&frame(t, [Some(0.4), one.then_some(0.6)]));
            for s in [0, 1] {
                w.link(&status(s, LinkState::Active, 0, t), t);
            }
            if !w.losses(t).is_empty() {
                lost_at.get_or_insert(t);
            }
            if back_at.is_none() && !w.back(t).is_empty() {
                back_at = Some(t);
            }
        }
        assert!(lost_at.is_some_and(|t| t <= 1_550 * MS), "{lost_at:?}");
        // Seen again at 3 s (the first frame after), back two seconds later.
        let back = back_at.expect("back");
        assert!(
            (5_000 * MS..=5_050 * MS).contains(&back),
            "{}",
            back as f64 * 1e-9
        );
        // Its link down breaks it: not back until healthy again for the hold.
        let mut w = Watch::new(&[0, 1], LossSettings::default(), arena(), 0);
        assert!(w.retire(1));
        assert_eq!(w.losses(MS).len(), 1);
        for k in 0..100u64 {
            let t = k * 33 * MS;
            w.frame(&frame(t, [Some(0.4), Some(0.6)]));
            assert!(w.back(t).is_empty(), "retired, not allowed back");
        }
        assert!(w.allow_back(1));
        assert!(!w.allow_back(0), "robot 0 was never retired");
        let mut back_at = None;
        for k in 100..250u64 {
            let t = k * 33 * MS;
            w.frame(&frame(t, [Some(0.4), Some(0.6)]));
            // The battery reads low for a moment at 4 s: the hold starts over.
            let mut s = status(1, LinkState::Active, 0, t);
            s.battery_low = u32::from((4_000 * MS..4_100 * MS).contains(&t));
            w.link(&s, t);
            if back_at.is_none() && !w.back(t).is_empty() {
                back_at = Some(t);
            }
        }
        let back = back_at.expect("back");
        assert!(
            (6_100 * MS..=6_200 * MS).contains(&back),
            "{}",
            back as f64 * 1e-9
        );
        // Rejoined, it can be lost again.
        w.rejoined(1);
        assert!(w.back(8_300 * MS).is_empty());
        assert!(w.retire(1));
    }
}
