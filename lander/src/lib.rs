//! ROBUST lander flight software (DESIGN section 5).
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod head_model;
pub mod led_spots;
pub mod rover_fix;
