//! Printable tags (`camera_bridge tags`): an SVG sheet at true size, in millimetres, drawn from
//! the same code tables the detector decodes, so a printed tag reads with the id and the heading
//! the bridge expects. Each tag is printed upright: its top edge (marked "front ▲") is the edge
//! that faces the robot's front, and its id and black-square size are written under it; a
//! 100 mm scale bar checks the printer's scaling. With `--board COLSxROWS` the tags are laid
//! out as a calibration board instead (`Board`: `calibrate-lens` knows where each corner is).

use crate::tags::{Family, pattern};
use std::fmt::Write as _;

/// A calibration board: tags in a grid, row-major from the top-left as printed.
#[derive(Debug, Clone, PartialEq)]
pub struct Board {
    /// Tag ids, row-major from the top-left.
    pub ids: Vec<u32>,
    /// Columns.
    pub cols: usize,
    /// Side of each tag's black square (m).
    pub size: f64,
    /// Centre-to-centre distance of neighbouring tags (m).
    pub pitch: f64,
}

impl Board {
    /// `ids` of `family` (as many as `cols × rows`) on a `COLSxROWS` grid.
    pub fn new(
        family: Family,
        grid: &str,
        ids: Vec<u32>,
        size: f64,
        pitch: f64,
    ) -> Result<Board, String> {
        let (c, r) = grid
            .split_once(['x', 'X'])
            .ok_or_else(|| format!("--board {grid}: expected COLSxROWS, e.g. 6x4"))?;
        let parse = |t: &str| {
            t.trim()
                .parse::<usize>()
                .ok()
                .filter(|n| *n > 0)
                .ok_or_else(|| format!("--board {grid}: `{t}` is not a positive count"))
        };
        let (cols, rows) = (parse(c)?, parse(r)?);
        if let Some(id) = ids.iter().find(|id| pattern(family, **id).is_none()) {
            return Err(format!("tag {id} is not in {family:?}"));
        }
        if ids.len() != cols * rows {
            return Err(format!(
                "--board {grid} holds {} tags, --ids lists {}",
                cols * rows,
                ids.len()
            ));
        }
        if !(size > 0.0 && size.is_finite() && pitch.is_finite()) {
            return Err(format!("--size {size}: expected a positive size in metres"));
        }
        // The white quiet zone round each tag must not overlap the neighbour's.
        let p = pattern(family, ids[0])
            .ok_or_else(|| format!("tag {} is not in {family:?}", ids[0]))?;
        let total = size * p.cells as f64 / p.border_cells as f64;
        if pitch < total {
            return Err(format!(
                "--pitch {pitch}: the tags need at least {total:.4} m centre to centre (black square and quiet zone)"
            ));
        }
        Ok(Board {
            ids,
            cols,
            size,
            pitch,
        })
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.ids.len() / self.cols
    }

    /// Where tag `id`'s black-square corners are on the board (m; x right, y up as printed,
    /// the bottom-left tag's centre at the origin), in the tag's order: top-left, top-right,
    /// bottom-right, bottom-left.
    pub fn corners(&self, id: u32) -> Option<[[f64; 2]; 4]> {
        let k = self.ids.iter().position(|i| *i == id)?;
        let (r, c) = (k / self.cols, k % self.cols);
        let (x, y) = (
            c as f64 * self.pitch,
            (self.rows() - 1 - r) as f64 * self.pitch,
        );
        let h = self.size / 2.0;
        Some([
            [x - h, y + h],
            [x + h, y + h],
            [x + h, y - h],
            [x - h, y - h],
        ])
    }
}

/// Parses `--ids 0-3,100-105`.
pub fn parse_ids(text: &str) -> Result<Vec<u32>, String> {
    let mut out = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |t: &str| {
            t.trim()
                .parse::<u32>()
                .map_err(|_| format!("--ids: `{t}` is not a tag id"))
        };
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => (num(part)?, num(part)?),
        };
        if a > b || b - a > 10_000 {
            return Err(format!("--ids: `{part}` is not a range from low to high"));
        }
        for id in a..=b {
            if out.contains(&id) {
                return Err(format!("--ids: tag {id} is listed twice"));
            }
            out.push(id);
        }
    }
    if out.is_empty() {
        return Err("--ids: no tag listed".into());
    }
    Ok(out)
}

/// Where a tag goes on the sheet: its id and the top-left corner of its quiet zone (mm).
struct Placed {
    id: u32,
    at: [f64; 2],
}

const MARGIN_MM: f64 = 10.0;
/// Space under a tag for its label.
const LABEL_MM: f64 = 8.0;

/// The sheet as SVG text: `ids` of `family`, black squares `size` m, loose on an A4-wide page
/// (its height grows to hold them) or on `board`'s grid.
pub fn svg(
    family: Family,
    ids: &[u32],
    size: f64,
    board: Option<&Board>,
) -> Result<String, String> {
    let first =
        pattern(family, ids[0]).ok_or_else(|| format!("tag {} is not in {family:?}", ids[0]))?;
    let cell = size * 1000.0 / first.border_cells as f64;
    let side = cell * first.cells as f64;
    let mut placed = Vec::new();
    let (width, mut height);
    match board {
        Some(b) => {
            let pitch = b.pitch * 1000.0;
            for (k, id) in b.ids.iter().enumerate() {
                let (r, c) = (k / b.cols, k % b.cols);
                placed.push(Placed {
                    id: *id,
                    at: [MARGIN_MM + c as f64 * pitch, MARGIN_MM + r as f64 * pitch],
                });
            }
            width = 2.0 * MARGIN_MM + (b.cols - 1) as f64 * pitch + side;
            height = MARGIN_MM + (b.rows() - 1) as f64 * pitch + side + LABEL_MM;
        }
        None => {
            width = 210.0f64.max(2.0 * MARGIN_MM + side);
            let per_row = (((width - 2.0 * MARGIN_MM) / (side + 5.0)).floor() as usize).max(1);
            for (k, id) in ids.iter().enumerate() {
                let (r, c) = (k / per_row, k % per_row);
                placed.push(Placed {
                    id: *id,
                    at: [
                        MARGIN_MM + c as f64 * (side + 5.0),
                        MARGIN_MM + r as f64 * (side + LABEL_MM + 5.0),
                    ],
                });
            }
            let rows = ids.len().div_ceil(per_row);
            height = MARGIN_MM + rows as f64 * (side + LABEL_MM + 5.0);
        }
    }
    let bar_y = height + 5.0;
    height = bar_y + 15.0;
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.3}mm" height="{height:.3}mm" viewBox="0 0 {width:.3} {height:.3}">"#
    );
    let _ = writeln!(
        out,
        r#"<!-- Perimeter tags ({family:?}), true size: print at 100 %, no scaling; the bar is 100 mm. Top edge = the robot's front. -->"#
    );
    let _ = writeln!(
        out,
        r##"<rect x="0" y="0" width="{width:.3}" height="{height:.3}" fill="#fff"/>"##
    );
    for p in &placed {
        let pat =
            pattern(family, p.id).ok_or_else(|| format!("tag {} is not in {family:?}", p.id))?;
        let n = pat.cells;
        let _ = writeln!(out, r#"<g id="tag-{}">"#, p.id);
        for r in 0..n {
            for c in 0..n {
                if pat.black[r * n + c] {
                    let _ = writeln!(
                        out,
                        r##"<rect x="{:.4}" y="{:.4}" width="{cell:.4}" height="{cell:.4}" fill="#000"/>"##,
                        p.at[0] + c as f64 * cell,
                        p.at[1] + r as f64 * cell
                    );
                }
            }
        }
        let _ = writeln!(
            out,
            r#"<text x="{:.3}" y="{:.3}" font-family="sans-serif" font-size="3">id {} · {:.1} mm · front ▲</text>"#,
            p.at[0],
            p.at[1] + side + 4.0,
            p.id,
            size * 1000.0
        );
        let _ = writeln!(out, "</g>");
    }
    let _ = writeln!(
        out,
        r##"<rect x="{MARGIN_MM}" y="{bar_y:.3}" width="100" height="2" fill="#000"/>"##
    );
    let _ = writeln!(
        out,
        r#"<text x="{MARGIN_MM}" y="{:.3}" font-family="sans-serif" font-size="3">100 mm</text>"#,
        bar_y + 7.0
    );
    out.push_str("</svg>\n");
    Ok(out)
}

/// The page size (mm) of a sheet `svg` wrote.
pub fn page_mm(svg: &str) -> Option<(f64, f64)> {
    let dim = |name: &str| -> Option<f64> {
        let at = svg.find(&format!(" {name}=\""))? + name.len() + 3;
        svg[at..].split("mm\"").next()?.parse().ok()
    };
    Some((dim("width")?, dim("height")?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_and_boards_parse_and_bad_ones_say_why() {
        assert_eq!(parse_ids("0-3, 100").unwrap(), vec![0, 1, 2, 3, 100]);
        for (t, says) in [
            ("3-1", "low to high"),
            ("x", "not a tag id"),
            ("1,1", "twice"),
            ("", "no tag"),
        ] {
            assert!(parse_ids(t).unwrap_err().contains(says), "{t}");
        }
        let b = Board::new(Family::Tag36h11, "3x2", (0..6).collect(), 0.04, 0.06).unwrap();
        assert_eq!(b.rows(), 2);
        // Tag 0 top-left: its centre one pitch up from the bottom row's.
        let c = b.corners(0).unwrap();
        assert!((c[0][0] + 0.02).abs() < 1e-12 && (c[0][1] - 0.08).abs() < 1e-12);
        assert!(b.corners(6).is_none());
        assert!(
            Board::new(Family::Tag36h11, "3x2", (0..5).collect(), 0.04, 0.06)
                .unwrap_err()
                .contains("holds 6")
        );
        assert!(
            Board::new(Family::Tag36h11, "3x2", (0..6).collect(), 0.04, 0.045)
                .unwrap_err()
                .contains("--pitch")
        );
    }
}
