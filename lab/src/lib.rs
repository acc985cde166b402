//! `lab`: the operator's tool — the simulated arena, launching and supervising the pipeline,
//! recording every channel and the end-of-run report.

// Math over parallel per-robot arrays reads better with one index.
#![allow(clippy::needless_range_loop)]

pub mod arena;
pub mod awake;
pub mod camera_bench;
pub mod chart;
pub mod degradation;
pub mod followed;
pub mod guard;
pub mod latency;
pub mod launch;
pub mod mcap_file;
pub mod palette;
pub mod record;
pub mod report;
pub mod run;
pub mod signals;
pub mod timing;
pub mod verdict;
pub mod view;
