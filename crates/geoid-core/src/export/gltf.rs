//! Per-view textures packed as glTF 2.0's metallic-roughness material samples them, so a view's
//! maps drop into any PBR tool (Blender, three.js, Unreal) without channel shuffling.
//!
//! glTF 2.0 (section 3.9.2, "Metallic-Roughness Material"): `baseColorTexture` holds sRGB-encoded
//! RGB (the transfer function is applied, the texture is colour data); `metallicRoughnessTexture`
//! holds linear values, roughness in G and metalness in B (R is unused); `occlusionTexture`
//! reads R. The common packing of the last two into one ORM file is written: R occlusion = 1
//! (no occlusion is estimated), G roughness, B metallic, linear. Maps are on each view's original
//! image (see [`materials`](super::materials)).

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use super::materials::on_image;
use crate::error::{Error, Result};
use crate::io::image::{write_png, PngBits};
use crate::map::Map;
use crate::predictions::{Modality, Predictions};

/// What [`write_gltf_textures`] wrote.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GltfSummary {
    /// One `(base colour, ORM)` file pair per view.
    pub files: Vec<(PathBuf, PathBuf)>,
}

/// The ORM map of a view: R = 1, G = roughness, B = metallic, from two 1-channel maps of one
/// size.
pub fn pack_orm(roughness: &Map, metallic: &Map) -> Map {
    let data = roughness
        .data
        .iter()
        .zip(&metallic.data)
        .flat_map(|(&r, &m)| [1.0, r, m])
        .collect();
    Map {
        width: roughness.width,
        height: roughness.height,
        channels: 3,
        data,
    }
}

/// Writes `<dir>/<view>_baseColor.png` (sRGB-encoded RGB) and `<dir>/<view>_orm.png` (linear
/// RGB, see the module docs) for every view of `p`, which needs all three modalities.
pub fn write_gltf_textures(dir: &Path, p: &Predictions, bits: PngBits) -> Result<GltfSummary> {
    let (Some(albedo), Some(rough), Some(metal)) = (
        p.get(Modality::Albedo),
        p.get(Modality::Roughness),
        p.get(Modality::Metallic),
    ) else {
        let missing: Vec<&str> = Modality::ALL
            .iter()
            .filter(|m| p.get(**m).is_none())
            .map(|m| m.name())
            .collect();
        return Err(Error::input(format!(
            "glTF textures need albedo, roughness and metallic; the predictions lack {missing:?}"
        )));
    };
    let files = p
        .views
        .par_iter()
        .enumerate()
        .map(|(i, v)| {
            let base = dir.join(format!("{}_baseColor.png", v.name));
            let orm = dir.join(format!("{}_orm.png", v.name));
            write_png(&base, &on_image(&albedo[i], v), bits, true)?;
            let packed = pack_orm(&on_image(&rough[i], v), &on_image(&metal[i], v));
            write_png(&orm, &packed, bits, false)?;
            Ok((base, orm))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(GltfSummary { files })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::testing;
    use crate::io::image::{linear_to_srgb, read_image};

    #[test]
    fn orm_holds_occlusion_roughness_metallic_in_rgb() {
        let p = testing::padded();
        let dir = tempfile::tempdir().unwrap();
        let s = write_gltf_textures(dir.path(), &p, PngBits::Sixteen).unwrap();
        assert_eq!(s.files.len(), 1);
        let orm = read_image(&dir.path().join("a_orm.png")).unwrap();
        assert_eq!((orm.width, orm.height, orm.channels), (4, 2, 3));
        // Image pixel (2, 0) is grid (2, 1): roughness 0.5, metallic 0.25, linear, 16-bit.
        assert_eq!(orm.pixel(2, 0), [1.0, 32768.0 / 65535.0, 16384.0 / 65535.0]);
        let base = read_image(&dir.path().join("a_baseColor.png")).unwrap();
        let want = [0.5f32, 0.25, 0.5].map(|v| (linear_to_srgb(v) * 65535.0).round() / 65535.0);
        assert_eq!(base.pixel(2, 0), want);

        let mut partial = p.clone();
        partial.maps[2] = None;
        let err = write_gltf_textures(dir.path(), &partial, PngBits::Eight)
            .unwrap_err()
            .to_string();
        assert!(err.contains("metallic"), "{err}");
    }
}
