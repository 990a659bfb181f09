//! The consensus loss of eq. 3: L = sum_v w_v * rho(Y_hat(u_v) - s_v), rho the Huber loss with
//! threshold delta_H = 1 summed over the modality's channels, Y_hat read bilinearly at the
//! target pixels.

use tch::{Kind, Tensor};

use crate::error::{Error, Result};

/// Huber threshold delta_H (paper section 3.4).
pub const HUBER_DELTA: f64 = 1.0;

/// The targets of one modality in one view, as tensors on the device of the decoded maps.
#[derive(Debug)]
pub struct ViewTargets {
    /// (u, v) pixel coordinates on the decoded (processing) grid, pixel centres at integers,
    /// [T, 2] f32.
    pub pixel: Tensor,
    /// Target values s_v, [T, C] f32 (linear).
    pub value: Tensor,
    /// Weights w_v, `[T]` f32.
    pub weight: Tensor,
}

impl ViewTargets {
    /// Builds the tensors from flat host arrays (`pixel` T x 2, `value` T x C, `weight` T).
    pub fn new(
        pixel: &[[f32; 2]],
        value: &[f32],
        weight: &[f32],
        device: tch::Device,
    ) -> Result<Self> {
        let t = weight.len();
        if pixel.len() != t || (t > 0 && (value.is_empty() || !value.len().is_multiple_of(t))) {
            return Err(Error::Input(format!(
                "targets: {} pixels, {} values and {t} weights do not line up",
                pixel.len(),
                value.len()
            )));
        }
        let c = value.len().checked_div(t).unwrap_or(1).max(1) as i64;
        let flat: Vec<f32> = pixel.iter().flatten().copied().collect();
        Ok(Self {
            pixel: Tensor::from_slice(&flat)
                .reshape([t as i64, 2])
                .to_device(device),
            value: Tensor::from_slice(value)
                .reshape([t as i64, c])
                .to_device(device),
            weight: Tensor::from_slice(weight).to_device(device),
        })
    }

    /// The same tensors, shared.
    pub fn shallow_clone(&self) -> Self {
        Self {
            pixel: self.pixel.shallow_clone(),
            value: self.value.shallow_clone(),
            weight: self.weight.shallow_clone(),
        }
    }

    /// Number of targets.
    pub fn len(&self) -> i64 {
        self.weight.size()[0]
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Bilinear reads of `map` [1, C, H, W] at `pixel` [T, 2] (u = column, v = row, centres at
/// integers; coordinates past the border read the border) -> [T, C]. Differentiable in `map`.
pub fn sample_bilinear(map: &Tensor, pixel: &Tensor) -> Tensor {
    let s = map.size();
    let (h, w) = (s[2] as f64, s[3] as f64);
    // grid_sample with align_corners = false: x_norm = (2u + 1) / W - 1.
    let u = (pixel.select(1, 0) * 2.0 + 1.0) / w - 1.0;
    let v = (pixel.select(1, 1) * 2.0 + 1.0) / h - 1.0;
    let grid = Tensor::stack(&[u, v], -1)
        .view([1, 1, -1, 2])
        .to_kind(map.kind());
    // interpolation 0 = bilinear, padding 1 = border.
    let out = map.grid_sampler(&grid, 0, 1, false);
    out.squeeze_dim(0).squeeze_dim(1).transpose(0, 1)
}

/// Eq. 3 for one modality: sum over targets of w * sum over channels of Huber(Y_hat - s).
/// `map` [1, C, H, W] holds the decoded, linear prediction.
pub fn consensus_loss(map: &Tensor, targets: &ViewTargets) -> Tensor {
    if targets.is_empty() {
        return map.sum(Kind::Float) * 0.0;
    }
    let y = sample_bilinear(map, &targets.pixel).to_kind(Kind::Float);
    let rho = y.huber_loss(&targets.value, tch::Reduction::None, HUBER_DELTA);
    (rho.sum_dim_intlist(1, false, Kind::Float) * &targets.weight).sum(Kind::Float)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn bilinear_reads_and_huber_by_hand() {
        // A 2 x 2 map [[0, 1], [2, 3]]: the centre (0.5, 0.5) reads 1.5; (1, 0) reads 1; a point
        // past the left border reads the border column.
        let map = Tensor::from_slice(&[0f32, 1.0, 2.0, 3.0]).reshape([1, 1, 2, 2]);
        let pixel = Tensor::from_slice(&[0.5f32, 0.5, 1.0, 0.0, -3.0, 1.0]).reshape([3, 2]);
        let y = Vec::<f32>::try_from(sample_bilinear(&map, &pixel).flatten(0, -1)).unwrap();
        assert_eq!(y, [1.5, 1.0, 2.0]);
        // Huber (delta 1): 0.5 r^2 for |r| <= 1, |r| - 0.5 beyond. Residuals 0.5 and -2.
        let t = ViewTargets::new(
            &[[0.5, 0.5], [1.0, 0.0]],
            &[1.0, 3.0],
            &[2.0, 0.5],
            Device::Cpu,
        )
        .unwrap();
        let loss = f64::try_from(consensus_loss(&map, &t)).unwrap();
        let want = 2.0 * 0.5 * 0.25 + 0.5 * (2.0 - 0.5);
        assert!((loss - want).abs() < 1e-6, "{loss} vs {want}");
    }

    #[test]
    fn targets_must_line_up() {
        assert!(ViewTargets::new(&[[0.0, 0.0]], &[], &[1.0], Device::Cpu).is_err());
        assert!(ViewTargets::new(&[[0.0, 0.0]], &[1.0, 2.0], &[1.0, 1.0], Device::Cpu).is_err());
        let empty = ViewTargets::new(&[], &[], &[], Device::Cpu).unwrap();
        assert!(empty.is_empty());
        let map = Tensor::ones([1, 1, 2, 2], (tch::Kind::Float, Device::Cpu));
        assert_eq!(f64::try_from(consensus_loss(&map, &empty)).unwrap(), 0.0);
    }
}
