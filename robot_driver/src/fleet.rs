//! Fleet files (TOML, documented in docs/driver.md): which robots, how to reach them, and limits.
//!
//! ```toml
//! [driver]
//! cmd_timeout_ms = 200      # stop a robot whose commands stop arriving (at least this long)
//! cmd_timeout_intervals = 3 # ... or this many of its median command intervals (a slow camera)
//! max_cmd_timeout_ms = 500  # ... but never later than this
//! max_pose_age_ms = 300     # stop a robot whose command answers a pose this old
//!
//! [[robot]]
//! id = 0
//! protocol = "epuck2-wifi"  # or "epuck1-bt", "epuck2-bt" (advanced sercom)
//! address = "192.168.1.20:1000"   # TCP, or:
//! # device = "/dev/rfcomm0"       # serial tty, 115200 8N1
//! marker = 17               # camera marker id (default: the robot id)
//! max_speed = 1000          # steps/s (default 1000)
//! io_timeout_ms = 500       # reply timeout (default 500 on a serial device, 300 on TCP)
//! handshake_quiet_ms = 150  # silence that ends the banner and the version reply (default 150)
//! ```

use serde::Deserialize;
use std::path::Path;
use std::time::Duration;

/// Default read/write timeout of a TCP link (the fleet's `io_timeout_ms` overrides it): a robot
/// that does not answer within this is treated as gone.
pub const IO_TIMEOUT: Duration = Duration::from_millis(300);

/// Default read/write timeout of a serial link: a Bluetooth radio link has hiccups of a few
/// hundred ms that are not a lost link.
pub const SERIAL_IO_TIMEOUT: Duration = Duration::from_millis(500);

/// Default silence that ends the handshake's reading of the banner and of the version reply.
pub const HANDSHAKE_QUIET: Duration = Duration::from_millis(150);

/// Driver-wide limits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriverSettings {
    /// Commands older than this stop the robot (ms); the least the timeout is.
    pub cmd_timeout_ms: u64,
    /// The timeout follows the rate a robot's commands really come at (one per camera frame):
    /// this many of its median intervals when that is longer than `cmd_timeout_ms` — a camera
    /// slower than planned does not stop every robot between frames — up to
    /// `max_cmd_timeout_ms`; 0: fixed at `cmd_timeout_ms`.
    pub cmd_timeout_intervals: u32,
    /// The longest the timeout grows to (ms), never below `cmd_timeout_ms`: how late, at most, a
    /// robot whose commands stopped is stopped.
    pub max_cmd_timeout_ms: u64,
    /// Commands answering a pose older than this stop the robot (ms).
    pub max_pose_age_ms: u64,
    /// Battery readings (raw, as the firmware reports them) below this, five in a row, mark a
    /// robot's battery low in its link status, and the planner retires it; 0: not checked.
    /// A robot's own `battery_min_raw` overrides it.
    pub battery_min_raw: u16,
}

impl Default for DriverSettings {
    fn default() -> Self {
        DriverSettings {
            cmd_timeout_ms: 200,
            cmd_timeout_intervals: 3,
            max_cmd_timeout_ms: 500,
            max_pose_age_ms: 300,
            battery_min_raw: 0,
        }
    }
}

/// Link protocols.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Protocol {
    /// e-puck1, advanced sercom over Bluetooth serial.
    #[serde(rename = "epuck1-bt")]
    Epuck1Bt,
    /// e-puck2, advanced sercom v2 over Bluetooth serial (0xF7 / 0xF8).
    #[serde(rename = "epuck2-bt")]
    Epuck2Bt,
    /// e-puck2 over WiFi (TCP port 1000, 0x80 packets).
    #[serde(rename = "epuck2-wifi")]
    Epuck2Wifi,
}

impl Protocol {
    /// The name used in fleet files.
    pub fn name(&self) -> &'static str {
        match self {
            Protocol::Epuck1Bt => "epuck1-bt",
            Protocol::Epuck2Bt => "epuck2-bt",
            Protocol::Epuck2Wifi => "epuck2-wifi",
        }
    }
}

/// One robot.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotEntry {
    /// Robot id (as used on the bus).
    pub id: u32,
    /// Link protocol.
    pub protocol: Protocol,
    /// host:port (TCP).
    pub address: Option<String>,
    /// Serial device (a bound `/dev/rfcommN`, or a PTY in simulation).
    pub device: Option<String>,
    /// Camera marker id (default: the robot id).
    pub marker: Option<u32>,
    /// Largest |steps/s| sent (default 1000).
    #[serde(default = "default_max_speed")]
    pub max_speed: i16,
    /// Read/write timeout of an exchange, and the longest wait for the version reply to start
    /// (ms; default by transport, see [`RobotEntry::io_timeout`]).
    pub io_timeout_ms: Option<u64>,
    /// Silence that ends the handshake's reading of the banner and of the version reply (ms;
    /// default 150).
    pub handshake_quiet_ms: Option<u64>,
    /// This robot's low-battery threshold (raw; default `[driver] battery_min_raw`). The raw
    /// scale depends on the robot: docs/epuck.md gives each firmware's.
    pub battery_min_raw: Option<u16>,
}

fn default_max_speed() -> i16 {
    1000
}

/// A fleet file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fleet {
    /// Limits.
    #[serde(default)]
    pub driver: DriverSettings,
    /// Robots.
    #[serde(rename = "robot")]
    pub robots: Vec<RobotEntry>,
}

impl RobotEntry {
    /// Where the robot is reached, for messages.
    pub fn endpoint(&self) -> &str {
        self.device
            .as_deref()
            .or(self.address.as_deref())
            .unwrap_or_default()
    }

    /// Read/write timeout: `io_timeout_ms`, else 500 ms on a serial device (a Bluetooth link's
    /// hiccups last a few hundred ms without being a lost link) and 300 ms on TCP.
    pub fn io_timeout(&self) -> Duration {
        match (self.io_timeout_ms, &self.device) {
            (Some(ms), _) => Duration::from_millis(ms),
            (None, Some(_)) => SERIAL_IO_TIMEOUT,
            (None, None) => IO_TIMEOUT,
        }
    }

    /// The handshake's quiet window: `handshake_quiet_ms`, else 150 ms.
    pub fn handshake_quiet(&self) -> Duration {
        self.handshake_quiet_ms
            .map(Duration::from_millis)
            .unwrap_or(HANDSHAKE_QUIET)
    }

    /// The camera marker of this robot.
    pub fn marker(&self) -> u32 {
        self.marker.unwrap_or(self.id)
    }

    /// The low-battery threshold (raw; 0: not checked).
    pub fn battery_min(&self) -> u16 {
        self.battery_min_raw.unwrap_or(0)
    }
}

impl Fleet {
    /// The fleet of robots `ids` alone (in the file's order), its settings kept; an id the
    /// fleet does not have, or none at all, is an error.
    pub fn only(&self, ids: &[u32]) -> anyhow::Result<Fleet> {
        if let Some(id) = ids
            .iter()
            .find(|&&id| !self.robots.iter().any(|r| r.id == id))
        {
            anyhow::bail!("robot {id} is not in the fleet");
        }
        let robots: Vec<RobotEntry> = self
            .robots
            .iter()
            .filter(|r| ids.contains(&r.id))
            .cloned()
            .collect();
        if robots.is_empty() {
            anyhow::bail!("no robots chosen");
        }
        Ok(Fleet {
            driver: self.driver,
            robots,
        })
    }

    /// Reads and checks a fleet file.
    pub fn load(path: &Path) -> anyhow::Result<Fleet> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Fleet::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    /// Parses fleet text.
    pub fn parse(text: &str) -> anyhow::Result<Fleet> {
        let mut fleet: Fleet =
            toml::from_str(text).map_err(|e| anyhow::anyhow!("{}", e.to_string().trim_end()))?;
        let battery_min = fleet.driver.battery_min_raw;
        for r in &mut fleet.robots {
            r.battery_min_raw.get_or_insert(battery_min);
        }
        if fleet.robots.is_empty() {
            anyhow::bail!("the fleet needs at least one [[robot]]");
        }
        for (i, r) in fleet.robots.iter().enumerate() {
            if fleet.robots[..i].iter().any(|o| o.id == r.id) {
                anyhow::bail!("robot id {} appears twice", r.id);
            }
            if fleet.robots[..i].iter().any(|o| o.marker() == r.marker()) {
                anyhow::bail!("camera marker {} is used by two robots", r.marker());
            }
            if r.address.is_some() == r.device.is_some() {
                anyhow::bail!(
                    "robot {}: give exactly one of `address` (TCP) or `device` (serial)",
                    r.id
                );
            }
            if r.protocol == Protocol::Epuck2Wifi && r.device.is_some() {
                anyhow::bail!("robot {}: epuck2-wifi needs an `address`", r.id);
            }
            if r.max_speed <= 0 {
                anyhow::bail!("robot {}: max_speed must be positive", r.id);
            }
            // Bounded both ways: zero would mean "block forever" to the OS, and a link thread
            // must notice a shutdown within seconds.
            for (name, v) in [
                ("io_timeout_ms", r.io_timeout_ms),
                ("handshake_quiet_ms", r.handshake_quiet_ms),
            ] {
                if v.is_some_and(|ms| !(1..=5_000).contains(&ms)) {
                    anyhow::bail!("robot {}: {name} must be 1 to 5000", r.id);
                }
            }
        }
        if fleet.driver.cmd_timeout_ms == 0 || fleet.driver.max_pose_age_ms == 0 {
            anyhow::bail!("[driver] timeouts must be positive");
        }
        if fleet.driver.cmd_timeout_intervals > 10 {
            anyhow::bail!(
                "[driver] cmd_timeout_intervals must be 0 (fixed timeout) to 10, not {}",
                fleet.driver.cmd_timeout_intervals
            );
        }
        Ok(fleet)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects() {
        let f = Fleet::parse(
            "[[robot]]\nid = 3\nprotocol = \"epuck2-wifi\"\naddress = \"127.0.0.1:1000\"\n",
        )
        .unwrap();
        assert_eq!(f.robots[0].marker(), 3);
        assert_eq!(f.driver.cmd_timeout_ms, 200);
        let dup = "[[robot]]\nid = 3\nprotocol = \"epuck2-wifi\"\naddress = \"a:1\"\n[[robot]]\nid = 3\nprotocol = \"epuck2-wifi\"\naddress = \"b:1\"\n";
        assert!(Fleet::parse(dup).unwrap_err().to_string().contains("twice"));
        let err =
            Fleet::parse("[[robot]]\nid = 3\nprotocol = \"smoke-signals\"\naddress = \"a:1\"\n")
                .unwrap_err()
                .to_string();
        assert!(
            err.contains("line 3") && err.contains("unknown variant"),
            "{err}"
        );
    }

    #[test]
    fn a_host_drives_its_own_robots_of_the_fleet() {
        let text = (0..4)
            .map(|i| {
                format!(
                    "[[robot]]\nid = {i}\nprotocol = \"epuck2-wifi\"\naddress = \"127.0.0.1:{}\"\n",
                    1000 + i
                )
            })
            .collect::<String>();
        let f = Fleet::parse(&format!("[driver]\ncmd_timeout_ms = 150\n{text}")).unwrap();
        let b = f.only(&[3, 1]).unwrap();
        assert_eq!(b.robots.iter().map(|r| r.id).collect::<Vec<_>>(), [1, 3]);
        assert_eq!(b.robots[1].address.as_deref(), Some("127.0.0.1:1003"));
        assert_eq!(b.driver, f.driver);
        assert!(f.only(&[2, 9]).unwrap_err().to_string().contains("robot 9"));
        assert!(f.only(&[]).is_err());
    }

    #[test]
    fn timeouts_default_by_transport_and_are_checked() {
        let f = Fleet::parse(
            "[[robot]]\nid = 0\nprotocol = \"epuck1-bt\"\ndevice = \"/dev/rfcomm0\"\n\
             [[robot]]\nid = 1\nprotocol = \"epuck2-wifi\"\naddress = \"a:1\"\n\
             [[robot]]\nid = 2\nprotocol = \"epuck2-bt\"\ndevice = \"/dev/rfcomm1\"\n\
             io_timeout_ms = 800\nhandshake_quiet_ms = 250\n",
        )
        .unwrap();
        let ms = |d: Duration| d.as_millis();
        let r = &f.robots;
        assert_eq!(
            (ms(r[0].io_timeout()), ms(r[0].handshake_quiet())),
            (500, 150)
        );
        assert_eq!(ms(r[1].io_timeout()), 300);
        assert_eq!(
            (ms(r[2].io_timeout()), ms(r[2].handshake_quiet())),
            (800, 250)
        );
        let zero =
            "[[robot]]\nid = 0\nprotocol = \"epuck1-bt\"\ndevice = \"d\"\nio_timeout_ms = 0\n";
        let err = Fleet::parse(zero).unwrap_err().to_string();
        assert!(err.contains("io_timeout_ms must be 1 to 5000"), "{err}");
    }
}
