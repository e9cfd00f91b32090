//! ROBUST ground station (DESIGN section 6): the link daemon that talks to the lander, the
//! mission archive of everything that crossed the link, the mission file, and the live feed the
//! operator's console follows (DESIGN section 10). tokio-serial and rusqlite are used here and
//! nowhere else in the ground segment, tokio here and in the console that serves on the daemon's
//! runtime; the station knows nothing of the vision, the planner or the simulator.
#![warn(missing_docs)]
pub mod archive;
pub mod daemon;
pub mod mission;
