//! `camera_bridge`: robot poses on the bus from an overhead camera (see the library).

use anyhow::{Context as _, Result};
use bus::rt::Realtime;
use bus::{Bus, PoseFrame, Topic};
use camera_bridge::auth::Key;
use camera_bridge::bridge::{self, Bridge};
use camera_bridge::calibration::{self, Calibration};
use camera_bridge::capture::Capture;
use camera_bridge::capture_loop::{self, Ending};
use camera_bridge::floor_map::DEFAULT_TAG_HEIGHT;
use camera_bridge::floor_tags::{self, FloorTags};
use camera_bridge::frame_source::{FrameSource, Poll};
use camera_bridge::gray::GrayFrame;
use camera_bridge::jump::MotionArgs;
use camera_bridge::lens::Lens;
use camera_bridge::lens_calibration;
use camera_bridge::pixel_format::PixelFormat;
use camera_bridge::tag_sheet::{self, Board};
use camera_bridge::tags::{Detector, Family};
use camera_bridge::udp::TrustArgs;
use camera_bridge::video_file::VideoFile;
use camera_bridge::{markers, shm_images, v4l2, video_file};
use clap::{Args, Parser, Subcommand};
use std::io::Write as _;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "camera_bridge",
    version,
    about = "Publishes robot poses from an overhead camera: its own tag detection on a V4L2 camera, a video file or the simulated lab's images, or an external detector's UDP datagrams (Perimeter)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Receive detection datagrams (JSON or compact, see docs/camera.md "Detection datagrams") and
    /// publish one PoseFrame per datagram.
    ///
    /// Only allowed sources are heard (--allow-from), and with --key-file only signed datagrams.
    /// Frame order is kept per source and session, so a restarted detector or a stray frame
    /// number never locks out the genuine stream; a pose farther than the robot can have moved
    /// is held until the next frames confirm it. Whatever is dropped is counted and logged,
    /// never fatal.
    Run {
        /// UDP address to listen on, e.g. 127.0.0.1:5600 (port 0 picks one and prints it).
        #[arg(long)]
        listen: String,
        /// Marker to robot map, e.g. 17=0,18=1 (default: marker id = robot id). With a map, robots
        /// missing from a frame are published as not visible.
        #[arg(long, default_value = "")]
        markers: String,
        /// Floor calibration (from `calibrate`) for pixel detections.
        #[arg(long)]
        calibration: Option<PathBuf>,
        /// The detector's camera lens (see docs/camera.md): pixel detections are undistorted,
        /// and with a calibration fitted through the same lens (`calibrate --lens`) each robot
        /// tag is placed at its own height. Needs --calibration.
        #[arg(long, requires = "calibration")]
        lens: Option<PathBuf>,
        /// Height of the robot tags above the floor (m; default: on an e-puck's top), for pixel
        /// detections through a --lens; a tag's own height goes in --markers
        /// (MARKER=ROBOT@HEIGHT). Without a lens, tags are placed as if they lay on the floor.
        #[arg(long, default_value_t = DEFAULT_TAG_HEIGHT, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
        tag_height: f64,
        /// Arena bounds x0,y0,x1,y1 (m): poses outside are dropped and counted.
        #[arg(long)]
        arena: Option<String>,
        /// Frames whose detector capture stamp is older than this (s) are dropped and counted,
        /// never restamped. Keep it above the trackers' and driver's 0.3 s pose-age checks: they
        /// hold robots on late poses, the bridge drops what nobody could use.
        #[arg(long, default_value_t = camera_bridge::bridge::DEFAULT_MAX_STAMP_AGE)]
        max_stamp_age: f64,
        #[command(flatten)]
        trust: TrustArgs,
        #[command(flatten)]
        motion: MotionArgs,
        /// Bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        #[command(flatten)]
        output: Output,
        #[command(flatten)]
        realtime: Realtime,
    },
    /// Publish the pose frames of a recording (MCAP, from `lab run` or `lab record`) on the live
    /// channel, on absolute deadlines, with capture stamps shifted to now.
    Replay {
        /// The recording.
        file: PathBuf,
        /// Speed factor (2 = twice as fast).
        #[arg(long, default_value_t = 1.0, value_parser = bus::args::positive, allow_negative_numbers = true)]
        rate: f64,
        /// Start over at the end (sequence numbers keep increasing).
        #[arg(long = "loop")]
        repeat: bool,
        /// Skip this many seconds at the start of the recording.
        #[arg(long, default_value_t = 0.0, value_parser = bus::args::seconds, allow_negative_numbers = true)]
        start_offset: f64,
        /// Seconds to wait before the first frame, so subscribers can connect.
        #[arg(long, default_value_t = 1.0, value_parser = bus::args::seconds, allow_negative_numbers = true)]
        lead: f64,
        /// Bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        #[command(flatten)]
        realtime: Realtime,
    },
    /// See: grab frames, detect fiducial tags, calibrate the floor from floor tags, and publish
    /// one PoseFrame per frame (see docs/camera.md).
    ///
    /// Exactly one source: --device (a V4L2 camera), --video (a Y4M or PGM file) or --shm (the
    /// bus's image channel, e.g. `lab arena --camera render`). The floor comes from --floor-tags
    /// (calibrated from live frames, re-checked on every frame) or --calibration. Bad frames are
    /// counted and dropped; when the camera is gone every robot is published as not visible and
    /// the process exits with status 1.
    Capture(CaptureArgs),
    /// Fit the image → floor homography from measured points and write a calibration file.
    ///
    /// The points file has one correspondence per line, `u, v, x, y` (pixels, metres); at least
    /// 4, not collinear. Prints the reprojection error of every point and the RMS.
    Calibrate {
        /// Points file (CSV).
        #[arg(long)]
        points: PathBuf,
        /// Calibration file to write (TOML).
        #[arg(long)]
        out: PathBuf,
        /// The camera's lens (from `calibrate-lens`): the points' pixels are undistorted
        /// before the fit, and `run --lens` with the same lens then places tags at their height.
        #[arg(long)]
        lens: Option<PathBuf>,
    },
    /// Calibrate the camera's lens (intrinsics and distortion) from frames of a printed board of
    /// tags (`tags --board`), and write the lens file `capture --lens` reads.
    ///
    /// Show the board flat, tilted 20–45° in different directions, near and far, filling the
    /// image's corners, in 10–20 frames (Y4M or PGM files, any number of frames each). Views
    /// with fewer than 4 of the board's tags are skipped. Refused, with the reason, when the
    /// reprojection error exceeds --max-error or the views do not determine the lens.
    CalibrateLens(CalibrateLensArgs),
    /// Merge several cameras' pose frames (each camera's bridge run with --camera N, on this
    /// host or carried from another by perimeter_bridge) into one frame on `poses`.
    ///
    /// A merged frame lists every robot some camera sees, stamped with the oldest capture it
    /// takes a pose from; it is published once every live camera has a new frame, or --wait-ms
    /// after the first. A robot keeps its camera while that camera sees it (no flipping between
    /// calibrations where fields overlap). Cameras that disagree on a robot by more than
    /// --disagree-m are said and counted; a camera silent for --silent-ms is no longer waited
    /// for, and its robots are not visible (their trackers hold them).
    Merge {
        /// Camera numbers, e.g. 0,1 (their frames on NS/cameras/N/poses).
        #[arg(long)]
        cameras: String,
        /// After a camera's new frame, wait at most this long for the others' (ms).
        #[arg(long, default_value_t = 20)]
        wait_ms: u64,
        /// A camera's frame older than the newest by more than this contributes nothing (ms).
        #[arg(long, default_value_t = 100)]
        max_skew_ms: u64,
        /// A camera not heard for this long is not waited for (ms).
        #[arg(long, default_value_t = 300)]
        silent_ms: u64,
        /// Two cameras' poses of a robot farther apart than this disagree (m).
        #[arg(long, default_value_t = 0.03, value_parser = bus::args::positive, allow_negative_numbers = true)]
        disagree_m: f64,
        /// Bus namespace.
        #[arg(long, default_value = "perimeter")]
        namespace: String,
        #[command(flatten)]
        realtime: Realtime,
    },
    /// Write printable tags: an SVG sheet at true size (mm), each tag upright with its top edge
    /// (the robot's front) marked, its id and size, and a 100 mm scale bar; or, with --board, a
    /// calibration board for `calibrate-lens`.
    Tags(TagsArgs),
}

/// Where a camera's pose frames go.
#[derive(Args, Clone, Copy)]
struct Output {
    /// Publish as camera N of several (NS/cameras/N/poses, for `camera_bridge merge`) instead
    /// of on NS/poses.
    #[arg(long, value_parser = clap::value_parser!(u32).range(0..=bus::MAX_CAMERA as i64))]
    camera: Option<u32>,
}

impl Output {
    fn topic(self) -> Topic {
        self.camera.map_or(Topic::Poses, Topic::CameraPoses)
    }
}

/// The board of tags, as `tags --board` prints it and `calibrate-lens` sees it.
#[derive(Args)]
struct BoardArgs {
    /// Tag ids, e.g. 0-3,100-105 (a board's in rows from its top-left).
    #[arg(long)]
    ids: String,
    /// Side of each tag's black square (m).
    #[arg(long, value_parser = bus::args::positive, allow_negative_numbers = true)]
    size: f64,
    /// Tag family: tag36h11, tag25h9 or tag16h5.
    #[arg(long, default_value = "tag36h11")]
    family: String,
}

#[derive(Args)]
struct TagsArgs {
    #[command(flatten)]
    tags: BoardArgs,
    /// Lay the tags out as a calibration board of COLSxROWS (e.g. 6x4).
    #[arg(long, requires = "pitch")]
    board: Option<String>,
    /// With --board: centre-to-centre distance of neighbouring tags (m).
    #[arg(long, value_parser = bus::args::positive, allow_negative_numbers = true)]
    pitch: Option<f64>,
    /// SVG file to write.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct CalibrateLensArgs {
    /// Frames of the board: Y4M or PGM files.
    #[arg(required = true)]
    frames: Vec<PathBuf>,
    #[command(flatten)]
    tags: BoardArgs,
    /// The board's grid, COLSxROWS, as printed.
    #[arg(long)]
    board: String,
    /// Centre-to-centre distance of neighbouring tags (m), as measured on the print.
    #[arg(long, value_parser = bus::args::positive, allow_negative_numbers = true)]
    pitch: f64,
    /// Largest RMS reprojection error (px) of a lens that is written.
    #[arg(long, default_value_t = 1.0, value_parser = bus::args::positive, allow_negative_numbers = true)]
    max_error: f64,
    /// Lens file to write (TOML).
    #[arg(long)]
    out: PathBuf,
}

/// `camera_bridge capture`.
#[derive(Args)]
struct CaptureArgs {
    /// V4L2 camera device, e.g. /dev/video0.
    #[arg(long, conflicts_with_all = ["video", "shm"])]
    device: Option<String>,
    /// With --device: columns.
    #[arg(long, default_value_t = 1280)]
    width: u32,
    /// With --device: rows.
    #[arg(long, default_value_t = 720)]
    height: u32,
    /// With --device: pixel format grey, yuyv or mjpeg.
    #[arg(long, default_value = "yuyv")]
    format: String,
    /// With --device: frames per second asked of the camera; with --video: the file's rate
    /// when it gives none (PGM), or instead of its own.
    #[arg(long, value_parser = bus::args::positive, allow_negative_numbers = true)]
    fps: Option<f64>,
    /// Video file of recorded frames: YUV4MPEG2 (.y4m) or concatenated binary PGM images.
    #[arg(long, conflicts_with = "shm")]
    video: Option<PathBuf>,
    /// With --video: as fast as the detector goes, not at the file's rate.
    #[arg(long, requires = "video")]
    fast: bool,
    /// Images from the bus's image channel (shared memory), e.g. `lab arena --camera render`.
    #[arg(long)]
    shm: bool,
    /// With --shm: seconds without an image, once they have come, after which the camera is
    /// gone.
    #[arg(long, default_value_t = 1.0, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
    gone_after: f64,
    /// Fixed floor tags at known positions, TAG=X,Y[,SIZE[,HEADING]] in metres (and degrees):
    /// "100=0,0,0.06;101=1.5,0,0.06;102=1.5,1.25,0.06;103=0,1.25,0.06" (at least 4). With SIZE
    /// (the black square's side) the tag's corners join its centre in the fit; HEADING is where
    /// its printed top edge faces, degrees from +x (default 90: towards +y). The homography is
    /// fitted from live frames and re-checked.
    #[arg(long, conflicts_with = "calibration")]
    floor_tags: Option<String>,
    /// With --floor-tags: a floor tag this far (m) from its known position on 3 frames running
    /// means the camera moved (reported; robots are held until the floor is refitted).
    #[arg(long, default_value_t = floor_tags::DEFAULT_TOLERANCE, value_parser = bus::args::positive, allow_negative_numbers = true)]
    moved_tolerance: f64,
    /// With --floor-tags: a floor fit whose RMS reprojection error exceeds this (m) is refused,
    /// naming the tags that do not fit (with six or more in view, one that alone does not fit
    /// is ignored instead).
    #[arg(long, default_value_t = floor_tags::DEFAULT_MAX_ERROR, value_parser = bus::args::positive, allow_negative_numbers = true)]
    max_floor_error: f64,
    /// A fixed floor calibration (from `calibrate`) instead of floor tags.
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// The camera's lens (intrinsics and distortion, OpenCV's model; see docs/camera.md): frames
    /// are undistorted, and the floor fit says where the camera is, so each robot tag is placed
    /// at its own height. Needs --floor-tags.
    #[arg(long, requires = "floor_tags")]
    lens: Option<PathBuf>,
    /// Height of the robot tags above the floor (m; default: on an e-puck's top). A tag's own
    /// height goes in --markers (TAG=ROBOT@HEIGHT). Only a --lens can correct it: without one,
    /// tags are placed as if they lay on the floor.
    #[arg(long, default_value_t = DEFAULT_TAG_HEIGHT, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
    tag_height: f64,
    /// Tag family: tag36h11, tag25h9 or tag16h5.
    #[arg(long, default_value = "tag36h11")]
    family: String,
    /// Quad search on the image decimated by this factor (1 finds smaller tags; 2 is three to
    /// four times faster), or `auto`: from 1, to 2 while the smallest tag in view has bits of
    /// 3.5 px or more (back below 3 px), with a search at 1 every 150 frames for a tag too
    /// small for 2.
    #[arg(long, default_value = "auto", value_parser = parse_decimate)]
    decimate: Decimate,
    /// Detector threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Tags read with more corrected bits than this are left out (counted in doubtful_reads):
    /// a corrected bit means the tag was seen through a misfitted quad.
    #[arg(long, default_value_t = camera_bridge::capture::DEFAULT_MAX_CORRECTED_BITS, value_parser = clap::value_parser!(u8).range(0..=2))]
    max_corrected_bits: u8,
    /// Tag to robot map, e.g. 0=0,1=1@0.048 (default: tag id = robot id; floor tags are never
    /// robots; @HEIGHT: that tag's height above the floor, m). With a map, robots missing from
    /// a frame are published as not visible.
    #[arg(long, default_value = "")]
    markers: String,
    /// Arena bounds x0,y0,x1,y1 (m): poses outside are dropped and counted.
    #[arg(long)]
    arena: Option<String>,
    /// Frames whose capture stamp is older than this (s) when detection is done are dropped.
    #[arg(long, default_value_t = bridge::DEFAULT_MAX_STAMP_AGE, value_parser = bus::args::positive_seconds, allow_negative_numbers = true)]
    max_stamp_age: f64,
    // Not with --fast (frames off real time); see capture().
    #[command(flatten)]
    motion: MotionArgs,
    /// Bus namespace.
    #[arg(long, default_value = "perimeter")]
    namespace: String,
    #[command(flatten)]
    output: Output,
    #[command(flatten)]
    realtime: Realtime,
}

/// `camera_bridge run`'s settings.
struct RunArgs {
    listen: String,
    marker_map: String,
    calibration: Option<PathBuf>,
    lens: Option<PathBuf>,
    tag_height: f64,
    arena: Option<String>,
    max_stamp_age: f64,
    trust: TrustArgs,
    motion: MotionArgs,
    namespace: String,
    output: Output,
    rt: Realtime,
}

fn run(a: RunArgs) -> Result<()> {
    let RunArgs {
        listen,
        marker_map,
        calibration,
        lens,
        tag_height,
        arena,
        max_stamp_age,
        trust,
        motion,
        namespace,
        output,
        rt,
    } = a;
    if !(max_stamp_age.is_finite() && max_stamp_age > 0.0) {
        anyhow::bail!("--max-stamp-age must be a positive number of seconds");
    }
    let (map, heights) =
        markers::parse(&marker_map).map_err(|e| anyhow::anyhow!("--markers: {e}"))?;
    let lens = lens.as_deref().map(Lens::load).transpose()?;
    if calibration.is_some()
        && lens.is_none()
        && (tag_height > 0.0 || heights.iter().any(|(_, h)| *h > 0.0))
    {
        bus::say!(
            "camera_bridge: warning: no --lens, so the robot tags of pixel detections ({tag_height} m up) are placed as if they lay on the floor; give --lens with a calibration fitted through it, or --tag-height 0 for tags on the floor"
        );
    }
    let floor = match &calibration {
        Some(path) => Some(
            Calibration::load(path)?
                .floor_map(lens.as_ref())
                .with_context(|| format!("{}", path.display()))?,
        ),
        None => None,
    };
    let arena = arena
        .map(|a| bridge::parse_arena(&a))
        .transpose()
        .map_err(anyhow::Error::msg)?;
    let key = trust
        .key_file
        .as_deref()
        .map(Key::load)
        .transpose()
        .map_err(|e| anyhow::anyhow!("--key-file {e}"))?;
    let mut bridge = Bridge::new(map, None, arena)
        .with_max_stamp_age(max_stamp_age)
        .with_motion(motion)
        .with_tag_heights(tag_height, heights);
    if let Some(floor) = floor {
        bridge.set_calibration(floor);
    }
    if let Some(key) = key {
        bridge = bridge.with_key(key);
    }
    let bus = Bus::new(&namespace, "camera_bridge")?;
    camera_bridge::udp::run(bridge, &listen, trust.allow_from, &bus, output.topic(), &rt)
}

/// `--decimate`: follow the tags, or a fixed factor.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Decimate {
    Auto,
    Fixed(usize),
}

/// `--decimate`: `auto` or a factor from 1 to 4.
fn parse_decimate(text: &str) -> Result<Decimate, String> {
    if text == "auto" {
        return Ok(Decimate::Auto);
    }
    match text.parse::<usize>() {
        Ok(d) if (1..=4).contains(&d) => Ok(Decimate::Fixed(d)),
        _ => Err(format!("expected auto or 1 to 4, got `{text}`")),
    }
}

/// Exit status 1 when the camera is gone (the process that started us must know).
fn capture(a: CaptureArgs) -> Result<()> {
    let (map, heights) =
        markers::parse(&a.markers).map_err(|e| anyhow::anyhow!("--markers: {e}"))?;
    let lens = a.lens.as_deref().map(Lens::load).transpose()?;
    if lens.is_none() && (a.tag_height > 0.0 || heights.iter().any(|(_, h)| *h > 0.0)) {
        bus::say!(
            "camera_bridge: warning: no --lens, so robot tags ({} m up) are placed as if they lay on the floor: off by height / (camera height − height) × their distance from the point under the camera (2.5 cm for a 5 cm tag 1 m from it, 2 m below the camera); give --lens, or --tag-height 0 for tags on the floor",
            a.tag_height
        );
    }
    let arena = a
        .arena
        .as_deref()
        .map(bridge::parse_arena)
        .transpose()
        .map_err(anyhow::Error::msg)?;
    let family = Family::parse(&a.family).map_err(|e| anyhow::anyhow!("--family: {e}"))?;
    let floor = a
        .floor_tags
        .as_deref()
        .map(floor_tags::parse)
        .transpose()
        .map_err(|e| anyhow::anyhow!("--floor-tags: {e}"))?
        .map(|known| FloorTags::new(known, a.moved_tolerance, a.max_floor_error));
    let fixed = a
        .calibration
        .as_deref()
        .map(Calibration::load)
        .transpose()?;
    if floor.is_none() && fixed.is_none() {
        anyhow::bail!(
            "give --floor-tags or --calibration: robot tags cannot be placed on the floor without one"
        );
    }
    if a.threads == 0 {
        anyhow::bail!("--threads must be at least 1");
    }
    let fixed_decimation = match a.decimate {
        Decimate::Fixed(d) => d,
        Decimate::Auto => 1,
    };
    let detector = Detector::new(family, a.threads, fixed_decimation)
        .map_err(|e| anyhow::anyhow!("--decimate: {e}"))?;
    let mut bridge = Bridge::new(map, fixed.map(|c| c.homography), arena)
        .with_max_stamp_age(a.max_stamp_age)
        .with_tag_heights(a.tag_height, heights);
    // A video played as fast as the detector goes is not on real time: robots would seem to
    // move faster than they can, so there is no jump check then.
    if !a.fast {
        bridge = bridge.with_motion(a.motion);
    }
    let mut capture =
        Capture::new(detector, floor, bridge).with_max_corrected_bits(a.max_corrected_bits);
    if a.decimate == Decimate::Auto {
        capture = capture.with_auto_decimation();
    }
    if let Some(lens) = lens {
        capture = capture.with_lens(lens);
    }
    // A device or file is opened before joining the bus: a bad one leaves nothing behind.
    let opened: Option<Box<dyn FrameSource>> = match (&a.device, &a.video, a.shm) {
        (Some(device), None, false) => {
            let format =
                PixelFormat::parse(&a.format).map_err(|e| anyhow::anyhow!("--format: {e}"))?;
            let request = v4l2::Request {
                width: a.width,
                height: a.height,
                format,
                fps: a.fps.unwrap_or(30.0),
            };
            Some(Box::new(
                v4l2::Device::open(device, request).map_err(anyhow::Error::msg)?,
            ))
        }
        (None, Some(file), false) => Some(Box::new(
            video_file::VideoFile::open(file, a.fps, a.fast).map_err(anyhow::Error::msg)?,
        )),
        (None, None, true) => None,
        _ => anyhow::bail!("give one source: --device, --video or --shm"),
    };
    let bus = Bus::new(&a.namespace, "camera_bridge")?;
    let mut source: Box<dyn FrameSource> = match opened {
        Some(s) => s,
        None => Box::new(shm_images::ShmImages::new(
            bus.image_subscriber()?,
            a.gone_after,
        )),
    };
    let publisher = bus.publisher::<PoseFrame>(a.output.topic())?;
    a.realtime.setup("camera_bridge")?;
    // On the bus a closed stdout must not panic the bridge (the line is for whoever started it).
    let _ = writeln!(std::io::stdout(), "capturing {}", source.describe());
    let ending = capture_loop::run(
        source.as_mut(),
        &mut capture,
        || bus.node().wait(std::time::Duration::ZERO).is_ok(),
        |f| publisher.send(f).map(|_| ()),
    )
    .map_err(anyhow::Error::msg)?;
    match ending {
        Ending::Gone(why) => {
            // Let the trackers take the last frame before the publisher goes away.
            std::thread::sleep(std::time::Duration::from_millis(200));
            anyhow::bail!("the camera is gone: {why}")
        }
        Ending::End => {
            bus::say!("camera_bridge: {} ended", source.describe());
            std::thread::sleep(std::time::Duration::from_millis(200));
            if capture.counters.images == 0 {
                anyhow::bail!(
                    "{}: not one frame could be decoded ({} bad)",
                    source.describe(),
                    capture.counters.bad_images
                );
            }
            Ok(())
        }
        Ending::Signal => Ok(()),
    }
}

/// `camera_bridge merge`.
fn merge(
    cameras: &str,
    settings: camera_bridge::merge::Settings,
    namespace: &str,
    rt: &Realtime,
) -> Result<()> {
    let ids = camera_bridge::merge::parse_cameras(cameras)
        .map_err(|e| anyhow::anyhow!("--cameras: {e}"))?;
    let bus = Bus::new(namespace, "camera_merge")?;
    rt.setup("camera_bridge")?;
    camera_bridge::merge::run(&bus, &ids, settings)?;
    Ok(())
}

fn board(tags: &BoardArgs, grid: &str, pitch: f64) -> Result<(Family, Board)> {
    let family = Family::parse(&tags.family).map_err(|e| anyhow::anyhow!("--family: {e}"))?;
    let ids = tag_sheet::parse_ids(&tags.ids).map_err(anyhow::Error::msg)?;
    let board = Board::new(family, grid, ids, tags.size, pitch).map_err(anyhow::Error::msg)?;
    Ok((family, board))
}

/// `camera_bridge tags`.
fn tags(a: TagsArgs) -> Result<()> {
    let family = Family::parse(&a.tags.family).map_err(|e| anyhow::anyhow!("--family: {e}"))?;
    let ids = tag_sheet::parse_ids(&a.tags.ids).map_err(anyhow::Error::msg)?;
    let board = match (&a.board, a.pitch) {
        (Some(grid), Some(pitch)) => Some(board(&a.tags, grid, pitch)?.1),
        _ => None,
    };
    let svg =
        tag_sheet::svg(family, &ids, a.tags.size, board.as_ref()).map_err(anyhow::Error::msg)?;
    std::fs::write(&a.out, &svg).with_context(|| format!("cannot write {}", a.out.display()))?;
    println!(
        "wrote {} ({} tags of {family:?}, {:.1} mm black squares): print at 100 %, check the 100 mm bar",
        a.out.display(),
        ids.len(),
        a.tags.size * 1000.0
    );
    if let Some((w, h)) = tag_sheet::page_mm(&svg)
        && !((w <= 210.5 && h <= 297.5) || (w <= 297.5 && h <= 210.5))
    {
        println!(
            "the sheet is {w:.0} × {h:.0} mm, larger than A4: print it on a larger page or in parts, never scaled"
        );
    }
    Ok(())
}

/// `camera_bridge calibrate-lens`.
fn calibrate_lens(a: CalibrateLensArgs) -> Result<()> {
    let (family, board) = board(&a.tags, &a.board, a.pitch)?;
    let mut detector = Detector::new(family, 1, 1).map_err(anyhow::Error::msg)?;
    let mut views = Vec::new();
    let mut size: Option<(usize, usize)> = None;
    for path in &a.frames {
        let mut file = VideoFile::open(path, Some(1.0), true).map_err(anyhow::Error::msg)?;
        let mut frame = GrayFrame::default();
        let mut k = 0;
        loop {
            match file.poll(&mut frame) {
                Poll::Frame => {}
                Poll::Bad(why) => {
                    println!("{} frame {}: skipped ({why})", path.display(), k + 1);
                    k += 1;
                    continue;
                }
                Poll::Idle => continue,
                Poll::End | Poll::Gone(_) => break,
            }
            k += 1;
            if *size.get_or_insert((frame.width, frame.height)) != (frame.width, frame.height) {
                anyhow::bail!(
                    "{} frame {k}: {}×{}, the first frame was {}×{}: one camera, one resolution",
                    path.display(),
                    frame.width,
                    frame.height,
                    size.map_or(0, |s| s.0),
                    size.map_or(0, |s| s.1)
                );
            }
            let sightings = detector.detect(&frame).map_err(anyhow::Error::msg)?;
            let view: lens_calibration::View = sightings
                .iter()
                .filter_map(|s| Some((board.corners(s.id)?, s.corners)))
                .flat_map(|(b, px)| b.into_iter().zip(px))
                .collect();
            let tags = view.len() / 4;
            if tags < 4 {
                println!("{} frame {k}: {tags} board tags: skipped", path.display());
            } else {
                println!("{} frame {k}: {tags} board tags", path.display());
                views.push(view);
            }
        }
    }
    let (w, h) = size.context("no frame could be read")?;
    let fit = lens_calibration::calibrate(&views, w as u32, h as u32, a.max_error)
        .map_err(|e| anyhow::anyhow!("lens calibration refused: {e}"))?;
    let l = &fit.lens;
    let s = &fit.sigma;
    println!(
        "lens {w}×{h} from {} views: fx {:.2} ± {:.2}, fy {:.2} ± {:.2}, cx {:.2} ± {:.2}, cy {:.2} ± {:.2} px; k1 {:.5} ± {:.5}, k2 {:.5} ± {:.5}, p1 {:.6} ± {:.6}, p2 {:.6} ± {:.6}",
        views.len(),
        l.fx,
        s[0],
        l.fy,
        s[1],
        l.cx,
        s[2],
        l.cy,
        s[3],
        l.k1,
        s[4],
        l.k2,
        s[5],
        l.p1,
        s[6],
        l.p2,
        s[7]
    );
    let per_view: Vec<String> = fit.per_view_px.iter().map(|e| format!("{e:.2}")).collect();
    println!(
        "reprojection error rms {:.3} px (per view: {})",
        fit.rms_px,
        per_view.join(", ")
    );
    if fit.coverage < 0.5 {
        println!(
            "warning: the board reached only {:.0} % of the image: the distortion is extrapolated beyond it; add views with the board in the image's corners",
            fit.coverage * 100.0
        );
    }
    l.save(
        &a.out,
        &format!(
            "written by camera_bridge calibrate-lens from {} views, reprojection error rms {:.3} px",
            views.len(),
            fit.rms_px
        ),
    )?;
    println!("wrote {}", a.out.display());
    Ok(())
}

fn main() {
    let cli = Cli::parse();
    if matches!(
        cli.command,
        Command::Calibrate { .. } | Command::CalibrateLens(_) | Command::Tags(_)
    ) {
        bus::sigpipe::exit_quietly_on_broken_pipe();
    }
    let result = match cli.command {
        Command::Run {
            listen,
            markers,
            calibration,
            lens,
            tag_height,
            arena,
            max_stamp_age,
            trust,
            motion,
            namespace,
            output,
            realtime,
        } => run(RunArgs {
            listen,
            marker_map: markers,
            calibration,
            lens,
            tag_height,
            arena,
            max_stamp_age,
            trust,
            motion,
            namespace,
            output,
            rt: realtime,
        }),
        Command::Merge {
            cameras,
            wait_ms,
            max_skew_ms,
            silent_ms,
            disagree_m,
            namespace,
            realtime,
        } => merge(
            &cameras,
            camera_bridge::merge::Settings {
                wait_ns: wait_ms.saturating_mul(1_000_000),
                max_skew_ns: max_skew_ms.saturating_mul(1_000_000),
                silent_ns: silent_ms.saturating_mul(1_000_000),
                disagree_m,
            },
            &namespace,
            &realtime,
        ),
        Command::Capture(args) => capture(args),
        Command::Calibrate { points, out, lens } => lens
            .as_deref()
            .map(Lens::load)
            .transpose()
            .and_then(|l| calibration::calibrate(&points, &out, l.as_ref())),
        Command::CalibrateLens(args) => calibrate_lens(args),
        Command::Tags(args) => tags(args),
        Command::Replay {
            file,
            rate,
            repeat,
            start_offset,
            lead,
            namespace,
            realtime,
        } => {
            camera_bridge::replay::run(file, rate, repeat, start_offset, lead, namespace, realtime)
        }
    };
    if let Err(e) = result {
        bus::say!("camera_bridge: error: {e:#}");
        std::process::exit(1);
    }
}
