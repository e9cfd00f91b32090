//! `ground`: the ROBUST ground segment's command line ([`cli`], one module per subcommand) and the
//! whole mission against a simulated lander ([`demo`]). The stages themselves live in the
//! `formats`, `vision`, `planning` and `station` crates.
#![warn(missing_docs)]
pub mod cli;
#[cfg(feature = "sim")]
pub mod demo;
pub mod operator;
