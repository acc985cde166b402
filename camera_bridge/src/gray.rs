//! One grayscale camera frame: what every frame source (device, file, shared memory) hands the
//! detector, whatever pixel format it arrived in.

/// A grayscale frame with its stamp.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct GrayFrame {
    /// Frame number of the source.
    pub sequence: u64,
    /// Capture stamp (monotonic ns).
    pub capture_ns: u64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major pixels, `width × height` of them.
    pub pixels: Vec<u8>,
}

impl GrayFrame {
    /// The pixel at column `u`, row `v` (0 outside the frame).
    pub fn at(&self, u: usize, v: usize) -> u8 {
        if u < self.width && v < self.height {
            self.pixels[v * self.width + u]
        } else {
            0
        }
    }
}
