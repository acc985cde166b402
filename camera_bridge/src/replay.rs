//! Replaying recorded pose frames (`camera_bridge replay`): frames are read from an MCAP
//! recording and published on absolute deadlines, t_k = t_start + (c_k − c_first)/rate, so there
//! is no drift however long the log. Capture stamps are shifted onto the deadlines (at rate 1 the
//! frames keep their exact spacing), so the pipeline sees a live camera.

use anyhow::{Context, Result, bail};
use bus::{MAX_ROBOTS, PoseFrame, RobotPose};
use std::path::Path;

/// A pose frame from its recorded JSON form (as `lab`'s recorder writes it).
pub fn frame_from_json(v: &serde_json::Value) -> Option<PoseFrame> {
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

/// Byte offsets of the message records of an uncompressed MCAP file, in stream order, found
/// by walking the records (top level and inside uncompressed chunks) without trusting anything
/// beyond the lengths. Stops where the structure breaks.
pub fn message_offsets(bytes: &[u8]) -> Vec<usize> {
    fn u64_at(b: &[u8], i: usize) -> Option<u64> {
        Some(u64::from_le_bytes(b.get(i..i + 8)?.try_into().ok()?))
    }
    fn u32_at(b: &[u8], i: usize) -> Option<u32> {
        Some(u32::from_le_bytes(b.get(i..i + 4)?.try_into().ok()?))
    }
    fn walk(b: &[u8], mut i: usize, end: usize, base: usize, out: &mut Vec<usize>) -> Option<()> {
        while i + 9 <= end {
            let (op, len) = (b[i], u64_at(b, i + 1)? as usize);
            let content = i + 9;
            let next = content.checked_add(len).filter(|&n| n <= end)?;
            match op {
                0x05 => out.push(base + i),
                0x06 => {
                    // Chunk: start, end, uncompressed size, crc, compression, records length, records.
                    let clen = u32_at(b, content + 28)? as usize;
                    let compression = b.get(content + 32..content + 32 + clen)?;
                    let records = content + 32 + clen + 8;
                    if compression.is_empty() && records <= next {
                        walk(b, records, next, base, out)?;
                    }
                }
                _ => {}
            }
            i = next;
        }
        Some(())
    }
    let mut out = Vec::new();
    let _ = walk(bytes, 8, bytes.len(), 0, &mut out);
    out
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
        // Where this message's record sits in the file.
        let at = || match message_offsets(&bytes).get(k) {
            Some(o) => format!("byte {o}"),
            None => format!("record {k}"),
        };
        let v: serde_json::Value = serde_json::from_slice(&m.data).map_err(|e| {
            anyhow::anyhow!(
                "{}: corrupt at {}: message is not JSON: {e}",
                path.display(),
                at()
            )
        })?;
        frames.push(frame_from_json(&v).ok_or_else(|| {
            anyhow::anyhow!("{}: corrupt at {}: not a pose frame", path.display(), at())
        })?);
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
    use rand::{RngExt, SeedableRng};

    fn recording(path: &Path, frames: u64) {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
        let schema = w
            .add_schema("perimeter.PoseFrame", "jsonschema", b"{}")
            .unwrap();
        let ch = w
            .add_channel(schema, "/poses", "json", &Default::default())
            .unwrap();
        for k in 0..frames {
            let v = serde_json::json!({"sequence": k, "capture_ns": 1000 + k * 10_000_000, "robots": [{"id": 0, "visible": true, "x": 0.1, "y": 0.2, "theta": 0.3}]});
            let header = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: k as u32,
                log_time: 1000 + k * 10_000_000,
                publish_time: 0,
            };
            w.write_to_known_channel(&header, &serde_json::to_vec(&v).unwrap())
                .unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn loads_frames_and_survives_corrupted_files() {
        let dir = std::env::temp_dir().join(format!("replay-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("ok.mcap");
        recording(&path, 50);
        let frames = load(&path, 0.0).unwrap();
        assert_eq!(frames.len(), 50);
        assert_eq!((frames[3].sequence, frames[3].robots[0].y), (3, 0.2));
        assert_eq!(
            load(&path, 0.1).unwrap().len(),
            40,
            "--start-offset skips 0.1 s of 10 ms frames"
        );
        // Truncated and corrupted copies: an error naming the file, never a panic.
        let bytes = std::fs::read(&path).unwrap();
        let bad = dir.join("bad.mcap");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for i in 0..300 {
            let mut b = bytes.clone();
            if i % 3 == 0 {
                b.truncate(rng.random_range(0..bytes.len()));
            } else {
                for _ in 0..rng.random_range(1..8usize) {
                    let k = rng.random_range(0..b.len());
                    b[k] = rng.random_range(0..=255u8);
                }
            }
            std::fs::write(&bad, &b).unwrap();
            if let Err(e) = load(&bad, 0.0) {
                assert!(e.to_string().contains("bad.mcap"), "{e}");
            }
        }
        // A message record overwritten in the middle: the offset names where the damage is.
        let mut b = bytes.clone();
        let at = b.len() / 2;
        for x in &mut b[at..at + 16] {
            *x = 0xEE;
        }
        std::fs::write(&bad, &b).unwrap();
        let e = load(&bad, 0.0).unwrap_err().to_string();
        let offset: usize = e
            .split("corrupt at byte ")
            .nth(1)
            .and_then(|r| r.split([' ', ':']).next())
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("{e}"));
        assert!(
            offset <= at && at - offset < 200,
            "reported {offset}, damage at {at}: {e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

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
