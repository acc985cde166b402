//! The arena's rendered camera (`lab arena --camera render`): at the camera's rate, the robots'
//! true poses (and speeds, for motion blur) are taken from the world, written to `truth.csv`,
//! rendered (`render`) straight into a sample of the bus's image channel and published for
//! `camera_bridge capture --shm`. The frame is stamped with the middle of its exposure, taken
//! when the poses are; rendering takes the time a real camera's readout and transfer would.

use super::epuck::World;
use super::render::{Body, Renderer, Scene};
use anyhow::{Context, Result};
use bus::image::{ImageHeader, image_format};
use bus::now_ns;
use std::io::Write;
use std::sync::Mutex;

/// Renders and publishes frames until SIGINT/SIGTERM.
pub fn run(
    scene: Scene,
    namespace: &str,
    rate: f64,
    log_dir: &std::path::Path,
    world: &Mutex<World>,
) -> Result<()> {
    let (w, h) = (scene.lens.width, scene.lens.height);
    let mut renderer = Renderer::new(scene).map_err(anyhow::Error::msg)?;
    // The arena stops on its own SIGINT/SIGTERM flag (bus::signals).
    let bus = bus::Bus::with_own_signals(namespace, "arena-camera")?;
    let publisher = bus.image_publisher()?;
    let mut truth = std::io::BufWriter::new(
        std::fs::File::create(log_dir.join("truth.csv")).context("create truth.csv")?,
    );
    writeln!(truth, "t_ns,robot,x,y,theta")?;
    let period = (1e9 / rate) as u64;
    let mut next = now_ns();
    let (mut frame, mut late) = (0u64, 0u64);
    while !bus::signals::requested() {
        bus::clock::sleep_until(next);
        let now = now_ns();
        // A frame that could not be rendered in time is skipped, as a camera that cannot keep
        // up drops frames; the deadlines stay on the grid.
        while next <= now {
            next += period;
        }
        frame += 1;
        let (robots, drive) = {
            let w = world.lock().unwrap_or_else(|e| e.into_inner());
            (w.robots.clone(), w.drive)
        };
        let bodies: Vec<Body> = robots
            .iter()
            .enumerate()
            .filter(|(_, r)| r.visible_at(now))
            .map(|(id, r)| {
                let step = drive.metres_per_step();
                let (vl, vr) = (r.left as f64 * step, r.right as f64 * step);
                Body {
                    tag: id as u32,
                    pose: [r.x, r.y, r.theta],
                    v: (vl + vr) / 2.0,
                    omega: (vr - vl) / drive.axle,
                }
            })
            .collect();
        for (id, r) in robots.iter().enumerate() {
            writeln!(truth, "{now},{id},{},{},{}", r.x, r.y, r.theta)?;
        }
        let header = ImageHeader {
            sequence: frame,
            capture_ns: now,
            width: w as u32,
            height: h as u32,
            format: image_format::GREY8,
            _pad: 0,
        };
        publisher.send_drawn(header, |pixels| renderer.render(&bodies, pixels))?;
        if now_ns() > next {
            late += 1;
            if late.is_power_of_two() {
                bus::say!(
                    "arena: rendering a {w}×{h} frame takes longer than the camera's period ({late} frames so far)"
                );
            }
        }
    }
    truth.flush()?;
    Ok(())
}

/// The rendered camera's settings (`lab arena --camera render`, `lab run --camera render`).
#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    /// Rendered camera: image size WIDTHxHEIGHT (at most 1920x1080).
    #[arg(long, default_value = "1280x720")]
    pub resolution: String,
    /// Rendered camera: height of the lens above the floor (m).
    #[arg(long, default_value_t = 2.0, value_parser = bus::args::positive, allow_negative_numbers = true)]
    pub camera_height: f64,
    /// Rendered camera: tilt of the optical axis from straight down (degrees, set back toward
    /// −y and looking toward +y).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub camera_tilt: f64,
    /// Rendered camera: focal length (px; default: the longest that frames the whole floor).
    #[arg(long, value_parser = bus::args::positive, allow_negative_numbers = true)]
    pub focal: Option<f64>,
    /// Rendered camera: radial lens distortion k1 (0: none; the homography cannot model it,
    /// so the floor calibration's reprojection error shows it).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub distortion: f64,
    /// Rendered camera: lens blur σ (px).
    #[arg(long, default_value_t = 0.7, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
    pub blur: f64,
    /// Rendered camera: sensor noise σ (grey levels of 255).
    #[arg(long, default_value_t = 2.0, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
    pub image_noise: f64,
    /// Rendered camera: brightness change across the image, left to right (fraction).
    #[arg(long, default_value_t = 0.2, allow_negative_numbers = true)]
    pub gradient: f64,
    /// Rendered camera: brightness lost in the image's corners (fraction).
    #[arg(long, default_value_t = 0.25, value_parser = bus::args::probability, allow_negative_numbers = true)]
    pub vignetting: f64,
    /// Rendered camera: exposure time (s), for motion blur.
    #[arg(long, default_value_t = 0.008, value_parser = bus::args::seconds, allow_negative_numbers = true)]
    pub exposure: f64,
    /// Rendered camera: side of a robot tag's black square (m).
    #[arg(long, default_value_t = 0.05, value_parser = bus::args::positive, allow_negative_numbers = true)]
    pub tag_size: f64,
    /// Rendered camera: height of the robots' tops, where their tags are, above the floor (m).
    #[arg(long, default_value_t = camera_bridge::floor_map::DEFAULT_TAG_HEIGHT, value_parser = bus::args::non_negative, allow_negative_numbers = true)]
    pub tag_height: f64,
    /// Rendered camera: side of a floor tag's black square (m).
    #[arg(long, default_value_t = 0.06, value_parser = bus::args::positive, allow_negative_numbers = true)]
    pub floor_tag_size: f64,
    /// Rendered camera: floor tags TAG=X,Y;… (default: tags 100–105 in the floor's corners and
    /// on its short edges, 40 % and 60 % of the way up).
    #[arg(long)]
    pub floor_tags: Option<String>,
}

/// Parses `WIDTHxHEIGHT`.
pub fn parse_resolution(text: &str) -> Result<(usize, usize)> {
    let parsed = text.split_once(['x', 'X']).and_then(|(w, h)| {
        Some((
            w.trim().parse::<usize>().ok()?,
            h.trim().parse::<usize>().ok()?,
        ))
    });
    match parsed {
        Some((w, h)) if w >= 64 && h >= 64 && w * h <= bus::image::MAX_IMAGE_BYTES => Ok((w, h)),
        _ => anyhow::bail!(
            "--resolution {text}: expected WIDTHxHEIGHT, at least 64x64 and at most {} pixels (1920x1080)",
            bus::image::MAX_IMAGE_BYTES
        ),
    }
}

/// The default floor tags of a floor `[x0, y0, x1, y1]`: ids 100–105 of black square `size`
/// inset 5 cm in its corners and on its short edges, 40 % of the way up on the left and 60 % on
/// the right, top edges towards +y, as `TAG=X,Y,SIZE;…` (the size lets their corners into the
/// floor fit).
/// Off the middle, because with a middle tag at each edge's middle listing two tags of one edge
/// swapped fits exactly (camera_bridge's floor calibration could not refuse it).
pub fn default_floor_tags(floor: [f64; 4], size: f64) -> String {
    let inset = 0.05;
    let (x0, y0, x1, y1) = (
        floor[0] + inset,
        floor[1] + inset,
        floor[2] - inset,
        floor[3] - inset,
    );
    let up = |f: f64| floor[1] + f * (floor[3] - floor[1]);
    [
        (x0, y0),
        (x1, y0),
        (x1, y1),
        (x0, y1),
        (x0, up(0.4)),
        (x1, up(0.6)),
    ]
    .iter()
    .enumerate()
    .map(|(k, (x, y))| format!("{}={x},{y},{size}", 100 + k))
    .collect::<Vec<_>>()
    .join(";")
}

impl RenderArgs {
    /// The defaults, as the flags give them.
    pub fn default_values() -> RenderArgs {
        #[derive(clap::Parser)]
        struct Only {
            #[command(flatten)]
            render: RenderArgs,
        }
        <Only as clap::Parser>::parse_from(["render"]).render
    }

    /// The floor tags' spec for this floor.
    pub fn floor_tags_spec(&self, floor: [f64; 4]) -> String {
        self.floor_tags
            .clone()
            .unwrap_or_else(|| default_floor_tags(floor, self.floor_tag_size))
    }

    /// The scene of a floor `[x0, y0, x1, y1]`.
    pub fn scene(&self, floor: [f64; 4], seed: u64) -> Result<Scene> {
        let (w, h) = parse_resolution(&self.resolution)?;
        let tilt = self.camera_tilt.to_radians();
        if tilt.is_nan() || tilt.abs() >= 1.2 {
            anyhow::bail!(
                "--camera-tilt {}: expected less than 69 degrees",
                self.camera_tilt
            );
        }
        let mut lens = super::lens::Lens::framing(
            w,
            h,
            floor,
            self.camera_height,
            tilt,
            self.distortion,
            0.03,
        );
        if let Some(f) = self.focal {
            let aim = [(floor[0] + floor[2]) / 2.0, (floor[1] + floor[3]) / 2.0];
            lens = super::lens::Lens::new(w, h, f, self.camera_height, tilt, self.distortion, aim);
        }
        let tags = camera_bridge::floor_tags::parse(&self.floor_tags_spec(floor))
            .map_err(|e| anyhow::anyhow!("--floor-tags: {e}"))?;
        Ok(Scene {
            lens,
            family: camera_bridge::tags::Family::Tag36h11,
            floor_tags: tags
                .iter()
                .map(|t| {
                    let size = t.size.unwrap_or(self.floor_tag_size);
                    (t.id, [t.at.x, t.at.y], size, t.heading)
                })
                .collect(),
            robot_tag: self.tag_size,
            tag_height: self.tag_height,
            body_radius: super::epuck::BODY_RADIUS,
            blur_px: self.blur,
            noise: self.image_noise,
            gradient: self.gradient,
            vignetting: self.vignetting,
            exposure: self.exposure,
            gain: 255.0,
            seed,
        })
    }

    /// The detector's decimation for this camera: from the size of a robot tag's bit at the
    /// floor's centre (`camera_bridge::tags::decimation_for`).
    pub fn decimation(&self, floor: [f64; 4]) -> Result<usize> {
        let scene = self.scene(floor, 0)?;
        let c = [(floor[0] + floor[2]) / 2.0, (floor[1] + floor[3]) / 2.0];
        let bit = self.tag_size
            / camera_bridge::tags::pattern(scene.family, 0).map_or(8, |p| p.border_cells) as f64;
        let px = match (
            scene.lens.project(c),
            scene.lens.project([c[0] + bit, c[1]]),
        ) {
            (Some(a), Some(b)) => (a[0] - b[0]).hypot(a[1] - b[1]),
            _ => 0.0,
        };
        Ok(camera_bridge::tags::decimation_for(px))
    }

    /// The same settings as `lab arena` flags.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = vec![
            "--resolution".to_string(),
            self.resolution.clone(),
            "--camera-height".into(),
            self.camera_height.to_string(),
            "--camera-tilt".into(),
            self.camera_tilt.to_string(),
            "--distortion".into(),
            self.distortion.to_string(),
            "--blur".into(),
            self.blur.to_string(),
            "--image-noise".into(),
            self.image_noise.to_string(),
            "--gradient".into(),
            self.gradient.to_string(),
            "--vignetting".into(),
            self.vignetting.to_string(),
            "--exposure".into(),
            self.exposure.to_string(),
            "--tag-size".into(),
            self.tag_size.to_string(),
            "--tag-height".into(),
            self.tag_height.to_string(),
            "--floor-tag-size".into(),
            self.floor_tag_size.to_string(),
        ];
        if let Some(f) = self.focal {
            v.extend(["--focal".into(), f.to_string()]);
        }
        if let Some(t) = &self.floor_tags {
            v.extend(["--floor-tags".into(), t.clone()]);
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolutions_floor_tags_and_the_detectors_decimation_follow_the_settings() {
        assert_eq!(parse_resolution("1280x720").unwrap(), (1280, 720));
        assert!(parse_resolution("2560x1440").is_err() && parse_resolution("12x").is_err());
        let floor = [0.0, 0.0, 1.5, 1.25];
        let tags = camera_bridge::floor_tags::parse(&default_floor_tags(floor, 0.06)).unwrap();
        assert_eq!(tags.len(), 6);
        assert!(tags.iter().all(|t| t.at.x > 0.0
            && t.at.x < 1.5
            && t.at.y > 0.0
            && t.at.y < 1.25
            && t.size == Some(0.06)));
        let mut r = RenderArgs::default_values();
        assert_eq!(r.decimation(floor).unwrap(), 2);
        r.resolution = "640x480".into();
        assert_eq!(r.decimation(floor).unwrap(), 1);
        // The flags round-trip.
        #[derive(clap::Parser)]
        struct Only {
            #[command(flatten)]
            render: RenderArgs,
        }
        let args = [vec!["x".to_string()], r.to_args()].concat();
        let back = <Only as clap::Parser>::parse_from(args).render;
        assert_eq!(back.resolution, "640x480");
        assert_eq!(back.to_args(), r.to_args());
    }
}
