//! geoid-core: the parts of Geo-ID that need no tensor engine.
//!
//! The modules follow the paper: [`geometry`] (phase 1 inputs), [`consensus`] (phase 2: voxels,
//! robust statistics, visibility, targets), [`evaluation`] (held-out consistency and quality),
//! plus the file formats in [`io`], [`predictions`] and the per-view grid maps in [`grid`].
#![deny(missing_docs)]

pub mod buffer;
pub mod camera;
pub mod consensus;
pub mod error;
pub mod evaluation;
pub mod export;
pub mod geometry;
pub mod grid;
pub mod guidance;
pub mod io;
pub mod map;
pub mod predictions;
pub mod predictors;
pub mod rng;
pub mod scene;
pub mod stats;
pub mod synthetic;

pub use error::{Error, Result};
