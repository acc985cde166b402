//! The lab's recordings (`run.mcap`): what the recorder gathers, written while the run goes on.
//! The format itself — channels, JSON forms, chunking, reading and recovery — lives in
//! `camera_bridge::recording`, the one place the recorder, the replay and the latency analysis
//! share.

use crate::record::{Batch, Recorder, Recording};
use anyhow::Result;
use bus::PlanHeader;
use camera_bridge::recording::Writer;
use std::path::Path;
use std::time::{Duration, Instant};
use view::scene::View;

pub use camera_bridge::recording::{Damage, Message, Outcome, Written, read_messages};

/// How often the chunk being filled is written out even when it is not full: a lab killed
/// outright loses at most this much of its recording.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// A view channel as the file names it: topic, schema name, JSON schema; and the log time of
/// the last message written on it.
type ViewChannel = (String, String, Vec<u8>, Option<u64>);

/// A recording written as the run goes: [`Live::append`] after every drain writes its batch.
pub struct Live {
    w: Writer,
    /// The view channels (Foxglove's scene and poses, figures, latency), when written.
    view: Option<(View, Vec<ViewChannel>)>,
    /// Least time between two messages of one view channel (ns); 0: every message.
    view_step_ns: u64,
    /// The plan header last written: a plan is written when first seen and again whenever its
    /// header changes (armed → running → stopped), since the file cannot be patched later.
    plan: Option<PlanHeader>,
    last_flush: Instant,
}

impl Live {
    /// Creates (or replaces) the file at `path`.
    pub fn create(path: &Path) -> Result<Live> {
        Ok(Live {
            w: Writer::create(path)?,
            view: None,
            view_step_ns: 0,
            plan: None,
            last_flush: Instant::now(),
        })
    }

    /// Also writes the view channels of robots `0..robots` in `scenario`'s room (Foxglove's
    /// `foxglove.SceneUpdate` and `foxglove.PosesInFrame`, figures, latency per hop), each at
    /// most `rate` messages a second of capture time (None: every message; 0: no view
    /// channel). The raw channels are always complete: the replay and the latency analysis
    /// read them.
    pub fn with_view(
        mut self,
        scenario: &planner::scenario::Scenario,
        robots: u32,
        rate: Option<f64>,
    ) -> Live {
        if rate == Some(0.0) {
            return self;
        }
        let channels = view::scene::channels(robots)
            .into_iter()
            .map(|c| {
                let schema = serde_json::to_vec(&c.schema).unwrap_or_default();
                (c.topic, c.schema_name, schema, None)
            })
            .collect();
        self.view = Some((View::new(scenario, robots), channels));
        self.view_step_ns = rate.map_or(0, |r| (1e9 / r) as u64);
        self
    }

    /// Takes what the recorder's subscriptions hold (the plan into `rec`) and writes it: the
    /// step of every recording loop (`lab run`, `lab record`). Returns the batch taken.
    pub fn take(&mut self, recorder: &Recorder, rec: &mut Recording) -> Result<Batch> {
        let mut batch = Batch::default();
        recorder.drain(rec, &mut batch)?;
        self.append(rec, &batch)?;
        Ok(batch)
    }

    /// Writes a batch (with `rec`'s plan when its header changed), and hands the file to the
    /// kernel if the last flush is [`FLUSH_EVERY`] ago.
    pub fn append(&mut self, rec: &Recording, batch: &Batch) -> Result<()> {
        let mut shown = Vec::new();
        let mut show = |c: usize, ns: u64, data: Vec<u8>| shown.push((c, ns, data));
        if let Some((h, values)) = &batch.guard {
            self.w.guard(h, values)?;
            if let Some((view, _)) = &mut self.view {
                view.guard(h, values);
            }
        }
        // The view draws a frame with the plan it was captured under.
        if let (Some((view, _)), Some((h, segments))) = (&mut self.view, &rec.plan) {
            view.plan(h, segments);
        }
        // Per kind in causal order: a command answers a frame, a link status a command.
        for f in &batch.frames {
            self.w.frame(f)?;
            if let Some((view, _)) = &mut self.view {
                view.frame(f, &mut show);
            }
        }
        if let Some((h, segments)) = &rec.plan
            && self.plan.as_ref() != Some(h)
        {
            self.w.plan(h, segments)?;
            self.plan = Some(*h);
        }
        for c in &batch.commands {
            self.w.command(c)?;
            if let Some((view, _)) = &mut self.view {
                view.command(c);
            }
        }
        for l in &batch.links {
            self.w.link(l)?;
            if let Some((view, _)) = &mut self.view {
                view.link(l, &mut show);
            }
        }
        if let Some((_, channels)) = &mut self.view {
            for (c, ns, data) in shown {
                let (topic, name, schema, last) = &mut channels[c];
                let step = self.view_step_ns;
                if step > 0 && last.is_some_and(|t| ns < t.saturating_add(step)) {
                    continue;
                }
                *last = Some(ns);
                self.w.message(topic, name, schema, ns, &data)?;
            }
        }
        for e in &batch.estops {
            self.w.estop(e)?;
        }
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.w.flush()?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    /// Writes the summary and footer.
    pub fn finish(self) -> Result<Written> {
        self.w.finish()
    }
}

/// `lab record`: every channel of namespace `namespace` into `out` until SIGINT/SIGTERM or
/// `duration` seconds, written as it arrives (a killed recorder leaves a readable file).
pub fn record(
    namespace: &str,
    sc: &planner::scenario::Scenario,
    out: &std::path::Path,
    robots: u32,
    duration: Option<f64>,
    view_rate: Option<f64>,
) -> Result<()> {
    use iceoryx2::prelude::*;
    let bus = bus::Bus::new(namespace, "lab-record")?;
    let recorder = Recorder::new(&bus, robots)?;
    let mut rec = Recording::default();
    let waiter = bus::Waiter::new()?;
    let _poses = waiter.on_event(recorder.tap().poses.listener())?;
    let _tick = waiter.every(std::time::Duration::from_millis(50))?;
    // Written as it arrives, so that a killed recorder leaves a readable file.
    let mut live = Live::create(out)?.with_view(sc, robots, view_rate);
    let start = std::time::Instant::now();
    let mut failure: Option<anyhow::Error> = None;
    let _ = waiter.run(|_| {
        if let Err(e) = live.take(&recorder, &mut rec) {
            failure = Some(e);
            return CallbackProgression::Stop;
        }
        if duration.is_some_and(|d| start.elapsed().as_secs_f64() >= d) {
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    let w = live.finish()?;
    if let Some(e) = failure {
        return Err(e);
    }
    println!(
        "recorded {} messages, {} pose frames ({} sequence gaps), {} bytes in {}",
        w.messages,
        w.frames,
        w.frame_gaps,
        w.bytes,
        out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::{PoseFrame, WheelCommand};

    #[test]
    fn a_live_recording_writes_each_message_once_and_each_plan_header_change() {
        let path = std::env::temp_dir().join(format!("lab-live-{}.mcap", std::process::id()));
        let mut rec = Recording::default();
        let mut live = Live::create(&path).unwrap();
        for k in 0..30u64 {
            let batch = Batch {
                frames: vec![PoseFrame {
                    sequence: k,
                    capture_ns: 1 + k,
                    ..Default::default()
                }],
                commands: vec![WheelCommand {
                    sequence: k,
                    stamps: bus::Stamps {
                        capture_ns: 1 + k,
                        tracker_receive_ns: 2 + k,
                        ..Default::default()
                    },
                    ..Default::default()
                }],
                ..Default::default()
            };
            let state = if k < 10 { 0 } else { 1 };
            rec.plan = Some((
                PlanHeader {
                    plan_id: 5,
                    state,
                    ..Default::default()
                },
                Vec::new(),
            ));
            live.append(&rec, &batch).unwrap();
        }
        let w = live.finish().unwrap();
        // 30 frames, 30 commands, the plan armed and then running.
        assert_eq!((w.messages, w.frames, w.frame_gaps), (62, 30, 0));
        let (mut frames, mut commands) = (0, 0);
        let outcome = read_messages(&path, |m| match m {
            Message::Frame(f) => {
                assert_eq!(f.sequence, frames);
                frames += 1;
            }
            Message::Command(c) => {
                assert_eq!(c.sequence, commands);
                commands += 1;
            }
            Message::Link(_) => {}
        })
        .unwrap();
        assert_eq!((frames, commands, outcome.damage), (30, 30, None));
        let _ = std::fs::remove_file(&path);
    }
}
