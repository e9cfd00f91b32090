//! The subcommands of `ground`, each parsing its arguments (clap) and running its stage on files.

pub mod calibrate;
pub mod console;
pub mod dem;
pub mod exit;
pub mod plan;
pub mod serve;
pub mod stereo;
