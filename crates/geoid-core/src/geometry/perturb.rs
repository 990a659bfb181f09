//! A seeded perturbation of exact geometry that imitates an estimated one (VGGT, COLMAP): the
//! true depth with per-pixel noise, a per-view scale error and flying-pixel outliers, seen
//! through slightly wrong cameras, with a confidence that is informative but not perfect.
//!
//! Each view's cloud is unprojected from its perturbed depth with its jittered camera, so a pose
//! error moves the whole view rigidly, as a misregistered estimate does; visibility (eq. 2)
//! then uses the same jittered cameras and perturbed depth, as it would for estimated geometry.
//! Every random draw is keyed by the seed and the view's name, so a view is perturbed the same
//! way in every subset of views.

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::rng::{hash_str, mix64, SplitMix64};

/// The knobs; [`Default`] is a mild, VGGT-like estimate.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Perturbation {
    /// Seed of every draw.
    pub seed: u64,
    /// Standard deviation of the per-pixel relative depth error (0.01 = 1 %).
    pub depth_noise: f64,
    /// Standard deviation of a per-view relative depth scale error.
    pub depth_scale: f64,
    /// Standard deviation of the camera rotation error, degrees (random axis).
    pub rotation_deg: f64,
    /// Standard deviation of the camera translation error per axis, as a share of the view's
    /// median depth (so it means the same in a tabletop and a yard).
    pub translation: f64,
    /// Share of pixels whose depth is replaced by a uniform draw in [0.5, 1.5] x the true depth.
    pub outliers: f64,
    /// Standard deviation of the log-confidence noise: 0 makes the confidence rank pixels
    /// exactly by their depth error, larger values blur that ranking.
    pub confidence_noise: f64,
}

impl Default for Perturbation {
    fn default() -> Self {
        Perturbation {
            seed: 0,
            depth_noise: 0.005,
            depth_scale: 0.005,
            rotation_deg: 0.2,
            translation: 0.002,
            outliers: 0.01,
            confidence_noise: 0.5,
        }
    }
}

impl Perturbation {
    /// Checks that every knob is finite and non-negative and the outlier share below 1.
    pub fn check(&self) -> Result<()> {
        let knobs = [
            ("depth noise", self.depth_noise),
            ("depth scale", self.depth_scale),
            ("rotation", self.rotation_deg),
            ("translation", self.translation),
            ("outlier share", self.outliers),
            ("confidence noise", self.confidence_noise),
        ];
        if let Some((name, v)) = knobs.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::input(format!(
                "perturbation: the {name} must be a finite number >= 0, got {v}"
            )));
        }
        if self.outliers >= 1.0 {
            return Err(Error::input(
                "perturbation: the outlier share must be below 1",
            ));
        }
        Ok(())
    }

    /// The perturbed copy of `g` (whose depth is taken as the truth).
    pub fn apply(&self, g: &Geometry) -> Result<Geometry> {
        self.check()?;
        let n = g.pixels_per_view();
        let mut depth = g.depth.to_vec();
        let mut conf = vec![1.0f32; depth.len()];
        let mut cameras = Vec::with_capacity(g.num_views());
        for (s, view) in g.views.iter().enumerate() {
            let mut r = SplitMix64::new(mix64(self.seed ^ hash_str(&view.name)));
            let d = &mut depth[s * n..(s + 1) * n];
            let c = &mut conf[s * n..(s + 1) * n];
            let scale = 1.0 + self.depth_scale * r.next_normal();
            let mut valid: Vec<f32> = d
                .iter()
                .copied()
                .filter(|z| z.is_finite() && *z > 0.0)
                .collect();
            let median = crate::stats::median(&mut valid).unwrap_or(1.0) as f64;
            for (z, cf) in d.iter_mut().zip(c.iter_mut()) {
                // Drawn for every pixel, valid or not, so draws stay aligned with pixels.
                let noise = r.next_normal();
                let outlier = r.next_f64() < self.outliers;
                let spread = r.next_f64();
                let conf_noise = r.next_normal();
                if !(z.is_finite() && *z > 0.0) {
                    continue;
                }
                let rel = if outlier {
                    spread - 0.5
                } else {
                    (scale - 1.0) + self.depth_noise * noise
                };
                *z = (*z as f64 * (1.0 + rel)) as f32;
                // Confidence falls with the error in units of the noise level, VGGT-like (>= 1).
                let unit = self.depth_noise.max(self.depth_scale).max(1e-3);
                let log_c = 3.0 - rel.abs() / unit + self.confidence_noise * conf_noise;
                *cf = (1.0 + log_c.exp()) as f32;
            }
            cameras.push(jitter(
                &g.cameras[s],
                self.rotation_deg.to_radians(),
                self.translation * median,
                &mut r,
            ));
        }
        Ok(Geometry::from_depth(
            g.views.clone(),
            g.width,
            g.height,
            depth,
            Some(conf),
            cameras,
        ))
    }
}

/// `cam` with a rotation of N(0, sigma_rot) radians about a random axis and a translation of
/// N(0, sigma_t) per axis, both in the camera frame: `x_cam' = dR x_cam + dt`.
fn jitter(cam: &Camera, sigma_rot: f64, sigma_t: f64, r: &mut SplitMix64) -> Camera {
    let axis = [r.next_normal(), r.next_normal(), r.next_normal()];
    let norm = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
        .sqrt()
        .max(1e-12);
    let k = axis.map(|a| a / norm);
    let angle = sigma_rot * r.next_normal();
    let dt = [
        sigma_t * r.next_normal(),
        sigma_t * r.next_normal(),
        sigma_t * r.next_normal(),
    ];
    let dr = rodrigues(k, angle);
    let e = &cam.extrinsic;
    let mut out = [[0.0; 4]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|m| dr[i][m] * e[m][j]).sum::<f64>();
        }
        row[3] += dt[i];
    }
    Camera {
        extrinsic: out,
        intrinsic: cam.intrinsic,
    }
}

/// Rotation of `angle` radians about the unit axis `k`.
fn rodrigues(k: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    let v = 1.0 - c;
    [
        [
            c + k[0] * k[0] * v,
            k[0] * k[1] * v - k[2] * s,
            k[0] * k[2] * v + k[1] * s,
        ],
        [
            k[1] * k[0] * v + k[2] * s,
            c + k[1] * k[1] * v,
            k[1] * k[2] * v - k[0] * s,
        ],
        [
            k[2] * k[0] * v - k[1] * s,
            k[2] * k[1] * v + k[0] * s,
            c + k[2] * k[2] * v,
        ],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::ViewGrid;

    fn plane(views: usize) -> Geometry {
        let k = [[50.0, 0.0, 9.5], [0.0, 50.0, 7.5], [0.0, 0.0, 1.0]];
        let cams = (0..views)
            .map(|i| {
                Camera::look_at(
                    [i as f64 * 0.1, 0.0, 0.0],
                    [0.0, 0.0, 4.0],
                    [0.0, -1.0, 0.0],
                    k,
                )
            })
            .collect();
        let grids = (0..views)
            .map(|i| ViewGrid::whole_image(format!("v{i}"), 20, 16, 20, 16))
            .collect();
        Geometry::from_depth(grids, 20, 16, vec![2.0; views * 320], None, cams)
    }

    #[test]
    fn zero_knobs_change_nothing_but_confidence() {
        let g = plane(2);
        let p = Perturbation {
            depth_noise: 0.0,
            depth_scale: 0.0,
            rotation_deg: 0.0,
            translation: 0.0,
            outliers: 0.0,
            confidence_noise: 0.0,
            seed: 3,
        };
        let out = p.apply(&g).unwrap();
        assert_eq!(out.depth, g.depth);
        assert_eq!(out.cameras, g.cameras);
        // Zero error: log-confidence 3, confidence 1 + e^3 everywhere.
        assert!(out
            .depth_conf
            .iter()
            .all(|&c| (c as f64 - (1.0 + 3f64.exp())).abs() < 1e-4));
    }

    #[test]
    fn noise_level_outlier_share_and_rotation_are_as_asked() {
        let g = plane(2);
        let p = Perturbation {
            depth_noise: 0.02,
            depth_scale: 0.0,
            rotation_deg: 1.0,
            translation: 0.0,
            outliers: 0.1,
            confidence_noise: 0.0,
            seed: 1,
        };
        let out = p.apply(&g).unwrap();
        let rel: Vec<f64> = out.depth.iter().map(|&z| z as f64 / 2.0 - 1.0).collect();
        let big = rel.iter().filter(|r| r.abs() > 0.1).count() as f64 / rel.len() as f64;
        // Outliers are uniform in +-50 %: 80 % of them land beyond +-10 %, so ~8 % of pixels.
        assert!((0.04..0.13).contains(&big), "{big}");
        let inl: Vec<f64> = rel.iter().copied().filter(|r| r.abs() < 0.1).collect();
        let sd = (inl.iter().map(|r| r * r).sum::<f64>() / inl.len() as f64).sqrt();
        assert!((0.015..0.025).contains(&sd), "{sd}");
        // Confidence ranks by error: the outliers have the lowest.
        let worst = out
            .depth_conf
            .iter()
            .zip(&rel)
            .filter(|(_, r)| r.abs() > 0.2)
            .map(|(c, _)| *c)
            .fold(0f32, f32::max);
        assert!(worst < 1.01, "{worst}");
        // Rotation: the angle between true and jittered rotations is a few tenths to a few degrees.
        let (a, b) = (g.cameras[0].extrinsic, out.cameras[0].extrinsic);
        let trace: f64 = (0..3)
            .map(|i| (0..3).map(|m| a[m][i] * b[m][i]).sum::<f64>())
            .sum();
        let angle = ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
        assert!(angle > 0.0 && angle < 4.0, "{angle}");
    }
}
