//! `ground`: the ROBUST ground segment command line.
//!
//! Each subcommand lives in the module that owns its stage; this file only dispatches.

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

use ground::cli::exit;

/// ROBUST ground segment: calibration, terrain model, path planning, link daemon and demo.
#[derive(Parser)]
#[command(version, about, after_help = exit::EXIT_STATUS_HELP)]
struct Cli {
    /// More log output on stderr: -v debug, -vv trace (RUST_LOG overrides).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Only warnings and errors on stderr.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Dense stereo on a rectified grey pair: float32 TIFF disparity, NaN where invalid.
    Stereo(ground::cli::stereo::StereoArgs),
    /// The link daemon: archive every packet, reassemble images, send telecommands.
    Serve(ground::cli::serve::ServeArgs),
    /// The whole mission against a simulated lander: products and report.json/report.md in --out.
    #[cfg(feature = "sim")]
    Demo(ground::demo::DemoArgs),
    /// Plan a rover path on a DEM (hierarchical A*), simulate it, write robust-path/1 and PNGs.
    Plan(ground::cli::plan::PlanArgs),
    /// Build the DEM and its products (GeoTIFF, hillshade, orthophoto, glTF mesh) from a survey.
    Dem(ground::cli::dem::DemArgs),
    /// Calibrate the stereo head and its pan-tilt axes from a survey's terrain images.
    Calibrate(ground::cli::calibrate::CalibrateArgs),
    /// Replay a past mission from its archive in the operator's console (read-only).
    Console(ground::cli::console::ConsoleArgs),
}

fn main() -> ExitCode {
    // A usage error exits with clap's status 2 (exit::USAGE) after its usage message.
    let cli = Cli::parse();
    let level = match (cli.quiet, cli.verbose) {
        (true, _) => "warn",
        (false, 0) => "info",
        (false, 1) => "debug",
        (false, _) => "trace",
    };
    ground::cli::logging::init(level);
    match run(cli.command) {
        Ok(()) => ExitCode::from(exit::SUCCESS),
        Err(err) => {
            eprintln!("{}", exit::report(&err));
            ExitCode::from(exit::code_for(&err))
        }
    }
}

fn run(command: Command) -> Result<()> {
    match command {
        Command::Stereo(args) => args.run()?,
        Command::Serve(args) => {
            let stats = args.run()?;
            eprintln!("{stats}");
        }
        #[cfg(feature = "sim")]
        Command::Demo(args) => {
            let report = args.run()?;
            println!("{}", report.markdown());
        }
        Command::Plan(args) => println!("{}", ground::cli::plan::run(&args)?),
        Command::Calibrate(args) => args.run()?,
        Command::Dem(args) => println!("{}", args.run()?),
        Command::Console(args) => args.run()?,
    }
    Ok(())
}
