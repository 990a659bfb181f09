//! The sRGB transfer curve (IEC 61966-2-1), both ways.

/// Decodes an sRGB-encoded value to linear with the exact IEC 61966-2-1 piecewise curve (the
/// linear toe matters: a pure 2.2 power would shift dark albedo by several percent).
pub fn srgb_to_linear(x: f32) -> f32 {
    let x = x as f64;
    let y = if x <= 0.04045 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    };
    y as f32
}

/// Encodes a linear value to sRGB with the exact IEC 61966-2-1 piecewise curve, the inverse of
/// [`srgb_to_linear`].
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = x as f64;
    let y = if x <= 0.0031308 {
        x * 12.92
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    y as f32
}
