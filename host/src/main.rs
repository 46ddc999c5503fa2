//! `orbpose`: the command-line tool of orbpose.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use orbpose_host::conformance;

/// On-board pose estimation of non-cooperative spacecraft: host tools.
#[derive(Debug, Parser)]
#[command(name = "orbpose", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run every case file (*.json) in DIR through the core's int8 kernels.
    ///
    /// Prints one line per case, then `N passed, M failed`; exits 1 if any
    /// case failed or has a family this build does not know.
    Conformance {
        /// Folder of case files in the shared conformance format.
        dir: PathBuf,
    },
    /// Render BVPE-synth pairs (visible PNG, 14-bit IR PNG, labels, manifest).
    ///
    /// The same seed, split and condition give byte-identical files on any
    /// machine; prints the pairs per second when done.
    Render(orbpose_host::render::cli::RenderArgs),
    /// Quantise a network to an int8 weights blob (and a manifest beside
    /// it): a trained checkpoint calibrated on rendered pairs, or seeded
    /// weights (the parity stand-in).
    Quantize(orbpose_host::commands::quantize::QuantizeArgs),
    /// Train a VIPE network on a rendered folder (stage fusion, then pose).
    ///
    /// Checkpoints after every epoch; `--resume` continues a stopped run.
    Train(orbpose_host::commands::train::TrainArgs),
    /// Average checkpoints of one network (the last epochs of a run, kept
    /// by `train --keep-epochs`) into one.
    Average(orbpose_host::commands::train::AverageArgs),
    /// Re-centre a trained pose network's XY and Z heads on training
    /// pairs: each bias moved by the head's mean error (after `average`,
    /// before `quantize`).
    RefitHeads(orbpose_host::commands::train::RefitHeadsArgs),
    /// The main job: the shipped int8 weights on the shipped sample pairs,
    /// estimated pose beside the truth.
    Demo(orbpose_host::commands::eval::DemoArgs),
    /// Evaluate the int8 pipeline on a rendered folder (E_pos, E_ori, ESA
    /// score, per-axis errors, fusion metrics).
    Eval(orbpose_host::commands::eval::EvalArgs),
    /// Evaluate the implicit-pose network on a folder rendered with
    /// `--ground-truth`: ADD(-S) at 0.1 d per object, its own pose and EPnP
    /// on its correspondences.
    EvalImplicit(orbpose_host::commands::implicit::ImplicitEvalArgs),
    /// Compare a trained checkpoint with its int8 blob on rendered pairs
    /// (per-layer SQNR, output PSNR / errors).
    Parity(orbpose_host::commands::parity::ParityArgs),
    /// Estimate the pose from a registered visible + IR pair (int8 core).
    Run(orbpose_host::commands::run::RunArgs),
    /// The VIPE paper's tables (input, ablation, M, perturbations) in
    /// Markdown from a folder of `orbpose eval --json` reports.
    Results(orbpose_host::commands::results::ResultsArgs),
    /// Ground side of the board's telemetry: `tm decode FILE [--hex] [--json]`
    /// prints one line per CCSDS packet and names the offset of every bad
    /// one; exits 1 if any bytes were bad.
    Tm(orbpose_host::commands::tm::TmArgs),
    /// Validate a weights blob and describe it (model, hash, MACs, arena,
    /// weights, layers).
    Inspect {
        /// The blob.
        blob: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Conformance { dir } => run_conformance(&dir),
        Command::Render(args) => orbpose_host::render::cli::run(&args),
        Command::Quantize(args) => report("quantize", orbpose_host::commands::quantize::run(&args)),
        Command::Train(args) => report("train", orbpose_host::commands::train::run(&args)),
        Command::Average(args) => report("average", orbpose_host::commands::train::average(&args)),
        Command::RefitHeads(args) => report("refit-heads", orbpose_host::commands::train::refit_heads(&args)),
        Command::Inspect { blob, json } => run_inspect(&blob, json),
        Command::Run(args) => report("run", orbpose_host::commands::run::run(&args)),
        Command::Parity(args) => report("parity", orbpose_host::commands::parity::run(&args)),
        Command::Demo(args) => report("demo", orbpose_host::commands::eval::demo(&args)),
        Command::Eval(args) => report("eval", orbpose_host::commands::eval::run(&args)),
        Command::EvalImplicit(args) => report("eval-implicit", orbpose_host::commands::implicit::run(&args)),
        Command::Results(args) => report("results", orbpose_host::commands::results::run(&args)),
        Command::Tm(args) => report("tm", orbpose_host::commands::tm::run(&args)),
    }
}

fn run_conformance(dir: &std::path::Path) -> ExitCode {
    let reports = match conformance::run_dir(dir) {
        Ok(reports) => reports,
        Err(e) => {
            eprintln!("orbpose conformance: {e}");
            println!("0 passed, 0 failed");
            return ExitCode::FAILURE;
        }
    };
    for report in &reports {
        println!("{report}");
    }
    let passed = reports.iter().filter(|r| r.passed()).count();
    let failed = reports.len() - passed;
    println!("{passed} passed, {failed} failed");
    if failed == 0 { ExitCode::SUCCESS } else { ExitCode::FAILURE }
}

/// Exit status of a subcommand: errors are one line on stderr.
fn report(command: &str, result: Result<(), String>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("orbpose {command}: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run_inspect(path: &std::path::Path, json: bool) -> ExitCode {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("orbpose inspect: cannot read {}: {e}", path.display());
            return ExitCode::FAILURE;
        }
    };
    match orbpose_host::inspect::inspect(&bytes) {
        Ok(report) if json => {
            println!("{report}");
            ExitCode::SUCCESS
        }
        Ok(report) => {
            println!(
                "{} {}: {} MACs, arena {} B, weights {} B, blob {} B, {} layers",
                report["model"].as_str().unwrap_or("?"),
                report["arch_hash"].as_str().unwrap_or("?"),
                report["macs"],
                report["arena_bytes"],
                report["weights_bytes"],
                report["blob_bytes"],
                report["layers"].as_array().map_or(0, Vec::len)
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("orbpose inspect: {}: {e}", path.display());
            ExitCode::FAILURE
        }
    }
}
