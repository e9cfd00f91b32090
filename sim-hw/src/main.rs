//! `sim-hw`: the simulator's command line.
//!
//! - `sim-hw scene --default` prints the default scene TOML (`--preset NAME` another preset).
//! - `sim-hw survey --scene FILE --out DIR` (or `--preset NAME`) runs the survey plan and writes
//!   the survey directory with its ground truth; `--pairs "pan,tilt;pan,tilt"` (degrees) renders
//!   chosen positions instead, `--size N` renders N × N images (field of view kept).
//! - `sim-hw relay --lander ADDR --ground ADDR` runs the link emulator between two TCP sockets
//!   in wall-clock time.
//! - `sim-hw devices --socket ADDR --frame FILE [--nv FILE]` serves the scene's devices over the
//!   device wire to the lander firmware whose UART1 is the TCP server at ADDR (issue 15), with
//!   the board's non-volatile memory in FILE.

use std::net::TcpListener;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use sim_hw::device_server::DeviceServer;
use sim_hw::hardware::SimHardware;
use sim_hw::relay::{LinkSide, accept, run_relay};
use sim_hw::survey::TRUTH_DEM_CELL_M;
use sim_hw::{LinkEmulator, Scene, SurveyPlan, World, write_survey};

#[derive(Parser)]
#[command(
    name = "sim-hw",
    about = "The simulated ROBUST planetary site, head, rover, tether and link"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Prints a scene as TOML.
    Scene {
        /// Print the default scene (the paper's geometry).
        #[arg(long)]
        default: bool,
        /// Print a named preset (default, calibration).
        #[arg(long)]
        preset: Option<String>,
    },
    /// Runs the survey and writes survey.json, PNGs, truth.json and truth_dem.tif.
    Survey {
        /// Scene TOML file.
        #[arg(long, conflicts_with = "preset")]
        scene: Option<PathBuf>,
        /// A named preset instead of a file (default, calibration).
        #[arg(long)]
        preset: Option<String>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Positions to render instead of the plan, degrees: "pan,tilt;pan,tilt;...".
        #[arg(long)]
        pairs: Option<String>,
        /// Image size N (N × N pixels, the field of view kept).
        #[arg(long)]
        size: Option<u32>,
        /// Cell of the written true DEM, metres.
        #[arg(long, default_value_t = TRUTH_DEM_CELL_M)]
        dem_cell: f64,
    },
    /// Relays between a lander and a ground TCP connection through the emulated link.
    Relay {
        /// Address to accept the lander's connection on.
        #[arg(long)]
        lander: String,
        /// Address to accept the ground's connection on.
        #[arg(long)]
        ground: String,
        /// Scene TOML file whose [link] section and seed to use (default scene otherwise).
        #[arg(long)]
        scene: Option<PathBuf>,
    },
    /// Serves the scene's devices to the lander firmware over the device wire.
    Devices {
        /// The board's device UART, a TCP server (QEMU `-serial tcp:ADDR,server=on`).
        #[arg(long)]
        socket: String,
        /// Absolute path of the frame file the board reads captures from (semihosting).
        #[arg(long)]
        frame: PathBuf,
        /// Scene TOML file (default scene otherwise).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// Image size N (N × N pixels, the field of view kept).
        #[arg(long)]
        size: Option<u32>,
        /// File holding the board's non-volatile memory (kept across resets and restarts;
        /// created erased when missing). Without it the memory lasts as long as this server.
        #[arg(long)]
        nv: Option<PathBuf>,
    },
}

fn load_scene(scene: Option<&PathBuf>, preset: Option<&str>) -> Result<Scene> {
    Ok(match (scene, preset) {
        (Some(path), _) => Scene::load(path)?,
        (None, Some(name)) => Scene::preset(name)?,
        (None, None) => Scene::default(),
    })
}

fn parse_pairs(text: &str) -> Result<Vec<[f64; 2]>> {
    text.split(';')
        .filter(|s| !s.trim().is_empty())
        .map(|pair| {
            let parts: Vec<&str> = pair.split(',').map(str::trim).collect();
            let [pan, tilt] = parts.as_slice() else {
                bail!("--pairs: {pair:?} is not \"pan,tilt\" in degrees");
            };
            Ok([
                pan.parse()
                    .with_context(|| format!("--pairs: pan {pan:?} is not a number"))?,
                tilt.parse()
                    .with_context(|| format!("--pairs: tilt {tilt:?} is not a number"))?,
            ])
        })
        .collect()
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Scene { default, preset } => {
            let scene = match (default, preset) {
                (_, Some(name)) => Scene::preset(&name)?,
                (true, None) => Scene::default(),
                (false, None) => bail!("say which scene: --default or --preset NAME"),
            };
            println!(
                "# ROBUST simulated scene (sim-hw). Every field is optional; units are in the names."
            );
            print!("{}", scene.to_toml()?);
        }
        Command::Survey {
            scene,
            preset,
            out,
            pairs,
            size,
            dem_cell,
        } => {
            let mut scene = load_scene(scene.as_ref(), preset.as_deref())?;
            if let Some(n) = size {
                scene = scene.with_image_size(n);
            }
            if let Some(text) = pairs {
                scene.survey.pairs_deg = Some(parse_pairs(&text)?);
            }
            scene.validate()?;
            let world = World::new(&scene)?;
            let plan = SurveyPlan::from_scene(&scene);
            eprintln!(
                "sim-hw: {} pairs of {} × {} to {}",
                plan.positions.len(),
                scene.camera.width,
                scene.camera.height,
                out.display()
            );
            let started = std::time::Instant::now();
            let output = write_survey(&out, &world, &plan, dem_cell)?;
            eprintln!(
                "sim-hw: wrote {} pairs in {:.1} s",
                output.pairs.len(),
                started.elapsed().as_secs_f64()
            );
        }
        Command::Relay {
            lander,
            ground,
            scene,
        } => {
            let scene = load_scene(scene.as_ref(), None)?;
            let lander_listener =
                TcpListener::bind(&lander).with_context(|| format!("binding {lander}"))?;
            let ground_listener =
                TcpListener::bind(&ground).with_context(|| format!("binding {ground}"))?;
            eprintln!(
                "sim-hw relay: waiting for the lander on {lander} and the ground on {ground}"
            );
            let (lander_end, peer) = accept(&lander_listener, LinkSide::Lander)?;
            eprintln!("sim-hw relay: lander connected from {peer}");
            let (ground_end, peer) = accept(&ground_listener, LinkSide::Ground)?;
            eprintln!("sim-hw relay: ground connected from {peer}");
            let link = LinkEmulator::new(&scene.link, scene.seed);
            run_relay(
                lander_end,
                ground_end,
                link,
                Arc::new(AtomicBool::new(false)),
            )?;
            eprintln!("sim-hw relay: a peer closed the connection");
        }
        Command::Devices {
            socket,
            frame,
            scene,
            size,
            nv,
        } => {
            let mut scene = load_scene(scene.as_ref(), None)?;
            if let Some(n) = size {
                scene = scene.with_image_size(n);
            }
            scene.validate()?;
            let (hal, _clock, control) = SimHardware::build(&scene)?;
            let mut server = DeviceServer::new(hal, control, frame);
            if let Some(path) = nv {
                server = server.with_nv_file(path)?;
            }
            let stop = AtomicBool::new(false);
            let stats = server.serve_tcp(&socket, std::time::Duration::from_secs(30), &stop)?;
            eprintln!("sim-hw devices: the board closed the device UART; {stats:?}");
        }
    }
    Ok(())
}
