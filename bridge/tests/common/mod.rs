//! What the bridge's end-to-end tests share.

/// The clock offset (s) a bridge's log says it measured, from the number after `prefix`
/// ("its clock -1000.000012 s from ours, …"): compared as a number, since the estimate falls
/// either side of the true offset by up to the round trip.
pub fn offset_after(log: &str, prefix: &str) -> f64 {
    log.split(prefix)
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no offset after {prefix:?} in {log}"))
}
