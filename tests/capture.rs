//! `camera_bridge capture` as a process: frames rendered by `lab arena --camera render` over
//! shared memory, or read from a video file, become robot poses on the bus — the floor
//! calibrated from its floor tags, bad frames counted and dropped — and a camera that
//! disappears is reported, its robots published as not visible, the process ending with 1.
//! With the camera's lens (`--lens`), tags above the floor and a distorting lens are placed on
//! truth; without it, tags are placed as if on the floor.

use bus::{Bus, PoseFrame, Topic};
use e2e::{bin, scratch, start_until, terminate};
use sim::render::{Body, Renderer};
use sim::rendered_camera::{RenderArgs, default_floor_tags};
use std::process::Command;
use std::time::{Duration, Instant};

const FLOOR: [f64; 4] = [0.0, 0.0, 1.5, 1.25];
const ROBOTS: [[f64; 3]; 2] = [[0.4, 0.4, 0.3], [1.1, 0.8, 2.0]];

fn namespace(test: &str) -> String {
    format!("cap-{test}-{}", std::process::id())
}

/// The frames on the bus until `done` says so (or 30 s pass).
fn watch(
    sub: &bus::Subscriber<PoseFrame>,
    mut done: impl FnMut(&PoseFrame) -> bool,
) -> Vec<PoseFrame> {
    let mut out = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) {
        let mut got = Vec::new();
        sub.all(&mut got).unwrap();
        for f in got {
            let stop = done(&f);
            out.push(f);
            if stop {
                return out;
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("no such frame in 30 s; got {} frames", out.len());
}

fn assert_on_truth(f: &PoseFrame) {
    for (id, p) in ROBOTS.iter().enumerate() {
        let r = f.visible(id as u32).expect("robot visible");
        let e = (r.x - p[0]).hypot(r.y - p[1]);
        let h = (r.theta - p[2]).abs();
        assert!(
            e < 0.002 && h < 1f64.to_radians(),
            "robot {id}: {e} m, {h} rad off"
        );
        assert!(r.quality > 0.5, "{r:?}");
    }
}

#[test]
fn rendered_frames_become_poses_and_a_vanished_camera_holds_the_robots() {
    let dir = scratch("capture-shm");
    let ns = namespace("shm");
    // Built before the bus is joined: iceoryx2 narrows the process's umask, and cargo would
    // then write binaries nobody may execute.
    let (lab_bin, bridge_bin) = (bin("lab"), bin("camera_bridge"));
    let bus = Bus::new(&ns, "test").unwrap();
    let sub = bus.subscriber::<PoseFrame>(Topic::Poses).unwrap();
    let tags = default_floor_tags(FLOOR, RenderArgs::default_values().floor_tag_size);
    // The lens of the camera `lab arena` renders (its robots' tags 5 cm up), as a lens
    // calibration would find it.
    let mut render = RenderArgs::default_values();
    render.resolution = "800x600".into();
    let lens = dir.join("lens.toml");
    render
        .scene(FLOOR, 0)
        .unwrap()
        .lens
        .intrinsics()
        .save(&lens, "test")
        .unwrap();
    let robots: Vec<String> = ROBOTS
        .iter()
        .map(|p| format!("{},{},{}", p[0], p[1], p[2]))
        .collect();
    let mut bridge = Command::new(bridge_bin);
    bridge.args([
        "capture",
        "--shm",
        "--floor-tags",
        &tags,
        "--markers",
        "0=0,1=1",
        "--arena",
        "0,0,1.5,1.25",
        "--decimate",
        "1",
        "--lens",
        lens.to_str().unwrap(),
        "--namespace",
        &ns,
    ]);
    let (mut bridge, _) = start_until(bridge, "status");
    let arena = Command::new(lab_bin)
        .args([
            "arena",
            "--robots",
            &robots.join(";"),
            "--camera",
            "render",
            "--namespace",
            &ns,
            "--resolution",
            "800x600",
            "--rate",
            "10",
            "--log-dir",
            dir.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Calibrated from the floor tags, then both robots where they are.
    let frames = watch(&sub, |f| f.visible(0).is_some() && f.visible(1).is_some());
    let last = frames.last().unwrap();
    assert_on_truth(last);
    assert_eq!(last.stamp_source(), Ok(bus::StampSource::Camera));
    // The camera goes away: reported, robots published as not visible, exit status 1.
    terminate(arena);
    let gone = watch(&sub, |f| {
        f.count == 2 && f.poses().iter().all(|p| p.visible == 0)
    });
    assert!(gone.last().unwrap().sequence > last.sequence);
    let start = Instant::now();
    let status = loop {
        if let Some(s) = bridge.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the bridge kept running"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(status.code(), Some(1));
    drop((sub, bus));
    let _ = bus::ports::remove_namespace(&ns);
}

#[test]
fn a_video_file_replays_through_detection_and_bad_frames_are_dropped() {
    let dir = scratch("capture-video");
    let ns = namespace("video");
    let bridge_bin = bin("camera_bridge");
    let bus = Bus::new(&ns, "test").unwrap();
    let sub = bus.subscriber::<PoseFrame>(Topic::Poses).unwrap();
    // Tags on the floor: the homography alone places them.
    let lens = sim::lens::Lens::framing(800, 600, FLOOR, 2.0, 0.0, 0.0, 0.03);
    let (mut renderer, bodies) = still_robots(lens, 0.0);
    let mut pixels = vec![0u8; 800 * 600];
    let mut file = Vec::new();
    let pgm = |w: usize, h: usize, px: &[u8]| {
        [format!("P5\n{w} {h}\n255\n").into_bytes(), px.to_vec()].concat()
    };
    for k in 0..8 {
        renderer.render(&bodies, &mut pixels);
        file.extend(pgm(800, 600, &pixels));
        if k == 6 {
            // A frame of the wrong size in the middle.
            file.extend(pgm(400, 300, &pixels[..400 * 300]));
        }
    }
    // And one cut short at the end.
    file.extend(pgm(800, 600, &pixels[..1000]));
    let path = dir.join("lab.pgm");
    std::fs::write(&path, &file).unwrap();
    let tags = default_floor_tags(FLOOR, RenderArgs::default_values().floor_tag_size);
    let bridge = Command::new(bridge_bin)
        .args([
            "capture",
            "--video",
            path.to_str().unwrap(),
            "--fps",
            "5",
            "--floor-tags",
            &tags,
            "--markers",
            "0=0,1=1",
            "--decimate",
            "1",
            "--tag-height",
            "0",
            "--namespace",
            &ns,
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The first five frames calibrate the floor (robots not visible yet); the wrong-size one is
    // number 8, the last good one 9.
    let frames = watch(&sub, |f| f.sequence >= 9);
    assert!(
        frames
            .iter()
            .any(|f| f.count == 2 && f.visible(0).is_none())
    );
    assert_on_truth(frames.last().unwrap());
    let out = bridge.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("is 400×300, the stream 800×600") && log.contains("truncated"),
        "{log}"
    );
    assert!(log.contains("floor calibrated from 6 tags"), "{log}");
    let last = log.lines().rev().find(|l| l.contains("status ")).unwrap();
    assert!(
        last.contains("bad_images=2") && last.contains("images=8"),
        "{last}"
    );
    drop((sub, bus));
    let _ = bus::ports::remove_namespace(&ns);
}

/// The two robots standing still, their tags `height` up, and a renderer of them through `lens`.
fn still_robots(lens: sim::lens::Lens, height: f64) -> (Renderer, Vec<Body>) {
    let mut scene = RenderArgs::default_values().scene(FLOOR, 5).unwrap();
    scene.lens = lens;
    scene.tag_height = height;
    let bodies = ROBOTS
        .iter()
        .enumerate()
        .map(|(k, p)| Body {
            tag: k as u32,
            pose: *p,
            v: 0.0,
            omega: 0.0,
        })
        .collect();
    (Renderer::new(scene).unwrap(), bodies)
}

/// Renders `frames` frames of the two robots at 800×600 as a PGM stream in `dir`, their tags
/// `height` up, through `lens`.
fn video_through(
    dir: &std::path::Path,
    frames: usize,
    lens: sim::lens::Lens,
    height: f64,
) -> std::path::PathBuf {
    let (mut renderer, bodies) = still_robots(lens, height);
    let mut pixels = vec![0u8; 800 * 600];
    let mut file = Vec::new();
    for _ in 0..frames {
        renderer.render(&bodies, &mut pixels);
        file.extend(b"P5\n800 600\n255\n");
        file.extend(&pixels);
    }
    let path = dir.join("lab.pgm");
    std::fs::write(&path, &file).unwrap();
    path
}

/// Renders `frames` frames of the two robots, their tags on the floor, straight down.
fn video(dir: &std::path::Path, frames: usize) -> std::path::PathBuf {
    let lens = sim::lens::Lens::framing(800, 600, FLOOR, 2.0, 0.0, 0.0, 0.03);
    video_through(dir, frames, lens, 0.0)
}

/// `camera_bridge capture` on `path` with the floor tags `tags`: its poses and its log.
fn capture(test: &str, path: &std::path::Path, tags: &str) -> (Vec<PoseFrame>, String, bool) {
    capture_with(
        test,
        path,
        tags,
        &["--markers", "0=0,1=1", "--tag-height", "0"],
    )
}

/// The same with other flags.
fn capture_with(
    test: &str,
    path: &std::path::Path,
    tags: &str,
    flags: &[&str],
) -> (Vec<PoseFrame>, String, bool) {
    let ns = namespace(test);
    let bridge_bin = bin("camera_bridge");
    let bus = Bus::new(&ns, "test").unwrap();
    let sub = bus.subscriber::<PoseFrame>(Topic::Poses).unwrap();
    let mut child = Command::new(bridge_bin)
        .args(["capture", "--video", path.to_str().unwrap(), "--fps", "10"])
        .args(["--floor-tags", tags, "--decimate", "1"])
        .args(flags)
        .args(["--namespace", &ns])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Read while it runs: what a subscriber has not taken goes with the publisher.
    let mut frames = Vec::new();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() && start.elapsed() < Duration::from_secs(30) {
        sub.all(&mut frames).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    sub.all(&mut frames).unwrap();
    let out = child.wait_with_output().unwrap();
    drop((sub, bus));
    let _ = bus::ports::remove_namespace(&ns);
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    (frames, log, out.status.success())
}

/// Floor tags listed wrong: one off across its edge is named and left out (the robots still on
/// truth), two swapped are refused with no robot placed, millimetres are refused at the start.
#[test]
fn wrong_floor_tag_lists_are_named_and_never_place_robots_wrongly() {
    let dir = scratch("capture-wrong-floor");
    let path = video(&dir, 12);
    let tags = default_floor_tags(FLOOR, RenderArgs::default_values().floor_tag_size);
    let item = |id: u32| {
        tags.split(';')
            .find(|t| t.starts_with(&format!("{id}=")))
            .unwrap()
            .to_string()
    };
    // Tag 105 listed 5 cm inwards of where it lies.
    let (x, y) = item(105)[4..]
        .split_once(',')
        .map(|(x, y)| (x.to_string(), y.to_string()))
        .unwrap();
    let off = tags.replace(
        &item(105),
        &format!("105={},{y}", x.parse::<f64>().unwrap() - 0.05),
    );
    let (frames, log, ok) = capture("wrong", &path, &off);
    assert!(ok, "{log}");
    assert!(
        log.contains("floor tag 105 does not fit the others"),
        "{log}"
    );
    assert_on_truth(frames.last().expect("frames"));
    // Tags 100 and 103 (the ends of one edge) swapped.
    let swapped = tags
        .replace(&item(100), "X")
        .replace(&item(103), &item(100).replacen("100=", "103=", 1))
        .replace("X", &item(103).replacen("103=", "100=", 1));
    let (frames, log, _) = capture("swapped", &path, &swapped);
    assert!(log.contains("floor calibration refused"), "{log}");
    assert!(
        !frames.is_empty()
            && frames
                .iter()
                .all(|f| f.poses().iter().all(|p| p.visible == 0))
    );
    // Millimetres.
    let mm = "100=50,50;101=1450,50;102=1450,1200;103=50,1200";
    let (_, log, ok) = capture("mm", &path, mm);
    assert!(!ok && log.contains("millimetres"), "{log}");
}

/// A file in which not one frame decodes is a failed capture, said so, with no pose published.
#[test]
fn a_video_with_no_decodable_frame_exits_non_zero() {
    let dir = scratch("capture-garbage");
    let path = dir.join("garbage.pgm");
    std::fs::write(&path, b"P5\n800 600\n255\nshort").unwrap();
    let (frames, log, ok) = capture(
        "garbage",
        &path,
        &default_floor_tags(FLOOR, RenderArgs::default_values().floor_tag_size),
    );
    assert!(!ok, "{log}");
    assert!(log.contains("not one frame could be decoded"), "{log}");
    assert!(
        frames
            .iter()
            .all(|f| f.poses().iter().all(|p| p.visible == 0))
    );
}

/// Tags above the floor through a distorting, tilted lens: with `--lens` every pose is on truth
/// (each tag at the height --markers gives it), without it the floor homography puts them
/// centimetres off and says so; a frame of another size than the lens's is refused.
#[test]
fn with_the_lens_tags_above_the_floor_land_on_truth() {
    let dir = scratch("capture-height");
    let camera = sim::lens::Lens::framing(800, 600, FLOOR, 2.0, 0.2, -0.05, 0.03);
    let lens = dir.join("lens.toml");
    camera.intrinsics().save(&lens, "test").unwrap();
    let tags = default_floor_tags(FLOOR, RenderArgs::default_values().floor_tag_size);
    for height in [0.03, 0.08] {
        let path = video_through(&dir, 10, camera, height);
        let markers = format!("0=0@{height},1=1@{height}");
        let flags = [
            "--markers",
            &markers,
            "--tag-height",
            "0.5",
            "--lens",
            lens.to_str().unwrap(),
        ];
        let (frames, log, ok) = capture_with("height", &path, &tags, &flags);
        assert!(ok, "{log}");
        assert!(log.contains("the camera's optical centre is 2.0"), "{log}");
        let last = frames.last().expect("frames");
        for (id, p) in ROBOTS.iter().enumerate() {
            let r = last.visible(id as u32).expect("robot visible");
            let e = (r.x - p[0]).hypot(r.y - p[1]);
            assert!(
                e < 0.001,
                "height {height}: robot {id} {:.2} mm off",
                e * 1e3
            );
            assert!((r.theta - p[2]).abs() < 1f64.to_radians());
        }
        // Without the lens: as if on the floor, warned of.
        let (frames, log, ok) = capture_with("flat", &path, &tags, &["--markers", "0=0,1=1"]);
        assert!(ok && log.contains("warning: no --lens"), "{log}");
        let last = frames.last().expect("frames");
        let worst = ROBOTS
            .iter()
            .enumerate()
            .map(|(id, p)| {
                let r = last.visible(id as u32).expect("robot visible");
                (r.x - p[0]).hypot(r.y - p[1])
            })
            .fold(0.0, f64::max);
        assert!(worst > 0.005, "height {height}: flat only {worst} m off");
    }
    // A lens calibrated at another resolution.
    let other = sim::lens::Lens::framing(640, 480, FLOOR, 2.0, 0.0, 0.0, 0.03);
    other.intrinsics().save(&lens, "test").unwrap();
    let path = video(&dir, 3);
    let (frames, log, ok) = capture_with("size", &path, &tags, &["--lens", lens.to_str().unwrap()]);
    assert!(
        !ok && log.contains("the lens was calibrated at 640×480"),
        "{log}"
    );
    assert!(
        frames
            .iter()
            .all(|f| f.poses().iter().all(|p| p.visible == 0))
    );
}

/// The printed tags read back as printed: every id of the sheet, each upright tag's front edge
/// up the page; a board's tags sit where `calibrate-lens` expects them (a homography from their
/// detected corners to the board's own coordinates fits them within 0.3 mm, the raster's half pixel).
#[test]
fn printed_tags_decode_with_their_ids_headings_and_board_places() {
    let dir = scratch("tag-sheet");
    let bridge_bin = bin("camera_bridge");
    let sheet = |args: &[&str], name: &str, px_per_mm: f64| {
        let out = dir.join(name);
        let status = Command::new(&bridge_bin)
            .args(["tags", "--size", "0.03", "--out", out.to_str().unwrap()])
            .args(args)
            .output()
            .unwrap();
        assert!(status.status.success(), "{status:?}");
        raster(&std::fs::read_to_string(out).unwrap(), px_per_mm)
    };
    let mut detector =
        camera_bridge::tags::Detector::new(camera_bridge::tags::Family::Tag36h11, 1, 1).unwrap();
    // At 2 px/mm the tags are 75 px, at 6 px/mm 225 px wide: large tags far from the image's
    // origin are found too (the detector's line fits are taken about each tag's centre).
    let mut seen = Vec::new();
    for px_per_mm in [2.0, 4.0, 6.0] {
        let frame = sheet(&["--ids", "0-3,100-105"], "tags.svg", px_per_mm);
        seen = detector.detect(&frame).unwrap();
        seen.sort_by_key(|s| s.id);
        let ids: Vec<u32> = seen.iter().map(|s| s.id).collect();
        assert_eq!(
            ids,
            [0, 1, 2, 3, 100, 101, 102, 103, 104, 105],
            "{px_per_mm} px/mm"
        );
    }
    for s in &seen {
        let c = s.corners;
        let front = [
            c[0][0] + c[1][0] - c[2][0] - c[3][0],
            c[0][1] + c[1][1] - c[2][1] - c[3][1],
        ];
        // Up the page is −v in the image.
        assert!(
            front[1] < 0.0 && front[0].abs() < 0.01 * front[1].abs(),
            "tag {}: front {front:?}",
            s.id
        );
    }
    let frame = sheet(
        &["--ids", "0-11", "--board", "4x3", "--pitch", "0.045"],
        "board.svg",
        2.0,
    );
    let board = camera_bridge::tag_sheet::Board::new(
        camera_bridge::tags::Family::Tag36h11,
        "4x3",
        (0..12).collect(),
        0.03,
        0.045,
    )
    .unwrap();
    let seen = detector.detect(&frame).unwrap();
    assert_eq!(seen.len(), 12);
    let pts: Vec<camera_bridge::homography::Correspondence> = seen
        .iter()
        .flat_map(|s| {
            let b = board.corners(s.id).unwrap();
            (0..4).map(move |k| camera_bridge::homography::Correspondence {
                image: nalgebra::Vector2::new(s.corners[k][0], s.corners[k][1]),
                floor: nalgebra::Vector2::new(b[k][0], b[k][1]),
            })
        })
        .collect();
    let h = camera_bridge::homography::Homography::fit(&pts).unwrap();
    let worst = h.residuals(&pts).into_iter().fold(0.0, f64::max);
    assert!(worst < 3e-4, "{worst} m");
}

/// The black rectangles of a tag sheet, drawn at `px_per_mm`.
fn raster(svg: &str, px_per_mm: f64) -> camera_bridge::gray::GrayFrame {
    let attr = |line: &str, name: &str| -> f64 {
        let at = line.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        line[at..].split('"').next().unwrap().parse().unwrap()
    };
    let first = svg.lines().next().unwrap();
    let view: Vec<f64> = first
        .split("viewBox=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .split(' ')
        .map(|x| x.parse().unwrap())
        .collect();
    let (w, h) = (
        (view[2] * px_per_mm) as usize,
        (view[3] * px_per_mm) as usize,
    );
    let mut pixels = vec![235u8; w * h];
    for line in svg
        .lines()
        .filter(|l| l.starts_with("<rect") && l.contains("#000"))
    {
        let (x, y) = (attr(line, "x"), attr(line, "y"));
        let (rw, rh) = (attr(line, "width"), attr(line, "height"));
        let span =
            |a: f64, b: f64| (a * px_per_mm).round() as usize..(b * px_per_mm).round() as usize;
        for v in span(y, y + rh) {
            for u in span(x, x + rw) {
                if u < w && v < h {
                    pixels[v * w + u] = 20;
                }
            }
        }
    }
    camera_bridge::gray::GrayFrame {
        sequence: 1,
        capture_ns: 1,
        width: w,
        height: h,
        pixels,
    }
}

/// A lab's whole camera set-up: frames of a printed board from several places calibrate the
/// lens (`calibrate-lens` finds the rendered camera's within a pixel over the whole image),
/// and with that lens file `capture` places tags 5 cm up on truth; views that cannot say what
/// the lens is are refused and no file is written.
#[test]
fn a_lens_calibrated_from_board_views_places_tags_above_the_floor_on_truth() {
    let dir = scratch("calibrate-lens");
    let (w, h, focal, k1) = (800, 600, 700.0, -0.08);
    let board_ids = "0-23";
    let (size, pitch) = (0.03, 0.04);
    let board = camera_bridge::tag_sheet::Board::new(
        camera_bridge::tags::Family::Tag36h11,
        "6x4",
        (0..24).collect(),
        size,
        pitch,
    )
    .unwrap();
    let middle = [2.5 * pitch, 1.5 * pitch, 0.0];
    let render_view = |eye: [f64; 3], target: [f64; 3], roll: f64, name: &str| {
        let mut scene = RenderArgs::default_values().scene(FLOOR, 1).unwrap();
        scene.lens = sim::lens::Lens::looking_at(w, h, focal, k1, eye, target, roll);
        scene.floor_tags = (0..24u32)
            .map(|id| {
                let c = board.corners(id).unwrap();
                (
                    id,
                    [(c[0][0] + c[2][0]) / 2.0, (c[0][1] + c[2][1]) / 2.0],
                    size,
                    std::f64::consts::FRAC_PI_2,
                )
            })
            .collect();
        let mut renderer = Renderer::new(scene).unwrap();
        let mut pixels = vec![0u8; w * h];
        renderer.render(&[], &mut pixels);
        let path = dir.join(name);
        std::fs::write(
            &path,
            [format!("P5\n{w} {h}\n255\n").into_bytes(), pixels].concat(),
        )
        .unwrap();
        path
    };
    // Twelve views: tilted 25–40° from every side, at 0.3–0.4 m, the board in different parts
    // of the image.
    let mut tilted = Vec::new();
    for i in 0..12 {
        let a = i as f64 / 12.0 * std::f64::consts::TAU;
        let tilt = (25.0 + 15.0 * (i % 2) as f64).to_radians();
        let d = 0.3 + 0.1 * ((i / 2) % 2) as f64;
        let eye = [
            middle[0] + d * tilt.sin() * a.cos(),
            middle[1] + d * tilt.sin() * a.sin(),
            d * tilt.cos(),
        ];
        let off = 0.05;
        let target = [
            middle[0] + off * (2.0 * a).cos(),
            middle[1] + off * (3.0 * a).sin(),
            0.0,
        ];
        tilted.push(render_view(
            eye,
            target,
            0.4 * a.sin(),
            &format!("tilted-{i}.pgm"),
        ));
    }
    let lens_file = dir.join("lens.toml");
    let calibrate = |frames: &[std::path::PathBuf]| {
        let _ = std::fs::remove_file(&lens_file);
        Command::new(bin("camera_bridge"))
            .args(["calibrate-lens", "--ids", board_ids, "--size", "0.03"])
            .args(["--board", "6x4", "--pitch", "0.04"])
            .args(["--out", lens_file.to_str().unwrap()])
            .args(frames)
            .output()
            .unwrap()
    };
    let out = calibrate(&tilted);
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{said}");
    let got = camera_bridge::lens::Lens::load(&lens_file).unwrap();
    let truth =
        sim::lens::Lens::looking_at(w, h, focal, k1, [0.0; 3], [0.0, 0.0, -1.0], 0.0).intrinsics();
    for (u, v) in [
        (5.0, 5.0),
        (795.0, 595.0),
        (400.0, 300.0),
        (50.0, 550.0),
        (700.0, 80.0),
    ] {
        let (a, b) = (truth.undistort([u, v]), got.undistort([u, v]));
        let e = (a[0] - b[0]).hypot(a[1] - b[1]) * focal;
        assert!(e < 1.0, "({u}, {v}): {e:.2} px off; {got:?}; {said}");
    }
    // The lens at work: robot tags 5 cm up, seen from 2 m through it.
    let camera = sim::lens::Lens::new(w, h, focal, 2.0, 0.15, k1, [0.75, 0.625]);
    let video = video_through(&dir, 8, camera, 0.05);
    let flags = [
        "--markers",
        "0=0,1=1",
        "--lens",
        lens_file.to_str().unwrap(),
    ];
    let (frames, log, ok) = capture_with(
        "calibrated",
        &video,
        &default_floor_tags(FLOOR, RenderArgs::default_values().floor_tag_size),
        &flags,
    );
    assert!(ok, "{log}");
    let last = frames.last().expect("frames");
    for (id, p) in ROBOTS.iter().enumerate() {
        let r = last.visible(id as u32).expect("robot visible");
        let e = (r.x - p[0]).hypot(r.y - p[1]);
        assert!(e < 0.001, "robot {id} {:.2} mm off", e * 1e3);
    }
    // Face-on views only: refused, nothing written.
    let face_on: Vec<_> = (0..4)
        .map(|i| {
            let x = middle[0] + 0.03 * i as f64;
            render_view(
                [x, middle[1], 0.35],
                [x, middle[1], 0.0],
                0.5 * i as f64,
                &format!("face-{i}.pgm"),
            )
        })
        .collect();
    let out = calibrate(&face_on);
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && said.contains("tilt"), "{said}");
    assert!(!lens_file.exists());
}
