//! Per-hop latency histograms as one SVG: logarithmic latency axis (10 bins per decade), one
//! panel per hop, with the median and the 99th percentile marked.

use super::hops::{HOPS, HopHistograms};
use std::fmt::Write;

const W: f64 = 720.0;
const PANEL: f64 = 130.0;
const LEFT: f64 = 60.0;
const BINS_PER_DECADE: f64 = 10.0;

/// The SVG document.
pub fn histograms(h: &HopHistograms) -> String {
    // Common axis over every hop: from the decade below the smallest to the one above the largest.
    let (mut lo, mut hi) = (u64::MAX, 0u64);
    for i in 0..HOPS.len() {
        let hist = h.histogram(i);
        if !hist.is_empty() {
            lo = lo.min(hist.min());
            hi = hi.max(hist.max());
        }
    }
    let mut svg = String::new();
    let height = PANEL * HOPS.len() as f64 + 40.0;
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{height}" font-family="sans-serif" font-size="11"><rect width="100%" height="100%" fill="white"/>"#
    );
    if hi == 0 {
        svg.push_str(r#"<text x="20" y="30">no samples</text></svg>"#);
        return svg;
    }
    let d0 = (lo.max(1) as f64 * 1e-3).log10().floor();
    let d1 = (hi as f64 * 1e-3).log10().ceil().max(d0 + 1.0);
    let x = |us: f64| LEFT + (us.max(1e-9).log10() - d0) / (d1 - d0) * (W - LEFT - 20.0);
    let bins = ((d1 - d0) * BINS_PER_DECADE) as usize;
    for (i, name) in HOPS.iter().enumerate() {
        let hist = h.histogram(i);
        let top = 20.0 + PANEL * i as f64;
        let base = top + PANEL - 30.0;
        let _ = write!(
            svg,
            r#"<text x="{LEFT}" y="{}" font-weight="bold">{name} ({} samples)</text>"#,
            top + 10.0,
            hist.len()
        );
        let edge = |b: usize| 10f64.powf(d0 + b as f64 / BINS_PER_DECADE) * 1e3; // ns
        let counts: Vec<u64> = (0..bins)
            .map(|b| {
                let (a, z) = (edge(b).ceil() as u64, edge(b + 1).ceil() as u64);
                if z > a {
                    hist.count_between(a, z - 1)
                } else {
                    0
                }
            })
            .collect();
        let peak = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
        for (b, &c) in counts.iter().enumerate() {
            if c == 0 {
                continue;
            }
            let (xa, xb) = (x(edge(b) * 1e-3), x(edge(b + 1) * 1e-3));
            // The tallest bar ends below the two label lines (top + 24 and + 36), so no label
            // is drawn over a bar.
            let bh = c as f64 / peak * (PANEL - 72.0);
            let _ = write!(
                svg,
                r##"<rect x="{xa:.1}" y="{:.1}" width="{:.1}" height="{bh:.1}" fill="#4878a8"><title>{c}</title></rect>"##,
                base - bh,
                (xb - xa - 0.5).max(0.5)
            );
        }
        let _ = write!(
            svg,
            r#"<line x1="{LEFT}" y1="{base}" x2="{}" y2="{base}" stroke="black"/>"#,
            W - 20.0
        );
        for d in d0 as i32..=d1 as i32 {
            let xd = x(10f64.powi(d));
            let label = match d {
                d if d < 3 => format!("{} µs", 10f64.powi(d)),
                d if d < 6 => format!("{} ms", 10f64.powi(d - 3)),
                d => format!("{} s", 10f64.powi(d - 6)),
            };
            let _ = write!(
                svg,
                r#"<line x1="{xd:.1}" y1="{base}" x2="{xd:.1}" y2="{}" stroke="black"/><text x="{xd:.1}" y="{}" text-anchor="middle">{label}</text>"#,
                base + 4.0,
                base + 16.0
            );
        }
        if !hist.is_empty() {
            // One label line each: p50 and p99 are often close together.
            for (q, color, label, line) in [(0.5, "#2a2", "p50", 0.0), (0.99, "#c33", "p99", 12.0)]
            {
                let v = hist.value_at_quantile(q) as f64 * 1e-3;
                let xv = x(v);
                let _ = write!(
                    svg,
                    r##"<line x1="{xv:.1}" y1="{}" x2="{xv:.1}" y2="{base}" stroke="{color}" stroke-dasharray="3,2"/><text x="{:.1}" y="{}" fill="{color}" stroke="#fff" stroke-width="3" paint-order="stroke">{label} {v:.1} µs</text>"##,
                    top + 16.0,
                    xv + 3.0,
                    top + 24.0 + line
                );
            }
        }
    }
    svg.push_str("</svg>");
    svg
}
