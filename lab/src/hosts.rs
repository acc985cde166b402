//! A hosts file: which robots' driver and which cameras run on which other host, and how the
//! hosts' bridges meet (docs/hosts.md). `lab run --hosts` starts the control host's side
//! (everything but those drivers and cameras, and a bridge); `lab node` starts one other host's
//! side (its driver, its camera's bridge, and its `perimeter_bridge`).
//!
//! ```toml
//! lab = "lab1"                     # Zenoh keys perimeter/lab1/…
//! listen = "tcp/0.0.0.0:7447"      # the control host's bridge
//!
//! [[host]]
//! name = "arena-b"
//! robots = [4, 5, 6, 7]            # its driver drives these robots of the fleet
//! connect = "tcp/192.168.1.10:7447" # the control host's bridge, as arena-b reaches it
//!
//! [[host]]
//! name = "camera-c"
//! connect = "tcp/192.168.1.10:7447"
//! camera = { number = 1, args = ["capture", "--device", "/dev/video0", "--floor-tags", "…"] }
//! ```
//!
//! What crosses: the control host exports the e-stop, the plan and the commands of the other
//! hosts' robots and imports the link status their drivers publish; a driver needs nothing
//! else (the pose a command answers travels in its stamps, moved onto the driver host's
//! clock). The plan is for the other hosts' bridges: after a stall, only a plan header that
//! says something new of a stopped robot lets its commands through again. A host with a camera
//! exports its frames (`camera:N`); the control host imports them, runs its own camera as
//! camera 0 and `camera_bridge merge` over all of them, which publishes the pipeline's poses.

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
    /// Rehearsal with cameras on other hosts: the part of the floor the control host's
    /// simulated camera (camera 0) sees, x0, y0, x1, y1 (m; default all of it).
    pub sees: Option<[f64; 4]>,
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
    /// The robots its driver drives (none: a host with only a camera).
    #[serde(default)]
    pub robots: Vec<u32>,
    /// Its camera, if it has one.
    pub camera: Option<HostCamera>,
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

/// A camera on another host: its own `camera_bridge`, publishing as camera `number`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostCamera {
    /// Its number among the lab's cameras, 1 to 15 (the control host's is 0).
    pub number: u32,
    /// `camera_bridge`'s arguments on that host (`lab node` adds `--namespace` and `--camera`),
    /// e.g. `["capture", "--device", "/dev/video0", "--floor-tags", "…"]` or `["run",
    /// "--listen", "0.0.0.0:5600"]` for a detector's datagrams.
    pub args: Vec<String>,
    /// Rehearsal: the part of the floor the simulated camera sees, x0, y0, x1, y1 (m). The
    /// simulated arena sends it the detections of the robots there, to the address of its
    /// `run --listen ADDR`.
    pub sees: Option<[f64; 4]>,
    /// Rehearsal: the simulated camera's frames come this fraction of a period after the
    /// control host's camera's, in [0, 1), as free-running cameras do (default 0: triggered
    /// together).
    #[serde(default)]
    pub phase: f64,
}

impl HostCamera {
    /// Where a rehearsed camera listens: `run --listen ADDR`'s address.
    pub fn listen(&self) -> Option<&str> {
        if self.args.first().map(String::as_str) != Some("run") {
            return None;
        }
        let at = self.args.iter().position(|a| a == "--listen")?;
        self.args.get(at + 1).map(String::as_str)
    }
}

/// A camera as `lab arena --camera-to` takes it: its address, the part of the floor it sees
/// (`[x0, y0, x1, y1]`, None: all), its host's clock ahead of this one (s), its frames' phase.
pub fn view(to: &str, sees: Option<[f64; 4]>, clock_offset_s: f64, phase: f64) -> String {
    let mut v = match sees {
        Some([x0, y0, x1, y1]) => format!("{to}@{x0},{y0},{x1},{y1}"),
        None => to.to_string(),
    };
    if clock_offset_s != 0.0 {
        v += &format!(";clock={clock_offset_s}");
    }
    if phase != 0.0 {
        v += &format!(";phase={phase}");
    }
    v
}

fn check_field(what: &str, f: [f64; 4]) -> Result<()> {
    let [x0, y0, x1, y1] = f;
    if !(f.iter().all(|v| v.is_finite()) && x0 < x1 && y0 < y1) {
        bail!("{what}: expected [x0, y0, x1, y1] with x0 < x1 and y0 < y1 (m)");
    }
    Ok(())
}

impl Host {
    /// What runs there, in words: "robots 4,5", "camera 1", "robots 4,5 and camera 1".
    pub fn describe(&self) -> String {
        (!self.robots.is_empty())
            .then(|| format!("robots {}", robot_list(&self.robots)))
            .into_iter()
            .chain(self.camera.as_ref().map(|c| format!("camera {}", c.number)))
            .collect::<Vec<_>>()
            .join(" and ")
    }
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
        let mut cameras: Vec<u32> = Vec::new();
        if let Some(f) = h.sees {
            check_field("sees", f)?;
            if !h.hosts.iter().any(|h| h.rehearse && h.camera.is_some()) {
                bail!("sees is for a rehearsal with a camera on a rehearsed host");
            }
        }
        for host in &h.hosts {
            if names.contains(&host.name.as_str()) {
                bail!("host name {:?} is used twice", host.name);
            }
            names.push(&host.name);
            if host.robots.is_empty() && host.camera.is_none() {
                bail!(
                    "host {}: no robots and no camera (a host with neither has nothing to run)",
                    host.name
                );
            }
            if let Some(c) = &host.camera {
                if !(1..=bus::MAX_CAMERA).contains(&c.number) {
                    bail!(
                        "host {}: camera number {} (1 to {}; 0 is the control host's)",
                        host.name,
                        c.number,
                        bus::MAX_CAMERA
                    );
                }
                if cameras.contains(&c.number) {
                    bail!("camera {} is on two hosts", c.number);
                }
                cameras.push(c.number);
                if c.args.is_empty() {
                    bail!(
                        "host {}: camera args is empty: give camera_bridge's subcommand and options, e.g. [\"run\", \"--listen\", \"0.0.0.0:5600\"]",
                        host.name
                    );
                }
                if let Some(bad) = c
                    .args
                    .iter()
                    .find(|a| ["--namespace", "--camera"].contains(&a.as_str()))
                {
                    bail!(
                        "host {}: camera args: lab node gives {bad} itself",
                        host.name
                    );
                }
                match (host.rehearse, c.sees) {
                    (true, None) => bail!(
                        "host {}: a rehearsed camera needs sees = [x0, y0, x1, y1], the part of the floor it sees",
                        host.name
                    ),
                    (true, Some(f)) => check_field(&format!("host {}: camera sees", host.name), f)?,
                    (false, Some(_)) => bail!(
                        "host {}: camera sees is for a rehearsal (rehearse = true): a real camera sees what it sees",
                        host.name
                    ),
                    (false, None) => {}
                }
                if !(0.0..1.0).contains(&c.phase) || (c.phase != 0.0 && !host.rehearse) {
                    bail!(
                        "host {}: camera phase is a rehearsal's (rehearse = true), in [0, 1)",
                        host.name
                    );
                }
                if host.rehearse && c.listen().is_none() {
                    bail!(
                        "host {}: a rehearsed camera's args must be [\"run\", \"--listen\", ADDR, …]: the simulated camera sends its detections there",
                        host.name
                    );
                }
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

    /// The other hosts' camera numbers (empty: the control host's camera is the only one).
    pub fn remote_cameras(&self) -> Vec<u32> {
        self.hosts
            .iter()
            .filter_map(|h| h.camera.as_ref().map(|c| c.number))
            .collect()
    }

    /// `camera_bridge merge --cameras` on the control host: its own camera 0 and the others'.
    pub fn merged_cameras(&self) -> String {
        std::iter::once(0)
            .chain(self.remote_cameras())
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join(",")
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
    /// and the plan out, their link status and cameras' frames in; every host must be heard.
    pub fn control_bridge_args(&self, namespace: &str) -> Vec<String> {
        let mut v = self.common_args(namespace, &self.control);
        let import: Vec<String> = std::iter::once("link".to_string())
            .chain(self.remote_cameras().iter().map(|n| format!("camera:{n}")))
            .collect();
        v.extend([
            "--export".into(),
            channels("estop,plan", &self.remote_robots()),
            "--import".into(),
            import.join(","),
            "--listen".into(),
            self.listen.clone(),
        ]);
        for h in &self.hosts {
            v.extend(["--peer".into(), h.name.clone()]);
        }
        v
    }

    /// `perimeter_bridge` arguments on `host`: its robots' commands, the e-stop and the plan
    /// (which ends a stall's hold) in, its driver's link status and its camera's frames out;
    /// the control host must be heard.
    pub fn node_bridge_args(&self, host: &Host, namespace: &str) -> Vec<String> {
        let mut v = self.common_args(namespace, &host.name);
        let export: Vec<String> = (!host.robots.is_empty())
            .then(|| "link".to_string())
            .into_iter()
            .chain(host.camera.as_ref().map(|c| format!("camera:{}", c.number)))
            .collect();
        v.extend([
            "--import".into(),
            channels("estop,plan", &host.robots),
            "--export".into(),
            export.join(","),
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

    const CAMERAS: &str = r#"
listen = "tcp/0.0.0.0:7447"
sees = [0.0, 0.0, 0.9, 1.25]
[[host]]
name = "arena-b"
robots = [2, 3]
connect = "tcp/127.0.0.1:7447"
camera = { number = 2, args = ["capture", "--device", "/dev/video0"] }
[[host]]
name = "camera-c"
connect = "tcp/127.0.0.1:7447"
rehearse = true
camera = { number = 1, args = ["run", "--listen", "127.0.0.1:5611"], sees = [0.6, 0.0, 1.5, 1.25] }
"#;

    #[test]
    fn cameras_on_other_hosts_cross_to_the_merge() {
        let h = Hosts::parse(CAMERAS).unwrap();
        assert_eq!(h.remote_cameras(), [2, 1]);
        assert_eq!(h.merged_cameras(), "0,2,1");
        let control = h.control_bridge_args("perimeter").join(" ");
        assert!(
            control.contains(
                "--export estop,plan,commands:2,commands:3 --import link,camera:2,camera:1"
            ),
            "{control}"
        );
        let b = h
            .node_bridge_args(h.host("arena-b").unwrap(), "b")
            .join(" ");
        assert!(b.contains("--export link,camera:2 "), "{b}");
        let c = h.host("camera-c").unwrap();
        let args = h.node_bridge_args(c, "c").join(" ");
        assert!(
            args.contains("--import estop,plan --export camera:1 "),
            "{args}"
        );
        assert_eq!(c.camera.as_ref().unwrap().listen(), Some("127.0.0.1:5611"));
        let sees = c.camera.as_ref().unwrap().sees;
        assert_eq!(
            view("127.0.0.1:5611", sees, 0.0, 0.0),
            "127.0.0.1:5611@0.6,0,1.5,1.25"
        );
        assert_eq!(
            view("127.0.0.1:5611", sees, -2.5, 0.5),
            "127.0.0.1:5611@0.6,0,1.5,1.25;clock=-2.5;phase=0.5"
        );
        assert_eq!(view("127.0.0.1:5600", None, 0.0, 0.0), "127.0.0.1:5600");
        assert_eq!(h.hosts[0].describe(), "robots 2,3 and camera 2");
        assert_eq!(c.describe(), "camera 1");
        // The bridge's and the merge's own parsers take the lists lab writes.
        assert!(bridge::channels::parse("link,camera:2,camera:1").is_ok());
        assert!(camera_bridge::merge::parse_cameras(&h.merged_cameras()).is_ok());
        // Every view lab hands the simulated arena parses there.
        let v = sim::camera::View::parse(&view("127.0.0.1:5611", sees, -2.5, 0.5)).unwrap();
        assert_eq!(
            (v.sees, v.clock_offset_ns, v.phase),
            (Some([0.6, 0.0, 1.5, 1.25]), -2_500_000_000, 0.5)
        );
        let cases = [
            (
                CAMERAS.replace("number = 2", "number = 1"),
                "camera 1 is on two hosts",
            ),
            (
                CAMERAS.replace("number = 2", "number = 0"),
                "0 is the control host's",
            ),
            (CAMERAS.replace("number = 2", "number = 16"), "1 to 15"),
            (
                CAMERAS.replace(", sees = [0.6, 0.0, 1.5, 1.25]", ""),
                "a rehearsed camera needs sees",
            ),
            (
                CAMERAS.replace(
                    "[\"run\", \"--listen\", \"127.0.0.1:5611\"]",
                    "[\"capture\", \"--shm\"]",
                ),
                "must be [\"run\", \"--listen\", ADDR",
            ),
            (
                CAMERAS.replace("\"/dev/video0\"]", "\"/dev/video0\", \"--camera\", \"3\"]"),
                "lab node gives --camera itself",
            ),
            (
                CAMERAS.replace(
                    "args = [\"capture\", \"--device\", \"/dev/video0\"]",
                    "args = []",
                ),
                "camera args is empty",
            ),
            (
                CAMERAS.replace("[0.6, 0.0, 1.5, 1.25]", "[1.5, 0.0, 0.6, 1.25]"),
                "x0 < x1",
            ),
            (
                CAMERAS.replace(
                    "[0.6, 0.0, 1.5, 1.25] }",
                    "[0.6, 0.0, 1.5, 1.25], phase = 1.0 }",
                ),
                "camera phase",
            ),
            (
                CAMERAS.replace(
                    "\"/dev/video0\"] }",
                    "\"/dev/video0\"], sees = [0.0, 0.0, 1.0, 1.0] }",
                ),
                "camera sees is for a rehearsal",
            ),
            (
                CAMERAS
                    .replace("rehearse = true\ncamera", "camera")
                    .replace(", sees = [0.6, 0.0, 1.5, 1.25]", ""),
                "sees is for a rehearsal with a camera",
            ),
        ];
        for (text, want) in cases {
            let err = format!("{:#}", Hosts::parse(&text).unwrap_err());
            assert!(err.contains(want), "{want:?} not in {err:?}");
        }
    }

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
                "no robots and no camera",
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
