//! Phase 3 settings that every front end shares with the guided sampler: the paper's
//! defaults, here so that the engine-free command line and the Python package can state them
//! without linking the sampler itself.

/// Share of the steps left unguided at the start (paper: guidance on the last 80 %).
pub const GUIDE_FROM: f64 = 0.2;

pub mod gain;
