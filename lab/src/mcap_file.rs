//! Recordings as MCAP files (JSON messages with JSON-schema, so they open in Foxglove): every
//! channel of a run, log time = the capture stamp the message answers (publish stamp for the
//! plan and the e-stop).

use crate::record::Recording;
use anyhow::{Context, Result};
use bus::{LinkStatus, PlanHeader, PlanSegment, PoseFrame, WheelCommand};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::Path;

/// What a written file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Written {
    /// Bytes on disk.
    pub bytes: u64,
    /// Messages written.
    pub messages: u64,
    /// Pose frames written.
    pub frames: u64,
    /// Gaps in the pose frames' sequence numbers.
    pub frame_gaps: u64,
}

fn pose_json(f: &PoseFrame) -> Value {
    let robots: Vec<Value> = f
        .poses()
        .iter()
        .map(|p| json!({"id": p.id, "visible": p.visible != 0, "x": p.x, "y": p.y, "theta": p.theta, "quality": p.quality}))
        .collect();
    json!({"sequence": f.sequence, "capture_ns": f.capture_ns, "publish_ns": f.publish_ns, "stamp_source": f.stamp_source, "robots": robots})
}

fn plan_json(h: &PlanHeader, segments: &[PlanSegment]) -> Value {
    let robots: Vec<Value> = h.assignments[..(h.robot_count as usize).min(bus::MAX_ROBOTS)]
        .iter()
        .map(|a| json!({"robot_id": a.robot_id, "s0": a.s0}))
        .collect();
    let segs: Vec<Value> = segments
        .iter()
        .map(|s| json!({"t0": s.t0, "duration": s.duration, "q": s.q, "qd": s.qd, "u": s.u}))
        .collect();
    json!({"plan_id": h.plan_id, "start_ns": h.start_ns, "state": h.state, "model": h.model, "area": h.area, "speed": h.speed, "k": h.k, "d": h.d, "assignments": robots, "segments": segs})
}

fn command_json(c: &WheelCommand) -> Value {
    json!({"sequence": c.sequence, "robot_id": c.robot_id, "mode": c.mode, "v": c.v, "omega": c.omega, "left": c.left, "right": c.right,
           "capture_ns": c.capture_ns, "bridge_publish_ns": c.bridge_publish_ns, "tracker_receive_ns": c.tracker_receive_ns, "tracker_publish_ns": c.tracker_publish_ns, "frame_sequence": c.frame_sequence})
}

fn link_json(l: &LinkStatus) -> Value {
    json!({"robot_id": l.robot_id, "state": l.state, "sequence": l.sequence, "capture_ns": l.capture_ns, "bridge_publish_ns": l.bridge_publish_ns,
           "tracker_receive_ns": l.tracker_receive_ns, "tracker_publish_ns": l.tracker_publish_ns, "driver_receive_ns": l.driver_receive_ns,
           "wire_write_ns": l.wire_write_ns, "frame_sequence": l.frame_sequence, "left": l.left, "right": l.right, "sent": l.sent, "bytes": l.bytes, "clamped": l.clamped,
           "errors": l.errors, "reconnects": l.reconnects, "stale_stops": l.stale_stops, "has_odometry": l.has_odometry != 0,
           "left_steps": l.left_steps, "right_steps": l.right_steps})
}

/// A JSON schema listing the message's top-level fields (numbers unless named here).
fn schema(title: &str, sample: &Value) -> Vec<u8> {
    let props: serde_json::Map<String, Value> = sample
        .as_object()
        .map(|o| {
            o.iter()
                .map(|(k, v)| {
                    let t = match v {
                        Value::Array(_) => "array",
                        Value::Bool(_) => "boolean",
                        Value::Object(_) => "object",
                        _ => "number",
                    };
                    (k.clone(), json!({"type": t}))
                })
                .collect()
        })
        .unwrap_or_default();
    serde_json::to_vec(&json!({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object", "properties": props})).unwrap_or_default()
}

/// Writes the recording to `path`.
pub fn write(path: &Path, rec: &Recording) -> Result<Written> {
    let file = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?,
    );
    let mut w = mcap::Writer::new(file).context("start MCAP")?;
    let mut channels: BTreeMap<String, u16> = BTreeMap::new();
    let mut sequence = 0u32;
    let mut messages = 0u64;
    let mut put = |w: &mut mcap::Writer<_>,
                   topic: &str,
                   title: &str,
                   log_time: u64,
                   publish_time: u64,
                   value: Value|
     -> Result<()> {
        let id = match channels.get(topic) {
            Some(id) => *id,
            None => {
                let schema_id = w.add_schema(title, "jsonschema", &schema(title, &value))?;
                let id = w.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
                channels.insert(topic.to_string(), id);
                id
            }
        };
        sequence += 1;
        messages += 1;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence,
                log_time,
                publish_time,
            },
            &serde_json::to_vec(&value)?,
        )?;
        Ok(())
    };
    for f in &rec.frames {
        put(
            &mut w,
            "/poses",
            "perimeter.PoseFrame",
            f.capture_ns,
            f.publish_ns,
            pose_json(f),
        )?;
    }
    if let Some((h, segs)) = &rec.plan {
        put(
            &mut w,
            "/plan",
            "perimeter.Plan",
            h.plan_id,
            h.plan_id,
            plan_json(h, segs),
        )?;
    }
    for c in &rec.commands {
        put(
            &mut w,
            &format!("/robots/{}/command", c.robot_id),
            "perimeter.WheelCommand",
            c.capture_ns,
            c.tracker_publish_ns,
            command_json(c),
        )?;
    }
    for l in &rec.links {
        put(
            &mut w,
            "/link",
            "perimeter.LinkStatus",
            l.capture_ns,
            l.wire_write_ns,
            link_json(l),
        )?;
    }
    for e in &rec.estops {
        put(
            &mut w,
            "/estop",
            "perimeter.EStop",
            e.stamp_ns,
            e.stamp_ns,
            json!({"latched": e.latched != 0, "stamp_ns": e.stamp_ns}),
        )?;
    }
    w.finish().context("finish MCAP")?;
    drop(w);
    let frame_gaps = rec
        .frames
        .windows(2)
        .map(|p| p[1].sequence.saturating_sub(p[0].sequence + 1))
        .sum();
    let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    Ok(Written {
        bytes,
        messages,
        frames: rec.frames.len() as u64,
        frame_gaps,
    })
}

fn command_from_json(v: &Value) -> Option<WheelCommand> {
    let u = |k: &str| v[k].as_u64();
    Some(WheelCommand {
        sequence: u("sequence")?,
        robot_id: u("robot_id")? as u32,
        mode: u("mode")? as u32,
        v: v["v"].as_f64()?,
        omega: v["omega"].as_f64()?,
        left: v["left"].as_i64()? as i32,
        right: v["right"].as_i64()? as i32,
        capture_ns: u("capture_ns")?,
        bridge_publish_ns: u("bridge_publish_ns")?,
        tracker_receive_ns: u("tracker_receive_ns")?,
        tracker_publish_ns: u("tracker_publish_ns")?,
        frame_sequence: u("frame_sequence").unwrap_or(0),
    })
}

fn link_from_json(v: &Value) -> Option<LinkStatus> {
    let u = |k: &str| v[k].as_u64();
    Some(LinkStatus {
        robot_id: u("robot_id")? as u32,
        state: u("state")? as u32,
        sequence: u("sequence")?,
        capture_ns: u("capture_ns")?,
        bridge_publish_ns: u("bridge_publish_ns")?,
        tracker_receive_ns: u("tracker_receive_ns")?,
        tracker_publish_ns: u("tracker_publish_ns")?,
        driver_receive_ns: u("driver_receive_ns")?,
        wire_write_ns: u("wire_write_ns")?,
        frame_sequence: u("frame_sequence").unwrap_or(0),
        left: v["left"].as_i64()? as i32,
        right: v["right"].as_i64()? as i32,
        sent: u("sent")?,
        bytes: u("bytes")?,
        clamped: u("clamped")?,
        errors: u("errors")?,
        reconnects: u("reconnects")?,
        stale_stops: u("stale_stops")?,
        has_odometry: u32::from(v["has_odometry"].as_bool()?),
        _pad: 0,
        left_steps: v["left_steps"].as_i64()?,
        right_steps: v["right_steps"].as_i64()?,
    })
}

/// A message of a recording, decoded (plain copies, handed over one at a time).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub enum Message {
    /// `/poses`.
    Frame(PoseFrame),
    /// `/robots/N/command`.
    Command(WheelCommand),
    /// `/link`.
    Link(LinkStatus),
}

/// Reads the stamped channels of a recording (poses, commands, link status) in file order;
/// other channels are skipped. A corrupt file is reported with the byte offset where it broke.
pub fn read_messages(path: &Path, mut each: impl FnMut(Message)) -> Result<()> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let stream = mcap::MessageStream::new(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: not an MCAP file: {e}", path.display()))?;
    let at = |k: usize| match camera_bridge::replay::message_offsets(&bytes).get(k) {
        Some(o) => format!("byte {o}"),
        None => format!("record {k}"),
    };
    for (k, m) in stream.enumerate() {
        let m = m.map_err(|e| {
            anyhow::anyhow!(
                "{}: corrupt at {} (after {k} messages): {e}",
                path.display(),
                at(k)
            )
        })?;
        let topic = m.channel.topic.as_str();
        let kind = if topic == "/poses" {
            0
        } else if topic == "/link" {
            2
        } else if topic.starts_with("/robots/") && topic.ends_with("/command") {
            1
        } else {
            continue;
        };
        let v: Value = serde_json::from_slice(&m.data).map_err(|e| {
            anyhow::anyhow!(
                "{}: corrupt at {}: message is not JSON: {e}",
                path.display(),
                at(k)
            )
        })?;
        let msg = match kind {
            0 => camera_bridge::replay::frame_from_json(&v).map(Message::Frame),
            1 => command_from_json(&v).map(Message::Command),
            _ => link_from_json(&v).map(Message::Link),
        };
        each(msg.ok_or_else(|| {
            anyhow::anyhow!(
                "{}: corrupt at {}: not a valid {topic} message",
                path.display(),
                at(k)
            )
        })?);
    }
    Ok(())
}
