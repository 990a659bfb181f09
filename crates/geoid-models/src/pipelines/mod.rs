//! Predictors assembled from the models and schedulers, with the checkpoint layouts they load.

pub mod components;
pub mod marigold;
pub mod pixel;
pub mod rgbx;
pub mod vggt;
