//! Predictors assembled from the models and schedulers.

pub mod components;
pub mod image_ops;
pub mod marigold;
pub mod noise;
pub mod pixel;
pub mod rgbx;
pub mod text_cache;
pub mod tokenizer;
pub mod vggt;
