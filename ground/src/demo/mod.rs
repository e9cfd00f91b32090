//! `ground demo` (issue 8): the whole mission against a simulated lander, end to end.

pub mod sim_lander;
