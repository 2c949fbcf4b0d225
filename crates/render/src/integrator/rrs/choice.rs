//! Whether the learnt roulette and splitting pay, measured at equal time (`rrs_fallback`).
//!
//! EARS chooses its factors from a model of variance and cost in rays; the model does not see
//! what the splitting tracer costs beyond its rays (the cache's lookups and sums, the
//! recursion: 1.4 times the time per ray of the plain loop on cbox), nor how little a split
//! removes where a cell's variance is mostly that of its many pixels. Where it misjudges, the
//! learnt method loses to plain throughput roulette. So, with a time budget, the render
//! measures both once and keeps the better:
//!
//! 1. the learnt method renders until [`PROBE_AFTER`] of its passes have run with learnt
//!    factors; until the choice is made, passes take a twentieth of the time left instead of a
//!    tenth, so that it comes after about a fifth of the budget (before those passes come the
//!    first, one sample per pixel, and for EARS one of throughput roulette that trains the cache);
//! 2. one *probe* pass renders with the plain loop and throughput roulette, half as long as the
//!    pass schedule would make it;
//! 3. each side's efficiency is 1 / (V × t): V the mean squared error of a camera sample
//!    relative to the pixel estimate of the passes before it (relative to √(I² + 0.01), the
//!    largest errors left out, as for EARS's image factor: see [`super`]), t the seconds per
//!    sample per pixel of the pass, the learning between passes included; the last learnt pass
//!    stands for the learnt side;
//! 4. the rest of the budget renders with the more efficient, without learning if that is the
//!    plain loop.
//!
//! Measured over seven scenes with `path`, `product` and `guided` (docs/RESULTS.md, "30 s:
//! EARS measured against throughput roulette within the render", one run each, equal-time
//! speed-up over throughput roulette, trimmed noise-corrected relMSE): without the choice the
//! geometric mean was 1.11 and the worst 0.81× (the boxes); with it 1.11 and 0.91×. It costs
//! where a short probe misjudges throughput roulette: on caustic-glass the probe meets few of
//! the caustic's rare large values and leaves most of those out, so the choice fell back where
//! EARS won (1.09–1.24× without the choice, 0.95–0.99× with it). Tried and dropped: V with
//! every error counted (caustic-glass `path` then kept EARS, 1.12×, but the choice grew
//! noisier: geometric mean 1.07, worst 0.88×, 6 of 21 runs below 0.95× against 3); V as each
//! pixel's own sample variance within the pass over I² + 0.01, the largest 0.1 % left out
//! (relMSE trimmed's measure, free of the pixel estimate's error), which from passes of a few
//! samples per pixel misses the same rare values and fell back on 10 of 15 runs, lamp-room
//! `product` (1.65× with the measure kept) among them.
//!
//! Every pass is unbiased given what came before it, and the choice depends only on earlier
//! passes, so the image stays unbiased. With a sample count instead of a time budget nothing is
//! compared (time is not reproducible), and the same seed still gives the same image.

/// Learnt passes (those whose factors were on) before the probe.
pub const PROBE_AFTER: u32 = 2;

/// What a pass measured: the error of a camera sample and its cost in seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PassMeasure {
    /// Mean squared error of a camera sample relative to the pixel estimate.
    pub error: f64,
    /// Seconds per sample per pixel.
    pub seconds_per_spp: f64,
}

impl PassMeasure {
    /// Error × time: the inverse of the efficiency.
    fn error_time(&self) -> f64 {
        self.error * self.seconds_per_spp
    }
}

/// How the next pass renders.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PassKind {
    /// The splitting tracer with the learnt factors; it learns from its samples.
    Learnt,
    /// The plain loop with throughput roulette, measured against the learnt passes.
    Probe,
    /// The plain loop with throughput roulette, nothing measured or learnt.
    Plain,
}

/// Where the choice stands.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    /// Learnt passes so far (with learnt factors), and the last one's measure.
    Learning { passes: u32, last: Option<PassMeasure> },
    /// The probe runs; the learnt side's measure.
    Probing(PassMeasure),
    /// Decided: learnt (true) or plain.
    Decided(bool),
}

/// The choice between the learnt method and throughput roulette over one render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choice {
    stage: Stage,
}

impl Choice {
    /// A choice that measures (`compare`: a time budget and `rrs_fallback` on) or keeps the
    /// learnt method throughout.
    pub fn new(compare: bool) -> Choice {
        Choice { stage: if compare { Stage::Learning { passes: 0, last: None } } else { Stage::Decided(true) } }
    }

    /// How the next pass renders.
    pub fn next(&self) -> PassKind {
        match self.stage {
            Stage::Learning { .. } | Stage::Decided(true) => PassKind::Learnt,
            Stage::Probing(_) => PassKind::Probe,
            Stage::Decided(false) => PassKind::Plain,
        }
    }

    /// After a learnt pass: its measure (`None` when its factors were not on yet, or nothing
    /// could be measured).
    pub fn learnt_pass(&mut self, measure: Option<PassMeasure>) {
        if let Stage::Learning { passes, last } = &mut self.stage {
            if let Some(m) = measure {
                *passes += 1;
                *last = Some(m);
            }
            if *passes >= PROBE_AFTER {
                if let Some(m) = *last {
                    self.stage = Stage::Probing(m);
                }
            }
        }
    }

    /// After the probe: decide. Returns the decision (true: the learnt method goes on).
    pub fn probe_pass(&mut self, measure: Option<PassMeasure>) -> bool {
        let learnt = match (self.stage, measure) {
            (Stage::Probing(l), Some(p)) => l.error_time() <= p.error_time(),
            _ => true,
        };
        self.stage = Stage::Decided(learnt);
        learnt
    }

    /// [`Choice::probe_pass`] for a render at `spp` samples per pixel after the probe; with
    /// `PATHGUIDE_DEBUG` set, one line says what was measured and decided.
    pub fn decide(&mut self, probe: Option<PassMeasure>, spp: u32) -> bool {
        let learnt = self.probing();
        let keep = self.probe_pass(probe);
        if let (Some(l), Some(p), Some(_)) = (learnt, probe, std::env::var_os("PATHGUIDE_DEBUG")) {
            eprintln!(
                "rrs after {spp} spp: learnt: V {:.3e} × {:.3e} s/spp; throughput probe: V {:.3e} × {:.3e} s/spp; efficiency ratio {:.3}; {}",
                l.error,
                l.seconds_per_spp,
                p.error,
                p.seconds_per_spp,
                p.error_time() / l.error_time(),
                if keep { "the learnt method goes on" } else { "throughput roulette from here on" }
            );
        }
        keep
    }

    /// Whether the choice is still open (its passes are shorter, see the module docs).
    pub fn deciding(&self) -> bool {
        !matches!(self.stage, Stage::Decided(_))
    }

    /// The learnt side's measure while the probe runs.
    fn probing(&self) -> Option<PassMeasure> {
        match self.stage {
            Stage::Probing(m) => Some(m),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(error: f64, seconds_per_spp: f64) -> Option<PassMeasure> {
        Some(PassMeasure { error, seconds_per_spp })
    }

    #[test]
    fn without_a_comparison_the_learnt_method_renders_throughout() {
        let mut c = Choice::new(false);
        assert!(!c.deciding());
        for _ in 0..5 {
            assert_eq!(c.next(), PassKind::Learnt);
            c.learnt_pass(m(1.0, 1.0));
        }
    }

    #[test]
    fn the_probe_follows_the_learnt_passes_and_the_more_efficient_side_wins() {
        // Passes without learnt factors (the first ones) do not count.
        let mut c = Choice::new(true);
        assert!(c.deciding());
        c.learnt_pass(None);
        assert_eq!(c.next(), PassKind::Learnt);
        c.learnt_pass(m(9.0, 1.0));
        assert_eq!(c.next(), PassKind::Learnt);
        c.learnt_pass(m(0.5, 2.0));
        assert_eq!(c.next(), PassKind::Probe);
        assert_eq!(c.probing(), m(0.5, 2.0));
        // Probe: error 0.8 at half the time, 0.4 against the learnt side's 1.0: plain wins.
        let mut plain = c;
        assert!(!plain.probe_pass(m(0.8, 1.0)));
        assert_eq!(plain.next(), PassKind::Plain);
        assert!(!plain.deciding());
        // Error 2.5 at half the time: 1.25 against 1.0, the learnt method goes on.
        assert!(c.probe_pass(m(2.5, 1.0)));
        assert_eq!(c.next(), PassKind::Learnt);
        c.learnt_pass(m(100.0, 100.0));
        assert_eq!(c.next(), PassKind::Learnt);
    }

    #[test]
    fn a_probe_that_measured_nothing_keeps_the_learnt_method() {
        let mut c = Choice::new(true);
        c.learnt_pass(m(1.0, 1.0));
        c.learnt_pass(m(1.0, 1.0));
        assert!(c.probe_pass(None));
        assert_eq!(c.next(), PassKind::Learnt);
    }
}
