//! PNG (8/16-bit) and EXR (linear float) images.
