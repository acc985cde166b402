//! Time stamps: `CLOCK_MONOTONIC` in nanoseconds, comparable across the processes of one host.
//!
//! Two hosts' monotonic clocks are unrelated (each counts from its own boot); the bridges
//! translate stamps between them (docs/hosts.md). To rehearse that on one machine, a process
//! started with `PERIMETER_CLOCK_OFFSET_NS=N` reads a clock N ns ahead of the host's (N may be
//! negative): every process of a "host" given the same N behaves as on a machine booted N ns
//! earlier.

use std::sync::OnceLock;

/// The environment variable that shifts this process's clock.
pub const OFFSET_VAR: &str = "PERIMETER_CLOCK_OFFSET_NS";

/// This process's shift from `CLOCK_MONOTONIC` (ns), read once. A value that is not an integer
/// ends the process with a message: stamps from a clock other than the one asked for would
/// be worse than no run.
fn offset_ns() -> i64 {
    static OFFSET: OnceLock<i64> = OnceLock::new();
    *OFFSET.get_or_init(|| match std::env::var(OFFSET_VAR) {
        Err(_) => 0,
        Ok(v) => v.trim().parse().unwrap_or_else(|_| {
            eprintln!("error: {OFFSET_VAR}={v:?}: expected an integer number of nanoseconds");
            std::process::exit(2)
        }),
    })
}

fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Now, in nanoseconds of `CLOCK_MONOTONIC` (shifted by [`OFFSET_VAR`] if set).
pub fn now_ns() -> u64 {
    from_kernel(monotonic_ns())
}

/// A `CLOCK_MONOTONIC` stamp the kernel took (a video buffer's) on this process's clock.
pub fn from_kernel(ns: u64) -> u64 {
    ns.saturating_add_signed(offset_ns())
}

/// Sleeps until `deadline` (ns of [`now_ns`]'s clock) on an absolute timer, so periodic loops
/// do not drift; returns at once if it has passed.
pub fn sleep_until(deadline: u64) {
    let deadline = deadline.saturating_add_signed(-offset_ns());
    let ts = libc::timespec {
        tv_sec: (deadline / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: a valid timespec; EINTR just ends the sleep early, the loop re-checks.
    while monotonic_ns() < deadline {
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
