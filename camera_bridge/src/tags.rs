//! Fiducial tags in an image: the AprilTag detector (kornia-apriltag, pure Rust) and what the
//! pipeline needs from each detection — its id, its corners in the tag's own order (so the
//! heading follows the tag, not the image), its centre, and a quality from the decision margin
//! and the bits corrected. Also the tags' published code layout, which the simulated lab's
//! rendered camera draws.

use kornia_apriltag::family::{TagFamily, TagFamilyKind};
use kornia_apriltag::{AprilTagDecoder, DecodeTagsConfig};
use kornia_image::{Image, ImageSize};

use crate::gray::GrayFrame;

/// A tag family the detector knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// tag36h11: 587 ids, minimum Hamming distance 11 (the default).
    Tag36h11,
    /// tag25h9: 35 ids.
    Tag25h9,
    /// tag16h5: 30 ids (small tags; more false positives).
    Tag16h5,
}

impl Family {
    /// Parses `tag36h11`, `tag25h9` or `tag16h5`.
    pub fn parse(text: &str) -> Result<Family, String> {
        match text.to_ascii_lowercase().replace('_', "").as_str() {
            "tag36h11" | "36h11" => Ok(Family::Tag36h11),
            "tag25h9" | "25h9" => Ok(Family::Tag25h9),
            "tag16h5" | "16h5" => Ok(Family::Tag16h5),
            _ => Err(format!(
                "unknown tag family `{text}` (tag36h11, tag25h9, tag16h5)"
            )),
        }
    }

    fn kind(self) -> TagFamilyKind {
        match self {
            Family::Tag36h11 => TagFamilyKind::Tag36H11,
            Family::Tag25h9 => TagFamilyKind::Tag25H9,
            Family::Tag16h5 => TagFamilyKind::Tag16H5,
        }
    }

    fn family(self) -> TagFamily {
        TagFamily::try_from(self.kind()).expect("built-in tag families construct")
    }
}

/// A tag's printed pattern: `cells × cells` squares, row-major from the top-left as printed,
/// `true` black; the outermost ring is the white quiet zone, the next the black border.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pattern {
    /// Squares per side, quiet zone included.
    pub cells: usize,
    /// Squares per side of the black border (its outer edge is the tag's size).
    pub border_cells: usize,
    /// The squares.
    pub black: Vec<bool>,
}

/// The pattern of tag `id` of `family`, from the family's code table (as the reference
/// implementation's `apriltag_to_image` draws it); `None` beyond the family's ids.
pub fn pattern(family: Family, id: u32) -> Option<Pattern> {
    let f = family.family();
    let code = *f.code_data.get(id as usize)? as u64;
    let cells = f.total_width;
    let start = (f.total_width - f.width_at_border) / 2;
    let mut black = vec![false; cells * cells];
    let end = start + f.width_at_border - 1;
    for r in start..=end {
        for c in start..=end {
            black[r * cells + c] =
                !f.reversed_border && (r == start || r == end || c == start || c == end);
        }
    }
    for i in 0..f.nbits {
        let (x, y) = (f.bit_x[i] as usize + start, f.bit_y[i] as usize + start);
        black[y * cells + x] = code & (1u64 << (f.nbits - 1 - i)) == 0;
    }
    Some(Pattern {
        cells,
        border_cells: f.width_at_border,
        black,
    })
}

/// One tag seen in an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// Tag id.
    pub id: u32,
    /// The black border's corners (px; the centre of the top-left pixel is (0, 0)) in the
    /// tag's own order: top-left, top-right,
    /// bottom-right, bottom-left as printed (the ArUco order: the first two span its top edge,
    /// which faces the robot's front).
    pub corners: [[f64; 2]; 4],
    /// The tag's centre (px): where its diagonals cross, which is where the centre of the
    /// printed square appears under any perspective.
    pub centre: [f64; 2],
    /// Bits corrected while decoding.
    pub hamming: u8,
    /// The detector's decision margin (mean distance of the data bits from the threshold).
    pub margin: f64,
}

/// A decision margin at or above this counts as a clean read (quality 1 before hamming).
pub const CLEAN_MARGIN: f64 = 50.0;

impl Sighting {
    /// Quality in [0, 1]: the decision margin relative to a clean read, less a third for every
    /// bit corrected (the detector corrects at most two).
    pub fn quality(&self) -> f64 {
        let margin = (self.margin / CLEAN_MARGIN).clamp(0.0, 1.0);
        (margin * (1.0 - self.hamming as f64 / 3.0)).clamp(0.0, 1.0)
    }
}

/// The decimation that finds tags whose bits appear `bit_px` pixels wide: 2 (three to four
/// to three times faster) from 3 px a bit, else 1. Measured with `lab camera-bench`: 3.5 px
/// bits (1280 × 720 over a 1.5 m floor) are all found at decimation 2, 2.3 px bits (640 × 480)
/// lose one tag in eight there, none at decimation 1.
pub fn decimation_for(bit_px: f64) -> usize {
    if bit_px >= 3.0 { 2 } else { 1 }
}

/// `--decimate auto`: the decimation for tags whose smallest bits appear `bit_px` wide, from the
/// `current` one. Up to 2 only from 3.5 px, back to 1 below 3 px ([`decimation_for`]'s limit):
/// a tag near the limit does not make the detector flip every frame.
pub fn auto_decimation(current: usize, bit_px: f64) -> usize {
    match current {
        1 if bit_px >= 3.5 => 2,
        2 if bit_px < 3.0 => 1,
        d => d,
    }
}

/// Where the lines p0–p2 and p1–p3 cross (the quad's diagonals).
pub fn diagonal_crossing(c: &[[f64; 2]; 4]) -> Option<[f64; 2]> {
    let (p, r) = (c[0], [c[2][0] - c[0][0], c[2][1] - c[0][1]]);
    let (q, s) = (c[1], [c[3][0] - c[1][0], c[3][1] - c[1][1]]);
    let denom = r[0] * s[1] - r[1] * s[0];
    if denom.abs() < 1e-12 {
        return None;
    }
    let t = ((q[0] - p[0]) * s[1] - (q[1] - p[1]) * s[0]) / denom;
    Some([p[0] + t * r[0], p[1] + t * r[1]])
}

/// Samples across a threshold neighbourhood: the detector's 3 × 3 tiles of 4 × 4 pixels.
const NEIGHBOURHOOD: usize = 12;

/// The range (max − min, grey levels) that a flat stretch of floor spans in one of the
/// detector's threshold neighbourhoods: 12 × 12 samples `step` pixels apart (the decimated
/// image's pixels), the lower quartile over a sparse grid of such patches. Most of a frame is
/// floor, so the quartile sees a flat patch's own variation — the sensor's noise, or what a
/// camera's JPEG left of it, which differences of neighbours underestimate (JPEG smooths the
/// finest grain and keeps the coarser one) — however many patches hold edges.
pub fn flat_range(frame: &GrayFrame, step: usize) -> u8 {
    let (w, h) = (frame.width, frame.height);
    let step = step.max(1);
    let span = NEIGHBOURHOOD * step;
    let mut ranges: Vec<u8> = Vec::new();
    for y0 in (0..h.saturating_sub(span)).step_by(2 * span) {
        for x0 in (0..w.saturating_sub(span)).step_by(2 * span) {
            let (mut lo, mut hi) = (u8::MAX, u8::MIN);
            for y in (y0..y0 + span).step_by(step) {
                let row = &frame.pixels[y * w..(y + 1) * w];
                for x in (x0..x0 + span).step_by(step) {
                    lo = lo.min(row[x]);
                    hi = hi.max(row[x]);
                }
            }
            ranges.push(hi - lo);
        }
    }
    if ranges.is_empty() {
        return 0;
    }
    let q = ranges.len() / 4;
    *ranges.select_nth_unstable(q).1
}

/// The smallest black–white difference a neighbourhood of the threshold map must span to be
/// binarised: 1.3 × what a flat patch spans ([`flat_range`]) and 2 grey levels for the
/// quantisation (about 7 σ of Gaussian sensor noise, whose 144 samples span 4.6 σ in the lower
/// quartile; 2–3 % of flat patches reach it, raw or smoothed), at least the reference's 5. Below it a
/// patch is left out, so that a noisy floor is not cut into thousands of speckles that the quad
/// search then has to reject — with σ 2 that made a 1280 × 720 frame take 10 ms instead of 1 ms,
/// and so did JPEG's smoothed noise when the threshold followed neighbours' differences.
fn min_contrast(flat: u8) -> u8 {
    (1.3 * f64::from(flat) + 2.0).round().clamp(5.0, 80.0) as u8
}

/// The detector, sized for one image size and noise level (rebuilt when either changes).
pub struct Detector {
    family: Family,
    decimate: usize,
    /// Width, height, the minimum contrast it was built with, the decoder.
    decoder: Option<(usize, usize, u8, AprilTagDecoder)>,
    pool: rayon::ThreadPool,
}

impl Detector {
    /// A detector for `family` that runs on `threads` threads (1: one core, as measured) and
    /// looks for quads in the image decimated by `decimate` (1: full resolution, finds smaller
    /// tags; 2: about three times faster, needs tags of about 4 px per bit). Corners and bits
    /// are always refined and read at full resolution.
    pub fn new(family: Family, threads: usize, decimate: usize) -> Result<Detector, String> {
        if !(1..=4).contains(&decimate) {
            return Err(format!("decimation {decimate}: expected 1 to 4"));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .thread_name(|i| format!("tags-{i}"))
            .build()
            .map_err(|e| format!("detector threads: {e}"))?;
        Ok(Detector {
            family,
            decimate,
            decoder: None,
            pool,
        })
    }

    /// The decimation of the quad search.
    pub fn decimate(&self) -> usize {
        self.decimate
    }

    /// Searches quads at decimation `decimate` (1 to 4) from the next frame on.
    pub fn set_decimate(&mut self, decimate: usize) {
        let decimate = decimate.clamp(1, 4);
        if decimate != self.decimate {
            self.decimate = decimate;
            self.decoder = None;
        }
    }

    /// How wide the bits of `s` appear (px): its border's mean side over the border's squares.
    pub fn bit_px(&self, s: &Sighting) -> f64 {
        let c = &s.corners;
        let side: f64 = (0..4)
            .map(|k| {
                let (a, b) = (c[k], c[(k + 1) % 4]);
                (a[0] - b[0]).hypot(a[1] - b[1])
            })
            .sum::<f64>()
            / 4.0;
        let squares = pattern(self.family, s.id).map_or(8, |p| p.border_cells);
        side / squares as f64
    }

    /// The family it decodes.
    pub fn family(&self) -> Family {
        self.family
    }

    /// The tags in `frame`.
    pub fn detect(&mut self, frame: &GrayFrame) -> Result<Vec<Sighting>, String> {
        let (w, h) = (frame.width, frame.height);
        if frame.pixels.len() != w * h {
            return Err(format!("{} pixels for a {w}×{h} frame", frame.pixels.len()));
        }
        let contrast = min_contrast(flat_range(frame, self.decimate));
        // Rebuilt only when the noise has changed for good, not for a frame's jitter.
        if !matches!(&self.decoder, Some((dw, dh, c, _))
            if (*dw, *dh) == (w, h) && c.abs_diff(contrast) <= 4)
        {
            let mut config = DecodeTagsConfig::new(vec![self.family.kind()])
                .map_err(|e| format!("detector: {e}"))?;
            // The smallest quad side searched scales with the decimation, as `new` sets it.
            config.min_tag_width =
                (config.min_tag_width * config.downscale_factor / self.decimate).max(3);
            config.downscale_factor = self.decimate;
            // The reference's midpoint between each tile's darkest and brightest pixel: the
            // crate's 0.33 leans to white and loses blurred small tags (196 → 228 of 234 30 px
            // tags found with 0.5, measured on blurred renders).
            config.threshold_split = 0.5;
            config.min_white_black_difference = contrast;
            let size = ImageSize {
                width: w,
                height: h,
            };
            let decoder = AprilTagDecoder::new(config, size)
                .map_err(|e| format!("detector for {w}×{h}: {e}"))?;
            self.decoder = Some((w, h, contrast, decoder));
        }
        let Some((_, _, _, decoder)) = self.decoder.as_mut() else {
            return Err("no detector".into());
        };
        let image = Image::<u8, 1>::new(
            ImageSize {
                width: w,
                height: h,
            },
            frame.pixels.clone(),
        )
        .map_err(|e| format!("image: {e}"))?;
        let found = self.pool.install(|| decoder.decode(&image));
        decoder.clear();
        let found = found.map_err(|e| format!("detection: {e}"))?;
        let mut out = Vec::with_capacity(found.len());
        for d in found {
            // The detector puts pixel centres at half-integers; the pipeline (like OpenCV, and
            // the detection datagrams) at integers.
            let quad: Vec<[f64; 2]> = d
                .quad
                .corners
                .iter()
                .map(|c| [c.x as f64 - 0.5, c.y as f64 - 0.5])
                .collect();
            // The decoder's homography is turned to the decoded rotation: the printed
            // top-left, top-right, bottom-right, bottom-left are its (-1,-1), (1,-1), (1,1),
            // (-1,1). Each is matched to the nearest refined corner, which is kept.
            let mut corners = [[0.0; 2]; 4];
            for (k, (x, y)) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                .into_iter()
                .enumerate()
            {
                let p = d.quad.homography_project(x, y);
                let p = [p.x as f64 - 0.5, p.y as f64 - 0.5];
                let nearest = quad
                    .iter()
                    .min_by(|a, b| {
                        let da = (a[0] - p[0]).powi(2) + (a[1] - p[1]).powi(2);
                        let db = (b[0] - p[0]).powi(2) + (b[1] - p[1]).powi(2);
                        da.total_cmp(&db)
                    })
                    .copied()
                    .unwrap_or(p);
                corners[k] = nearest;
            }
            let Some(centre) = diagonal_crossing(&corners) else {
                continue;
            };
            out.push(Sighting {
                id: d.id as u32,
                corners,
                centre,
                hamming: d.hamming,
                margin: d.decision_margin as f64,
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame of 160 px squares (40 and 200 grey) with Gaussian noise σ, box-blurred over
    /// `blur` × `blur` pixels (1: none) as JPEG smooths the finest grain.
    fn noisy(sigma: f64, blur: usize, seed: u64) -> GrayFrame {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let (w, h) = (960, 640);
        let noise: Vec<f64> = (0..w * h)
            .map(|_| {
                let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-12), rng.random());
                (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            })
            .collect();
        let pixels = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let base = if (x / 160 + y / 160) % 2 == 0 {
                    40.0
                } else {
                    200.0
                };
                let (mut sum, mut n) = (0.0, 0.0);
                for dy in 0..blur {
                    for dx in 0..blur {
                        if let Some(v) = noise.get((y + dy) * w + x + dx) {
                            sum += v;
                            n += 1.0;
                        }
                    }
                }
                (base + sigma * sum / n).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        GrayFrame {
            sequence: 1,
            capture_ns: 1,
            width: w,
            height: h,
            pixels,
        }
    }

    /// The share of threshold neighbourhoods (12 × 12 samples `step` apart, on flat floor
    /// only) whose range reaches `contrast`: the patches the detector would binarise.
    fn binarised_share(f: &GrayFrame, step: usize, contrast: u8) -> f64 {
        let span = NEIGHBOURHOOD * step;
        let (mut over, mut all) = (0, 0);
        for y0 in (0..f.height - span).step_by(7) {
            for x0 in (0..f.width - span).step_by(7) {
                // Flat: inside one square.
                if x0 / 160 != (x0 + span) / 160 || y0 / 160 != (y0 + span) / 160 {
                    continue;
                }
                let v: Vec<u8> = (y0..y0 + span)
                    .step_by(step)
                    .flat_map(|y| (x0..x0 + span).step_by(step).map(move |x| (x, y)))
                    .map(|(x, y)| f.pixels[y * f.width + x])
                    .collect();
                let range = v.iter().max().unwrap() - v.iter().min().unwrap();
                all += 1;
                over += usize::from(range >= contrast);
            }
        }
        over as f64 / all as f64
    }

    /// The flat range against the σ the noise was drawn with (about 4.6 σ in the lower
    /// quartile, so a contrast of about 6 σ), through edges; and, raw or smoothed as JPEG
    /// smooths it, the contrast leaves nearly every flat patch out at either decimation.
    #[test]
    fn the_contrast_leaves_flat_floor_out_raw_or_smoothed() {
        for sigma in [2.0, 6.0, 10.0] {
            let got = f64::from(flat_range(&noisy(sigma, 1, 1), 1));
            assert!((got / sigma - 4.6).abs() < 0.6, "σ {sigma}: range {got}");
            for blur in [1, 2, 3] {
                for step in [1, 2] {
                    let f = noisy(sigma, blur, 2);
                    let c = min_contrast(flat_range(&f, step));
                    let share = binarised_share(&f, step, c);
                    assert!(
                        share < 0.05,
                        "σ {sigma} blur {blur} step {step}: contrast {c}, {share}"
                    );
                }
            }
        }
        assert_eq!(min_contrast(0), 5);
        assert_eq!(min_contrast(30), 41);
        assert_eq!(min_contrast(200), 80);
    }

    /// Code words of tag36h11 as the published table (AprilRobotics' tag36h11.c) lists them,
    /// read back from the pattern this module draws.
    #[test]
    fn patterns_follow_the_published_code_table() {
        let code_of = |p: &Pattern| -> u64 {
            let f = Family::Tag36h11.family();
            let start = (p.cells - p.border_cells) / 2;
            (0..36).fold(0u64, |acc, i| {
                let (x, y) = (f.bit_x[i] as usize + start, f.bit_y[i] as usize + start);
                (acc << 1) | u64::from(!p.black[y * p.cells + x])
            })
        };
        let first = pattern(Family::Tag36h11, 0).unwrap();
        for (id, published) in [
            (0, 0x0000_000d_7e00_984b_u64),
            (1, 0x0000_000d_da66_4ca7),
            (100, 0x0000_0005_33fe_2404),
            (586, 0x0000_000e_8b77_2fe0),
        ] {
            assert_eq!(
                code_of(&pattern(Family::Tag36h11, id).unwrap()),
                published,
                "id {id}"
            );
        }
        assert!(pattern(Family::Tag36h11, 587).is_none());
        // Quiet zone white, border black.
        assert_eq!((first.cells, first.border_cells), (10, 8));
        assert!((0..10).all(|i| !first.black[i] && !first.black[90 + i]));
        assert!((1..9).all(|i| first.black[10 + i] && first.black[80 + i]));
    }

    #[test]
    fn families_parse_and_crossings_are_where_diagonals_meet() {
        assert_eq!(Family::parse("tag36h11"), Ok(Family::Tag36h11));
        assert_eq!(Family::parse("16H5"), Ok(Family::Tag16h5));
        assert!(Family::parse("aruco4x4").is_err());
        let c = diagonal_crossing(&[[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]]).unwrap();
        assert!((c[0] - 2.0).abs() < 1e-12 && (c[1] - 1.0).abs() < 1e-12);
        // A perspective quad: not the mean of the corners.
        let c = diagonal_crossing(&[[0.0, 0.0], [10.0, 0.0], [8.0, 5.0], [2.0, 5.0]]).unwrap();
        assert!(
            (c[0] - 5.0).abs() < 1e-12 && (c[1] - 25.0 / 8.0).abs() < 1e-9,
            "{c:?}"
        );
    }

    #[test]
    fn decimation_follows_the_bits_size() {
        assert_eq!(decimation_for(3.5), 2);
        assert_eq!(decimation_for(2.3), 1);
        // Auto: up at 3.5 px, down below 3, in between it stays.
        assert_eq!(auto_decimation(1, 3.6), 2);
        assert_eq!(auto_decimation(1, 3.2), 1);
        assert_eq!(auto_decimation(2, 3.2), 2);
        assert_eq!(auto_decimation(2, 2.9), 1);
    }

    #[test]
    fn quality_falls_with_margin_and_corrected_bits() {
        let s = |hamming, margin| Sighting {
            id: 0,
            corners: [[0.0; 2]; 4],
            centre: [0.0; 2],
            hamming,
            margin,
        };
        assert_eq!(s(0, 120.0).quality(), 1.0);
        assert!((s(0, 25.0).quality() - 0.5).abs() < 1e-12);
        assert!((s(2, 120.0).quality() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(s(0, -3.0).quality(), 0.0);
    }
}
