//! ROBUST lander flight software (DESIGN section 5): survey, image downlink, LED rover
//! localisation and path execution, generic over the `hal` traits and driven by
//! [`Lander::poll`]. `no_std`, no allocation, no `unsafe`, no panics on any input; every limit is
//! a named constant or a [`LanderConfig`] value.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

pub mod activity_log;
mod activity_step;
mod commands;
pub mod config;
pub mod downlink;
pub mod head_model;
mod keys;
mod lander;
pub mod led_spots;
pub mod localise;
pub mod outbox;
pub mod path;
pub mod path_upload;
pub mod persistence;
pub mod rover_fix;
pub mod safe_stop;
pub mod survey;
mod telecommand_gate;

pub use commands::head_from_calibration;
pub use config::LanderConfig;
pub use lander::{Lander, error_kind_code, localise_code, mode_code, stop_code};
