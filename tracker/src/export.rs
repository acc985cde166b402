//! Desired trajectories as CSV (`tracker trajectories`), one row per robot per time step.
//!
//! Columns: `t,robot,x,y,s,vx,vy,speed` — time (s, plan clock), robot index, desired position
//! (m), curve parameter s unwrapped (increases by 1 per lap), desired velocity (m/s) and its norm.

use crate::desired::Desired;
use std::io::Write;

/// The CSV header line.
pub const HEADER: &str = "t,robot,x,y,s,vx,vy,speed";

/// The most rows `tracker trajectories` writes: 10 million rows are about 1 GB of CSV (each row
/// is about 100 bytes), more than any plot or analysis of a plan needs; a finer `--dt` than
/// that allows is almost always a typo (`1e-9` for `1e-1`) that would fill the disk.
pub const MAX_ROWS: u64 = 10_000_000;

/// The rows [`write_csv`] writes for `robots` robots, as a float so that absurd inputs do
/// not overflow.
pub fn row_count(t_from: f64, t_to: f64, dt: f64, robots: usize) -> f64 {
    (((t_to - t_from) / dt - 1e-9).ceil().max(0.0) + 1.0) * robots as f64
}

/// Writes samples every `dt` seconds over [t_from, t_to] (t_to included); returns the row count.
pub fn write_csv(
    out: &mut impl Write,
    fleet: &[Desired],
    t_from: f64,
    t_to: f64,
    dt: f64,
) -> std::io::Result<usize> {
    writeln!(out, "{HEADER}")?;
    let steps = ((t_to - t_from) / dt - 1e-9).ceil().max(0.0) as usize;
    let mut rows = 0;
    for k in 0..=steps {
        let t = (t_from + k as f64 * dt).min(t_to);
        for (robot, traj) in fleet.iter().enumerate() {
            let smp = traj.sample(t);
            let (p, v) = (smp.position, smp.velocity);
            writeln!(
                out,
                "{t},{robot},{},{},{},{},{},{}",
                p.x,
                p.y,
                smp.s,
                v.x,
                v.y,
                v.norm()
            )?;
            rows += 1;
        }
    }
    Ok(rows)
}
