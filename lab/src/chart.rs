//! Time-series charts for the report, as inline SVG: one line per robot in its colour, labelled
//! axes with units, "nice" ticks, a legend, and an optional reference line (even spacing, a
//! limit).

use std::fmt::Write;

const W: f64 = 760.0;
const H: f64 = 240.0;
const LEFT: f64 = 64.0;
const RIGHT: f64 = 16.0;
const TOP: f64 = 28.0;
const BOTTOM: f64 = 44.0;

/// One chart.
pub struct Chart<'a> {
    /// Title above the plot.
    pub title: &'a str,
    /// Label of the x axis, with its unit.
    pub x_label: &'a str,
    /// Label of the y axis, with its unit.
    pub y_label: &'a str,
    /// (robot id, points (x, y)) per line.
    pub series: Vec<(u32, Vec<(f64, f64)>)>,
    /// A horizontal reference line (y, label).
    pub reference: Option<(f64, &'a str)>,
    /// The lines' names in the legend, in order; empty: "robot ID".
    pub names: &'a [&'a str],
}

/// Tick spacing of 1, 2 or 5 × 10^k giving about `count` ticks over `span`.
pub fn tick_step(span: f64, count: f64) -> f64 {
    if !(span > 0.0 && span.is_finite()) {
        return 1.0;
    }
    let raw = span / count;
    let k = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * k)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * k)
}

fn label(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    // A tick at zero reached from below (-1e-17) reads "0", not "-0".
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    format!("{v:.decimals$}")
}

impl Chart<'_> {
    /// The SVG element.
    pub fn svg(&self) -> String {
        let points = self.series.iter().flat_map(|(_, p)| p.iter());
        let (mut x0, mut x1, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
        for &(x, y) in points.filter(|(x, y)| x.is_finite() && y.is_finite()) {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
        if let Some((r, _)) = self.reference {
            y1 = y1.max(r);
        }
        let mut s = format!(
            r##"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{}" font-family="sans-serif" font-size="11"><rect width="100%" height="100%" fill="#fff"/><text x="{LEFT}" y="16" font-size="13" font-weight="bold">{}</text>"##,
            H + 22.0,
            self.title
        );
        if !x0.is_finite() {
            s.push_str(r#"<text x="64" y="60">no samples</text></svg>"#);
            return s;
        }
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        let ystep = tick_step(y1.max(1e-9), 5.0);
        let y1 = (y1 / ystep).ceil().max(1.0) * ystep;
        let xstep = tick_step(x1 - x0, 8.0);
        let (pw, ph) = (W - LEFT - RIGHT, H - TOP - BOTTOM);
        let px = |x: f64| LEFT + (x - x0) / (x1 - x0) * pw;
        let py = |y: f64| TOP + ph - (y / y1).clamp(0.0, 1.0) * ph;
        let _ = write!(
            s,
            r##"<rect x="{LEFT}" y="{TOP}" width="{pw}" height="{ph}" fill="none" stroke="#999"/>"##
        );
        let mut y = 0.0;
        while y <= y1 + ystep * 1e-6 {
            let _ = write!(
                s,
                r##"<line x1="{LEFT}" x2="{}" y1="{yy:.1}" y2="{yy:.1}" stroke="#eee"/><text x="{}" y="{:.1}" text-anchor="end">{}</text>"##,
                LEFT + pw,
                LEFT - 4.0,
                py(y) + 4.0,
                label(y, ystep),
                yy = py(y)
            );
            y += ystep;
        }
        let mut x = (x0 / xstep).ceil() * xstep;
        while x <= x1 + xstep * 1e-6 {
            let _ = write!(
                s,
                r##"<line x1="{xx:.1}" x2="{xx:.1}" y1="{}" y2="{}" stroke="#999"/><text x="{xx:.1}" y="{}" text-anchor="middle">{}</text>"##,
                TOP + ph,
                TOP + ph + 4.0,
                TOP + ph + 16.0,
                label(x, xstep),
                xx = px(x)
            );
            x += xstep;
        }
        let _ = write!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text><text transform="translate(14,{}) rotate(-90)" text-anchor="middle">{}</text>"#,
            LEFT + pw / 2.0,
            TOP + ph + 32.0,
            self.x_label,
            TOP + ph / 2.0,
            self.y_label
        );
        for (id, pts) in &self.series {
            let d: Vec<String> = pts
                .iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y)))
                .collect();
            let _ = write!(
                s,
                r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="1.2"/>"#,
                d.join(" "),
                view::palette::hex(*id)
            );
        }
        // The reference over the data, not under it (a flat series would hide it), its label
        // on a white halo.
        if let Some((r, text)) = self.reference {
            let _ = write!(
                s,
                r##"<line x1="{LEFT}" x2="{}" y1="{yy:.1}" y2="{yy:.1}" stroke="#444" stroke-width="1.5" stroke-dasharray="5,3"/><text x="{}" y="{:.1}" text-anchor="end" fill="#444" stroke="#fff" stroke-width="3" paint-order="stroke">{text}</text>"##,
                LEFT + pw,
                LEFT + pw - 4.0,
                py(r) - 4.0,
                yy = py(r)
            );
        }
        if self.names.is_empty() {
            s.push_str(&legend(
                self.series.iter().map(|(id, _)| *id),
                LEFT,
                H + 14.0,
            ));
        } else {
            for (k, ((id, _), name)) in self.series.iter().zip(self.names).enumerate() {
                let xk = LEFT + 150.0 * k as f64;
                let _ = write!(
                    s,
                    r#"<rect x="{xk}" y="{}" width="12" height="12" fill="{}"/><text x="{}" y="{}" font-size="11">{name}</text>"#,
                    H + 4.0,
                    view::palette::hex(*id),
                    xk + 16.0,
                    H + 14.0
                );
            }
        }
        s.push_str("</svg>");
        s
    }
}

/// A row of colour swatches "robot 0, robot 1, …" starting at (x, y) (SVG fragment).
pub fn legend(ids: impl Iterator<Item = u32>, x: f64, y: f64) -> String {
    let mut s = String::new();
    for (k, id) in ids.enumerate() {
        let xk = x + 80.0 * k as f64;
        let _ = write!(
            s,
            r#"<rect x="{xk}" y="{}" width="12" height="12" fill="{}"/><text x="{}" y="{y}" font-size="11">robot {id}</text>"#,
            y - 10.0,
            view::palette::hex(id),
            xk + 16.0
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_one_two_or_five_times_a_power_of_ten() {
        assert_eq!(tick_step(10.0, 5.0), 2.0);
        assert_eq!(tick_step(37.0, 8.0), 5.0);
        assert_eq!(tick_step(0.06, 5.0), 0.02);
        assert_eq!(tick_step(0.0, 5.0), 1.0);
        assert_eq!(label(0.04, 0.02), "0.04");
        assert_eq!(label(30.0, 5.0), "30");
        assert_eq!(label(-1e-17, 5.0), "0");
    }

    #[test]
    fn a_chart_labels_its_axes_and_names_every_robot() {
        let c = Chart {
            title: "speed",
            x_label: "plan time (s)",
            y_label: "speed (cm/s)",
            series: vec![(0, vec![(0.0, 1.0), (10.0, 9.0)]), (3, vec![(0.0, 2.0)])],
            reference: Some((5.0, "limit")),
            names: &[],
        }
        .svg();
        for text in [
            "plan time (s)",
            "speed (cm/s)",
            "robot 0",
            "robot 3",
            "limit",
            ">10<",
        ] {
            assert!(c.contains(text), "{text} missing");
        }
        assert!(c.contains(view::palette::hex(3)));
    }
}
