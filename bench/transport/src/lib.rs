//! `transport_bench`: the pipeline's hops (camera → trackers → driver) with synthetic pose frames,
//! over the pipeline's iceoryx2 services and over Unix domain sockets with the same payload
//! bytes, in event and spin mode, at several rates and fleet sizes — all in one run, so the
//! figures compare within one machine state. Plus the delivery of a 4096-segment plan.
//!
//! Every configuration runs as separate processes (this binary's hidden `node` mode), each
//! reporting its CPU time; the driver sink measures every hop from the messages' stamps.

mod node;
mod plan;
mod probe;
pub mod uds;
mod usage;

pub use node::{Mode, NodeArgs, NodeReport, Role, Transport};
pub use usage::Usage;

use anyhow::{Context, Result, bail};
use bus::rt::Realtime;
use lab::launch::Launcher;
use lab::run::realtime;
use latency::{END_TO_END, HopSummary};
use serde::Serialize;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Duration;

/// Runs one benchmark process and prints its report.
pub fn node_main(a: &NodeArgs) -> Result<()> {
    // Before the ports: a spinning poller must sit on its CPU while the others connect. The
    // benchmark's ports map nothing later that locking must cover.
    let applied = a.realtime.apply()?;
    let mut report = match a.role {
        Role::Source => node::source(a)?,
        Role::Tracker => node::tracker(a)?,
        Role::Trackers => node::trackers(a)?,
        Role::Sink => node::sink(a)?,
        Role::PlanSender => plan::sender(a)?,
        Role::PlanReceiver => plan::receiver(a)?,
        Role::KeepAwake => {
            lab::awake::spin_all(&[], || bus::now_ns() >= a.stop_ns())?;
            NodeReport::default()
        }
    };
    report.refused = applied.warnings;
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}

/// What to run (the options of `transport_bench`).
#[derive(Debug, Clone, clap::Args)]
pub struct Settings {
    /// Frame rates (Hz), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "30,100,500", value_parser = bus::args::positive, allow_negative_numbers = true)]
    pub rates: Vec<f64>,
    /// Fleet sizes, comma-separated (at most 32).
    #[arg(long, value_delimiter = ',', default_value = "4,16,32")]
    pub robots: Vec<u32>,
    /// Wait modes.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "event,spin")]
    pub modes: Vec<Mode>,
    /// Transports.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "iceoryx2,uds"
    )]
    pub transports: Vec<Transport>,
    /// Scheduling of the event-mode processes (spin mode always pins its pollers and keeps
    /// normal scheduling: two SCHED_FIFO spinners would starve everything else).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "normal,realtime,awake"
    )]
    pub scheduling: Vec<Scheduling>,
    /// Seconds of frames per configuration.
    #[arg(long, default_value_t = 3.0, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
    pub duration: f64,
    /// Seconds discarded at the start of each configuration.
    #[arg(long, default_value_t = 0.5, value_parser = bus::args::seconds, allow_negative_numbers = true)]
    pub warmup: f64,
    /// Plans per second in the plan-delivery benchmark (0 skips it).
    #[arg(long, default_value_t = 50.0, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
    pub plan_rate: f64,
    /// Seconds of plans per configuration.
    #[arg(long, default_value_t = 3.0, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
    pub plan_duration: f64,
}

/// How the event-mode processes are scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
pub enum Scheduling {
    /// The kernel's default: no priority, no pinning.
    Normal,
    /// `lab run --realtime`'s setup: SCHED_FIFO (source 30, trackers 20, sink 10), trackers
    /// pinned round-robin, memory locked.
    Realtime,
    /// The real-time setup with `lab keep-awake` spinning on every CPU (`lab run --realtime
    /// --keep-awake`).
    Awake,
}

/// The machine the figures come from.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// CPU model.
    pub cpu: String,
    /// Logical CPUs available.
    pub cpus: usize,
    /// Kernel release.
    pub kernel: String,
    /// What handing the CPU to another process costs here (None if it could not be measured).
    pub hand_over: Option<probe::HandOver>,
}

impl Machine {
    fn this(hand_over: Option<probe::HandOver>) -> Machine {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        Machine {
            cpu: cpuinfo
                .lines()
                .find_map(|l| l.strip_prefix("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
                .unwrap_or_else(|| "unknown".into()),
            cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease")
                .map(|s| s.trim().to_string())
                .unwrap_or_else(|_| "unknown".into()),
            hand_over,
        }
    }
}

/// CPU time per second of run, per process kind (ms/s; 1000 = one core busy).
#[derive(Debug, Clone, Serialize)]
pub struct Cpu {
    /// The camera source.
    pub source: f64,
    /// All tracker processes together.
    pub trackers: f64,
    /// Tracker processes.
    pub tracker_processes: usize,
    /// The driver sink.
    pub sink: f64,
}

/// One pipeline configuration's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Frames per second.
    pub rate: f64,
    /// Robots.
    pub robots: u32,
    /// Wait mode.
    pub mode: Mode,
    /// Scheduling.
    pub scheduling: Scheduling,
    /// Transport.
    pub transport: Transport,
    /// What of the real-time setup the processes were refused (empty: all in force).
    pub refused: Vec<String>,
    /// Per hop (the sink's view), after warm-up.
    pub hops: Vec<HopSummary>,
    /// Frames the source published.
    pub frames: u64,
    /// Commands the sink received (all robots).
    pub commands: u64,
    /// Messages overtaken before they were taken (trackers + sink).
    pub superseded: u64,
    /// Frame × robot pairs no command answered: the trackers took a newer frame first (in spin
    /// mode a descheduled poller falls behind and skips to the newest, by design).
    pub unanswered: u64,
    /// Failed sends and malformed messages.
    pub errors: u64,
    /// CPU time.
    pub cpu: Cpu,
    /// The source's publishing call (µs): part of the publish → tracker hop.
    pub send_call: Option<HopSummary>,
}

/// One plan-delivery configuration's figures.
#[derive(Debug, Clone, Serialize)]
pub struct PlanRow {
    /// Wait mode.
    pub mode: Mode,
    /// Transport.
    pub transport: Transport,
    /// Send → receiver holds its copy.
    pub delivery: HopSummary,
    /// Plans sent / received.
    pub sent: u64,
    /// Plans received.
    pub received: u64,
    /// CPU ms/s of sender and receiver.
    pub cpu: (f64, f64),
}

/// Everything one `transport_bench` measured.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    /// Where.
    pub machine: Machine,
    /// Seconds per configuration.
    pub duration_s: f64,
    /// Pipeline configurations.
    pub rows: Vec<Row>,
    /// Plan delivery.
    pub plans: Vec<PlanRow>,
}

struct Config<'a> {
    transport: Transport,
    mode: Mode,
    rate: f64,
    robots: u32,
    duration: f64,
    warmup: f64,
    /// (name, role, robot, real-time setup) of every process, started in this order.
    processes: &'a [(String, Role, u32, Realtime)],
}

/// Runs one configuration's processes; their reports by name.
fn run_config(k: usize, c: &Config) -> Result<Vec<(String, NodeReport)>> {
    let exe = std::env::current_exe().context("where is this binary")?;
    let bin_dir = exe.parent().map(PathBuf::from).unwrap_or_default();
    let program = exe
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "transport_bench".into());
    let namespace = format!("bench{}-{k}", std::process::id());
    // Short: socket paths are limited to 108 bytes.
    let dir = std::env::temp_dir().join(format!("pmb{}-{k}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
    // Time for every process to start and connect before the first frame.
    let setup = 0.8 + 0.06 * c.processes.len() as f64;
    let start_ns = bus::now_ns() + (setup * 1e9) as u64;
    let mut launcher = Launcher::new(bin_dir, dir.clone());
    let mut outs = Vec::new();
    for (name, role, robot, realtime) in c.processes {
        let args: Vec<String> = [
            "node",
            "--role",
            role_name(*role),
            "--transport",
            transport_name(c.transport),
            "--mode",
            mode_name(c.mode),
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([
            format!("--rate={}", c.rate),
            format!("--robots={}", c.robots),
            format!("--robot={robot}"),
            format!("--namespace={namespace}"),
            format!("--dir={}", dir.display()),
            format!("--start-ns={start_ns}"),
            format!("--duration={}", c.duration),
            format!("--warmup={}", c.warmup),
        ])
        .chain(realtime.to_args())
        .collect();
        let out = launcher.spawn(name, &program, &args, true)?;
        outs.push((name.clone(), out));
    }
    let finished = launcher.wait_all(Duration::from_secs_f64(setup + c.duration + 10.0));
    if !finished {
        launcher.stop(&[], Duration::from_secs(1));
    }
    let mut reports = Vec::new();
    let mut failed = Vec::new();
    for (name, out) in outs {
        let mut text = String::new();
        if let Some(mut o) = out {
            use std::io::Read;
            let _ = o.read_to_string(&mut text);
        }
        let ok = launcher.status(&name).is_some_and(|s| s.success());
        match serde_json::from_str::<NodeReport>(text.trim()) {
            Ok(r) if ok => reports.push((name, r)),
            _ => failed.push(name),
        }
    }
    let _ = bus::ports::remove_namespace(&namespace);
    if failed.is_empty() {
        let _ = std::fs::remove_dir_all(&dir);
    } else {
        bail!(
            "benchmark processes {failed:?} failed (logs in {})",
            dir.display()
        );
    }
    Ok(reports)
}

fn role_name(r: Role) -> &'static str {
    match r {
        Role::Source => "source",
        Role::Tracker => "tracker",
        Role::Trackers => "trackers",
        Role::Sink => "sink",
        Role::PlanSender => "plan-sender",
        Role::PlanReceiver => "plan-receiver",
        Role::KeepAwake => "keep-awake",
    }
}

fn transport_name(t: Transport) -> &'static str {
    match t {
        Transport::Iceoryx2 => "iceoryx2",
        Transport::Uds => "uds",
    }
}

/// "event", "ev+rt" (event mode, real-time setup), "ev+rt+aw" (and keep-awake) or "spin".
fn setup_name(m: Mode, s: Scheduling) -> &'static str {
    match (m, s) {
        (Mode::Event, Scheduling::Realtime) => "ev+rt",
        (Mode::Event, Scheduling::Awake) => "ev+rt+aw",
        _ => mode_name(m),
    }
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Event => "event",
        Mode::Spin => "spin",
    }
}

/// CPU ms per second of wall time.
fn per_second(u: &Usage, wall_s: f64) -> f64 {
    if wall_s > 0.0 {
        u.cpu_s / wall_s * 1e3
    } else {
        0.0
    }
}

/// Runs everything `s` asks for, printing progress to stderr.
pub fn run(s: &Settings) -> Result<Results> {
    let mut rows = Vec::new();
    let mut k = 0;
    let allowed = bus::rt::allowed_cpus();
    // Before any configuration, on a quiet machine.
    let hand_over = probe::measure(&allowed);
    // Spin mode: both pollers on CPUs of their own, the (sleeping) source beside the sink; a
    // poller that migrates or shares its CPU measures the scheduler, not the transport.
    let spin_pin = |k: usize| Realtime {
        cpus: (allowed.len() >= 2)
            .then(|| allowed[k])
            .into_iter()
            .collect(),
        ..Realtime::default()
    };
    for &rate in &s.rates {
        for &robots in &s.robots {
            let setups = s.modes.iter().flat_map(|&m| match m {
                Mode::Event => s.scheduling.iter().map(|&x| (m, x)).collect::<Vec<_>>(),
                Mode::Spin => vec![(m, Scheduling::Normal)],
            });
            for (mode, scheduling) in setups {
                for &transport in &s.transports {
                    let setup = |rt: Realtime| match scheduling {
                        Scheduling::Normal => Realtime::default(),
                        Scheduling::Realtime | Scheduling::Awake => rt,
                    };
                    let awake = (scheduling == Scheduling::Awake)
                        .then(|| ("keep-awake".into(), Role::KeepAwake, 0, Realtime::default()));
                    let processes: Vec<(String, Role, u32, Realtime)> = match mode {
                        Mode::Event => awake
                            .into_iter()
                            .chain(std::iter::once((
                                "sink".into(),
                                Role::Sink,
                                0,
                                setup(realtime::driver()),
                            )))
                            .chain((0..robots).map(|r| {
                                (
                                    format!("tracker-{r}"),
                                    Role::Tracker,
                                    r,
                                    setup(realtime::tracker(r as usize, &allowed)),
                                )
                            }))
                            .chain(std::iter::once((
                                "source".into(),
                                Role::Source,
                                0,
                                setup(realtime::bridge()),
                            )))
                            .collect(),
                        Mode::Spin => vec![
                            ("sink".into(), Role::Sink, 0, spin_pin(1)),
                            ("trackers".into(), Role::Trackers, 0, spin_pin(0)),
                            ("source".into(), Role::Source, 0, spin_pin(1)),
                        ],
                    };
                    eprintln!(
                        "transport_bench: {rate} Hz, {robots} robots, {} mode, {} ...",
                        setup_name(mode, scheduling),
                        transport_name(transport)
                    );
                    k += 1;
                    let reports = run_config(
                        k,
                        &Config {
                            transport,
                            mode,
                            rate,
                            robots,
                            duration: s.duration,
                            warmup: s.warmup,
                            processes: &processes,
                        },
                    )?;
                    let get = |n: &str| reports.iter().find(|(name, _)| name == n).map(|r| &r.1);
                    let (Some(sink), Some(source)) = (get("sink"), get("source")) else {
                        bail!("missing reports");
                    };
                    let trackers: Vec<&NodeReport> = reports
                        .iter()
                        .filter(|(n, _)| n.starts_with("tracker"))
                        .map(|r| &r.1)
                        .collect();
                    let mut refused: Vec<String> =
                        reports.iter().flat_map(|r| r.1.refused.clone()).collect();
                    refused.sort();
                    refused.dedup();
                    rows.push(Row {
                        rate,
                        robots,
                        mode,
                        scheduling,
                        transport,
                        refused,
                        hops: sink.hops.clone(),
                        frames: source.sent,
                        commands: sink.received,
                        superseded: sink.superseded
                            + trackers.iter().map(|t| t.superseded).sum::<u64>(),
                        unanswered: trackers.iter().map(|t| t.superseded).sum::<u64>(),
                        errors: source.errors
                            + sink.errors
                            + trackers.iter().map(|t| t.errors).sum::<u64>(),
                        cpu: Cpu {
                            source: per_second(&source.usage, source.wall_s),
                            trackers: trackers
                                .iter()
                                .map(|t| per_second(&t.usage, t.wall_s))
                                .sum(),
                            tracker_processes: trackers.len(),
                            sink: per_second(&sink.usage, sink.wall_s),
                        },
                        send_call: source.send_call.clone(),
                    });
                }
            }
        }
    }
    let mut plans = Vec::new();
    if s.plan_rate > 0.0 {
        for &mode in &s.modes {
            for &transport in &s.transports {
                eprintln!(
                    "transport_bench: plan delivery ({} segments), {} mode, {} ...",
                    plan::SEGMENTS,
                    mode_name(mode),
                    transport_name(transport)
                );
                k += 1;
                let pin = |k| match mode {
                    Mode::Spin => spin_pin(k),
                    Mode::Event => Realtime::default(),
                };
                let processes = [
                    ("receiver".to_string(), Role::PlanReceiver, 0, pin(0)),
                    ("sender".to_string(), Role::PlanSender, 0, pin(1)),
                ];
                let reports = run_config(
                    k,
                    &Config {
                        transport,
                        mode,
                        rate: s.plan_rate,
                        robots: 1,
                        duration: s.plan_duration,
                        warmup: s.warmup,
                        processes: &processes,
                    },
                )?;
                let (rx, tx) = (&reports[0].1, &reports[1].1);
                plans.push(PlanRow {
                    mode,
                    transport,
                    delivery: rx.hops[END_TO_END].clone(),
                    sent: tx.sent,
                    received: rx.received,
                    cpu: (
                        per_second(&tx.usage, tx.wall_s),
                        per_second(&rx.usage, rx.wall_s),
                    ),
                });
            }
        }
    }
    Ok(Results {
        machine: Machine::this(hand_over),
        duration_s: s.duration,
        rows,
        plans,
    })
}

fn find(
    r: &Results,
    rate: f64,
    robots: u32,
    (mode, scheduling): (Mode, Scheduling),
    t: Transport,
) -> Option<&Row> {
    r.rows.iter().find(|x| {
        x.rate == rate
            && x.robots == robots
            && x.mode == mode
            && x.scheduling == scheduling
            && x.transport == t
    })
}

/// The results as tables, with the iceoryx2 / sockets ratios and the latency targets.
pub fn table(r: &Results) -> String {
    let mut o = String::new();
    let m = &r.machine;
    let _ = writeln!(
        o,
        "machine: {} ({} CPUs), Linux {}; {} s per configuration",
        m.cpu, m.cpus, m.kernel, r.duration_s
    );
    if let Some(h) = &m.hand_over {
        let _ = write!(
            o,
            "hand-over between two processes (p50, one way): {:.1} µs on one CPU",
            h.same_cpu_us
        );
        if let Some(c) = h.cross_cpu_us {
            let _ = write!(o, ", {c:.1} µs across two");
        }
        let _ = writeln!(o);
    }
    let _ = writeln!(
        o,
        "\n{:>5} {:>3} {:<8} {:<8} | {:>9} | {:>16} | {:>16} | {:>40} | {:>11} | {:>20}",
        "Hz",
        "N",
        "mode",
        "via",
        "send p50",
        "pub→tracker p50/p99",
        "→driver p50/p99",
        "end to end p50 / p90 / p99 / p99.9 / max (µs)",
        "cmds/expect",
        "CPU ms/s src/trk/drv"
    );
    for x in &r.rows {
        let h = |i: usize| &x.hops[i];
        let e = h(END_TO_END);
        let _ = writeln!(
            o,
            "{:>5} {:>3} {:<8} {:<8} | {:>9.1} | {:>7.1} {:>8.1} | {:>7.1} {:>8.1} | {:>7.1} {:>7.1} {:>7.1} {:>7.1} {:>8.1} | {:>5}/{:<5} | {:>6.1} {:>6.1} {:>6.1}",
            x.rate,
            x.robots,
            setup_name(x.mode, x.scheduling),
            transport_name(x.transport),
            x.send_call.as_ref().map_or(f64::NAN, |c| c.p50_us),
            h(1).p50_us,
            h(1).p99_us,
            h(3).p50_us,
            h(3).p99_us,
            e.p50_us,
            e.p90_us,
            e.p99_us,
            e.p999_us,
            e.max_us,
            x.commands,
            x.frames * u64::from(x.robots),
            x.cpu.source,
            x.cpu.trackers,
            x.cpu.sink
        );
    }
    let mut refused: Vec<&String> = r.rows.iter().flat_map(|x| &x.refused).collect();
    refused.sort();
    refused.dedup();
    for w in refused {
        let _ = writeln!(o, "note: the real-time setup was not in force: {w}");
    }
    let _ = writeln!(
        o,
        "\niceoryx2 / sockets (p50; below 1 means iceoryx2 is faster):"
    );
    for x in r.rows.iter().filter(|x| x.transport == Transport::Iceoryx2) {
        if let Some(u) = find(r, x.rate, x.robots, (x.mode, x.scheduling), Transport::Uds) {
            let q = |i: usize| x.hops[i].p50_us / u.hops[i].p50_us;
            let _ = writeln!(
                o,
                "{:>5} Hz {:>3} robots {:<8}: pub→tracker {:.2}, tracker→driver {:.2}, end to end {:.2} (p99 {:.2}); CPU {:.2}",
                x.rate,
                x.robots,
                setup_name(x.mode, x.scheduling),
                q(1),
                q(3),
                q(END_TO_END),
                x.hops[END_TO_END].p99_us / u.hops[END_TO_END].p99_us,
                (x.cpu.source + x.cpu.trackers + x.cpu.sink)
                    / (u.cpu.source + u.cpu.trackers + u.cpu.sink)
            );
        }
    }
    if !r.plans.is_empty() {
        let _ = writeln!(
            o,
            "\nplan delivery ({} segments, {} KB): send → receiver holds its copy (µs)",
            plan::SEGMENTS,
            (size_of::<bus::PlanHeader>() + plan::SEGMENTS * size_of::<bus::PlanSegment>()) / 1024
        );
        for p in &r.plans {
            let d = &p.delivery;
            let _ = writeln!(
                o,
                "  {:<5} {:<8} p50 {:>8.1}  p90 {:>8.1}  p99 {:>8.1}  max {:>8.1}  ({} of {} plans, CPU sender/receiver {:.1}/{:.1} ms/s)",
                mode_name(p.mode),
                transport_name(p.transport),
                d.p50_us,
                d.p90_us,
                d.p99_us,
                d.max_us,
                p.received,
                p.sent,
                p.cpu.0,
                p.cpu.1
            );
        }
        for mode in [Mode::Event, Mode::Spin] {
            let get = |t| r.plans.iter().find(|p| p.mode == mode && p.transport == t);
            if let (Some(i), Some(u)) = (get(Transport::Iceoryx2), get(Transport::Uds)) {
                let _ = writeln!(
                    o,
                    "  {:<5} iceoryx2 / sockets p50 {:.2}",
                    mode_name(mode),
                    i.delivery.p50_us / u.delivery.p50_us
                );
            }
        }
    }
    let _ = writeln!(o, "\ntargets:");
    let verdict = |ok: bool| if ok { "met" } else { "MISSED" };
    for scheduling in [Scheduling::Normal, Scheduling::Realtime, Scheduling::Awake] {
        let Some(x) = find(r, 100.0, 16, (Mode::Event, scheduling), Transport::Iceoryx2) else {
            continue;
        };
        let p99 = x.hops[END_TO_END].p99_us;
        let _ = writeln!(
            o,
            "  {:<8} 100 Hz, 16 robots: end-to-end p99 {p99:.1} µs < 500 µs: {}",
            setup_name(Mode::Event, scheduling),
            verdict(p99 < 500.0)
        );
    }
    for x in r
        .rows
        .iter()
        .filter(|x| x.mode == Mode::Spin && x.transport == Transport::Iceoryx2)
    {
        let worst = [1, 3]
            .map(|i| x.hops[i].p50_us)
            .into_iter()
            .fold(0.0, f64::max);
        let e2e = x.hops[END_TO_END].p50_us;
        let ratio = find(
            r,
            x.rate,
            x.robots,
            (Mode::Spin, Scheduling::Normal),
            Transport::Uds,
        )
        .map(|u| u.hops[END_TO_END].p50_us / e2e)
        .unwrap_or(f64::NAN);
        let _ = writeln!(
            o,
            "  spin, {:>3} Hz, {:>2} robots: transport hop p50 {worst:.2} µs < 2 µs: {}; sockets / iceoryx2 end-to-end p50 {ratio:.2} ≥ 2: {}",
            x.rate,
            x.robots,
            verdict(worst < 2.0),
            verdict(ratio >= 2.0)
        );
    }
    let get = |t| {
        r.plans
            .iter()
            .find(|p| p.mode == Mode::Spin && p.transport == t)
    };
    if let (Some(i), Some(u)) = (get(Transport::Iceoryx2), get(Transport::Uds)) {
        let ratio = u.delivery.p50_us / i.delivery.p50_us;
        let _ = writeln!(
            o,
            "  plan, spin: sockets / iceoryx2 p50 {ratio:.2} ≥ 2: {}",
            verdict(ratio >= 2.0)
        );
    }
    o
}
