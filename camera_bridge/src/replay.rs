//! Replaying recorded pose frames (`camera_bridge replay`): frames are read from an MCAP
//! recording and published on absolute deadlines, t_k = t_start + (c_k − c_first)/rate, so there
//! is no drift however long the log. Capture stamps are shifted onto the deadlines (at rate 1 the
//! frames keep their exact spacing), so the pipeline sees a live camera.

use anyhow::{Context, Result, bail};
use bus::{MAX_ROBOTS, PoseFrame, RobotPose};
use std::path::Path;

fn frame_from_json(v: &serde_json::Value) -> Option<PoseFrame> {
    let mut f = PoseFrame {
        sequence: v["sequence"].as_u64()?,
        capture_ns: v["capture_ns"].as_u64()?,
        publish_ns: v["publish_ns"].as_u64().unwrap_or(0),
        stamp_source: v["stamp_source"].as_u64().unwrap_or(0) as u32,
        ..Default::default()
    };
    for r in v["robots"].as_array()?.iter().take(MAX_ROBOTS) {
        f.robots[f.count as usize] = RobotPose {
            id: r["id"].as_u64()? as u32,
            visible: u32::from(r["visible"].as_bool()?),
            x: r["x"].as_f64()?,
            y: r["y"].as_f64()?,
            theta: r["theta"].as_f64()?,
            quality: r["quality"].as_f64().unwrap_or(1.0),
        };
        f.count += 1;
    }
    Some(f)
}

/// The `/poses` frames of a recording, skipping the first `start_offset` seconds.
pub fn load(path: &Path, start_offset: f64) -> Result<Vec<PoseFrame>> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let stream = mcap::MessageStream::new(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: not an MCAP file: {e}", path.display()))?;
    let mut frames = Vec::new();
    for (k, m) in stream.enumerate() {
        let m =
            m.map_err(|e| anyhow::anyhow!("{}: corrupt after {k} records: {e}", path.display()))?;
        if m.channel.topic != "/poses" {
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(&m.data)
            .with_context(|| format!("{}: record {k} is not JSON", path.display()))?;
        frames.push(
            frame_from_json(&v)
                .with_context(|| format!("{}: record {k} is not a pose frame", path.display()))?,
        );
    }
    let Some(first) = frames.first().map(|f| f.capture_ns) else {
        bail!("{} has no /poses frames", path.display())
    };
    let skip = first + (start_offset.max(0.0) * 1e9) as u64;
    frames.retain(|f| f.capture_ns >= skip);
    if frames.is_empty() {
        bail!(
            "{}: nothing left after --start-offset {start_offset} s",
            path.display()
        );
    }
    Ok(frames)
}

/// Deadline (monotonic ns) of frame `k` of one pass started at `t_start`.
pub fn deadline(frames: &[PoseFrame], k: usize, t_start: u64, rate: f64) -> u64 {
    t_start + ((frames[k].capture_ns - frames[0].capture_ns) as f64 / rate) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_scale_with_rate_and_do_not_accumulate() {
        let frames: Vec<PoseFrame> = (0..18_001u64)
            .map(|k| PoseFrame {
                sequence: k,
                capture_ns: 1_000 + k * 33_333_333,
                ..Default::default()
            })
            .collect();
        // 10 minutes at 30 Hz: the last deadline is exactly 600 s after the first at rate 1.
        assert_eq!(deadline(&frames, 18_000, 5, 1.0), 5 + 18_000 * 33_333_333);
        assert_eq!(deadline(&frames, 18_000, 5, 2.0), 5 + 9_000 * 33_333_333);
    }
}
