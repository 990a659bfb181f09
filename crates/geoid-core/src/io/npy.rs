//! A minimal reader of NumPy `.npy` arrays (inside `.npz` archives).
