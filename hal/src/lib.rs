//! Hardware traits of the ROBUST lander.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]
