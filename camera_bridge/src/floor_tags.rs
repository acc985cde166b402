//! Floor calibration from tags: fixed tags at known floor positions (`--floor-tags
//! 100=0,0,0.06;101=1.5,0,0.06;…`) give the image → floor homography from live frames, and keep
//! checking it. Each floor tag's image centre (where its diagonals cross, exact under
//! perspective) is a correspondence, and so are its four corners when its size (and the way it
//! faces) is listed: five points a tag instead of one, which average the corners' noise down
//! and pin the fit's perspective even with four tags in view. The first `SETTLE_FRAMES` frames
//! that show at least four tags are averaged and fitted (the normalised DLT of
//! `crate::homography`, faer's SVD).
//!
//! A fit checks itself before it is used, because a wrong floor position places every robot
//! wrongly. It is refused when it is mirrored (the tags' corners, mapped to the floor, wind the
//! other way round than a printed tag lying face up: two positions swapped or a layout
//! mislabelled into its mirror image) or when its RMS reprojection error exceeds the limit.
//! Then each tag is left out in turn: with six or more in view, a tag whose removal leaves the
//! others within the limit is the wrong one, ignored with a warning; otherwise the tags that fit
//! worst are named and nothing is placed. Four tags fit any layout exactly and five leave
//! nothing to compare a removal with: only six or more can name a wrong one.
//!
//! Afterwards every frame's floor tags are mapped through the fit. When all the others stay put
//! but one lands farther than the tolerance from where it is known to be, on `MOVED_FRAMES`
//! frames running, that tag was moved (or bumped): it is ignored from then on. When more are off,
//! the camera has moved; this is reported and the homography refitted from the frames that
//! follow.

use crate::homography::{Correspondence, Homography};
use crate::tags::Sighting;
use nalgebra::Vector2;

/// Frames averaged for a fit.
pub const SETTLE_FRAMES: usize = 5;
/// Frames in a row a floor tag must be off before the camera counts as moved (one bad read is
/// not a moved camera).
pub const MOVED_FRAMES: usize = 3;
/// Default distance (m) between a floor tag's mapped and known position that means "moved".
pub const DEFAULT_TOLERANCE: f64 = 0.01;
/// Default largest RMS reprojection error (m) of a fit that is used.
pub const DEFAULT_MAX_ERROR: f64 = 0.003;
/// A tag alone off: the others must stay within this fraction of the tolerance (a camera that
/// moved shifts them all).
const OTHERS_STILL: f64 = 0.3;
/// Floor positions beyond this (m) are no room's: millimetres given for metres.
const LARGEST_ROOM: f64 = 100.0;
/// Tags in view needed to tell which one is wrong.
const NAMEABLE: usize = 6;

/// Floor tags are printed smaller than this (m): a larger size is millimetres.
const LARGEST_TAG: f64 = 1.0;

/// A floor tag as listed: its id and where its centre lies (m); with its size, its black
/// square's side (m) and the direction its top edge faces (rad from +x; +y unless listed),
/// which place its corners on the floor too.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorTag {
    /// Tag id.
    pub id: u32,
    /// Its centre on the floor (m).
    pub at: Vector2<f64>,
    /// Its black square's side (m), if listed.
    pub size: Option<f64>,
    /// Where its top edge (the "front ▲" of `camera_bridge tags`) faces (rad from +x).
    pub heading: f64,
}

impl FloorTag {
    /// Its corners on the floor in the detector's order (top-left, top-right, bottom-right,
    /// bottom-left as printed, lying face up), when its size is listed.
    pub fn corners(&self) -> Option<[Vector2<f64>; 4]> {
        let half = self.size? / 2.0;
        let front = Vector2::new(self.heading.cos(), self.heading.sin()) * half;
        let right = Vector2::new(front.y, -front.x);
        Some([
            self.at + front - right,
            self.at + front + right,
            self.at - front + right,
            self.at - front - right,
        ])
    }
}

/// Parses `100=0,0;101=1.5,0,0.06;102=1.5,1.25,0.06,90;…`: tag=x,y in metres, optionally its
/// black square's side (m) and the direction its top edge faces (degrees from +x, default 90:
/// towards +y).
pub fn parse(text: &str) -> Result<Vec<FloorTag>, String> {
    let mut out: Vec<FloorTag> = Vec::new();
    for item in text.split(';').filter(|s| !s.trim().is_empty()) {
        let expected = || format!("`{item}`: expected TAG=X,Y[,SIZE[,HEADING]] (metres, degrees)");
        let (id, xy) = item.split_once('=').ok_or_else(expected)?;
        let id: u32 = id
            .trim()
            .parse()
            .map_err(|_| format!("`{item}`: `{}` is not a tag id", id.trim()))?;
        let v: Vec<f64> = xy
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| expected())?;
        let (x, y, size, heading) = match v[..] {
            [x, y] => (x, y, None, 90.0),
            [x, y, s] => (x, y, Some(s), 90.0),
            [x, y, s, h] => (x, y, Some(s), h),
            _ => return Err(expected()),
        };
        if let Some(s) = size {
            if !(s.is_finite() && s > 0.0) {
                return Err(format!("`{item}`: a tag's size must be a positive length"));
            }
            if s >= LARGEST_TAG {
                return Err(format!(
                    "`{item}`: sizes are in metres, and a {s} m tag is no floor tag: millimetres?"
                ));
            }
        }
        if !heading.is_finite() {
            return Err(format!("`{item}`: not a finite heading"));
        }
        if !(x.is_finite() && y.is_finite()) {
            return Err(format!("`{item}`: not a finite position"));
        }
        if x.abs().max(y.abs()) > LARGEST_ROOM {
            return Err(format!(
                "`{item}`: positions are in metres, and {} m is no room's size: millimetres?",
                x.abs().max(y.abs())
            ));
        }
        if out.iter().any(|t| t.id == id) {
            return Err(format!("tag {id} is listed twice"));
        }
        out.push(FloorTag {
            id,
            at: Vector2::new(x, y),
            size,
            heading: heading.to_radians(),
        });
    }
    if out.len() < 4 {
        return Err(format!(
            "{} floor tags: a homography needs at least 4",
            out.len()
        ));
    }
    Ok(out)
}

/// What a frame changed about the calibration.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A homography was fitted: RMS and worst reprojection error (m) over the tags used, and
    /// each tag's error.
    Calibrated {
        /// RMS reprojection error (m).
        rms_m: f64,
        /// Tags used, with their error (m).
        tags: Vec<(u32, f64)>,
        /// Tags left out because they did not fit, each with its error under the fit of the
        /// others (m); ignored from now on.
        ignored: Vec<(u32, f64)>,
    },
    /// A fit failed (degenerate layout): why.
    Failed(String),
    /// A fit was refused (mirrored, or its error too large with no tag to blame alone): why,
    /// naming the tags that fit worst. Nothing is placed; the next frames are fitted again.
    Refused(String),
    /// One floor tag is off while the others stay put: it was moved. Ignored from now on.
    TagOff {
        /// The tag.
        tag: u32,
        /// How far from its known position (m).
        error_m: f64,
    },
    /// The floor tags are no longer where the homography puts them: the worst tag and its
    /// error (m). The homography is dropped until the refit.
    Moved {
        /// The tag farthest off.
        tag: u32,
        /// How far (m).
        error_m: f64,
    },
}

/// The floor tags' state.
#[derive(Debug, Clone)]
pub struct FloorTags {
    known: Vec<FloorTag>,
    tolerance: f64,
    max_error: f64,
    /// Each tag seen while settling: its image centre and corners summed, and the count.
    pending: Vec<(Seen, usize)>,
    settled_frames: usize,
    fit: Option<Homography>,
    /// Tags found wrong: neither fitted nor checked.
    ignored: Vec<u32>,
    off_frames: usize,
    /// The tag alone off on the frames running, if one is.
    off_alone: Option<u32>,
    /// Times the camera was found moved.
    pub moves: u64,
    /// Fits made.
    pub fits: u64,
}

impl FloorTags {
    /// Tags at known floor positions; `tolerance` (m) is the "moved" distance, `max_error` (m)
    /// the largest RMS reprojection error of a fit that is used.
    pub fn new(known: Vec<FloorTag>, tolerance: f64, max_error: f64) -> FloorTags {
        FloorTags {
            known,
            tolerance,
            max_error,
            pending: Vec::new(),
            settled_frames: 0,
            fit: None,
            ignored: Vec::new(),
            off_frames: 0,
            off_alone: None,
            moves: 0,
            fits: 0,
        }
    }

    /// Whether `id` is a floor tag (not a robot's).
    pub fn is_floor_tag(&self, id: u32) -> bool {
        self.known.iter().any(|t| t.id == id)
    }

    /// The current homography, if calibrated.
    pub fn homography(&self) -> Option<&Homography> {
        self.fit.as_ref()
    }

    /// Tags ignored as wrong.
    pub fn ignored(&self) -> &[u32] {
        &self.ignored
    }

    fn known(&self, id: u32) -> Option<FloorTag> {
        if self.ignored.contains(&id) {
            return None;
        }
        self.known.iter().find(|t| t.id == id).copied()
    }

    /// Takes one frame's sightings; returns what changed.
    pub fn observe(&mut self, sightings: &[Sighting]) -> Option<Event> {
        let seen: Vec<Seen> = sightings
            .iter()
            .filter_map(|s| {
                self.known(s.id).map(|floor| Seen {
                    id: s.id,
                    image: v(s.centre),
                    corners: s.corners.map(v),
                    floor,
                })
            })
            .collect();
        match self.fit {
            None => self.settle(&seen),
            Some(h) => self.check(&h, &seen),
        }
    }

    /// A frame's floor tags against the fit in use.
    fn check(&mut self, h: &Homography, seen: &[Seen]) -> Option<Event> {
        let errors: Vec<(u32, f64)> = seen
            .iter()
            .map(|t| {
                let e = h
                    .map(t.image)
                    .map(|p| (p - t.floor.at).norm())
                    .unwrap_or(f64::INFINITY);
                (t.id, e)
            })
            .collect();
        let off: Vec<&(u32, f64)> = errors.iter().filter(|e| e.1 > self.tolerance).collect();
        let Some(&&(tag, error_m)) = off.iter().max_by(|a, b| a.1.total_cmp(&b.1)) else {
            self.off_frames = 0;
            self.off_alone = None;
            return None;
        };
        // One tag off while at least three others stay put: that tag moved, not the camera.
        let still = errors
            .iter()
            .filter(|e| e.0 != tag && e.1 <= OTHERS_STILL * self.tolerance)
            .count();
        let alone = (off.len() == 1 && still + 1 == errors.len() && still >= 3).then_some(tag);
        if alone != self.off_alone {
            self.off_frames = 0;
            self.off_alone = alone;
        }
        self.off_frames += 1;
        if self.off_frames < MOVED_FRAMES {
            return None;
        }
        self.off_frames = 0;
        self.off_alone = None;
        if alone.is_some() {
            self.ignored.push(tag);
            return Some(Event::TagOff { tag, error_m });
        }
        self.fit = None;
        self.moves += 1;
        self.pending.clear();
        self.settled_frames = 0;
        Some(Event::Moved { tag, error_m })
    }

    fn settle(&mut self, seen: &[Seen]) -> Option<Event> {
        if seen.len() < 4 {
            return None;
        }
        for t in seen {
            match self.pending.iter_mut().find(|(p, _)| p.id == t.id) {
                Some((sum, n)) => {
                    sum.image += t.image;
                    for (s, c) in sum.corners.iter_mut().zip(&t.corners) {
                        *s += c;
                    }
                    *n += 1;
                }
                None => self.pending.push((*t, 1)),
            }
        }
        self.settled_frames += 1;
        if self.settled_frames < SETTLE_FRAMES {
            return None;
        }
        let tags: Vec<Seen> = self
            .pending
            .iter()
            .filter_map(|(sum, n)| {
                let n = *n as f64;
                self.known(sum.id).map(|floor| Seen {
                    id: sum.id,
                    image: sum.image / n,
                    corners: sum.corners.map(|c| c / n),
                    floor,
                })
            })
            .collect();
        self.pending.clear();
        self.settled_frames = 0;
        let fitted = match Fitted::new(&tags) {
            Ok(f) => f,
            Err(e) => return Some(Event::Failed(e)),
        };
        if let Some(why) = fitted.mirrored(&tags) {
            return Some(Event::Refused(why));
        }
        if fitted.rms <= self.max_error {
            return Some(self.accept(fitted, &tags, Vec::new()));
        }
        // Each tag left out in turn: its error under the fit of the others.
        let mut left_out: Vec<(u32, f64, f64)> = (0..tags.len())
            .filter_map(|i| {
                let others: Vec<Seen> = tags
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, t)| *t)
                    .collect();
                let f = Fitted::new(&others).ok()?;
                Some((tags[i].id, f.error_of(&tags[i]), f.rms))
            })
            .collect();
        // The one whose removal lets the others fit, if exactly one does.
        let mut by_rest = left_out.clone();
        by_rest.sort_by(|a, b| a.2.total_cmp(&b.2));
        let alone = match by_rest[..] {
            [(id, e, rest), (_, _, next), ..]
                if rest <= self.max_error && next > self.max_error =>
            {
                Some((id, e))
            }
            _ => None,
        };
        left_out.sort_by(|a, b| b.1.total_cmp(&a.1));
        let worst: Vec<String> = left_out
            .iter()
            .take(3)
            .map(|(id, e, _)| format!("tag {id} {:.1} mm off", e * 1e3))
            .collect();
        let limit = self.max_error * 1e3;
        if tags.len() >= NAMEABLE
            && let Some((id, e)) = alone
        {
            let without: Vec<Seen> = tags.iter().filter(|t| t.id != id).copied().collect();
            if let Ok(f) = Fitted::new(&without)
                && f.mirrored(&without).is_none()
            {
                self.ignored.push(id);
                return Some(self.accept(f, &without, vec![(id, e)]));
            }
        }
        Some(Event::Refused(format!(
            "reprojection error rms {:.1} mm exceeds {limit:.1} mm; under the fit of the others {}: check their positions in --floor-tags{}",
            fitted.rms * 1e3,
            worst.join(", "),
            if tags.len() < NAMEABLE {
                format!(
                    " (with {} tags in view no single one can be blamed: six or more can)",
                    tags.len()
                )
            } else {
                String::new()
            }
        )))
    }

    /// Puts `fitted` (of `tags`, without `ignored`) in use.
    fn accept(&mut self, fitted: Fitted, tags: &[Seen], ignored: Vec<(u32, f64)>) -> Event {
        self.fit = Some(fitted.h);
        self.fits += 1;
        Event::Calibrated {
            rms_m: fitted.rms,
            tags: tags.iter().map(|t| t.id).zip(fitted.residuals).collect(),
            ignored,
        }
    }
}

/// A floor tag in view: its image centre and corners (px) and where it is known to lie.
#[derive(Debug, Clone, Copy)]
struct Seen {
    id: u32,
    image: Vector2<f64>,
    corners: [Vector2<f64>; 4],
    floor: FloorTag,
}

impl Seen {
    /// Its correspondences: the centre, and the corners when the tag's size is known.
    fn points(&self) -> Vec<Correspondence> {
        let mut v = vec![Correspondence {
            image: self.image,
            floor: self.floor.at,
        }];
        if let Some(corners) = self.floor.corners() {
            v.extend(
                self.corners
                    .iter()
                    .zip(corners)
                    .map(|(&image, floor)| Correspondence { image, floor }),
            );
        }
        v
    }
}

fn v(p: [f64; 2]) -> Vector2<f64> {
    Vector2::new(p[0], p[1])
}

/// A homography fitted to tags, with each tag's residual (m).
struct Fitted {
    h: Homography,
    residuals: Vec<f64>,
    /// RMS over every point fitted (m).
    rms: f64,
}

/// The root mean square of `v`.
fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|r| r * r).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

impl Fitted {
    fn new(tags: &[Seen]) -> Result<Fitted, String> {
        let points: Vec<Correspondence> = tags.iter().flat_map(Seen::points).collect();
        let h = Homography::fit(&points).map_err(|e| e.to_string())?;
        let rms = rms(&h.residuals(&points));
        let mut f = Fitted {
            h,
            residuals: Vec::new(),
            rms,
        };
        f.residuals = tags.iter().map(|t| f.error_of(t)).collect();
        Ok(f)
    }

    /// A tag's error under the fit: the RMS over its points (m).
    fn error_of(&self, t: &Seen) -> f64 {
        rms(&self.h.residuals(&t.points()))
    }

    /// Why the fit is a mirror image, if it is: a printed tag lying face up has its corners
    /// (top-left, top-right, bottom-right, bottom-left) clockwise seen from above, so mapped to
    /// the floor their signed area is negative, whatever the camera's position or the image's
    /// orientation. A fit that maps most tags the other way round swaps left and right.
    fn mirrored(&self, tags: &[Seen]) -> Option<String> {
        let area = |t: &Seen| -> Option<f64> {
            let c: Vec<Vector2<f64>> = t
                .corners
                .iter()
                .map(|&c| self.h.map(c))
                .collect::<Option<_>>()?;
            Some((0..4).map(|i| c[i].perp(&c[(i + 1) % 4])).sum::<f64>() / 2.0)
        };
        let flipped: Vec<u32> = tags
            .iter()
            .filter(|t| area(t).is_some_and(|a| a > 0.0))
            .map(|t| t.id)
            .collect();
        (2 * flipped.len() > tags.len()).then(|| {
            format!(
                "the fit is a mirror image of the floor (tags {flipped:?} map with their corners the wrong way round): two floor tags' positions are swapped, or the layout is mislabelled; check --floor-tags"
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sighting(id: u32, u: f64, v: f64) -> Sighting {
        Sighting {
            id,
            corners: [
                [u - 5.0, v - 5.0],
                [u + 5.0, v - 5.0],
                [u + 5.0, v + 5.0],
                [u - 5.0, v + 5.0],
            ],
            centre: [u, v],
            hamming: 0,
            margin: 100.0,
        }
    }

    #[test]
    fn parses_positions_and_refuses_bad_lists() {
        let tags = parse("100=0,0; 101=1.5,0;102=1.5,1.25;103=0,1.25").unwrap();
        assert_eq!(
            (tags[1].id, tags[1].at, tags[1].size),
            (101, Vector2::new(1.5, 0.0), None)
        );
        // A size places the corners, top edge towards +y unless a heading is given.
        let tags = parse("100=0,0,0.06;101=1,0,0.06,0;102=1,1;103=0,1").unwrap();
        let c = tags[0].corners().unwrap();
        let near = |a: Vector2<f64>, x: f64, y: f64| (a - Vector2::new(x, y)).norm() < 1e-12;
        assert!(near(c[0], -0.03, 0.03) && near(c[1], 0.03, 0.03) && near(c[2], 0.03, -0.03));
        let c = tags[1].corners().unwrap();
        assert!(near(c[0], 1.03, 0.03) && near(c[3], 0.97, 0.03), "{c:?}");
        assert!(tags[2].corners().is_none());
        assert!(
            parse("100=0,0,60;101=1,0;102=1,1;103=0,1")
                .unwrap_err()
                .contains("millimetres")
        );
        assert!(
            parse("100=0,0,-0.06;101=1,0;102=1,1;103=0,1")
                .unwrap_err()
                .contains("positive")
        );
        assert!(
            parse("100=0,0,0.06,90,1;101=1,0;102=1,1;103=0,1")
                .unwrap_err()
                .contains("SIZE")
        );
        assert!(
            parse("100=0,0;101=1,0;102=1,1")
                .unwrap_err()
                .contains("at least 4")
        );
        assert!(
            parse("100=0;101=1,0;102=1,1;103=0,1")
                .unwrap_err()
                .contains("`100=0`")
        );
        assert!(
            parse("1=0,0;1=1,0;2=1,1;3=0,1")
                .unwrap_err()
                .contains("twice")
        );
        assert!(parse("x=0,0").unwrap_err().contains("not a tag id"));
    }

    #[test]
    fn fits_after_settling_and_reports_a_moved_camera() {
        // An affine camera: 400 px per metre, y up on the floor is up in the image.
        let to_image = |x: f64, y: f64| (100.0 + 400.0 * x, 600.0 - 400.0 * y);
        let known = parse("100=0,0;101=1.5,0;102=1.5,1.25;103=0,1.25;104=0.75,0.6").unwrap();
        let mut floor = FloorTags::new(known.clone(), DEFAULT_TOLERANCE, DEFAULT_MAX_ERROR);
        let frame = |shift: f64| -> Vec<Sighting> {
            known
                .iter()
                .map(|t| {
                    let (u, v) = to_image(t.at.x, t.at.y);
                    sighting(t.id, u + shift, v)
                })
                .chain([sighting(7, 300.0, 300.0)])
                .collect()
        };
        for _ in 1..SETTLE_FRAMES {
            assert_eq!(floor.observe(&frame(0.0)), None);
        }
        let Some(Event::Calibrated { rms_m, tags, .. }) = floor.observe(&frame(0.0)) else {
            panic!("no fit");
        };
        assert!(rms_m < 1e-9 && tags.len() == 5, "{rms_m} {tags:?}");
        let h = *floor.homography().unwrap();
        let p = h.map(Vector2::new(300.0, 300.0)).unwrap();
        assert!((p - Vector2::new(0.5, 0.75)).norm() < 1e-9, "{p}");
        assert!(floor.is_floor_tag(104) && !floor.is_floor_tag(7));
        // Two pixels off is 5 mm: still in place. Ten pixels (25 mm) for three frames: moved.
        assert_eq!(floor.observe(&frame(2.0)), None);
        assert_eq!(floor.observe(&frame(10.0)), None);
        assert_eq!(floor.observe(&frame(10.0)), None);
        let Some(Event::Moved { error_m, .. }) = floor.observe(&frame(10.0)) else {
            panic!("not reported");
        };
        assert!((error_m - 0.025).abs() < 1e-9 && floor.homography().is_none());
        // Refitted where the camera now is.
        for _ in 1..SETTLE_FRAMES {
            floor.observe(&frame(10.0));
        }
        assert!(matches!(
            floor.observe(&frame(10.0)),
            Some(Event::Calibrated { .. })
        ));
        assert_eq!((floor.fits, floor.moves), (2, 1));
        // Fewer than four floor tags in view: no fit at all.
        let mut few = FloorTags::new(known.clone(), DEFAULT_TOLERANCE, DEFAULT_MAX_ERROR);
        for _ in 0..2 * SETTLE_FRAMES {
            assert_eq!(few.observe(&frame(0.0)[..3]), None);
        }
    }

    /// A camera in perspective over the floor (y up on the floor is up in the image).
    fn perspective(x: f64, y: f64) -> [f64; 2] {
        let w = 1.0 + 0.05 * x + 0.02 * y;
        [
            (100.0 + 400.0 * x + 20.0 * y) / w,
            (600.0 - 400.0 * y + 10.0 * x) / w,
        ]
    }

    /// Tag `id` lying face up at floor (x, y), 6 cm wide, its top towards +y, as the camera
    /// above sees it.
    fn lying(id: u32, x: f64, y: f64) -> Sighting {
        let a = 0.03;
        Sighting {
            id,
            corners: [
                perspective(x - a, y + a),
                perspective(x + a, y + a),
                perspective(x + a, y - a),
                perspective(x - a, y - a),
            ],
            centre: perspective(x, y),
            hamming: 0,
            margin: 100.0,
        }
    }

    /// The lab's layout: three tags on each short edge, the middle ones off the middle.
    const LAYOUT: &str =
        "100=0.05,0.05;101=1.45,0.05;102=1.45,1.2;103=0.05,1.2;104=0.05,0.5;105=1.45,0.75";

    /// Settles `floor` on frames of the tags where they really are (`truth`), returning the
    /// event of the fit.
    fn settle_on(floor: &mut FloorTags, truth: &[FloorTag]) -> Option<Event> {
        let frame: Vec<Sighting> = truth.iter().map(|t| lying(t.id, t.at.x, t.at.y)).collect();
        for _ in 1..SETTLE_FRAMES {
            assert_eq!(floor.observe(&frame), None);
        }
        floor.observe(&frame)
    }

    fn floor_of(spec: &str) -> FloorTags {
        FloorTags::new(parse(spec).unwrap(), DEFAULT_TOLERANCE, DEFAULT_MAX_ERROR)
    }

    /// Two tags of one edge swapped in the list, or the whole layout listed mirrored: fits that
    /// would place every robot wrongly are refused, and nothing is calibrated. (With the middle
    /// tags at the middle of their edges the swap would fit exactly, rotating the edge's
    /// neighbourhood by half a turn: docs/camera.md asks for them off the middle.)
    #[test]
    fn swapped_and_mirrored_layouts_are_refused() {
        let truth = parse(LAYOUT).unwrap();
        let swapped =
            "100=0.05,1.2;101=1.45,0.05;102=1.45,1.2;103=0.05,0.05;104=0.05,0.5;105=1.45,0.75";
        let mirrored =
            "100=1.45,0.05;101=0.05,0.05;102=0.05,1.2;103=1.45,1.2;104=1.45,0.5;105=0.05,0.75";
        for (spec, says) in [(swapped, "tag 10"), (mirrored, "mirror")] {
            let mut floor = floor_of(spec);
            match settle_on(&mut floor, &truth) {
                Some(Event::Refused(why)) => assert!(why.contains(says), "{why}"),
                other => panic!("{spec}: {other:?}"),
            }
            assert!(floor.homography().is_none());
        }
        // The right list fits.
        let mut floor = floor_of(LAYOUT);
        let Some(Event::Calibrated { rms_m, ignored, .. }) = settle_on(&mut floor, &truth) else {
            panic!("not calibrated");
        };
        assert!(rms_m < 1e-9 && ignored.is_empty());
    }

    /// One tag listed 5 cm from where it lies: with six in view it is named and left out, the
    /// others place robots exactly; with five it cannot be told apart and the fit is refused.
    #[test]
    fn a_wrong_tag_is_named_and_left_out_or_the_fit_refused() {
        let truth = parse(LAYOUT).unwrap();
        // Off across its edge: along it, the two others of the edge could not say which of
        // the three is wrong.
        let wrong = LAYOUT.replace("105=1.45,0.75", "105=1.40,0.75");
        let mut floor = floor_of(&wrong);
        let Some(Event::Calibrated {
            rms_m,
            tags,
            ignored,
        }) = settle_on(&mut floor, &truth)
        else {
            panic!("not calibrated");
        };
        assert_eq!(ignored.len(), 1, "{ignored:?}");
        assert_eq!(ignored[0].0, 105);
        assert!((ignored[0].1 - 0.05).abs() < 1e-6, "{ignored:?}");
        assert!(rms_m < 1e-9 && tags.len() == 5);
        assert_eq!(floor.ignored(), &[105]);
        let p = floor
            .homography()
            .unwrap()
            .map(Vector2::from(perspective(0.7, 0.4)))
            .unwrap();
        assert!((p - Vector2::new(0.7, 0.4)).norm() < 1e-9);
        // Five in view (tag 104 hidden): refused, nothing placed.
        let five: Vec<FloorTag> = truth.iter().filter(|t| t.id != 104).copied().collect();
        let mut floor = floor_of(&wrong);
        match settle_on(&mut floor, &five) {
            Some(Event::Refused(why)) => {
                assert!(
                    why.contains("exceeds 3.0 mm") && why.contains("no single one"),
                    "{why}"
                )
            }
            other => panic!("{other:?}"),
        }
        assert!(floor.homography().is_none());
    }

    /// After the fit, one tag pushed 25 mm while the others stay: that tag moved, it is
    /// ignored and the fit kept; all of them shifting: the camera moved.
    #[test]
    fn a_moved_tag_is_told_from_a_moved_camera() {
        let truth = parse(LAYOUT).unwrap();
        let mut floor = floor_of(LAYOUT);
        assert!(matches!(
            settle_on(&mut floor, &truth),
            Some(Event::Calibrated { .. })
        ));
        let frame = |dx: f64, only: Option<u32>| -> Vec<Sighting> {
            truth
                .iter()
                .map(|t| {
                    let d = if only.is_none_or(|o| o == t.id) {
                        dx
                    } else {
                        0.0
                    };
                    lying(t.id, t.at.x + d, t.at.y)
                })
                .collect()
        };
        for _ in 1..MOVED_FRAMES {
            assert_eq!(floor.observe(&frame(0.025, Some(102))), None);
        }
        let Some(Event::TagOff { tag, error_m }) = floor.observe(&frame(0.025, Some(102))) else {
            panic!("not told");
        };
        assert!(tag == 102 && (error_m - 0.025).abs() < 1e-6);
        assert!(floor.homography().is_some() && floor.moves == 0);
        // It is not checked any more; a shift of the whole view is the camera.
        for _ in 0..5 {
            assert_eq!(floor.observe(&frame(0.025, Some(102))), None);
        }
        for _ in 1..MOVED_FRAMES {
            assert_eq!(floor.observe(&frame(0.02, None)), None);
        }
        assert!(matches!(
            floor.observe(&frame(0.02, None)),
            Some(Event::Moved { .. })
        ));
        assert_eq!(floor.moves, 1);
    }

    #[test]
    fn millimetres_are_refused() {
        let e = parse("100=50,50;101=1450,50;102=1450,1200;103=50,1200").unwrap_err();
        assert!(e.contains("millimetres"), "{e}");
    }

    /// Image points with a deterministic ±`px` error (a hash of the point), as corners and
    /// centres a detector reads with noise.
    fn jittered(mut s: Sighting, px: f64, seed: u64) -> Sighting {
        let mut k = (s.id as u64 + 1000 * seed) * 0x9E37_79B9_7F4A_7C15;
        let mut jitter = |p: &mut [f64; 2]| {
            for c in p.iter_mut() {
                k = k
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                *c += px * ((k >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0);
            }
        };
        s.corners.iter_mut().for_each(&mut jitter);
        jitter(&mut s.centre);
        s
    }

    /// With the tags' size listed, their corners join the fit: exact without noise, closer to
    /// the truth than the centres alone with it (four tags in view), and a tag listed facing
    /// the wrong way is named and left out.
    #[test]
    fn corners_join_the_fit_when_the_size_is_listed() {
        let four = "100=0.05,0.05;101=1.45,0.05;102=1.45,1.2;103=0.05,1.2";
        let sized = four.replace(";", ",0.06;") + ",0.06";
        let truth = parse(&sized).unwrap();
        let mut floor = floor_of(&sized);
        let Some(Event::Calibrated { rms_m, .. }) = settle_on(&mut floor, &truth) else {
            panic!("not calibrated");
        };
        assert!(rms_m < 1e-9, "{rms_m}");
        // Half a pixel of noise (about 1.3 mm): the error over the floor, centres vs corners.
        let worst = |spec: &str, seed: u64| -> f64 {
            let mut floor = floor_of(spec);
            let frame: Vec<Sighting> = truth
                .iter()
                .map(|t| jittered(lying(t.id, t.at.x, t.at.y), 0.5, seed))
                .collect();
            for _ in 1..SETTLE_FRAMES {
                floor.observe(&frame);
            }
            assert!(matches!(
                floor.observe(&frame),
                Some(Event::Calibrated { .. })
            ));
            let h = floor.homography().unwrap();
            (0..=10)
                .flat_map(|i| {
                    (0..=10).map(move |j| (0.05 + 0.14 * i as f64, 0.05 + 0.115 * j as f64))
                })
                .map(|(x, y)| {
                    (h.map(Vector2::from(perspective(x, y))).unwrap() - Vector2::new(x, y)).norm()
                })
                .fold(0.0, f64::max)
        };
        // Averaged over noise draws (one draw can favour either).
        let mean = |spec: &str| (0..32).map(|seed| worst(spec, seed)).sum::<f64>() / 32.0;
        let (centres, corners) = (mean(four), mean(&sized));
        assert!(
            corners < 0.7 * centres,
            "corners {corners} m, centres {centres} m"
        );
        // Six tags, one listed facing +x while it faces +y: its corners do not fit.
        let layout: String = LAYOUT
            .split(';')
            .map(|t| format!("{t},0.06"))
            .collect::<Vec<_>>()
            .join(";");
        let truth = parse(&layout).unwrap();
        let turned = layout.replace("105=1.45,0.75,0.06", "105=1.45,0.75,0.06,0");
        let mut floor = floor_of(&turned);
        let Some(Event::Calibrated { ignored, .. }) = settle_on(&mut floor, &truth) else {
            panic!("not calibrated");
        };
        assert_eq!(ignored.iter().map(|i| i.0).collect::<Vec<_>>(), vec![105]);
    }
}
