//! `transport_bench` end to end, small: every configuration's processes run, the sink hears nearly
//! every command, and the hops it measures add up to its end-to-end figure; event mode runs
//! with normal scheduling, the real-time setup, and the real-time setup with keep-awake.

use e2e::{bin, scratch};
use std::process::Command;

#[test]
fn bench_measures_every_hop_over_both_transports() {
    let dir = scratch("bench");
    let json = dir.join("bench.json");
    let out = Command::new(bin("transport_bench"))
        .args(["--rates", "100", "--robots", "3", "--duration", "1.2"])
        .args([
            "--warmup",
            "0.2",
            "--plan-rate",
            "20",
            "--plan-duration",
            "1",
        ])
        .args(["--json", json.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "transport_bench failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("iceoryx2 / sockets"), "{stdout}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let rows = r["rows"].as_array().unwrap();
    // The machine's hand-over costs, measured before the configurations, are printed with it.
    let same = r["machine"]["hand_over"]["same_cpu_us"].as_f64().unwrap();
    assert!(same > 0.0 && same < 10_000.0, "{same}");
    assert!(
        stdout.contains(&format!("{same:.1} µs on one CPU")),
        "{stdout}"
    );
    // (event normal, event real-time, event real-time + keep-awake, spin) × iceoryx2/uds.
    assert_eq!(rows.len(), 8, "{r}");
    for scheduling in ["Realtime", "Awake"] {
        let these: Vec<_> = rows
            .iter()
            .filter(|x| x["scheduling"] == scheduling)
            .collect();
        assert_eq!(these.len(), 2, "{scheduling}: {r}");
        assert!(these.iter().all(|x| x["mode"] == "Event"), "{r}");
    }
    for row in rows {
        let frames = row["frames"].as_u64().unwrap();
        // 1.2 s at 100 Hz, on absolute deadlines.
        assert!((118..=121).contains(&frames), "{row}");
        let commands = row["commands"].as_u64().unwrap();
        // Event mode: every frame is answered for each robot or skipped for a newer one, never
        // lost on the way, and nearly all are answered. Spin mode's four busy pollers on a
        // 2-core machine that runs other tests are descheduled for whole time slices and lose
        // what they do not see: how many is what the benchmark measures, not a property to
        // assert; here it must only run and answer.
        let unanswered = row["unanswered"].as_u64().unwrap();
        if row["mode"] == "Event" {
            assert!(
                (commands + unanswered) * 10 >= frames * 3 * 9,
                "commands lost: {row}"
            );
            assert!(commands * 10 >= frames * 3 * 9, "commands skipped: {row}");
        } else {
            assert!(commands > 0, "spin mode answered nothing: {row}");
        }
        let hops = row["hops"].as_array().unwrap();
        let mean = |h: &serde_json::Value| h["mean_us"].as_f64().unwrap();
        // Each sample's hops sum to its end to end exactly, so the means do too (up to the
        // histograms' 0.1 % resolution).
        let sum: f64 = hops[..5].iter().map(mean).sum();
        let e2e = mean(&hops[5]);
        assert!(
            (sum - e2e).abs() <= e2e * 5e-3 + 0.5,
            "hops {sum} vs end to end {e2e}: {row}"
        );
        assert!(
            hops[5]["count"].as_u64().unwrap() >= commands * 7 / 10,
            "{row}"
        );
        assert!(row["cpu"]["sink"].as_f64().unwrap() > 0.0, "{row}");
    }
    let plans = r["plans"].as_array().unwrap();
    assert_eq!(plans.len(), 4);
    for p in plans {
        let (sent, received) = (p["sent"].as_u64().unwrap(), p["received"].as_u64().unwrap());
        assert!(sent >= 19 && received * 10 >= sent * 9, "{p}");
        assert!(p["delivery"]["count"].as_u64().unwrap() > 0, "{p}");
    }
}
