//! The recording format, in one place: how `lab run` / `lab record` write a run (MCAP, JSON
//! messages with JSON-schema, so a file opens in Foxglove) and how the replay and the latency
//! analysis read it back, recovering what is intact from a damaged or unfinished file.
//!
//! Channels: `/poses`, `/plan`, `/guard` (open spacing), `/robots/ID/command`, `/link`, `/estop`. Log time = the capture
//! stamp the message answers (publish stamp for the plan and the e-stop), never earlier than the
//! channel's previous message's: on a channel several robots share (`/link`, the view's
//! `/latency`), an answer to an older frame can come after one to a newer, and a player must
//! see each channel's log times in order; such a message is logged at its predecessor's time,
//! its own stamps in its payload. The lab adds its view channels in Foxglove's schemas through
//! [`Writer::message`]; reading ignores them.
//!
//! Writing is incremental: records go into chunks held in memory, and a chunk is written out
//! whole when it fills or when [`Writer::flush`] is called (the lab does so every second). The
//! file therefore only ever grows by complete chunks: a writer killed with SIGKILL leaves every
//! chunk flushed before the kill readable, with at most the chunk it was writing cut off. (The
//! bytes are in the kernel's page cache once written, so a killed process loses nothing it
//! wrote; only a power cut would, which fsync every second would cost too much to cover.)
//!
//! Reading walks the records from the start, like `mcap recover`: every chunk's CRC
//! (`uncompressed_crc`, the CRC32 of its records; 0 = not computed) is checked before any of
//! its messages is handed out, as are attachment CRCs, the data section CRC and the summary
//! CRC where present. The first damaged, truncated or undecodable record ends the reading; the
//! messages before it are returned together with a [`Damage`] saying at which byte and what.
//! The `mcap` crate's own readers either refuse such a file whole (`MessageStream`) or validate
//! without saying where (`LinearReader`), so the walk is done here on the record layout of the
//! MCAP specification.

use anyhow::{Context, Result};
use bus::{
    EStop, GuardHeader, LinkStatus, PlanHeader, PlanSegment, PoseFrame, Stamps, WheelCommand,
};
use serde_json::{Value, json};
use std::collections::{BTreeMap, HashMap};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The 8 bytes an MCAP file starts and ends with.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Target size of a chunk's records: at 30 Hz and 4 robots a run writes about 150 kB/s, so a
/// chunk holds about a second and a half when [`Writer::flush`] does not end it sooner.
pub const CHUNK_SIZE: u64 = 256 * 1024;

// Record opcodes (MCAP specification).
const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_ATTACHMENT: u8 = 0x09;
const OP_DATA_END: u8 = 0x0F;

/// What a finished file holds.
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

/// A pose frame as `/poses` carries it.
pub fn pose_json(f: &PoseFrame) -> Value {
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
        .map(|a| json!({"robot_id": a.robot_id, "s0": a.s0, "retired": a.retired, "lost_t": a.lost_t, "rejoined_t": a.rejoined_t, "offset_from": a.offset_from, "offset_to": a.offset_to}))
        .collect();
    let segs: Vec<Value> = segments
        .iter()
        .map(|s| json!({"t0": s.t0, "duration": s.duration, "q": s.q, "qd": s.qd, "u": s.u}))
        .collect();
    json!({"plan_id": h.plan_id, "start_ns": h.start_ns, "state": h.state, "model": h.model, "area": h.area, "speed": h.speed, "k": h.k, "d": h.d,
           "top_speed": h.top_speed, "wheel_base": h.wheel_base, "spacing": h.spacing, "respace_t0": h.respace_t0, "respace_duration": h.respace_duration,
           "assignments": robots, "segments": segs})
}

/// A wheel command as `/robots/ID/command` carries it.
pub fn command_json(c: &WheelCommand) -> Value {
    json!({"sequence": c.sequence, "robot_id": c.robot_id, "mode": c.mode, "v": c.v, "omega": c.omega, "left": c.left, "right": c.right,
           "capture_ns": c.stamps.capture_ns, "bridge_publish_ns": c.stamps.bridge_publish_ns, "tracker_receive_ns": c.stamps.tracker_receive_ns, "tracker_publish_ns": c.stamps.tracker_publish_ns, "frame_sequence": c.stamps.frame_sequence})
}

/// A link status as `/link` carries it.
pub fn link_json(l: &LinkStatus) -> Value {
    let s = &l.stamps;
    json!({"robot_id": l.robot_id, "state": l.state, "sequence": l.sequence, "capture_ns": s.capture_ns, "bridge_publish_ns": s.bridge_publish_ns,
           "tracker_receive_ns": s.tracker_receive_ns, "tracker_publish_ns": s.tracker_publish_ns, "driver_receive_ns": l.driver_receive_ns,
           "wire_write_ns": l.wire_write_ns, "frame_sequence": s.frame_sequence, "left": l.left, "right": l.right, "refused": l.refused, "sent": l.sent, "bytes": l.bytes, "clamped": l.clamped,
           "errors": l.errors, "reconnects": l.reconnects, "stale_stops": l.stale_stops, "has_odometry": l.has_odometry != 0,
           "left_steps": l.left_steps, "right_steps": l.right_steps, "battery_raw": l.battery_raw, "battery_low": l.battery_low != 0})
}

/// A JSON schema listing the message's top-level fields (numbers unless named here).
pub fn schema(title: &str, sample: &Value) -> Vec<u8> {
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

type Sink = mcap::write::NoSeek<BufWriter<std::fs::File>>;

/// A recording being written, one message at a time.
pub struct Writer {
    path: PathBuf,
    w: mcap::Writer<Sink>,
    /// Topic → channel id and the last log time written on it.
    channels: BTreeMap<String, (u16, u64)>,
    sequence: u32,
    messages: u64,
    frames: u64,
    frame_gaps: u64,
    last_frame: Option<u64>,
}

impl Writer {
    /// Creates (or replaces) the file at `path`.
    pub fn create(path: &Path) -> Result<Writer> {
        let file = std::fs::File::create(path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        // Without seeking, the writer builds each chunk in memory and writes it in one go, so
        // what is on disk is always a sequence of complete records plus, at worst, one chunk
        // cut off by a kill. (Seeking would write a placeholder header first and patch it.)
        let w = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(CHUNK_SIZE))
            .disable_seeking(true)
            .create(mcap::write::NoSeek::new(BufWriter::new(file)))
            .with_context(|| format!("cannot start the MCAP file {}", path.display()))?;
        Ok(Writer {
            path: path.to_path_buf(),
            w,
            channels: BTreeMap::new(),
            sequence: 0,
            messages: 0,
            frames: 0,
            frame_gaps: 0,
            last_frame: None,
        })
    }

    fn put(
        &mut self,
        topic: &str,
        title: &str,
        log_time: u64,
        publish_time: u64,
        value: Value,
    ) -> Result<()> {
        let data = serde_json::to_vec(&value)?;
        self.write(
            topic,
            || (title.to_string(), schema(title, &value)),
            log_time,
            publish_time,
            &data,
        )
    }

    /// A JSON message on a channel of its own schema, `schema_name` (JSON schema `schema`),
    /// such as the lab's Foxglove view channels. The schema is written with the channel's
    /// first message.
    pub fn message(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: &[u8],
        log_time: u64,
        data: &[u8],
    ) -> Result<()> {
        self.write(
            topic,
            || (schema_name.to_string(), schema.to_vec()),
            log_time,
            log_time,
            data,
        )
    }

    fn write(
        &mut self,
        topic: &str,
        schema: impl FnOnce() -> (String, Vec<u8>),
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<()> {
        let id = match self.channels.get_mut(topic) {
            Some((id, last)) => {
                *last = (*last).max(log_time);
                *id
            }
            None => {
                let (title, schema) = schema();
                let schema_id = self.w.add_schema(&title, "jsonschema", &schema)?;
                let id = self
                    .w
                    .add_channel(schema_id, topic, "json", &BTreeMap::new())?;
                self.channels.insert(topic.to_string(), (id, log_time));
                id
            }
        };
        let log_time = self.channels[topic].1;
        self.sequence = self.sequence.wrapping_add(1);
        self.messages += 1;
        self.w
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: self.sequence,
                    log_time,
                    publish_time,
                },
                data,
            )
            .with_context(|| format!("cannot write to {}", self.path.display()))?;
        Ok(())
    }

    /// A pose frame on `/poses`.
    pub fn frame(&mut self, f: &PoseFrame) -> Result<()> {
        if let Some(last) = self.last_frame {
            self.frame_gaps += f.sequence.saturating_sub(last + 1);
        }
        self.last_frame = Some(f.sequence);
        self.frames += 1;
        self.put(
            "/poses",
            "perimeter.PoseFrame",
            f.capture_ns,
            f.publish_ns,
            pose_json(f),
        )
    }

    /// A plan (header and segments) on `/plan`.
    pub fn plan(&mut self, h: &PlanHeader, segments: &[PlanSegment]) -> Result<()> {
        self.put(
            "/plan",
            "perimeter.Plan",
            h.plan_id,
            h.plan_id,
            plan_json(h, segments),
        )
    }

    /// A plan's guard profile (open spacing) on `/guard`.
    pub fn guard(&mut self, h: &GuardHeader, values: &[f32]) -> Result<()> {
        self.put(
            "/guard",
            "perimeter.GuardProfile",
            h.plan_id,
            h.plan_id,
            json!({"plan_id": h.plan_id, "speedup": h.speedup, "t0": h.t0, "dt": h.dt, "cells": h.cells, "values": values}),
        )
    }

    /// A wheel command on `/robots/ID/command`.
    pub fn command(&mut self, c: &WheelCommand) -> Result<()> {
        self.put(
            &format!("/robots/{}/command", c.robot_id),
            "perimeter.WheelCommand",
            c.stamps.capture_ns,
            c.stamps.tracker_publish_ns,
            command_json(c),
        )
    }

    /// A link status on `/link`.
    pub fn link(&mut self, l: &LinkStatus) -> Result<()> {
        self.put(
            "/link",
            "perimeter.LinkStatus",
            l.stamps.capture_ns,
            l.wire_write_ns,
            link_json(l),
        )
    }

    /// An e-stop message on `/estop`.
    pub fn estop(&mut self, e: &EStop) -> Result<()> {
        self.put(
            "/estop",
            "perimeter.EStop",
            e.stamp_ns,
            e.stamp_ns,
            json!({"latched": e.latched != 0, "stamp_ns": e.stamp_ns}),
        )
    }

    /// Ends the current chunk and hands everything written so far to the kernel, so that it
    /// survives this process being killed.
    pub fn flush(&mut self) -> Result<()> {
        self.w
            .flush()
            .with_context(|| format!("cannot write to {}", self.path.display()))?;
        Ok(())
    }

    /// Writes the summary and footer and closes the file.
    pub fn finish(mut self) -> Result<Written> {
        self.w
            .finish()
            .with_context(|| format!("cannot finish {}", self.path.display()))?;
        // Flushed here rather than by the BufWriter's drop, which would lose a failed write.
        let mut sink = self.w.into_inner().into_inner();
        sink.flush()
            .with_context(|| format!("cannot write to {}", self.path.display()))?;
        drop(sink);
        let bytes = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        Ok(Written {
            bytes,
            messages: self.messages,
            frames: self.frames,
            frame_gaps: self.frame_gaps,
        })
    }
}

/// Where a recording stops being readable, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// Byte offset of the first record that is damaged, cut off or missing.
    pub offset: u64,
    /// What is wrong there.
    pub what: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "byte {}: {}", self.offset, self.what)
    }
}

/// What reading a recording found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outcome {
    /// Messages handed out (all of them before the damage, if any).
    pub messages: u64,
    /// The file's size.
    pub bytes: u64,
    /// None: the file is complete and every checksum in it matches.
    pub damage: Option<Damage>,
}

impl Outcome {
    /// A one-line account for a file: nothing when it is intact.
    pub fn warning(&self, path: &Path) -> Option<String> {
        self.damage.as_ref().map(|d| {
            format!(
                "{} is damaged at {d}; read the {} messages before it (of {} bytes, {} are intact)",
                path.display(),
                self.messages,
                self.bytes,
                d.offset
            )
        })
    }
}

/// One message as stored, before decoding.
#[derive(Debug, Clone, Copy)]
pub struct RawMessage<'a> {
    /// Byte offset of the message record in the file.
    pub offset: u64,
    /// Its channel's topic.
    pub topic: &'a str,
    /// Log time (ns).
    pub log_time: u64,
    /// Publish time (ns).
    pub publish_time: u64,
    /// The message bytes (JSON in this project's recordings).
    pub data: &'a [u8],
}

fn u16_at(b: &[u8], i: usize) -> Option<u16> {
    Some(u16::from_le_bytes(
        b.get(i..i.checked_add(2)?)?.try_into().ok()?,
    ))
}
fn u32_at(b: &[u8], i: usize) -> Option<u32> {
    Some(u32::from_le_bytes(
        b.get(i..i.checked_add(4)?)?.try_into().ok()?,
    ))
}
fn u64_at(b: &[u8], i: usize) -> Option<u64> {
    Some(u64::from_le_bytes(
        b.get(i..i.checked_add(8)?)?.try_into().ok()?,
    ))
}

fn record_name(op: u8) -> &'static str {
    match op {
        0x01 => "header",
        0x02 => "footer",
        0x03 => "schema",
        0x04 => "channel",
        0x05 => "message",
        0x06 => "chunk",
        0x07 => "message index",
        0x08 => "chunk index",
        0x09 => "attachment",
        0x0A => "attachment index",
        0x0B => "statistics",
        0x0C => "metadata",
        0x0D => "metadata index",
        0x0E => "summary offset",
        0x0F => "data end",
        _ => "unknown",
    }
}

/// The walk over a file's records.
struct Walk<'a, F> {
    b: &'a [u8],
    channels: HashMap<u16, String>,
    messages: u64,
    each: F,
}

fn damage<T>(offset: usize, what: impl Into<String>) -> std::result::Result<T, Damage> {
    Err(Damage {
        offset: offset as u64,
        what: what.into(),
    })
}

impl<F: FnMut(RawMessage<'_>) -> std::result::Result<(), String>> Walk<'_, F> {
    /// The records in `b[start..end]` (the top level, or a chunk's records at `chunk`): Ok(Some(i))
    /// when a footer record at `i` ends the file.
    fn records(
        &mut self,
        start: usize,
        end: usize,
        chunk: Option<usize>,
    ) -> std::result::Result<Option<usize>, Damage> {
        let b = self.b;
        let mut i = start;
        while i < end {
            let Some(len) = u64_at(b, i + 1).filter(|_| end - i >= 9) else {
                return match chunk {
                    Some(c) => damage(
                        i,
                        format!("a record header inside the chunk at byte {c} is cut off"),
                    ),
                    None => damage(i, "the file ends inside a record header (truncated)"),
                };
            };
            let op = b[i];
            let body = i + 9;
            let next = match usize::try_from(len).ok().and_then(|l| body.checked_add(l)) {
                Some(n) if n <= end => n,
                _ => {
                    let name = record_name(op);
                    return match chunk {
                        Some(c) => damage(
                            i,
                            format!(
                                "a {name} record of {len} bytes runs past the end of the chunk at byte {c}"
                            ),
                        ),
                        None => damage(
                            i,
                            format!(
                                "a {name} record of {len} bytes is cut off after {} bytes (truncated)",
                                end - body
                            ),
                        ),
                    };
                }
            };
            let content = &b[body..next];
            match op {
                0x00 => return damage(i, "not a record (opcode 0x00)"),
                OP_CHANNEL => self.channel(i, content)?,
                OP_MESSAGE => self.message(i, content)?,
                OP_CHUNK if chunk.is_none() => self.chunk(i, content)?,
                OP_ATTACHMENT if chunk.is_none() => {
                    // The CRC is the record's last 4 bytes and covers everything before them.
                    let Some(crc_at) = content.len().checked_sub(4) else {
                        return damage(i, "an attachment record too short for its CRC");
                    };
                    let saved = u32_at(content, crc_at).unwrap_or(0);
                    let calculated = crc32fast::hash(&content[..crc_at]);
                    if saved != 0 && saved != calculated {
                        return damage(
                            i,
                            format!(
                                "attachment CRC mismatch (stored {saved:#010x}, computed {calculated:#010x})"
                            ),
                        );
                    }
                }
                OP_DATA_END if chunk.is_none() => {
                    // The data section CRC covers every byte from the start of the file up to
                    // this record: damage outside the chunks' records shows up here.
                    let saved = u32_at(content, 0).unwrap_or(0);
                    let calculated = crc32fast::hash(&b[..i]);
                    if saved != 0 && saved != calculated {
                        return damage(
                            i,
                            format!(
                                "data section CRC mismatch (stored {saved:#010x}, computed {calculated:#010x}): something in bytes 0..{i} outside the chunks' records is damaged; every chunk checked out"
                            ),
                        );
                    }
                }
                OP_FOOTER if chunk.is_none() => return self.footer(i, content).map(Some),
                // Schemas are not needed to decode JSON; indexes, statistics and the other
                // summary records only speed up seeking.
                OP_HEADER | OP_SCHEMA => {}
                _ => {}
            }
            i = next;
        }
        Ok(None)
    }

    fn channel(&mut self, at: usize, c: &[u8]) -> std::result::Result<(), Damage> {
        let parsed = (|| {
            let id = u16_at(c, 0)?;
            let len = u32_at(c, 4)? as usize;
            let topic = c.get(8..8usize.checked_add(len)?)?;
            Some((id, std::str::from_utf8(topic).ok()?.to_string()))
        })();
        let Some((id, topic)) = parsed else {
            return damage(at, "a channel record that does not parse");
        };
        self.channels.insert(id, topic);
        Ok(())
    }

    fn message(&mut self, at: usize, c: &[u8]) -> std::result::Result<(), Damage> {
        let (Some(channel), Some(log_time), Some(publish_time)) =
            (u16_at(c, 0), u64_at(c, 6), u64_at(c, 14))
        else {
            return damage(at, "a message record too short for its header");
        };
        let Some(topic) = self.channels.get(&channel) else {
            return damage(
                at,
                format!(
                    "a message on channel {channel}, which no channel record before it defines"
                ),
            );
        };
        let m = RawMessage {
            offset: at as u64,
            topic,
            log_time,
            publish_time,
            data: &c[22..],
        };
        if let Err(e) = (self.each)(m) {
            return damage(at, e);
        }
        self.messages += 1;
        Ok(())
    }

    fn chunk(&mut self, at: usize, c: &[u8]) -> std::result::Result<(), Damage> {
        // start, end, uncompressed size (u64 each), uncompressed CRC (u32), compression
        // (string), records length (u64), records.
        let parsed = (|| {
            let size = u64_at(c, 16)?;
            let crc = u32_at(c, 24)?;
            let clen = u32_at(c, 28)? as usize;
            let compression = c.get(32..32usize.checked_add(clen)?)?;
            let rlen = u64_at(c, 32 + clen)?;
            let records_at = 32 + clen + 8;
            let records =
                c.get(records_at..records_at.checked_add(usize::try_from(rlen).ok()?)?)?;
            Some((size, crc, compression, records_at, records))
        })();
        let Some((size, saved, compression, records_at, records)) = parsed else {
            return damage(at, "a chunk whose header does not parse");
        };
        if !compression.is_empty() {
            return damage(
                at,
                format!(
                    "a chunk compressed with {}, which this build cannot read",
                    String::from_utf8_lossy(compression)
                ),
            );
        }
        if size != records.len() as u64 {
            return damage(
                at,
                format!(
                    "a chunk whose header says {size} bytes of records, but it holds {}",
                    records.len()
                ),
            );
        }
        if saved != 0 {
            let calculated = crc32fast::hash(records);
            if saved != calculated {
                return damage(
                    at,
                    format!(
                        "chunk CRC mismatch (stored {saved:#010x}, computed {calculated:#010x}): the chunk's {} bytes of records are damaged; its messages are lost",
                        records.len()
                    ),
                );
            }
        }
        let start = at + 9 + records_at;
        self.records(start, start + records.len(), Some(at))?;
        Ok(())
    }

    /// Checks the footer at `at` (summary CRC) and the closing magic after it.
    fn footer(&mut self, at: usize, c: &[u8]) -> std::result::Result<usize, Damage> {
        let (Some(summary_start), Some(saved)) = (u64_at(c, 0), u32_at(c, 16)) else {
            return damage(at, "a footer record too short");
        };
        if saved != 0 {
            // From the start of the summary section (or the footer, without one) through the
            // footer's summary_offset_start field.
            let from = if summary_start == 0 {
                at
            } else {
                usize::try_from(summary_start).unwrap_or(usize::MAX)
            };
            let to = at + 9 + 16;
            let Some(bytes) = self.b.get(from..to).filter(|_| from <= at) else {
                return damage(
                    at,
                    format!("the footer's summary start {summary_start} is not before the footer"),
                );
            };
            let calculated = crc32fast::hash(bytes);
            if saved != calculated {
                return damage(
                    from,
                    format!(
                        "summary section CRC mismatch (stored {saved:#010x}, computed {calculated:#010x}); every message was read"
                    ),
                );
            }
        }
        let end = at + 9 + c.len();
        if self.b.get(end..end + 8) != Some(&MAGIC[..]) {
            return damage(
                end,
                "the closing magic after the footer is missing or damaged",
            );
        }
        Ok(at)
    }
}

/// Reads a recording's messages in file order, handing each to `each`, and recovers what is
/// intact from a damaged file: the walk stops at the first record that is damaged (a checksum
/// mismatch), cut off or malformed, or whose message `each` refuses (its error becomes the
/// damage's description), and the outcome says where. Err only when `bytes` is not an MCAP
/// file at all.
pub fn read_bytes(
    bytes: &[u8],
    each: impl FnMut(RawMessage<'_>) -> std::result::Result<(), String>,
) -> std::result::Result<Outcome, String> {
    if bytes.get(..8) != Some(&MAGIC[..]) {
        return Err("not an MCAP file (no MCAP magic at the start)".into());
    }
    let mut walk = Walk {
        b: bytes,
        channels: HashMap::new(),
        messages: 0,
        each,
    };
    let damage = match walk.records(8, bytes.len(), None) {
        Ok(Some(_)) => None,
        Ok(None) => Some(Damage {
            offset: bytes.len() as u64,
            what: "the file ends without a footer: the recording was not finished (its writer was killed, or the disk filled up); everything before is intact".into(),
        }),
        Err(d) => Some(d),
    };
    Ok(Outcome {
        messages: walk.messages,
        bytes: bytes.len() as u64,
        damage,
    })
}

/// [`read_bytes`] on a file; errors name it.
pub fn read_file(
    path: &Path,
    each: impl FnMut(RawMessage<'_>) -> std::result::Result<(), String>,
) -> Result<Outcome> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    read_bytes(&bytes, each).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// A pose frame from its recorded JSON form.
pub fn frame_from_json(v: &Value) -> Option<PoseFrame> {
    let mut f = PoseFrame {
        sequence: v["sequence"].as_u64()?,
        capture_ns: v["capture_ns"].as_u64()?,
        publish_ns: v["publish_ns"].as_u64().unwrap_or(0),
        stamp_source: v["stamp_source"].as_u64().unwrap_or(0) as u32,
        ..Default::default()
    };
    for r in v["robots"].as_array()?.iter().take(bus::MAX_ROBOTS) {
        f.robots[f.count as usize] = bus::RobotPose {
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

fn command_from_json(v: &Value) -> Option<WheelCommand> {
    let u = |k: &str| v[k].as_u64();
    Some(WheelCommand {
        sequence: u("sequence")?,
        robot_id: u("robot_id")? as u32,
        mode: u("mode")? as u32,
        v: v["v"].as_f64()?,
        omega: v["omega"].as_f64()?,
        left: wheel(&v["left"])?,
        right: wheel(&v["right"])?,
        _pad: 0,
        stamps: stamps_from_json(v)?,
    })
}

/// A wheel speed: steps/s as the protocols carry them (`None` outside i16).
fn wheel(v: &Value) -> Option<i16> {
    i16::try_from(v.as_i64()?).ok()
}

/// The latency stamps, recorded flat in both commands and link statuses.
fn stamps_from_json(v: &Value) -> Option<Stamps> {
    let u = |k: &str| v[k].as_u64();
    Some(Stamps {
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
        stamps: stamps_from_json(v)?,
        driver_receive_ns: u("driver_receive_ns")?,
        wire_write_ns: u("wire_write_ns")?,
        left: wheel(&v["left"])?,
        right: wheel(&v["right"])?,
        // Recordings from before the driver counted refusals have none.
        refused: u("refused").unwrap_or(0),
        sent: u("sent")?,
        bytes: u("bytes")?,
        clamped: u("clamped")?,
        errors: u("errors")?,
        reconnects: u("reconnects")?,
        stale_stops: u("stale_stops")?,
        has_odometry: u32::from(v["has_odometry"].as_bool()?),
        left_steps: v["left_steps"].as_i64()?,
        right_steps: v["right_steps"].as_i64()?,
        // Recordings from before the driver reported the battery have none.
        battery_raw: u("battery_raw").unwrap_or(0) as u32,
        battery_low: u32::from(v["battery_low"].as_bool().unwrap_or(false)),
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

/// Decodes the stamped channels (poses, commands, link status) of a stored message; None for
/// the other channels. Err says why a message of those channels does not decode.
pub fn decode(m: &RawMessage<'_>) -> std::result::Result<Option<Message>, String> {
    let topic = m.topic;
    let kind = if topic == "/poses" {
        0
    } else if topic == "/link" {
        2
    } else if topic.starts_with("/robots/") && topic.ends_with("/command") {
        1
    } else {
        return Ok(None);
    };
    let v: Value = serde_json::from_slice(m.data)
        .map_err(|e| format!("a {topic} message that is not JSON: {e}"))?;
    let msg = match kind {
        0 => frame_from_json(&v).map(Message::Frame),
        1 => command_from_json(&v).map(Message::Command),
        _ => link_from_json(&v).map(Message::Link),
    };
    msg.map(Some)
        .ok_or_else(|| format!("not a valid {topic} message"))
}

/// Reads the stamped channels of a recording (poses, commands, link status) in file order,
/// recovering the intact part of a damaged file (see [`read_bytes`]).
pub fn read_messages(path: &Path, mut each: impl FnMut(Message)) -> Result<Outcome> {
    read_file(path, |m| {
        if let Some(msg) = decode(&m)? {
            each(msg);
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests;
