//! `bridge_bench`: what crossing hosts costs. `hop` runs two `perimeter_bridge` processes on
//! two bus namespaces joined over loopback Zenoh and measures, beside the same hop in shared
//! memory: per-message latency (pose frames one way, wheel commands the same way, as a driver
//! host receives them), throughput, and the bridges' CPU time per forwarded message.
//! `delay-proxy` is a TCP relay that holds every byte for a fixed time each way: put it
//! between two bridges (a host's `connect` endpoint) to see what a slow network does to a run.
//! On SIGUSR1 it also cuts the network for `--cut-ms`: nothing gets through either way, and
//! what was sent meanwhile arrives when the cut ends, as TCP delivers it over a cable pulled
//! and plugged back. docs/hosts.md, "Measured".

use anyhow::{Context, Result, bail};
use bus::{Bus, PoseFrame, Publisher, Subscriber, Topic, WheelCommand, now_ns};
use clap::{Parser, Subcommand};
use std::collections::HashMap;
use std::io::{BufRead, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "bridge_bench",
    version,
    about = "Measures perimeter_bridge beside shared memory (latency, throughput, CPU per message), and relays TCP with a fixed delay to rehearse a slow network."
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Two bridges on two namespaces over loopback: latency quantiles of pose frames and
    /// commands beside shared memory, throughput, CPU per forwarded message.
    Hop {
        /// Messages a second in the latency phase (each of poses and commands).
        #[arg(long, default_value_t = 200.0, value_parser = bus::args::positive)]
        rate: f64,
        /// Seconds of the latency phase.
        #[arg(long, default_value_t = 5.0, value_parser = bus::args::positive_seconds)]
        seconds: f64,
        /// Seconds of each throughput step (1000, 2000, 5000, 10000 and 20000 a second).
        #[arg(long, default_value_t = 1.0, value_parser = bus::args::positive_seconds)]
        burst_seconds: f64,
        /// Hold every byte between the bridges this long each way (ms; a delay-proxy between them).
        #[arg(long, default_value_t = 0)]
        delay_ms: u64,
    },
    /// Relay TCP connections from --listen to --to, holding every byte --delay-ms each way;
    /// on SIGUSR1, cut the network for --cut-ms (nothing crosses; what was sent meanwhile
    /// arrives when the cut ends, in order).
    DelayProxy {
        /// Address to accept on (e.g. 127.0.0.1:7448).
        #[arg(long)]
        listen: String,
        /// Address to relay to (e.g. 127.0.0.1:7447).
        #[arg(long)]
        to: String,
        /// Delay each way (ms).
        #[arg(long)]
        delay_ms: u64,
        /// How long a cut lasts (ms).
        #[arg(long, default_value_t = 800)]
        cut_ms: u64,
    },
}

fn main() {
    let result = match Cli::parse().command {
        Cmd::Hop {
            rate,
            seconds,
            burst_seconds,
            delay_ms,
        } => hop(rate, seconds, burst_seconds, delay_ms),
        Cmd::DelayProxy {
            listen,
            to,
            delay_ms,
            cut_ms,
        } => TcpListener::bind(&listen)
            .with_context(|| format!("listen on {listen}"))
            .and_then(|l| {
                eprintln!(
                    "bridge_bench: relaying {listen} -> {to}, {delay_ms} ms each way; SIGUSR1 cuts it for {cut_ms} ms"
                );
                cut_on_sigusr1(Duration::from_millis(cut_ms));
                relay(l, to, Duration::from_millis(delay_ms))
            }),
    };
    if let Err(e) = result {
        eprintln!("bridge_bench: error: {e:#}");
        std::process::exit(1);
    }
}

/// Set by SIGUSR1: a cut is asked for.
static CUT_ASKED: AtomicBool = AtomicBool::new(false);
/// While `Instant::now()` is before this (ns after [`EPOCH`]), nothing crosses.
static CUT_UNTIL_NS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
static EPOCH: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();

extern "C" fn on_sigusr1(_: libc::c_int) {
    CUT_ASKED.store(true, Ordering::SeqCst);
}

/// Turns each SIGUSR1 into a cut of `length` from then.
fn cut_on_sigusr1(length: Duration) {
    let epoch = *EPOCH.get_or_init(Instant::now);
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe { libc::signal(libc::SIGUSR1, on_sigusr1 as *const () as libc::sighandler_t) };
    std::thread::spawn(move || {
        loop {
            if CUT_ASKED.swap(false, Ordering::SeqCst) {
                let until = (epoch.elapsed() + length).as_nanos() as u64;
                CUT_UNTIL_NS.store(until, Ordering::SeqCst);
                eprintln!("bridge_bench: cut for {} ms", length.as_millis());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    });
}

/// When a cut that is on ends (None: no cut).
fn cut_ends() -> Option<Instant> {
    let epoch = *EPOCH.get()?;
    let until = epoch + Duration::from_nanos(CUT_UNTIL_NS.load(Ordering::SeqCst));
    (until > Instant::now()).then_some(until)
}

/// Accepts forever, relaying each connection to `to` with `delay` each way.
fn relay(listener: TcpListener, to: String, delay: Duration) -> Result<()> {
    for inbound in listener.incoming() {
        let inbound = inbound?;
        let outbound = match TcpStream::connect(&to) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("bridge_bench: cannot reach {to}: {e}");
                continue;
            }
        };
        for (from, into) in [
            (inbound.try_clone()?, outbound.try_clone()?),
            (outbound, inbound),
        ] {
            let _ = from.set_nodelay(true);
            let _ = into.set_nodelay(true);
            pump(from, into, delay);
        }
    }
    Ok(())
}

/// Bytes read from `from` are written to `into` `delay` after they came, in order.
fn pump(mut from: TcpStream, mut into: TcpStream, delay: Duration) {
    let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 65536];
        while let Ok(n) = from.read(&mut buf) {
            if n == 0
                || tx
                    .send((Instant::now() + delay, buf[..n].to_vec()))
                    .is_err()
            {
                break;
            }
        }
    });
    std::thread::spawn(move || {
        for (due, bytes) in rx {
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            // A cut holds what is due until it ends (a cut may begin while waiting).
            while let Some(end) = cut_ends() {
                std::thread::sleep(end.saturating_duration_since(Instant::now()));
            }
            if into.write_all(&bytes).is_err() {
                break;
            }
        }
        let _ = into.shutdown(std::net::Shutdown::Both);
    });
}

/// A bridge process, killed when dropped.
struct Bridge(Child);

impl Drop for Bridge {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Bridge {
    fn start(args: &[String]) -> Result<Bridge> {
        let exe = std::env::current_exe()?;
        let bin: PathBuf = exe.with_file_name("perimeter_bridge");
        let child = Command::new(&bin)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .with_context(|| format!("start {}", bin.display()))?;
        Ok(Bridge(child))
    }

    /// Waits for `peers up` on its standard output.
    fn wait_up(&mut self, within: Duration) -> Result<()> {
        let out = self.0.stdout.take().context("bridge stdout")?;
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                if line == "peers up" {
                    let _ = tx.send(());
                }
            }
        });
        rx.recv_timeout(within)
            .map_err(|_| anyhow::anyhow!("the bridges did not meet within {within:?}"))
    }

    /// User + system CPU time so far (s), from /proc.
    fn cpu_s(&self) -> Result<f64> {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.0.id()))?;
        // Fields after the command name's closing parenthesis; utime and stime are 14 and 15.
        let rest = stat.rsplit_once(')').context("/proc stat")?.1;
        let f: Vec<&str> = rest.split_whitespace().collect();
        let ticks: f64 = f[11].parse::<f64>()? + f[12].parse::<f64>()?;
        // SAFETY: sysconf has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
        Ok(ticks / hz)
    }
}

/// A message kind that can be sent with a sequence number and read back.
trait Probe: Copy + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Default {
    fn with_sequence(k: u64) -> Self;
    fn sequence(&self) -> u64;
}

impl Probe for PoseFrame {
    fn with_sequence(k: u64) -> Self {
        let mut f = PoseFrame {
            sequence: k,
            capture_ns: now_ns(),
            count: 4,
            ..PoseFrame::default()
        };
        for (i, r) in f.robots[..4].iter_mut().enumerate() {
            r.id = i as u32;
            r.visible = 1;
        }
        f
    }
    fn sequence(&self) -> u64 {
        self.sequence
    }
}

impl Probe for WheelCommand {
    fn with_sequence(k: u64) -> Self {
        WheelCommand {
            sequence: k,
            mode: bus::Mode::Track.code(),
            ..WheelCommand::default()
        }
    }
    fn sequence(&self) -> u64 {
        self.sequence
    }
}

/// Receive times by sequence, gathered until `stop` by a thread polling its own subscriber on
/// `namespace` (bus ports stay in the thread that made them); returns once it is subscribed.
fn receiver<T: Probe + Send + 'static>(
    namespace: &str,
    topic: Topic,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<Result<HashMap<u64, u64>>>> {
    let (ready_tx, ready) = mpsc::channel();
    let namespace = namespace.to_string();
    let handle = std::thread::spawn(move || {
        let bus = Bus::new(&namespace, "bench-receiver")?;
        let sub: Subscriber<T> = bus.subscriber(topic)?;
        let _ = ready_tx.send(());
        let mut got = HashMap::new();
        let mut batch = Vec::new();
        while !stop.load(Ordering::Relaxed) {
            batch.clear();
            if sub.all(&mut batch).is_ok() {
                let t = now_ns();
                for m in &batch {
                    got.entry(m.sequence()).or_insert(t);
                }
            }
            // Poll often without taking a core from the bridges (two cores here).
            std::thread::sleep(Duration::from_micros(20));
        }
        Ok(got)
    });
    ready
        .recv_timeout(Duration::from_secs(10))
        .map_err(|_| anyhow::anyhow!("the receiver on {topic:?} did not start"))?;
    Ok(handle)
}

/// Sends `count` messages at `rate` (0: as fast as possible) from sequence `first`; returns
/// their send times by sequence.
fn paced<T: Probe>(p: &Publisher<T>, first: u64, count: u64, rate: f64) -> HashMap<u64, u64> {
    let start = now_ns();
    let mut sent = HashMap::new();
    for k in 0..count {
        if rate > 0.0 {
            bus::clock::sleep_until(start + (k as f64 * 1e9 / rate) as u64);
        }
        let m = T::with_sequence(first + k);
        sent.insert(first + k, now_ns());
        let _ = p.send(m);
    }
    sent
}

/// Latency quantiles (µs) of what arrived, and how many did.
fn quantiles(sent: &HashMap<u64, u64>, got: &HashMap<u64, u64>) -> (Vec<f64>, usize) {
    let mut l: Vec<f64> = sent
        .iter()
        .filter_map(|(k, t)| got.get(k).map(|r| r.saturating_sub(*t) as f64 * 1e-3))
        .collect();
    l.sort_by(f64::total_cmp);
    let q = |p: f64| {
        if l.is_empty() {
            f64::NAN
        } else {
            l[((l.len() - 1) as f64 * p).round() as usize]
        }
    };
    (vec![q(0.5), q(0.9), q(0.99), q(1.0)], l.len())
}

fn hop(rate: f64, seconds: f64, burst_seconds: f64, delay_ms: u64) -> Result<()> {
    let pid = std::process::id();
    let (a, b, lab) = (
        format!("bench-a{pid}"),
        format!("bench-b{pid}"),
        format!("bench{pid}"),
    );
    let port = TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let listen = format!("127.0.0.1:{port}");
    let mut connect = format!("tcp/{listen}");
    if delay_ms > 0 {
        let proxy = TcpListener::bind("127.0.0.1:0")?;
        connect = format!("tcp/{}", proxy.local_addr()?);
        let to = listen.clone();
        std::thread::spawn(move || relay(proxy, to, Duration::from_millis(delay_ms)));
    }
    let common = |ns: &str, name: &str| -> Vec<String> {
        ["--namespace", ns, "--name", name, "--lab", &lab]
            .map(String::from)
            .to_vec()
    };
    let bus_a = Bus::new(&a, "bench-a")?;
    let poses: Publisher<PoseFrame> = bus_a.publisher(Topic::Poses)?;
    let commands: Publisher<WheelCommand> = bus_a.publisher(Topic::Command(0))?;
    let mut args_a = common(&a, "a");
    args_a.extend(
        [
            "--export",
            "poses,commands:0",
            "--listen",
            &format!("tcp/{listen}"),
            "--peer",
            "b",
        ]
        .map(String::from),
    );
    let mut args_b = common(&b, "b");
    args_b.extend(
        [
            "--import",
            "poses,commands:0",
            "--connect",
            &connect,
            "--peer",
            "a",
        ]
        .map(String::from),
    );
    let mut bridge_a = Bridge::start(&args_a)?;
    let bridge_b = Bridge::start(&args_b)?;
    bridge_a.wait_up(Duration::from_secs(20))?;
    // The importer asks for history and settles its clock estimate; then the bridges' idle
    // cost (their loop and heartbeats), for the per-message figure below.
    std::thread::sleep(Duration::from_millis(500));
    let (idle_a, idle_b) = (bridge_a.cpu_s()?, bridge_b.cpu_s()?);
    std::thread::sleep(Duration::from_secs(2));
    let idle = (bridge_a.cpu_s()? - idle_a + bridge_b.cpu_s()? - idle_b) / 2.0 / 2.0;

    let count = (rate * seconds).round() as u64;
    println!(
        "bridge_bench hop: {count} messages of each kind at {rate} Hz, then {burst_seconds} s at each throughput step{}",
        if delay_ms > 0 {
            format!("; {delay_ms} ms added each way between the bridges")
        } else {
            String::new()
        }
    );
    println!(
        "{:<10} {:<22} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "message", "path", "p50 µs", "p90 µs", "p99 µs", "max µs", "arrived"
    );
    let mut burst_lines = Vec::new();
    let mut forwarded = 0usize;
    let phases = Phases {
        count,
        rate,
        burst_seconds,
    };
    let (cpu_a0, cpu_b0) = (bridge_a.cpu_s()?, bridge_b.cpu_s()?);
    let started = Instant::now();
    run_kind(
        "poses",
        (&a, &b, Topic::Poses),
        &poses,
        &phases,
        &mut burst_lines,
        &mut forwarded,
    )?;
    run_kind(
        "commands",
        (&a, &b, Topic::Command(0)),
        &commands,
        &phases,
        &mut burst_lines,
        &mut forwarded,
    )?;
    let (cpu_a, cpu_b) = (bridge_a.cpu_s()? - cpu_a0, bridge_b.cpu_s()? - cpu_b0);
    for l in burst_lines {
        println!("{l}");
    }
    if forwarded == 0 {
        bail!("nothing crossed the bridge");
    }
    // Both phases of both kinds, less what the bridges spend idle over the same time.
    let busy = started.elapsed().as_secs_f64() * idle;
    println!(
        "CPU: idle {:.1} % of a core per bridge; per forwarded message ({forwarded} messages), beyond idle: exporting bridge {:.1} µs, importing bridge {:.1} µs",
        idle * 100.0,
        (cpu_a - busy).max(0.0) * 1e6 / forwarded as f64,
        (cpu_b - busy).max(0.0) * 1e6 / forwarded as f64
    );
    drop((bridge_a, bridge_b, poses, commands, bus_a));
    let _ = bus::ports::remove_namespace(&a);
    let _ = bus::ports::remove_namespace(&b);
    Ok(())
}

/// The latency and throughput phases of one kind: shared memory (a's publisher to a's subscriber)
/// beside the bridge (a's publisher to b's subscriber), the same messages read by both.
/// The throughput phase's rates (messages a second), each for `--burst-seconds`.
const THROUGHPUT_RATES: [f64; 5] = [1_000.0, 2_000.0, 5_000.0, 10_000.0, 20_000.0];

/// The latency phase's messages and rate, and the throughput steps' length.
struct Phases {
    count: u64,
    rate: f64,
    burst_seconds: f64,
}

fn run_kind<T: Probe + Send + 'static>(
    name: &str,
    (near_ns, far_ns, topic): (&str, &str, Topic),
    publisher: &Publisher<T>,
    &Phases {
        count,
        rate,
        burst_seconds,
    }: &Phases,
    burst_lines: &mut Vec<String>,
    forwarded: &mut usize,
) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let near_rx = receiver::<T>(near_ns, topic, stop.clone())?;
    let far_rx = receiver::<T>(far_ns, topic, stop.clone())?;
    // The far subscriber's connection reaches the importing bridge's publisher.
    std::thread::sleep(Duration::from_millis(200));
    let sent = paced(publisher, 1, count, rate);
    // Throughput: steps of rising rates, each for the step's time; what arrives of each.
    let mut first = count + 1;
    let mut steps = Vec::new();
    for step_rate in THROUGHPUT_RATES {
        let n = (step_rate * burst_seconds).round() as u64;
        steps.push((step_rate, paced(publisher, first, n, step_rate)));
        first += n;
    }
    std::thread::sleep(Duration::from_millis(500));
    stop.store(true, Ordering::Relaxed);
    let near = near_rx.join().map_err(|_| anyhow::anyhow!("receiver"))??;
    let got_far = far_rx.join().map_err(|_| anyhow::anyhow!("receiver"))??;
    for (path, got) in [
        ("shared memory", &near),
        ("bridge (loopback Zenoh)", &got_far),
    ] {
        let (q, n) = quantiles(&sent, got);
        println!(
            "{name:<10} {path:<22} {:>9.0} {:>9.0} {:>9.0} {:>9.0} {:>9}",
            q[0],
            q[1],
            q[2],
            q[3],
            format!("{n}/{count}")
        );
    }
    *forwarded += sent.keys().filter(|k| got_far.contains_key(k)).count();
    let share = |sent: &HashMap<u64, u64>, got: &HashMap<u64, u64>| {
        100.0 * sent.keys().filter(|k| got.contains_key(k)).count() as f64 / sent.len() as f64
    };
    let mut line =
        format!("throughput, {name} (arrived of what was sent, bridge / shared memory):");
    for (step_rate, sent) in &steps {
        *forwarded += sent.keys().filter(|k| got_far.contains_key(k)).count();
        line += &format!(
            " {step_rate:.0}/s {:.1} % / {:.1} %;",
            share(sent, &got_far),
            share(sent, &near)
        );
    }
    burst_lines.push(line);
    Ok(())
}
