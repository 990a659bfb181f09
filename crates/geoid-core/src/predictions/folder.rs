//! The folder form of predictions: one subfolder per view holding albedo, roughness, metallic.
