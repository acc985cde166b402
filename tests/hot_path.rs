//! The hot path allocates nothing of its own: handling a pose frame in the tracker (bus receive,
//! the tracker's own `Follower::answer`: trajectory evaluation, eq. 7/12, the stamped command; bus
//! send) and a command in the driver (bus receive, the driver's state machine `Driver`, each
//! link's state machine `Session` producing the wire bytes, the exchange with the robot in every
//! protocol, the link status), counted by a global allocator. The code measured is the code the
//! processes run, minus their threads and the bus wiring of their `main`. The latency analysis
//! records its samples into preallocated HDR histograms without allocating.
//!
//! It also prints (never asserts) the median and 99th percentile of the tracker's and the
//! driver's step, for a feel of their cost on this machine.
//!
//! The exceptions are upstream, in iceoryx2 0.10, and allowed exactly: `Publisher::loan_uninit`
//! (which `send_copy` uses) allocates once per published sample, and each WaitSet wake-up
//! allocates twice (`WaitSet::wait_and_process_once` collects the triggered file descriptors in a
//! fresh `Vec`, and `handle_all_attachments` another). Receiving and notifying allocate nothing.

use bus::{Bus, PlanHeader, PlanState, PoseFrame, RobotPose, Stamps, Topic, WheelCommand, now_ns};
use robot_driver::driver::Driver;
use robot_driver::fleet::Fleet;
use robot_driver::protocol::{self, Port};
use robot_driver::session::{Session, Step, Wanted};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::{Read, Write};
use std::sync::Arc;

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    // try_with: the thread-locals may be gone while a thread exits.
    let _ = ARMED.try_with(|a| {
        if a.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// A robot that answers every command with a canned reply.
struct Canned {
    reply: Vec<u8>,
    at: usize,
}

impl Read for Canned {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.at == self.reply.len() {
            self.at = 0;
        }
        let n = buf.len().min(self.reply.len() - self.at);
        buf[..n].copy_from_slice(&self.reply[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

impl Write for Canned {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.at = 0;
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Port for Canned {
    fn set_read_timeout(&mut self, _: std::time::Duration) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn pose_frame_to_wire_allocates_nothing() {
    let plan = region::plan_file::Plan::load(
        &e2e::workspace().join("scenarios/ellipse_translate_rotate_shrink.plan.json"),
    )
    .unwrap();
    let boundary = Arc::new(plan.boundary);
    let mut follower = tracker::follow::Follower::new(0, tracker::control::EPUCK);
    let start = now_ns();
    // The default way of sharing the boundary: even spacing, the robot a quarter lap on.
    let mut header = PlanHeader {
        plan_id: 1,
        start_ns: start,
        state: PlanState::Running.code(),
        speed: 0.1,
        top_speed: 0.2,
        spacing: bus::SpacingKind::Even.code(),
        k: 2.0,
        d: 0.02,
        robot_count: 1,
        ..Default::default()
    };
    header.assignments[0] = bus::Assignment {
        robot_id: 0,
        offset_from: 0.25,
        offset_to: 0.25,
        ..Default::default()
    };
    let trajectory =
        tracker::Desired::new(&boundary, &header, &header.assignments[0], None).unwrap();
    follower.set_plan(header, trajectory);

    let ns = format!("e2e-{}-alloc", std::process::id());
    let bus = Bus::new(&ns, "alloc-test").unwrap();
    let poses_pub = bus.publisher::<PoseFrame>(Topic::Poses).unwrap();
    let poses = bus.subscriber::<PoseFrame>(Topic::Poses).unwrap();
    let cmd_pub = bus.publisher::<WheelCommand>(Topic::Command(0)).unwrap();
    let cmds = bus.subscriber::<WheelCommand>(Topic::Command(0)).unwrap();
    // The processes' event loops: each wakes on its input's notification.
    use iceoryx2::prelude::*;
    let tracker_ws = WaitSetBuilder::new().create::<ipc::Service>().unwrap();
    let _t = tracker_ws.attach_notification(poses.listener()).unwrap();
    let driver_ws = WaitSetBuilder::new().create::<ipc::Service>().unwrap();
    let _d = driver_ws.attach_notification(cmds.listener()).unwrap();
    let wake = |ws: &WaitSet<ipc::Service>| {
        let mut woke = false;
        ws.wait_and_process_once(|_| {
            woke = true;
            CallbackProgression::Continue
        })
        .unwrap();
        assert!(woke);
    };
    // Robot 0 on the bus; its orders go out over one link of each protocol.
    let fleet = Fleet::parse(
        "[[robot]]\nid = 0\nprotocol = \"epuck1-bt\"\ndevice = \"/dev/null\"\n\
         [[robot]]\nid = 1\nprotocol = \"epuck2-bt\"\ndevice = \"/dev/zero\"\n\
         [[robot]]\nid = 2\nprotocol = \"epuck2-wifi\"\naddress = \"127.0.0.1:1000\"\n",
    )
    .unwrap();
    let mut driver = Driver::new(&fleet);
    let replies = [
        vec![1; robot_driver::sercom::EPUCK1_REPLY],
        vec![2; robot_driver::sercom::EPUCK2_REPLY],
        [&[0x02u8][..], &[3; robot_driver::wifi::SENSORS_LEN][..]].concat(),
    ];
    let mut links: Vec<(Session, robot_driver::fleet::Protocol, Canned)> = fleet
        .robots
        .iter()
        .zip(replies)
        .map(|(entry, reply)| {
            let mut session = Session::new(entry);
            assert_eq!(session.next(now_ns()), Step::Connect);
            session.connected(now_ns(), Ok(None));
            (session, entry.protocol, Canned { reply, at: 0 })
        })
        .collect();
    let steps = 1100;
    let mut tracker_ns = Vec::with_capacity(steps);
    let mut driver_ns = Vec::with_capacity(steps);

    let mut step = |k: u64| {
        let now = now_ns();
        let mut frame = PoseFrame {
            sequence: k,
            capture_ns: now,
            publish_ns: now,
            count: 1,
            ..Default::default()
        };
        let t = 0.3 + k as f64 * 0.01;
        let p = boundary.point(t, 0.25 + t * 0.05);
        frame.robots[0] = RobotPose {
            id: 0,
            visible: 1,
            x: p.x,
            y: p.y,
            theta: 1.0,
            quality: 1.0,
        };
        poses_pub.send(frame).unwrap();
        // Tracker.
        wake(&tracker_ws);
        let received = now_ns();
        let f = poses.latest().unwrap().unwrap();
        let cmd = follower.answer(k, Some(&f), received, now_ns);
        tracker_ns.push(now_ns() - received);
        cmd_pub.send(cmd).unwrap();
        // Driver.
        wake(&driver_ws);
        let received = now_ns();
        let c = cmds.latest().unwrap().unwrap();
        driver.on_command(0, c, received);
        let order = driver.on_tick(now_ns())[0].order;
        assert_eq!(order.sequence, k);
        for (session, proto, port) in links.iter_mut() {
            session.want(Wanted {
                order,
                version: k + 1,
                quit: None,
            });
            let Step::Write(frame) = session.next(now_ns()) else {
                panic!("a new command is written at once");
            };
            let reply = protocol::transact(*proto, port, &frame);
            let status = session.exchanged(now_ns(), reply).status.unwrap();
            assert_eq!((status.sequence, status.left), (k, cmd.left));
            assert_eq!(status.has_odometry, 1);
        }
        driver_ns.push(now_ns() - received);
    };
    for k in 0..100 {
        step(k);
    }
    ARMED.with(|a| a.set(true));
    for k in 100..steps as u64 {
        step(k);
    }
    ARMED.with(|a| a.set(false));
    for (what, ns) in [
        ("tracker: pose frame to command", &mut tracker_ns),
        (
            "driver: command to wire bytes and status, 3 links",
            &mut driver_ns,
        ),
    ] {
        ns.sort_unstable();
        eprintln!(
            "{what}: p50 {:.1} µs, p99 {:.1} µs over {} steps (bus receive included)",
            ns[ns.len() / 2] as f64 * 1e-3,
            ns[ns.len() * 99 / 100] as f64 * 1e-3,
            ns.len()
        );
    }
    let n = COUNT.with(|c| c.get());
    // Per step: two publishes (the pose frame standing in for the bridge, the tracker's
    // command) and two wake-ups (tracker, driver).
    assert_eq!(
        n,
        (2 + 2 * 2) * 1000,
        "{n} allocations in 1000 pose-to-wire steps: only iceoryx2's two loans and two wake-ups are allowed"
    );
    drop(_t);
    drop(_d);
    drop(tracker_ws);
    drop(driver_ws);
    drop((poses_pub, poses, cmd_pub, cmds, bus));
    let _ = bus::ports::remove_namespace(&ns);
}

#[test]
fn recording_latency_samples_allocates_nothing() {
    use bus::LinkStatus;
    let mut analysis = latency::Analysis::default();
    let mut allocations = 0;
    for k in 1..20_000u64 {
        let capture = 1_000_000_000 + k * 10_000_000;
        let frame = PoseFrame {
            sequence: k,
            capture_ns: capture,
            publish_ns: capture + 1_000 + k % 977,
            count: 1,
            ..Default::default()
        };
        let cmd = WheelCommand {
            sequence: k,
            robot_id: (k % 4) as u32,
            stamps: Stamps {
                capture_ns: capture,
                bridge_publish_ns: frame.publish_ns,
                tracker_receive_ns: frame.publish_ns + 20_000,
                tracker_publish_ns: frame.publish_ns + 25_000 + k % 31_337,
                frame_sequence: k,
            },
            ..Default::default()
        };
        let link = LinkStatus {
            robot_id: cmd.robot_id,
            sequence: k,
            sent: k,
            stamps: cmd.stamps,
            driver_receive_ns: cmd.stamps.tracker_publish_ns + 30_000,
            wire_write_ns: cmd.stamps.tracker_publish_ns + 90_000 + k % 1_000_003,
            ..Default::default()
        };
        // The first samples are warm-up; every later one must be free.
        let armed = k > 100;
        ARMED.with(|a| a.set(armed));
        analysis.frame(&frame);
        analysis.command(&cmd);
        analysis.link(&link);
        ARMED.with(|a| a.set(false));
        if armed {
            allocations = COUNT.with(|c| c.get());
        }
    }
    assert_eq!(allocations, 0, "recording latency samples allocated");
    let s = analysis.summary();
    assert_eq!(s.hops[latency::END_TO_END].count, 19_999);
    // 4 robots, each answering every 4th frame: the other 3 of each 4 were overtaken.
    assert_eq!(s.robots.len(), 4);
    assert!(s.robots.iter().all(|r| r.frames_superseded > 0));
}
