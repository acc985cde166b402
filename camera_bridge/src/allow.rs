//! Whom `camera_bridge run` hears: `--allow-from ADDR[/PREFIX]` (repeatable), else the first
//! source heard, or any loopback address when the bridge listens on loopback (docs/camera.md
//! "Whom the bridge hears"). Datagrams from anyone else are dropped and counted as `foreign`.
//!
//! An address check is no authentication (UDP source addresses can be forged on the same
//! network); it keeps out the stray sender and the misconfigured one. `--key-file` is the
//! authentication.

use std::net::{IpAddr, SocketAddr};

/// One `--allow-from` network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Net {
    addr: IpAddr,
    prefix: u8,
}

impl Net {
    /// Parses `ADDR` or `ADDR/PREFIX` (prefix length in bits: 0–32 for IPv4, 0–128 for IPv6).
    pub fn parse(text: &str) -> Result<Net, String> {
        let expected = "expected ADDR or ADDR/PREFIX, e.g. 192.168.1.20 or 192.168.1.0/24";
        let (addr, prefix) = match text.split_once('/') {
            Some((a, p)) => (a, Some(p)),
            None => (text, None),
        };
        let addr: IpAddr = addr
            .trim()
            .parse()
            .map_err(|_| format!("{text:?}: not an IP address; {expected}"))?;
        let max = if addr.is_ipv4() { 32 } else { 128 };
        let prefix = match prefix {
            None => max,
            Some(p) => match p.trim().parse::<u8>() {
                Ok(n) if n <= max => n,
                _ => return Err(format!("{text:?}: prefix must be 0 to {max}; {expected}")),
            },
        };
        Ok(Net {
            addr: canonical(addr),
            prefix,
        })
    }

    /// Whether `ip` is in this network.
    pub fn contains(&self, ip: IpAddr) -> bool {
        let bits = |a: u128, width: u32| -> u128 {
            let keep = u32::from(self.prefix);
            if keep == 0 { 0 } else { a >> (width - keep) }
        };
        match (self.addr, canonical(ip)) {
            (IpAddr::V4(n), IpAddr::V4(a)) => {
                bits(u32::from(n).into(), 32) == bits(u32::from(a).into(), 32)
            }
            (IpAddr::V6(n), IpAddr::V6(a)) => bits(n.into(), 128) == bits(a.into(), 128),
            _ => false,
        }
    }
}

impl std::fmt::Display for Net {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.addr, self.prefix)
    }
}

/// A dual-stack socket reports IPv4 senders as `::ffff:a.b.c.d`: compare them as IPv4.
fn canonical(ip: IpAddr) -> IpAddr {
    match ip {
        IpAddr::V6(v6) => v6.to_ipv4_mapped().map_or(ip, IpAddr::V4),
        v4 => v4,
    }
}

/// Whom the bridge hears.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Allow {
    /// The `--allow-from` networks.
    Nets(Vec<Net>),
    /// Any loopback address: the bridge listens on loopback, so only this host can reach it.
    Loopback,
    /// The first source heard (its address, any port: a restarted detector sends from a new
    /// one), fixed from then on; None until it is heard. Heard means a datagram taken: valid,
    /// and signed when the bridge has a key, so that neither a port scanner's garbage nor an
    /// unsigned forgery arriving first can shut out the detector.
    First(Option<IpAddr>),
}

impl Allow {
    /// The policy for `--allow-from` values `nets` on a socket bound to `listen`.
    pub fn new(nets: Vec<Net>, listen: SocketAddr) -> Allow {
        if !nets.is_empty() {
            Allow::Nets(nets)
        } else if listen.ip().is_loopback() {
            Allow::Loopback
        } else {
            Allow::First(None)
        }
    }

    /// Whether a datagram from `from` is to be read (before the first source is heard,
    /// anyone's is).
    pub fn admits(&self, from: SocketAddr) -> bool {
        let ip = canonical(from.ip());
        match self {
            Allow::Nets(nets) => nets.iter().any(|n| n.contains(ip)),
            Allow::Loopback => ip.is_loopback(),
            Allow::First(Some(first)) => *first == ip,
            Allow::First(None) => true,
        }
    }

    /// A datagram from `from` was taken: under the first-heard default its address becomes the
    /// only one heard. True when that happened now (to be logged).
    pub fn heard(&mut self, from: SocketAddr) -> bool {
        match self {
            Allow::First(pinned @ None) => {
                *pinned = Some(canonical(from.ip()));
                true
            }
            _ => false,
        }
    }

    /// For the startup log.
    pub fn describe(&self) -> String {
        match self {
            Allow::Nets(nets) => {
                let each: Vec<String> = nets.iter().map(Net::to_string).collect();
                format!("hearing only {}", each.join(", "))
            }
            Allow::Loopback => "hearing only this host (loopback)".into(),
            Allow::First(_) => {
                "hearing only the first source heard (give --allow-from to choose it)".into()
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    #[test]
    fn networks_parse_and_contain_what_they_should() {
        let lan = Net::parse("192.168.1.0/24").unwrap();
        assert!(lan.contains("192.168.1.77".parse().unwrap()));
        assert!(!lan.contains("192.168.2.1".parse().unwrap()));
        // The IPv4-mapped form a dual-stack socket reports.
        assert!(lan.contains("::ffff:192.168.1.5".parse().unwrap()));
        let one = Net::parse("10.0.0.7").unwrap();
        assert_eq!(one.to_string(), "10.0.0.7/32");
        assert!(one.contains("10.0.0.7".parse().unwrap()));
        assert!(!one.contains("10.0.0.8".parse().unwrap()));
        assert!(
            Net::parse("0.0.0.0/0")
                .unwrap()
                .contains("8.8.8.8".parse().unwrap())
        );
        assert!(
            !Net::parse("0.0.0.0/0")
                .unwrap()
                .contains("::1".parse().unwrap())
        );
        let v6 = Net::parse("fd00::/8").unwrap();
        assert!(v6.contains("fd12::1".parse().unwrap()));
        assert!(!v6.contains("fe80::1".parse().unwrap()));
        for bad in [
            "",
            "lab",
            "10.0.0.1/33",
            "10.0.0.1/-1",
            "10.0.0.1/x",
            "::1/129",
        ] {
            let e = Net::parse(bad).unwrap_err();
            assert!(e.contains("expected ADDR or ADDR/PREFIX"), "{bad}: {e}");
        }
    }

    #[test]
    fn the_default_is_loopback_on_loopback_else_the_first_source_heard() {
        let mut a = Allow::new(Vec::new(), at("127.0.0.1:5600"));
        assert_eq!(a, Allow::Loopback);
        assert!(a.admits(at("127.0.0.2:9")));
        assert!(!a.admits(at("192.168.1.3:9")));
        assert!(!a.heard(at("127.0.0.2:9")), "nothing to pin");
        let mut a = Allow::new(Vec::new(), at("0.0.0.0:5600"));
        // Read from anyone until a datagram is taken; then only from its host.
        assert!(a.admits(at("10.0.0.66:9")) && a.admits(at("192.168.1.3:4000")));
        assert!(a.heard(at("192.168.1.3:4000")));
        assert!(!a.heard(at("192.168.1.3:4000")), "pinned once");
        // Another port of the same host: the detector restarted.
        assert!(a.admits(at("192.168.1.3:4001")));
        assert!(!a.admits(at("192.168.1.4:4000")) && !a.admits(at("10.0.0.66:9")));
        let a = Allow::new(vec![Net::parse("127.0.0.1").unwrap()], at("127.0.0.1:5600"));
        assert!(a.admits(at("127.0.0.1:1")));
        assert!(!a.admits(at("127.0.0.2:1")));
    }
}
