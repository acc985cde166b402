//! Plan delivery: a 4096-segment plan (header + 448 KB of segments) from the planner's process
//! to a tracker's, over the plan service or a Unix stream socket, until the receiver has read
//! every segment (a checksum over them): in place in shared memory for iceoryx2, from its read
//! buffer for the socket. The header's `start_ns` carries the send stamp here.

use crate::node::{Meter, Mode, NodeArgs, NodeReport, Transport, ice, serve};
use crate::uds;
use anyhow::{Context, Result};
use bus::{Bus, PlanHeader, PlanSegment, now_ns};
use iceoryx2::prelude::*;
use latency::{END_TO_END, HOPS, HopHistograms};
use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::time::Duration;

/// Segments of the benchmark plan.
pub const SEGMENTS: usize = 4096;

fn segments() -> Vec<PlanSegment> {
    (0..SEGMENTS)
        .map(|i| {
            let t = i as f64 * 0.01;
            PlanSegment {
                t0: t,
                duration: 0.01,
                q: [0.3 + t * 1e-3, 0.6, 0.5, 0.0],
                qd: [1e-3, 0.0, 0.0, 0.0],
                u: [0.0; 4],
            }
        })
        .collect()
}

/// Publishes the plan `rate` times a second.
pub fn sender(a: &NodeArgs) -> Result<NodeReport> {
    let segs = segments();
    let mut report = NodeReport::default();
    let bus = Bus::new(&a.namespace, "bench-plan-sender")?;
    // One per process, made once: its size does not matter.
    #[allow(clippy::large_enum_variant)]
    enum Out {
        Event(bus::PlanPublisher),
        Spin(iceoryx2::port::publisher::Publisher<ipc::Service, [PlanSegment], PlanHeader>),
        Uds(UnixStream),
    }
    let out = match (a.transport, a.mode) {
        (Transport::Iceoryx2, Mode::Event) => Out::Event(bus.plan_publisher()?),
        (Transport::Iceoryx2, Mode::Spin) => Out::Spin(
            bus.plan_service()?
                .publisher_builder()
                .max_loaned_samples(1)
                .initial_max_slice_len(SEGMENTS)
                .create()
                .map_err(ice("plan publisher"))?,
        ),
        (Transport::Uds, _) => {
            let path = a.dir.join("plan.sock");
            let stream = loop {
                match UnixStream::connect(&path) {
                    Ok(s) => break s,
                    Err(_) if now_ns() < a.start_ns => std::thread::sleep(Duration::from_millis(5)),
                    Err(e) => return Err(e).context("connect to the plan receiver"),
                }
            };
            Out::Uds(stream)
        }
    };
    let meter = Meter::ready(a);
    for k in a.ticks() {
        // The plan is stamped once it is ready in the sender's memory: for iceoryx2 it is built
        // in the loaned shared memory (as a planner can), for the socket in its own buffer.
        let header = || PlanHeader {
            plan_id: k + 1,
            start_ns: now_ns(),
            segment_count: SEGMENTS as u32,
            ..Default::default()
        };
        let sent = match &out {
            Out::Event(p) => p.send_built(SEGMENTS, |i| segs[i], header).is_ok(),
            Out::Spin(p) => p
                .loan_slice_uninit(SEGMENTS)
                .map_err(|e| format!("{e:?}"))
                .and_then(|s| {
                    let mut s = s.write_from_fn(|i| segs[i]);
                    *s.user_header_mut() = header();
                    s.send().map_err(|e| format!("{e:?}"))
                })
                .is_ok(),
            Out::Uds(s) => {
                let mut s = s;
                s.write_all(uds::bytes(&header())).is_ok()
                    && s.write_all(uds::slice_bytes(&segs)).is_ok()
            }
        };
        if sent {
            report.sent += 1;
        } else {
            report.errors += 1;
        }
    }
    meter.finish(&mut report);
    Ok(report)
}

/// Reads every byte of the plan (a wrapping sum of its 64-bit words, which the compiler
/// vectorises: the cost is the memory traffic, as when a tracker reads the plan).
fn checksum(segments: &[PlanSegment]) -> u64 {
    segments
        .iter()
        .map(|s| {
            [s.t0, s.duration]
                .iter()
                .chain(&s.q)
                .chain(&s.qd)
                .chain(&s.u)
                .fold(0u64, |a, x| a.wrapping_add(x.to_bits()))
        })
        .fold(0u64, u64::wrapping_add)
}

/// Receives plans, reads them, and records send → read latency.
pub fn receiver(a: &NodeArgs) -> Result<NodeReport> {
    let mut report = NodeReport::default();
    let mut hops = HopHistograms::default();
    let warm_from = a.start_ns + (a.warmup * 1e9) as u64;
    let expected = checksum(&segments());
    let mut got = |header: &PlanHeader, segments: &[PlanSegment], report: &mut NodeReport| {
        let sum = checksum(segments);
        let read = now_ns();
        report.received += 1;
        if segments.len() != SEGMENTS || sum != expected {
            report.errors += 1;
        } else if header.start_ns >= warm_from {
            hops.record(END_TO_END, header.start_ns, read);
        }
    };
    let meter;
    match (a.transport, a.mode) {
        (Transport::Iceoryx2, Mode::Event) => {
            let bus = Bus::new(&a.namespace, "bench-plan-receiver")?;
            let sub = bus.plan_subscriber()?;
            let waiter = bus::Waiter::new()?;
            let _g = waiter.on_event(sub.listener())?;
            meter = Meter::ready(a);
            serve(&waiter, a, |_| {
                sub.latest_with(|h, segs| got(h, segs, &mut report))?;
                Ok(())
            })?;
        }
        (Transport::Iceoryx2, Mode::Spin) => {
            let bus = Bus::new(&a.namespace, "bench-plan-receiver")?;
            let sub = bus
                .plan_service()?
                .subscriber_builder()
                .create()
                .map_err(ice("plan subscriber"))?;
            meter = Meter::ready(a);
            while now_ns() < a.stop_ns() {
                if let Some(s) = sub.receive().map_err(ice("receive"))? {
                    got(s.user_header(), s.payload(), &mut report);
                }
            }
        }
        (Transport::Uds, mode) => {
            let path = a.dir.join("plan.sock");
            let _ = std::fs::remove_file(&path);
            let listener = UnixListener::bind(&path)?;
            listener.set_nonblocking(true)?;
            let mut stream = loop {
                match listener.accept() {
                    Ok((s, _)) => break s,
                    Err(e) if e.kind() == ErrorKind::WouldBlock && now_ns() < a.stop_ns() => {
                        std::thread::sleep(Duration::from_millis(2))
                    }
                    Err(e) => return Err(e).context("accept the plan sender"),
                }
            };
            stream.set_nonblocking(mode == Mode::Spin)?;
            stream.set_read_timeout(Some(Duration::from_millis(50)))?;
            let mut header = PlanHeader::default();
            let mut segs = vec![PlanSegment::default(); SEGMENTS];
            let head = size_of::<PlanHeader>();
            let size = head + SEGMENTS * size_of::<PlanSegment>();
            let mut have = 0;
            meter = Meter::ready(a);
            while now_ns() < a.stop_ns() {
                let into = if have < head {
                    &mut uds::bytes_mut(&mut header)[have..]
                } else {
                    &mut uds::slice_bytes_mut(&mut segs)[have - head..]
                };
                match stream.read(into) {
                    Ok(0) => break, // the sender finished
                    Ok(n) => have += n,
                    Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                    Err(e) => return Err(e).context("read a plan"),
                }
                if have == size {
                    have = 0;
                    got(&header, &segs, &mut report);
                }
            }
        }
    }
    meter.finish(&mut report);
    report.hops = (0..HOPS.len()).map(|h| hops.summary(h, 0, 0)).collect();
    Ok(report)
}
