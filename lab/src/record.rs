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
    /// Every link status.
    pub links: Vec<LinkStatus>,
    /// Every wheel command.
    pub commands: Vec<WheelCommand>,
    /// Every e-stop message.
    pub estops: Vec<EStop>,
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
            match &mut rec.plan {
                Some((h, _)) if h.plan_id == header.plan_id => *h = header,
                _ => rec.plan = Some((header, segments)),
            }
        }
        self.links.all(&mut rec.links)?;
        for c in &self.commands {
            c.all(&mut rec.commands)?;
        }
        self.estop.all(&mut rec.estops)?;
        Ok(())
    }
}
