//! `ground serve`: the daemon on a real (or relayed) link, until Ctrl-C.

use std::path::PathBuf;
use std::time::Duration;

use station::archive::Archive;
use station::daemon::{
    DaemonError, DaemonHandle, LinkSpec, LinkStats, StationConfig, load_key,
    serve_until_interrupted_with,
};

/// Arguments of `ground serve`.
#[derive(Clone, Debug, clap::Args)]
pub struct ServeArgs {
    /// The link: tcp://HOST:PORT (a modem or the simulator's relay) or serial:/dev/PATH[?baud=N]
    /// (a serial line, 8N1 raw, 115200 baud unless given).
    #[arg(long)]
    pub link: LinkSpec,
    /// File holding the 32-byte telecommand key (raw, or 64 hex digits). Never logged or archived.
    #[arg(long)]
    pub key: PathBuf,
    /// The mission archive directory (created if missing; resumed if it exists).
    #[arg(long)]
    pub archive: PathBuf,
    /// Seconds to wait for a telecommand's acknowledgement before sending it again.
    #[arg(long, default_value_t = 6.0)]
    pub command_timeout_s: f64,
    /// Seconds an image transfer may go without a chunk before its gaps are requested again.
    #[arg(long, default_value_t = 4.0)]
    pub nak_idle_s: f64,
    /// Seconds to wait after a request trigger for chunks the link only delayed.
    #[arg(long, default_value_t = 1.0)]
    pub nak_grace_s: f64,
    /// Serve the operator's console at this address (127.0.0.1:8080; any non-loopback address
    /// needs the token printed at start).
    #[arg(long, value_name = "ADDR")]
    pub console: Option<std::net::SocketAddr>,
    /// A DEM GeoTIFF to show on the console and plan on (`ground plan`'s planner, from the
    /// rover's latest fix).
    #[arg(long, requires = "console")]
    pub dem: Option<PathBuf>,
}

impl ServeArgs {
    /// Runs the daemon until Ctrl-C and returns the link counters.
    pub fn run(&self) -> Result<LinkStats, DaemonError> {
        crate::cli::logging::init("info");
        let key = load_key(&self.key)?;
        let archive = Archive::open(&self.archive)?;
        let positive = |name: &'static str, s: f64| {
            if s.is_finite() && s > 0.0 {
                Ok(Duration::from_secs_f64(s))
            } else {
                Err(DaemonError::Config(format!(
                    "{name} must be a positive number of seconds"
                )))
            }
        };
        let config = StationConfig {
            command_timeout: positive("--command-timeout-s", self.command_timeout_s)?,
            nak_idle: positive("--nak-idle-s", self.nak_idle_s)?,
            nak_grace: positive("--nak-grace-s", self.nak_grace_s)?,
            ..StationConfig::default()
        };
        serve_until_interrupted_with(self.link.clone(), archive, key, config, |rt, handle| {
            self.attach_console(rt, handle)
        })
    }

    /// Starts the console when asked for, with the DEM's layers and planner.
    fn attach_console(
        &self,
        runtime: &tokio::runtime::Handle,
        handle: &DaemonHandle,
    ) -> Result<Option<operator_console::Console>, DaemonError> {
        let Some(addr) = self.console else {
            return Ok(None);
        };
        let config_error = |e: &dyn std::fmt::Display| DaemonError::Config(e.to_string());
        let dem = match &self.dem {
            Some(path) => Some(std::sync::Arc::new(
                formats::geotiff::read_dem(path).map_err(|e| config_error(&e))?,
            )),
            None => None,
        };
        let planner = dem.clone().map(|dem| {
            Box::new(crate::operator::FeedPlanner {
                dem,
                config: planning::PlannerConfig::default(),
                feed: handle.feed().clone(),
            }) as Box<dyn operator_console::Planner>
        });
        let console = operator_console::Console::start(
            runtime,
            addr,
            operator_console::Source::Live(handle.clone()),
            planner,
            Some(&self.archive),
        )
        .map_err(|e| config_error(&e))?;
        if let Some(dem) = &dem {
            console.set_dem(dem);
            let planner = planning::Planner::new(dem, planning::PlannerConfig::default());
            console.set_cost_map(planner.cost_map());
        }
        println!("operator's console: {}", console.url());
        Ok(Some(console))
    }
}
