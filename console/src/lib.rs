//! ROBUST operator's console (issue 17, DESIGN section 10): the mission seen and steered from a
//! browser, served by the ground station itself on the tokio runtime its daemon already runs on.
//!
//! One page written without a JavaScript library (HTML, CSS and plain JS in `assets/`, served
//! from the binary with `include_str!`): it takes a snapshot of the station's live feed on
//! connect and then follows it by server-sent events; the DEM layers come once per change as
//! PNG. The operator clicks a goal on the DEM, the mission plans it ([`operator::Planner`]), the
//! page shows the proposal, and only its approval uplinks it. `ground console --archive DIR`
//! serves a past mission read-only with a timeline ([`replay`]).
//!
//! Loopback by default; on any other address every request needs the token generated at start
//! ([`auth`]), which the caller prints once to stdout and which is never logged.
#![warn(missing_docs)]

pub mod auth;
pub mod dem;
pub mod operator;
pub mod replay;
pub mod server;
pub mod thumbnail;

use std::net::SocketAddr;
use std::sync::Arc;

use formats::dem_raster::ElevationMap;
use planning::cost_map::TravelCostMap;

pub use auth::Access;
pub use operator::{Desk, Planner, ProposedPlan};
pub use replay::Replay;
pub use server::{ConsoleState, Source};

/// Why the console could not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConsoleError {
    /// The address could not be bound.
    #[error("console address {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// A console being served.
pub struct Console {
    state: Arc<ConsoleState>,
    addr: SocketAddr,
    access: Access,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Console {
    /// Binds `addr` and serves `source` on `runtime` (planning through `planner` when given;
    /// survey thumbnails from the archive in `archive_dir` when given).
    pub fn start(
        runtime: &tokio::runtime::Handle,
        addr: SocketAddr,
        source: Source,
        planner: Option<Box<dyn Planner>>,
        archive_dir: Option<&std::path::Path>,
    ) -> Result<Self, ConsoleError> {
        let listener = runtime
            .block_on(tokio::net::TcpListener::bind(addr))
            .map_err(|source| ConsoleError::Bind { addr, source })?;
        let bound = listener
            .local_addr()
            .map_err(|source| ConsoleError::Bind { addr, source })?;
        let access = Access::for_address(&bound);
        let state = Arc::new(ConsoleState::new(source, Desk::new(planner), archive_dir));
        let app = server::router(state.clone(), access.clone());
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        runtime.spawn(async move {
            let served = axum::serve(listener, app)
                .with_graceful_shutdown(async {
                    let _ = stopped.await;
                })
                .await;
            if let Err(error) = served {
                tracing::warn!(%error, "console server stopped");
            }
        });
        tracing::info!(addr = %bound, "operator's console serving");
        Ok(Self {
            state,
            addr: bound,
            access,
            stop: Some(stop),
        })
    }

    /// The address served (the port the system chose when asked for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The token, when the address is not loopback.
    pub fn token(&self) -> Option<&str> {
        self.access.token()
    }

    /// The page's address, with the token when one is needed. Print it once; never log it.
    pub fn url(&self) -> String {
        match self.access.token() {
            Some(t) => format!("http://{}/?token={t}", self.addr),
            None => format!("http://{}/", self.addr),
        }
    }

    /// Shows `dem`: its hillshade and σ layers (rendered once here), and goals are checked
    /// against its seen cells.
    pub fn set_dem(&self, dem: &ElevationMap) {
        let geometry = dem::LayerGeometry::from(dem.grid());
        self.state.set_seen(dem::SeenCells::of(dem));
        self.state
            .set_layer("hillshade", geometry, dem::hillshade_png(dem));
        if let Some(png) = dem::sigma_png(dem) {
            self.state.set_layer("sigma", geometry, png);
        }
    }

    /// Shows the planner's travel cost map.
    pub fn set_cost_map(&self, map: &TravelCostMap) {
        let geometry = dem::LayerGeometry::from(map.grid());
        self.state.set_layer("cost", geometry, dem::cost_png(map));
    }

    /// The console's state (for the mission's own hooks and tests).
    pub fn state(&self) -> &Arc<ConsoleState> {
        &self.state
    }
}

impl Drop for Console {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
    }
}
