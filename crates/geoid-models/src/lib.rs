//! geoid-models: the learned parts of Geo-ID on tch (libtorch).
//!
//! [`models`] holds the networks (UNet, VAE, CLIP text encoder, VGGT), [`schedulers`] the
//! samplers, [`text`] the tokenizer and prompt embeddings, [`processing`] the resampling around
//! the networks, [`pipelines`] what is assembled from them (VGGT geometry, Marigold IID
//! Appearance, RGB<->X, the pixel model). [`predictor`] puts the intrinsic predictors behind
//! one trait, which [`predict`] (phase 1) and [`guide`] with the sampler in [`guidance`]
//! (phase 3) are written against once. Every port mirrors a reference implementation module
//! for module, with the checkpoint's tensor names, and is checked against it in `tests/` on
//! tiny random models.
#![deny(missing_docs)]

pub mod config;
pub mod device;
pub mod error;
pub mod guidance;
pub mod guide;
pub mod hub;
pub mod io;
pub mod models;
pub mod nn;
pub mod noise;
pub mod pipelines;
pub mod predict;
pub mod predictor;
pub mod processing;
pub mod schedulers;
pub mod text;
pub mod training;
pub mod weights;

pub use error::{Error, Result};
/// The tensor engine, for callers that pass tensors or devices in.
pub use tch;
