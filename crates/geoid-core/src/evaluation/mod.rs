//! Evaluation: held-out cross-view consistency and quality against ground truth.

pub mod consistency;
pub mod quality;
pub mod truth;
