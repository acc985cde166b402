//! Seeing a run: the view channels in Foxglove's schemas (written into `run.mcap`, served
//! live) and the live server with its built-in page (`lab view`, `lab run --live`).
//!
//! The live server reads the bus as the recorder does, with its own subscriptions, in its own
//! thread (`lab run --live`) or process (`lab view`): the hot path neither knows nor waits for
//! it, and a slow viewer only loses messages of its own (counted).

// Math over parallel per-robot arrays reads better with one index.
#![allow(clippy::needless_range_loop)]

pub mod palette;
pub mod scene;
pub mod schemas;
pub mod server;
pub mod validate;

use anyhow::Result;
use bus::Bus;
use bus::tap::{Batch, Tap};
use camera_bridge::recording::{command_json, link_json, pose_json};
use planner::scenario::Scenario;
use scene::{Channel, View};
use server::Server;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How often the bus is read.
const READ_EVERY: Duration = Duration::from_millis(50);

/// The raw bus channels served besides the view channels, as the recording has them: after
/// the view channels, `/poses`, `/link`, then `/robots/K/command` per robot.
fn raw_channels(robots: u32) -> Vec<Channel> {
    let c = |topic: String, name: &str, sample: serde_json::Value| Channel {
        topic,
        schema_name: name.to_string(),
        schema: serde_json::from_slice(&camera_bridge::recording::schema(name, &sample))
            .unwrap_or_default(),
    };
    let mut v = vec![
        c(
            "/poses".into(),
            "perimeter.PoseFrame",
            pose_json(&Default::default()),
        ),
        c(
            "/link".into(),
            "perimeter.LinkStatus",
            link_json(&Default::default()),
        ),
    ];
    v.extend((0..robots).map(|k| {
        c(
            format!("/robots/{k}/command"),
            "perimeter.WheelCommand",
            command_json(&Default::default()),
        )
    }));
    v
}

/// Every channel the live server advertises for `robots` robots.
pub fn live_channels(robots: u32) -> Vec<Channel> {
    let mut v = scene::channels(robots);
    v.extend(raw_channels(robots));
    v
}

/// Reads the bus and publishes to the server until `go_on` says no.
struct Feed {
    tap: Tap,
    view: View,
    /// Index of the first raw channel.
    raw: usize,
    robots: u32,
}

impl Feed {
    fn new(bus: &Bus, scenario: &Scenario, robots: u32) -> Result<Feed> {
        Ok(Feed {
            tap: Tap::new(bus, robots)?,
            view: View::new(scenario, robots).arena_in_every_scene(),
            raw: scene::channels(robots).len(),
            robots,
        })
    }

    /// Moves what arrived since the last call to the server's clients.
    fn step(&mut self, server: &Server) -> Result<()> {
        let mut batch = Batch::default();
        let plan = self.tap.drain(&mut batch)?;
        if let Some((h, values)) = &batch.guard {
            self.view.guard(h, values);
        }
        if let Some((h, segments)) = plan {
            self.view.plan(&h, &segments);
        }
        let mut show = |c: usize, ns: u64, data: Vec<u8>| server.publish(c, ns, &data);
        let json = |v: serde_json::Value| serde_json::to_vec(&v).unwrap_or_default();
        for f in batch.frames {
            server.publish(self.raw, f.capture_ns, &json(pose_json(&f)));
            self.view.frame(&f, &mut show);
        }
        for c in batch.commands {
            if c.robot_id < self.robots {
                let ch = self.raw + 2 + c.robot_id as usize;
                server.publish(ch, c.stamps.capture_ns, &json(command_json(&c)));
            }
            self.view.command(&c);
        }
        for l in batch.links {
            server.publish(self.raw + 1, l.stamps.capture_ns, &json(link_json(&l)));
            self.view.link(&l, &mut show);
        }
        Ok(())
    }
}

/// The live view of `lab run --live`: a thread that ends when this is dropped.
pub struct Live {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<Result<u64>>>,
    addr: std::net::SocketAddr,
}

impl Live {
    /// Serves namespace `ns` on `listen` for robots `0..robots` in `scenario`'s room.
    pub fn start(ns: &str, scenario: &Scenario, robots: u32, listen: &str) -> Result<Live> {
        let server = Server::start(listen, live_channels(robots))?;
        let addr = server.addr();
        let stop = Arc::new(AtomicBool::new(false));
        let (ns, scenario, flag) = (ns.to_string(), scenario.clone(), stop.clone());
        let thread = std::thread::Builder::new().name("live-view".into()).spawn(
            move || -> Result<u64> {
                let bus = Bus::new(&ns, "lab-live-view")?;
                let mut feed = Feed::new(&bus, &scenario, robots)?;
                while !flag.load(Ordering::Relaxed) {
                    feed.step(&server)?;
                    std::thread::sleep(READ_EVERY);
                }
                Ok(server.dropped())
            },
        )?;
        Ok(Live {
            stop,
            thread: Some(thread),
            addr,
        })
    }

    /// The address the server listens on.
    pub fn addr(&self) -> std::net::SocketAddr {
        self.addr
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(Ok(dropped))) => {
                eprintln!("lab: live view stopped ({dropped} messages dropped for slow viewers)")
            }
            Some(Ok(Err(e))) => eprintln!("lab: live view failed: {e:#}"),
            _ => eprintln!("lab: live view failed"),
        }
    }
}

/// `lab run --live ADDR`: the live view of the run, if asked for; it stops when dropped.
pub fn start_for_run(
    live: Option<&str>,
    ns: &str,
    scenario: &Scenario,
    robots: u32,
) -> Result<Option<Live>> {
    let Some(addr) = live else {
        return Ok(None);
    };
    let live = Live::start(ns, scenario, robots, addr)?;
    eprintln!(
        "lab: live view on http://{0}/ (Foxglove: open a connection to ws://{0})",
        live.addr()
    );
    Ok(Some(live))
}

/// The namespace's live nodes other than viewers.
fn pipeline_nodes(ns: &str) -> Result<Vec<String>> {
    Ok(bus::ports::live_nodes(ns)?
        .into_iter()
        .filter(|n| n != "lab-view")
        .collect())
}

/// `lab view`: serves a running pipeline until SIGINT/SIGTERM or `duration` seconds.
pub fn run(
    ns: &str,
    scenario: &Scenario,
    robots: u32,
    listen: &str,
    duration: Option<f64>,
) -> Result<()> {
    bus::ports::check_namespace(ns)?;
    // Joining an empty namespace would leave this node in it and make the next `lab run` there
    // refuse to start ("in use"): attach only to a running pipeline.
    if pipeline_nodes(ns)?.is_empty() {
        anyhow::bail!(
            "no pipeline runs in namespace {ns}: start one (`lab run`; `lab run --live` serves the view itself) or give its --namespace"
        );
    }
    let bus = Bus::new(ns, "lab-view")?;
    let server = Server::start(listen, live_channels(robots))?;
    // The address line comes first and alone, so that scripts (and tests) can read it.
    println!("listening http://{}/", server.addr());
    let mut feed = Feed::new(&bus, scenario, robots)?;
    let start = Instant::now();
    let mut last_note = Instant::now();
    while bus.pause(READ_EVERY) {
        feed.step(&server)?;
        if last_note.elapsed() >= Duration::from_secs(5) {
            last_note = Instant::now();
            if pipeline_nodes(ns)?.is_empty() {
                eprintln!("lab view: the pipeline in namespace {ns} has ended");
                break;
            }
            eprintln!(
                "lab view: {} clients, {} messages dropped for slow clients",
                server.clients(),
                server.dropped()
            );
        }
        if duration.is_some_and(|d| start.elapsed().as_secs_f64() >= d) {
            break;
        }
    }
    eprintln!(
        "lab view: stopped ({} messages dropped for slow clients)",
        server.dropped()
    );
    // The pipeline gone, `lab run` has removed the namespace's files under this process's
    // ports: closing them, iceoryx2 would warn once per port that its storage was already
    // removed. That is expected here, and nothing is left behind to clean up.
    if pipeline_nodes(ns).map_or(true, |n| n.is_empty()) {
        iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    }
    Ok(())
}
