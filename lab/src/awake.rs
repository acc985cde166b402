//! `lab keep-awake`: keeps CPUs out of their idle state with one SCHED_IDLE busy thread per CPU.
//!
//! Why: waking a task on an idle CPU costs the idle-state exit. On a VM that is a halted vCPU the
//! host has to schedule again, tens of µs per wake-up, several times per camera frame (measured
//! with `transport_bench`: at 100 Hz and 16 robots it is most of the end-to-end p99). The kernel's
//! remedies (`idle=poll`, the haltpoll cpuidle driver, `/dev/cpu_dma_latency`) need boot options
//! or a cpuidle driver that a guest may not have; a spinner at the lowest priority there is does
//! the same from user space, and real-time tasks preempt it at once. The price is 100 % CPU on
//! the kept CPUs (energy, heat, a host that sees a busy guest): off by default.
//!
//! SCHED_IDLE needs no privilege. Use it with the real-time setup: a normal-priority pipeline
//! still shares time with the spinners (measured: its p99 grows to milliseconds).

use anyhow::{Result, bail};
use bus::signals;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Spins on `cpus` (all allowed ones when empty) until SIGINT/SIGTERM.
pub fn run(cpus: &[usize]) -> Result<()> {
    signals::install();
    eprintln!("lab keep-awake: spinning at SCHED_IDLE (SIGINT/SIGTERM to stop)");
    spin_all(cpus, signals::requested)
}

/// Spins on `cpus` (all allowed ones when empty) until `done()`.
pub fn spin_all(cpus: &[usize], done: impl Fn() -> bool) -> Result<()> {
    let allowed = bus::rt::allowed_cpus();
    let cpus = if cpus.is_empty() {
        allowed.clone()
    } else {
        cpus.to_vec()
    };
    if let Some(c) = cpus.iter().find(|c| !allowed.contains(c)) {
        bail!("--cpu {c}: not a CPU this process may use (allowed: {allowed:?})");
    }
    let stop = AtomicBool::new(false);
    std::thread::scope(|scope| {
        let threads: Vec<_> = cpus
            .iter()
            .map(|&cpu| {
                let stop = &stop;
                scope.spawn(move || spin(cpu, stop))
            })
            .collect();
        while !done() && !threads.iter().any(|t| t.is_finished()) {
            std::thread::sleep(Duration::from_millis(20));
        }
        stop.store(true, Ordering::Relaxed);
        threads.into_iter().try_for_each(|t| {
            t.join()
                .map_err(|_| anyhow::anyhow!("a spinner panicked"))?
        })
    })
}

fn spin(cpu: usize, stop: &AtomicBool) -> Result<()> {
    bus::rt::Realtime {
        cpus: vec![cpu],
        ..Default::default()
    }
    .apply()?;
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain system call on the calling thread with a valid parameter.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } != 0 {
        bail!(
            "SCHED_IDLE on CPU {cpu}: {}",
            std::io::Error::last_os_error()
        );
    }
    while !stop.load(Ordering::Relaxed) {
        std::hint::spin_loop();
    }
    Ok(())
}
