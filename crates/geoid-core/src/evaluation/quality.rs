//! Quality against ground truth: albedo PSNR and SSIM, roughness and metallicity RMSE.
