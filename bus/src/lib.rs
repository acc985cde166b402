//! The channel contract between Perimeter's processes (docs/pipeline.md, "Channels"): payload types defined once, service names under a namespace, monotonic stamps,
//! and small wrappers that pair every publish-subscribe service with an event service so
//! consumers can sleep in a WaitSet.

pub mod args;
pub mod clock;
pub mod codes;
pub mod error;
pub mod image;
pub mod payload;
pub mod ports;
pub mod root;
pub mod rt;
pub mod signals;
pub mod sigpipe;
pub mod tap;
pub mod topics;
pub mod waiter;

pub use clock::now_ns;
pub use codes::{
    Invalid, LinkState, LossCause, Mode, PlanState, ShapeKind, SpacingKind, StampSource,
};
pub use error::BusError;
pub use payload::*;
pub use ports::{
    Bus, GuardPublisher, GuardSubscriber, PlanPublisher, PlanSubscriber, Publisher, SlicePublisher,
    SliceSubscriber, Sliced, Subscriber,
};
pub use topics::{MAX_CAMERA, Topic};
pub use waiter::Waiter;
