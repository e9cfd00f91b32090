//! Calibration of the stereo head from terrain images alone (paper, section 2; DESIGN section 6.1).
//!
//! The pipeline: Harris corners ([`harris`]) matched by NCC ([`ncc`]) within each stereo pair and
//! between overlapping views; the relative pose of the two cameras from all pairs pooled
//! ([`epipolar`] for the paper's F → E → (R, t) → LM route, [`five_point`] for the direct
//! essential-matrix route); the tilt and pan axes from 3-D/3-D alignment and pose estimation
//! between neighbouring views ([`axes`]); and a joint robust refinement of the whole kinematic
//! chain on every correspondence ([`bundle`]).
pub mod epipolar;
pub mod five_point;
pub mod harris;
pub mod image_features;
pub mod lm;
pub mod ncc;
