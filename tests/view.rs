//! Seeing the run, end to end, on one short pipeline run: `lab run --live` serves the Foxglove
//! WebSocket protocol (checked by hand at the byte level and with Foxglove's own client library
//! when Node.js has it) and the built-in page (rendered in headless Chromium: the robots'
//! colours are where the robots were); `lab view` attaches to the same running pipeline; the
//! recording's view channels carry Foxglove's schemas and every message satisfies them; the
//! report has its legend, labelled axes, time series, the tree and the latency histograms.
//!
//! The Node.js client and Chromium are optional on a developer machine (`.ci/run` installs
//! both): without them their steps print why they are skipped.

use e2e::{bin, scratch, start_until, workspace};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The arena of tests/data/short_lab.toml (m).
const ARENA: [f64; 2] = [1.2, 1.0];

/// An HTTP GET: (status line, body).
fn get(addr: &str, path: &str) -> (String, String) {
    let mut s = TcpStream::connect(addr).expect("connect");
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    (
        head.lines().next().unwrap_or("").to_string(),
        body.to_string(),
    )
}

/// The WebSocket handshake and the server's first two frames (text, unmasked, short enough
/// for the 16-bit length), read at the byte level: the protocol as any client sees it.
fn first_frames(addr: &str, protocol: Option<&str>) -> (String, Vec<Value>) {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let offer = protocol
        .map(|p| format!("Sec-WebSocket-Protocol: {p}\r\n"))
        .unwrap_or_default();
    write!(
        s,
        "GET / HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n{offer}\r\n"
    )
    .unwrap();
    let mut r = BufReader::new(s);
    let mut head = String::new();
    loop {
        let mut line = String::new();
        r.read_line(&mut line).unwrap();
        if line.trim().is_empty() {
            break;
        }
        head.push_str(&line);
    }
    if !head.starts_with("HTTP/1.1 101") {
        return (head, Vec::new());
    }
    let mut frames = Vec::new();
    for _ in 0..2 {
        let mut h = [0u8; 2];
        r.read_exact(&mut h).unwrap();
        assert_eq!(h[0], 0x81, "a final text frame");
        let len = match h[1] & 0x7f {
            126 => {
                let mut l = [0u8; 2];
                r.read_exact(&mut l).unwrap();
                u16::from_be_bytes(l) as usize
            }
            127 => {
                let mut l = [0u8; 8];
                r.read_exact(&mut l).unwrap();
                u64::from_be_bytes(l) as usize
            }
            n => n as usize,
        };
        let mut body = vec![0u8; len];
        r.read_exact(&mut body).unwrap();
        frames.push(serde_json::from_slice(&body).unwrap());
    }
    (head, frames)
}

/// Foxglove's client library, as `.ci/run` installs it.
fn foxglove_client() -> Option<PathBuf> {
    let modules = workspace().join("target/foxglove-client/node_modules");
    let ok = modules.join("@foxglove/ws-protocol").is_dir()
        && Command::new("node")
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success());
    ok.then_some(modules)
}

fn chromium() -> Option<&'static str> {
    ["chromium", "chromium-browser"].into_iter().find(|c| {
        Command::new(c)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

/// A headless Chromium screenshot of `url`: (width, height, RGB pixels).
fn screenshot(chromium: &str, url: &str, size: (u32, u32), dir: &Path) -> (usize, usize, Vec<u8>) {
    let png = dir.join(format!("shot-{}.png", size.1));
    let profile = dir.join(format!("chromium-{}", size.1));
    let out = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            // Lets the page connect and draw before the picture is taken.
            "--timeout=2500",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", png.display()))
        .arg(format!("--window-size={},{}", size.0, size.1))
        .arg(url)
        .output()
        .expect("run chromium");
    assert!(
        out.status.success(),
        "chromium: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let decoder = png::Decoder::new(BufReader::new(std::fs::File::open(&png).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => panic!("screenshot colour type {other:?}"),
    };
    let rgb = buf[..info.buffer_size()]
        .chunks(channels)
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width as usize, info.height as usize, rgb)
}

fn near(p: &[u8], c: [u8; 3], tolerance: i32) -> bool {
    (0..3).all(|k| (i32::from(p[k]) - i32::from(c[k])).abs() <= tolerance)
}

/// Pixel positions of colour `c` inside the box (x0, y0, x1, y1).
fn pixels_of(
    shot: &(usize, usize, Vec<u8>),
    c: [u8; 3],
    area: (usize, usize, usize, usize),
) -> Vec<(f64, f64)> {
    let (w, _, px) = shot;
    let mut v = Vec::new();
    for y in area.1..area.3 {
        for x in area.0..area.2 {
            if near(&px[3 * (y * w + x)..], c, 6) {
                v.push((x as f64, y as f64));
            }
        }
    }
    v
}

#[test]
fn the_run_is_seen_live_in_the_recording_and_in_the_report() {
    let dir = scratch("view");
    let ns = format!("e2e-view-{}", std::process::id());
    let mut cmd = Command::new(bin("lab"));
    cmd.current_dir(workspace())
        .args([
            "run",
            "tests/data/short_lab.toml",
            "--namespace",
            &ns,
            "--duration",
            "16",
        ])
        .args(["--live=127.0.0.1:0", "--out"])
        .arg(&dir)
        .stdout(Stdio::null());
    let (mut lab, lines) = start_until(cmd, "live view on http://");
    let addr = lines
        .last()
        .and_then(|l| l.split("http://").nth(1))
        .and_then(|l| l.split('/').next())
        .expect("the live view's address")
        .to_string();

    // The page, self-contained.
    let (status, page) = get(&addr, "/");
    assert!(status.contains("200"), "{status}");
    assert!(
        page.contains("foxglove.websocket.v1")
            && !page.contains("http://")
            && !page.contains("https://")
    );
    assert!(
        page.contains("\"#d62728\""),
        "the robot colours are filled in"
    );
    assert!(get(&addr, "/nothing").0.contains("404"));

    // The protocol: no subprotocol offered → refused; offered → serverInfo, then advertise.
    assert!(first_frames(&addr, None).0.starts_with("HTTP/1.1 400"));
    let (head, frames) = first_frames(&addr, Some("foxglove.websocket.v1"));
    assert!(
        head.contains("Sec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo="),
        "{head}"
    );
    assert!(
        head.contains("Sec-WebSocket-Protocol: foxglove.websocket.v1"),
        "{head}"
    );
    assert_eq!(frames[0]["op"], "serverInfo");
    assert_eq!(frames[1]["op"], "advertise");
    let advertised: Vec<(String, String)> = frames[1]["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            assert_eq!(
                (c["encoding"].as_str(), c["schemaEncoding"].as_str()),
                (Some("json"), Some("jsonschema"))
            );
            (
                c["topic"].as_str().unwrap().into(),
                c["schemaName"].as_str().unwrap().into(),
            )
        })
        .collect();
    for (topic, schema) in [
        ("/scene", "foxglove.SceneUpdate"),
        ("/robots/poses", "foxglove.PosesInFrame"),
        ("/robots/3/figures", "perimeter.RobotFigures"),
        ("/latency", "perimeter.HopLatency"),
        ("/poses", "perimeter.PoseFrame"),
    ] {
        assert!(
            advertised.contains(&(topic.into(), schema.into())),
            "{topic} not advertised: {advertised:?}"
        );
    }

    // `lab view` attaches to the same running pipeline, once its processes have joined the bus
    // (the live view's line can come before they have: `lab view` refuses an empty namespace).
    let started = std::time::Instant::now();
    let (mut view, first) = loop {
        let mut view = Command::new(bin("lab"))
            .args([
                "view",
                "--namespace",
                &ns,
                "--scenario",
                "tests/data/short_lab.toml",
            ])
            .args(["--listen", "127.0.0.1:0", "--duration", "8"])
            .current_dir(workspace())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start lab view");
        let mut first = String::new();
        BufReader::new(view.stdout.take().unwrap())
            .read_line(&mut first)
            .unwrap();
        if !first.is_empty() || started.elapsed() > std::time::Duration::from_secs(15) {
            break (view, first);
        }
        let _ = view.wait();
        std::thread::sleep(std::time::Duration::from_millis(200));
    };
    let view_addr = first
        .trim()
        .strip_prefix("listening http://")
        .and_then(|a| a.strip_suffix('/'))
        .unwrap_or_else(|| panic!("lab view printed {first:?}"))
        .to_string();
    assert_eq!(
        first_frames(&view_addr, Some("foxglove.websocket.v1")).1[1]["op"],
        "advertise"
    );

    // Foxglove's client on both servers: poses in the arena, every robot drawn with its id.
    match foxglove_client() {
        Some(modules) => {
            for server in [&addr, &view_addr] {
                let out = Command::new("node")
                    .arg(workspace().join("tests/live/foxglove_client.js"))
                    .args([
                        server.as_str(),
                        "3",
                        "/robots/poses,/scene,/robots/0/figures,/latency",
                    ])
                    .env("NODE_PATH", &modules)
                    .output()
                    .expect("run node");
                assert!(
                    out.status.success(),
                    "{}",
                    String::from_utf8_lossy(&out.stderr)
                );
                let got: Value = serde_json::from_slice(&out.stdout).unwrap();
                let m = &got["messages"];
                let poses = m["/robots/poses"].as_array().unwrap();
                assert!(poses.len() >= 30, "{} pose messages in 3 s", poses.len());
                for p in poses {
                    let list = p["payload"]["poses"].as_array().unwrap();
                    assert_eq!(list.len(), 4, "{p}");
                    for q in list {
                        let (x, y) = (
                            q["position"]["x"].as_f64().unwrap(),
                            q["position"]["y"].as_f64().unwrap(),
                        );
                        assert!(
                            (0.0..=ARENA[0]).contains(&x) && (0.0..=ARENA[1]).contains(&y),
                            "{q}"
                        );
                    }
                }
                let scene = m["/scene"]
                    .as_array()
                    .unwrap()
                    .last()
                    .expect("a scene")
                    .clone();
                let entities = scene["payload"]["entities"].as_array().unwrap();
                for k in 0..4 {
                    let robot = entities
                        .iter()
                        .find(|e| e["id"] == format!("robot/{k}"))
                        .expect("robot entity");
                    assert_eq!(robot["texts"][0]["text"], k.to_string());
                }
                assert!(entities.iter().any(|e| e["id"] == "arena"));
                let figures = m["/robots/0/figures"].as_array().unwrap();
                assert!(figures.iter().all(|f| f["payload"]["robot"] == 0
                    && f["payload"]["speed_m_s"].as_f64().unwrap() >= 0.0));
                let latency = m["/latency"].as_array().unwrap();
                assert!(!latency.is_empty());
                assert!(
                    latency
                        .iter()
                        .all(|l| l["payload"]["end_to_end_us"].as_f64().unwrap() > 0.0)
                );
            }
        }
        None => eprintln!(
            "SKIPPED: the Foxglove client checks (no node or no target/foxglove-client; .ci/run installs them)"
        ),
    }

    // The page in headless Chromium: each robot's colour where that robot is.
    let page_shot = chromium().map(|c| {
        (
            c,
            screenshot(c, &format!("http://{addr}/"), (900, 800), &dir),
        )
    });
    let started = Instant::now();
    let status = lab.wait().unwrap();
    assert!(status.success(), "lab run: {status}");
    let _ = view.wait();
    assert!(started.elapsed() < Duration::from_secs(60));

    // The recording: Foxglove's schemas, and every view message satisfies its schema.
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    let mut schemas = std::collections::BTreeMap::<String, (String, Value)>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let (topic, schema) = (&m.channel.topic, m.channel.schema.as_ref().unwrap());
        assert_eq!(
            (
                schema.encoding.as_str(),
                m.channel.message_encoding.as_str()
            ),
            ("jsonschema", "json")
        );
        let parsed: Value = serde_json::from_slice(&schema.data).unwrap();
        *counts.entry(topic.clone()).or_default() += 1;
        if topic == "/scene"
            || topic == "/robots/poses"
            || topic == "/latency"
            || topic.ends_with("/figures")
        {
            let v: Value = serde_json::from_slice(&m.data).unwrap();
            view::validate::check(&parsed, &v).unwrap_or_else(|e| panic!("{topic}: {e}"));
        }
        schemas.insert(topic.clone(), (schema.name.clone(), parsed));
    }
    assert_eq!(schemas["/scene"].0, "foxglove.SceneUpdate");
    assert_eq!(schemas["/robots/poses"].0, "foxglove.PosesInFrame");
    assert_eq!(
        counts["/robots/poses"], counts["/poses"],
        "a PosesInFrame per pose frame"
    );
    assert!(
        counts["/scene"] * 4 >= counts["/poses"] / 3 * 4 / 2,
        "{counts:?}"
    );
    assert!(
        counts["/latency"] > 0 && counts["/robots/3/figures"] > 0,
        "{counts:?}"
    );

    let mut tracks: Vec<Vec<(f64, f64)>> = vec![Vec::new(); 4];
    lab::mcap_file::read_messages(&dir.join("run.mcap"), |m| {
        if let lab::mcap_file::Message::Frame(f) = m {
            for p in f.poses().iter().filter(|p| p.visible != 0) {
                tracks[p.id as usize].push((p.x, p.y));
            }
        }
    })
    .unwrap();
    match page_shot {
        Some((_, shot)) => {
            // The arena's walls (black; no text is) frame the picture: map pixels back to metres.
            let (w, h, px) = &shot;
            let walls: Vec<(usize, usize)> = (0..w * h)
                .filter(|i| near(&px[3 * i..], [0, 0, 0], 2))
                .map(|i| (i % w, i / w))
                .collect();
            assert!(walls.len() > 500, "no arena walls drawn");
            let (x0, x1) = (
                walls.iter().map(|p| p.0).min().unwrap(),
                walls.iter().map(|p| p.0).max().unwrap(),
            );
            let (y0, y1) = (
                walls.iter().map(|p| p.1).min().unwrap(),
                walls.iter().map(|p| p.1).max().unwrap(),
            );
            let scale = (x1 - x0) as f64 / ARENA[0];
            for id in 0..4u32 {
                let found = pixels_of(
                    &shot,
                    view::palette::rgb(id),
                    (x0 + 3, y0 + 3, x1 - 2, y1 - 2),
                );
                assert!(
                    found.len() > 150,
                    "robot {id}: {} pixels of its colour",
                    found.len()
                );
                let n = found.len() as f64;
                let (cx, cy) = (
                    found.iter().map(|p| p.0).sum::<f64>() / n,
                    found.iter().map(|p| p.1).sum::<f64>() / n,
                );
                let (x, y) = ((cx - x0 as f64) / scale, (y1 as f64 - cy) / scale);
                let closest = tracks[id as usize]
                    .iter()
                    .map(|p| ((p.0 - x).powi(2) + (p.1 - y).powi(2)).sqrt())
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    closest < 0.03,
                    "robot {id} drawn at ({x:.3}, {y:.3}), {closest:.3} m from anywhere it was"
                );
            }
        }
        None => eprintln!("SKIPPED: the live page's screenshot (no chromium; .ci/run installs it)"),
    }

    // The report: verdict first, legend, labelled axes, time series, tree, histograms.
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let at = |s: &str| html.find(s).unwrap_or_else(|| panic!("report lacks {s:?}"));
    assert!(at("Verdict: passed") < at("Arena, plan and tracks"));
    for s in [
        "robot 0",
        "robot 3",
        "x (cm)",
        "y (cm)",
        "plan time (s)",
        "error (cm)",
        "speed (cm/s)",
        "gap (× L(t)/N)",
        "even spacing",
        "search tree",
        "end to end (capture -> wire)",
    ] {
        at(s);
    }
    assert!(
        !html.contains("http://")
            || html
                .matches("http://")
                .all(|_| html.contains("xmlns=\"http://www.w3.org/2000/svg\""))
    );
    assert!(dir.join("tree.json").exists(), "the planner wrote its tree");
    match chromium() {
        Some(c) => {
            let shot = screenshot(
                c,
                &format!("file://{}", dir.join("report.html").display()),
                (1000, 4000),
                &dir,
            );
            for id in 0..4u32 {
                let n = pixels_of(&shot, view::palette::rgb(id), (0, 0, shot.0, shot.1)).len();
                assert!(
                    n > 500,
                    "robot {id}'s colour: {n} pixels in the rendered report"
                );
            }
        }
        None => eprintln!("SKIPPED: the report's rendering (no chromium)"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The page's own script, run in Node with a stand-in canvas and WebSocket
/// (`tests/live/page_check.js`): it follows the run — the plan time from the robots' figures,
/// a robot gone after its lifetime when nothing more comes, "the run ended" on close 1001.
#[test]
fn the_page_script_follows_the_run() {
    let node = Command::new("node")
        .arg(workspace().join("tests/live/page_check.js"))
        .arg(workspace().join("view/src/page.html"))
        .output();
    match node {
        Ok(out) => assert!(
            out.status.success() && String::from_utf8_lossy(&out.stdout).contains("page ok"),
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
        Err(_) => eprintln!("SKIPPED: the page's script (no node)"),
    }
}
