//! Frames from a file, so recorded footage replays through detection: YUV4MPEG2 (`.y4m`, the
//! luma plane of every frame; any chroma layout) or a stream of binary PGM images (`P5`, one
//! after the other in one file, 8-bit). Frames come at the file's own rate (the Y4M header's
//! `F`, or `--fps`) on absolute deadlines, or as fast as the detector takes them; either way
//! each is stamped when it is delivered, as a live camera's would be. A frame the file cuts
//! short is a bad frame: counted and dropped. Damage does not lose the rest: a Y4M frame whose
//! `FRAME` marker is broken is dropped and reading goes on at the next marker; in a PGM stream
//! the size is the one most frames have had so far, so a first frame of another size costs
//! one frame, not all the others.

use crate::frame_source::{FrameSource, Poll};
use crate::gray::GrayFrame;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// The container.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Container {
    Y4m { chroma_bytes: usize },
    Pgm,
}

/// A video file being read.
pub struct VideoFile {
    path: PathBuf,
    reader: BufReader<std::fs::File>,
    container: Container,
    width: usize,
    height: usize,
    /// Frame period (ns); None: as fast as possible.
    period_ns: Option<u64>,
    sequence: u64,
    start_ns: Option<u64>,
    ended: bool,
    /// Y4M: the next frame's marker line was already read while resynchronising.
    marker_read: bool,
    /// PGM: the sizes seen, with how many frames had each.
    sizes: Vec<((usize, usize), u64)>,
}

/// The longest a Y4M frame marker line may be (its parameters included).
const MARKER_LINE: usize = 1024;

fn header_error(path: &Path, what: impl std::fmt::Display) -> String {
    format!("{}: {what}", path.display())
}

/// Reads one whitespace-delimited PGM header token, skipping `#` comments.
fn pgm_token(r: &mut impl BufRead) -> std::io::Result<Option<String>> {
    let mut token = String::new();
    let mut byte = [0u8; 1];
    loop {
        if r.read(&mut byte)? == 0 {
            return Ok((!token.is_empty()).then_some(token));
        }
        let c = byte[0];
        if c == b'#' && token.is_empty() {
            let mut skip = Vec::new();
            r.read_until(b'\n', &mut skip)?;
        } else if c.is_ascii_whitespace() {
            if !token.is_empty() {
                return Ok(Some(token));
            }
        } else {
            token.push(c as char);
        }
    }
}

/// Reads as much of `buf` as the file holds; the count read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

impl VideoFile {
    /// Opens `path`; `fps` overrides the file's rate, `fast` ignores it.
    pub fn open(path: &Path, fps: Option<f64>, fast: bool) -> Result<VideoFile, String> {
        let file = std::fs::File::open(path)
            .map_err(|e| format!("cannot open {}: {e}", path.display()))?;
        let mut reader = BufReader::new(file);
        let head = reader.fill_buf().map_err(|e| header_error(path, e))?;
        if head.len() < 2 {
            return Err(header_error(
                path,
                "empty file, expected a Y4M or PGM video",
            ));
        }
        let magic = [head[0], head[1]];
        let (container, width, height, file_fps) = if &magic == b"YU" {
            let mut line = String::new();
            reader
                .read_line(&mut line)
                .map_err(|e| header_error(path, e))?;
            let mut fields = line.split_ascii_whitespace();
            if fields.next() != Some("YUV4MPEG2") {
                return Err(header_error(path, "line 1: expected a YUV4MPEG2 header"));
            }
            let (mut w, mut h, mut rate, mut chroma) =
                (0usize, 0usize, None, "420jpeg".to_string());
            for f in fields {
                let (key, value) = f.split_at(1);
                match key {
                    "W" => {
                        w = value
                            .parse()
                            .map_err(|_| header_error(path, format!("line 1: bad width `{f}`")))?
                    }
                    "H" => {
                        h = value
                            .parse()
                            .map_err(|_| header_error(path, format!("line 1: bad height `{f}`")))?
                    }
                    "F" => {
                        let (n, d) = value
                            .split_once(':')
                            .ok_or_else(|| header_error(path, format!("line 1: bad rate `{f}`")))?;
                        let (n, d): (f64, f64) = (
                            n.parse().map_err(|_| {
                                header_error(path, format!("line 1: bad rate `{f}`"))
                            })?,
                            d.parse().map_err(|_| {
                                header_error(path, format!("line 1: bad rate `{f}`"))
                            })?,
                        );
                        if n > 0.0 && d > 0.0 {
                            rate = Some(n / d);
                        }
                    }
                    "C" => chroma = value.to_string(),
                    _ => {}
                }
            }
            if w == 0 || h == 0 {
                return Err(header_error(path, "line 1: the Y4M header needs W and H"));
            }
            let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
            let chroma_bytes = match chroma.as_str() {
                c if c.starts_with("420") => 2 * cw * ch,
                c if c.starts_with("422") => 2 * cw * h,
                c if c.starts_with("444") && !c.contains("alpha") => 2 * w * h,
                "mono" => 0,
                other => {
                    return Err(header_error(
                        path,
                        format!("line 1: unsupported chroma `C{other}` (420*, 422, 444, mono)"),
                    ));
                }
            };
            (Container::Y4m { chroma_bytes }, w, h, rate)
        } else if &magic == b"P5" {
            // The first image's size is the stream's; its header is read again with the frame.
            (Container::Pgm, 0, 0, None)
        } else {
            return Err(header_error(
                path,
                "not a video this reads (expected YUV4MPEG2 or binary PGM `P5` frames)",
            ));
        };
        let rate = if fast { None } else { fps.or(file_fps) };
        if !fast && rate.is_none() {
            return Err(header_error(
                path,
                "the file gives no frame rate: pass --fps, or --fast",
            ));
        }
        Ok(VideoFile {
            path: path.to_path_buf(),
            reader,
            container,
            width,
            height,
            period_ns: rate.map(|r| (1e9 / r) as u64),
            sequence: 0,
            start_ns: None,
            ended: false,
            marker_read: false,
            sizes: Vec::new(),
        })
    }

    /// Y4M: skips to just past the next `FRAME` marker line; false at the end of the file.
    fn resync(&mut self) -> std::io::Result<bool> {
        let mut window = [0u8; 6];
        let mut byte = [0u8; 1];
        loop {
            if self.reader.read(&mut byte)? == 0 {
                return Ok(false);
            }
            window.rotate_left(1);
            window[5] = byte[0];
            if &window[..5] == b"FRAME" && (window[5] == b'\n' || window[5] == b' ') {
                if window[5] == b' ' {
                    let mut rest = Vec::new();
                    (&mut self.reader)
                        .take(MARKER_LINE as u64)
                        .read_until(b'\n', &mut rest)?;
                }
                return Ok(true);
            }
        }
    }

    /// Reads the next frame's pixels into `frame`; `Ok(false)` at the end.
    fn read(&mut self, frame: &mut GrayFrame) -> Result<bool, Poll> {
        let bad = |why: String| Poll::Bad(why);
        match self.container {
            Container::Y4m { chroma_bytes } => {
                let path = self.path.clone();
                let io = |e: std::io::Error| Poll::Gone(format!("{}: {e}", path.display()));
                if !std::mem::take(&mut self.marker_read) {
                    let mut line = Vec::new();
                    let n = (&mut self.reader)
                        .take(MARKER_LINE as u64)
                        .read_until(b'\n', &mut line)
                        .map_err(io)?;
                    if n == 0 {
                        return Ok(false);
                    }
                    if !(line.starts_with(b"FRAME") && matches!(line.get(5), Some(b'\n' | b' '))) {
                        // Damaged: this frame is lost, the next marker starts the next one.
                        self.sequence += 1;
                        let found = self.resync().map_err(io)?;
                        self.marker_read = found;
                        self.ended = !found;
                        return Err(bad(format!(
                            "frame {}: no FRAME marker; {}",
                            self.sequence,
                            if found {
                                "reading goes on at the next one"
                            } else {
                                "none follows"
                            }
                        )));
                    }
                }
                frame.pixels.resize(self.width * self.height, 0);
                let got = read_full(&mut self.reader, &mut frame.pixels)
                    .map_err(|e| Poll::Gone(format!("{}: {e}", self.path.display())))?;
                let mut chroma = vec![0u8; chroma_bytes];
                let got_chroma = read_full(&mut self.reader, &mut chroma)
                    .map_err(|e| Poll::Gone(format!("{}: {e}", self.path.display())))?;
                if got < frame.pixels.len() || got_chroma < chroma_bytes {
                    self.ended = true;
                    return Err(bad(format!(
                        "frame {} is truncated: the file ends inside it",
                        self.sequence + 1
                    )));
                }
            }
            Container::Pgm => {
                let io = |e: std::io::Error| Poll::Gone(format!("{}: {e}", self.path.display()));
                let Some(magic) = pgm_token(&mut self.reader).map_err(io)? else {
                    return Ok(false);
                };
                let number = |t: Option<String>| t.and_then(|t| t.parse::<usize>().ok());
                let w = number(pgm_token(&mut self.reader).map_err(io)?);
                let h = number(pgm_token(&mut self.reader).map_err(io)?);
                let max = number(pgm_token(&mut self.reader).map_err(io)?);
                let (Some(w), Some(h), Some(max)) = (w, h, max) else {
                    self.ended = true;
                    return Err(bad(format!("frame {}: bad PGM header", self.sequence + 1)));
                };
                if magic != "P5" || max == 0 || max > 255 {
                    self.ended = true;
                    return Err(bad(format!(
                        "frame {}: not an 8-bit binary PGM (`{magic}`, maxval {max})",
                        self.sequence + 1
                    )));
                }
                frame.pixels.resize(w * h, 0);
                let got = read_full(&mut self.reader, &mut frame.pixels).map_err(io)?;
                if got < w * h {
                    self.ended = true;
                    return Err(bad(format!(
                        "frame {} is truncated: the file ends inside it",
                        self.sequence + 1
                    )));
                }
                // The stream's size is the one most frames have had (the earliest on a tie).
                match self.sizes.iter_mut().find(|s| s.0 == (w, h)) {
                    Some(s) => s.1 += 1,
                    None => self.sizes.push(((w, h), 1)),
                }
                let most = self
                    .sizes
                    .iter()
                    .rev()
                    .max_by_key(|s| s.1)
                    .map(|s| s.0)
                    .unwrap_or((w, h));
                if most != (self.width, self.height) && self.width != 0 {
                    bus::say!(
                        "camera_bridge: {}: most frames so far are {}×{}, not {}×{}: taking that size",
                        self.path.display(),
                        most.0,
                        most.1,
                        self.width,
                        self.height
                    );
                }
                (self.width, self.height) = most;
                if (w, h) != (self.width, self.height) {
                    self.sequence += 1;
                    return Err(bad(format!(
                        "frame {} is {w}×{h}, the stream {}×{}",
                        self.sequence, self.width, self.height
                    )));
                }
            }
        }
        Ok(true)
    }
}

impl FrameSource for VideoFile {
    fn poll(&mut self, frame: &mut GrayFrame) -> Poll {
        if self.ended {
            return Poll::End;
        }
        match self.read(frame) {
            Ok(false) => {
                self.ended = true;
                return Poll::End;
            }
            Err(p) => return p,
            Ok(true) => {}
        }
        self.sequence += 1;
        let now = bus::now_ns();
        let start = *self.start_ns.get_or_insert(now);
        let due = self
            .period_ns
            .map_or(now, |p| start + (self.sequence - 1) * p);
        bus::clock::sleep_until(due);
        frame.sequence = self.sequence;
        frame.capture_ns = due.max(now);
        frame.width = self.width;
        frame.height = self.height;
        Poll::Frame
    }

    fn describe(&self) -> String {
        format!(
            "{} ({}×{}{}, {})",
            self.path.display(),
            self.width,
            self.height,
            match self.container {
                Container::Y4m { .. } => " Y4M",
                Container::Pgm => " PGM",
            },
            match self.period_ns {
                Some(p) => format!("{:.1} frames/s", 1e9 / p as f64),
                None => "as fast as possible".into(),
            }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pgm(w: usize, h: usize, value: u8) -> Vec<u8> {
        let mut b = format!("P5\n# a comment\n{w} {h}\n255\n").into_bytes();
        b.extend(std::iter::repeat_n(value, w * h));
        b
    }

    fn drain(v: &mut VideoFile) -> Vec<Result<(u64, usize, usize, u8), String>> {
        let mut out = Vec::new();
        let mut f = GrayFrame {
            sequence: 0,
            capture_ns: 0,
            width: 0,
            height: 0,
            pixels: Vec::new(),
        };
        loop {
            match v.poll(&mut f) {
                Poll::Frame => out.push(Ok((f.sequence, f.width, f.height, f.pixels[0]))),
                Poll::Bad(why) => out.push(Err(why)),
                Poll::End => return out,
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn pgm_streams_and_y4m_give_their_frames_and_bad_ones_are_reported() {
        let dir = std::env::temp_dir().join(format!("video-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Two good frames, one of another size, one cut short.
        let p = dir.join("a.pgm");
        let mut b = [pgm(4, 3, 10), pgm(4, 3, 20), pgm(5, 3, 30), pgm(4, 3, 40)].concat();
        b.truncate(b.len() - 2);
        std::fs::write(&p, &b).unwrap();
        let mut v = VideoFile::open(&p, None, true).unwrap();
        let got = drain(&mut v);
        assert_eq!(got[0], Ok((1, 4, 3, 10)));
        assert_eq!(got[1], Ok((2, 4, 3, 20)));
        assert!(
            got[2]
                .as_ref()
                .unwrap_err()
                .contains("is 5×3, the stream 4×3"),
            "{got:?}"
        );
        assert!(
            got[3].as_ref().unwrap_err().contains("truncated"),
            "{got:?}"
        );
        assert_eq!(got.len(), 4);
        // No rate in a PGM stream: --fps or --fast is needed.
        assert!(
            VideoFile::open(&p, None, false)
                .err()
                .unwrap()
                .contains("--fps")
        );
        // Y4M, 4:2:0: the luma plane of each frame, at the header's rate.
        let y = dir.join("b.y4m");
        let mut b = b"YUV4MPEG2 W4 H2 F50:1 Ip A1:1 C420jpeg\n".to_vec();
        for k in 0..3u8 {
            b.extend_from_slice(b"FRAME\n");
            b.extend([k + 1; 8]);
            b.extend([128u8; 4]);
        }
        std::fs::write(&y, &b).unwrap();
        let mut v = VideoFile::open(&y, None, false).unwrap();
        assert!(v.describe().contains("50.0 frames/s"), "{}", v.describe());
        let t0 = bus::now_ns();
        let got = drain(&mut v);
        assert_eq!(got, [Ok((1, 4, 2, 1)), Ok((2, 4, 2, 2)), Ok((3, 4, 2, 3))]);
        // Three frames at 50 Hz: the third is due 40 ms after the first.
        assert!(bus::now_ns() - t0 >= 40_000_000);
        // Not a video at all; an unreadable header.
        let z = dir.join("c.txt");
        std::fs::write(&z, b"hello").unwrap();
        assert!(
            VideoFile::open(&z, None, true)
                .err()
                .unwrap()
                .contains("c.txt")
        );
        std::fs::write(&z, b"YUV4MPEG2 W4 F30:1\n").unwrap();
        assert!(
            VideoFile::open(&z, None, true)
                .err()
                .unwrap()
                .contains("needs W and H")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Damage costs the damaged frame only: a broken Y4M marker, a PGM stream whose first frame
    /// has another size.
    #[test]
    fn reading_goes_on_after_damage() {
        let dir = std::env::temp_dir().join(format!("video-damage-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let y = dir.join("d.y4m");
        let mut b = b"YUV4MPEG2 W4 H2 F50:1 C420jpeg\n".to_vec();
        for k in 0..5u8 {
            // Frame 2's marker damaged; frame 4's carries a parameter.
            b.extend_from_slice(match k {
                1 => b"FRXME\n".as_slice(),
                3 => b"FRAME Ixyz\n".as_slice(),
                _ => b"FRAME\n".as_slice(),
            });
            b.extend([k + 1; 8]);
            b.extend([128u8; 4]);
        }
        std::fs::write(&y, &b).unwrap();
        let got = drain(&mut VideoFile::open(&y, None, true).unwrap());
        assert_eq!(got.len(), 5, "{got:?}");
        assert_eq!(got[0], Ok((1, 4, 2, 1)));
        assert!(
            got[1]
                .as_ref()
                .unwrap_err()
                .contains("frame 2: no FRAME marker")
        );
        assert_eq!(
            got[2..],
            [Ok((3, 4, 2, 3)), Ok((4, 4, 2, 4)), Ok((5, 4, 2, 5))]
        );
        // A marker damaged with nothing after: the end.
        let mut cut = b.clone();
        let at = b.len() - 12 - 6;
        cut[at] = b'X';
        std::fs::write(&y, &cut).unwrap();
        let got = drain(&mut VideoFile::open(&y, None, true).unwrap());
        assert!(
            got.last()
                .unwrap()
                .as_ref()
                .unwrap_err()
                .contains("none follows"),
            "{got:?}"
        );
        // PGM: one odd first frame, then the stream's size.
        let p = dir.join("e.pgm");
        std::fs::write(
            &p,
            [pgm(2, 2, 9), pgm(4, 3, 10), pgm(4, 3, 20), pgm(4, 3, 30)].concat(),
        )
        .unwrap();
        let got = drain(&mut VideoFile::open(&p, None, true).unwrap());
        assert_eq!(got[0], Ok((1, 2, 2, 9)));
        assert!(
            got[1]
                .as_ref()
                .unwrap_err()
                .contains("is 4×3, the stream 2×2"),
            "{got:?}"
        );
        assert_eq!(got[2..], [Ok((3, 4, 3, 20)), Ok((4, 4, 3, 30))]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
