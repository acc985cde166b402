//! The compact binary detection datagram, for detectors that would rather not format JSON at
//! camera rate. Little-endian, fixed records, the same content as the JSON forms:
//!
//! ```text
//! offset size  field
//!  0      4    magic "PMD1"
//!  4      1    kind: 0 markers in arena metres, 1 pixels with a heading angle, 2 pixels with corners
//!  5      1    flags: bit 0 set = capture_ns is valid, bit 1 set = a session follows the
//!              header (other bits must be 0)
//!  6      2    count of records (u16)
//!  8      8    frame number (u64)
//! 16      8    capture_ns (u64, CLOCK_MONOTONIC of this host; ignored unless flag bit 0)
//! 24      8    session (u64), only with flag bit 1 (older detectors send none)
//! 24/32   …    count records, f32 values:
//!              kind 0: id u32, x, y, theta, quality                         20 bytes
//!              kind 1: id u32, u, v, angle, quality                         20 bytes
//!              kind 2: id u32, u0, v0, u1, v1, u2, v2, u3, v3, quality      40 bytes
//! ```
//!
//! The length must be exactly 24 (32 with a session) + count × record size.

use crate::detection::{Detection, Marker, PixelMarker};

/// First bytes of a compact datagram (JSON cannot start with them).
pub const MAGIC: &[u8; 4] = b"PMD1";
const HEADER: usize = 24;
const SESSION: usize = 8;
const HAS_STAMP: u8 = 1;
const HAS_SESSION: u8 = 2;

const METRIC: u8 = 0;
const PIXEL_ANGLE: u8 = 1;
const PIXEL_CORNERS: u8 = 2;

fn record_size(kind: u8) -> Option<usize> {
    match kind {
        METRIC | PIXEL_ANGLE => Some(20),
        PIXEL_CORNERS => Some(40),
        _ => None,
    }
}

/// Parses a compact datagram; the error says what is wrong.
pub fn parse(b: &[u8]) -> Result<Detection, String> {
    if b.len() < HEADER || &b[..4] != MAGIC {
        return Err(format!(
            "compact datagram: {} bytes, a header needs {HEADER}",
            b.len()
        ));
    }
    let (kind, flags) = (b[4], b[5]);
    let count = u16::from_le_bytes([b[6], b[7]]) as usize;
    let u64_at = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
    let size = record_size(kind).ok_or_else(|| format!("compact datagram: unknown kind {kind}"))?;
    if flags & !(HAS_STAMP | HAS_SESSION) != 0 {
        return Err(format!("compact datagram: unknown flags {flags:#04x}"));
    }
    let records = if flags & HAS_SESSION != 0 {
        HEADER + SESSION
    } else {
        HEADER
    };
    let expected = records + count * size;
    if b.len() != expected {
        return Err(format!(
            "compact datagram: {} bytes, expected {expected} for {count} records of kind {kind}",
            b.len()
        ));
    }
    let mut d = Detection {
        frame: u64_at(8),
        // The length was checked: a flagged session is there.
        session: (flags & HAS_SESSION != 0).then(|| u64_at(HEADER)),
        capture_ns: (flags & HAS_STAMP != 0).then(|| u64_at(16)),
        markers: Vec::new(),
        pixels: Vec::new(),
    };
    for r in b[records..].chunks_exact(size) {
        let id = u32::from_le_bytes(r[..4].try_into().expect("4 bytes"));
        let f: Vec<f64> = r[4..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")) as f64)
            .collect();
        match kind {
            METRIC => d.markers.push(Marker {
                id,
                x: f[0],
                y: f[1],
                theta: f[2],
                quality: f[3],
            }),
            PIXEL_ANGLE => d.pixels.push(PixelMarker {
                id,
                u: Some(f[0]),
                v: Some(f[1]),
                angle: Some(f[2]),
                corners: None,
                quality: f[3],
            }),
            _ => d.pixels.push(PixelMarker {
                id,
                u: None,
                v: None,
                angle: None,
                corners: Some([[f[0], f[1]], [f[2], f[3]], [f[4], f[5]], [f[6], f[7]]]),
                quality: f[8],
            }),
        }
    }
    Ok(d)
}

/// Encodes a detection compactly: metric markers only, or pixel markers that all carry an angle
/// with their centre, or all carry corners.
pub fn encode(d: &Detection) -> Result<Vec<u8>, String> {
    let kind = match (d.markers.is_empty(), d.pixels.is_empty()) {
        (false, true) => METRIC,
        (true, false) if d.pixels.iter().all(|p| p.corners.is_some()) => PIXEL_CORNERS,
        (true, false)
            if d.pixels
                .iter()
                .all(|p| p.angle.is_some() && p.u.is_some() && p.v.is_some()) =>
        {
            PIXEL_ANGLE
        }
        (true, true) => METRIC,
        _ => return Err("a compact datagram holds one kind of record".into()),
    };
    let count = d.markers.len() + d.pixels.len();
    let count16 = u16::try_from(count).map_err(|_| format!("{count} records are too many"))?;
    let mut b = Vec::with_capacity(HEADER + SESSION + count * record_size(kind).unwrap_or(40));
    b.extend_from_slice(MAGIC);
    b.push(kind);
    let stamp = if d.capture_ns.is_some() { HAS_STAMP } else { 0 };
    let session = if d.session.is_some() { HAS_SESSION } else { 0 };
    b.push(stamp | session);
    b.extend_from_slice(&count16.to_le_bytes());
    b.extend_from_slice(&d.frame.to_le_bytes());
    b.extend_from_slice(&d.capture_ns.unwrap_or(0).to_le_bytes());
    if let Some(s) = d.session {
        b.extend_from_slice(&s.to_le_bytes());
    }
    let mut put = |id: u32, values: &[f64]| {
        b.extend_from_slice(&id.to_le_bytes());
        for v in values {
            b.extend_from_slice(&(*v as f32).to_le_bytes());
        }
    };
    for m in &d.markers {
        put(m.id, &[m.x, m.y, m.theta, m.quality]);
    }
    for p in &d.pixels {
        match (kind, p.corners) {
            (PIXEL_CORNERS, Some(c)) => put(
                p.id,
                &[
                    c[0][0], c[0][1], c[1][0], c[1][1], c[2][0], c[2][1], c[3][0], c[3][1],
                    p.quality,
                ],
            ),
            _ => put(
                p.id,
                &[
                    p.u.unwrap_or(f64::NAN),
                    p.v.unwrap_or(f64::NAN),
                    p.angle.unwrap_or(f64::NAN),
                    p.quality,
                ],
            ),
        }
    }
    Ok(b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn pixel(id: u32, corners: bool) -> PixelMarker {
        PixelMarker {
            id,
            u: (!corners).then_some(412.5),
            v: (!corners).then_some(230.25),
            angle: (!corners).then_some(-0.5),
            corners: corners.then_some([
                [400.0, 220.0],
                [420.0, 221.0],
                [421.0, 241.0],
                [401.5, 240.0],
            ]),
            quality: 0.75,
        }
    }

    #[test]
    fn every_kind_round_trips_through_the_documented_layout() {
        let metric = Detection {
            frame: 1234,
            session: None,
            capture_ns: Some(5_678_901_234),
            markers: vec![Marker {
                id: 17,
                x: 0.5,
                y: 0.8125,
                theta: 1.5,
                quality: 1.0,
            }],
            pixels: vec![],
        };
        let b = encode(&metric).unwrap();
        // Header fields at their documented offsets.
        assert_eq!(&b[..4], b"PMD1");
        assert_eq!((b[4], b[5]), (0, 1));
        assert_eq!(u16::from_le_bytes([b[6], b[7]]), 1);
        assert_eq!(u64::from_le_bytes(b[8..16].try_into().unwrap()), 1234);
        assert_eq!(
            u64::from_le_bytes(b[16..24].try_into().unwrap()),
            5_678_901_234
        );
        assert_eq!(u32::from_le_bytes(b[24..28].try_into().unwrap()), 17);
        assert_eq!(f32::from_le_bytes(b[28..32].try_into().unwrap()), 0.5);
        assert_eq!(b.len(), 24 + 20);
        // Values chosen exact in f32, so the round trip is exact.
        assert_eq!(parse(&b).unwrap(), metric);
        for corners in [false, true] {
            let d = Detection {
                frame: 9,
                session: None,
                capture_ns: None,
                markers: vec![],
                pixels: vec![pixel(4, corners), pixel(5, corners)],
            };
            let b = encode(&d).unwrap();
            assert_eq!(b.len(), 24 + 2 * if corners { 40 } else { 20 });
            assert_eq!(parse(&b).unwrap(), d);
            // And through the general entry point.
            assert_eq!(crate::datagram::parse(&b).unwrap(), d);
        }
        // With a session: 8 more bytes after the header, flag bit 1.
        let with_session = Detection {
            session: Some(0x0123_4567_89ab_cdef),
            ..metric.clone()
        };
        let b = encode(&with_session).unwrap();
        assert_eq!((b.len(), b[5]), (32 + 20, 0b11));
        assert_eq!(
            u64::from_le_bytes(b[24..32].try_into().unwrap()),
            0x0123_4567_89ab_cdef
        );
        assert_eq!(parse(&b).unwrap(), with_session);
        // Flagged but missing: the length says so.
        let mut short = encode(&metric).unwrap();
        short[5] |= 2;
        assert!(parse(&short).unwrap_err().contains("expected 52"));
        let mixed = Detection {
            frame: 1,
            session: None,
            capture_ns: None,
            markers: vec![],
            pixels: vec![pixel(1, true), pixel(2, false)],
        };
        assert!(encode(&mixed).is_err());
    }

    #[test]
    fn malformed_datagrams_are_errors_that_say_why() {
        let d = Detection {
            frame: 3,
            session: None,
            capture_ns: None,
            markers: vec![],
            pixels: vec![pixel(1, true)],
        };
        let b = encode(&d).unwrap();
        assert!(
            parse(&b[..b.len() - 1])
                .unwrap_err()
                .contains("expected 64")
        );
        assert!(parse(&b[..10]).unwrap_err().contains("header"));
        let mut k = b.clone();
        k[4] = 7;
        assert!(parse(&k).unwrap_err().contains("unknown kind 7"));
        let mut f = b.clone();
        f[5] = 0x80;
        assert!(parse(&f).unwrap_err().contains("flags"));
        // A non-finite metric value is refused by the general parser, as for JSON.
        let mut m = encode(&Detection {
            frame: 1,
            session: None,
            capture_ns: None,
            markers: vec![Marker {
                id: 1,
                x: 0.0,
                y: 0.0,
                theta: 0.0,
                quality: 1.0,
            }],
            pixels: vec![],
        })
        .unwrap();
        m[28..32].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(
            crate::datagram::parse(&m)
                .unwrap_err()
                .contains("non-finite")
        );
        // Random bytes behind the magic: errors or detections, never a panic.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..20_000 {
            let n = rng.random_range(0..200usize);
            let mut b: Vec<u8> = MAGIC.to_vec();
            b.extend((0..n).map(|_| rng.random::<u8>()));
            if rng.random_bool(0.5) && b.len() > 8 {
                b[4] = rng.random_range(0..3);
                b[5] = 0;
                let count = ((b.len() - 8).saturating_sub(16) / 20) as u16;
                b[6..8].copy_from_slice(&count.to_le_bytes());
            }
            let _ = crate::datagram::parse(&b);
        }
    }
}
