//! The networks, one file per block family as in diffusers.

pub mod attention;
pub mod clip;
pub mod resnet;
pub mod unet;
pub mod vae;
pub mod vggt;
