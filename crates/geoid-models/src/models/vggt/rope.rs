//! 2D rotary position embedding (`vggt/layers/rope.py`, `RotaryPositionEmbedding2D` and
//! `PositionGetter`): the first half of the head dim rotates with the token's row, the second
//! half with its column; within each half, rotate-half (not interleaved) with
//! `inv_freq = freq^(-arange(0, d, 2) / d)`, d = head_dim / 2, and the angles repeated twice.

use tch::{Device, Kind, Tensor};

/// cos/sin per token for both axes, [N, head_dim / 2] each, broadcast over batch and heads.
#[derive(Debug)]
pub struct RopeTables {
    cos_y: Tensor,
    sin_y: Tensor,
    cos_x: Tensor,
    sin_x: Tensor,
}

/// Positions of a frame's tokens [specials + hp * wp, 2] (row, col), int64: (0, 0) for the
/// `specials` camera/register tokens, (row + 1, col + 1) for the patches in row-major order.
pub fn frame_positions(specials: i64, hp: i64, wp: i64, device: Device) -> Tensor {
    let opts = (Kind::Int64, device);
    let rows = Tensor::arange(hp, opts)
        .unsqueeze(1)
        .expand([hp, wp], false)
        .reshape([-1]);
    let cols = Tensor::arange(wp, opts)
        .unsqueeze(0)
        .expand([hp, wp], false)
        .reshape([-1]);
    let patches = Tensor::stack(&[rows, cols], 1) + 1;
    Tensor::cat(&[Tensor::zeros([specials, 2], opts), patches], 0)
}

impl RopeTables {
    /// Tables for `positions` [N, 2] (int64) and heads of `head_dim`, in `kind`.
    pub fn new(positions: &Tensor, head_dim: i64, freq: f64, kind: Kind) -> Self {
        let d = head_dim / 2;
        let device = positions.device();
        let exponents = Tensor::arange_start_step(0, d, 2, (Kind::Int64, device))
            .to_kind(Kind::Float)
            / d as f64;
        let inv_freq = Tensor::from(freq)
            .to_kind(Kind::Float)
            .to_device(device)
            .pow(&exponents)
            .reciprocal();
        let table = |axis: i64| {
            let p = positions.select(1, axis).to_kind(Kind::Float);
            let angles = p.unsqueeze(1) * inv_freq.unsqueeze(0);
            let angles = Tensor::cat(&[&angles, &angles], -1).to_kind(kind);
            (angles.cos(), angles.sin())
        };
        let (cos_y, sin_y) = table(0);
        let (cos_x, sin_x) = table(1);
        Self {
            cos_y,
            sin_y,
            cos_x,
            sin_x,
        }
    }

    /// The same tables for `times` copies of the token sequence one after another (global
    /// attention over all frames).
    pub fn repeat(&self, times: i64) -> Self {
        let r = |t: &Tensor| t.repeat([times, 1]);
        Self {
            cos_y: r(&self.cos_y),
            sin_y: r(&self.sin_y),
            cos_x: r(&self.cos_x),
            sin_x: r(&self.sin_x),
        }
    }

    /// Rotates q or k [B, heads, N, head_dim].
    pub fn apply(&self, t: &Tensor) -> Tensor {
        let halves = t.chunk(2, -1);
        let one = |x: &Tensor, cos: &Tensor, sin: &Tensor| {
            let parts = x.chunk(2, -1);
            let rotated = Tensor::cat(&[-&parts[1], parts[0].shallow_clone()], -1);
            x * cos + rotated * sin
        };
        Tensor::cat(
            &[
                one(&halves[0], &self.cos_y, &self.sin_y),
                one(&halves[1], &self.cos_x, &self.sin_x),
            ],
            -1,
        )
    }
}
