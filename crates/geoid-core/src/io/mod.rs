//! File plumbing shared by every format: atomic writes, safetensors, the `views` metadata.

pub mod atomic;
#[cfg(unix)]
pub(crate) mod direct;
pub mod image;
pub mod manifest;
pub mod npy;
pub mod photos;
pub mod resample;
pub mod safetensors;
pub mod views;
