//! Shared fixtures for the hardware-in-the-loop tests.
#![warn(missing_docs)]
