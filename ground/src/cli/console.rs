//! `ground console --archive DIR`: a past mission replayed read-only in the operator's console
//! (issue 17, item 4), with a timeline scrubbing the rover's fixes, the events and the link.
//! The DEM layers come from the mission's `products/dem.tif` beside the archive when present
//! (the layout `ground demo` writes), or from `--dem`.

use std::net::SocketAddr;
use std::path::PathBuf;

use operator_console::{Console, Replay, Source};

/// Arguments of `ground console`.
#[derive(Clone, Debug, clap::Args)]
pub struct ConsoleArgs {
    /// The mission archive directory (`ground demo --out OUT` writes OUT/archive).
    #[arg(long)]
    pub archive: PathBuf,
    /// Address to serve at; any non-loopback address needs the token printed at start.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// The DEM to draw under the track (default: ARCHIVE/../products/dem.tif when present).
    #[arg(long)]
    pub dem: Option<PathBuf>,
}

/// Why `ground console` stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConsoleCommandError {
    /// The archive cannot be replayed.
    #[error(transparent)]
    Replay(#[from] operator_console::replay::ReplayError),
    /// The console could not start.
    #[error(transparent)]
    Console(#[from] operator_console::ConsoleError),
    /// The DEM could not be read.
    #[error(transparent)]
    Dem(#[from] formats::geotiff::DemFileError),
    /// The runtime could not start or Ctrl-C could not be awaited.
    #[error("console runtime: {0}")]
    Runtime(std::io::Error),
}

impl ConsoleArgs {
    /// Serves the replay until Ctrl-C.
    pub fn run(&self) -> Result<(), ConsoleCommandError> {
        let replay = Replay::open(&self.archive)?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .map_err(ConsoleCommandError::Runtime)?;
        let console = Console::start(
            runtime.handle(),
            self.addr,
            Source::Replay(Box::new(replay)),
            None,
            Some(&self.archive),
        )?;
        let beside = self.archive.join("..").join("products").join("dem.tif");
        let dem_path = self
            .dem
            .clone()
            .or_else(|| beside.is_file().then_some(beside));
        if let Some(path) = dem_path {
            console.set_dem(&formats::geotiff::read_dem(&path)?);
        }
        println!("operator's console (replay): {}", console.url());
        runtime
            .block_on(tokio::signal::ctrl_c())
            .map_err(ConsoleCommandError::Runtime)?;
        drop(console);
        Ok(())
    }
}
