//! The integrators, one entry each: name, what it learns, how it is cached and inspected, and
//! its options with their defaults.
//!
//! Every front end reads this table instead of listing names: `Integrator::new`, the CLI's
//! `render`, `bench`, `inspect` and `integrators`, the report's baseline, and the Python module
//! (`pathguide.INTEGRATORS`, `pathguide.integrators()`). The messages that refuse an integrator
//! for a task ("needs an integrator with a guiding cache …") are made here from the same table.
//!
//! The option tables sit beside the settings they document (`path::OPTIONS`,
//! `guided::TRAINED_OPTIONS` …). Each settings type still reads its parameters with its own
//! defaults; the tests below hold the two together: every option a settings type reads is in
//! its entry, every option in the entry is read, and setting an option to its listed default
//! builds the same integrator as leaving it out.
//!
//! Adding an integrator: see docs/ARCHITECTURE.md ("Adding an integrator").

use crate::error::{Error, Result};
use crate::scene::properties::Properties;

use super::guided::{self, GuideKind, GuidedSettings};
use super::path::{self, PathSettings};
use super::ppg::{self, PpgSettings};
use super::rrs;
use super::Integrator;

/// One integrator parameter (an `<integrator>` property or `--opt key=value`).
#[derive(Clone, Copy, Debug)]
pub struct OptionSpec {
    /// The parameter's name.
    pub name: &'static str,
    /// Its default.
    pub default: OptionDefault,
    /// What it means, in one line.
    pub doc: &'static str,
}

/// The default of an option.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OptionDefault {
    /// A value, written as `--opt` takes it.
    Value(&'static str),
    /// A rule that depends on other options, in words (e.g. "`record_size`").
    Rule(&'static str),
}

impl std::fmt::Display for OptionDefault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            OptionDefault::Value(v) | OptionDefault::Rule(v) => f.write_str(v),
        }
    }
}

/// What an integrator learns, and whether that can be saved and loaded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Learning {
    /// Nothing: a plain estimator (the baseline of every comparison).
    Nothing,
    /// A guiding cache, written by `--save-guiding` and read by `--load-guiding`.
    Cache,
    /// A guide learnt during the render, with no file format.
    InRender,
}

/// One integrator of the registry.
#[derive(Clone, Copy, Debug)]
pub struct IntegratorEntry {
    /// The name `--integrator` and `<integrator type="...">` use.
    pub name: &'static str,
    /// What it is, in one line.
    pub summary: &'static str,
    /// What it learns.
    pub learning: Learning,
    /// `pathguide inspect` can show what it learnt.
    pub inspectable: bool,
    /// Rendered by `pathguide bench` when `--integrators` is not given.
    pub benched_by_default: bool,
    /// Its options, in groups (those it shares with `path` first).
    pub option_groups: &'static [&'static [OptionSpec]],
    build: fn(&Properties) -> Result<Integrator>,
}

/// The integrator every comparison is made against (`bench`'s speed-ups, the report's ratios).
pub const BASELINE: &str = "path";

/// The option groups of `vorba` and `product`, the photon-trained guides.
const TRAINED_GUIDE_OPTIONS: &[&[OptionSpec]] =
    &[path::OPTIONS, rrs::METHOD_OPTION, rrs::OPTIONS, guided::SHARED_OPTIONS, guided::TRAINED_OPTIONS];

/// Every integrator, in the order front ends list them.
pub const REGISTRY: &[IntegratorEntry] = &[
    IntegratorEntry {
        name: "path",
        summary: "unidirectional path tracing with next-event estimation and MIS, as Mitsuba 3's `path`",
        learning: Learning::Nothing,
        inspectable: false,
        benched_by_default: true,
        option_groups: &[path::OPTIONS, rrs::METHOD_OPTION, rrs::OPTIONS],
        build: |p| Ok(Integrator::Path(PathSettings::from_props(p)?.with_rrs(p, "throughput")?)),
    },
    IntegratorEntry {
        name: "vorba",
        summary: "Vorba et al. 2014: learnt radiance mixtures, trained by photon and importon passes",
        learning: Learning::Cache,
        inspectable: true,
        benched_by_default: true,
        option_groups: TRAINED_GUIDE_OPTIONS,
        build: |p| Ok(Integrator::Guided(GuidedSettings::from_props(GuideKind::Vorba, p)?)),
    },
    IntegratorEntry {
        name: "product",
        summary: "Herholz et al. 2016: the product of vorba's radiance mixtures with the BSDF's lobe mixtures",
        learning: Learning::Cache,
        inspectable: true,
        benched_by_default: true,
        option_groups: TRAINED_GUIDE_OPTIONS,
        build: |p| Ok(Integrator::Guided(GuidedSettings::from_props(GuideKind::Product, p)?)),
    },
    IntegratorEntry {
        name: "guided",
        summary: "pathguide's product guider, learnt from the camera paths while it renders",
        learning: Learning::Cache,
        inspectable: true,
        benched_by_default: false,
        option_groups: &[
            path::OPTIONS,
            rrs::GUIDED_METHOD_OPTION,
            rrs::OPTIONS,
            guided::SHARED_OPTIONS,
            guided::ONLINE_OPTIONS,
        ],
        build: |p| Ok(Integrator::Guided(GuidedSettings::from_props(GuideKind::Guided, p)?)),
    },
    IntegratorEntry {
        name: "ppg",
        summary:
            "Practical Path Guiding (Müller et al. 2017): an SD-tree learnt in iterations that double their samples",
        learning: Learning::InRender,
        inspectable: true,
        benched_by_default: true,
        option_groups: &[path::OPTIONS, ppg::OPTIONS],
        build: |p| Ok(Integrator::Ppg(PpgSettings::from_props(p)?)),
    },
];

impl IntegratorEntry {
    /// Its options, the shared ones first.
    pub fn options(&self) -> impl Iterator<Item = &'static OptionSpec> {
        self.option_groups.iter().flat_map(|g| g.iter())
    }

    /// The option `name`, if it has one.
    pub fn option(&self, name: &str) -> Option<&'static OptionSpec> {
        self.options().find(|o| o.name == name)
    }

    /// It learns something (a cache or an in-render guide).
    pub fn learns(&self) -> bool {
        self.learning != Learning::Nothing
    }

    /// It has a guiding cache that can be saved and loaded.
    pub fn has_cache(&self) -> bool {
        self.learning == Learning::Cache
    }

    /// Build the integrator from its (already merged) properties.
    pub(super) fn build(&self, props: &Properties) -> Result<Integrator> {
        (self.build)(props)
    }

    /// Ok if it has a guiding cache, else the error `"{task} need(s) …, not '{name}'"`.
    pub fn require_cache(&self, task: &str) -> Result<()> {
        require(self, task, "an integrator with a guiding cache", IntegratorEntry::has_cache)
    }

    /// Ok if `pathguide inspect` can show what it learnt, else an error naming those that can.
    pub fn require_inspectable(&self, task: &str) -> Result<()> {
        require(self, task, "an integrator that learns", |e| e.inspectable)
    }
}

fn require(entry: &IntegratorEntry, task: &str, what: &str, ok: fn(&IntegratorEntry) -> bool) -> Result<()> {
    if ok(entry) {
        return Ok(());
    }
    Err(Error::msg(format!("{task} {what} ({}), not '{}'", names_where(ok), entry.name)))
}

/// The entry of `name`, or an error listing the names there are.
pub fn entry(name: &str) -> Result<&'static IntegratorEntry> {
    REGISTRY
        .iter()
        .find(|e| e.name == name)
        .ok_or_else(|| Error::msg(format!("unknown integrator '{name}' (available: {})", names().join(", "))))
}

/// Every integrator's name.
pub fn names() -> Vec<&'static str> {
    REGISTRY.iter().map(|e| e.name).collect()
}

/// The names of the integrators for which `ok` holds, as a list in words ("a, b or c").
pub fn names_where(ok: fn(&IntegratorEntry) -> bool) -> String {
    let names: Vec<&str> = REGISTRY.iter().filter(|e| ok(e)).map(|e| e.name).collect();
    match names.split_last() {
        None => String::new(),
        Some((last, [])) => last.to_string(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

/// The integrators `pathguide bench` renders when none are named.
pub fn benched_by_default() -> Vec<&'static str> {
    REGISTRY.iter().filter(|e| e.benched_by_default).map(|e| e.name).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::properties::asked_names;

    fn build(name: &str, options: &[(&str, &str)]) -> Result<Integrator> {
        let opts = options.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Integrator::new(name, None, &opts)
    }

    #[test]
    fn names_are_unique_and_the_baseline_learns_nothing() {
        let mut names = names();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), REGISTRY.len());
        assert_eq!(entry(BASELINE).unwrap().learning, Learning::Nothing);
        for e in REGISTRY {
            let mut options: Vec<&str> = e.options().map(|o| o.name).collect();
            options.sort();
            let n = options.len();
            options.dedup();
            assert_eq!(options.len(), n, "{}: an option listed twice", e.name);
        }
    }

    #[test]
    fn every_option_read_is_listed_and_every_listed_option_is_read() {
        for e in REGISTRY {
            // What the settings ask for when nothing is given.
            asked_names().clear();
            build(e.name, &[]).unwrap();
            let asked = std::mem::take(&mut *asked_names());
            for name in &asked {
                assert!(e.option(name).is_some(), "{} reads '{name}', which its registry entry does not list", e.name);
            }
            // Every listed option, given (at its default where that is a value), is used:
            // `Integrator::new` refuses unused parameters.
            let given: Vec<(&str, &str)> = e
                .options()
                .map(|o| match o.default {
                    OptionDefault::Value(v) => (o.name, v),
                    OptionDefault::Rule(_) => (o.name, sample_value(e, o.name)),
                })
                .collect();
            build(e.name, &given).unwrap_or_else(|err| panic!("{}: {err}", e.name));
        }
    }

    /// A valid value for an option whose default is a rule.
    fn sample_value(e: &IntegratorEntry, name: &str) -> &'static str {
        match name {
            "passes" | "photons" | "importons" => "1000",
            "importance_record_size" => "0.05",
            "rrs_depth" => "3",
            other => panic!("{}: give the test a value for '{other}'", e.name),
        }
    }

    #[test]
    fn listed_defaults_are_the_defaults() {
        for e in REGISTRY {
            let default = format!("{:?}", build(e.name, &[]).unwrap());
            for o in e.options() {
                if let OptionDefault::Value(v) = o.default {
                    let set = format!("{:?}", build(e.name, &[(o.name, v)]).unwrap());
                    assert_eq!(set, default, "{}: {}={v} is not its default", e.name, o.name);
                }
            }
        }
    }

    #[test]
    fn a_listed_default_that_is_wrong_is_caught() {
        // The check above can fail: a value other than the default changes the settings.
        let default = format!("{:?}", build("vorba", &[]).unwrap());
        assert_ne!(format!("{:?}", build("vorba", &[("components", "7")]).unwrap()), default);
        let default = format!("{:?}", build("ppg", &[]).unwrap());
        assert_ne!(format!("{:?}", build("ppg", &[("spatial_filter", "box")]).unwrap()), default);
    }

    #[test]
    fn refusals_come_from_the_table() {
        let err = entry("nope").unwrap_err().to_string();
        assert!(err.contains("unknown integrator 'nope' (available: path, vorba, product, guided, ppg)"), "{err}");
        let err = entry("ppg").unwrap().require_cache("--save-guiding needs").unwrap_err().to_string();
        assert_eq!(
            err,
            "--save-guiding needs an integrator with a guiding cache (vorba, product or guided), not 'ppg'"
        );
        let err = entry("path").unwrap().require_inspectable("inspect needs").unwrap_err().to_string();
        assert!(err.ends_with("(vorba, product, guided or ppg), not 'path'"), "{err}");
        assert!(entry("guided").unwrap().require_cache("x").is_ok());
        assert_eq!(benched_by_default(), ["path", "vorba", "product", "ppg"]);
    }
}
