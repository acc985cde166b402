//! Frames from a V4L2 camera (`/dev/videoN`): the ioctl and read layer only, over libc (no
//! system library). The device is opened, its format (GREY, YUYV or MJPEG at the requested
//! size) and frame rate set, four memory-mapped buffers are streamed, and each dequeued buffer
//! is converted to grayscale (`crate::pixel_format`) with the driver's timestamp as its capture
//! stamp when the driver says it is on CLOCK_MONOTONIC (else the dequeue time, and the log says
//! so). Everything after the frame — detection, calibration, publishing — is the code every
//! source shares. A device that disappears (ENODEV, a failing dequeue) is reported as gone.
//!
//! The structures below are those of `<linux/videodev2.h>` on 64-bit Linux.

use crate::frame_source::{FrameSource, Poll};
use crate::gray::GrayFrame;
use crate::pixel_format::{self, PixelFormat};
use std::ffi::CString;

const BUF_TYPE_VIDEO_CAPTURE: u32 = 1;
const MEMORY_MMAP: u32 = 1;
const FIELD_NONE: u32 = 1;
const CAP_VIDEO_CAPTURE: u32 = 0x0000_0001;
const CAP_STREAMING: u32 = 0x0400_0000;
const CAP_DEVICE_CAPS: u32 = 0x8000_0000;
const BUF_FLAG_ERROR: u32 = 0x0040;
const BUF_FLAG_TIMESTAMP_MASK: u32 = 0xe000;
const BUF_FLAG_TIMESTAMP_MONOTONIC: u32 = 0x2000;
const BUFFERS: u32 = 4;

#[repr(C)]
struct Capability {
    driver: [u8; 16],
    card: [u8; 32],
    bus_info: [u8; 32],
    version: u32,
    capabilities: u32,
    device_caps: u32,
    reserved: [u32; 3],
}

#[repr(C)]
#[derive(Clone, Copy)]
struct PixFormat {
    width: u32,
    height: u32,
    pixelformat: u32,
    field: u32,
    bytesperline: u32,
    sizeimage: u32,
    colorspace: u32,
    private: u32,
    flags: u32,
    ycbcr_enc: u32,
    quantization: u32,
    xfer_func: u32,
}

/// `struct v4l2_format`: the union is 200 bytes and 8-aligned (it holds pointers).
#[repr(C)]
struct Format {
    kind: u32,
    fmt: FormatUnion,
}

#[repr(C)]
union FormatUnion {
    pix: PixFormat,
    raw: [u64; 25],
}

#[repr(C)]
struct RequestBuffers {
    count: u32,
    kind: u32,
    memory: u32,
    capabilities: u32,
    flags: u8,
    reserved: [u8; 3],
}

#[repr(C)]
#[derive(Clone, Copy)]
struct Timecode {
    kind: u32,
    flags: u32,
    frames: u8,
    seconds: u8,
    minutes: u8,
    hours: u8,
    userbits: [u8; 4],
}

#[repr(C)]
#[derive(Clone, Copy)]
struct Buffer {
    index: u32,
    kind: u32,
    bytesused: u32,
    flags: u32,
    field: u32,
    timestamp: libc::timeval,
    timecode: Timecode,
    sequence: u32,
    memory: u32,
    offset: u64,
    length: u32,
    reserved2: u32,
    request_fd: u32,
}

#[repr(C)]
#[derive(Clone, Copy)]
struct CaptureParm {
    capability: u32,
    capturemode: u32,
    numerator: u32,
    denominator: u32,
    extendedmode: u32,
    readbuffers: u32,
    reserved: [u32; 4],
}

#[repr(C)]
struct StreamParm {
    kind: u32,
    parm: StreamParmUnion,
}

#[repr(C)]
union StreamParmUnion {
    capture: CaptureParm,
    raw: [u8; 200],
}

const fn ioc(dir: u64, nr: u64, size: usize) -> u64 {
    (dir << 30) | ((size as u64) << 16) | ((b'V' as u64) << 8) | nr
}
const READ: u64 = 2;
const WRITE: u64 = 1;
const VIDIOC_QUERYCAP: u64 = ioc(READ, 0, size_of::<Capability>());
const VIDIOC_S_FMT: u64 = ioc(READ | WRITE, 5, size_of::<Format>());
const VIDIOC_REQBUFS: u64 = ioc(READ | WRITE, 8, size_of::<RequestBuffers>());
const VIDIOC_QUERYBUF: u64 = ioc(READ | WRITE, 9, size_of::<Buffer>());
const VIDIOC_QBUF: u64 = ioc(READ | WRITE, 15, size_of::<Buffer>());
const VIDIOC_DQBUF: u64 = ioc(READ | WRITE, 17, size_of::<Buffer>());
const VIDIOC_STREAMON: u64 = ioc(WRITE, 18, size_of::<i32>());
const VIDIOC_STREAMOFF: u64 = ioc(WRITE, 19, size_of::<i32>());
const VIDIOC_S_PARM: u64 = ioc(READ | WRITE, 22, size_of::<StreamParm>());

/// What was asked of the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Pixel format.
    pub format: PixelFormat,
    /// Frames per second.
    pub fps: f64,
}

/// A streaming V4L2 capture device.
pub struct Device {
    path: String,
    fd: libc::c_int,
    maps: Vec<(*mut libc::c_void, usize)>,
    width: usize,
    height: usize,
    format: PixelFormat,
    fps: f64,
    monotonic: Option<bool>,
}

fn ioctl<T>(fd: libc::c_int, request: u64, arg: &mut T) -> std::io::Result<()> {
    loop {
        // SAFETY: `arg` is the structure `request` is defined with (sizes encoded above).
        let r = unsafe { libc::ioctl(fd, request as _, arg as *mut T) };
        if r != -1 {
            return Ok(());
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
}

impl Device {
    /// Opens `path` and starts streaming `request`.
    pub fn open(path: &str, request: Request) -> Result<Device, String> {
        let c = CString::new(path).map_err(|_| format!("{path}: not a device path"))?;
        // SAFETY: a valid NUL-terminated path.
        let fd = unsafe {
            libc::open(
                c.as_ptr(),
                libc::O_RDWR | libc::O_NONBLOCK | libc::O_CLOEXEC,
            )
        };
        if fd < 0 {
            return Err(format!(
                "cannot open {path}: {}",
                std::io::Error::last_os_error()
            ));
        }
        let mut d = Device {
            path: path.to_string(),
            fd,
            maps: Vec::new(),
            width: request.width as usize,
            height: request.height as usize,
            format: request.format,
            fps: request.fps,
            monotonic: None,
        };
        d.start(request)?;
        Ok(d)
    }

    fn start(&mut self, request: Request) -> Result<(), String> {
        let path = self.path.clone();
        let err = |what: &str, e: std::io::Error| format!("{path}: {what}: {e}");
        // SAFETY: plain old data, all-zero is a valid value of each.
        let mut cap: Capability = unsafe { std::mem::zeroed() };
        ioctl(self.fd, VIDIOC_QUERYCAP, &mut cap).map_err(|e| err("not a V4L2 device", e))?;
        let caps = if cap.capabilities & CAP_DEVICE_CAPS != 0 {
            cap.device_caps
        } else {
            cap.capabilities
        };
        if caps & CAP_VIDEO_CAPTURE == 0 || caps & CAP_STREAMING == 0 {
            return Err(format!("{path}: not a streaming video capture device"));
        }
        let fourcc = u32::from_le_bytes(request.format.fourcc());
        let mut fmt = Format {
            kind: BUF_TYPE_VIDEO_CAPTURE,
            fmt: FormatUnion { raw: [0; 25] },
        };
        fmt.fmt.pix = PixFormat {
            width: request.width,
            height: request.height,
            pixelformat: fourcc,
            field: FIELD_NONE,
            // SAFETY: plain old data.
            ..unsafe { std::mem::zeroed() }
        };
        ioctl(self.fd, VIDIOC_S_FMT, &mut fmt).map_err(|e| err("set format", e))?;
        // SAFETY: the driver filled in the pix member it was given.
        let got = unsafe { fmt.fmt.pix };
        if got.pixelformat != fourcc {
            return Err(format!(
                "{path}: the camera does not deliver {:?} (it offers {})",
                request.format,
                String::from_utf8_lossy(&got.pixelformat.to_le_bytes())
            ));
        }
        (self.width, self.height) = (got.width as usize, got.height as usize);
        if request.format != PixelFormat::Mjpeg
            && got.bytesperline as usize
                != self.width
                    * if request.format == PixelFormat::Yuyv {
                        2
                    } else {
                        1
                    }
        {
            return Err(format!(
                "{path}: padded rows ({} bytes per line) are not supported",
                got.bytesperline
            ));
        }
        let mut parm = StreamParm {
            kind: BUF_TYPE_VIDEO_CAPTURE,
            parm: StreamParmUnion { raw: [0; 200] },
        };
        parm.parm.capture = CaptureParm {
            capability: 0,
            capturemode: 0,
            numerator: 1000,
            denominator: (request.fps * 1000.0).round() as u32,
            extendedmode: 0,
            readbuffers: 0,
            reserved: [0; 4],
        };
        // Not every camera lets the rate be set; the one it runs at is logged.
        if ioctl(self.fd, VIDIOC_S_PARM, &mut parm).is_ok() {
            // SAFETY: the driver filled in the capture member.
            let c = unsafe { parm.parm.capture };
            if c.numerator > 0 && c.denominator > 0 {
                self.fps = c.denominator as f64 / c.numerator as f64;
            }
        }
        let mut req = RequestBuffers {
            count: BUFFERS,
            kind: BUF_TYPE_VIDEO_CAPTURE,
            memory: MEMORY_MMAP,
            capabilities: 0,
            flags: 0,
            reserved: [0; 3],
        };
        ioctl(self.fd, VIDIOC_REQBUFS, &mut req).map_err(|e| err("request buffers", e))?;
        for index in 0..req.count {
            let mut b = self.buffer(index);
            ioctl(self.fd, VIDIOC_QUERYBUF, &mut b).map_err(|e| err("query buffer", e))?;
            // SAFETY: maps the driver's buffer at the offset it gave; unmapped in Drop.
            let p = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    b.length as usize,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    self.fd,
                    // The union's `offset` member is its low 32 bits.
                    (b.offset & 0xffff_ffff) as libc::off_t,
                )
            };
            if p == libc::MAP_FAILED {
                return Err(err("map buffer", std::io::Error::last_os_error()));
            }
            self.maps.push((p, b.length as usize));
            ioctl(self.fd, VIDIOC_QBUF, &mut b).map_err(|e| err("queue buffer", e))?;
        }
        let mut kind = BUF_TYPE_VIDEO_CAPTURE as i32;
        ioctl(self.fd, VIDIOC_STREAMON, &mut kind).map_err(|e| err("start streaming", e))?;
        Ok(())
    }

    fn buffer(&self, index: u32) -> Buffer {
        Buffer {
            index,
            kind: BUF_TYPE_VIDEO_CAPTURE,
            memory: MEMORY_MMAP,
            // SAFETY: plain old data.
            ..unsafe { std::mem::zeroed() }
        }
    }
}

impl FrameSource for Device {
    fn poll(&mut self, frame: &mut GrayFrame) -> Poll {
        let mut pfd = libc::pollfd {
            fd: self.fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        let r = unsafe { libc::poll(&mut pfd, 1, 100) };
        if r == 0
            || (r < 0 && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted)
        {
            return Poll::Idle;
        }
        if r < 0 || pfd.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0 {
            return Poll::Gone(format!("{}: the device stopped answering", self.path));
        }
        let mut b = self.buffer(0);
        if let Err(e) = ioctl(self.fd, VIDIOC_DQBUF, &mut b) {
            if e.kind() == std::io::ErrorKind::WouldBlock {
                return Poll::Idle;
            }
            return Poll::Gone(format!("{}: {e}", self.path));
        }
        let received = bus::now_ns();
        let Some(&(ptr, len)) = self.maps.get(b.index as usize) else {
            return Poll::Gone(format!(
                "{}: the driver returned buffer {}",
                self.path, b.index
            ));
        };
        // SAFETY: the mapping is `len` bytes and the driver is done with it until re-queued.
        let bytes = unsafe { std::slice::from_raw_parts(ptr as *const u8, len) };
        let used = (b.bytesused as usize).min(len);
        let converted = if b.flags & BUF_FLAG_ERROR != 0 {
            Err("the driver flagged the frame as corrupt".to_string())
        } else {
            pixel_format::to_gray(
                self.format,
                self.width,
                self.height,
                &bytes[..used],
                &mut frame.pixels,
            )
        };
        let mut q = b;
        if let Err(e) = ioctl(self.fd, VIDIOC_QBUF, &mut q) {
            return Poll::Gone(format!("{}: re-queue buffer: {e}", self.path));
        }
        if let Err(why) = converted {
            return Poll::Bad(why);
        }
        let monotonic = b.flags & BUF_FLAG_TIMESTAMP_MASK == BUF_FLAG_TIMESTAMP_MONOTONIC;
        self.monotonic = Some(monotonic);
        frame.sequence = b.sequence as u64 + 1;
        frame.capture_ns = if monotonic {
            bus::clock::from_kernel(
                b.timestamp.tv_sec as u64 * 1_000_000_000 + b.timestamp.tv_usec as u64 * 1000,
            )
        } else {
            received
        };
        frame.width = self.width;
        frame.height = self.height;
        Poll::Frame
    }

    fn camera_stamps(&self) -> bool {
        self.monotonic != Some(false)
    }

    fn describe(&self) -> String {
        format!(
            "{} ({}×{} {:?} at {:.1} frames/s)",
            self.path, self.width, self.height, self.format, self.fps
        )
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        let mut kind = BUF_TYPE_VIDEO_CAPTURE as i32;
        let _ = ioctl(self.fd, VIDIOC_STREAMOFF, &mut kind);
        for &(p, len) in &self.maps {
            // SAFETY: each mapping was made by `start` with this length.
            unsafe { libc::munmap(p, len) };
        }
        // SAFETY: the descriptor this device opened.
        unsafe { libc::close(self.fd) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ioctl numbers as `<linux/videodev2.h>` defines them on x86-64 and aarch64 (they
    /// encode the structures' sizes, so they check the layouts above too).
    #[test]
    fn ioctl_numbers_match_the_kernel_header() {
        assert_eq!(VIDIOC_QUERYCAP, 0x8068_5600);
        assert_eq!(VIDIOC_S_FMT, 0xc0d0_5605);
        assert_eq!(VIDIOC_REQBUFS, 0xc014_5608);
        assert_eq!(VIDIOC_QUERYBUF, 0xc058_5609);
        assert_eq!(VIDIOC_QBUF, 0xc058_560f);
        assert_eq!(VIDIOC_DQBUF, 0xc058_5611);
        assert_eq!(VIDIOC_STREAMON, 0x4004_5612);
        assert_eq!(VIDIOC_S_PARM, 0xc0cc_5616);
    }

    #[test]
    fn a_missing_or_non_camera_device_is_a_clear_error() {
        let request = Request {
            width: 640,
            height: 480,
            format: PixelFormat::Grey,
            fps: 30.0,
        };
        let e = Device::open("/dev/video-that-does-not-exist", request)
            .err()
            .unwrap();
        assert!(
            e.contains("cannot open /dev/video-that-does-not-exist"),
            "{e}"
        );
        let e = Device::open("/dev/null", request).err().unwrap();
        assert!(e.contains("/dev/null: not a V4L2 device"), "{e}");
    }
}
