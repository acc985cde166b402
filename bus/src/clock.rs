//! Time stamps: `CLOCK_MONOTONIC` in nanoseconds, comparable across the processes of one host.

/// Now, in nanoseconds of `CLOCK_MONOTONIC`.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `deadline` (CLOCK_MONOTONIC ns) on an absolute timer, so periodic loops do not
/// drift; returns at once if it has passed.
pub fn sleep_until(deadline: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: a valid timespec; EINTR just ends the sleep early, the loop re-checks.
    while now_ns() < deadline {
        unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
    }
}

/// Seconds between two stamps (negative if `later` is earlier).
pub fn seconds_between(earlier: u64, later: u64) -> f64 {
    (later as f64 - earlier as f64) * 1e-9
}

#[cfg(test)]
mod tests {
    #[test]
    fn monotonic_and_in_nanoseconds() {
        let a = super::now_ns();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let b = super::now_ns();
        let dt = super::seconds_between(a, b);
        assert!((0.019..1.0).contains(&dt), "{dt}");
    }

    #[test]
    fn sleeps_until_an_absolute_deadline() {
        let due = super::now_ns() + 15_000_000;
        super::sleep_until(due);
        assert!(super::now_ns() >= due);
        super::sleep_until(due - 5_000_000); // in the past: returns at once
    }
}
