//! Reader of the `predictions.npz` that the reference VGGT demo writes.
