//! Frame order per source and session (docs/camera.md "Restarts and strays").
//!
//! One high-water mark over every datagram let a single stray frame number far ahead lock out
//! the genuine stream for good, and a restarted detector (its frame counter back to 1) the same
//! way. Order is therefore kept per *source* (the sender's address and port, or the capture path's
//! own camera) and *session* (the datagram's `session`, a number the detector draws at start):
//!
//! - a frame above its source's last one is taken;
//! - a new session from a known source is a restart: taken, and its numbering starts afresh
//!   (late frames of a session that source left are stale; one with a newer stamp than the
//!   source's last is that session going on, so one forged datagram under another session does
//!   not shut the detector out);
//! - without sessions, a frame number going back with a newer capture stamp is a restart too
//!   (a reordered or repeated datagram carries an older or equal stamp); with no stamps at all,
//!   one going back by more than [`REORDER_WINDOW`] frames;
//! - anything else at or below the last frame is stale (repeated or reordered) and dropped.
//!
//! A far-ahead number from another source starts that source's own order and touches nobody
//! else's; one from the same source is undone by the next genuine frame (back, newer stamp).
//!
//! The bridge numbers what it publishes itself ([`Admitted::sequence`]): strictly increasing
//! whatever the sources do, equal to the detector's frame numbers while one detector is all
//! there is, and with the detector's own gaps (its dropped frames) kept for the latency analysis.

use std::net::SocketAddr;

/// How far back (frames) a stampless frame number may go and still be a reordered datagram
/// rather than a restart.
pub const REORDER_WINDOW: u64 = 64;

/// A gap in a source's frame numbers above this is not frames it dropped (over 30 s at
/// 30 fps) but a jump: the published sequence moves on by one.
pub const MAX_GAP: u64 = 1000;

/// Sources remembered; beyond, the one heard least recently is forgotten (a sender cycling
/// ports must not grow the bridge without bound).
pub const MAX_SOURCES: usize = 16;

/// Sessions of one source remembered as finished (their late frames stale, not restarts).
const OLD_SESSIONS: usize = 8;

/// Who sent a frame: a UDP sender, or None for the capture path's own camera.
pub type Origin = Option<SocketAddr>;

/// A frame taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Admitted {
    /// The sequence number to publish it under.
    pub sequence: u64,
    /// What was new about it, for the log.
    pub event: Option<Event>,
}

/// What the log should say about a frame taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// The first frame of a source not heard before.
    NewSource,
    /// A known source's new session.
    NewSession {
        /// The session it left (None: it sent none).
        from: Option<u64>,
    },
    /// A known source's frame numbers went back: the detector restarted without saying so.
    Renumbered {
        /// Its last frame number.
        last: u64,
    },
}

impl Event {
    /// Whether this is a restart (counted as such).
    pub fn is_restart(&self) -> bool {
        !matches!(self, Event::NewSource)
    }
}

struct Track {
    from: Origin,
    session: Option<u64>,
    old_sessions: Vec<u64>,
    last_frame: u64,
    last_capture_ns: Option<u64>,
    heard: u64,
}

/// The order of every source.
#[derive(Default)]
pub struct Sources {
    tracks: Vec<Track>,
    last_sequence: Option<u64>,
    heard: u64,
}

impl Sources {
    /// Decides on frame `frame` of `session` from `from`, captured at `capture_ns` (None: the
    /// sender has no stamp); None when it is stale.
    pub fn admit(
        &mut self,
        from: Origin,
        session: Option<u64>,
        frame: u64,
        capture_ns: Option<u64>,
    ) -> Option<Admitted> {
        self.heard += 1;
        let heard = self.heard;
        let (step, event) = match self.tracks.iter().position(|t| t.from == from) {
            None => {
                if self.tracks.len() >= MAX_SOURCES
                    && let Some(oldest) =
                        (0..self.tracks.len()).min_by_key(|&i| self.tracks[i].heard)
                {
                    self.tracks.swap_remove(oldest);
                }
                self.tracks.push(Track {
                    from,
                    session,
                    old_sessions: Vec::new(),
                    last_frame: frame,
                    last_capture_ns: capture_ns,
                    heard,
                });
                (None, Some(Event::NewSource))
            }
            Some(i) => {
                let t = &mut self.tracks[i];
                let newer = matches!((capture_ns, t.last_capture_ns), (Some(now), Some(before)) if now > before);
                let event = if t.session != session {
                    // A late frame of a session this source left is stale. One with a newer
                    // stamp is that session going on: a single datagram under another session
                    // (forged with the detector's address) must not shut the detector out.
                    if let Some(k) = t.old_sessions.iter().position(|&s| Some(s) == session) {
                        if !newer {
                            return None;
                        }
                        t.old_sessions.remove(k);
                    }
                    if let Some(old) = t.session {
                        if t.old_sessions.len() >= OLD_SESSIONS {
                            t.old_sessions.remove(0);
                        }
                        t.old_sessions.push(old);
                    }
                    let left = t.session;
                    t.session = session;
                    Some(Event::NewSession { from: left })
                } else if frame > t.last_frame {
                    None
                } else {
                    let restarted = match (capture_ns, t.last_capture_ns) {
                        (Some(_), Some(_)) => newer,
                        (None, None) => t.last_frame - frame > REORDER_WINDOW,
                        // The detector started or stopped stamping: it is another program.
                        _ => true,
                    };
                    if !restarted {
                        return None;
                    }
                    Some(Event::Renumbered { last: t.last_frame })
                };
                let step = match event {
                    None => Some(frame - t.last_frame).filter(|&g| g <= MAX_GAP),
                    Some(_) => None,
                };
                t.last_frame = frame;
                t.last_capture_ns = capture_ns;
                t.heard = heard;
                (step, event)
            }
        };
        let sequence = match self.last_sequence {
            // The first frame of all keeps its number: one detector, one numbering.
            None => frame,
            Some(last) => last.saturating_add(step.unwrap_or(1)),
        };
        self.last_sequence = Some(sequence);
        Some(Admitted { sequence, event })
    }

    /// The next sequence number for a frame the bridge makes itself (nobody visible).
    pub fn next_own(&mut self) -> u64 {
        let sequence = self.last_sequence.map_or(0, |s| s.saturating_add(1));
        self.last_sequence = Some(sequence);
        sequence
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(port: u16) -> Origin {
        Some(SocketAddr::from(([127, 0, 0, 1], port)))
    }

    /// (sequence, event) of an admitted frame, None if stale.
    fn take(
        s: &mut Sources,
        from: Origin,
        session: Option<u64>,
        frame: u64,
        capture: Option<u64>,
    ) -> Option<(u64, Option<Event>)> {
        s.admit(from, session, frame, capture)
            .map(|a| (a.sequence, a.event))
    }

    #[test]
    fn a_stray_far_ahead_frame_from_another_source_locks_nobody_out() {
        let mut s = Sources::default();
        let genuine = at(4000);
        for k in 1..=30 {
            let got = take(&mut s, genuine, None, k, Some(k * 10));
            assert_eq!(got.map(|g| g.0), Some(k));
        }
        assert_eq!(
            take(&mut s, at(4999), None, 1_000_000_000_000, Some(305)),
            Some((31, Some(Event::NewSource)))
        );
        for k in 31..=60 {
            assert_eq!(
                take(&mut s, genuine, None, k, Some(k * 10)).map(|g| g.0),
                Some(k + 1),
                "frame {k}"
            );
        }
    }

    #[test]
    fn a_far_ahead_frame_from_the_same_source_is_undone_by_the_next_genuine_one() {
        let mut s = Sources::default();
        let d = at(4000);
        assert!(take(&mut s, d, None, 1, Some(10)).is_some());
        assert!(take(&mut s, d, None, 1_000_000_000_000, Some(15)).is_some());
        assert_eq!(
            take(&mut s, d, None, 2, Some(20)),
            Some((
                3,
                Some(Event::Renumbered {
                    last: 1_000_000_000_000
                })
            ))
        );
        // The published sequence did not leap with it.
        assert_eq!(take(&mut s, d, None, 3, Some(30)), Some((4, None)));
    }

    #[test]
    fn restarts_are_recognised_and_repeats_and_reorders_are_stale() {
        let mut s = Sources::default();
        let d = at(4000);
        for k in 1..=10 {
            assert!(take(&mut s, d, Some(7), k, Some(k * 10)).is_some());
        }
        // Repeated and reordered: stale.
        assert_eq!(take(&mut s, d, Some(7), 10, Some(100)), None);
        assert_eq!(take(&mut s, d, Some(7), 8, Some(80)), None);
        // A gap of dropped frames shows in the published sequence.
        assert_eq!(take(&mut s, d, Some(7), 13, Some(130)), Some((13, None)));
        // A new session: its frame 1 is taken.
        assert_eq!(
            take(&mut s, d, Some(8), 1, Some(140)),
            Some((14, Some(Event::NewSession { from: Some(7) })))
        );
        assert_eq!(take(&mut s, d, Some(8), 2, Some(150)), Some((15, None)));
        // A late frame of the session it left: stale, not another restart.
        assert_eq!(take(&mut s, d, Some(7), 14, Some(135)), None);
        // One datagram under another session (forged from the detector's address), then the
        // detector going on: taken again, as a switch back.
        assert!(take(&mut s, d, Some(666), 1_000_000, Some(155)).is_some());
        assert_eq!(
            take(&mut s, d, Some(8), 3, Some(160)).map(|g| g.1),
            Some(Some(Event::NewSession { from: Some(666) }))
        );
        assert_eq!(
            take(&mut s, d, Some(8), 4, Some(170)).map(|g| g.1),
            Some(None)
        );
        // Without sessions: back with a newer stamp is a restart, with an older one stale.
        let e = at(5000);
        assert!(take(&mut s, e, None, 500, Some(1000)).is_some());
        assert_eq!(take(&mut s, e, None, 499, Some(990)), None);
        assert_eq!(
            take(&mut s, e, None, 1, Some(1010)).map(|g| g.1),
            Some(Some(Event::Renumbered { last: 500 }))
        );
        // Without stamps: a small step back is a reorder, a big one a restart.
        let f = at(6000);
        assert!(take(&mut s, f, None, 500, None).is_some());
        assert_eq!(take(&mut s, f, None, 480, None), None);
        assert!(
            take(&mut s, f, None, 1, None)
                .unwrap()
                .1
                .unwrap()
                .is_restart()
        );
    }

    #[test]
    fn sources_are_bounded_and_the_bridge_numbers_its_own_frames_after_theirs() {
        let mut s = Sources::default();
        for port in 0..100 {
            assert!(take(&mut s, at(port), None, 5, None).is_some());
        }
        assert_eq!(s.tracks.len(), MAX_SOURCES);
        let last = s.last_sequence.unwrap();
        assert_eq!(s.next_own(), last + 1);
        // The capture path's own camera is a source like any other.
        assert_eq!(
            take(&mut s, None, None, 1, Some(1)).map(|g| g.0),
            Some(last + 2)
        );
        assert_eq!(Sources::default().next_own(), 0);
    }
}
