//! Why the demo stopped: below the orchestration ([`super::run`]) and the traverse
//! ([`super::traverse`]), which both return it.

/// Why the demo stopped.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// The simulated lander could not start.
    #[error(transparent)]
    Sim(#[from] super::sim_lander::SimLanderError),
    /// The daemon failed.
    #[error(transparent)]
    Daemon(#[from] station::daemon::DaemonError),
    /// The archive failed.
    #[error(transparent)]
    Archive(#[from] station::archive::ArchiveError),
    /// The key file could not be written.
    #[error(transparent)]
    Key(#[from] station::daemon::KeyFileError),
    /// Calibration failed.
    #[error(transparent)]
    Calibration(#[from] vision::calib::CalibrationError),
    /// The DEM could not be built.
    #[error(transparent)]
    Dem(#[from] vision::dem::DemError),
    /// A DEM product could not be written.
    #[error(transparent)]
    Products(#[from] vision::products::ProductError),
    /// A file could not be written or read.
    #[error("{0}")]
    Files(String),
    /// A stage did not finish.
    #[error("stage {stage}: {why}")]
    Stage {
        /// The stage.
        stage: &'static str,
        /// What happened.
        why: String,
    },
}

/// A file error of any kind as [`DemoError::Files`], with its message.
pub(super) fn files(e: impl std::fmt::Display) -> DemoError {
    DemoError::Files(e.to_string())
}
