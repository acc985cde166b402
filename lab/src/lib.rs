//! `lab`: the operator's tool — launching and supervising the pipeline (over the simulated lab
//! of the `sim` crate or a real one), recording every channel, and the end-of-run figures,
//! verdict and report.
//!
//! Data flows one way: a run is recorded (`record`, `mcap_file`), analysed as it streams by
//! (`metrics`, `guard`, `followed`, `degradation`, with the `latency` crate), the figures are
//! judged (`verdict`) and reported (`report`); `run` drives it all, nothing downstream is
//! imported upstream, and no message is kept (`series` bounds what the pictures draw). The
//! `view` crate shows the run live and in the recording; `operator` holds the commands on a
//! running pipeline.

// Math over parallel per-robot arrays reads better with one index.
#![allow(clippy::needless_range_loop)]

pub mod awake;
pub mod camera_bench;
pub mod chart;
pub mod degradation;
pub mod followed;
pub mod guard;
pub mod hosts;
pub mod launch;
pub mod mcap_file;
pub mod metrics;
pub mod node;
pub mod operator;
pub mod record;
pub mod report;
pub mod run;
pub mod series;
pub mod timing;
pub mod verdict;
