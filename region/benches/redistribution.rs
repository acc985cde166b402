//! Building even spacing's redistribution table (`Redistribution::new`), which every plan in
//! even or open spacing pays once before its search: per shape model over a typical form range.
//! `cargo bench -p region --bench redistribution` prints the median and spread over repeats,
//! and a digest of each table's entries (FNV-1a of their printed values, which round-trip): an
//! optimisation that must not change the tables must not change the digests.

use region::shapes::redistribution::Redistribution;
use region::{Config, ShapeModel};
use std::time::Instant;

const REPEATS: usize = 15;

fn main() {
    let area = std::f64::consts::PI * 0.3 * 0.2;
    let cases: [(&str, ShapeModel, Config, Config); 4] = [
        (
            "ellipse",
            ShapeModel::Ellipse,
            [0.1, 0.1, -5.0, -5.0],
            [0.5, 0.5, 5.0, 5.0],
        ),
        (
            "constant-area ellipse",
            ShapeModel::ConstantAreaEllipse { area },
            [0.12, -5.0, -5.0, 0.0],
            [0.5, 5.0, 5.0, 0.0],
        ),
        (
            "rotated ellipse",
            ShapeModel::RotatedEllipse { area },
            [0.12, -5.0, -5.0, -10.0],
            [0.5, 5.0, 5.0, 10.0],
        ),
        (
            "crooked egg",
            ShapeModel::CrookedEgg { area },
            [-2.5, -5.0, -5.0, -10.0],
            [-1.5, 5.0, 5.0, 10.0],
        ),
    ];
    for (name, model, lower, upper) in cases {
        let mut times: Vec<f64> = (0..REPEATS)
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(Redistribution::new(&model, &lower, &upper));
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        let digest = format!("{:?}", Redistribution::new(&model, &lower, &upper))
            .bytes()
            .fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
                (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
            });
        println!(
            "{name:<22} median {:>6.2} ms (min {:.2}, max {:.2}, {REPEATS} tables), digest {digest:016x}",
            times[REPEATS / 2],
            times[0],
            times[REPEATS - 1]
        );
    }
}
