//! Offline commands (plan, verify, plot, trajectories, calibrate) behave like Unix tools when
//! their output is cut short (`| head`): SIGPIPE ends them quietly. Rust ignores SIGPIPE so that
//! a failed write is an error, and `println!` then panics. Processes on the bus or talking to
//! robots keep ignoring it: a vanished peer must be an error they handle (robots stopped), not a
//! signal that kills them; `say!` keeps a closed stderr from turning into a panic there.

/// Restores SIGPIPE's default action (terminate) for this process.
pub fn exit_quietly_on_broken_pipe() {
    // SAFETY: resetting a signal to its default action has no preconditions.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// `eprintln!` that drops the line when stderr is gone (a closed pipe, a full disk) instead of
/// panicking. The bus processes log with it; above all the driver, where a panic would leave
/// robots on serial links, whose firmware has no watchdog, driving at their last speed.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}
