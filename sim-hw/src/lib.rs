//! Simulated ROBUST hardware and planetary site.
#![warn(missing_docs)]
