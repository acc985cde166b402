//! The run's analysis as it goes: every batch the recorder takes is held back a while (so that
//! the plan headers deciding how its messages are judged have come; see `record::Delay`), then
//! fed to the figures, the degradations' tally and the checks' tally. Nothing here keeps the
//! messages: `lab`'s memory stays flat however long the patrol.

use crate::degradation;
use crate::metrics::{Figures, Metrics};
use crate::record::{Batch, Delay, Recording};
use crate::verdict::{Tally, Watch};
use latency::Analysis as Latency;
use planner::scenario::Scenario;
use std::time::Duration;

/// How much longer than a loss's lead a batch is held (s): the planner declares a loss at the
/// loss timeout and announces its re-spacing window within a few hundred milliseconds.
const HOLD_MARGIN_S: f64 = 5.0;

/// The analysis of a run in progress.
pub(super) struct Analysis {
    delay: Delay,
    figures: Figures,
    losses: degradation::Tally,
    tally: Tally,
}

/// A finished analysis, for the verdict and the report.
pub(super) struct Analysed {
    pub metrics: Metrics,
    pub latency: Latency,
    pub tally: Tally,
    pub losses: degradation::Tally,
}

impl Analysis {
    /// The analysis of a run of `sc` watched by `watch`.
    pub fn new(sc: &Scenario, watch: &Watch) -> Analysis {
        let (tally, losses) = watch.tallies(sc);
        Analysis {
            delay: Delay::new(Duration::from_secs_f64(
                watch.loss_lead_s().max(0.0) + HOLD_MARGIN_S,
            )),
            figures: Figures::new(sc),
            losses,
            tally,
        }
    }

    /// A batch just taken; analyses the ones held long enough.
    pub fn push(&mut self, batch: Batch, rec: &Recording) {
        self.delay.push(batch);
        while let Some(b) = self.delay.due() {
            self.feed(&b, rec);
        }
    }

    fn feed(&mut self, b: &Batch, rec: &Recording) {
        for f in &b.frames {
            let s = self.figures.frame(f, rec);
            let running = self.figures.running();
            if let Some((h, boundary)) = running {
                self.losses.sample(&s, rec, h, boundary);
            }
            self.tally.frame(f, &s, rec, running, &self.losses);
        }
        for c in &b.commands {
            self.figures.command(c);
        }
        for l in &b.links {
            self.figures.link(l);
            self.tally.link(l, self.figures.running());
        }
    }

    /// Analyses what is still held, supervision having stopped at `stop_ns`; `phase` and
    /// `ending` say how the run ended.
    pub fn finish(mut self, rec: &Recording, stop_ns: u64, phase: &str, ending: &str) -> Analysed {
        self.tally.stopped(stop_ns);
        let rest: Vec<Batch> = self.delay.rest().collect();
        for b in &rest {
            self.feed(b, rec);
        }
        let (metrics, latency) = self.figures.finish(rec, phase, ending);
        Analysed {
            metrics,
            latency,
            tally: self.tally,
            losses: self.losses,
        }
    }
}
