//! The monotonic stamps each bus type carries, moved from the sending host's clock onto the
//! receiving host's ([`crate::clocks`]). A zero stamp means "none" on the bus and stays zero.
//! Plan times (segments, guard rows, assignments) count from the plan's `start_ns` and need
//! nothing of their own.

use bus::image::ImageHeader;
use bus::{
    EStop, GuardHeader, LinkStatus, PlanHeader, PoseFrame, RetireRequest, Stamps, WheelCommand,
};

/// A sample whose stamps can be moved to another clock.
pub trait Restamp {
    /// Every stamp `s` becomes `f(s)`.
    fn restamp(&mut self, f: &impl Fn(u64) -> u64);
}

impl Restamp for PoseFrame {
    fn restamp(&mut self, f: &impl Fn(u64) -> u64) {
        self.capture_ns = f(self.capture_ns);
        self.publish_ns = f(self.publish_ns);
    }
}

impl Restamp for ImageHeader {
    fn restamp(&mut self, f: &impl Fn(u64) -> u64) {
        self.capture_ns = f(self.capture_ns);
    }
}

impl Restamp for PlanHeader {
    fn restamp(&mut self, f: &impl Fn(u64) -> u64) {
        // 0 while armed: no start yet.
        self.start_ns = f(self.start_ns);
    }
}

impl Restamp for GuardHeader {
    fn restamp(&mut self, _: &impl Fn(u64) -> u64) {}
}

impl Restamp for Stamps {
    fn restamp(&mut self, f: &impl Fn(u64) -> u64) {
        self.capture_ns = f(self.capture_ns);
        self.bridge_publish_ns = f(self.bridge_publish_ns);
        self.tracker_receive_ns = f(self.tracker_receive_ns);
        self.tracker_publish_ns = f(self.tracker_publish_ns);
    }
}

impl Restamp for WheelCommand {
    fn restamp(&mut self, f: &impl Fn(u64) -> u64) {
        self.stamps.restamp(f);
    }
}

impl Restamp for LinkStatus {
    fn restamp(&mut self, f: &impl Fn(u64) -> u64) {
        self.stamps.restamp(f);
        self.driver_receive_ns = f(self.driver_receive_ns);
        self.wire_write_ns = f(self.wire_write_ns);
    }
}

impl Restamp for EStop {
    fn restamp(&mut self, f: &impl Fn(u64) -> u64) {
        self.stamp_ns = f(self.stamp_ns);
    }
}

impl Restamp for RetireRequest {
    fn restamp(&mut self, f: &impl Fn(u64) -> u64) {
        self.stamp_ns = f(self.stamp_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clocks::Offset;

    /// Every `u64` field of a type that is a stamp moves, and nothing else: each type is
    /// filled with distinct non-zero words, restamped by +1000 s, and compared word by word.
    #[test]
    fn stamps_move_and_nothing_else_does() {
        fn words<T: Copy>(v: &T) -> Vec<u64> {
            // SAFETY: the bus types are plain data with explicit padding; read as u64 words
            // (their sizes are multiples of 8).
            let n = std::mem::size_of::<T>() / 8;
            unsafe { std::slice::from_raw_parts((v as *const T).cast::<u64>(), n) }.to_vec()
        }
        fn filled<T: Copy + Default>() -> T {
            let mut v = T::default();
            let n = std::mem::size_of::<T>() / 8;
            // SAFETY: as above; any bit pattern is a valid bus payload.
            let w = unsafe { std::slice::from_raw_parts_mut((&mut v as *mut T).cast::<u64>(), n) };
            for (i, x) in w.iter_mut().enumerate() {
                *x = 1_000_000 + i as u64;
            }
            v
        }
        fn moved<T: Copy + Default + Restamp>() -> Vec<usize> {
            let before: T = filled();
            let mut after = before;
            let offset = Offset {
                ns: -1_000_000_000_000,
                round_trip_ns: 0,
            };
            after.restamp(&|s| offset.to_local(s));
            let (b, a) = (words(&before), words(&after));
            (0..b.len())
                .filter(|&i| {
                    if a[i] != b[i] {
                        assert_eq!(a[i], b[i] + 1_000_000_000_000, "word {i}");
                    }
                    a[i] != b[i]
                })
                .collect()
        }
        // Word indices of the stamps, from the layouts in bus::payload.
        assert_eq!(moved::<PoseFrame>(), vec![1, 2]);
        assert_eq!(moved::<PlanHeader>(), vec![1]);
        assert_eq!(moved::<GuardHeader>(), Vec::<usize>::new());
        assert_eq!(moved::<WheelCommand>(), vec![5, 6, 7, 8]);
        assert_eq!(moved::<LinkStatus>(), vec![2, 3, 4, 5, 7, 8]);
        assert_eq!(moved::<EStop>(), vec![1]);
        assert_eq!(moved::<RetireRequest>(), vec![1]);
        assert_eq!(moved::<ImageHeader>(), vec![1]);
        // No stamp stays no stamp.
        let mut armed = PlanHeader::default();
        armed.restamp(&|s| {
            Offset {
                ns: 5,
                round_trip_ns: 0,
            }
            .to_local(s)
        });
        assert_eq!(armed.start_ns, 0);
    }
}
