//! Whether the learnt roulette and splitting pay, measured at equal time (`rrs_fallback`).
//!
//! EARS chooses its factors from a model of variance and cost in rays; the model does not see
//! what the splitting tracer costs beyond its rays (the cache's lookups and sums, the
//! recursion: 1.4 times the time per ray of the plain loop on cbox), nor how little a split
//! removes where a cell's variance is mostly that of its many pixels. Where it misjudges, the
//! learnt method loses to plain throughput roulette. So, with a time budget, the render
//! measures both once and keeps the better:
//!
//! 1. the learnt method renders until its passes with learnt factors reach the schedule's
//!    count: for the generic render loop ([`LONG_PASSES`]) [`PROBE_AFTER`] passes; until the
//!    choice is made, its passes take a twentieth of the time left instead of a tenth, so that
//!    it comes after about a fifth of the budget (before those passes come the first, one
//!    sample per pixel, and for EARS one of throughput roulette that trains the cache). For
//!    `guided` ([`SHORT_PASSES`]), whose passes are short (about 2¹⁸ camera paths), also
//!    [`PROBE_AFTER_SPP`] samples per pixel: while its cache is young, EARS splits far more
//!    than it will (cbox-glossy: 4 to 6 paths per camera sample over its first learnt passes,
//!    about 2 from the fifth on), and after two passes of 4 spp it measured 0.68–0.78 of
//!    throughput roulette's efficiency on cbox-glossy where, kept, it rendered 1.12× better
//!    over the whole budget;
//! 2. *probe* passes render with the plain loop and throughput roulette: the generic loop one,
//!    half as long as the pass schedule would make it; `guided` three, each as long as its
//!    passes, with one learnt pass after each but the last, so that both sides are measured
//!    against pixel estimates of about the same age (one pass's V on rings ranged from 3.2 to
//!    15.9 over consecutive learnt passes);
//! 3. each pass's efficiency is 1 / (V × t): V the mean squared error of a camera sample
//!    relative to the pixel estimate of the passes before it (relative to √(I² + 0.01), the
//!    largest errors left out, as for EARS's image factor: see [`super`]), t the seconds per
//!    sample per pixel of the pass, the learning between passes included; each side is its
//!    median pass: the learnt side's passes are the last one before the first probe and those
//!    between probes (with one probe: the last learnt pass against the probe);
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

/// Samples per pixel the learnt passes (with factors on) render before the probe.
pub const PROBE_AFTER_SPP: u32 = 20;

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

/// When the choice measures, and how many probes it takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    /// Learnt passes with factors on before the first probe.
    pub after_passes: u32,
    /// Samples per pixel those passes render before the first probe.
    pub after_spp: u32,
    /// Probes, each followed but the last by one learnt pass (at most [`MAX_PROBES`]).
    pub probes: u32,
}

/// The generic render loop's schedule (passes of a twentieth of the time left): two learnt
/// passes, then one probe.
pub const LONG_PASSES: Schedule = Schedule { after_passes: PROBE_AFTER, after_spp: 0, probes: 1 };

/// `guided`'s schedule (passes of about 2¹⁸ camera paths): [`PROBE_AFTER_SPP`] learnt samples
/// per pixel, then three probes between learnt passes, the medians compared.
pub const SHORT_PASSES: Schedule = Schedule { after_passes: PROBE_AFTER, after_spp: PROBE_AFTER_SPP, probes: 3 };

/// The most probes a schedule takes.
pub const MAX_PROBES: usize = 3;

/// Up to [`MAX_PROBES`] pass measures.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Measures {
    n: usize,
    m: [PassMeasure; MAX_PROBES],
}

impl Measures {
    fn of(first: PassMeasure) -> Measures {
        Measures { n: 1, m: [first; MAX_PROBES] }
    }

    fn none() -> Measures {
        Measures { n: 0, m: [PassMeasure { error: 0.0, seconds_per_spp: 0.0 }; MAX_PROBES] }
    }

    fn push(&mut self, m: PassMeasure) {
        if self.n < MAX_PROBES {
            self.m[self.n] = m;
            self.n += 1;
        }
    }

    /// The measure of median error × time (of two, the smaller; none when empty).
    fn median(&self) -> Option<PassMeasure> {
        let mut m = self.m;
        let m = &mut m[..self.n];
        m.sort_by(|a, b| a.error_time().total_cmp(&b.error_time()));
        m.get(self.n.saturating_sub(1) / 2).copied()
    }
}

/// Where the choice stands.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Stage {
    /// Learnt passes and their samples per pixel so far (with learnt factors), and the last
    /// one's measure.
    Learning { passes: u32, spp: u32, last: Option<PassMeasure> },
    /// Probes and learnt passes alternate: the learnt side's measures (the pass before the first
    /// probe and those between probes) and the probes'.
    Probing { learnt: Measures, probes: Measures },
    /// Decided: learnt (true) or plain.
    Decided(bool),
}

/// The choice between the learnt method and throughput roulette over one render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choice {
    stage: Stage,
    schedule: Schedule,
}

impl Choice {
    /// A choice that measures (`compare`: a time budget and `rrs_fallback` on) on `schedule`,
    /// or keeps the learnt method throughout.
    pub fn new(compare: bool, schedule: Schedule) -> Choice {
        let stage = if compare { Stage::Learning { passes: 0, spp: 0, last: None } } else { Stage::Decided(true) };
        let probes = schedule.probes.clamp(1, MAX_PROBES as u32);
        Choice { stage, schedule: Schedule { probes, ..schedule } }
    }

    /// How the next pass renders.
    pub fn next(&self) -> PassKind {
        match self.stage {
            Stage::Learning { .. } | Stage::Decided(true) => PassKind::Learnt,
            Stage::Probing { learnt, probes } if probes.n < learnt.n => PassKind::Probe,
            Stage::Probing { .. } => PassKind::Learnt,
            Stage::Decided(false) => PassKind::Plain,
        }
    }

    /// After a learnt pass of `pass_spp` samples per pixel: its measure (`None` when its
    /// factors were not on yet, or nothing could be measured).
    pub fn learnt_pass(&mut self, measure: Option<PassMeasure>, pass_spp: u32) {
        match &mut self.stage {
            Stage::Learning { passes, spp, last } => {
                if let Some(m) = measure {
                    *passes += 1;
                    *spp += pass_spp;
                    *last = Some(m);
                }
                if *passes >= self.schedule.after_passes && *spp >= self.schedule.after_spp {
                    if let Some(m) = *last {
                        self.stage = Stage::Probing { learnt: Measures::of(m), probes: Measures::none() };
                    }
                }
            }
            Stage::Probing { learnt, .. } => {
                if let Some(m) = measure {
                    learnt.push(m);
                }
            }
            Stage::Decided(_) => {}
        }
    }

    /// After a probe: its measure. Once the schedule's probes have run, decide: the side of
    /// smaller median error × time renders on (a probe that measured nothing keeps the learnt
    /// method). Returns whether the learnt method goes on.
    pub fn probe_pass(&mut self, measure: Option<PassMeasure>) -> bool {
        self.record_probe(measure);
        self.next() != PassKind::Plain
    }

    /// [`Choice::probe_pass`]'s work: records the probe, decides after the schedule's last one,
    /// and returns both sides' medians with the probes so far (none when nothing was measured).
    fn record_probe(&mut self, measure: Option<PassMeasure>) -> Option<((PassMeasure, PassMeasure), usize)> {
        let Stage::Probing { learnt, probes } = &mut self.stage else { return None };
        let Some(p) = measure else {
            self.stage = Stage::Decided(true);
            return None;
        };
        probes.push(p);
        let (medians, n) = (learnt.median().zip(probes.median()), probes.n);
        if n as u32 >= self.schedule.probes {
            self.stage = Stage::Decided(medians.is_none_or(|(l, p)| l.error_time() <= p.error_time()));
        }
        medians.map(|m| (m, n))
    }

    /// [`Choice::probe_pass`] for a render at `spp` samples per pixel after the probe; with
    /// `PATHGUIDE_DEBUG` set, one line says what was measured and, after the last probe, decided.
    pub fn decide(&mut self, probe: Option<PassMeasure>, spp: u32) -> bool {
        let medians = self.record_probe(probe);
        let keep = self.next() != PassKind::Plain;
        if let (Some(((l, p), n)), Some(_)) = (medians, std::env::var_os("PATHGUIDE_DEBUG")) {
            eprintln!(
                "rrs after {spp} spp, probe {n} of {}: learnt: V {:.3e} × {:.3e} s/spp; throughput probe: V {:.3e} × {:.3e} s/spp (medians); efficiency ratio {:.3}; {}",
                self.schedule.probes,
                l.error,
                l.seconds_per_spp,
                p.error,
                p.seconds_per_spp,
                p.error_time() / l.error_time(),
                match self.stage {
                    Stage::Decided(true) => "the learnt method goes on",
                    Stage::Decided(false) => "throughput roulette from here on",
                    _ => "measuring",
                }
            );
        }
        keep
    }

    /// Whether the choice is still open (its passes are shorter, see the module docs).
    pub fn deciding(&self) -> bool {
        !matches!(self.stage, Stage::Decided(_))
    }

    /// The learnt side's measure (its median) while the probes run.
    #[cfg(test)]
    fn probing(&self) -> Option<PassMeasure> {
        match self.stage {
            Stage::Probing { learnt, .. } => learnt.median(),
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
        let mut c = Choice::new(false, LONG_PASSES);
        assert!(!c.deciding());
        for _ in 0..5 {
            assert_eq!(c.next(), PassKind::Learnt);
            c.learnt_pass(m(1.0, 1.0), PROBE_AFTER_SPP);
        }
    }

    #[test]
    fn the_probe_follows_the_learnt_passes_and_the_more_efficient_side_wins() {
        // Passes without learnt factors (the first ones) do not count.
        let mut c = Choice::new(true, LONG_PASSES);
        assert!(c.deciding());
        c.learnt_pass(None, PROBE_AFTER_SPP);
        assert_eq!(c.next(), PassKind::Learnt);
        c.learnt_pass(m(9.0, 1.0), PROBE_AFTER_SPP);
        assert_eq!(c.next(), PassKind::Learnt);
        c.learnt_pass(m(0.5, 2.0), PROBE_AFTER_SPP);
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
        c.learnt_pass(m(100.0, 100.0), 1);
        assert_eq!(c.next(), PassKind::Learnt);
    }

    #[test]
    fn a_probe_that_measured_nothing_keeps_the_learnt_method() {
        let mut c = Choice::new(true, LONG_PASSES);
        c.learnt_pass(m(1.0, 1.0), PROBE_AFTER_SPP);
        c.learnt_pass(m(1.0, 1.0), PROBE_AFTER_SPP);
        assert!(c.probe_pass(None));
        assert_eq!(c.next(), PassKind::Learnt);
    }

    #[test]
    fn short_passes_run_until_the_learnt_samples_per_pixel_are_enough() {
        // Passes of 4 spp (`guided`'s): two passes are not enough, the fifth reaches 20 spp.
        let mut c = Choice::new(true, SHORT_PASSES);
        let passes = PROBE_AFTER_SPP.div_ceil(4);
        assert!(passes > PROBE_AFTER);
        for i in 1..=passes {
            assert_eq!(c.next(), PassKind::Learnt, "pass {i}");
            c.learnt_pass(m(1.0, i as f64), 4);
        }
        assert_eq!(c.next(), PassKind::Probe);
        // The last pass stands for the learnt side until more are measured.
        assert_eq!(c.probing(), m(1.0, passes as f64));
    }

    #[test]
    fn probes_alternate_with_learnt_passes_and_the_medians_decide() {
        let probing = || {
            let mut c = Choice::new(true, SHORT_PASSES);
            c.learnt_pass(m(1.0, 1.0), PROBE_AFTER_SPP);
            c.learnt_pass(m(1.0, 1.0), PROBE_AFTER_SPP);
            c
        };
        // Learnt error × time 1, 1.2, 0.9 (median 1); probes 0.8, 5 (an outlier), 1.1 (median
        // 1.1): the learnt method goes on, where the mean of the probes (2.3) or the last
        // learnt pass against the first probe (0.9 against 0.8) would say the same or the
        // opposite by chance.
        let mut c = probing();
        for (learnt, probe) in [(None, 0.8), (Some(1.2), 5.0), (Some(0.9), 1.1)] {
            if let Some(l) = learnt {
                assert_eq!(c.next(), PassKind::Learnt);
                c.learnt_pass(m(l, 1.0), 4);
            }
            assert_eq!(c.next(), PassKind::Probe);
            assert!(c.deciding());
            assert!(c.probe_pass(m(probe, 1.0)));
        }
        assert!(!c.deciding());
        assert_eq!(c.next(), PassKind::Learnt);
        // Probes 0.5, 0.7, 3 (median 0.7) against the same learnt passes: plain wins.
        let mut c = probing();
        for (learnt, probe) in [(None, 0.5), (Some(1.2), 3.0), (Some(0.9), 0.7)] {
            if let Some(l) = learnt {
                c.learnt_pass(m(l, 1.0), 4);
            }
            c.probe_pass(m(probe, 1.0));
        }
        assert_eq!(c.next(), PassKind::Plain);
        // A learnt pass that measured nothing leaves the next pass learnt.
        let mut c = probing();
        c.probe_pass(m(1.0, 1.0));
        c.learnt_pass(None, 4);
        assert_eq!(c.next(), PassKind::Learnt);
        c.learnt_pass(m(1.0, 1.0), 4);
        assert_eq!(c.next(), PassKind::Probe);
    }
}
