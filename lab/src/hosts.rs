//! A hosts file: which robots' driver runs on which other host, and how the hosts' bridges
//! meet (docs/hosts.md). `lab run --hosts` starts the control host's side (everything but those
//! drivers, and a bridge); `lab node` starts one other host's side (its driver and its bridge).
//!
//! ```toml
//! lab = "lab1"                     # Zenoh keys perimeter/lab1/…
//! listen = "tcp/0.0.0.0:7447"      # the control host's bridge
//!
//! [[host]]
//! name = "arena-b"
//! robots = [4, 5, 6, 7]            # its driver drives these robots of the fleet
//! connect = "tcp/192.168.1.10:7447" # the control host's bridge, as arena-b reaches it
//! ```
//!
//! What crosses: the control host exports the e-stop, the plan and the commands of the other
//! hosts' robots and imports the link status their drivers publish; a driver needs nothing
//! else (the pose a command answers travels in its stamps, moved onto the driver host's
//! clock). The plan is for the other hosts' bridges: after a stall, only a plan header that
//! says something new of a stopped robot lets its commands through again.

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// A hosts file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hosts {
    /// The lab's name among Zenoh keys (`perimeter/<lab>/…`).
    #[serde(default = "default_lab")]
    pub lab: String,
    /// The control host's bridge name (where `lab run` runs).
    #[serde(default = "default_control")]
    pub control: String,
    /// The control host's bridge's Zenoh endpoint.
    pub listen: String,
    /// Silence after which a host is lost (ms).
    #[serde(default = "default_deadline")]
    pub deadline_ms: u64,
    /// Zenoh user/password authentication, the same on every host.
    pub auth: Option<Auth>,
    /// The other hosts.
    #[serde(rename = "host")]
    pub hosts: Vec<Host>,
}

/// Zenoh user/password authentication (paths relative to the hosts file).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Auth {
    /// User name every bridge presents.
    pub user: String,
    /// File holding the password.
    pub password_file: PathBuf,
    /// File of `user:password` lines the bridges accept.
    pub credentials_file: Option<PathBuf>,
}

/// Another host.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Host {
    /// Its bridge's name.
    pub name: String,
    /// The robots its driver drives.
    pub robots: Vec<u32>,
    /// The control host's bridge, as this host reaches it.
    pub connect: String,
    /// A rehearsal on one machine: `lab run` starts this host's `lab node` itself, in a bus
    /// namespace of its own.
    #[serde(default)]
    pub rehearse: bool,
    /// With `rehearse`: the rehearsed host's clock runs this far ahead (s), as a machine
    /// booted earlier would.
    #[serde(default)]
    pub clock_offset_s: f64,
}

fn default_lab() -> String {
    "lab".into()
}

fn default_control() -> String {
    "control".into()
}

fn default_deadline() -> u64 {
    300
}

/// Whether `name` can be a bridge's name (a Zenoh key chunk, a file name).
fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 40
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-' || b == b'_')
}

impl Hosts {
    /// Reads and checks a hosts file; the auth files are made relative to its directory.
    pub fn load(path: &Path) -> Result<Hosts> {
        let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
        let mut h = Hosts::parse(&text).with_context(|| format!("{}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        if let Some(a) = &mut h.auth {
            a.password_file = dir.join(&a.password_file);
            a.credentials_file = a.credentials_file.as_ref().map(|f| dir.join(f));
        }
        Ok(h)
    }

    /// Parses and checks hosts text.
    pub fn parse(text: &str) -> Result<Hosts> {
        let h: Hosts =
            toml::from_str(text).map_err(|e| anyhow::anyhow!("{}", e.to_string().trim_end()))?;
        if !valid_name(&h.lab) {
            bail!(
                "lab {:?}: use 1 to 40 characters of a-z, 0-9, '-' and '_'",
                h.lab
            );
        }
        if h.hosts.is_empty() {
            bail!("no [[host]]: one host needs no hosts file");
        }
        if !(100..=10_000).contains(&h.deadline_ms) {
            bail!("deadline_ms must be 100 to 10000");
        }
        let mut names = vec![h.control.as_str()];
        let mut robots: Vec<u32> = Vec::new();
        for host in &h.hosts {
            if names.contains(&host.name.as_str()) {
                bail!("host name {:?} is used twice", host.name);
            }
            names.push(&host.name);
            if host.robots.is_empty() {
                bail!(
                    "host {}: robots is empty (a host without a driver has nothing to run)",
                    host.name
                );
            }
            if let Some(r) = host.robots.iter().find(|r| robots.contains(r)) {
                bail!("robot {r} is on two hosts");
            }
            robots.extend(&host.robots);
            if host.clock_offset_s != 0.0 && !host.rehearse {
                bail!(
                    "host {}: clock_offset_s is for a rehearsal (rehearse = true): a real host has its own clock",
                    host.name
                );
            }
            if !host.clock_offset_s.is_finite() || host.clock_offset_s.abs() > 1e6 {
                bail!(
                    "host {}: clock_offset_s must be within ±1000000 s",
                    host.name
                );
            }
        }
        for n in names {
            if !valid_name(n) {
                bail!("host name {n:?}: use 1 to 40 characters of a-z, 0-9, '-' and '_'");
            }
        }
        Ok(h)
    }

    /// The host called `name`.
    pub fn host(&self, name: &str) -> Result<&Host> {
        self.hosts.iter().find(|h| h.name == name).with_context(|| {
            format!(
                "no host {name:?} in the hosts file (it has {})",
                self.hosts
                    .iter()
                    .map(|h| h.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
    }

    /// Every robot driven on another host.
    pub fn remote_robots(&self) -> Vec<u32> {
        self.hosts
            .iter()
            .flat_map(|h| h.robots.iter().copied())
            .collect()
    }

    fn common_args(&self, namespace: &str, name: &str) -> Vec<String> {
        let mut v: Vec<String> = [
            "--namespace",
            namespace,
            "--name",
            name,
            "--lab",
            &self.lab,
            "--deadline-ms",
            &self.deadline_ms.to_string(),
        ]
        .map(String::from)
        .to_vec();
        if let Some(a) = &self.auth {
            v.extend(["--user".into(), a.user.clone(), "--password-file".into()]);
            v.push(a.password_file.to_string_lossy().into_owned());
            if let Some(c) = &a.credentials_file {
                v.extend([
                    "--credentials-file".into(),
                    c.to_string_lossy().into_owned(),
                ]);
            }
        }
        v
    }

    /// `perimeter_bridge` arguments on the control host: the other hosts' commands, the e-stop
    /// and the plan out, their link status in; every host must be heard.
    pub fn control_bridge_args(&self, namespace: &str) -> Vec<String> {
        let mut v = self.common_args(namespace, &self.control);
        v.extend([
            "--export".into(),
            channels("estop,plan", &self.remote_robots()),
            "--import".into(),
            "link".into(),
            "--listen".into(),
            self.listen.clone(),
        ]);
        for h in &self.hosts {
            v.extend(["--peer".into(), h.name.clone()]);
        }
        v
    }

    /// `perimeter_bridge` arguments on `host`: its robots' commands, the e-stop and the plan
    /// (which ends a stall's hold) in, its driver's link status out; the control host must be
    /// heard.
    pub fn node_bridge_args(&self, host: &Host, namespace: &str) -> Vec<String> {
        let mut v = self.common_args(namespace, &host.name);
        v.extend([
            "--import".into(),
            channels("estop,plan", &host.robots),
            "--export".into(),
            "link".into(),
            "--connect".into(),
            host.connect.clone(),
            "--peer".into(),
            self.control.clone(),
        ]);
        v
    }
}

/// `first` and one `commands:ID` per robot, as `perimeter_bridge` lists channels.
fn channels(first: &str, robots: &[u32]) -> String {
    std::iter::once(first.to_string())
        .chain(robots.iter().map(|r| format!("commands:{r}")))
        .collect::<Vec<_>>()
        .join(",")
}

/// Robot ids as `robot_driver run --robots` takes them.
pub fn robot_list(robots: &[u32]) -> String {
    robots
        .iter()
        .map(u32::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = r#"
lab = "lab1"
listen = "tcp/0.0.0.0:7447"
[[host]]
name = "arena-b"
robots = [4, 5]
connect = "tcp/192.168.1.10:7447"
[[host]]
name = "arena-c"
robots = [7]
connect = "tcp/192.168.1.10:7447"
rehearse = true
clock_offset_s = -20.5
"#;

    #[test]
    fn the_bridges_carry_what_the_drivers_need() {
        let h = Hosts::parse(FILE).unwrap();
        assert_eq!(h.remote_robots(), [4, 5, 7]);
        let control = h.control_bridge_args("perimeter").join(" ");
        assert!(
            control.contains("--name control --lab lab1")
                && control.contains("--export estop,plan,commands:4,commands:5,commands:7 --import link --listen tcp/0.0.0.0:7447")
                && control.ends_with("--peer arena-b --peer arena-c"),
            "{control}"
        );
        let b = h
            .node_bridge_args(h.host("arena-b").unwrap(), "drv")
            .join(" ");
        assert!(
            b.contains("--namespace drv --name arena-b")
                && b.contains("--import estop,plan,commands:4,commands:5 --export link --connect tcp/192.168.1.10:7447 --peer control"),
            "{b}"
        );
        // The bridge's own parser takes the lists lab writes.
        for list in ["estop,plan,commands:4,commands:5,commands:7", "link"] {
            assert!(bridge::channels::parse(list).is_ok(), "{list}");
        }
        assert!(
            h.host("arena-d")
                .unwrap_err()
                .to_string()
                .contains("arena-b, arena-c")
        );
        assert_eq!(robot_list(&[4, 5]), "4,5");
    }

    #[test]
    fn mistakes_are_refused_with_what_was_expected() {
        let cases = [
            (
                FILE.replace("robots = [7]", "robots = [5]"),
                "robot 5 is on two hosts",
            ),
            (FILE.replace("arena-c", "arena-b"), "used twice"),
            (FILE.replace("arena-c", "control"), "used twice"),
            (FILE.replace("rehearse = true\n", ""), "is for a rehearsal"),
            (
                FILE.replace("robots = [7]", "robots = []"),
                "robots is empty",
            ),
            (
                FILE.replace("name = \"arena-b\"", "name = \"Arena B\""),
                "host name \"Arena B\"",
            ),
            (
                FILE.replace("lab = \"lab1\"", "lab = \"a/b\""),
                "lab \"a/b\"",
            ),
            (FILE.replace("listen", "lissen"), "unknown field"),
            (
                "listen = \"tcp/0.0.0.0:7447\"\n".to_string(),
                "missing field `host`",
            ),
        ];
        for (text, want) in cases {
            let err = format!("{:#}", Hosts::parse(&text).unwrap_err());
            assert!(err.contains(want), "{want:?} not in {err:?}");
        }
        let err = format!(
            "{:#}",
            Hosts::parse(&FILE.replace("robots = [4, 5]", "robots = [4, x]")).unwrap_err()
        );
        assert!(err.contains("line 6"), "{err}");
    }
}
