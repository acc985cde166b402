//! Fleet files (TOML, documented in the README): which robots, how to reach them, and limits.
//!
//! ```toml
//! [driver]
//! cmd_timeout_ms = 200      # stop a robot whose commands stop arriving
//! max_pose_age_ms = 300     # stop a robot whose command answers a pose this old
//!
//! [[robot]]
//! id = 0
//! protocol = "epuck2-wifi"  # or "epuck1-bt", "epuck2-bt" (advanced sercom)
//! address = "192.168.1.20:1000"   # TCP, or:
//! # device = "/dev/rfcomm0"       # serial tty, 115200 8N1
//! marker = 17               # camera marker id (default: the robot id)
//! max_speed = 1000          # steps/s (default 1000)
//! ```

use serde::Deserialize;
use std::path::Path;

/// Driver-wide limits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriverSettings {
    /// Commands older than this stop the robot (ms).
    pub cmd_timeout_ms: u64,
    /// Commands answering a pose older than this stop the robot (ms).
    pub max_pose_age_ms: u64,
}

impl Default for DriverSettings {
    fn default() -> Self {
        DriverSettings {
            cmd_timeout_ms: 200,
            max_pose_age_ms: 300,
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

    /// The camera marker of this robot.
    pub fn marker(&self) -> u32 {
        self.marker.unwrap_or(self.id)
    }
}

impl Fleet {
    /// Reads and checks a fleet file.
    pub fn load(path: &Path) -> anyhow::Result<Fleet> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Fleet::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    /// Parses fleet text.
    pub fn parse(text: &str) -> anyhow::Result<Fleet> {
        let fleet: Fleet =
            toml::from_str(text).map_err(|e| anyhow::anyhow!("{}", e.to_string().trim_end()))?;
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
        }
        if fleet.driver.cmd_timeout_ms == 0 || fleet.driver.max_pose_age_ms == 0 {
            anyhow::bail!("[driver] timeouts must be positive");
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
}
