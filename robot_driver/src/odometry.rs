//! Unwrapping the e-puck's 16-bit step counters into wheel odometry.

/// Unwraps one counter: each reading moves the total by the shortest signed 16-bit difference.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Unwrapper {
    last: Option<i16>,
    total: i64,
}

impl Unwrapper {
    /// Feeds a raw reading; returns the unwrapped count.
    pub fn update(&mut self, raw: i16) -> i64 {
        if let Some(last) = self.last {
            self.total += raw.wrapping_sub(last) as i64;
        } else {
            self.total = raw as i64;
        }
        self.last = Some(raw);
        self.total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unwraps_across_the_16_bit_boundary() {
        let mut u = Unwrapper::default();
        assert_eq!(u.update(32_000), 32_000);
        assert_eq!(u.update(-32_000), 33_536); // +1536 through +32767 → −32768
        assert_eq!(u.update(32_000), 32_000); // and back
        assert_eq!(u.update(-100), -100); // −32100, no wrap
    }
}
