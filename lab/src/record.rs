//! Everything the lab hears on the bus during a run, kept in memory for the report.

use bus::{
    Bus, BusError, EStop, LinkStatus, PlanHeader, PlanSegment, PoseFrame, Subscriber, Topic,
    WheelCommand,
};

/// The recorded channels.
#[derive(Default)]
pub struct Recording {
    /// Every pose frame, in arrival order.
    pub frames: Vec<PoseFrame>,
    /// The plan as first published (armed) and its latest header.
    pub plan: Option<(PlanHeader, Vec<PlanSegment>)>,
    /// Every header the plan had, in order (armed, running, robots lost, re-spacing windows,
    /// stopped): a window's offsets hold from its header on, so times before it need earlier
    /// headers.
    pub headers: Vec<PlanHeader>,
    /// When the lab first saw the plan stopped (monotonic ns): the robots stand still from
    /// then on, by decision, and are not judged against their trajectories.
    pub stopped_ns: Option<u64>,
    /// Every link status.
    pub links: Vec<LinkStatus>,
    /// Every wheel command.
    pub commands: Vec<WheelCommand>,
    /// Every e-stop message.
    pub estops: Vec<EStop>,
}

impl Recording {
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

/// The lab's subscriptions.
pub struct Recorder {
    /// Poses.
    pub poses: Subscriber<PoseFrame>,
    /// Plan.
    pub plan: bus::PlanSubscriber,
    /// Link status.
    pub links: Subscriber<LinkStatus>,
    /// Commands, one per robot.
    pub commands: Vec<Subscriber<WheelCommand>>,
    /// E-stop.
    pub estop: Subscriber<EStop>,
}

impl Recorder {
    /// Subscribes to everything for `robots` robots.
    pub fn new(bus: &Bus, robots: u32) -> Result<Recorder, BusError> {
        Ok(Recorder {
            poses: bus.subscriber(Topic::Poses)?,
            plan: bus.plan_subscriber()?,
            links: bus.subscriber(Topic::Link)?,
            commands: (0..robots)
                .map(|id| bus.subscriber(Topic::Command(id)))
                .collect::<Result<_, _>>()?,
            estop: bus.subscriber(Topic::EStop)?,
        })
    }

    /// Moves every pending sample into the recording.
    pub fn drain(&self, rec: &mut Recording) -> Result<(), BusError> {
        self.poses.all(&mut rec.frames)?;
        if let Some((header, segments)) = self.plan.latest()? {
            rec.take_plan(header, segments);
        }
        self.links.all(&mut rec.links)?;
        for c in &self.commands {
            c.all(&mut rec.commands)?;
        }
        self.estop.all(&mut rec.estops)?;
        Ok(())
    }
}
