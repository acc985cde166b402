//! Time series of bounded size, for the report's pictures and `metrics.json`: exact while a run
//! is short, then merged pairwise so that a patrol of hours keeps as many points as a run of
//! minutes, at a coarser step. Each series says how two neighbouring points merge (the worse
//! of two errors, the wider of two gap ranges, the later of two track points), so that what a
//! picture shows at its resolution stays what was measured.

use serde::{Serialize, Serializer};

/// Points kept before neighbours merge: a 30 Hz series is exact for over two minutes.
pub const CAPACITY: usize = 4096;

/// A time series of at most [`CAPACITY`] points (plus one being filled).
#[derive(Clone)]
pub struct Series<P> {
    points: Vec<P>,
    /// Raw points per kept point.
    stride: usize,
    /// The point being filled and how many raw points it holds.
    pending: Option<(P, usize)>,
    merge: fn(P, P) -> P,
}

impl<P: Copy> Series<P> {
    /// An empty series whose neighbours merge with `merge(earlier, later)`.
    pub fn new(merge: fn(P, P) -> P) -> Series<P> {
        Series {
            points: Vec::new(),
            stride: 1,
            pending: None,
            merge,
        }
    }

    /// Appends a point (points come in time order).
    pub fn push(&mut self, p: P) {
        let (acc, n) = match self.pending.take() {
            Some((a, n)) => ((self.merge)(a, p), n + 1),
            None => (p, 1),
        };
        if n < self.stride {
            self.pending = Some((acc, n));
            return;
        }
        self.points.push(acc);
        if self.points.len() >= CAPACITY {
            let merge = self.merge;
            self.points = self
                .points
                .chunks(2)
                .map(|c| {
                    if c.len() == 2 {
                        merge(c[0], c[1])
                    } else {
                        c[0]
                    }
                })
                .collect();
            self.stride *= 2;
        }
    }

    /// The points in time order.
    pub fn iter(&self) -> impl Iterator<Item = &P> {
        self.points
            .iter()
            .chain(self.pending.as_ref().map(|p| &p.0))
    }

    /// How many points are kept.
    pub fn len(&self) -> usize {
        self.points.len() + usize::from(self.pending.is_some())
    }

    /// Whether it holds no point.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl<P: Copy + PartialEq> PartialEq for Series<P> {
    fn eq(&self, other: &Self) -> bool {
        self.iter().eq(other.iter())
    }
}

impl<P: Copy + std::fmt::Debug> std::fmt::Debug for Series<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

/// Written as the array of its points.
impl<P: Copy + Serialize> Serialize for Series<P> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

/// (stamp, value) keeps the larger value: an error's or a speed's worst.
pub fn larger(a: (u64, f64), b: (u64, f64)) -> (u64, f64) {
    if b.1 > a.1 { b } else { a }
}

/// (stamp, ratio) keeps the ratio farther from 1: a gap's worst either way.
pub fn farther_from_one(a: (u64, f64), b: (u64, f64)) -> (u64, f64) {
    if (b.1 - 1.0).abs() > (a.1 - 1.0).abs() {
        b
    } else {
        a
    }
}

/// (stamp, smallest, largest) keeps the widest range.
pub fn widest(a: (u64, f64, f64), b: (u64, f64, f64)) -> (u64, f64, f64) {
    (a.0, a.1.min(b.1), a.2.max(b.2))
}

/// (stamp, wait, ratio) keeps the longer wait.
pub fn longer(a: (u64, f64, f64), b: (u64, f64, f64)) -> (u64, f64, f64) {
    if b.1 > a.1 { b } else { a }
}

/// Keeps the later point: a track drawn at a coarser step that still ends where it ended.
pub fn later<P>(_: P, b: P) -> P {
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_series_are_exact_and_long_ones_keep_their_worst_point() {
        let mut s = Series::new(larger);
        for k in 0..100u64 {
            s.push((k, k as f64));
        }
        assert_eq!(s.len(), 100);
        assert!(
            s.iter()
                .enumerate()
                .all(|(k, p)| *p == (k as u64, k as f64))
        );
        // Ten times the capacity, one spike among them: the series stays bounded, in time
        // order, and keeps the spike with its stamp.
        let mut s = Series::new(larger);
        let n = 10 * CAPACITY as u64 + 7;
        for k in 0..n {
            s.push((
                k,
                if k == 12_345 {
                    9.0
                } else {
                    (k % 10) as f64 * 0.1
                },
            ));
        }
        assert!(
            s.len() <= CAPACITY + 1 && s.len() > CAPACITY / 4,
            "{}",
            s.len()
        );
        let pts: Vec<_> = s.iter().copied().collect();
        assert!(pts.windows(2).all(|w| w[0].0 < w[1].0));
        assert!(pts.contains(&(12_345, 9.0)));
        // Each kept point is the worst of its stretch: 0.9 but for the spike's (the last
        // one may still be filling).
        assert_eq!(pts.iter().filter(|p| p.1 == 9.0).count(), 1);
        let full = &pts[..pts.len() - 1];
        assert!(full.iter().filter(|p| p.1 != 9.0).all(|p| p.1 == 0.9));
    }

    #[test]
    fn ranges_merge_to_the_widest_and_serialize_as_arrays() {
        let mut s = Series::new(widest);
        for k in 0..3 * CAPACITY as u64 {
            let small = if k == 5000 { 0.5 } else { 0.9 };
            s.push((k, small, 1.1));
        }
        let small = s.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        assert_eq!(small, 0.5);
        let json = serde_json::to_string(&{
            let mut t = Series::new(widest);
            t.push((1, 0.9, 1.1));
            t
        })
        .unwrap();
        assert_eq!(json, "[[1,0.9,1.1]]");
    }
}
