//! A process loop's WaitSet: every process sleeps in one until a listener fires, a deadline
//! passes or its tick is due. Wrapping it gives every failure the bus's error type and one
//! place that resumes a wait a signal merely interrupted.

use crate::error::{BusError, fail};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use std::time::Duration;

/// What a loop's callback returns: go on waiting, or stop.
pub use iceoryx2::prelude::CallbackProgression;

/// What keeps an attachment in the WaitSet: dropping it detaches.
pub type Guard<'w, 'a> = WaitSetGuard<'w, 'a, ipc::Service>;

/// Which attachment woke the loop.
pub type Wake = WaitSetAttachmentId<ipc::Service>;

/// One WaitSet.
pub struct Waiter {
    set: WaitSet<ipc::Service>,
}

impl Waiter {
    /// A WaitSet with nothing attached.
    pub fn new() -> Result<Waiter, BusError> {
        let set = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| fail("WaitSet")(&e))?;
        Ok(Waiter { set })
    }

    /// Wakes the loop whenever `listener` has an event.
    pub fn on_event<'w, 'a>(
        &'w self,
        listener: &'a Listener<ipc::Service>,
    ) -> Result<Guard<'w, 'a>, BusError> {
        self.set
            .attach_notification(listener)
            .map_err(|e| fail("WaitSet: attach a listener")(&e))
    }

    /// Wakes the loop on `listener`'s events, and once `deadline` passed without one.
    pub fn on_event_or_after<'w, 'a>(
        &'w self,
        listener: &'a Listener<ipc::Service>,
        deadline: Duration,
    ) -> Result<Guard<'w, 'a>, BusError> {
        self.set
            .attach_deadline(listener, deadline)
            .map_err(|e| fail("WaitSet: attach a deadline")(&e))
    }

    /// Wakes the loop every `interval`.
    pub fn every(&self, interval: Duration) -> Result<Guard<'_, 'static>, BusError> {
        self.set
            .attach_interval(interval)
            .map_err(|e| fail("WaitSet: attach an interval")(&e))
    }

    /// Calls `f` for every wake-up until it returns `Stop` or a termination signal (SIGINT,
    /// SIGTERM) arrives. A wait merely interrupted — SIGSTOP and SIGCONT (Ctrl-Z, `fg`), a
    /// debugger attaching: epoll_wait fails with EINTR and iceoryx2 reports an interrupt — is
    /// resumed: it must not end a tracker or the driver.
    pub fn run(
        &self,
        mut f: impl FnMut(Wake) -> CallbackProgression,
    ) -> Result<WaitSetRunResult, BusError> {
        loop {
            match self
                .set
                .wait_and_process(&mut f)
                .map_err(|e| fail("WaitSet: wait")(&e))?
            {
                WaitSetRunResult::Interrupt => continue,
                result => return Ok(result),
            }
        }
    }
}
