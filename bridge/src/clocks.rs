//! Every stamp on a host's bus is that host's `CLOCK_MONOTONIC`, which counts from its own boot:
//! two machines' stamps differ by hours. The bridges measure the offset between their clocks
//! from the heartbeats they already exchange, the way NTP does, and every imported sample's
//! stamps are moved onto the receiving host's clock ([`crate::stamps`]), so that the driver's
//! pose-age check and the trackers' plan clock work across hosts as on one.
//!
//! A heartbeat carries its send time t1 and, for every bridge heard lately, the last
//! heartbeat's send time from that bridge with how long it has been held. Bridge A sends at
//! t1 (its clock); B receives it at t2 and sends its own next heartbeat at t3 (B's clock),
//! echoing t1 and t3 − t2; A receives that at t4. Then
//!
//!   round trip δ = (t4 − t1) − (t3 − t2),   offset θ = B − A = ((t2 − t1) + (t3 − t4)) / 2,
//!
//! and θ is off by at most δ/2 (the two legs' asymmetry). Of the measurements of the last
//! [`WINDOW_NS`] the one with the shortest round trip is kept (the least queued), which also
//! follows the clocks' drift (tens of ppm: microseconds over the window).

use std::collections::{HashMap, VecDeque};

/// How far back measurements are kept (ns).
pub const WINDOW_NS: u64 = 10_000_000_000;
/// A heartbeat older than this is not echoed (ns): its round trip would say nothing.
const ECHO_WITHIN_NS: u64 = 1_000_000_000;
/// Most measurements kept per peer (20 heartbeats a second over the window).
const MAX_SAMPLES: usize = 256;
/// Most echoes a heartbeat carries (a lab has a handful of hosts).
const MAX_ECHOES: usize = 64;

/// One bridge's heartbeat: its send time, and echoes of the others'.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Beat {
    /// When it was sent (sender's clock, ns).
    pub sent_ns: u64,
    /// The heartbeats it answers.
    pub echoes: Vec<Echo>,
}

/// The last heartbeat heard from one bridge, echoed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Echo {
    /// Whose heartbeat it was.
    pub name: String,
    /// Its send time (that bridge's clock).
    pub their_sent_ns: u64,
    /// How long it was held before this heartbeat went out (echoing bridge's clock).
    pub held_ns: u64,
}

/// Why a heartbeat was not understood.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("malformed heartbeat ({0})")]
pub struct BeatError(&'static str);

impl Beat {
    /// Little-endian: `sent_ns` u64, echo count u16, then per echo: name length u16, name,
    /// `their_sent_ns` u64, `held_ns` u64.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(10 + self.echoes.len() * 32);
        out.extend_from_slice(&self.sent_ns.to_le_bytes());
        out.extend_from_slice(&(self.echoes.len() as u16).to_le_bytes());
        for e in &self.echoes {
            out.extend_from_slice(&(e.name.len() as u16).to_le_bytes());
            out.extend_from_slice(e.name.as_bytes());
            out.extend_from_slice(&e.their_sent_ns.to_le_bytes());
            out.extend_from_slice(&e.held_ns.to_le_bytes());
        }
        out
    }

    /// The heartbeat in `bytes`, all of them.
    pub fn decode(bytes: &[u8]) -> Result<Beat, BeatError> {
        let mut at = 0;
        let mut take = |n: usize| {
            let b = bytes.get(at..at + n).ok_or(BeatError("truncated"))?;
            at += n;
            Ok::<_, BeatError>(b)
        };
        let u64_of = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
        let u16_of = |b: &[u8]| u16::from_le_bytes([b[0], b[1]]) as usize;
        let sent_ns = u64_of(take(8)?);
        let n = u16_of(take(2)?);
        if n > MAX_ECHOES {
            return Err(BeatError("too many echoes"));
        }
        let mut echoes = Vec::with_capacity(n);
        for _ in 0..n {
            let len = u16_of(take(2)?);
            let name = std::str::from_utf8(take(len)?)
                .map_err(|_| BeatError("a name that is not UTF-8"))?
                .to_string();
            let their_sent_ns = u64_of(take(8)?);
            let held_ns = u64_of(take(8)?);
            echoes.push(Echo {
                name,
                their_sent_ns,
                held_ns,
            });
        }
        if take(1).is_ok() {
            return Err(BeatError("trailing bytes"));
        }
        Ok(Beat { sent_ns, echoes })
    }
}

/// The offset of a peer's clock from this host's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Offset {
    /// Peer's clock minus this host's (ns).
    pub ns: i64,
    /// The round trip it was measured over (ns): the offset is within half of it.
    pub round_trip_ns: u64,
}

impl Offset {
    /// A stamp of the peer's clock on this host's; 0 (no stamp) stays 0.
    pub fn to_local(&self, stamp: u64) -> u64 {
        if stamp == 0 {
            return 0;
        }
        // An event before this host's boot has no stamp of its own: the earliest one.
        stamp.saturating_add_signed(-self.ns).max(1)
    }
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    at_ns: u64,
    offset: Offset,
}

#[derive(Debug, Default)]
struct PeerClock {
    /// Their last heartbeat: its send time (theirs) and when it came (ours).
    last: Option<(u64, u64)>,
    samples: VecDeque<Sample>,
}

/// The other bridges' clocks as this one measures them.
#[derive(Debug)]
pub struct Clocks {
    name: String,
    peers: HashMap<String, PeerClock>,
}

impl Clocks {
    /// Clocks measured by the bridge called `name`.
    pub fn new(name: &str) -> Clocks {
        Clocks {
            name: name.to_string(),
            peers: HashMap::new(),
        }
    }

    /// This bridge's heartbeat, to be sent at `now_ns`.
    pub fn beat(&self, now_ns: u64) -> Beat {
        let mut echoes: Vec<Echo> = self
            .peers
            .iter()
            .filter_map(|(name, p)| {
                let (their_sent_ns, received) = p.last?;
                let held_ns = now_ns.checked_sub(received)?;
                (held_ns <= ECHO_WITHIN_NS).then(|| Echo {
                    name: name.clone(),
                    their_sent_ns,
                    held_ns,
                })
            })
            .collect();
        echoes.sort_by(|a, b| a.name.cmp(&b.name));
        echoes.truncate(MAX_ECHOES);
        Beat {
            sent_ns: now_ns,
            echoes,
        }
    }

    /// `from`'s heartbeat, received at `now_ns`; returns the offset measured if it echoed one
    /// of ours.
    pub fn heard(&mut self, from: &str, beat: &Beat, now_ns: u64) -> Option<Offset> {
        if from == self.name {
            return None;
        }
        let peer = self.peers.entry(from.to_string()).or_default();
        peer.last = Some((beat.sent_ns, now_ns));
        let echo = beat.echoes.iter().find(|e| e.name == self.name)?;
        // t1 = our send, t2 = t3 − held (theirs), t3 = their send, t4 = now.
        let (t1, t3, t4) = (
            echo.their_sent_ns as i128,
            beat.sent_ns as i128,
            now_ns as i128,
        );
        let held = echo.held_ns as i128;
        let round_trip = (t4 - t1) - held;
        // A heartbeat of ours from the future, or one held longer than it was away, is not an
        // answer to one of ours (a restarted peer echoing our previous life, or garbage).
        if t1 > t4 || round_trip < 0 || round_trip > ECHO_WITHIN_NS as i128 {
            return None;
        }
        let offset = Offset {
            ns: i64::try_from(((t3 - held - t1) + (t3 - t4)) / 2).ok()?,
            round_trip_ns: round_trip as u64,
        };
        peer.samples.push_back(Sample {
            at_ns: now_ns,
            offset,
        });
        // The window, but never the newest: a peer that stops answering keeps its last offset.
        while peer.samples.len() > MAX_SAMPLES
            || peer.samples.len() > 1
                && peer
                    .samples
                    .front()
                    .is_some_and(|s| now_ns.saturating_sub(s.at_ns) > WINDOW_NS)
        {
            peer.samples.pop_front();
        }
        Some(offset)
    }

    /// `name`'s clock offset: of the window's measurements, the shortest round trip's. None
    /// until one round trip was measured.
    pub fn offset(&self, name: &str) -> Option<Offset> {
        self.peers
            .get(name)?
            .samples
            .iter()
            .min_by_key(|s| s.offset.round_trip_ns)
            .map(|s| s.offset)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const MS: u64 = 1_000_000;

    #[test]
    fn heartbeats_round_trip_and_garbage_is_refused() {
        let beat = Beat {
            sent_ns: 123_456_789,
            echoes: vec![
                Echo {
                    name: "driver".into(),
                    their_sent_ns: 5,
                    held_ns: 7,
                },
                Echo {
                    name: "camera-höst".into(),
                    their_sent_ns: u64::MAX,
                    held_ns: 0,
                },
            ],
        };
        let bytes = beat.encode();
        assert_eq!(Beat::decode(&bytes), Ok(beat));
        for cut in 0..bytes.len() {
            assert!(Beat::decode(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        let mut long = bytes.clone();
        long.push(0);
        assert!(Beat::decode(&long).is_err());
        let mut many = 9u64.to_le_bytes().to_vec();
        many.extend_from_slice(&u16::MAX.to_le_bytes());
        assert!(Beat::decode(&many).is_err());
    }

    /// Two simulated hosts whose clocks differ by hours, exchanging heartbeats over links with
    /// random, asymmetric delays: each side's estimate is within half the best round trip of
    /// the true offset, the two estimates are opposite, and translated stamps land on the
    /// receiver's clock.
    #[test]
    fn the_offset_is_measured_within_half_the_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(28);
        for trial in 0..20 {
            // B's clock = A's + theta; A's clock is "true" time.
            let theta: i64 = rng.random_range(-3_600_000_000_000..3_600_000_000_000);
            let (mut a, mut b) = (Clocks::new("a"), Clocks::new("b"));
            let to_b = |t: u64| t.saturating_add_signed(theta);
            // Heartbeats in flight: (arrival true time, to b?, beat).
            let mut flight: Vec<(u64, bool, Beat)> = Vec::new();
            let start = 4_000_000_000_000u64;
            let (mut next_a, mut next_b) = (start, start + rng.random_range(0..50 * MS));
            let end = start + 3_000 * MS;
            let mut t = start;
            while t < end {
                t += MS / 4;
                if t >= next_a {
                    let delay = rng.random_range(MS / 10..3 * MS);
                    flight.push((t + delay, true, a.beat(t)));
                    next_a += 50 * MS;
                }
                if t >= next_b {
                    let delay = rng.random_range(MS / 10..8 * MS);
                    flight.push((t + delay, false, b.beat(to_b(t))));
                    next_b += 50 * MS;
                }
                flight.retain(|(due, to_b_side, beat)| {
                    if *due > t {
                        return true;
                    }
                    if *to_b_side {
                        b.heard("a", beat, to_b(t));
                    } else {
                        a.heard("b", beat, t);
                    }
                    false
                });
            }
            let (ab, ba) = (a.offset("b").unwrap(), b.offset("a").unwrap());
            for (got, truth) in [(ab, theta), (ba, -theta)] {
                let err = (got.ns - truth).unsigned_abs();
                assert!(
                    err <= got.round_trip_ns / 2 + 1,
                    "trial {trial}: off by {err} ns over a {} ns round trip",
                    got.round_trip_ns
                );
                assert!(got.round_trip_ns < 4 * MS, "trial {trial}: best {got:?}");
            }
            // A stamp B took at true time t is t on A's clock, within the bound.
            let stamp_b = to_b(end);
            let on_a = ab.to_local(stamp_b);
            assert!(on_a.abs_diff(end) <= ab.round_trip_ns / 2 + 1);
            assert_eq!(ab.to_local(0), 0, "no stamp stays no stamp");
        }
    }

    #[test]
    fn nothing_is_measured_without_an_echo_of_ours() {
        let mut a = Clocks::new("a");
        let stranger = Beat {
            sent_ns: 10 * MS,
            echoes: vec![Echo {
                name: "c".into(),
                their_sent_ns: 0,
                held_ns: 0,
            }],
        };
        assert_eq!(a.heard("b", &stranger, 20 * MS), None);
        assert_eq!(a.offset("b"), None);
        // Our own heartbeat coming back round is not a peer.
        let own = a.beat(30 * MS);
        assert_eq!(a.heard("a", &own, 31 * MS), None);
        // b now echoes the heartbeat we sent at 30 ms, which it held 2 ms; it comes back at
        // 35 ms: a 3 ms round trip.
        let answer = Beat {
            sent_ns: 500 * MS,
            echoes: vec![Echo {
                name: "a".into(),
                their_sent_ns: 30 * MS,
                held_ns: 2 * MS,
            }],
        };
        let got = a.heard("b", &answer, 35 * MS).unwrap();
        assert_eq!(got.round_trip_ns, 3 * MS);
        // t2 = 498, t1 = 30, t3 = 500, t4 = 35: θ = (468 + 465) / 2 = 466.5 ms.
        assert_eq!(got.ns, 466_500_000);
        // An echo that says it was held longer than it was away is refused.
        let impossible = Beat {
            echoes: vec![Echo {
                held_ns: 10 * MS,
                ..answer.echoes[0].clone()
            }],
            ..answer
        };
        assert_eq!(a.heard("b", &impossible, 36 * MS), None);
        assert_eq!(a.offset("b"), Some(got));
        // b's last heartbeat is echoed in ours, until it is a second old.
        assert_eq!(a.beat(40 * MS).echoes[0].held_ns, 4 * MS);
        assert!(a.beat(1_100 * MS).echoes.is_empty());
    }
}
