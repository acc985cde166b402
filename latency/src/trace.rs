//! Chrome / Perfetto trace export (JSON trace-event format, opens in ui.perfetto.dev): one
//! process track each for the camera bridge, every tracker and the driver (one thread per robot
//! link), a slice for each hop a process spends on a frame, and one flow per frame and robot
//! that links the bridge's slice to the tracker's and the driver's, so a slow frame can be
//! followed. Timestamps are CLOCK_MONOTONIC microseconds, shared by every process on the host.

use super::analysis::Chain;
use bus::PoseFrame;
use serde_json::{Value, json};

const BRIDGE_PID: u64 = 1;
const DRIVER_PID: u64 = 2;
/// Trackers get pid TRACKER_PID + robot id.
const TRACKER_PID: u64 = 100;

/// Everything a trace shows.
#[derive(Default)]
pub struct Trace {
    frames: Vec<(u64, u64, u64)>,
    chains: Vec<Chain>,
    /// Trackers' answers to new frames: robot, frame, tracker receive, tracker publish.
    unwritten: Vec<(u32, u64, u64, u64)>,
}

fn us(ns: u64) -> f64 {
    ns as f64 * 1e-3
}

fn slice(pid: u64, tid: u64, name: String, from: u64, to: u64, args: Value) -> Value {
    json!({"ph": "X", "pid": pid, "tid": tid, "name": name, "cat": "hop",
           "ts": us(from), "dur": us(to.saturating_sub(from)), "args": args})
}

fn flow(ph: &str, pid: u64, tid: u64, id: u64, at: u64) -> Value {
    let mut v = json!({"ph": ph, "pid": pid, "tid": tid, "id": id, "name": "frame", "cat": "frame", "ts": us(at)});
    if ph != "s" {
        // Bind to the slice that encloses the point (not the next one).
        v["bp"] = json!("e");
    }
    v
}

fn name(pid: u64, tid: u64, process: &str, thread: &str) -> [Value; 2] {
    [
        json!({"ph": "M", "pid": pid, "tid": tid, "name": "process_name", "args": {"name": process}}),
        json!({"ph": "M", "pid": pid, "tid": tid, "name": "thread_name", "args": {"name": thread}}),
    ]
}

impl Trace {
    /// A published frame.
    pub fn frame(&mut self, f: &PoseFrame) {
        self.frames.push((f.sequence, f.capture_ns, f.publish_ns));
    }

    /// A frame's full way to a link.
    pub fn chain(&mut self, c: Chain) {
        self.chains.push(c);
    }

    /// A command answering a new frame (drawn on its tracker even if it never reaches a link).
    pub fn command(&mut self, c: &bus::WheelCommand) {
        self.unwritten.push((
            c.robot_id,
            c.stamps.frame_sequence,
            c.stamps.tracker_receive_ns,
            c.stamps.tracker_publish_ns,
        ));
    }

    /// The trace-event JSON document.
    pub fn to_json(&self) -> Value {
        let written: std::collections::HashSet<(u32, u64)> =
            self.chains.iter().map(|c| (c.robot, c.frame)).collect();
        let mut robots: Vec<u32> = self
            .chains
            .iter()
            .map(|c| c.robot)
            .chain(self.unwritten.iter().map(|u| u.0))
            .collect();
        robots.sort_unstable();
        robots.dedup();
        let mut events: Vec<Value> = name(BRIDGE_PID, 1, "camera_bridge", "publish").into();
        for &r in &robots {
            let tracker = TRACKER_PID + u64::from(r);
            events.extend(name(tracker, 1, &format!("tracker {r}"), "main"));
            events.extend(name(
                DRIVER_PID,
                10 + u64::from(r),
                "robot_driver",
                &format!("link {r}"),
            ));
        }
        for &(seq, capture, publish) in &self.frames {
            events.push(slice(
                BRIDGE_PID,
                1,
                format!("frame {seq}"),
                capture,
                publish.max(capture),
                json!({"frame": seq}),
            ));
        }
        for c in &self.chains {
            let [capture, bridge, rx, tx, drx, wire] = c.stamps;
            let tracker = TRACKER_PID + u64::from(c.robot);
            let link = 10 + u64::from(c.robot);
            // Flow ids: unique per frame and robot.
            let id = c.frame * 256 + u64::from(c.robot % 256);
            let args = json!({"frame": c.frame, "robot": c.robot,
                "end_to_end_us": us(wire.saturating_sub(capture)),
                "bridge_to_tracker_us": us(rx.saturating_sub(bridge)),
                "tracker_to_driver_us": us(drx.saturating_sub(tx))});
            events.push(flow("s", BRIDGE_PID, 1, id, capture));
            events.push(slice(
                tracker,
                1,
                format!("frame {}", c.frame),
                rx,
                tx,
                args.clone(),
            ));
            events.push(flow("t", tracker, 1, id, rx));
            events.push(slice(
                DRIVER_PID,
                link,
                format!("frame {}", c.frame),
                drx,
                wire,
                args,
            ));
            events.push(flow("f", DRIVER_PID, link, id, drx));
        }
        for &(robot, frame, rx, tx) in &self.unwritten {
            if written.contains(&(robot, frame)) {
                continue;
            }
            let tracker = TRACKER_PID + u64::from(robot);
            events.push(slice(
                tracker,
                1,
                format!("frame {frame} (superseded at the driver)"),
                rx,
                tx,
                json!({"frame": frame, "robot": robot}),
            ));
        }
        json!({"displayTimeUnit": "ns", "traceEvents": events})
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_flow_starts_in_the_bridge_and_ends_inside_a_driver_slice() {
        let mut t = Trace::default();
        t.frame(&PoseFrame {
            sequence: 7,
            capture_ns: 1_000_000,
            publish_ns: 1_050_000,
            ..Default::default()
        });
        t.chain(Chain {
            robot: 2,
            frame: 7,
            stamps: [
                1_000_000, 1_050_000, 1_060_000, 1_070_000, 1_080_000, 1_100_000,
            ],
        });
        let v = t.to_json();
        let ev = v["traceEvents"].as_array().unwrap();
        let of = |ph: &str| ev.iter().filter(|e| e["ph"] == ph).collect::<Vec<_>>();
        let (s, tt, f) = (of("s"), of("t"), of("f"));
        assert_eq!((s.len(), tt.len(), f.len()), (1, 1, 1));
        assert_eq!(s[0]["id"], f[0]["id"]);
        // Each flow point lies inside a slice of its own thread.
        for p in s.iter().chain(&tt).chain(&f) {
            let ts = p["ts"].as_f64().unwrap();
            assert!(of("X").iter().any(|x| x["pid"] == p["pid"]
                && x["tid"] == p["tid"]
                && x["ts"].as_f64().unwrap() <= ts
                && ts <= x["ts"].as_f64().unwrap() + x["dur"].as_f64().unwrap()));
        }
        let driver = of("X")
            .into_iter()
            .find(|x| x["pid"] == DRIVER_PID)
            .unwrap();
        assert_eq!(driver["dur"].as_f64().unwrap(), 20.0);
        assert_eq!(driver["args"]["end_to_end_us"].as_f64().unwrap(), 100.0);
        // Named tracks: bridge, tracker 2, link 2.
        let names: Vec<&str> = of("M")
            .iter()
            .filter_map(|m| m["args"]["name"].as_str())
            .collect();
        assert!(names.contains(&"tracker 2") && names.contains(&"link 2"));
    }
}
