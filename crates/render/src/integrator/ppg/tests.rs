//! Tests of the `ppg` settings and schedule (the integrator's images are tested against the
//! Mitsuba references in `tests/reference.rs`, its vertex sampling by the χ² tests of
//! `guided/tests.rs`).

use super::{spp_schedule, PpgSettings, SpatialFilter};
use crate::error::Location;
use crate::scene::properties::{Properties, Value};

fn settings(params: &[(&str, Value)]) -> crate::error::Result<PpgSettings> {
    let mut p = Properties::new("ppg", Location::default());
    for (name, v) in params {
        p.set(*name, v.clone(), None).unwrap();
    }
    PpgSettings::from_props(&p)
}

#[test]
fn schedule_doubles_and_gives_the_last_iteration_at_least_half() {
    for total in 1..=300u32 {
        let s = spp_schedule(total);
        assert_eq!(s.iter().sum::<u32>(), total, "total {total}: {s:?}");
        let last = *s.last().unwrap();
        assert!(2 * last >= total, "total {total}: last iteration {last} < half: {s:?}");
        // Every iteration but the last has 2^k passes.
        for (k, &n) in s[..s.len() - 1].iter().enumerate() {
            assert_eq!(n, 1 << k, "total {total}: {s:?}");
        }
        // The last iteration could not have been followed by another full doubling.
        if s.len() > 1 {
            let before: u32 = s[..s.len() - 1].iter().sum();
            let k = s.len() - 1;
            let remaining = total - before;
            assert!(remaining - remaining.min(1 << k) < 2 * remaining.min(1 << k), "total {total}: {s:?}");
        }
    }
    // Hand-checked against the authors' rule (remaining − this < 2·this → take the rest):
    // 16 passes: 1, 2, 4, then 9 left: 9 − 8 < 16 → 9.
    assert_eq!(spp_schedule(16), vec![1, 2, 4, 9]);
    assert_eq!(spp_schedule(1), vec![1]);
    assert_eq!(spp_schedule(3), vec![1, 2]);
    assert_eq!(spp_schedule(4), vec![1, 3]);
}

#[test]
fn split_threshold_follows_the_paper() {
    let s = settings(&[]).unwrap();
    assert_eq!(s.spatial_threshold, 12000.0);
    // c·√(2^k·spp/4): spp_per_pass 4 → c·2^(k/2).
    assert!((s.split_threshold(0) - 12000.0).abs() < 1e-6);
    assert!((s.split_threshold(2) - 24000.0).abs() < 1e-6);
    let one = settings(&[("spp_per_pass", Value::Int(1))]).unwrap();
    assert!((one.split_threshold(2) - 12000.0).abs() < 1e-6);
}

#[test]
fn defaults_and_bad_values() {
    let s = settings(&[]).unwrap();
    assert_eq!(s.directional_threshold, 0.01);
    assert_eq!(s.max_directional_depth, 20);
    assert_eq!(s.bsdf_fraction, 0.5);
    assert_eq!(s.spp_per_pass, 4);
    assert!(s.automatic_combination);
    assert_eq!(s.spatial_filter, SpatialFilter::Nearest);
    for (name, v) in [
        ("spatial_threshold", Value::Float(0.0)),
        ("directional_threshold", Value::Float(1.5)),
        ("bsdf_fraction", Value::Float(0.0)),
        ("spp_per_pass", Value::Int(0)),
        ("bsdf_fraction_loss", Value::String("l2".into())),
        ("spatial_filter", Value::String("gauss".into())),
        ("directional_filter", Value::String("stochastic".into())),
        ("sample_combination", Value::String("inversevar".into())),
        ("max_directional_depth", Value::Int(21)),
    ] {
        let e = settings(&[(name, v)]).expect_err(name);
        assert!(e.to_string().contains(name), "{name}: {e}");
    }
}
