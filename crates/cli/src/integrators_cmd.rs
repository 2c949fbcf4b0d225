//! `pathguide integrators`: the registry's table, for people (what each integrator is, what it
//! learns, and its options with their defaults) or as JSON.

use clap::Args;
use render::integrator::registry::{Learning, OptionDefault, OptionSpec, REGISTRY};

/// Arguments of `integrators`.
#[derive(Args)]
pub struct IntegratorsArgs {
    /// Only this integrator.
    name: Option<String>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

fn learning(l: Learning) -> &'static str {
    match l {
        Learning::Nothing => "nothing",
        Learning::Cache => "a guiding cache (--save-guiding, --load-guiding)",
        Learning::InRender => "a guide while it renders (no cache file)",
    }
}

pub fn run(a: IntegratorsArgs) -> render::Result<()> {
    let entries: Vec<_> = match &a.name {
        Some(n) => vec![render::integrator::registry::entry(n)?],
        None => REGISTRY.iter().collect(),
    };
    if a.json {
        let list: Vec<serde_json::Value> = entries
            .iter()
            .map(|e| {
                serde_json::json!({
                    "name": e.name,
                    "summary": e.summary,
                    "learns": e.learns(),
                    "cache": e.has_cache(),
                    "inspectable": e.inspectable,
                    "benched_by_default": e.benched_by_default,
                    "options": e.options().map(|o| serde_json::json!({
                        "name": o.name, "default": o.default.to_string(), "doc": o.doc,
                    })).collect::<Vec<_>>(),
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&list).map_err(|e| render::Error::msg(e.to_string()))?);
        return Ok(());
    }
    for (i, e) in entries.iter().enumerate() {
        if i > 0 {
            println!();
        }
        println!("{}: {}", e.name, e.summary);
        println!(
            "  learns: {}{}",
            learning(e.learning),
            if e.inspectable { "; pathguide inspect shows it" } else { "" }
        );
        let head = |o: &OptionSpec| match o.default {
            OptionDefault::Value(v) => format!("{}={v}", o.name),
            OptionDefault::Rule(r) => format!("{} ({r})", o.name),
        };
        let width = e.options().map(|o| head(o).chars().count()).max().unwrap_or(0);
        for o in e.options() {
            println!("  {:<width$}  {}", head(o), o.doc);
        }
    }
    Ok(())
}
