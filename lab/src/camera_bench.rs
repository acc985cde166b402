//! `lab camera-bench`: how well and how fast the capture path sees. Frames of the e-puck lab's
//! floor are rendered (`arena::render`, the rendered camera's defaults: 2 m high, lens blur,
//! uneven lighting, motion blur) with four robots at random poses and speeds, for each image
//! size, sensor noise level, decimation, tag height, lens distortion, camera tilt and floor
//! model asked; each frame goes through `camera_bridge`'s capture core exactly as
//! `camera_bridge capture` runs it (floor calibrated from the floor tags, then tags → poses;
//! model `lens`: with the camera's lens, as `--lens`, tags placed at their height; `flat`: the
//! homography alone), on one detector thread. Printed per configuration: robots found,
//! position and heading error against the true poses (RMS and worst), and the time per frame of
//! the capture core (median, p90, p99) and of the renderer (median).

use anyhow::Result;
use bus::StampSource;
use camera_bridge::bridge::Bridge;
use camera_bridge::capture::Capture;
use camera_bridge::floor_tags::{self, FloorTags};
use camera_bridge::gray::GrayFrame;
use camera_bridge::tags::{Detector, Family};
use rand::{RngExt, SeedableRng};
use sim::lens::Lens;
use sim::render::{Body, Renderer};
use sim::rendered_camera::{RenderArgs, parse_resolution};
use std::time::Instant;

/// The benchmark's settings.
#[derive(Debug, Clone, clap::Args)]
pub struct Settings {
    /// Image sizes.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "640x480,1280x720,1920x1080"
    )]
    pub resolutions: Vec<String>,
    /// Sensor noise levels (σ, grey levels).
    #[arg(long, value_delimiter = ',', default_value = "0,2,6")]
    pub noise: Vec<f64>,
    /// Quad-search decimations: 1, 2, … or `auto` (`camera_bridge capture`'s default: from the
    /// tags' size in pixels, with its probes at full resolution).
    #[arg(long, value_delimiter = ',', default_value = "1,2", value_parser = decimation)]
    pub decimate: Vec<usize>,
    /// Heights of the robots' tags above the floor (m).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.05",
        allow_negative_numbers = true
    )]
    pub tag_heights: Vec<f64>,
    /// Radial lens distortions k1.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0",
        allow_negative_numbers = true
    )]
    pub distortion: Vec<f64>,
    /// Camera tilts from straight down (degrees).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0",
        allow_negative_numbers = true
    )]
    pub tilt: Vec<f64>,
    /// JPEG qualities the frames go through, as an MJPEG camera sends them (encoded at that
    /// quality, decoded by the capture path's MJPEG decoder, its time counted in the capture
    /// core's); 0: raw frames.
    #[arg(long, value_delimiter = ',', default_value = "0", value_parser = clap::value_parser!(u8).range(0..=100))]
    pub jpeg: Vec<u8>,
    /// Floor models: `lens` (the camera's lens given, tags at their height) or `flat` (the
    /// homography alone, tags as if on the floor).
    #[arg(long, value_delimiter = ',', default_value = "lens")]
    pub models: Vec<String>,
    /// Reads with more corrected bits are left out (`camera_bridge capture
    /// --max-corrected-bits`).
    #[arg(long, default_value_t = camera_bridge::capture::DEFAULT_MAX_CORRECTED_BITS)]
    pub max_corrected_bits: u8,
    /// Frames per configuration.
    #[arg(long, default_value_t = 40)]
    pub frames: usize,
    /// Seed of the robots' poses and the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also write every measured frame as the detector got it (after JPEG) into DIR/ROW/NNNN.pgm,
    /// with DIR/ROW/tags.csv (`frame,tag,ours`: each robot tag in view and whether the capture
    /// path found it), for running another detector on the same frames (bench/apriltag).
    #[arg(long, value_name = "DIR")]
    pub dump: Option<std::path::PathBuf>,
}

/// A decimation: 1, 2, … or `auto` (0 here: `camera_bridge capture`'s default, from the tags'
/// size in pixels).
fn decimation(text: &str) -> Result<usize, String> {
    match text {
        "auto" => Ok(0),
        _ => match text.parse::<usize>() {
            Ok(d) if (1..=8).contains(&d) => Ok(d),
            _ => Err(format!("`{text}`: expected 1 to 8 or auto")),
        },
    }
}

/// How a decimation is written: `auto` for 0.
fn decimation_name(d: usize) -> String {
    if d == 0 { "auto".into() } else { d.to_string() }
}

/// One configuration's figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    /// Image size.
    pub resolution: String,
    /// Noise σ (grey levels).
    pub noise: f64,
    /// Decimation (0: auto).
    pub decimate: usize,
    /// Tag height (m).
    pub tag_height: f64,
    /// Radial distortion k1.
    pub k1: f64,
    /// Camera tilt (degrees).
    pub tilt_deg: f64,
    /// JPEG quality (0: raw frames).
    pub jpeg: u8,
    /// Floor model: `lens` or `flat`.
    pub model: String,
    /// Robots found / robots in view.
    pub found: (usize, usize),
    /// Position error RMS and worst (mm).
    pub position_mm: (f64, f64),
    /// Heading error RMS and worst (degrees).
    pub heading_deg: (f64, f64),
    /// Capture core per frame: median, p90, p99 (ms).
    pub detect_ms: (f64, f64, f64),
    /// Renderer per frame, median (ms).
    pub render_ms: f64,
    /// Floor calibration's reprojection error (mm, RMS).
    pub calibration_mm: f64,
}

const FLOOR: [f64; 4] = [0.0, 0.0, 1.5, 1.25];

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn bodies(rng: &mut rand_chacha::ChaCha8Rng) -> Vec<Body> {
    let mut out: Vec<Body> = Vec::new();
    while out.len() < 4 {
        let p = [
            rng.random_range(0.2..1.3),
            rng.random_range(0.2..1.05),
            rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
        ];
        if out
            .iter()
            .all(|b| (b.pose[0] - p[0]).hypot(b.pose[1] - p[1]) > 0.12)
        {
            out.push(Body {
                tag: out.len() as u32,
                pose: p,
                v: rng.random_range(0.0..0.12),
                omega: rng.random_range(-1.0..1.0),
            });
        }
    }
    out
}

/// One configuration.
struct Config<'a> {
    resolution: &'a str,
    noise: f64,
    decimate: usize,
    tag_height: f64,
    k1: f64,
    tilt_deg: f64,
    jpeg: u8,
    lens_model: bool,
}

impl Config<'_> {
    /// The row's directory name under `--dump`.
    fn name(&self) -> String {
        format!(
            "{}-n{}-d{}-h{}-k{}-t{}-q{}-{}",
            self.resolution,
            self.noise,
            decimation_name(self.decimate),
            self.tag_height,
            self.k1,
            self.tilt_deg,
            self.jpeg,
            if self.lens_model { "lens" } else { "flat" }
        )
    }
}

/// A row's frames written out (`--dump`).
struct Dump {
    dir: std::path::PathBuf,
    tags: std::io::BufWriter<std::fs::File>,
}

impl Dump {
    fn create(dir: &std::path::Path) -> Result<Dump> {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
        let path = dir.join("tags.csv");
        let mut tags = std::io::BufWriter::new(
            std::fs::File::create(&path)
                .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?,
        );
        use std::io::Write;
        writeln!(tags, "frame,tag,ours")?;
        Ok(Dump {
            dir: dir.to_path_buf(),
            tags,
        })
    }

    /// Measured frame `k` as the detector got it, the robots in view and what was found.
    fn frame(
        &mut self,
        k: usize,
        f: &GrayFrame,
        bodies: &[Body],
        poses: Option<&bus::PoseFrame>,
    ) -> Result<()> {
        use std::io::Write;
        let mut pgm = format!("P5\n{} {}\n255\n", f.width, f.height).into_bytes();
        pgm.extend_from_slice(&f.pixels);
        let path = self.dir.join(format!("{k:04}.pgm"));
        std::fs::write(&path, pgm)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
        for b in bodies {
            let ours = poses.is_some_and(|p| p.visible(b.tag).is_some());
            writeln!(self.tags, "{k},{},{}", b.tag, u8::from(ours))?;
        }
        Ok(())
    }
}

/// `pixels` (`w` × `h`) as an MJPEG camera at `quality` sends them (the camera's work, not
/// timed).
fn to_jpeg(pixels: &[u8], w: usize, h: usize, quality: u8) -> Result<Vec<u8>> {
    let mut encoded = Vec::new();
    jpeg_encoder::Encoder::new(&mut encoded, quality)
        .encode(pixels, w as u16, h as u16, jpeg_encoder::ColorType::Luma)
        .map_err(|e| anyhow::anyhow!("JPEG encoding: {e}"))?;
    Ok(encoded)
}

/// A camera's JPEG decoded into `pixels` by the capture path's decoder.
fn from_jpeg(bytes: &[u8], w: usize, h: usize, pixels: &mut Vec<u8>) -> Result<()> {
    camera_bridge::pixel_format::to_gray(
        camera_bridge::pixel_format::PixelFormat::Mjpeg,
        w,
        h,
        bytes,
        pixels,
    )
    .map_err(anyhow::Error::msg)
}

fn one(c: &Config, s: &Settings, defaults: &RenderArgs) -> Result<Row> {
    let Config {
        resolution,
        noise,
        decimate,
        tag_height,
        k1,
        tilt_deg,
        jpeg,
        lens_model,
    } = *c;
    let (w, h) = parse_resolution(resolution)?;
    if jpeg > 0 && (w > u16::MAX as usize || h > u16::MAX as usize) {
        anyhow::bail!("{resolution}: too large for JPEG");
    }
    let mut scene = defaults.scene(FLOOR, s.seed)?;
    scene.lens = Lens::framing(
        w,
        h,
        FLOOR,
        defaults.camera_height,
        tilt_deg.to_radians(),
        k1,
        0.03,
    );
    scene.noise = noise;
    scene.tag_height = tag_height;
    let lens = scene.lens;
    let mut renderer = Renderer::new(scene).map_err(anyhow::Error::msg)?;
    let known = floor_tags::parse(&defaults.floor_tags_spec(FLOOR)).map_err(anyhow::Error::msg)?;
    let detector =
        Detector::new(Family::Tag36h11, 1, decimate.max(1)).map_err(anyhow::Error::msg)?;
    let map = (0..4).map(|i| (i, i)).collect();
    let mut capture = Capture::new(
        detector,
        Some(FloorTags::new(
            known,
            floor_tags::DEFAULT_TOLERANCE,
            floor_tags::DEFAULT_MAX_ERROR,
        )),
        Bridge::new(map, None, None)
            .with_max_stamp_age(1e6)
            .with_tag_heights(tag_height, Vec::new()),
    );
    capture = capture.with_max_corrected_bits(s.max_corrected_bits);
    if decimate == 0 {
        capture = capture.with_auto_decimation();
    }
    if lens_model {
        capture = capture.with_lens(lens.intrinsics());
    }
    let mut dump = s
        .dump
        .as_ref()
        .map(|dir| Dump::create(&dir.join(c.name())))
        .transpose()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s.seed);
    let mut frame = GrayFrame {
        sequence: 0,
        capture_ns: 0,
        width: w,
        height: h,
        pixels: vec![0; w * h],
    };
    let (mut detect, mut render) = (Vec::new(), Vec::new());
    let (mut pos, mut head) = (Vec::new(), Vec::new());
    let (mut found, mut expected) = (0, 0);
    // Calibration frames first, then the measured ones.
    for k in 0..floor_tags::SETTLE_FRAMES + s.frames {
        let b = bodies(&mut rng);
        let t = Instant::now();
        renderer.render(&b, &mut frame.pixels);
        render.push(t.elapsed().as_secs_f64() * 1e3);
        frame.sequence = k as u64 + 1;
        frame.capture_ns = frame.sequence;
        let encoded = (jpeg > 0)
            .then(|| to_jpeg(&frame.pixels, w, h, jpeg))
            .transpose()?;
        // Timed from the bytes a camera delivers: decoding (the capture path's decoder) and
        // the capture core.
        let t = Instant::now();
        if let Some(bytes) = &encoded {
            from_jpeg(bytes, w, h, &mut frame.pixels)?;
        }
        let step = capture.frame(&frame, frame.sequence, frame.sequence, StampSource::Camera);
        let dt = t.elapsed().as_secs_f64() * 1e3;
        if k < floor_tags::SETTLE_FRAMES {
            continue;
        }
        detect.push(dt);
        if let Some(d) = &mut dump {
            d.frame(
                k - floor_tags::SETTLE_FRAMES,
                &frame,
                &b,
                step.poses.as_ref(),
            )?;
        }
        let Some(poses) = step.poses else { continue };
        for body in &b {
            expected += 1;
            if let Some(p) = poses.visible(body.tag) {
                found += 1;
                pos.push((p.x - body.pose[0]).hypot(p.y - body.pose[1]) * 1e3);
                let e = (p.theta - body.pose[2] + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                head.push(e.abs().to_degrees());
            }
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    detect.sort_by(f64::total_cmp);
    render.sort_by(f64::total_cmp);
    let calibration_mm = capture
        .floor()
        .and_then(|f| f.homography().copied())
        .map(|hm| {
            let known = floor_tags::parse(&defaults.floor_tags_spec(FLOOR)).unwrap_or_default();
            let errs: Vec<f64> = known
                .iter()
                .filter_map(|t| {
                    let p = t.at;
                    let mut px = lens.project([p.x, p.y])?;
                    if lens_model {
                        px = lens.intrinsics().undistort(px);
                    }
                    let q = hm.map(nalgebra::Vector2::new(px[0], px[1]))?;
                    Some((q - p).norm() * 1e3)
                })
                .collect();
            rms(&errs)
        })
        .unwrap_or(f64::NAN);
    Ok(Row {
        resolution: resolution.to_string(),
        noise,
        decimate,
        tag_height,
        k1,
        tilt_deg,
        jpeg,
        model: if lens_model { "lens" } else { "flat" }.into(),
        found: (found, expected),
        position_mm: (rms(&pos), worst(&pos)),
        heading_deg: (rms(&head), worst(&head)),
        detect_ms: (
            percentile(&detect, 0.5),
            percentile(&detect, 0.9),
            percentile(&detect, 0.99),
        ),
        render_ms: percentile(&render, 0.5),
        calibration_mm,
    })
}

/// Runs every configuration.
pub fn run(s: &Settings) -> Result<Vec<Row>> {
    if s.frames == 0 {
        anyhow::bail!("--frames must be at least 1");
    }
    let defaults = RenderArgs::default_values();
    if let Some(n) = s.noise.iter().find(|n| !(**n >= 0.0 && n.is_finite())) {
        anyhow::bail!("--noise {n}: expected σ ≥ 0");
    }
    if let Some(h) = s.tag_heights.iter().find(|h| !(0.0..1.0).contains(*h)) {
        anyhow::bail!("--tag-heights {h}: expected metres from 0 to under 1");
    }
    if let Some(t) = s.tilt.iter().find(|t| t.is_nan() || t.abs() >= 60.0) {
        anyhow::bail!("--tilt {t}: expected under 60 degrees");
    }
    let models: Vec<bool> = s
        .models
        .iter()
        .map(|m| match m.as_str() {
            "lens" => Ok(true),
            "flat" => Ok(false),
            other => Err(anyhow::anyhow!("--models {other}: expected lens or flat")),
        })
        .collect::<Result<_>>()?;
    let mut rows = Vec::new();
    for r in &s.resolutions {
        for &decimate in &s.decimate {
            for &noise in &s.noise {
                for &tag_height in &s.tag_heights {
                    for &k1 in &s.distortion {
                        for &tilt_deg in &s.tilt {
                            for (&jpeg, &lens_model) in s
                                .jpeg
                                .iter()
                                .flat_map(|j| models.iter().map(move |m| (j, m)))
                            {
                                let c = Config {
                                    resolution: r,
                                    noise,
                                    decimate,
                                    tag_height,
                                    k1,
                                    tilt_deg,
                                    jpeg,
                                    lens_model,
                                };
                                rows.push(one(&c, s, &defaults)?);
                                eprintln!(
                                    "lab: camera-bench {r} noise {noise} decimate {} height {tag_height} k1 {k1} tilt {tilt_deg} jpeg {jpeg} {} done",
                                    decimation_name(decimate),
                                    rows.last().map_or("", |r| r.model.as_str())
                                );
                            }
                        }
                    }
                }
            }
        }
    }
    Ok(rows)
}

/// The rows as a Markdown table.
pub fn table(rows: &[Row]) -> String {
    let mut t = String::from(
        "| image | noise σ | decimate | tag height (m) | k1 | tilt (°) | JPEG | model | robots found | position RMS / worst (mm) | heading RMS / worst (°) | capture core p50 / p90 / p99 (ms) | render p50 (ms) | floor fit (mm) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {}/{} | {:.2} / {:.2} | {:.2} / {:.2} | {:.1} / {:.1} / {:.1} | {:.1} | {:.2} |\n",
            r.resolution,
            r.noise,
            decimation_name(r.decimate),
            r.tag_height,
            r.k1,
            r.tilt_deg,
            if r.jpeg == 0 {
                "raw".to_string()
            } else {
                format!("q{}", r.jpeg)
            },
            r.model,
            r.found.0,
            r.found.1,
            r.position_mm.0,
            r.position_mm.1,
            r.heading_deg.0,
            r.heading_deg.1,
            r.detect_ms.0,
            r.detect_ms.1,
            r.detect_ms.2,
            r.render_ms,
            r.calibration_mm
        ));
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame through JPEG comes back the same size, close to what went in (a dark square on
    /// a light floor), and further at a lower quality.
    #[test]
    fn frames_through_jpeg_come_back_close_and_worse_at_lower_quality() {
        let (w, h) = (64, 48);
        let original: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                if (16..40).contains(&x) && (12..36).contains(&y) {
                    30
                } else {
                    220
                }
            })
            .collect();
        let error = |q: u8| {
            let mut p = Vec::new();
            from_jpeg(&to_jpeg(&original, w, h, q).unwrap(), w, h, &mut p).unwrap();
            assert_eq!(p.len(), w * h);
            p.iter()
                .zip(&original)
                .map(|(a, b)| (*a as f64 - *b as f64).abs())
                .sum::<f64>()
                / (w * h) as f64
        };
        let (fine, coarse) = (error(95), error(20));
        assert!(fine < 2.0, "{fine}");
        assert!(coarse > fine, "{coarse} vs {fine}");
    }
}
