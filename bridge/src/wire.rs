//! The bytes a bridge puts on Zenoh for one bus sample: the payload exactly as it lies in shared
//! memory (the `#[repr(C)]` types are plain data), behind a header that lets the receiver refuse
//! what it must not publish on its own bus:
//!
//! | bytes | field |
//! |---|---|
//! | 4 | magic `PMZB` |
//! | 2 | byte-order mark 0x0102, in the sender's order (the payload is in that order too) |
//! | 2 | wire version ([`VERSION`]) |
//! | 2 | length n of the payload's type name |
//! | n | the type name, as its bus service checks it (`perimeter::WheelCommand/2`: the name carries the layout's version) |
//! | 2 | length m of the sending bridge's name |
//! | m | that name: whose clock the payload's stamps are on ([`crate::clocks`]) |
//! | 4 | payload length |
//! | … | the payload: the sample, or for a plan or guard profile its header then its items |
//!
//! Hosts of another byte order are refused, not converted: the types hold no byte-order
//! information to convert by, and every lab PC is little-endian. A sample whose type name,
//! length or item count does not match what this build's bus carries is refused and counted
//! ([`WireError`]); nothing refused is ever published.

use bus::Sliced;
use bus::image::{ImageHeader, MAX_IMAGE_BYTES, image_format};
use iceoryx2::prelude::ZeroCopySend;
use std::mem::size_of;

/// First bytes of every frame.
pub const MAGIC: [u8; 4] = *b"PMZB";
/// The frame layout's version.
pub const VERSION: u16 = 2;
/// The byte-order mark as written.
const ORDER: u16 = 0x0102;

/// Why a frame was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// Shorter than its header says.
    #[error("frame of {0} bytes is truncated")]
    Truncated(usize),
    /// Not a bridge frame.
    #[error("not a Perimeter bridge frame (magic {0:02x?})")]
    Magic([u8; 4]),
    /// From a host of the other byte order.
    #[error("frame from a host of the other byte order")]
    ByteOrder,
    /// Another frame layout.
    #[error("frame version {0}, this build reads version {VERSION}")]
    Version(u16),
    /// A sender's name that is not UTF-8.
    #[error("the sender's name is not UTF-8")]
    Origin,
    /// Another payload type (or another version of it).
    #[error("payload type {got:?}, expected {expected:?}")]
    Type {
        /// What the frame says.
        got: String,
        /// What the channel carries.
        expected: &'static str,
    },
    /// The payload's size is not the type's.
    #[error("payload of {got} bytes, expected {expected}")]
    Size {
        /// What the frame carries.
        got: usize,
        /// What the type needs.
        expected: usize,
    },
    /// An image in a pixel format the image channel does not carry.
    #[error("image format {0}, the image channel carries 8-bit grayscale (0)")]
    Format(u32),
}

/// The bus type name of `T` (what iceoryx2 matches services by).
pub fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` only returns the name the type's derive declared; the trait marks it
    // unsafe because implementing it wrongly would break cross-process layout checks.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// The bytes of a plain-data value.
fn bytes_of<T: Copy>(value: &T) -> &[u8] {
    // SAFETY: the bus payload types are `#[repr(C)]` plain data whose padding is explicit
    // (`_pad` fields), so every byte of the value is initialised.
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) }
}

/// A plain-data value from exactly `size_of::<T>()` bytes.
fn read<T: Copy>(bytes: &[u8]) -> T {
    debug_assert_eq!(bytes.len(), size_of::<T>());
    // SAFETY: the length is checked by every caller, the read is unaligned-safe, and the bus
    // payload types are valid for every bit pattern (enumerations are u32 codes read through
    // validating accessors, bus::codes).
    unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) }
}

fn header(name: &str, origin: &str, payload: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(16 + name.len() + origin.len() + payload);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&ORDER.to_ne_bytes());
    out.extend_from_slice(&VERSION.to_ne_bytes());
    out.extend_from_slice(&(name.len() as u16).to_ne_bytes());
    out.extend_from_slice(name.as_bytes());
    out.extend_from_slice(&(origin.len() as u16).to_ne_bytes());
    out.extend_from_slice(origin.as_bytes());
    out.extend_from_slice(&(payload as u32).to_ne_bytes());
    out
}

/// A fixed-size sample as a frame from the bridge called `origin`.
pub fn encode<T: ZeroCopySend + Copy>(value: &T, origin: &str) -> Vec<u8> {
    let mut out = header(type_name::<T>(), origin, size_of::<T>());
    out.extend_from_slice(bytes_of(value));
    out
}

/// A header-and-items sample (plan, guard profile) as a frame from `origin`.
pub fn encode_sliced<H: Sliced>(head: &H, items: &[H::Item], origin: &str) -> Vec<u8> {
    let size = size_of::<H>() + std::mem::size_of_val(items);
    let mut out = header(type_name::<H>(), origin, size);
    out.extend_from_slice(bytes_of(head));
    for item in items {
        out.extend_from_slice(bytes_of(item));
    }
    out
}

/// An image (its header, then its pixels) as a frame from `origin`.
pub fn encode_image(head: &ImageHeader, pixels: &[u8], origin: &str) -> Vec<u8> {
    let size = size_of::<ImageHeader>() + pixels.len();
    let mut out = header(type_name::<ImageHeader>(), origin, size);
    out.extend_from_slice(bytes_of(head));
    out.extend_from_slice(pixels);
    out
}

/// The payload of a frame that says it carries `expected`, and its sender's name.
fn payload<'a>(frame: &'a [u8], expected: &'static str) -> Result<(&'a [u8], &'a str), WireError> {
    let short = || WireError::Truncated(frame.len());
    let take = |at: usize, n: usize| frame.get(at..at + n).ok_or_else(short);
    let magic: [u8; 4] = take(0, 4)?.try_into().expect("4 bytes");
    if magic != MAGIC {
        return Err(WireError::Magic(magic));
    }
    let u16_at = |at: usize| take(at, 2).map(|b| u16::from_ne_bytes([b[0], b[1]]));
    match u16_at(4)? {
        ORDER => {}
        o if o == ORDER.swap_bytes() => return Err(WireError::ByteOrder),
        _ => return Err(WireError::Magic(magic)),
    }
    let version = u16_at(6)?;
    if version != VERSION {
        return Err(WireError::Version(version));
    }
    let n = u16_at(8)? as usize;
    let name = take(10, n)?;
    if name != expected.as_bytes() {
        return Err(WireError::Type {
            got: String::from_utf8_lossy(name).into_owned(),
            expected,
        });
    }
    let m = u16_at(10 + n)? as usize;
    let origin = std::str::from_utf8(take(12 + n, m)?).map_err(|_| WireError::Origin)?;
    let at = 12 + n + m;
    let len = take(at, 4).map(|b| u32::from_ne_bytes([b[0], b[1], b[2], b[3]]))? as usize;
    let body = &frame[(at + 4).min(frame.len())..];
    if body.len() != len {
        return Err(WireError::Size {
            got: body.len(),
            expected: len,
        });
    }
    Ok((body, origin))
}

/// A fixed-size sample from a frame, and its sender's name.
pub fn decode<T: ZeroCopySend + Copy>(frame: &[u8]) -> Result<(T, &str), WireError> {
    let (body, origin) = payload(frame, type_name::<T>())?;
    if body.len() != size_of::<T>() {
        return Err(WireError::Size {
            got: body.len(),
            expected: size_of::<T>(),
        });
    }
    Ok((read(body), origin))
}

/// A header-and-items sample from a frame: the header's own count must match the items that
/// follow, and stay within what the bus service carries. Also returns the sender's name.
pub fn decode_sliced<H: Sliced>(
    frame: &[u8],
    count: impl Fn(&H) -> usize,
) -> Result<(H, Vec<H::Item>, &str), WireError> {
    let (body, origin) = payload(frame, type_name::<H>())?;
    let (head_len, item_len) = (size_of::<H>(), size_of::<H::Item>());
    if body.len() < head_len {
        return Err(WireError::Size {
            got: body.len(),
            expected: head_len,
        });
    }
    let head: H = read(&body[..head_len]);
    let n = count(&head);
    let expected = head_len + n.min(H::MAX_LEN) * item_len;
    if n > H::MAX_LEN || body.len() != expected {
        return Err(WireError::Size {
            got: body.len(),
            expected,
        });
    }
    let items = body[head_len..].chunks_exact(item_len).map(read).collect();
    Ok((head, items, origin))
}

/// An image from a frame: grayscale, exactly its header's width × height pixels, within what
/// the image channel carries. Also returns the sender's name.
pub fn decode_image(frame: &[u8]) -> Result<(ImageHeader, &[u8], &str), WireError> {
    let (body, origin) = payload(frame, type_name::<ImageHeader>())?;
    let head_len = size_of::<ImageHeader>();
    if body.len() < head_len {
        return Err(WireError::Size {
            got: body.len(),
            expected: head_len,
        });
    }
    let head: ImageHeader = read(&body[..head_len]);
    if head.format != image_format::GREY8 {
        return Err(WireError::Format(head.format));
    }
    let pixels = head.width as usize * head.height as usize;
    if pixels > MAX_IMAGE_BYTES || body.len() != head_len + pixels {
        return Err(WireError::Size {
            got: body.len(),
            expected: head_len + pixels.min(MAX_IMAGE_BYTES),
        });
    }
    Ok((head, &body[head_len..], origin))
}

#[cfg(test)]
mod tests {
    use super::*;
    use bus::{EStop, PlanHeader, PlanSegment, PoseFrame, WheelCommand};

    fn command() -> WheelCommand {
        WheelCommand {
            sequence: 41,
            robot_id: 3,
            mode: 1,
            v: 0.05,
            omega: -0.2,
            left: 120,
            right: -7,
            ..WheelCommand::default()
        }
    }

    #[test]
    fn samples_round_trip_bit_for_bit() {
        let c = command();
        let frame = encode(&c, "control");
        assert_eq!(&frame[..4], b"PMZB");
        assert_eq!(decode::<WheelCommand>(&frame), Ok((c, "control")));
        // The payload is the sample's own bytes, after the header.
        assert_eq!(
            &frame[frame.len() - size_of::<WheelCommand>()..],
            bytes_of(&c)
        );
        let mut poses = PoseFrame {
            sequence: 9,
            count: 2,
            ..PoseFrame::default()
        };
        poses.robots[1].x = 0.75;
        assert_eq!(
            decode::<PoseFrame>(&encode(&poses, "camera-host")),
            Ok((poses, "camera-host"))
        );
        let head = PlanHeader {
            plan_id: 5,
            segment_count: 2,
            ..PlanHeader::default()
        };
        let segments = [
            PlanSegment::default(),
            PlanSegment {
                t0: 1.5,
                ..PlanSegment::default()
            },
        ];
        let frame = encode_sliced(&head, &segments, "");
        let (h, s, origin) =
            decode_sliced::<PlanHeader>(&frame, |h| h.segment_count as usize).unwrap();
        assert_eq!((h, s.as_slice(), origin), (head, &segments[..], ""));
        let image = ImageHeader {
            sequence: 4,
            capture_ns: 123,
            width: 4,
            height: 3,
            ..ImageHeader::default()
        };
        let pixels: Vec<u8> = (0..12).collect();
        let frame = encode_image(&image, &pixels, "camera-c");
        assert_eq!(decode_image(&frame), Ok((image, &pixels[..], "camera-c")));
    }

    /// Images whose header disagrees with their pixels, in another format, or larger than the
    /// image channel carries are refused.
    #[test]
    fn bad_images_are_refused() {
        let image = ImageHeader {
            width: 4,
            height: 3,
            ..ImageHeader::default()
        };
        let short = encode_image(&image, &[0; 11], "camera-c");
        assert!(matches!(decode_image(&short), Err(WireError::Size { .. })));
        let colour = ImageHeader { format: 7, ..image };
        let frame = encode_image(&colour, &[0; 12], "camera-c");
        assert_eq!(decode_image(&frame), Err(WireError::Format(7)));
        // A header that claims more than the channel carries, with nothing behind it: refused
        // before anything is allocated.
        let huge = ImageHeader {
            width: u32::MAX,
            height: u32::MAX,
            ..image
        };
        let frame = encode_image(&huge, &[], "camera-c");
        assert!(matches!(decode_image(&frame), Err(WireError::Size { .. })));
        let cut = encode_image(&image, &[0; 12], "camera-c");
        assert!(decode_image(&cut[..cut.len() - 20]).is_err());
        assert!(matches!(
            decode_image(&encode(&EStop::default(), "control")),
            Err(WireError::Type { .. })
        ));
    }

    /// Garbage of every kind is refused with its reason: another program's bytes, a truncated
    /// frame, the other byte order, another frame version, another payload type or version of
    /// it, a wrong size, a plan whose count disagrees with its items or exceeds the service's.
    #[test]
    fn garbage_is_refused() {
        let frame = encode(&command(), "driver");
        assert!(matches!(
            decode::<WheelCommand>(b"PMZ"),
            Err(WireError::Truncated(3))
        ));
        assert!(matches!(
            decode::<WheelCommand>(b"GET / HTTP/1.1\r\n"),
            Err(WireError::Magic(_))
        ));
        let mut swapped = frame.clone();
        swapped[4..6].copy_from_slice(&ORDER.swap_bytes().to_ne_bytes());
        assert_eq!(decode::<WheelCommand>(&swapped), Err(WireError::ByteOrder));
        let mut version = frame.clone();
        version[6..8].copy_from_slice(&1u16.to_ne_bytes());
        assert_eq!(decode::<WheelCommand>(&version), Err(WireError::Version(1)));
        let at = frame.windows(6).position(|w| w == b"driver").unwrap();
        let mut origin = frame.clone();
        origin[at] = 0xff;
        assert_eq!(decode::<WheelCommand>(&origin), Err(WireError::Origin));
        assert!(matches!(
            decode::<EStop>(&frame),
            Err(WireError::Type { .. })
        ));
        let old = frame.windows(2).position(|w| w == b"/2").unwrap();
        let mut renamed = frame.clone();
        renamed[old + 1] = b'1';
        assert!(matches!(
            decode::<WheelCommand>(&renamed),
            Err(WireError::Type { .. })
        ));
        for cut in [1, 8, frame.len() - 20] {
            assert!(
                decode::<WheelCommand>(&frame[..frame.len() - cut]).is_err(),
                "cut {cut}"
            );
        }
        let mut long = frame.clone();
        long.push(0);
        assert!(matches!(
            decode::<WheelCommand>(&long),
            Err(WireError::Size { .. })
        ));
        // A payload length that agrees with the bytes but not with the type.
        let mut wrong = header(type_name::<WheelCommand>(), "driver", 8);
        wrong.extend_from_slice(&[0; 8]);
        assert!(matches!(
            decode::<WheelCommand>(&wrong),
            Err(WireError::Size { .. })
        ));
        let head = PlanHeader {
            segment_count: 3,
            ..PlanHeader::default()
        };
        let short = encode_sliced(&head, &[PlanSegment::default(); 2], "control");
        let count = |h: &PlanHeader| h.segment_count as usize;
        assert!(matches!(
            decode_sliced::<PlanHeader>(&short, count),
            Err(WireError::Size { .. })
        ));
        let huge = PlanHeader {
            segment_count: u32::MAX,
            ..PlanHeader::default()
        };
        let frame = encode_sliced(&huge, &[], "control");
        assert!(matches!(
            decode_sliced::<PlanHeader>(&frame, count),
            Err(WireError::Size { .. })
        ));
    }
}
