//! Every channel of a namespace at once, for the processes that only listen: the lab's recorder
//! and analysis, and the live view. Each drain takes what the subscriptions hold, in arrival
//! order per channel.

use crate::{
    Bus, BusError, EStop, GuardHeader, GuardSubscriber, LinkStatus, PlanHeader, PlanSegment,
    PlanSubscriber, PoseFrame, Subscriber, Topic, WheelCommand,
};

/// The messages of one or more drains, in arrival order per channel.
#[derive(Debug, Default, Clone)]
pub struct Batch {
    /// Pose frames.
    pub frames: Vec<PoseFrame>,
    /// Wheel commands.
    pub commands: Vec<WheelCommand>,
    /// Link statuses.
    pub links: Vec<LinkStatus>,
    /// E-stop messages.
    pub estops: Vec<EStop>,
    /// The newest guard profile (open spacing), if one came.
    pub guard: Option<(GuardHeader, Vec<f32>)>,
}

impl Batch {
    /// Whether it holds no message.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
            && self.commands.is_empty()
            && self.links.is_empty()
            && self.estops.is_empty()
            && self.guard.is_none()
    }
}

/// Subscriptions to every channel of a pipeline of `robots` robots.
pub struct Tap {
    /// Poses.
    pub poses: Subscriber<PoseFrame>,
    /// Plan.
    pub plan: PlanSubscriber,
    /// The plan's guard profile.
    pub guard: GuardSubscriber,
    /// Link status.
    pub links: Subscriber<LinkStatus>,
    /// Commands, one per robot.
    pub commands: Vec<Subscriber<WheelCommand>>,
    /// E-stop.
    pub estop: Subscriber<EStop>,
}

impl Tap {
    /// Subscribes to everything for `robots` robots.
    pub fn new(bus: &Bus, robots: u32) -> Result<Tap, BusError> {
        Ok(Tap {
            poses: bus.subscriber(Topic::Poses)?,
            plan: bus.plan_subscriber()?,
            guard: bus.guard_subscriber()?,
            links: bus.subscriber(Topic::Link)?,
            commands: (0..robots)
                .map(|id| bus.subscriber(Topic::Command(id)))
                .collect::<Result<_, _>>()?,
            estop: bus.subscriber(Topic::EStop)?,
        })
    }

    /// Appends every pending message to `batch`; the plan's latest state, if it changed.
    pub fn drain(
        &self,
        batch: &mut Batch,
    ) -> Result<Option<(PlanHeader, Vec<PlanSegment>)>, BusError> {
        self.poses.all(&mut batch.frames)?;
        // The profile first: it is published before its plan.
        if let Some(g) = self.guard.latest()? {
            batch.guard = Some(g);
        }
        let plan = self.plan.latest()?;
        self.links.all(&mut batch.links)?;
        for c in &self.commands {
            c.all(&mut batch.commands)?;
        }
        self.estop.all(&mut batch.estops)?;
        Ok(plan)
    }
}
