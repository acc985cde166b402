//! Launching, in order: keep-awake (if asked), the camera bridge (its UDP port, or a replay),
//! the arena (the robots' ports, written into a fleet file) or the real fleet, the driver, one
//! tracker per robot, the planner.

use super::shutdown::Driven;
use super::{RunSettings, realtime};
use crate::launch::Launcher;
use anyhow::{Context, Result, bail};
use planner::scenario::Scenario;
use sim::rendered_camera::RenderArgs;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Starts every process of the run. `driven_fleet` is set before the driver starts, so that
/// whatever fails afterwards, the shutdown knows which robots to stop.
pub(super) fn launch(
    settings: &RunSettings,
    sc: &Scenario,
    scenario_path: &Path,
    dir: &Path,
    launcher: &mut Launcher,
    driven_fleet: &mut Option<Driven>,
) -> Result<()> {
    let n = sc.robots.count;
    let ns = &settings.namespace;
    let nsarg = |v: &mut Vec<String>| v.extend(["--namespace".to_string(), ns.clone()]);
    let cpus = bus::rt::allowed_cpus();
    let rt = |v: &mut Vec<String>, setup: bus::rt::Realtime| {
        if settings.realtime {
            v.extend(setup.to_args());
        }
    };
    let hosts = settings
        .hosts
        .as_ref()
        .map(|f| crate::hosts::Hosts::load(f))
        .transpose()?;
    // Cameras on other hosts: this host's is camera 0 of a merge.
    let merged = hosts.as_ref().filter(|h| !h.remote_cameras().is_empty());
    if settings.keep_awake {
        launcher.spawn("keep-awake", "lab", &["keep-awake".to_string()], false)?;
    }
    // Camera bridge first: the arena needs its port.
    if let Some(file) = &settings.replay {
        // Robots off: the recorded frames stand in for the camera; no arena, no driver.
        let mut args = vec!["replay".into(), file.to_string_lossy().into_owned()];
        nsarg(&mut args);
        rt(&mut args, realtime::bridge());
        launcher.spawn("camera_bridge", "camera_bridge", &args, false)?;
    } else {
        let listen = if settings.fleet.is_some() {
            settings.listen.clone()
        } else {
            "127.0.0.1:0".to_string()
        };
        // Every robot is expected in every frame (missing ones are published as not visible), and
        // poses outside the arena are not believed.
        let markers: Vec<String> = match &settings.fleet {
            Some(f) => robot_driver::fleet::Fleet::load(f)?
                .robots
                .iter()
                .map(|r| format!("{}={}", r.marker(), r.id))
                .collect(),
            None => (0..n).map(|i| format!("{i}={i}")).collect(),
        };
        let a = sc.arena;
        let floor = [a.min[0], a.min[1], a.max[0], a.max[1]];
        let arena_bounds = format!("{},{},{},{}", a.min[0], a.min[1], a.max[0], a.max[1]);
        // The rendered camera and the bridge agree on the floor tags.
        let render = settings.render.as_ref().map(|r| {
            let mut r = r.clone();
            r.floor_tags = Some(r.floor_tags_spec(floor));
            r
        });
        let mut args: Vec<String> = match &render {
            Some(r) => {
                // The lens a lab would have calibrated: the rendered camera's own, so that the
                // bridge places the tags at the robots' height.
                let lens = dir.join("lens.toml");
                r.scene(floor, 0)?.lens.intrinsics().save(
                    &lens,
                    "the rendered camera's lens (written by lab run --camera render)",
                )?;
                vec![
                    "capture".into(),
                    "--shm".into(),
                    "--floor-tags".into(),
                    r.floor_tags.clone().unwrap_or_default(),
                    "--decimate".into(),
                    r.decimation(floor)?.to_string(),
                    "--lens".into(),
                    lens.to_string_lossy().into_owned(),
                    "--tag-height".into(),
                    r.tag_height.to_string(),
                ]
            }
            None => vec!["run".into(), "--listen".into(), listen],
        };
        let trust = settings.trust.to_args();
        if !trust.is_empty() && settings.fleet.is_none() {
            bail!(
                "--allow-from and --key-file are for a real detector (with --fleet): the simulated \
                 camera sends unsigned datagrams from this host"
            );
        }
        if render.is_none() {
            args.extend(trust);
        }
        let mut motion = settings.motion;
        // Unless --top-speed says otherwise, the reach of the scenario's robots (the paper's are
        // faster than an e-puck): a pose within it is no jump.
        if motion.top_speed == camera_bridge::jump::MotionArgs::default().top_speed {
            motion.top_speed = sc.robots.top_speed;
        }
        if settings.fleet.is_none() {
            // Two noisy sightings of a robot at rest are this far apart once in ~10⁷ (Rayleigh,
            // σ√2 per axis): below it the bridge would hold the simulated robots for noise.
            let noisy = 8.0 * settings.camera.1;
            if noisy > motion.jump_allowance {
                eprintln!(
                    "lab: the bridge's jump allowance is {noisy:.3} m for the simulated camera's \
                     {:.3} m noise (--jump-allowance {})",
                    settings.camera.1, motion.jump_allowance
                );
                motion.jump_allowance = noisy;
            }
        }
        args.extend(motion.to_args());
        args.extend([
            "--markers".into(),
            markers.join(","),
            "--arena".into(),
            arena_bounds.clone(),
        ]);
        if let Some(h) = merged {
            args.extend(["--camera".into(), "0".into()]);
            let mut merge = vec!["merge".into(), "--cameras".into(), h.merged_cameras()];
            nsarg(&mut merge);
            rt(&mut merge, realtime::bridge());
            launcher.spawn("camera_merge", "camera_bridge", &merge, false)?;
        }
        nsarg(&mut args);
        rt(&mut args, realtime::bridge());
        let out = launcher
            .spawn("camera_bridge", "camera_bridge", &args, true)?
            .context("bridge stdout")?;
        let bridge_addr =
            launcher.read_startup("camera_bridge", out, Duration::from_secs(10), |l| {
                if l.starts_with("capturing ") {
                    Some(String::new())
                } else {
                    l.strip_prefix("listening ").map(str::to_string)
                }
            })?;
        let fleet_path = match &settings.fleet {
            Some(f) => f.clone(),
            None => {
                // The simulated cameras: this host's, and the rehearsed hosts' (each seeing its
                // part of the floor).
                let views: Vec<String> = match merged {
                    Some(h) => std::iter::once(crate::hosts::view(&bridge_addr, h.sees, 0.0, 0.0))
                        .chain(h.hosts.iter().filter(|x| x.rehearse).filter_map(|x| {
                            let c = x.camera.as_ref()?;
                            Some(crate::hosts::view(
                                c.listen()?,
                                c.sees,
                                x.clock_offset_s,
                                c.phase,
                            ))
                        }))
                        .collect(),
                    None => vec![bridge_addr.clone()],
                };
                start_arena(
                    settings,
                    sc,
                    dir,
                    launcher,
                    &views,
                    render.as_ref(),
                    &arena_bounds,
                )?
            }
        };
        eprintln!(
            "lab: fleet file {} (for `lab estop --fleet` should the driver die)",
            fleet_path.display()
        );
        let local = match (&settings.hosts, &hosts) {
            (Some(file), Some(hosts)) => Some(start_hosts(
                settings,
                file,
                hosts,
                &fleet_path,
                dir,
                launcher,
            )?),
            _ => None,
        };
        if local.as_ref().is_none_or(|ids| !ids.is_empty()) {
            *driven_fleet = Some(Driven {
                fleet: fleet_path.clone(),
                robots: local.clone(),
            });
            let mut args = vec![
                "run".into(),
                "--fleet".into(),
                fleet_path.to_string_lossy().into_owned(),
            ];
            if let Some(ids) = &local {
                args.extend(["--robots".into(), crate::hosts::robot_list(ids)]);
            }
            nsarg(&mut args);
            rt(&mut args, realtime::driver());
            launcher.spawn("robot_driver", "robot_driver", &args, false)?;
        }
    }
    for id in 0..n {
        let mut args = vec!["run".into(), "--robot".into(), id.to_string()];
        nsarg(&mut args);
        rt(&mut args, realtime::tracker(id, &cpus));
        launcher.spawn(&format!("tracker-{id}"), "tracker", &args, false)?;
    }
    let mut args = vec![
        "run".into(),
        "--scenario".into(),
        scenario_path.to_string_lossy().into_owned(),
        // The search tree, for the report's picture of the plan.
        "--tree".into(),
        dir.join("tree.json").to_string_lossy().into_owned(),
        // What the run shares the boundary by (the scenario's, or lab run's --spacing).
        "--spacing".into(),
        sc.robots.spacing.name().into(),
        "--on-robot-loss".into(),
        match settings.on_robot_loss {
            planner::escort::OnLoss::Respace => "respace",
            planner::escort::OnLoss::Stop => "stop",
        }
        .into(),
        "--loss-timeout".into(),
        settings.loss_timeout.to_string(),
        "--rejoin-reach".into(),
        settings.rejoin_reach.to_string(),
    ];
    nsarg(&mut args);
    launcher.spawn("planner", "planner", &args, false)?;
    let pids: serde_json::Map<String, serde_json::Value> = launcher
        .pids()
        .into_iter()
        .map(|(k, v)| (k, v.into()))
        .collect();
    std::fs::write(dir.join("pids.json"), serde_json::to_string_pretty(&pids)?)?;
    Ok(())
}

/// Starts this host's bridge to the other hosts of `file` and the rehearsed ones' `lab node`,
/// and waits until every host is heard; returns the robots left to this host's driver.
fn start_hosts(
    settings: &RunSettings,
    file: &Path,
    hosts: &crate::hosts::Hosts,
    fleet_path: &Path,
    dir: &Path,
    launcher: &mut Launcher,
) -> Result<Vec<u32>> {
    let fleet = robot_driver::fleet::Fleet::load(fleet_path)?;
    let remote = hosts.remote_robots();
    if !remote.is_empty() {
        fleet
            .only(&remote)
            .with_context(|| format!("{}: the robots it puts on other hosts", file.display()))?;
    }
    let out = launcher
        .spawn(
            "perimeter_bridge",
            "perimeter_bridge",
            &hosts.control_bridge_args(&settings.namespace),
            true,
        )?
        .context("perimeter_bridge stdout")?;
    let mut waits_for_people = false;
    for h in &hosts.hosts {
        if h.rehearse {
            let namespace = format!("{}-{}", settings.namespace, h.name);
            bus::ports::check_namespace(&namespace)
                .with_context(|| format!("host {}'s rehearsal namespace", h.name))?;
            let args: Vec<String> = [
                "node",
                "--hosts",
                &file.to_string_lossy(),
                "--name",
                &h.name,
                "--fleet",
                &fleet_path.to_string_lossy(),
                "--namespace",
                &namespace,
                "--log-dir",
                &dir.join(&h.name).to_string_lossy(),
            ]
            .map(String::from)
            .to_vec();
            let offset = (h.clock_offset_s * 1e9).round() as i64;
            launcher.spawn_env(
                &format!("node-{}", h.name),
                "lab",
                &args,
                false,
                &[(bus::clock::OFFSET_VAR, offset.to_string())],
            )?;
            eprintln!(
                "lab: rehearsing host {} on namespace {namespace}, its clock {:+} s ahead",
                h.name, h.clock_offset_s
            );
        } else {
            waits_for_people = true;
            eprintln!(
                "lab: waiting for host {}: start `lab node --hosts HOSTS --name {}{}` there ({})",
                h.name,
                h.name,
                if h.robots.is_empty() {
                    ""
                } else {
                    " --fleet FLEET"
                },
                h.describe()
            );
        }
    }
    // Someone may have to walk to another machine.
    let patience = Duration::from_secs(if waits_for_people { 600 } else { 60 });
    launcher.read_startup("perimeter_bridge", out, patience, |l| {
        (l == "peers up").then_some(())
    })?;
    eprintln!(
        "lab: every host is up: {}",
        hosts
            .hosts
            .iter()
            .map(|h| format!("{} ({})", h.name, h.describe()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(fleet
        .robots
        .iter()
        .map(|r| r.id)
        .filter(|id| !remote.contains(id))
        .collect())
}

/// Starts the simulated arena, its cameras sending detections to the bridges at `views`
/// (`lab arena --camera-to`; or rendering frames for `camera_bridge capture`), and writes the
/// fleet file that reaches its robots; returns the file.
fn start_arena(
    settings: &RunSettings,
    sc: &Scenario,
    dir: &Path,
    launcher: &mut Launcher,
    views: &[String],
    render: Option<&RenderArgs>,
    arena_bounds: &str,
) -> Result<PathBuf> {
    let n = sc.robots.count;
    let poses = settings
        .robot_poses
        .clone()
        .unwrap_or_else(|| default_poses(sc));
    if poses.len() != n {
        bail!("{} start poses for {n} robots", poses.len());
    }
    let spec: Vec<String> = poses
        .iter()
        .map(|p| format!("{},{},{}", p[0], p[1], p[2]))
        .collect();
    let (rate, noise, latency, drop) = settings.camera;
    let mut args = vec![
        "arena".into(),
        "--robots".into(),
        spec.join(";"),
        "--rate".into(),
        rate.to_string(),
        "--noise".into(),
        noise.to_string(),
        "--latency".into(),
        latency.to_string(),
        "--drop".into(),
        drop.to_string(),
        "--log-dir".into(),
        dir.to_string_lossy().into_owned(),
        "--protocols".into(),
        settings.protocols.clone(),
        // The scenario's robots, simulated as they are.
        "--top-speed".into(),
        sc.robots.top_speed.to_string(),
        "--wheel-base".into(),
        sc.robots.wheel_base.to_string(),
        "--body-radius".into(),
        sc.robots.radius.to_string(),
    ];
    for f in &settings.faults {
        args.extend(["--fault".to_string(), f.clone()]);
    }
    match render {
        Some(r) => {
            args.extend([
                "--camera".into(),
                "render".into(),
                "--floor".into(),
                arena_bounds.to_string(),
                "--namespace".into(),
                settings.namespace.clone(),
            ]);
            args.extend(r.to_args());
        }
        None => {
            for v in views {
                args.extend(["--camera-to".into(), v.clone()]);
            }
        }
    }
    if settings.camera_no_stamps {
        args.push("--no-capture-stamps".into());
    }
    let out = launcher
        .spawn("arena", "lab", &args, true)?
        .context("arena stdout")?;
    let json = launcher.read_startup("arena", out, Duration::from_secs(10), |l| {
        serde_json::from_str::<serde_json::Value>(l).ok()
    })?;
    let mut fleet = String::from("# written by lab run for the simulated arena\n")
        + &crate::timing::driver_table(rate)
        + &format!(
            "# about 3.48 V on the e-puck2's raw scale (`lab run --fault ROBOT:battery=N:RAW`)\nbattery_min_raw = {}\n",
            sim::epuck::LOW_BATTERY
        );
    for r in json["robots"].as_array().context("arena robots")? {
        let (key, value) = match r["device"].as_str() {
            Some(d) => ("device", d),
            None => ("address", r["address"].as_str().unwrap_or_default()),
        };
        fleet.push_str(&format!(
            "\n[[robot]]\nid = {}\nprotocol = {}\n{key} = \"{value}\"\n",
            r["id"], r["protocol"]
        ));
    }
    let p = dir.join("fleet.toml");
    std::fs::write(&p, fleet)?;
    Ok(p)
}

/// Default start poses: robots spread around the start region, 8 cm outside it. In a narrow
/// room that ring runs through walls: a robot whose place there leaves its body no room stands
/// on the region's boundary
/// instead, facing along it, where the start region's own clearance keeps it off obstacles.
fn default_poses(sc: &Scenario) -> Vec<[f64; 3]> {
    let map = planner::map::Map::new(sc);
    let model = sc.shape.model;
    let c = model.centroid(&sc.start);
    let outline = model.polygon(&sc.start, 256);
    let r = outline.iter().map(|p| (p - c).norm()).fold(0.0, f64::max) + 0.08;
    let body = sc.robots.radius;
    let n = sc.robots.count;
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * (i as f64 + 0.5) / n as f64;
            let x = (c.x + r * a.cos()).clamp(sc.arena.min[0] + 0.05, sc.arena.max[0] - 0.05);
            let y = (c.y + r * a.sin()).clamp(sc.arena.min[1] + 0.05, sc.arena.max[1] - 0.05);
            if map.point_distance(nalgebra::Vector2::new(x, y)) >= body + 0.01 {
                return [x, y, a + std::f64::consts::FRAC_PI_2];
            }
            // The outline point in that direction, heading to the next one.
            let dir = nalgebra::Vector2::new(a.cos(), a.sin());
            let k = (0..outline.len())
                .max_by(|&i, &j| {
                    let along = |k: usize| (outline[k] - c).normalize().dot(&dir);
                    along(i).total_cmp(&along(j))
                })
                .unwrap_or(0);
            let (p, next) = (outline[k], outline[(k + 1) % outline.len()]);
            [p.x, p.y, (next.y - p.y).atan2(next.x - p.x)]
        })
        .collect()
}
