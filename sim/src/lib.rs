//! The simulated lab, run by `lab arena`: what a real lab replaces with robots and a camera. Its
//! boundary is the pipeline's own: the robots' radio links (WiFi over loopback TCP, serial over a
//! pseudo-terminal) and the camera's output (detection datagrams, or frames on the bus's image
//! channel); nothing in it reaches into the pipeline's processes.
//!
//! Simulated e-puck2s are TCP servers on loopback speaking the
//! WiFi protocol byte for byte (`robot_driver::wifi`), moving with differential-drive kinematics
//! and the e-puck's speed limit; like the real firmware they keep executing the last speed
//! forever. The overhead camera is either an emulator that sends detection datagrams
//! (`camera_bridge::detection`) with configurable rate, pose noise, latency and dropped frames,
//! or a rendered camera (`rendered_camera`) that draws grayscale frames of the floor with every
//! robot's tag and publishes them on the bus's image channel for `camera_bridge capture`.
//!
//! Every command a robot receives is appended to `wire.csv` (`t_ns,robot,left,right`, monotonic
//! ns) and the true poses at camera rate to `truth.csv` (`t_ns,robot,x,y,theta`), so tests and
//! reports can check what really reached the robots. Bodies are rigid discs: robots that run
//! into each other are pushed apart, and the contacts are counted in `contacts.json`
//! (`{"events": N, "deepest_m": overlap}`).

// Math over parallel per-robot arrays reads better with one index.
#![allow(clippy::needless_range_loop)]

pub mod camera;
pub mod epuck;
pub mod faults;
pub mod lens;
pub mod render;
pub mod rendered_camera;
pub mod serial;

use anyhow::{Context, Result};
use robot_driver::fleet::Protocol;
use std::io::Write;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Settings of the simulated lab.
#[derive(Debug, Clone)]
pub struct ArenaSettings {
    /// Start poses (x, y, θ), one robot each; robot ids are 0, 1, …
    pub robots: Vec<[f64; 3]>,
    /// The camera.
    pub camera: Camera,
    /// Camera frames per second.
    pub rate: f64,
    /// Standard deviation of position noise (m).
    pub noise: f64,
    /// Standard deviation of heading noise (rad).
    pub heading_noise: f64,
    /// Capture-to-send latency (s).
    pub latency: f64,
    /// Probability of dropping a frame.
    pub drop: f64,
    /// Send the capture stamp with every frame (a detector without one: false).
    pub capture_stamps: bool,
    /// Noise seed.
    pub seed: u64,
    /// Directory for wire.csv and truth.csv.
    pub log_dir: PathBuf,
    /// Protocol of each robot.
    pub protocols: Vec<Protocol>,
    /// Faults to inject, per robot.
    pub faults: Vec<faults::Fault>,
    /// The robots' wheels.
    pub drive: tracker::control::DiffDrive,
    /// The robots' body radius (m): bodies closer than twice this touch.
    pub body_radius: f64,
}

/// The arena's overhead camera.
#[derive(Debug, Clone)]
pub enum Camera {
    /// Metric detections (true poses + noise) as datagrams, one stream per camera (a lab
    /// with several cameras: each sees its part of the floor and has a bridge of its own).
    Metric {
        /// The cameras, triggered together.
        views: Vec<camera::View>,
    },
    /// Rendered frames on the image channel of bus namespace `namespace`.
    Render {
        /// What it sees and how.
        scene: Box<render::Scene>,
        /// Bus namespace.
        namespace: String,
    },
}

/// Parses `--protocols 0=epuck1-bt,1=epuck2-bt` (others: epuck2-wifi) for `robots` robots.
pub fn parse_protocols(text: &str, robots: usize) -> Result<Vec<Protocol>> {
    let mut out = vec![Protocol::Epuck2Wifi; robots];
    for pair in text.split(',').filter(|p| !p.trim().is_empty()) {
        let (id, name) = pair
            .split_once('=')
            .with_context(|| format!("--protocols {pair}: expected ROBOT=PROTOCOL"))?;
        let id: usize = id
            .trim()
            .parse()
            .with_context(|| format!("--protocols {pair}: bad robot id"))?;
        let slot = out
            .get_mut(id)
            .with_context(|| format!("--protocols {pair}: no robot {id}"))?;
        *slot = match name.trim() {
            "epuck1-bt" => Protocol::Epuck1Bt,
            "epuck2-bt" => Protocol::Epuck2Bt,
            "epuck2-wifi" => Protocol::Epuck2Wifi,
            other => anyhow::bail!(
                "--protocols: unknown protocol `{other}` (epuck1-bt, epuck2-bt, epuck2-wifi)"
            ),
        };
    }
    Ok(out)
}

/// Runs the arena until SIGINT/SIGTERM. Prints one JSON line with the robots' addresses first.
pub fn run(settings: ArenaSettings) -> Result<()> {
    bus::signals::install();
    std::fs::create_dir_all(&settings.log_dir)
        .with_context(|| format!("cannot create {}", settings.log_dir.display()))?;
    let wire = Arc::new(Mutex::new(std::io::BufWriter::new(
        std::fs::File::create(settings.log_dir.join("wire.csv")).context("create wire.csv")?,
    )));
    writeln!(
        wire.lock().unwrap_or_else(|e| e.into_inner()),
        "t_ns,robot,left,right"
    )?;
    let world = Arc::new(Mutex::new(epuck::World::new(
        &settings.robots,
        settings.drive,
    )));
    world.lock().unwrap_or_else(|e| e.into_inner()).body_radius = settings.body_radius;
    let mut robots = Vec::new();
    for id in 0..settings.robots.len() {
        let protocol = settings
            .protocols
            .get(id)
            .copied()
            .unwrap_or(Protocol::Epuck2Wifi);
        let fault = settings.faults.get(id).cloned().unwrap_or_default();
        robots.push(match protocol {
            Protocol::Epuck2Wifi => {
                let a = epuck::serve(id, fault, world.clone(), wire.clone())?;
                serde_json::json!({"id": id, "protocol": protocol.name(), "address": a})
            }
            Protocol::Epuck1Bt | Protocol::Epuck2Bt => {
                let dialect = if protocol == Protocol::Epuck1Bt {
                    serial::Dialect::Epuck1
                } else {
                    serial::Dialect::Epuck2
                };
                let d = serial::serve(id, dialect, fault, world.clone(), wire.clone())?;
                serde_json::json!({"id": id, "protocol": protocol.name(), "device": d})
            }
        });
    }
    println!("{}", serde_json::json!({ "robots": robots }));
    std::io::stdout().flush()?;
    let physics = epuck::spawn_physics(world.clone());
    match &settings.camera {
        Camera::Metric { views } => camera::run(&settings, views, &world)?,
        Camera::Render { scene, namespace } => rendered_camera::run(
            (**scene).clone(),
            namespace,
            settings.rate,
            &settings.log_dir,
            &world,
        )?,
    }
    drop(physics);
    let _ = wire.lock().unwrap_or_else(|e| e.into_inner()).flush();
    // Robot–robot contacts: in the log and in contacts.json for the lab's report.
    let contacts = world.lock().unwrap_or_else(|e| e.into_inner()).contacts;
    if contacts.events > 0 {
        bus::say!(
            "arena: {} robot–robot contacts, deepest overlap {:.1} mm",
            contacts.events,
            contacts.deepest * 1e3
        );
    }
    std::fs::write(
        settings.log_dir.join("contacts.json"),
        serde_json::json!({"events": contacts.events, "deepest_m": contacts.deepest}).to_string(),
    )
    .context("write contacts.json")?;
    Ok(())
}
