use super::*;
use rand::{RngExt, SeedableRng};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("recording-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn frame(k: u64) -> PoseFrame {
    let mut f = PoseFrame {
        sequence: k,
        capture_ns: 1_000 + k * 10_000_000,
        publish_ns: 2_000 + k * 10_000_000,
        count: 2,
        ..Default::default()
    };
    for (i, r) in f.robots[..2].iter_mut().enumerate() {
        r.id = i as u32;
        r.visible = 1;
        // Exactly representable: serde_json (without its float_roundtrip feature) may parse
        // other decimals one ulp off.
        r.x = 0.125 * k as f64;
        r.y = 0.2 + i as f64;
        r.theta = 0.3;
        r.quality = 1.0;
    }
    f
}

fn command(k: u64) -> WheelCommand {
    WheelCommand {
        sequence: k,
        robot_id: (k % 2) as u32,
        v: 0.05,
        left: 100,
        right: -100,
        stamps: bus::Stamps {
            capture_ns: 1_000 + k * 10_000_000,
            tracker_publish_ns: 5_000 + k * 10_000_000,
            frame_sequence: k,
            ..Default::default()
        },
        ..Default::default()
    }
}

/// A recording of `n` frames, each followed by a command, a chunk ended every `per_chunk`
/// frames (as the lab's one-second flushes do); `finish` writes the footer.
fn write(path: &Path, n: u64, per_chunk: u64, finish: bool) -> Option<Written> {
    let mut w = Writer::create(path).unwrap();
    w.plan(
        &PlanHeader {
            plan_id: 7,
            ..Default::default()
        },
        &[PlanSegment::default()],
    )
    .unwrap();
    for k in 0..n {
        w.frame(&frame(k)).unwrap();
        w.command(&command(k)).unwrap();
        if k % per_chunk == per_chunk - 1 {
            w.flush().unwrap();
        }
    }
    w.estop(&EStop {
        latched: 1,
        _pad: 0,
        stamp_ns: 99,
    })
    .unwrap();
    if finish {
        Some(w.finish().unwrap())
    } else {
        // What a kill at this point leaves on disk (the writer, dropped, would finish it).
        w.flush().unwrap();
        let on_disk = std::fs::read(path).unwrap();
        drop(w);
        std::fs::write(path, on_disk).unwrap();
        None
    }
}

/// (opcode, offset, length) of the top-level records of a clean file.
fn top_records(b: &[u8]) -> Vec<(u8, usize, usize)> {
    let mut out = Vec::new();
    let mut i = 8;
    while i + 9 <= b.len() {
        let len = u64_at(b, i + 1).unwrap() as usize;
        out.push((b[i], i, 9 + len));
        i += 9 + len;
    }
    out
}

/// Every stored message: (offset, topic, log time).
fn read_all(b: &[u8]) -> (Vec<(u64, String, u64)>, Outcome) {
    let mut v = Vec::new();
    let o = read_bytes(b, |m| {
        v.push((m.offset, m.topic.to_string(), m.log_time));
        Ok(())
    })
    .unwrap();
    (v, o)
}

#[test]
fn a_clean_file_reads_whole_and_as_the_mcap_crate_reads_it() {
    let dir = scratch("clean");
    let path = dir.join("run.mcap");
    let w = write(&path, 100, 10, true).unwrap();
    assert_eq!((w.messages, w.frames, w.frame_gaps), (202, 100, 0));
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(w.bytes, bytes.len() as u64);
    let (ours, outcome) = read_all(&bytes);
    assert_eq!(outcome.damage, None, "{outcome:?}");
    assert_eq!(outcome.messages, 202);
    assert!(outcome.warning(&path).is_none());
    let theirs: Vec<(String, u64)> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .map(|m| (m.channel.topic.clone(), m.log_time))
        .collect();
    let ours_short: Vec<(String, u64)> = ours.iter().map(|(_, t, l)| (t.clone(), *l)).collect();
    assert_eq!(ours_short, theirs);
    // Chunks ended by flush: one per 10 frames (with its commands), every one CRC'd.
    let chunks: Vec<_> = top_records(&bytes)
        .into_iter()
        .filter(|r| r.0 == OP_CHUNK)
        .collect();
    assert!(chunks.len() >= 10, "{} chunks", chunks.len());
    for &(_, at, _) in &chunks {
        assert_ne!(
            u32_at(&bytes, at + 9 + 24),
            Some(0),
            "chunk at {at} has no CRC"
        );
    }
    // Decoded: the frames and commands come back as written; plan and e-stop are skipped.
    let (mut frames, mut commands) = (Vec::new(), Vec::new());
    let o = read_messages(&path, |m| match m {
        Message::Frame(f) => frames.push(f),
        Message::Command(c) => commands.push(c),
        Message::Link(_) => {}
    })
    .unwrap();
    assert_eq!(o.damage, None);
    assert_eq!(frames.len(), 100);
    for (k, f) in frames.iter().enumerate() {
        let want = frame(k as u64);
        assert!(
            *f == want,
            "frame {k}: {:?} != {:?}",
            &f.robots[..3],
            &want.robots[..3]
        );
    }
    assert!(
        commands == (0..100).map(command).collect::<Vec<_>>(),
        "commands differ"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unfinished_file_reads_up_to_its_last_flush_and_says_it_was_not_finished() {
    let dir = scratch("unfinished");
    let path = dir.join("run.mcap");
    assert_eq!(write(&path, 30, 10, false), None);
    let bytes = std::fs::read(&path).unwrap();
    let (msgs, o) = read_all(&bytes);
    assert_eq!(msgs.len(), 62);
    let d = o.damage.clone().unwrap();
    assert_eq!(d.offset, bytes.len() as u64);
    assert!(d.what.contains("not finished"), "{d}");
    let warning = o.warning(&path).unwrap();
    assert!(
        warning.contains("run.mcap") && warning.contains("62 messages"),
        "{warning}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn truncated_files_give_their_intact_prefix_and_where_they_end() {
    let dir = scratch("truncated");
    let path = dir.join("run.mcap");
    write(&path, 100, 10, true).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (all, _) = read_all(&bytes);

    // One byte short: the closing magic is cut; every message is still there.
    let (msgs, o) = read_all(&bytes[..bytes.len() - 1]);
    assert_eq!(msgs, all);
    let d = o.damage.unwrap();
    assert_eq!(d.offset, bytes.len() as u64 - 8, "{d}");
    assert!(d.what.contains("closing magic"), "{d}");

    // Half: the messages of every chunk that ends before the cut, damage at the cut chunk.
    let half = bytes.len() / 2;
    let (msgs, o) = read_all(&bytes[..half]);
    let d = o.damage.unwrap();
    let cut = top_records(&bytes)
        .into_iter()
        .find(|&(_, at, len)| at + len > half)
        .unwrap();
    assert_eq!(d.offset, cut.1 as u64, "{d}");
    assert!(d.what.contains("cut off"), "{d}");
    assert!(!msgs.is_empty() && msgs.len() < all.len());
    assert_eq!(msgs[..], all[..msgs.len()]);
    assert!(msgs.iter().all(|m| (m.0 as usize) < cut.1));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_flipped_bit_inside_a_chunk_is_caught_by_its_crc_and_located() {
    let dir = scratch("flip");
    let path = dir.join("run.mcap");
    write(&path, 100, 10, true).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (all, _) = read_all(&bytes);
    let chunks: Vec<_> = top_records(&bytes)
        .into_iter()
        .filter(|r| r.0 == OP_CHUNK)
        .collect();
    let (_, at, len) = chunks[chunks.len() / 2];
    // A bit in the middle of the chunk's records: the JSON stays well-formed enough that only
    // the CRC can tell.
    let mut b = bytes.clone();
    let flip = at + len / 2;
    b[flip] ^= 0x04;
    let (msgs, o) = read_all(&b);
    let d = o.damage.unwrap();
    assert_eq!(d.offset, at as u64, "{d}");
    assert!(d.what.contains("chunk CRC mismatch"), "{d}");
    // Exactly the messages of the chunks before it.
    assert_eq!(msgs[..], all[..msgs.len()]);
    assert!(msgs.iter().all(|m| (m.0 as usize) < at));
    assert!(all[msgs.len()..].iter().all(|m| (m.0 as usize) > at));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn damage_outside_the_chunks_is_caught_by_the_data_and_summary_crcs() {
    let dir = scratch("outside");
    let path = dir.join("run.mcap");
    write(&path, 40, 10, true).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (all, _) = read_all(&bytes);
    let recs = top_records(&bytes);
    // A message index (after the first chunk): not needed to read, so every message comes
    // back, but the data section CRC says the file is not what was written.
    let (_, at, len) = *recs.iter().find(|r| r.0 == 0x07).unwrap();
    let mut b = bytes.clone();
    b[at + len - 1] ^= 0x01;
    let (msgs, o) = read_all(&b);
    assert_eq!(msgs, all);
    let d = o.damage.unwrap();
    assert!(d.what.contains("data section CRC mismatch"), "{d}");
    // A statistics record in the summary section: the summary CRC.
    let (_, at, len) = *recs.iter().find(|r| r.0 == 0x0B).unwrap();
    let mut b = bytes.clone();
    b[at + len - 1] ^= 0x01;
    let (msgs, o) = read_all(&b);
    assert_eq!(msgs, all);
    assert!(
        o.damage
            .unwrap()
            .what
            .contains("summary section CRC mismatch")
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_message_the_decoder_refuses_ends_the_reading_there() {
    let dir = scratch("refused");
    let path = dir.join("run.mcap");
    write(&path, 20, 10, true).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (all, _) = read_all(&bytes);
    let mut seen = 0;
    let o = read_bytes(&bytes, |m| {
        if m.log_time == frame(5).capture_ns && m.topic == "/poses" {
            return Err("a pose frame this reader does not like".into());
        }
        seen += 1;
        Ok(())
    })
    .unwrap();
    let d = o.damage.unwrap();
    let refused = all
        .iter()
        .position(|m| m.1 == "/poses" && m.2 == frame(5).capture_ns)
        .unwrap();
    assert_eq!((seen, o.messages), (refused, refused as u64));
    assert_eq!(d.offset, all[refused].0);
    assert!(d.what.contains("does not like"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn random_damage_never_panics_and_only_ever_loses_a_suffix() {
    let dir = scratch("random");
    let path = dir.join("run.mcap");
    write(&path, 60, 7, true).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (all, _) = read_all(&bytes);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for i in 0..400 {
        let mut b = bytes.clone();
        let mut first = b.len();
        if i % 3 == 0 {
            first = rng.random_range(0..bytes.len());
            b.truncate(first);
        } else {
            for _ in 0..rng.random_range(1..6usize) {
                let k = rng.random_range(0..b.len());
                let x = rng.random_range(1..=255u8);
                b[k] ^= x;
                first = first.min(k);
            }
        }
        let Ok(read) = std::panic::catch_unwind(|| read_all_or_none(&b)) else {
            panic!("panicked on case {i}");
        };
        let Some((msgs, o)) = read else {
            // Only a damaged magic makes a file unreadable as a whole.
            assert!(
                first < 8,
                "case {i}: refused whole, first damage at {first}"
            );
            continue;
        };
        assert!(
            o.damage.is_some(),
            "case {i}: damage at {first} not noticed"
        );
        // What comes back is what was written, up to the damage, byte for byte.
        assert_eq!(msgs[..], all[..msgs.len()], "case {i}");
        for &(at, _, _) in &msgs {
            let at = at as usize;
            let end = at + 9 + u64_at(&bytes, at + 1).unwrap() as usize;
            assert_eq!(
                b.get(at..end),
                Some(&bytes[at..end]),
                "case {i}: damaged message at {at} handed out"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A stored message as the tests compare them: (offset, topic, log time).
type Stored = (u64, String, u64);

fn read_all_or_none(b: &[u8]) -> Option<(Vec<Stored>, Outcome)> {
    let mut v = Vec::new();
    let o = read_bytes(b, |m| {
        v.push((m.offset, m.topic.to_string(), m.log_time));
        Ok(())
    })
    .ok()?;
    Some((v, o))
}

#[test]
fn not_an_mcap_file_is_refused() {
    assert!(read_bytes(b"", |_| Ok(())).is_err());
    assert!(read_bytes(b"PAR1 not an mcap", |_| Ok(())).is_err());
    // Just the magic: nothing recorded, not finished.
    let o = read_bytes(MAGIC, |_| Ok(())).unwrap();
    assert_eq!(o.messages, 0);
    assert_eq!(o.damage.unwrap().offset, 8);
}

#[test]
fn commands_and_link_statuses_read_back_with_every_stamp() {
    let dir = scratch("stamps");
    let path = dir.join("stamps.mcap");
    let stamps = bus::Stamps {
        capture_ns: 11,
        bridge_publish_ns: 12,
        tracker_receive_ns: 13,
        tracker_publish_ns: 14,
        frame_sequence: 15,
    };
    let c = WheelCommand {
        sequence: 3,
        robot_id: 1,
        mode: bus::Mode::Gather.code(),
        v: 0.25,
        omega: -0.5,
        left: -1000,
        right: 1000,
        _pad: 0,
        stamps,
    };
    let l = LinkStatus {
        robot_id: 1,
        state: bus::LinkState::Refused.code(),
        sequence: 3,
        stamps,
        driver_receive_ns: 16,
        wire_write_ns: 17,
        left: -1000,
        right: 1000,
        has_odometry: 1,
        refused: 2,
        sent: 4,
        bytes: 84,
        clamped: 1,
        errors: 5,
        reconnects: 6,
        stale_stops: 7,
        left_steps: -70_000,
        right_steps: 70_000,
        battery_raw: 2900,
        battery_low: 1,
    };
    let mut w = Writer::create(&path).unwrap();
    w.command(&c).unwrap();
    w.link(&l).unwrap();
    w.finish().unwrap();
    let mut got = (None, None);
    read_messages(&path, |m| match m {
        Message::Command(x) => got.0 = Some(x),
        Message::Link(x) => got.1 = Some(x),
        Message::Frame(_) => {}
    })
    .unwrap();
    assert_eq!(got, (Some(c), Some(l)));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Log times never go backwards on a channel: two robots' link statuses written out of their
/// capture order are logged in order, each keeping its own stamps in its payload.
#[test]
fn each_channels_log_times_are_in_order() {
    let dir = scratch("order");
    let path = dir.join("order.mcap");
    let mut w = Writer::create(&path).unwrap();
    let link = |robot: u32, capture_ns: u64| LinkStatus {
        robot_id: robot,
        stamps: bus::Stamps {
            capture_ns,
            ..Default::default()
        },
        wire_write_ns: capture_ns + 1,
        ..Default::default()
    };
    // Robot 1 answers a newer frame before robot 0 answers an older one.
    for (robot, t) in [(0, 100), (1, 300), (0, 200), (1, 400)] {
        w.link(&link(robot, t)).unwrap();
    }
    w.frame(&frame(2)).unwrap();
    w.frame(&frame(1)).unwrap();
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (stored, _) = read_all(&bytes);
    let times = |topic: &str| -> Vec<u64> {
        stored
            .iter()
            .filter(|m| m.1 == topic)
            .map(|m| m.2)
            .collect()
    };
    assert_eq!(times("/link"), [100, 300, 300, 400]);
    let f2 = frame(2).capture_ns;
    assert_eq!(times("/poses"), [f2, f2]);
    // The stamps themselves are as they were.
    let mut captured = Vec::new();
    read_messages(&path, |m| {
        if let Message::Link(l) = m {
            captured.push(l.stamps.capture_ns);
        }
    })
    .unwrap();
    assert_eq!(captured, [100, 300, 200, 400]);
}
