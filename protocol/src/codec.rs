//! Lossless image codec (placeholder until the codec lands).
