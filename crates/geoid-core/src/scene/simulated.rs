//! A SIMULATED per-view predictor - not a model - for benchmarking the consensus stage alone:
//! the true maps of a rendered scene with the view-dependent errors that make single-view
//! predictors disagree, each with its own knob.
//!
//! Per view `i` (every draw keyed by the seed and the view's name, so a view gets the same
//! prediction in every subset of views), with `S = lum(render) / max(lum(true albedo), 0.02)`
//! the rendered shading and `s = S / median_i(S)` (median over the view's surface pixels):
//!
//! - albedo: `a * g_i * c_ik * s^beta + n` - a per-view gain `g_i = exp(gain_spread * N)`, a
//!   per-view, per-channel colour cast `c_ik = exp(cast_spread * N)`, a share `beta` of the
//!   shading leaking in (shadows darken it, highlights brighten it);
//! - roughness: `r * (1 - gamma * h) + o_i + n`, `h = clamp(log2(s) / 2, 0, 1)` the highlight
//!   strength (1 at four times the median shading): highlights read as shiny; `o_i` a
//!   per-view offset `roughness_offset * N`;
//! - metallic: `1 - m` on blocks of `flip_block` pixels, each flipped with probability
//!   `metal_flip`, else `m`; plus `n`;
//!
//! `n` is per-pixel Gaussian noise of standard deviation `noise`; every value is clamped to
//! [0, 1]. Pixels that see no surface keep the perturbed truth (their shading is undefined).

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::map::Map;
use crate::predictions::{Modality, Predictions};
use crate::rng::{hash_str, mix64, SplitMix64};
use crate::scene::Scene;
use crate::stats::median;

/// The knobs; [`Default`] is a moderately inconsistent predictor.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimulatedConfig {
    /// Seed of every draw.
    pub seed: u64,
    /// Standard deviation of the log per-view albedo gain.
    pub gain_spread: f64,
    /// Standard deviation of the log per-view, per-channel colour cast.
    pub cast_spread: f64,
    /// Exponent beta of the normalised shading multiplied into the albedo (0 = none).
    pub shading_leak: f64,
    /// Share gamma by which a full highlight lowers the roughness.
    pub highlight_leak: f64,
    /// Standard deviation of the per-view roughness offset.
    pub roughness_offset: f64,
    /// Probability that a block of the metallic map is flipped (m -> 1 - m).
    pub metal_flip: f64,
    /// Side of a metallic flip block in pixels.
    pub flip_block: usize,
    /// Standard deviation of the per-pixel noise on every map.
    pub noise: f64,
}

impl Default for SimulatedConfig {
    fn default() -> Self {
        SimulatedConfig {
            seed: 0,
            gain_spread: 0.1,
            cast_spread: 0.04,
            shading_leak: 0.3,
            highlight_leak: 0.5,
            roughness_offset: 0.05,
            metal_flip: 0.05,
            flip_block: 8,
            noise: 0.02,
        }
    }
}

/// Floor on the albedo luminance in the shading quotient (black albedo has no shading).
const LUM_FLOOR: f32 = 0.02;

fn lum(p: &[f32]) -> f32 {
    0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]
}

impl SimulatedConfig {
    /// Checks the knobs.
    pub fn check(&self) -> Result<()> {
        let knobs = [
            ("gain spread", self.gain_spread),
            ("cast spread", self.cast_spread),
            ("shading leak", self.shading_leak),
            ("highlight leak", self.highlight_leak),
            ("roughness offset", self.roughness_offset),
            ("metal flip", self.metal_flip),
            ("noise", self.noise),
        ];
        if let Some((name, v)) = knobs.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::input(format!(
                "simulated predictor: the {name} must be a finite number >= 0, got {v}"
            )));
        }
        if self.metal_flip > 1.0 || self.highlight_leak > 1.0 || self.flip_block == 0 {
            return Err(Error::input(
                "simulated predictor: metal flip and highlight leak must lie in [0, 1], the flip block be >= 1 px",
            ));
        }
        Ok(())
    }

    /// The simulated predictions of every view of `scene`, on the scene's grids.
    pub fn predict(&self, scene: &Scene) -> Result<Predictions> {
        self.check()?;
        let get = |m: Modality| {
            scene.truth.get(m).ok_or_else(|| {
                Error::input(format!(
                    "the simulated predictor needs the true {} maps of the scene",
                    m.name()
                ))
            })
        };
        let (albedo, rough, metal) = (
            get(Modality::Albedo)?,
            get(Modality::Roughness)?,
            get(Modality::Metallic)?,
        );
        let n = scene.width * scene.height;
        let maps: Vec<[Map; 3]> = (0..scene.num_views())
            .into_par_iter()
            .map(|i| {
                let view_seed = mix64(self.seed ^ hash_str(&scene.views[i].name));
                let mut r = SplitMix64::new(view_seed);
                let gain = (self.gain_spread * r.next_normal()).exp();
                let cast: [f64; 3] =
                    std::array::from_fn(|_| (self.cast_spread * r.next_normal()).exp());
                let offset = self.roughness_offset * r.next_normal();
                let depth = &scene.depth[i * n..(i + 1) * n];
                let (a, img) = (&albedo[i], &scene.images[i]);
                let shading: Vec<f32> = (0..n)
                    .map(|p| {
                        lum(&img.data[p * 3..p * 3 + 3])
                            / lum(&a.data[p * 3..p * 3 + 3]).max(LUM_FLOOR)
                    })
                    .collect();
                let mut surface: Vec<f32> = (0..n)
                    .filter(|&p| depth[p] > 0.0)
                    .map(|p| shading[p])
                    .collect();
                let med = median(&mut surface).unwrap_or(1.0).max(1e-6);
                let mut out = [a.clone(), rough[i].clone(), metal[i].clone()];
                let noise = |r: &mut SplitMix64| (self.noise * r.next_normal()) as f32;
                for p in 0..n {
                    let s = if depth[p] > 0.0 {
                        shading[p] / med
                    } else {
                        1.0
                    };
                    let leak = (s as f64).max(1e-6).powf(self.shading_leak);
                    for (v, c) in out[0].data[p * 3..p * 3 + 3].iter_mut().zip(cast) {
                        *v = ((*v as f64 * gain * c * leak) as f32 + noise(&mut r)).clamp(0.0, 1.0);
                    }
                    let h = ((s as f64).max(1e-6).log2() / 2.0).clamp(0.0, 1.0);
                    let v = &mut out[1].data[p];
                    *v = ((*v as f64 * (1.0 - self.highlight_leak * h) + offset) as f32
                        + noise(&mut r))
                    .clamp(0.0, 1.0);
                    let (x, y) = (p % scene.width, p / scene.width);
                    let block = ((y / self.flip_block) as u64) << 32 | (x / self.flip_block) as u64;
                    let flip = ((mix64(view_seed ^ mix64(block)) >> 11) as f64
                        / (1u64 << 53) as f64)
                        < self.metal_flip;
                    let v = &mut out[2].data[p];
                    let m = if flip { 1.0 - *v } else { *v };
                    *v = (m + noise(&mut r)).clamp(0.0, 1.0);
                }
                out
            })
            .collect();
        let mut p = Predictions {
            views: scene.views.clone(),
            grids_assumed: false,
            maps: [Some(Vec::new()), Some(Vec::new()), Some(Vec::new())],
        };
        for view_maps in maps {
            for (list, map) in p.maps.iter_mut().zip(view_maps) {
                list.as_mut().expect("set above").push(map);
            }
        }
        Ok(p)
    }
}
