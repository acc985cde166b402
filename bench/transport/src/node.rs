//! The benchmark's processes: a camera source that publishes synthetic pose frames on absolute
//! deadlines, trackers that answer each frame with a wheel command, and a driver sink that
//! encodes the e-puck packet, writes it to /dev/null and records every hop from the stamps the
//! messages carry (the same stamps as the pipeline's). Each prints one JSON report on exit.
//!
//! Event mode is the pipeline's topology: one tracker process per robot, every process asleep
//! until a WaitSet (iceoryx2) or poll(2) (sockets) wakes it. Spin mode busy-polls without any
//! event service, with all trackers in one process: on two cores only two pollers can spin
//! (trackers and sink) without starving each other.

use crate::uds::{self, Pod};
use crate::usage::Usage;
use anyhow::{Context, Result, anyhow};
use bus::clock::sleep_until;
use bus::{Bus, PoseFrame, Topic, WheelCommand, now_ns};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use latency::{HopHistograms, HopSummary};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How the hops are carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
pub enum Transport {
    /// The pipeline's iceoryx2 services.
    Iceoryx2,
    /// Unix domain sockets with the same payload bytes.
    Uds,
}

/// How receivers wait.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
pub enum Mode {
    /// Sleep until woken (WaitSet / poll).
    Event,
    /// Busy-poll.
    Spin,
}

/// A benchmark process's part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    /// The camera.
    Source,
    /// One robot's tracker (event mode).
    Tracker,
    /// Every robot's tracker in one polling loop (spin mode).
    Trackers,
    /// The driver.
    Sink,
    /// Publishes a 4096-segment plan, `rate` times a second.
    PlanSender,
    /// Receives the plans into its own memory.
    PlanReceiver,
    /// Keeps every CPU out of its idle state (`lab keep-awake`) until the receivers stop.
    KeepAwake,
}

/// What every benchmark process is told.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// Part to play.
    #[arg(long, value_enum)]
    pub role: Role,
    /// Transport.
    #[arg(long, value_enum)]
    pub transport: Transport,
    /// Wait mode.
    #[arg(long, value_enum)]
    pub mode: Mode,
    /// Frames per second.
    #[arg(long, value_parser = bus::args::positive, allow_negative_numbers = true)]
    pub rate: f64,
    /// Robots.
    #[arg(long)]
    pub robots: u32,
    /// This tracker's robot (role tracker).
    #[arg(long, default_value_t = 0)]
    pub robot: u32,
    /// Bus namespace.
    #[arg(long)]
    pub namespace: String,
    /// Directory of the sockets.
    #[arg(long)]
    pub dir: PathBuf,
    /// CLOCK_MONOTONIC ns of the first frame.
    #[arg(long)]
    pub start_ns: u64,
    /// Seconds of frames.
    #[arg(long, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
    pub duration: f64,
    /// Seconds at the start whose samples are discarded.
    #[arg(long, value_parser = bus::args::seconds, allow_negative_numbers = true)]
    pub warmup: f64,
    /// Priority, CPUs, memory locking (as the pipeline's processes take them).
    #[command(flatten)]
    pub realtime: bus::rt::Realtime,
}

/// A process's report.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct NodeReport {
    /// Resource usage from just before the first frame to the end.
    pub usage: Usage,
    /// Wall time of that span (s).
    pub wall_s: f64,
    /// Messages sent.
    pub sent: u64,
    /// Messages received.
    pub received: u64,
    /// Messages overtaken by a newer one before they were taken.
    pub superseded: u64,
    /// Sends that failed or malformed messages received.
    pub errors: u64,
    /// The sink's per-hop figures.
    pub hops: Vec<HopSummary>,
    /// The source's publishing call, per frame (all subscribers served).
    pub send_call: Option<HopSummary>,
    /// What of the real-time setup was refused (empty: all in force).
    pub refused: Vec<String>,
}

impl NodeArgs {
    pub(crate) fn end_ns(&self) -> u64 {
        self.start_ns + (self.duration * 1e9) as u64
    }

    /// Receivers stay a little longer than the source to take the last frames.
    pub(crate) fn stop_ns(&self) -> u64 {
        self.end_ns() + 300_000_000
    }

    /// The `rate` ticks from the start to the end, each yielded once its absolute deadline has
    /// come (no drift).
    pub(crate) fn ticks(&self) -> impl Iterator<Item = u64> + '_ {
        self.ticks_ahead(0).map(|(k, _)| k)
    }

    /// The ticks with their deadlines, each yielded `lead` ns before it is due.
    fn ticks_ahead(&self, lead: u64) -> impl Iterator<Item = (u64, u64)> + '_ {
        let period = 1e9 / self.rate;
        (0u64..)
            .map(move |k| (k, self.start_ns + (k as f64 * period) as u64))
            .take_while(|&(_, due)| due < self.end_ns())
            .inspect(move |&(_, due)| sleep_until(due.saturating_sub(lead)))
    }

    fn tracker_socket(&self, robot: u32) -> PathBuf {
        self.dir.join(format!("t{robot}.sock"))
    }

    fn sink_socket(&self) -> PathBuf {
        self.dir.join("sink.sock")
    }
}

pub(crate) fn ice<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow!("{what}: {e:?}")
}

/// Resource usage from the moment a process is ready: it sleeps until shortly before the first
/// frame (spinners would otherwise burn the cores other processes need to start).
pub(crate) struct Meter {
    usage: Usage,
    t: u64,
}

impl Meter {
    /// Waits for the start, then starts counting.
    pub(crate) fn ready(a: &NodeArgs) -> Meter {
        sleep_until(a.start_ns.saturating_sub(100_000_000));
        Meter {
            usage: Usage::now(),
            t: now_ns(),
        }
    }

    /// Puts the usage since `ready` into the report.
    pub(crate) fn finish(&self, report: &mut NodeReport) {
        report.usage = Usage::now().since(&self.usage);
        report.wall_s = (now_ns() - self.t) as f64 * 1e-9;
    }
}

fn frame_template(robots: u32) -> PoseFrame {
    let mut f = PoseFrame {
        count: robots.min(bus::MAX_ROBOTS as u32),
        ..Default::default()
    };
    for (i, p) in f.robots[..f.count as usize].iter_mut().enumerate() {
        p.id = i as u32;
        p.visible = 1;
        p.x = 0.2 + 0.05 * i as f64;
        p.y = 0.4;
        p.quality = 1.0;
    }
    f
}

/// How long before each frame the spin-mode source wakes to build it and warm its path.
const SPIN_SOURCE_LEAD_NS: u64 = 150_000;

pub(crate) fn source(a: &NodeArgs) -> Result<NodeReport> {
    // One per process, made once: its size does not matter.
    #[allow(clippy::large_enum_variant)]
    enum Out {
        Event(bus::Publisher<PoseFrame>),
        Spin(iceoryx2::port::publisher::Publisher<ipc::Service, PoseFrame, ()>),
        Uds(UnixDatagram, Vec<PathBuf>),
    }
    let bus = Bus::new(&a.namespace, "bench-source")?;
    let out = match (a.transport, a.mode) {
        (Transport::Iceoryx2, Mode::Event) => Out::Event(bus.publisher(Topic::Poses)?),
        (Transport::Iceoryx2, Mode::Spin) => Out::Spin(
            bus.pubsub::<PoseFrame>(Topic::Poses)?
                .publisher_builder()
                .create()
                .map_err(ice("publisher"))?,
        ),
        (Transport::Uds, _) => Out::Uds(
            UnixDatagram::unbound()?,
            match a.mode {
                Mode::Event => (0..a.robots).map(|r| a.tracker_socket(r)).collect(),
                // Spin mode's one trackers process has one socket.
                Mode::Spin => vec![a.tracker_socket(0)],
            },
        ),
    };
    let mut report = NodeReport::default();
    let mut frame = frame_template(a.robots);
    let mut send_call = HopHistograms::default();
    let meter = Meter::ready(a);
    // Spin mode: every process should poll on a CPU of its own, but two CPUs hold only the
    // trackers and the sink, so the source sleeps beside the sink and spins only in the last
    // stretch before each frame (a quarter period at most, so the sink keeps its CPU while
    // commands pass). There it builds the frame in a loaned sample, as a zero-copy bridge
    // builds it in place, and keeps its publishing path warm until the frame is due: after a
    // sleep the first loan and send here pay for cold caches and TLB (a send took 3-6 us at
    // 100 Hz against 1 us at 2 kHz), so it loans and returns a chunk and refreshes its
    // connections in a loop. Only the stamps are written once the frame is due.
    let lead = match a.mode {
        Mode::Spin => SPIN_SOURCE_LEAD_NS.min((0.25e9 / a.rate) as u64),
        Mode::Event => 0,
    };
    let mut ahead = None;
    for (k, due) in a.ticks_ahead(lead) {
        if let Out::Spin(p) = &out {
            ahead = p.loan_uninit().ok().map(|s| s.write_payload(frame));
        }
        while now_ns() < due {
            // A socket has nothing to rehearse without sending: its source just waits here.
            if let Out::Spin(p) = &out {
                drop(p.loan_uninit());
                // Fails only with a broken service, which the send below reports.
                let _ = p.update_connections();
            }
            std::hint::spin_loop();
        }
        frame.sequence = k + 1;
        frame.capture_ns = now_ns();
        let (ok, published) = match &out {
            Out::Event(p) => {
                frame.publish_ns = now_ns();
                (p.send(frame).is_ok(), frame.publish_ns)
            }
            Out::Spin(_) => match ahead.take() {
                Some(mut s) => {
                    let f = s.payload_mut();
                    f.sequence = frame.sequence;
                    f.capture_ns = frame.capture_ns;
                    f.publish_ns = now_ns();
                    let published = f.publish_ns;
                    (s.send().is_ok(), published)
                }
                None => (false, now_ns()),
            },
            Out::Uds(s, paths) => {
                frame.publish_ns = now_ns();
                let bytes = uds::bytes(&frame);
                // A fan-out: one datagram per tracker, as a socket design would have to.
                (
                    paths.iter().all(|p| s.send_to(bytes, p).is_ok()),
                    frame.publish_ns,
                )
            }
        };
        // How long the publishing call itself took (every subscriber served).
        send_call.record(0, published, now_ns());
        if ok {
            report.sent += 1;
        } else {
            report.errors += 1;
        }
    }
    meter.finish(&mut report);
    report.send_call = Some(send_call.summary(0, 0, 0));
    Ok(report)
}

/// A tracker's answer to a frame (the control law itself is not what is measured here).
fn answer(robot: u32, f: &PoseFrame, received: u64, sequence: u64) -> WheelCommand {
    let p = f.robots[(robot as usize).min(bus::MAX_ROBOTS - 1)];
    WheelCommand {
        sequence,
        robot_id: robot,
        mode: bus::Mode::Track.code(),
        v: 0.1,
        omega: (0.5 - p.x).atan2(0.5 - p.y),
        left: 300,
        right: 320,
        _pad: 0,
        stamps: bus::Stamps {
            capture_ns: f.capture_ns,
            bridge_publish_ns: f.publish_ns,
            tracker_receive_ns: received,
            tracker_publish_ns: 0,
            frame_sequence: f.sequence,
        },
    }
}

/// Keeps the newest of what arrived, counting the ones it overtook.
fn newest<T>(v: T, last: &mut Option<T>, superseded: &mut u64, received: &mut u64) {
    *received += 1;
    if last.replace(v).is_some() {
        *superseded += 1;
    }
}

pub(crate) fn tracker(a: &NodeArgs) -> Result<NodeReport> {
    let mut report = NodeReport::default();
    let meter;
    let r = a.robot;
    match a.transport {
        Transport::Iceoryx2 => {
            let bus = Bus::new(&a.namespace, &format!("bench-tracker-{r}"))?;
            let poses = bus.subscriber::<PoseFrame>(Topic::Poses)?;
            let commands = bus.publisher::<WheelCommand>(Topic::Command(r))?;
            let waiter = bus::Waiter::new()?;
            let _guard = waiter.on_event(poses.listener())?;
            let mut buf = Vec::with_capacity(16);
            meter = Meter::ready(a);
            serve(&waiter, a, |_| {
                if let Some(f) = drain_bus(&poses, &mut buf, &mut report)? {
                    let mut c = answer(r, &f, now_ns(), report.sent + 1);
                    c.stamps.tracker_publish_ns = now_ns();
                    commands.send(c)?;
                    report.sent += 1;
                }
                Ok(())
            })?;
        }
        Transport::Uds => {
            let sock = uds::bind(&a.tracker_socket(r))?;
            // Blocking sends: a full datagram queue at the sink (max_dgram_qlen) waits rather
            // than losing the command.
            let out = UnixDatagram::unbound()?;
            let sink = a.sink_socket();
            let mut buf = vec![0u8; 4096];
            let mut set = Vec::with_capacity(1);
            meter = Meter::ready(a);
            while now_ns() < a.stop_ns() {
                uds::wait_readable(&[&sock], Duration::from_millis(50), &mut set);
                let mut frame = None;
                while let Some(f) = uds::try_recv::<PoseFrame>(&sock, &mut buf, &mut report.errors)?
                {
                    newest(f, &mut frame, &mut report.superseded, &mut report.received);
                }
                if let Some(f) = frame {
                    let mut c = answer(r, &f, now_ns(), report.sent + 1);
                    c.stamps.tracker_publish_ns = now_ns();
                    send_uds(&out, &c, &sink, &mut report);
                }
            }
        }
    }
    meter.finish(&mut report);
    Ok(report)
}

/// The event loop of the pipeline's processes: `step` on every wake-up of `waitset` (plus a
/// 50 ms tick to notice the end), until the receivers' stop time.
pub(crate) fn serve(
    waiter: &bus::Waiter,
    a: &NodeArgs,
    mut step: impl FnMut(bus::waiter::Wake) -> Result<()>,
) -> Result<()> {
    let _tick = waiter.every(Duration::from_millis(50))?;
    let mut failure = None;
    waiter.run(|id| {
        if now_ns() >= a.stop_ns() {
            return CallbackProgression::Stop;
        }
        match step(id) {
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        }
    })?;
    failure.map_or(Ok(()), Err)
}

/// Takes everything waiting on `sub` into `buf`, keeps the newest, counts the rest as
/// superseded.
fn drain_bus<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    sub: &bus::Subscriber<T>,
    buf: &mut Vec<T>,
    report: &mut NodeReport,
) -> Result<Option<T>> {
    buf.clear();
    sub.all(buf)?;
    report.received += buf.len() as u64;
    report.superseded += (buf.len() as u64).saturating_sub(1);
    Ok(buf.last().copied())
}

fn send_uds<T: Pod>(sock: &UnixDatagram, v: &T, to: &Path, report: &mut NodeReport) {
    match sock.send_to(uds::bytes(v), to) {
        Ok(_) => report.sent += 1,
        Err(_) => report.errors += 1,
    }
}

pub(crate) fn trackers(a: &NodeArgs) -> Result<NodeReport> {
    let mut report = NodeReport::default();
    let meter;
    let mut polls = 0u32;
    let mut done = || {
        polls = polls.wrapping_add(1);
        polls.is_multiple_of(1024) && now_ns() >= a.stop_ns()
    };
    // One process answers every robot, so it takes each frame once (one subscription, one
    // socket), as any multi-robot process would; event mode has the per-robot fan-out.
    match a.transport {
        Transport::Iceoryx2 => {
            let bus = Bus::new(&a.namespace, "bench-trackers")?;
            let poses = bus
                .pubsub::<PoseFrame>(Topic::Poses)?
                .subscriber_builder()
                .create()
                .map_err(ice("subscriber"))?;
            let pubs = (0..a.robots)
                .map(|r| {
                    bus.pubsub::<WheelCommand>(Topic::Command(r))?
                        .publisher_builder()
                        .create()
                        .map_err(ice("publisher"))
                })
                .collect::<Result<Vec<_>>>()?;
            meter = Meter::ready(a);
            while !done() {
                // Zero-copy: the frame is read where the bridge wrote it, after it is stamped
                // received; each command is built in its loaned sample and stamped last.
                let mut frame = None;
                while let Some(s) = poses.receive().map_err(ice("receive"))? {
                    let t = now_ns();
                    newest(
                        (s, t),
                        &mut frame,
                        &mut report.superseded,
                        &mut report.received,
                    );
                }
                if let Some((f, received)) = frame {
                    answer_all(a, f.payload(), received, &mut report, |r, c, report| {
                        let mut s = pubs[r as usize]
                            .loan_uninit()
                            .map_err(ice("loan"))?
                            .write_payload(c);
                        s.payload_mut().stamps.tracker_publish_ns = now_ns();
                        s.send().map_err(ice("send"))?;
                        report.sent += 1;
                        Ok(())
                    })?;
                }
            }
        }
        Transport::Uds => {
            let sock = uds::bind(&a.tracker_socket(0))?;
            let out = UnixDatagram::unbound()?;
            let sink = a.sink_socket();
            let mut buf = vec![0u8; 4096];
            meter = Meter::ready(a);
            while !done() {
                let mut frame = None;
                while let Some(f) = uds::try_recv::<PoseFrame>(&sock, &mut buf, &mut report.errors)?
                {
                    let t = now_ns();
                    newest(
                        (f, t),
                        &mut frame,
                        &mut report.superseded,
                        &mut report.received,
                    );
                }
                if let Some((f, received)) = frame {
                    answer_all(a, &f, received, &mut report, |_, mut c, report| {
                        c.stamps.tracker_publish_ns = now_ns();
                        send_uds(&out, &c, &sink, report);
                        Ok(())
                    })?;
                }
            }
        }
    }
    meter.finish(&mut report);
    // A superseded frame is one each robot never answered.
    report.superseded *= u64::from(a.robots);
    Ok(report)
}

/// Every robot's answer to frame `f`, in turn; `send` stamps each as it goes out.
fn answer_all(
    a: &NodeArgs,
    f: &PoseFrame,
    received: u64,
    report: &mut NodeReport,
    mut send: impl FnMut(u32, WheelCommand, &mut NodeReport) -> Result<()>,
) -> Result<()> {
    for r in 0..a.robots {
        let c = answer(r, f, received, report.sent + 1);
        send(r, c, report)?;
    }
    Ok(())
}

/// The driver's part: what it does between receiving a command and the bytes leaving.
struct Wire {
    null: std::fs::File,
    hops: HopHistograms,
    warm_from: u64,
}

impl Wire {
    fn write_all(&mut self, taken: &mut Vec<(WheelCommand, u64)>, report: &mut NodeReport) {
        for (c, received) in taken.drain(..) {
            self.write(&c, received, report);
        }
    }

    fn write(&mut self, c: &WheelCommand, received: u64, report: &mut NodeReport) {
        let packet = robot_driver::sercom::epuck1_frame(c.left, c.right);
        if self.null.write_all(&packet).is_err() {
            report.errors += 1;
        }
        let wire = now_ns();
        let c = &c.stamps;
        if c.capture_ns < self.warm_from {
            return;
        }
        let h = &mut self.hops;
        h.record(0, c.capture_ns, c.bridge_publish_ns);
        h.record(1, c.bridge_publish_ns, c.tracker_receive_ns);
        h.record(2, c.tracker_receive_ns, c.tracker_publish_ns);
        h.record(3, c.tracker_publish_ns, received);
        h.record(4, received, wire);
        h.record(latency::END_TO_END, c.capture_ns, wire);
    }
}

pub(crate) fn sink(a: &NodeArgs) -> Result<NodeReport> {
    let mut report = NodeReport::default();
    let meter;
    let mut wire = Wire {
        null: std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/null")
            .context("open /dev/null")?,
        hops: HopHistograms::default(),
        warm_from: a.start_ns + (a.warmup * 1e9) as u64,
    };
    // What one pass took, stamped as received; written after the pass, as the driver hands
    // commands to its link threads rather than receiving the next robot's after a write.
    let mut taken: Vec<(WheelCommand, u64)> = Vec::with_capacity(4 * a.robots as usize);
    match (a.transport, a.mode) {
        (Transport::Iceoryx2, Mode::Event) => {
            let bus = Bus::new(&a.namespace, "bench-sink")?;
            let subs = (0..a.robots)
                .map(|r| bus.subscriber::<WheelCommand>(Topic::Command(r)))
                .collect::<Result<Vec<_>, _>>()?;
            let waiter = bus::Waiter::new()?;
            let guards = subs
                .iter()
                .map(|s| waiter.on_event(s.listener()))
                .collect::<Result<Vec<_>, _>>()
                .map_err(ice("attach"))?;
            let mut buf = Vec::with_capacity(16);
            meter = Meter::ready(a);
            // As the driver does: only the robots whose channel woke it.
            serve(&waiter, a, |id| {
                for (s, g) in subs.iter().zip(&guards) {
                    if !id.has_event_from(g) {
                        continue;
                    }
                    if let Some(c) = drain_bus(s, &mut buf, &mut report)? {
                        taken.push((c, now_ns()));
                    }
                }
                wire.write_all(&mut taken, &mut report);
                Ok(())
            })?;
        }
        (Transport::Iceoryx2, Mode::Spin) => {
            let bus = Bus::new(&a.namespace, "bench-sink")?;
            let subs = (0..a.robots)
                .map(|r| {
                    bus.pubsub::<WheelCommand>(Topic::Command(r))?
                        .subscriber_builder()
                        .create()
                        .map_err(ice("subscriber"))
                })
                .collect::<Result<Vec<_>>>()?;
            meter = Meter::ready(a);
            let mut polls = 0u32;
            loop {
                for s in &subs {
                    let mut cmd = None;
                    while let Some(c) = s.receive().map_err(ice("receive"))? {
                        let t = now_ns();
                        newest(
                            (*c, t),
                            &mut cmd,
                            &mut report.superseded,
                            &mut report.received,
                        );
                    }
                    taken.extend(cmd);
                }
                wire.write_all(&mut taken, &mut report);
                polls = polls.wrapping_add(1);
                if polls.is_multiple_of(1024) && now_ns() >= a.stop_ns() {
                    break;
                }
            }
        }
        (Transport::Uds, mode) => {
            let sock = uds::bind(&a.sink_socket())?;
            let mut buf = vec![0u8; 4096];
            let mut set = Vec::with_capacity(1);
            meter = Meter::ready(a);
            let mut polls = 0u32;
            loop {
                if mode == Mode::Event {
                    uds::wait_readable(&[&sock], Duration::from_millis(50), &mut set);
                }
                // One socket carries every robot: each command is the newest of its robot.
                while let Some(c) =
                    uds::try_recv::<WheelCommand>(&sock, &mut buf, &mut report.errors)?
                {
                    report.received += 1;
                    taken.push((c, now_ns()));
                }
                wire.write_all(&mut taken, &mut report);
                polls = polls.wrapping_add(1);
                if (mode == Mode::Event || polls.is_multiple_of(1024)) && now_ns() >= a.stop_ns() {
                    break;
                }
            }
        }
    }
    meter.finish(&mut report);
    report.hops = (0..latency::HOPS.len())
        .map(|h| wire.hops.summary(h, 0, 0))
        .collect();
    Ok(report)
}
