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
    /// A file could not be written or read, or its contents were wrong: the cause is the
    /// error's source (an I/O error among the causes makes `ground` exit with status 4).
    #[error("a demo file could not be written or read")]
    Files(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// A stage did not finish.
    #[error("stage {stage}: {why}")]
    Stage {
        /// The stage.
        stage: &'static str,
        /// What happened.
        why: String,
    },
}

/// A file error of any kind as [`DemoError::Files`], keeping it as the source.
pub(super) fn files(e: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> DemoError {
    DemoError::Files(e.into())
}

/// The lander's answer to a telecommand as an operator reads it ("no answer" when none came).
pub(super) fn answer_text(answer: Option<protocol::CommandStatus>) -> String {
    answer.map_or_else(|| "no answer".to_string(), |a| a.to_string())
}
