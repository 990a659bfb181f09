//! COLMAP's binary model (`cameras.bin`, `images.bin`, `points3D.bin`), written beside the text
//! one because the 3DGS loaders (Relightable 3DGS, MatSpray, graphdeco's `dataset_readers.py`)
//! try `sparse/0/*.bin` first and fall back to `.txt` only when reading it fails.
//!
//! Layout as COLMAP's `WriteCamerasBinary`, `WriteImagesBinary` and `WritePoints3DBinary`
//! (`src/colmap/scene/reconstruction_io.cc`) write it, little-endian throughout, and as
//! [`colmap::read`](crate::geometry::colmap::read) reads it back:
//! - cameras: u64 count; per camera u32 id, i32 model id (1 = `PINHOLE`), u64 width, u64
//!   height, f64 `fx fy cx cy`;
//! - images: u64 count; per image u32 id, f64 `qw qx qy qz tx ty tz`, u32 camera id, the name
//!   NUL-terminated, u64 number of 2-D points (0: the export has no feature tracks);
//! - points: u64 count; per point u64 id, f64 `x y z`, u8 `r g b`, f64 error (0), u64 track
//!   length (0).

use std::io::Write;
use std::path::Path;

use super::cameras::Pinhole;
use super::points::Selected;
use crate::error::Result;
use crate::geometry::Geometry;
use crate::io::atomic::write_atomic;

/// COLMAP's model id of `PINHOLE` (`src/colmap/sensor/models.h`).
const PINHOLE_ID: i32 = 1;

/// Writes the three binary files of the model into `dir`, atomically each.
pub(super) fn write(
    dir: &Path,
    g: &Geometry,
    pinholes: &[Pinhole],
    names: &[String],
    points: &Selected,
) -> Result<()> {
    write_atomic(&dir.join("cameras.bin"), |w| {
        w.write_all(&(pinholes.len() as u64).to_le_bytes())?;
        for (i, (p, v)) in pinholes.iter().zip(&g.views).enumerate() {
            w.write_all(&(i as u32 + 1).to_le_bytes())?;
            w.write_all(&PINHOLE_ID.to_le_bytes())?;
            w.write_all(&u64::from(v.image_width).to_le_bytes())?;
            w.write_all(&u64::from(v.image_height).to_le_bytes())?;
            p.k.iter().try_for_each(|x| w.write_all(&x.to_le_bytes()))?;
        }
        Ok(())
    })?;
    write_atomic(&dir.join("images.bin"), |w| {
        w.write_all(&(pinholes.len() as u64).to_le_bytes())?;
        for (i, (p, name)) in pinholes.iter().zip(names).enumerate() {
            let id = i as u32 + 1;
            w.write_all(&id.to_le_bytes())?;
            p.q.iter()
                .chain(&p.t)
                .try_for_each(|x| w.write_all(&x.to_le_bytes()))?;
            w.write_all(&id.to_le_bytes())?;
            w.write_all(name.as_bytes())?;
            w.write_all(&[0])?;
            w.write_all(&0u64.to_le_bytes())?;
        }
        Ok(())
    })?;
    write_atomic(&dir.join("points3D.bin"), |w| {
        w.write_all(&(points.pos.len() as u64).to_le_bytes())?;
        for (i, (p, c)) in points.pos.iter().zip(&points.rgb).enumerate() {
            w.write_all(&(i as u64 + 1).to_le_bytes())?;
            p.iter()
                .try_for_each(|&x| w.write_all(&f64::from(x).to_le_bytes()))?;
            w.write_all(c)?;
            w.write_all(&0f64.to_le_bytes())?;
            w.write_all(&0u64.to_le_bytes())?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::super::{testing, write_colmap, ColmapExport};
    use crate::geometry::{colmap, Geometry};

    /// [`testing::hand`] at depth 2 everywhere.
    fn hand() -> Geometry {
        testing::hand(vec![2.0; 8])
    }

    #[test]
    fn binary_and_text_models_read_back_as_the_same_hand_camera() {
        let g = hand();
        let dir = tempfile::tempdir().unwrap();
        let model = dir.path().join("sparse");
        write_colmap(&model, &g, &ColmapExport::default()).unwrap();
        for f in ["cameras", "images", "points3D"] {
            assert!(model.join(format!("{f}.bin")).is_file(), "{f}.bin");
            assert!(model.join(format!("{f}.txt")).is_file(), "{f}.txt");
        }
        // cameras.bin: count 1, id 1, PINHOLE (1), 4 x 2, then fx fy cx cy = 2, 3, 1.5 + 0.5,
        // 0.5 + 0.5 (COLMAP's pixel centres at +0.5): 8 + 4 + 4 + 8 + 8 + 4 * 8 = 64 bytes.
        let bytes = std::fs::read(model.join("cameras.bin")).unwrap();
        assert_eq!(bytes.len(), 64);
        let f64_at = |i: usize| f64::from_le_bytes(bytes[i..i + 8].try_into().unwrap());
        assert_eq!(u64::from_le_bytes(bytes[..8].try_into().unwrap()), 1);
        assert_eq!(i32::from_le_bytes(bytes[12..16].try_into().unwrap()), 1);
        let u64_at = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().unwrap());
        assert_eq!((u64_at(16), u64_at(24)), (4, 2));
        assert_eq!(
            [f64_at(32), f64_at(40), f64_at(48), f64_at(56)],
            [2.0, 3.0, 2.0, 1.0]
        );

        let depth = dir.path().join("stereo/depth_maps");
        let from_bin = colmap::read(&model, &depth).unwrap();
        // Without the .bin files the reader takes the text model.
        for f in ["cameras", "images", "points3D"] {
            std::fs::remove_file(model.join(format!("{f}.bin"))).unwrap();
        }
        let from_text = colmap::read(&model, &depth).unwrap();
        for back in [&from_bin, &from_text] {
            assert_eq!(back.views, g.views);
            let (a, b) = (&back.cameras[0], &g.cameras[0]);
            assert_eq!(a.intrinsic, b.intrinsic);
            let worst = a
                .extrinsic
                .iter()
                .flatten()
                .zip(b.extrinsic.iter().flatten())
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-12, "{worst}");
            assert_eq!(back.depth, g.depth);
        }
    }

    #[test]
    fn points_bin_holds_each_point_with_its_colour() {
        let g = hand();
        let dir = tempfile::tempdir().unwrap();
        let sum = write_colmap(dir.path(), &g, &ColmapExport::default()).unwrap();
        let bytes = std::fs::read(dir.path().join("points3D.bin")).unwrap();
        // Per point: id, x y z, r g b, error, track length = 8 + 24 + 3 + 8 + 8 = 51 bytes.
        assert_eq!(bytes.len(), 8 + 51 * sum.points);
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap());
        assert_eq!(n as usize, sum.points);
        let text = std::fs::read_to_string(dir.path().join("points3D.txt")).unwrap();
        let first: Vec<f32> = text
            .lines()
            .find(|l| !l.starts_with('#'))
            .unwrap()
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
        let f = |i: usize| f64::from_le_bytes(bytes[i..i + 8].try_into().unwrap());
        assert_eq!(u64::from_le_bytes(bytes[8..16].try_into().unwrap()), 1);
        assert_eq!(first[0], 1.0);
        let xyz = [f(16), f(24), f(32)].map(|v| v as f32);
        assert_eq!(xyz, [first[1], first[2], first[3]]);
        assert_eq!(&bytes[40..43], &[128, 128, 128]);
    }
}
