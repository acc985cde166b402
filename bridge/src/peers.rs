//! Which other hosts' bridges are alive: each bridge puts a heartbeat every [`HEARTBEAT_MS`];
//! one not heard for the deadline (default [`DEADLINE_MS`]) is lost — a killed bridge, a dead
//! host or a partitioned network look the same — until it is heard again.

/// Heartbeat period (ms).
pub const HEARTBEAT_MS: u64 = 50;
/// Silence after which a peer is lost (ms): six heartbeats.
pub const DEADLINE_MS: u64 = 300;

/// What changed about a peer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Change {
    /// Heard for the first time.
    Joined(String),
    /// Silent for the deadline.
    Lost(String),
    /// Heard again after it was lost.
    Regained(String),
}

#[derive(Debug)]
struct Peer {
    name: String,
    last_ns: Option<u64>,
    lost: bool,
}

/// The expected peers and when each was last heard.
#[derive(Debug)]
pub struct Peers {
    deadline_ns: u64,
    peers: Vec<Peer>,
    /// Times a peer was lost (the verdict's network stalls).
    pub stalls: u64,
}

impl Peers {
    /// Peers `names`, lost after `deadline_ns` of silence.
    pub fn new(names: &[String], deadline_ns: u64) -> Peers {
        Peers {
            deadline_ns,
            peers: names
                .iter()
                .map(|n| Peer {
                    name: n.clone(),
                    last_ns: None,
                    lost: false,
                })
                .collect(),
            stalls: 0,
        }
    }

    /// A heartbeat from `name` at `now_ns` (unknown names are ignored).
    pub fn heard(&mut self, name: &str, now_ns: u64) -> Option<Change> {
        let p = self.peers.iter_mut().find(|p| p.name == name)?;
        let change = match (p.last_ns, p.lost) {
            (None, _) => Some(Change::Joined(p.name.clone())),
            (Some(_), true) => Some(Change::Regained(p.name.clone())),
            _ => None,
        };
        p.last_ns = Some(now_ns);
        p.lost = false;
        change
    }

    /// Peers silent for the deadline at `now_ns`, each reported once per silence.
    pub fn check(&mut self, now_ns: u64) -> Vec<Change> {
        let mut out = Vec::new();
        for p in &mut self.peers {
            if let Some(last) = p.last_ns
                && !p.lost
                && now_ns.saturating_sub(last) > self.deadline_ns
            {
                p.lost = true;
                self.stalls += 1;
                out.push(Change::Lost(p.name.clone()));
            }
        }
        out
    }

    /// Every peer heard and not lost yet, lost at once: this bridge itself stood still for the
    /// deadline (frozen, starved of the CPU), so it cannot vouch for any link; the heartbeats
    /// that queued meanwhile look fresh once it runs again, and would hide the gap.
    pub fn lose_all(&mut self) -> Vec<Change> {
        let mut out = Vec::new();
        for p in &mut self.peers {
            if p.last_ns.is_some() && !p.lost {
                p.lost = true;
                self.stalls += 1;
                out.push(Change::Lost(p.name.clone()));
            }
        }
        out
    }

    /// Whether every expected peer has been heard and none is lost.
    pub fn all_up(&self) -> bool {
        self.peers.iter().all(|p| p.last_ns.is_some() && !p.lost)
    }

    /// Whether any peer is lost now.
    pub fn any_lost(&self) -> bool {
        self.peers.iter().any(|p| p.lost)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_silent_peer_is_lost_once_and_regained_when_heard() {
        let mut peers = Peers::new(&["driver-host".into(), "camera-host".into()], 300 * MS);
        assert!(!peers.all_up());
        assert_eq!(
            peers.heard("driver-host", 0),
            Some(Change::Joined("driver-host".into()))
        );
        assert_eq!(peers.heard("stranger", 0), None);
        assert_eq!(
            peers.heard("camera-host", 10 * MS),
            Some(Change::Joined("camera-host".into()))
        );
        assert!(peers.all_up());
        for t in (50..=300).step_by(50) {
            assert_eq!(peers.heard("driver-host", t * MS), None);
            assert!(peers.check(t * MS).is_empty(), "{t} ms");
        }
        // camera-host last heard at 10 ms: lost just after 310 ms, and said once.
        assert!(peers.check(310 * MS).is_empty());
        assert_eq!(
            peers.check(311 * MS),
            vec![Change::Lost("camera-host".into())]
        );
        assert!(
            peers
                .check(900 * MS)
                .iter()
                .all(|c| c != &Change::Lost("camera-host".into()))
        );
        assert!(peers.any_lost() && !peers.all_up());
        assert_eq!(
            peers.heard("camera-host", 950 * MS),
            Some(Change::Regained("camera-host".into()))
        );
        assert_eq!(
            peers.stalls, 2,
            "camera-host, and driver-host silent since 300 ms"
        );
    }

    #[test]
    fn a_bridge_that_stood_still_loses_every_peer_it_had() {
        let mut peers = Peers::new(&["a".into(), "b".into(), "c".into()], 300 * MS);
        peers.heard("a", 0);
        peers.heard("b", 0);
        assert_eq!(
            peers.check(400 * MS),
            vec![Change::Lost("a".into()), Change::Lost("b".into())]
        );
        peers.heard("a", 410 * MS);
        // b is lost already and c never joined: only a.
        assert_eq!(peers.lose_all(), vec![Change::Lost("a".into())]);
        assert_eq!(peers.stalls, 3);
        assert_eq!(
            peers.heard("a", 420 * MS),
            Some(Change::Regained("a".into()))
        );
    }
}
