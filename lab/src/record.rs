//! What the lab hears on the bus during a run. The messages pass through in batches (written to
//! `run.mcap`, shown, analysed) and are not kept: the recording holds the plan, its headers and
//! what the progress line needs, so that its size does not grow with the run's length.

pub use bus::tap::Batch;
use bus::tap::Tap;
use bus::{Bus, BusError, GuardHeader, LinkStatus, MAX_ROBOTS, PlanHeader, PlanSegment, PoseFrame};
use hdrhistogram::Histogram;
use region::guard::GuardProfile;
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The plan as published and what has been seen of the messages so far.
pub struct Recording {
    /// The plan as first published (armed) and its latest header.
    pub plan: Option<(PlanHeader, Vec<PlanSegment>)>,
    /// The newest guard profile (open spacing) with its plan id; one the trackers would refuse
    /// is left out.
    pub guard: Option<(u64, Arc<GuardProfile>)>,
    /// Every header the plan had, in order (armed, running, robots lost, re-spacing windows,
    /// stopped): a window's offsets hold from its header on, so times before it need earlier
    /// headers.
    pub headers: Vec<PlanHeader>,
    /// When the lab first saw the plan stopped (monotonic ns): the robots stand still from
    /// then on, by decision, and are not judged against their trajectories.
    pub stopped_ns: Option<u64>,
    /// Pose frames received.
    pub frames: u64,
    /// The first pose frame.
    pub first_frame: Option<PoseFrame>,
    /// The latest pose frame.
    pub last_frame: Option<PoseFrame>,
    /// Per robot id: the capture stamp of the latest frame that showed it.
    pub last_seen: [Option<u64>; MAX_ROBOTS],
    /// The latest link status of each robot.
    pub last_links: Vec<LinkStatus>,
    /// Intervals between consecutive frames' capture stamps (µs).
    intervals: Histogram<u64>,
    /// Guard profiles that did not decode (the trackers refuse them too and hold the plan).
    pub refused_guards: u64,
}

impl Default for Recording {
    fn default() -> Self {
        Recording {
            plan: None,
            guard: None,
            headers: Vec::new(),
            stopped_ns: None,
            frames: 0,
            first_frame: None,
            last_frame: None,
            last_seen: [None; MAX_ROBOTS],
            last_links: Vec::new(),
            // 1 µs to 100 s at three significant digits.
            intervals: Histogram::new_with_bounds(1, 100_000_000, 3)
                .expect("constant histogram bounds"),
            refused_guards: 0,
        }
    }
}

impl Recording {
    /// A guard profile as published. One that does not decode is left out, as the trackers
    /// leave it (they hold the plan), counted and said.
    pub fn take_guard(&mut self, header: &GuardHeader, values: &[f32]) {
        match region::wire::guard_from_wire(header, values) {
            Ok(p) => self.guard = Some((header.plan_id, Arc::new(p))),
            Err(why) => {
                self.refused_guards += 1;
                eprintln!(
                    "lab: the guard profile of plan {} is refused, as the trackers refuse it: {why} ({} so far)",
                    header.plan_id, self.refused_guards
                );
            }
        }
    }

    /// The guard profile of plan `plan_id`, if it came.
    pub fn guard_of(&self, plan_id: u64) -> Option<&Arc<GuardProfile>> {
        self.guard
            .as_ref()
            .filter(|(id, _)| *id == plan_id)
            .map(|(_, p)| p)
    }

    /// A plan header (and its segments) as published.
    pub fn take_plan(&mut self, header: PlanHeader, segments: Vec<PlanSegment>) {
        match &mut self.plan {
            Some((h, _)) if h.plan_id == header.plan_id => *h = header,
            _ => {
                self.plan = Some((header, segments));
                self.headers.clear();
                self.stopped_ns = None;
            }
        }
        if self.headers.last() != Some(&header) {
            self.headers.push(header);
        }
        if header.state() == Ok(bus::PlanState::Stop) {
            self.stopped_ns.get_or_insert_with(bus::now_ns);
        }
    }

    /// Notes what a batch showed: frame counts and stamps, who was seen, the latest links.
    pub fn saw(&mut self, batch: &Batch) {
        for f in &batch.frames {
            if let Some(last) = &self.last_frame {
                let us = f.capture_ns.saturating_sub(last.capture_ns) / 1000;
                let _ = self.intervals.record(us.clamp(1, 100_000_000));
            }
            self.frames += 1;
            self.first_frame.get_or_insert(*f);
            self.last_frame = Some(*f);
            for p in f.poses().iter().filter(|p| p.visible != 0) {
                if let Some(seen) = self.last_seen.get_mut(p.id as usize) {
                    *seen = Some(f.capture_ns);
                }
            }
        }
        for l in &batch.links {
            match self
                .last_links
                .iter()
                .position(|x| x.robot_id == l.robot_id)
            {
                Some(i) => self.last_links[i] = *l,
                None if self.last_links.len() < MAX_ROBOTS => self.last_links.push(*l),
                None => {}
            }
        }
    }

    /// The median interval between frames (s); 1/30 s before two frames came.
    pub fn frame_period(&self) -> f64 {
        if self.intervals.is_empty() {
            return 1.0 / 30.0;
        }
        self.intervals.value_at_quantile(0.5) as f64 * 1e-6
    }

    /// The latest link status of robot `id`.
    pub fn last_link(&self, id: u32) -> Option<&LinkStatus> {
        self.last_links.iter().find(|l| l.robot_id == id)
    }

    /// The header whose re-spacing offsets hold at plan time `t`: the one with the latest
    /// window published at or before `t`, a lead before it opens (the first header before any
    /// window). Only its offsets
    /// are meant: the clock and the losses are the latest header's.
    pub fn header_at(&self, t: f64) -> Option<&PlanHeader> {
        self.headers
            .iter()
            .rev()
            .find(|h| {
                h.respace_duration > 0.0 && h.respace_t0 - planner::respace::RESPACE_LEAD <= t
            })
            .or(self.headers.first())
    }
}

/// The lab's subscriptions: every channel, and the plan into the recording.
pub struct Recorder {
    tap: Tap,
}

impl Recorder {
    /// Subscribes to everything for `robots` robots.
    pub fn new(bus: &Bus, robots: u32) -> Result<Recorder, BusError> {
        Ok(Recorder {
            tap: Tap::new(bus, robots)?,
        })
    }

    /// The subscriptions, for their listeners.
    pub fn tap(&self) -> &Tap {
        &self.tap
    }

    /// Takes every pending sample: the plan into `rec`, the messages into `batch` (appended),
    /// and what they showed into `rec` too.
    pub fn drain(&self, rec: &mut Recording, batch: &mut Batch) -> Result<(), BusError> {
        let mut new = Batch::default();
        let plan = self.tap.drain(&mut new)?;
        if let Some((h, values)) = &new.guard {
            rec.take_guard(h, values);
        }
        if let Some((header, segments)) = plan {
            rec.take_plan(header, segments);
        }
        batch.guard = new.guard.take().or(batch.guard.take());
        rec.saw(&new);
        batch.frames.append(&mut new.frames);
        batch.commands.append(&mut new.commands);
        batch.links.append(&mut new.links);
        batch.estops.append(&mut new.estops);
        Ok(())
    }
}

/// Batches held back for a while before they are analysed, so that the plan headers that
/// decide how their messages are judged (a loss is declared after it began to show, a window
/// is announced before it opens) have come first.
pub struct Delay {
    hold: Duration,
    batches: VecDeque<(Instant, Batch)>,
}

impl Delay {
    /// Holds batches for `hold`.
    pub fn new(hold: Duration) -> Delay {
        Delay {
            hold,
            batches: VecDeque::new(),
        }
    }

    /// Holds a batch that arrived now.
    pub fn push(&mut self, batch: Batch) {
        if !batch.is_empty() {
            self.batches.push_back((Instant::now(), batch));
        }
    }

    /// The oldest batch held for its time, if any.
    pub fn due(&mut self) -> Option<Batch> {
        if self.batches.front()?.0.elapsed() < self.hold {
            return None;
        }
        self.batches.pop_front().map(|b| b.1)
    }

    /// Every batch still held, oldest first (at the end of the run).
    pub fn rest(&mut self) -> impl Iterator<Item = Batch> + '_ {
        self.batches.drain(..).map(|b| b.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A profile that decodes is kept for its plan; one whose count disagrees with its values
    /// or whose values leave [0, 1] is counted and left out, and the one before it stays.
    #[test]
    fn bad_guard_profiles_are_counted_and_left_out() {
        let mut rec = Recording::default();
        let profile = GuardProfile {
            speedup: 1.5,
            t0: 0.0,
            dt: 0.25,
            cells: 4,
            values: vec![0.5; 8],
        };
        let (header, values) = region::wire::guard_to_wire(&profile, 7);
        rec.take_guard(&header, &values);
        assert_eq!(rec.guard_of(7).map(|p| p.speedup), Some(1.5));
        rec.take_guard(&header, &values[..5]);
        let mut out_of_range = values.clone();
        out_of_range[2] = 3.0;
        rec.take_guard(
            &GuardHeader {
                plan_id: 8,
                ..header
            },
            &out_of_range,
        );
        assert_eq!(rec.refused_guards, 2);
        assert!(rec.guard_of(8).is_none());
        assert_eq!(rec.guard_of(7).map(|p| p.values.len()), Some(8));
    }
}
