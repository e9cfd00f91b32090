//! ROBUST ground segment.
#![warn(missing_docs)]
