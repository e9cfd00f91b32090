//! `ground demo` (issue 8): the whole mission against a simulated lander, end to end. The
//! simulated lander ([`sim_lander`]) stands where the real one would; the daemon, archive and
//! ground stages are exactly those used against real hardware.

pub mod dem_check;
pub mod error;
pub mod report;
pub mod run;
pub mod sim_lander;
pub mod stages;
pub mod track;
pub mod traverse;

pub use error::DemoError;
pub use report::DemoReport;
pub use run::DemoArgs;
