//! `pathguide`: render Mitsuba 3 scenes with path guiding, and compare images.

mod bench;
mod compare;
mod inspect;
mod integrators_cmd;
mod render_cmd;
mod report;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// A fast CPU path-guiding renderer for Mitsuba 3 scenes.
#[derive(Parser)]
#[command(name = "pathguide", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene to OUT.exr (float32 linear RGB) and a tone-mapped OUT.png.
    Render(Box<render_cmd::RenderArgs>),
    /// Render scenes with several integrators at equal time or samples; write results.json and an
    /// HTML report (images, error maps, convergence plots, tables).
    Bench(Box<bench::BenchArgs>),
    /// Show what a guided integrator learnt at one pixel: pictures of the learnt incident light,
    /// the BSDF mixture, their product and the brute-force truth, and of the spatial cache.
    Inspect(Box<inspect::InspectArgs>),
    /// Compare an image with a reference: relMSE, trimmed relMSE (noise-corrected too, with the
    /// reference's halves), MSE, MAPE, mean ratios.
    Compare(compare::CompareArgs),
    /// Turn a bench directory's results.json into DIR/index.html (images, relMSE maps, plots,
    /// tables) and, with --markdown, a Markdown report.
    Report(report::ReportArgs),
    /// List the integrators: what each is, what it learns, and its options (`--opt key=value`)
    /// with their defaults.
    Integrators(integrators_cmd::IntegratorsArgs),
}

/// Output piped into a reader that stops early (`pathguide compare A B | head -1`) ends the
/// process quietly, as it does for other Unix tools, instead of failing the next `println!`.
#[cfg(unix)]
fn default_sigpipe() {
    // SAFETY: restoring the default disposition of SIGPIPE has no preconditions; no handler of
    // ours is installed.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    #[cfg(unix)]
    default_sigpipe();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // Help and version go to stdout with status 0; usage errors are one line.
            if !e.use_stderr() {
                let _ = e.print();
                return ExitCode::SUCCESS;
            }
            let msg = e.to_string();
            let first = msg.lines().next().unwrap_or("invalid arguments").trim_start_matches("error: ");
            eprintln!("pathguide: {first} (see pathguide --help)");
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Render(a) => render_cmd::run(*a),
        Command::Compare(a) => compare::run(a),
        Command::Bench(a) => bench::run(*a),
        Command::Report(a) => report::run(a),
        Command::Inspect(a) => inspect::run(*a),
        Command::Integrators(a) => integrators_cmd::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pathguide: {e}");
            ExitCode::FAILURE
        }
    }
}
