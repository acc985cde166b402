//! `perimeter_bridge`: one host's bus and a Zenoh session, joined. docs/hosts.md.

use anyhow::{Context, Result, anyhow, bail};
use bridge::channels::{self, Channel};
use bridge::clocks::{Beat, Clocks, Offset};
use bridge::hold::Holds;
use bridge::peers::{Change, DEADLINE_MS, HEARTBEAT_MS, Peers};
use bridge::stamps::Restamp;
use bridge::wire::{self, WireError};
use bus::image::{ImagePublisher, ImageSubscriber};
use bus::{
    Bus, EStop, GuardHeader, GuardPublisher, GuardSubscriber, LinkStatus, Mode, PlanHeader,
    PlanPublisher, PlanSubscriber, PoseFrame, Publisher, RetireRequest, Subscriber, WheelCommand,
    now_ns,
};
use clap::Parser;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

/// Forward chosen channels between this host's bus and the other hosts' bridges over Zenoh
/// (peer mode, no multicast scouting: every link is an explicit --listen or --connect
/// endpoint). Samples cross byte for byte behind a header that names their type and layout
/// version; a frame that does not match is counted and never published. Channels that keep
/// their last sample (plan, guard, estop) are answered to late joiners. Every bridge puts a
/// heartbeat every 50 ms; when an expected --peer falls silent for --deadline-ms, every robot
/// whose commands this bridge imports is sent a stop at once (the driver's own command
/// timeout would stop it a little later), and the stall is counted; those robots are then held
/// (their commands not forwarded, their link status not sent back) until an imported plan
/// header says something new about them (docs/hosts.md). The heartbeats also
/// measure each peer's clock offset (as NTP does); imported stamps are moved onto this host's
/// clock, and a peer's samples are forwarded only once its offset is known. Standard output
/// says `peers up` once every --peer has joined; everything else goes to standard error.
#[derive(Parser, Debug)]
#[command(name = "perimeter_bridge", version)]
struct Args {
    /// This host's bus namespace.
    #[arg(long)]
    namespace: String,
    /// This bridge's name among the lab's hosts (its heartbeat's key).
    #[arg(long)]
    name: String,
    /// The lab: the Zenoh keys are perimeter/<LAB>/… on every host.
    #[arg(long, default_value = "lab")]
    lab: String,
    /// Channels from this bus to Zenoh: poses, camera:N (camera N's frames, for
    /// `camera_bridge merge`), plan, guard, estop, link, retire, images (the newest camera
    /// image, for a detector on another host), commands:FIRST-LAST.
    #[arg(long, default_value = "")]
    export: String,
    /// Channels from Zenoh to this bus (the same names).
    #[arg(long = "import", default_value = "")]
    import_: String,
    /// Zenoh endpoint to listen on (e.g. tcp/0.0.0.0:7447); repeatable.
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint of another host's bridge to connect to; repeatable.
    #[arg(long)]
    connect: Vec<String>,
    /// Another bridge that must be alive (its --name); repeatable. Until each is heard the
    /// bridge says it is waiting; when one falls silent the robots commanded through it stop.
    #[arg(long = "peer")]
    peers: Vec<String>,
    /// Silence after which a peer is lost (ms).
    #[arg(long, default_value_t = DEADLINE_MS, value_parser = clap::value_parser!(u64).range(100..=10_000))]
    deadline_ms: u64,
    /// User name for Zenoh's user/password authentication (with --password-file): every
    /// bridge of the lab must present a pair the others' --credentials-file lists.
    #[arg(long, requires = "password_file")]
    user: Option<String>,
    /// File holding this bridge's password (one line).
    #[arg(long, requires = "user")]
    password_file: Option<PathBuf>,
    /// File of `user:password` lines this bridge accepts from the others.
    #[arg(long, requires = "user")]
    credentials_file: Option<PathBuf>,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long, value_parser = bus::args::positive_seconds)]
    duration: Option<f64>,
}

/// Longest a sample on an exported channel waits for the loop (bridge_bench hop: 250 µs
/// halves the 1 ms poll's per-hop latency for a few per cent of a core at 4000 wake-ups a
/// second).
const POLL: Duration = Duration::from_micros(250);

/// A frame that came in over Zenoh, by the index of its import.
enum Incoming {
    Sample(usize, Vec<u8>),
    /// A bridge's heartbeat, its bytes, and when it came (this host's clock).
    Heartbeat(String, Vec<u8>, u64),
}

/// What an imported channel publishes on the bus.
enum Sink {
    Poses(Publisher<PoseFrame>),
    Command(u32, Publisher<WheelCommand>),
    Link(Publisher<LinkStatus>),
    EStop(Publisher<EStop>),
    Retire(Publisher<RetireRequest>),
    Plan(PlanPublisher),
    Guard(GuardPublisher),
    Images(ImagePublisher),
}

/// What an exported channel reads from the bus.
enum Source {
    Poses(Subscriber<PoseFrame>),
    Command(Subscriber<WheelCommand>),
    Link(Subscriber<LinkStatus>),
    EStop(Subscriber<EStop>),
    Retire(Subscriber<RetireRequest>),
    Plan(PlanSubscriber),
    Guard(GuardSubscriber),
    Images(ImageSubscriber),
}

fn sink(bus: &Bus, c: Channel) -> Result<Sink> {
    Ok(match c {
        Channel::Poses | Channel::Camera(_) => Sink::Poses(bus.publisher(c.topic())?),
        Channel::Command(id) => Sink::Command(id, bus.publisher(c.topic())?),
        Channel::Link => Sink::Link(bus.publisher(c.topic())?),
        Channel::EStop => Sink::EStop(bus.publisher(c.topic())?),
        Channel::Retire => Sink::Retire(bus.publisher(c.topic())?),
        Channel::Plan => Sink::Plan(bus.plan_publisher()?),
        Channel::Guard => Sink::Guard(bus.guard_publisher()?),
        Channel::Images => Sink::Images(bus.image_publisher()?),
    })
}

fn source(bus: &Bus, c: Channel) -> Result<Source> {
    Ok(match c {
        Channel::Poses | Channel::Camera(_) => Source::Poses(bus.subscriber(c.topic())?),
        Channel::Command(_) => Source::Command(bus.subscriber(c.topic())?),
        Channel::Link => Source::Link(bus.subscriber(c.topic())?),
        Channel::EStop => Source::EStop(bus.subscriber(c.topic())?),
        Channel::Retire => Source::Retire(bus.subscriber(c.topic())?),
        Channel::Plan => Source::Plan(bus.plan_subscriber()?),
        Channel::Guard => Source::Guard(bus.guard_subscriber()?),
        Channel::Images => Source::Images(bus.image_subscriber()?),
    })
}

/// A sample from `origin`, its stamps moved onto this host's clock.
fn local<T: Restamp>(mut v: T, origin: &str, clocks: &Clocks) -> Result<T, Refused> {
    let offset: Offset = clocks
        .offset(origin)
        .ok_or_else(|| Refused::Unsynced(origin.to_string()))?;
    v.restamp(&|s| offset.to_local(s));
    Ok(v)
}

/// A fixed-size sample decoded from a frame, on this host's clock.
fn decoded<T: Restamp + iceoryx2::prelude::ZeroCopySend + Copy>(
    frame: &[u8],
    clocks: &Clocks,
) -> Result<T, Refused> {
    let (v, origin) = wire::decode::<T>(frame)?;
    local(v, origin, clocks)
}

/// What the loop must know of a frame it published.
enum Published {
    /// A command: the last one per robot is what the stop on loss follows.
    Command(WheelCommand),
    /// A plan header, which may release held robots.
    Plan(Box<PlanHeader>),
    Other,
}

impl Sink {
    /// Decodes a frame and publishes it, its stamps on this host's clock; a held robot's
    /// command is not published.
    fn publish(&self, frame: &[u8], clocks: &Clocks, holds: &Holds) -> Result<Published, Refused> {
        match self {
            Sink::Poses(p) => send(p, decoded(frame, clocks)?),
            Sink::Link(p) => send(p, decoded(frame, clocks)?),
            Sink::EStop(p) => send(p, decoded(frame, clocks)?),
            Sink::Retire(p) => send(p, decoded(frame, clocks)?),
            Sink::Command(id, p) => {
                let c: WheelCommand = decoded(frame, clocks)?;
                if c.robot_id != *id {
                    return Err(Refused::Robot(c.robot_id, *id));
                }
                if holds.holds(c.robot_id) {
                    return Err(Refused::Held);
                }
                send(p, c)?;
                return Ok(Published::Command(c));
            }
            Sink::Plan(p) => {
                let (h, items, origin) =
                    wire::decode_sliced::<PlanHeader>(frame, |h| h.segment_count as usize)?;
                let h = local(h, origin, clocks)?;
                p.send(&h, &items).map_err(Refused::Bus)?;
                return Ok(Published::Plan(Box::new(h)));
            }
            Sink::Guard(p) => {
                let (h, items, origin) =
                    wire::decode_sliced::<GuardHeader>(frame, |h| h.value_count as usize)?;
                p.send(&local(h, origin, clocks)?, &items)
                    .map_err(Refused::Bus)
            }
            Sink::Images(p) => {
                let (h, pixels, origin) = wire::decode_image(frame)?;
                p.send_drawn(local(h, origin, clocks)?, |image| {
                    image.copy_from_slice(pixels)
                })
                .map_err(Refused::Bus)
            }
        }
        .map(|()| Published::Other)
    }
}

impl Sink {
    /// Delivers the last sample to local subscribers that joined since (the channels that keep
    /// it): a tracker started after the plan came over still gets it.
    fn refresh(&self) -> Result<(), bus::BusError> {
        match self {
            Sink::Plan(p) => p.update_connections(),
            Sink::Guard(p) => p.update_connections(),
            Sink::EStop(p) => p.update_connections(),
            _ => Ok(()),
        }
    }
}

fn send<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy>(
    p: &Publisher<T>,
    v: T,
) -> Result<(), Refused> {
    p.send(v).map(drop).map_err(Refused::Bus)
}

/// Why an incoming frame was not published.
enum Refused {
    Wire(WireError),
    /// A command for robot .0 under robot .1's key.
    Robot(u32, u32),
    /// From a bridge whose clock offset is not measured yet (its stamps cannot be moved).
    Unsynced(String),
    /// A command for a robot held since a stall.
    Held,
    Bus(bus::BusError),
}

impl From<WireError> for Refused {
    fn from(e: WireError) -> Refused {
        Refused::Wire(e)
    }
}

impl Source {
    /// Frames for the samples that arrived since the last call (the newest alone for the
    /// channels that keep their last sample).
    /// `me` is this bridge's name, which the frames carry. A held robot's link status is not
    /// sent: to the other side its link is down.
    fn drain(&self, out: &mut Vec<Vec<u8>>, me: &str, holds: &Holds) -> Result<()> {
        fn all<T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy>(
            s: &Subscriber<T>,
            out: &mut Vec<Vec<u8>>,
            me: &str,
        ) -> Result<()> {
            let mut v = Vec::new();
            s.all(&mut v)?;
            out.extend(v.iter().map(|x| wire::encode(x, me)));
            Ok(())
        }
        match self {
            Source::Poses(s) => all(s, out, me)?,
            Source::Command(s) => all(s, out, me)?,
            Source::Link(s) => {
                let mut v = Vec::new();
                s.all(&mut v)?;
                out.extend(
                    v.iter()
                        .filter(|l| !holds.holds(l.robot_id))
                        .map(|l| wire::encode(l, me)),
                );
            }
            Source::Retire(s) => all(s, out, me)?,
            Source::EStop(s) => out.extend(s.latest()?.map(|e| wire::encode(&e, me))),
            Source::Plan(s) => {
                out.extend(s.latest()?.map(|(h, i)| wire::encode_sliced(&h, &i, me)))
            }
            Source::Guard(s) => {
                out.extend(s.latest()?.map(|(h, i)| wire::encode_sliced(&h, &i, me)))
            }
            // The newest image alone, as a detector takes it.
            Source::Images(s) => {
                out.extend(s.latest_with(|h, pixels| wire::encode_image(h, pixels, me))?)
            }
        }
        Ok(())
    }
}

fn config(args: &Args) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow!("zenoh configuration {key} = {value}: {e}"))
    };
    let list = |v: &[String]| {
        format!(
            "[{}]",
            v.iter()
                .map(|s| format!("{s:?}"))
                .collect::<Vec<_>>()
                .join(",")
        )
    };
    set(&mut c, "mode", "\"peer\"".into())?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "listen/endpoints", list(&args.listen))?;
    set(&mut c, "connect/endpoints", list(&args.connect))?;
    if let (Some(user), Some(file)) = (&args.user, &args.password_file) {
        let password = std::fs::read_to_string(file)
            .with_context(|| format!("{}: reading the password", file.display()))?;
        let password = password.trim();
        if password.is_empty() {
            bail!("{}: the password file is empty", file.display());
        }
        set(&mut c, "transport/auth/usrpwd/user", format!("{user:?}"))?;
        set(
            &mut c,
            "transport/auth/usrpwd/password",
            format!("{password:?}"),
        )?;
        if let Some(dict) = &args.credentials_file {
            let text = std::fs::read_to_string(dict)
                .with_context(|| format!("{}: reading the credentials", dict.display()))?;
            for (i, line) in text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
            {
                if !line.contains(':') {
                    bail!("{}:{}: expected user:password", dict.display(), i + 1);
                }
            }
            set(
                &mut c,
                "transport/auth/usrpwd/dictionary_file",
                format!("{:?}", dict.display().to_string()),
            )?;
        }
    }
    Ok(c)
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("perimeter_bridge: error: {e:#}");
        std::process::exit(1);
    }
}

fn run(args: &Args) -> Result<()> {
    let exports = channels::parse(&args.export).map_err(|e| anyhow!("--export: {e}"))?;
    let imports = channels::parse(&args.import_).map_err(|e| anyhow!("--import: {e}"))?;
    if let Some(c) = exports.iter().find(|c| imports.contains(c)) {
        bail!("channel {c:?} is both exported and imported: it would come back round");
    }
    if exports.is_empty() && imports.is_empty() {
        bail!("nothing to forward: give --export and/or --import");
    }
    bus::ports::check_namespace(&args.lab).map_err(|e| anyhow!("--lab: {e}"))?;
    let bus = Bus::new(&args.namespace, &format!("bridge-{}", args.name))?;
    let session = zenoh::open(config(args)?)
        .wait()
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))?;
    let (tx, rx): (Sender<Incoming>, Receiver<Incoming>) = channel();

    // Exports: a bus subscriber and a Zenoh publisher each; the last frame of the channels
    // that keep it answers late joiners' queries.
    let mut outs = Vec::new();
    let mut _queryables = Vec::new();
    for &c in &exports {
        let key = c.key(&args.lab);
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(if c.keeps_last() {
                CongestionControl::Block
            } else {
                CongestionControl::Drop
            })
            .express(true)
            .wait()
            .map_err(|e| anyhow!("Zenoh publisher {key}: {e}"))?;
        let last: Arc<Mutex<Option<Vec<u8>>>> = Arc::default();
        if c.keeps_last() {
            let cache = last.clone();
            _queryables.push(
                session
                    .declare_queryable(key.clone())
                    .callback(move |query| {
                        let frame = cache.lock().map(|f| f.clone()).unwrap_or(None);
                        if let Some(frame) = frame {
                            let _ = query.reply(query.key_expr().clone(), frame).wait();
                        }
                    })
                    .wait()
                    .map_err(|e| anyhow!("Zenoh queryable {key}: {e}"))?,
            );
        }
        outs.push((c, source(&bus, c)?, publisher, last, 0u64));
    }

    // Imports: a Zenoh subscriber feeding the main loop, and a bus publisher each.
    let mut ins = Vec::new();
    let mut _subscribers = Vec::new();
    for (i, &c) in imports.iter().enumerate() {
        let key = c.key(&args.lab);
        let tx = tx.clone();
        _subscribers.push(
            session
                .declare_subscriber(key.clone())
                .callback(move |s| {
                    let _ = tx.send(Incoming::Sample(i, s.payload().to_bytes().into_owned()));
                })
                .wait()
                .map_err(|e| anyhow!("Zenoh subscriber {key}: {e}"))?,
        );
        ins.push((c, sink(&bus, c)?, 0u64));
    }
    let heartbeat_prefix = format!("perimeter/{}/bridge/", args.lab);
    let heartbeat = session
        .declare_publisher(format!("{heartbeat_prefix}{}", args.name))
        .express(true)
        .wait()
        .map_err(|e| anyhow!("Zenoh heartbeat publisher: {e}"))?;
    let hb_tx = tx.clone();
    let prefix = heartbeat_prefix.clone();
    let _heartbeats = session
        .declare_subscriber(format!("{heartbeat_prefix}*"))
        .callback(move |s| {
            // Stamped here, not when the main loop gets to it: the offset's round trip.
            let received = now_ns();
            if let Some(name) = s.key_expr().as_str().strip_prefix(&prefix) {
                let _ = hb_tx.send(Incoming::Heartbeat(
                    name.to_string(),
                    s.payload().to_bytes().into_owned(),
                    received,
                ));
            }
        })
        .wait()
        .map_err(|e| anyhow!("Zenoh heartbeat subscriber: {e}"))?;
    let ask_history = |tx: &Sender<Incoming>| -> Result<()> {
        for (i, c) in imports.iter().enumerate().filter(|(_, c)| c.keeps_last()) {
            let tx = tx.clone();
            session
                .get(c.key(&args.lab))
                .timeout(Duration::from_secs(2))
                .callback(move |reply| {
                    if let Ok(sample) = reply.result() {
                        let _ = tx.send(Incoming::Sample(
                            i,
                            sample.payload().to_bytes().into_owned(),
                        ));
                    }
                })
                .wait()
                .map_err(|e| anyhow!("Zenoh query {}: {e}", c.key(&args.lab)))?;
        }
        Ok(())
    };

    let mut peers = Peers::new(&args.peers, args.deadline_ms * 1_000_000);
    let mut clocks = Clocks::new(&args.name);
    let (mut unsynced, mut bad_beats) = (0u64, 0u64);
    // The robots commanded through this bridge: their last command, for the stop on loss.
    let mut commanded: HashMap<u32, WheelCommand> = HashMap::new();
    let (mut refused, mut refused_by): (u64, HashMap<String, u64>) = (0, HashMap::new());
    // Robots stopped by a stall, until the plan takes note of them; their commands not sent.
    let (mut holds, mut held) = (Holds::default(), 0u64);
    eprintln!(
        "perimeter_bridge: {} on namespace {} ready: exporting {:?}, importing {:?}; {}",
        args.name,
        args.namespace,
        exports,
        imports,
        if args.peers.is_empty() {
            "no peers to wait for".to_string()
        } else {
            format!("waiting for {}", args.peers.join(", "))
        }
    );
    let started = Instant::now();
    let mut next_beat = Instant::now();
    let mut frames = Vec::new();
    let mut waiting_said = Instant::now();
    let mut all_up_said = false;
    let mut last_turn = Instant::now();
    // The loop waits for frames from Zenoh (handled as they come) and otherwise drains the
    // exported channels every POLL: a frame waits at most that long to leave.
    while bus.pause(Duration::ZERO) {
        let first = rx.recv_timeout(POLL).ok();
        if args
            .duration
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        let now = Instant::now();
        // This bridge stood still past the deadline (frozen, starved): it cannot vouch for
        // any link, and the heartbeats queued meanwhile would make every peer look alive.
        let stood = now.duration_since(last_turn);
        last_turn = now;
        if stood > Duration::from_millis(args.deadline_ms) {
            for change in peers.lose_all() {
                if let Change::Lost(name) = change {
                    let why = format!(
                        "unheard while this bridge stood still for {} ms",
                        stood.as_millis()
                    );
                    stall(&name, &why, &ins, &commanded, &mut holds);
                }
            }
        }
        if now >= next_beat {
            for (_, sink, _) in &ins {
                sink.refresh()?;
            }
            heartbeat
                .put(clocks.beat(now_ns()).encode())
                .wait()
                .map_err(|e| anyhow!("Zenoh heartbeat: {e}"))?;
            next_beat = now + Duration::from_millis(HEARTBEAT_MS);
        }
        for (_, source, publisher, last, sent) in &mut outs {
            frames.clear();
            source.drain(&mut frames, &args.name, &holds)?;
            for f in frames.drain(..) {
                publisher
                    .put(f.clone())
                    .wait()
                    .map_err(|e| anyhow!("Zenoh put: {e}"))?;
                *sent += 1;
                if let Ok(mut l) = last.lock() {
                    *l = Some(f);
                }
            }
        }
        for incoming in first
            .into_iter()
            .chain(std::iter::from_fn(|| rx.try_recv().ok()))
        {
            match incoming {
                // A peer joins once its clock is measured (before, its stamps could not be
                // moved onto ours, and its samples are held back). A bridge whose clock was
                // just measured, or a peer that comes back, may hold the plan this host has
                // not seen: ask for the last samples then.
                Incoming::Heartbeat(name, bytes, received) => {
                    let beat = match Beat::decode(&bytes) {
                        Ok(b) => b,
                        Err(e) => {
                            bad_beats += 1;
                            if bad_beats == 1 || bad_beats % 100 == 0 {
                                eprintln!(
                                    "perimeter_bridge: ignored a heartbeat under {name:?}: {e} ({bad_beats} so far)"
                                );
                            }
                            continue;
                        }
                    };
                    let first = clocks.offset(&name).is_none();
                    clocks.heard(&name, &beat, received);
                    let Some(offset) = clocks.offset(&name) else {
                        continue;
                    };
                    let clock = format!(
                        "its clock {:+.6} s from ours, within {:.3} ms",
                        offset.ns as f64 * 1e-9,
                        offset.round_trip_ns as f64 * 0.5e-6
                    );
                    match peers.heard(&name, received) {
                        Some(Change::Joined(n)) => {
                            eprintln!("perimeter_bridge: peer {n} joined ({clock})")
                        }
                        Some(Change::Regained(n)) => {
                            eprintln!("perimeter_bridge: peer {n} is back");
                            ask_history(&tx)?;
                        }
                        _ if first => eprintln!("perimeter_bridge: bridge {name} heard ({clock})"),
                        _ => {}
                    }
                    if first {
                        ask_history(&tx)?;
                    }
                }
                Incoming::Sample(i, frame) => {
                    let (channel, sink, received) = &mut ins[i];
                    match sink.publish(&frame, &clocks, &holds) {
                        Ok(published) => {
                            *received += 1;
                            match published {
                                Published::Command(c) => {
                                    commanded.insert(c.robot_id, c);
                                }
                                Published::Plan(h) => {
                                    for r in holds.plan(&h) {
                                        eprintln!(
                                            "perimeter_bridge: robot {r} released: plan {} says something new of it since the stall; its commands and link status cross again",
                                            h.plan_id
                                        );
                                    }
                                }
                                Published::Other => {}
                            }
                        }
                        Err(Refused::Held) => held += 1,
                        Err(Refused::Unsynced(origin)) => {
                            unsynced += 1;
                            if unsynced == 1 || unsynced % 100 == 0 {
                                eprintln!(
                                    "perimeter_bridge: held back a frame on {} from {origin:?}, whose clock is not measured yet ({unsynced} so far)",
                                    channel.key(&args.lab)
                                );
                            }
                        }
                        Err(why) => {
                            refused += 1;
                            let reason = match why {
                                Refused::Wire(e) => e.to_string(),
                                Refused::Robot(got, key) => {
                                    format!("a command for robot {got} under robot {key}'s key")
                                }
                                Refused::Bus(e) => format!("bus: {e}"),
                                Refused::Unsynced(_) | Refused::Held => {
                                    unreachable!("counted above")
                                }
                            };
                            // Said the first time, then every hundredth: a flood must not
                            // drown the log.
                            let n = refused_by.entry(reason.clone()).or_default();
                            *n += 1;
                            if *n == 1 || *n % 100 == 0 {
                                eprintln!(
                                    "perimeter_bridge: refused a frame on {} ({} bytes): {reason} ({n} so far)",
                                    channel.key(&args.lab),
                                    frame.len()
                                );
                            }
                        }
                    }
                }
            }
        }
        for change in peers.check(now_ns()) {
            if let Change::Lost(name) = change {
                let why = format!("silent for {} ms", args.deadline_ms);
                stall(&name, &why, &ins, &commanded, &mut holds);
            }
        }
        // On stdout, once, for whoever waits on this host's side (lab run, before planning).
        if !all_up_said && peers.all_up() {
            println!("peers up");
            let _ = std::io::Write::flush(&mut std::io::stdout());
            all_up_said = true;
        }
        if !peers.all_up() && !peers.any_lost() && waiting_said.elapsed() > Duration::from_secs(5) {
            eprintln!(
                "perimeter_bridge: still waiting for {}",
                args.peers.join(", ")
            );
            waiting_said = Instant::now();
        }
    }
    // Shutting down: the robots this bridge commanded get a stop, as from a tracker that ends.
    stop_all(&ins, &commanded);
    let sent: u64 = outs.iter().map(|o| o.4).sum();
    let received: u64 = ins.iter().map(|i| i.2).sum();
    eprintln!(
        "perimeter_bridge: {} stopped: {sent} frames out, {received} in, {refused} refused, {unsynced} held back before their sender's clock was measured, {bad_beats} bad heartbeats, {} network stalls, {held} commands of held robots not forwarded (still held: {:?})",
        args.name,
        peers.stalls,
        holds.held()
    );
    Ok(())
}

fn sorted(commanded: &HashMap<u32, WheelCommand>) -> Vec<u32> {
    let mut ids: Vec<u32> = commanded.keys().copied().collect();
    ids.sort_unstable();
    ids
}

/// Peer `name` is lost: every robot whose commands came in through this bridge gets a stop
/// and is held.
fn stall(
    name: &str,
    why: &str,
    ins: &[(Channel, Sink, u64)],
    commanded: &HashMap<u32, WheelCommand>,
    holds: &mut Holds,
) {
    eprintln!(
        "perimeter_bridge: network stall: peer {name} {why}; stopping the robots commanded through it: {:?}",
        sorted(commanded)
    );
    stop_all(ins, commanded);
    holds.stall(&sorted(commanded));
    if !commanded.is_empty() {
        eprintln!(
            "perimeter_bridge: holding robots {:?} stopped until the plan says something new of them (a new plan, the stop, or their loss): their commands are not forwarded and their link status not sent back",
            holds.held()
        );
    }
}

/// A stop for every robot whose commands came in through this bridge.
fn stop_all(ins: &[(Channel, Sink, u64)], commanded: &HashMap<u32, WheelCommand>) {
    for (_, sink, _) in ins {
        if let Sink::Command(id, p) = sink
            && let Some(last) = commanded.get(id)
        {
            let stop = WheelCommand {
                sequence: last.sequence + 1,
                mode: Mode::Stop.code(),
                v: 0.0,
                omega: 0.0,
                left: 0,
                right: 0,
                ..*last
            };
            if let Err(e) = p.send(stop) {
                eprintln!("perimeter_bridge: could not send robot {id} its stop: {e}");
            }
        }
    }
}
