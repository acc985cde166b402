//! `tracker trajectories` as a user runs it: real process, real files.

use e2e::{run, scratch, workspace};
use region::arclength::ArcLength;
use region::plan_file::Plan;
use std::collections::BTreeMap;

struct Row {
    t: f64,
    x: f64,
    y: f64,
    s: f64,
    vx: f64,
    vy: f64,
    speed: f64,
}

fn read_csv(path: &std::path::Path) -> BTreeMap<usize, Vec<Row>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,robot,x,y,s,vx,vy,speed"));
    let mut robots: BTreeMap<usize, Vec<Row>> = BTreeMap::new();
    for line in lines {
        let f: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        assert_eq!(f.len(), 8, "{line}");
        let row = Row {
            t: f[0],
            x: f[2],
            y: f[3],
            s: f[4],
            vx: f[5],
            vy: f[6],
            speed: f[7],
        };
        robots.entry(f[1] as usize).or_default().push(row);
    }
    robots
}

fn plan(name: &str) -> Plan {
    Plan::load(&workspace().join("scenarios").join(name)).unwrap()
}

#[test]
fn constant_speed_rows_are_on_the_boundary_at_speed_v() {
    let dir = scratch("constant");
    let out = dir.join("traj.csv");
    let plan_path = "scenarios/ellipse_translate_rotate_shrink.plan.json";
    let o = run(
        "tracker",
        &[
            "trajectories",
            "--plan",
            plan_path,
            "--robots",
            "4",
            "--speed",
            "0.1",
            "--mode",
            "constant-speed",
            "--dt",
            "0.05",
            "--after",
            "5",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("v_min = 0.08") && stdout.contains("spacing"),
        "{stdout}"
    );

    let boundary = plan("ellipse_translate_rotate_shrink.plan.json").boundary;
    let robots = read_csv(&out);
    assert_eq!(robots.len(), 4);
    for rows in robots.values() {
        assert_eq!(rows.len(), 421, "0 .. 21 s every 0.05 s");
        assert_eq!(rows.last().unwrap().t, 21.0);
        for (k, r) in rows.iter().enumerate() {
            assert!(
                (r.speed - 0.1).abs() <= 1e-7,
                "speed {} at t={}",
                r.speed,
                r.t
            );
            assert!(((r.vx * r.vx + r.vy * r.vy).sqrt() - r.speed).abs() < 1e-12);
            let p = boundary.point(r.t, r.s);
            assert!(
                (p.x - r.x).abs() < 1e-12 && (p.y - r.y).abs() < 1e-12,
                "off the curve at t={}",
                r.t
            );
            if k > 0 {
                assert!(r.s > rows[k - 1].s, "s must increase");
                // Consecutive positions are ≤ v·dt apart (a chord is shorter than the arc).
                let d = ((r.x - rows[k - 1].x).powi(2) + (r.y - rows[k - 1].y).powi(2)).sqrt();
                assert!(
                    d <= 0.1 * 0.05 + 1e-9 && d > 0.08 * 0.05,
                    "step {d} at t={}",
                    r.t
                );
            }
        }
    }
    // Starts at equal arc length on the initial boundary.
    let arc = ArcLength::new(&boundary, 0.0);
    for (i, rows) in &robots {
        assert!((arc.sigma(rows[0].s) - *i as f64 * arc.length() / 4.0).abs() < 1e-9);
    }
}

#[test]
fn even_spacing_keeps_equal_arc_gaps() {
    let dir = scratch("even");
    let out = dir.join("traj.csv");
    let o = run(
        "tracker",
        &[
            "trajectories",
            "--plan",
            "scenarios/egg_branch_sweep.plan.json",
            "--robots",
            "3",
            "--speed",
            "0.1",
            "--mode",
            "even",
            "--max-speed",
            "0.25",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let boundary = plan("egg_branch_sweep.plan.json").boundary;
    let robots = read_csv(&out);
    let mut speeds_vary = false;
    for (k, lead) in robots[&0].iter().enumerate() {
        let t = lead.t;
        let arc = ArcLength::new(&boundary, t);
        let sigma: Vec<f64> = (0..3)
            .map(|i| arc.sigma(robots[&i][k].s) - arc.sigma(lead.s))
            .collect();
        for (i, sig) in sigma.iter().enumerate() {
            let want = i as f64 * arc.length() / 3.0;
            assert!(
                (sig - want).abs() < 1e-6,
                "t={t} robot {i}: {sig} vs {want}"
            );
        }
        for i in 0..3 {
            assert!(robots[&i][k].speed <= 0.25 + 1e-9, "t={t} robot {i}");
            speeds_vary |= (robots[&i][k].speed - 0.1).abs() > 0.01;
        }
    }
    assert!(speeds_vary);
}

#[test]
fn bad_input_gives_a_clear_error_and_nonzero_exit() {
    let dir = scratch("errors");
    let out = dir.join("x.csv");
    let out = out.to_str().unwrap();
    let egg = "scenarios/egg_branch_sweep.plan.json";

    let o = run(
        "tracker",
        &[
            "trajectories",
            "--plan",
            egg,
            "--robots",
            "4",
            "--speed",
            "0.05",
            "--mode",
            "constant-speed",
            "--out",
            out,
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        err.contains("infeasible") && err.contains("v_min = 0.06"),
        "{err}"
    );

    let broken = dir.join("broken.json");
    let text = std::fs::read_to_string(workspace().join(egg)).unwrap();
    std::fs::write(
        &broken,
        text.replacen("\"qd\": [0.1, 0.05, 0.0]", "\"qd\": [0.1, 0.07, 0.0]", 1),
    )
    .unwrap();
    let o = run(
        "tracker",
        &[
            "trajectories",
            "--plan",
            broken.to_str().unwrap(),
            "--robots",
            "4",
            "--speed",
            "0.1",
            "--out",
            out,
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("knot 1") && err.contains("qd[1]"),
        "{err}"
    );

    std::fs::write(&broken, text.replacen("\"t0\": 4.0,", "\"t0\": 4.0", 1)).unwrap();
    let o = run(
        "tracker",
        &[
            "trajectories",
            "--plan",
            broken.to_str().unwrap(),
            "--robots",
            "4",
            "--speed",
            "0.1",
            "--out",
            out,
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("broken.json:7:") && err.contains("expected"),
        "{err}"
    );

    let o = run(
        "tracker",
        &[
            "trajectories",
            "--plan",
            "no/such/plan.json",
            "--robots",
            "4",
            "--speed",
            "0.1",
            "--out",
            out,
        ],
    );
    assert!(
        !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("no/such/plan.json")
    );

    let o = run(
        "tracker",
        &[
            "trajectories",
            "--plan",
            egg,
            "--robots",
            "0",
            "--speed",
            "0.1",
            "--out",
            out,
        ],
    );
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--robots"));

    let o = run("tracker", &["--help"]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("trajectories"));
}

#[test]
fn output_cut_short_ends_quietly_like_a_unix_tool() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::{Command, Stdio};
    let dir = scratch("sigpipe");
    let out = dir.join("traj.csv");
    let mut child = Command::new(e2e::bin("tracker"))
        .args([
            "trajectories",
            "--plan",
            "scenarios/ellipse_translate_rotate_shrink.plan.json",
            "--robots",
            "4",
            "--speed",
            "0.1",
            "--mode",
            "constant-speed",
            "--out",
            out.to_str().unwrap(),
        ])
        .current_dir(workspace())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the first line, as `| head -0` would.
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(
        o.status.signal(),
        Some(libc::SIGPIPE),
        "{:?}: {err}",
        o.status
    );
    // The file was complete before the summary went to stdout.
    assert_eq!(read_csv(&out).len(), 4);
}
