//! Offline commands (plan, verify, plot, trajectories, calibrate) behave like Unix tools when
//! their output is cut short (`| head`): SIGPIPE ends them quietly. Rust ignores SIGPIPE so that
//! a failed write is an error, and `println!` then panics. Processes on the bus or talking to
//! robots keep ignoring it: a vanished peer must be an error they handle (robots stopped), not a
//! signal that kills them.

/// Restores SIGPIPE's default action (terminate) for this process.
pub fn exit_quietly_on_broken_pipe() {
    // SAFETY: resetting a signal to its default action has no preconditions.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
