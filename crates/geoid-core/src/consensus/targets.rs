//! Outlier rejection and weights of the guidance targets (section 3.3, `docs/method.md` phase 2
//! steps 7-8).

/// Default outlier multiple k: a visible pair deviating by more than k sigma gets no target.
pub const OUTLIER_K: f64 = 3.0;
/// Default floor on sigma, so a voxel where all views agree gets a finite weight.
pub const SIGMA_FLOOR: f64 = 0.01;

/// How the targets of a view are represented.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TargetForm {
    /// One target per prediction pixel: the visible voxels whose projections round to that pixel
    /// merged into one target at the pixel centre, with the weighted mean value and the summed
    /// weight. The models' outputs lie in `[0, 1]`, so |residual| <= 1 = delta_H and the Huber
    /// loss is exactly quadratic there: the merged target gives the same loss as its voxels up to
    /// where inside the pixel they land (for values outside `[0, 1]` it is the quadratic part). Keeps the target count at most the pixel count: with many
    /// views voxels shrink below a pixel and the literal form grows with views squared.
    Pixel,
    /// The literal reading: one target per visible voxel at its sub-pixel projection.
    Voxel,
}

impl std::str::FromStr for TargetForm {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "pixel" => Ok(TargetForm::Pixel),
            "voxel" => Ok(TargetForm::Voxel),
            _ => Err(format!("unknown target form `{s}` (pixel, voxel)")),
        }
    }
}

/// The view-count term ln(1 + |V(v)|) shared by the observation and target weights.
pub fn view_term(n_views: u32) -> f64 {
    (1.0 + n_views as f64).ln()
}

/// Observation weight in the weighted median: `w_j = c_j ln(1 + |V(v)|)`, given the voxel's
/// [`view_term`] (one logarithm per voxel, not per observation).
pub fn observation_weight(conf: f32, view_term: f64) -> f32 {
    (conf as f64 * view_term) as f32
}

/// Half-width of the band a view's value must stay in around the consensus to get a target:
/// `k max(sigma, floor)`.
pub fn outlier_band(sigma: f32, k: f64, floor: f64) -> f32 {
    (k * (sigma as f64).max(floor)) as f32
}

/// The channels (bit `c` for channel `c`) in which a view's own value leaves the band (from
/// [`outlier_band`]) around the consensus; a pair is an outlier of a modality when any of the
/// modality's channels is set. A non-finite value (a hole in the prediction) is always outside.
/// One mask for all channels at once, without branches: the target pass tests every visible
/// pair, hundreds of millions at 100+ views.
#[inline]
pub fn outlier_channels(value: &[f32], consensus: &[f32], band: &[f32]) -> u32 {
    value
        .iter()
        .zip(consensus)
        .zip(band)
        .enumerate()
        .fold(0, |mask, (c, ((&y, &s), &b))| {
            mask | ((!y.is_finite() | ((y - s).abs() > b)) as u32) << c
        })
}

/// Target weight `ln(1 + |V(v)|) / max(mean sigma, floor)`.
pub fn target_weight(n_views: u32, sigma: &[f32], floor: f64) -> f32 {
    let mean = sigma.iter().map(|&s| s as f64).sum::<f64>() / sigma.len().max(1) as f64;
    (view_term(n_views) / mean.max(floor)) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_by_hand() {
        // 3 views: ln 4 = 1.3862944; confidence 2 -> 2.7725887.
        assert!((observation_weight(2.0, view_term(3)) - 2.772_588_7).abs() < 1e-6);
        // Sigmas 0.1, 0.2, 0.3 -> mean 0.2 -> ln 4 / 0.2 = 6.931472.
        assert!((target_weight(3, &[0.1, 0.2, 0.3], 0.01) - 6.931_472).abs() < 1e-5);
        // All agree (sigma 0): the floor 0.01 gives ln 4 / 0.01 = 138.62944.
        assert!((target_weight(3, &[0.0], 0.01) - 138.629_44).abs() < 1e-3);
    }

    #[test]
    fn outlier_rule_by_hand() {
        // sigma 0.1, k 3 -> band 0.3 around 0.5.
        let band = [outlier_band(0.1, 3.0, 0.01)];
        assert!((band[0] - 0.3).abs() < 1e-7);
        assert_eq!(outlier_channels(&[0.79], &[0.5], &band), 0);
        assert_eq!(outlier_channels(&[0.81], &[0.5], &band), 1);
        // Per channel: the third is off by 0.04 > 3 * max(0.0, 0.01) = 0.03, the first by
        // 0.61 > 0.6; a NaN is always outside, an infinite band holds any finite value.
        let band = [0.2, 0.2, 0.0].map(|s| outlier_band(s, 3.0, 0.01));
        let mid = [0.5; 3];
        assert_eq!(outlier_channels(&[0.5, 0.5, 0.54], &mid, &band), 0b100);
        assert_eq!(outlier_channels(&[0.5, 0.5, 0.52], &mid, &band), 0);
        assert_eq!(outlier_channels(&[1.11, f32::NAN, 0.5], &mid, &band), 0b011);
        let open = [f32::INFINITY; 3];
        assert_eq!(
            outlier_channels(&[-9.0, 0.5, f32::INFINITY], &mid, &open),
            0b100
        );
    }
}
