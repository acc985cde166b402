//! The simulated camera's timing against the pipeline's timeouts.
//!
//! A tracker answers each pose frame with one command and holds its robot when no frame came
//! for `tracker::follow::MAX_POSE_AGE` (0.3 s); the driver stops a robot whose commands stop
//! for `cmd_timeout`. Both clocks must follow the camera: with a 200 ms command timeout and a
//! 5 Hz camera, commands arrive every 200 ms and every robot stops and goes between frames.

use anyhow::{Result, bail};
use tracker::follow::MAX_POSE_AGE;

/// The driver's default command timeout (ms), kept for fast cameras.
pub const DEFAULT_CMD_TIMEOUT_MS: u64 = 200;

/// Frame periods the driver waits for a command before it stops a robot: one late or dropped
/// frame must not stop it, two in a row may.
pub const CMD_TIMEOUT_FRAMES: f64 = 3.0;

/// Share of the trackers' pose-age limit a pose may reach just before the next frame: the rest
/// is margin for scheduling and the camera's own jitter.
const POSE_AGE_MARGIN: f64 = 0.9;

/// The driver's command timeout for a camera at `rate` Hz (ms): three frame periods, at least
/// the default.
pub fn cmd_timeout_ms(rate: f64) -> u64 {
    ((CMD_TIMEOUT_FRAMES * 1000.0 / rate).ceil() as u64).max(DEFAULT_CMD_TIMEOUT_MS)
}

/// Refuses camera settings the simulation cannot run, or that must make every robot stop and
/// go: a pose that gets older than the trackers' limit before the next frame arrives, though
/// it was fresh when it came. (Latencies at or beyond the limit are allowed: they are a fault
/// to inject, and the robots are then held throughout.)
pub fn check_camera(rate: f64, noise: f64, latency: f64, drop: f64) -> Result<()> {
    if !(rate.is_finite() && rate > 0.0) {
        bail!("--camera-rate {rate}: expected frames per second > 0");
    }
    if !(noise.is_finite() && noise >= 0.0) {
        bail!("--camera-noise {noise}: expected metres ≥ 0");
    }
    if !(latency.is_finite() && latency >= 0.0) {
        bail!("--camera-latency {latency}: expected seconds ≥ 0");
    }
    if !(0.0..=1.0).contains(&drop) {
        bail!("--camera-drop {drop}: expected a probability in [0, 1]");
    }
    let oldest = latency + 1.0 / rate;
    if latency < MAX_POSE_AGE && oldest > POSE_AGE_MARGIN * MAX_POSE_AGE {
        let min_rate = 1.0 / (POSE_AGE_MARGIN * MAX_POSE_AGE - latency);
        bail!(
            "--camera-rate {rate} Hz with --camera-latency {latency} s: a pose is {:.0} ms old when \
             the next frame is due, beyond {:.0} ms ({:.0} % of the trackers' {:.0} ms pose-age \
             limit), so every robot would stop and go between frames; use --camera-rate {} Hz or \
             more at this latency",
            oldest * 1e3,
            POSE_AGE_MARGIN * MAX_POSE_AGE * 1e3,
            POSE_AGE_MARGIN * 100.0,
            MAX_POSE_AGE * 1e3,
            min_rate.ceil()
        );
    }
    Ok(())
}

/// The `[driver]` table `lab run` writes into the simulated fleet's file.
pub fn driver_table(rate: f64) -> String {
    format!(
        "\n[driver]\n# {CMD_TIMEOUT_FRAMES} frame periods of the {rate} Hz camera, at least {DEFAULT_CMD_TIMEOUT_MS} ms\ncmd_timeout_ms = {}\n",
        cmd_timeout_ms(rate)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_timeout_follows_the_camera_and_stop_and_go_is_refused() {
        assert_eq!(cmd_timeout_ms(30.0), 200);
        assert_eq!(cmd_timeout_ms(5.0), 600);
        assert_eq!(cmd_timeout_ms(4.0), 750);
        check_camera(30.0, 0.002, 0.01, 0.0).unwrap();
        check_camera(5.0, 0.002, 0.01, 0.0).unwrap();
        // Stale poses are a fault to inject, not a refusal.
        check_camera(30.0, 0.002, 1.5, 0.0).unwrap();
        let e = check_camera(3.0, 0.002, 0.01, 0.0).unwrap_err().to_string();
        assert!(
            e.contains("stop and go") && e.contains("--camera-rate 4 Hz"),
            "{e}"
        );
        let e = check_camera(30.0, 0.002, 0.25, 0.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("stop and go"), "{e}");
        for bad in [
            check_camera(0.0, 0.0, 0.0, 0.0),
            check_camera(f64::NAN, 0.0, 0.0, 0.0),
            check_camera(30.0, -1.0, 0.0, 0.0),
            check_camera(30.0, 0.0, -0.1, 0.0),
            check_camera(30.0, 0.0, 0.0, 1.5),
        ] {
            assert!(bad.is_err());
        }
        assert!(driver_table(5.0).contains("\ncmd_timeout_ms = 600\n"));
    }
}
