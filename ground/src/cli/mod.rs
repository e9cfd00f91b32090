//! The subcommands of `ground`, each parsing its arguments (clap) and running its stage on files.

pub mod calibrate;
pub mod console;
pub mod dem;
pub mod exit;
pub mod logging;
pub mod plan;
pub mod serve;
pub mod stereo;

/// The command-line name of a value of a `clap::ValueEnum` (`vertical-line`, `ncc-dp`, ...): what
/// a user typed or would type, never the Rust `Debug` form.
pub fn value_name(value: &impl clap::ValueEnum) -> String {
    value
        .to_possible_value()
        .map_or_else(String::new, |v| v.get_name().to_string())
}
