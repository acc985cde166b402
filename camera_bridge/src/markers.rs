//! Marker id → robot id, and detections → `PoseFrame`.

use crate::detection::Detection;
use bus::{MAX_ROBOTS, PoseFrame, RobotPose};

/// Parses `--markers 17=0,18=1` (marker=robot pairs). Empty: every marker is its own robot.
pub fn parse_map(text: &str) -> Result<Vec<(u32, u32)>, String> {
    text.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|pair| {
            let (m, r) = pair
                .split_once('=')
                .ok_or_else(|| format!("`{pair}`: expected MARKER=ROBOT"))?;
            let parse = |x: &str| {
                x.trim()
                    .parse::<u32>()
                    .map_err(|_| format!("`{pair}`: `{x}` is not a number"))
            };
            Ok((parse(m)?, parse(r)?))
        })
        .collect()
}

/// Builds the frame: known markers become robot poses (unknown ones are skipped and counted).
pub fn frame(
    d: &Detection,
    map: &[(u32, u32)],
    capture_ns: u64,
    publish_ns: u64,
) -> (PoseFrame, usize) {
    let mut f = PoseFrame {
        sequence: d.frame,
        capture_ns,
        publish_ns,
        ..Default::default()
    };
    let mut unknown = 0;
    for m in &d.markers {
        let robot = if map.is_empty() {
            Some(m.id)
        } else {
            map.iter().find(|(k, _)| *k == m.id).map(|(_, r)| *r)
        };
        match robot {
            Some(id) if (f.count as usize) < MAX_ROBOTS => {
                f.robots[f.count as usize] = RobotPose {
                    id,
                    visible: 1,
                    x: m.x,
                    y: m.y,
                    theta: m.theta,
                    quality: m.quality,
                };
                f.count += 1;
            }
            _ => unknown += 1,
        }
    }
    (f, unknown)
}
