//! Perimeter across hosts: `perimeter_bridge` joins one host's bus (an iceoryx2 namespace) and
//! a Zenoh session, and forwards the channels it is told to between them, byte for byte
//! ([`wire`]), keeping each channel's history (a late joiner gets the plan) and watching the
//! other hosts' heartbeats ([`peers`]): a host that falls silent for the deadline stops every
//! robot whose commands came from it. The heartbeats also measure the hosts' clock offsets
//! ([`clocks`]), by which every imported sample's stamps are moved onto the receiving host's
//! clock ([`stamps`]). After a stall, the robots a bridge stopped stay stopped until the plan
//! has taken note of them ([`hold`]). docs/hosts.md.

pub mod channels;
pub mod clocks;
pub mod hold;
pub mod peers;
pub mod stamps;
pub mod wire;

/// The Zenoh crate the bridge is built on (for its tests' own sessions).
#[cfg(feature = "zenoh")]
pub use zenoh;
