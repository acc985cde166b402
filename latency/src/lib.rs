//! Where the time goes between a camera capture and the bytes on a robot link, per hop and end
//! to end, live from the bus or offline from a recording (`lab latency`, the report, the live
//! view).

mod analysis;
mod hops;
pub mod svg;
pub mod trace;

pub use analysis::{Analysis, Chain, RobotCounts, Summary};
pub use hops::{END_TO_END, HOPS, HopHistograms, HopSummary};

use anyhow::Result;
use bus::{Bus, LinkStatus, PoseFrame, Topic, WheelCommand};
use camera_bridge::recording::{self as mcap_file, Message};
use std::fmt::Write;
use std::path::Path;
use std::time::{Duration, Instant};
use trace::Trace;

/// The analysis of a recording, its trace when asked for, and what reading found (a damaged
/// recording is analysed up to its damage).
pub fn offline(
    path: &Path,
    with_trace: bool,
) -> Result<(Analysis, Option<Trace>, mcap_file::Outcome)> {
    let mut a = Analysis::default();
    let mut t = with_trace.then(Trace::default);
    let outcome = mcap_file::read_messages(path, |m| match m {
        Message::Frame(f) => {
            a.frame(&f);
            if let Some(t) = &mut t {
                t.frame(&f);
            }
        }
        Message::Command(c) => {
            if a.command(&c)
                && let Some(t) = &mut t
            {
                t.command(&c);
            }
        }
        Message::Link(l) => {
            if let Some(chain) = a.link(&l)
                && let Some(t) = &mut t
            {
                t.chain(chain);
            }
        }
    })?;
    Ok((a, t, outcome))
}

/// Analyses the running pipeline of `namespace` (robots `0..robots`) until SIGINT/SIGTERM or
/// `duration`, printing the end-to-end figures every `every` to stderr.
pub fn live(namespace: &str, robots: u32, duration: Option<f64>, every: f64) -> Result<Analysis> {
    use iceoryx2::prelude::*;
    let bus = Bus::new(namespace, "lab-latency")?;
    let poses = bus.subscriber::<PoseFrame>(Topic::Poses)?;
    let commands = (0..robots)
        .map(|id| bus.subscriber::<WheelCommand>(Topic::Command(id)))
        .collect::<Result<Vec<_>, _>>()?;
    let links = bus.subscriber::<LinkStatus>(Topic::Link)?;
    let waiter = bus::Waiter::new()?;
    let _poses = waiter.on_event(poses.listener())?;
    let _tick = waiter.every(Duration::from_millis(10))?;
    let mut a = Analysis::default();
    // Reused buffers: steady state allocates nothing.
    let (mut fb, mut cb, mut lb) = (
        Vec::with_capacity(64),
        Vec::with_capacity(64),
        Vec::with_capacity(256),
    );
    let start = Instant::now();
    let mut next_print = every;
    let mut failure = None;
    let _ = waiter.run(|_| {
        // Frames first: a command's skipped frames must already be known as published.
        let step = (|| -> Result<(), bus::BusError> {
            poses.all(&mut fb)?;
            fb.drain(..).for_each(|f| a.frame(&f));
            for c in &commands {
                c.all(&mut cb)?;
                cb.drain(..).for_each(|c| {
                    a.command(&c);
                });
            }
            links.all(&mut lb)?;
            lb.drain(..).for_each(|l| {
                a.link(&l);
            });
            Ok(())
        })();
        if let Err(e) = step {
            failure = Some(e);
            return CallbackProgression::Stop;
        }
        let t = start.elapsed().as_secs_f64();
        if t >= next_print {
            next_print += every;
            let e = a.histograms().summary(END_TO_END, 0, 0);
            eprintln!(
                "lab latency: {t:.0} s, {} frames, end to end: {} samples, p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
                a.summary().frames,
                e.count,
                e.p50_us,
                e.p99_us,
                e.max_us
            );
        }
        if duration.is_some_and(|d| t >= d) {
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    if let Some(e) = failure {
        return Err(e.into());
    }
    Ok(a)
}

/// The summary as a fixed-width table.
pub fn table(s: &Summary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<36} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>10}",
        "hop (µs)",
        "count",
        "min",
        "p50",
        "p90",
        "p99",
        "p99.9",
        "max",
        "mean",
        "std",
        "dropped",
        "superseded"
    );
    // No samples: a dash, not NaN.
    let v = |x: f64| {
        if x.is_finite() {
            format!("{x:.1}")
        } else {
            "-".into()
        }
    };
    for h in &s.hops {
        let _ = writeln!(
            out,
            "{:<36} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>10}",
            h.hop,
            h.count,
            v(h.min_us),
            v(h.p50_us),
            v(h.p90_us),
            v(h.p99_us),
            v(h.p999_us),
            v(h.max_us),
            v(h.mean_us),
            v(h.std_us),
            h.dropped,
            h.superseded
        );
    }
    let _ = writeln!(
        out,
        "frames {} (sequence gaps {})",
        s.frames, s.frames_dropped
    );
    if s.ignored > 0 {
        let _ = writeln!(
            out,
            "{} messages from robots beyond the first {} were not analysed",
            s.ignored,
            bus::MAX_ROBOTS
        );
    }
    for r in &s.robots {
        let _ = writeln!(
            out,
            "robot {:<3} answered {:>6}  superseded at tracker {:>5}  repeated {:>4}  written {:>6}  superseded at driver {:>5}",
            r.robot,
            r.frames_answered,
            r.frames_superseded,
            r.repeated_commands,
            r.written,
            r.superseded_at_driver
        );
    }
    out
}
