//! `lab arena`: the simulated lab. Simulated e-puck2s are TCP servers on loopback speaking the
//! WiFi protocol byte for byte (`robot_driver::wifi`), moving with differential-drive kinematics
//! and the e-puck's speed limit; like the real firmware they keep executing the last speed
//! forever. An overhead camera emulator sends detection datagrams (`camera_bridge::detection`)
//! with configurable rate, pose noise, latency and dropped frames.
//!
//! Every command a robot receives is appended to `wire.csv` (`t_ns,robot,left,right`, monotonic
//! ns) and the true poses at camera rate to `truth.csv` (`t_ns,robot,x,y,theta`), so tests and
//! reports can check what really reached the robots.

pub mod camera;
pub mod epuck;

use anyhow::{Context, Result};
use std::io::Write;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Settings of the simulated lab.
#[derive(Debug, Clone)]
pub struct ArenaSettings {
    /// Start poses (x, y, θ), one robot each; robot ids are 0, 1, …
    pub robots: Vec<[f64; 3]>,
    /// Where to send detection datagrams.
    pub camera_to: String,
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
    /// Noise seed.
    pub seed: u64,
    /// Directory for wire.csv and truth.csv.
    pub log_dir: PathBuf,
}

/// Runs the arena until SIGINT/SIGTERM. Prints one JSON line with the robots' addresses first.
pub fn run(settings: ArenaSettings) -> Result<()> {
    crate::signals::install();
    std::fs::create_dir_all(&settings.log_dir)
        .with_context(|| format!("cannot create {}", settings.log_dir.display()))?;
    let wire = Arc::new(Mutex::new(std::io::BufWriter::new(
        std::fs::File::create(settings.log_dir.join("wire.csv")).context("create wire.csv")?,
    )));
    writeln!(
        wire.lock().unwrap_or_else(|e| e.into_inner()),
        "t_ns,robot,left,right"
    )?;
    let world = Arc::new(Mutex::new(epuck::World::new(&settings.robots)));
    let mut addresses = Vec::new();
    for id in 0..settings.robots.len() {
        addresses.push(epuck::serve(id, world.clone(), wire.clone())?);
    }
    let robots: Vec<serde_json::Value> = addresses
        .iter()
        .enumerate()
        .map(|(id, a)| serde_json::json!({"id": id, "address": a}))
        .collect();
    println!("{}", serde_json::json!({ "robots": robots }));
    std::io::stdout().flush()?;
    let physics = epuck::spawn_physics(world.clone());
    camera::run(&settings, &world)?;
    drop(physics);
    let _ = wire.lock().unwrap_or_else(|e| e.into_inner()).flush();
    Ok(())
}
