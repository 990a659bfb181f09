//! Reader of COLMAP sparse models (text or binary) plus dense depth maps.
