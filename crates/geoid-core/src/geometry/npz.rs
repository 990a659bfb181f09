//! Reader of the `predictions.npz` that the reference VGGT demo writes.
//!
//! The demo converts the model's outputs to NumPy, squeezes the batch dimension and calls
//! `np.savez(path, **predictions)`, so the archive holds `extrinsic` `[S, 3, 4]`
//! (camera-from-world, OpenCV), `intrinsic` `[S, 3, 3]` (pixels of the model's grid), `depth`
//! `[S, H, W, 1]`, `depth_conf` `[S, H, W]`, `world_points` `[S, H, W, 3]`, `world_points_conf`
//! `[S, H, W]`, usually `images` `[S, 3, H, W]`, and whatever else the demo added (`pose_enc`,
//! `world_points_from_depth`, ...), which is ignored. Files saved without the squeeze (a
//! leading batch dimension of 1) are accepted too.
//!
//! Such a file says nothing about the original images, so views are assumed to cover their
//! whole image at grid resolution and are named `view_000`, `view_001`, ... (with a warning).
//! Where views must be matched with other files by image name, a `geometry.safetensors`, which
//! carries the real `views`, is the better input.

use std::path::Path;

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::io::npy::{open_npz, NpyArray, NpzArchive};
use crate::io::views::parse_views;

/// Reads a VGGT `predictions.npz`.
///
/// When `world_points` or `world_points_conf` is missing (some exports keep only the depth
/// head), the points are made by unprojecting `depth` with the cameras, with `depth_conf` as
/// their confidence, and a warning says so.
pub fn read(path: &Path) -> Result<Geometry> {
    let mut npz = open_npz(path)?;
    // `depth_conf` fixes S, H and W: unlike `depth` ([S,H,W,1] or [S,H,W]) its rank alone tells
    // whether a batch dimension is present.
    let depth_conf = required(&mut npz, "depth_conf")?;
    let (s, h, w) = match depth_conf.shape.as_slice() {
        &[s, h, w] | &[1, s, h, w] => (s, h, w),
        other => {
            return Err(Error::format(
                path,
                format!(
                    "array `depth_conf` has shape {other:?}, expected [S, H, W] (or [1, S, H, W])"
                ),
            ))
        }
    };
    let grid = format!("S={s}, H={h}, W={w} from `depth_conf`");
    let depth = required(&mut npz, "depth")?;
    check(
        path,
        "depth",
        &depth.shape,
        &[&[s, h, w, 1], &[s, h, w]],
        &grid,
    )?;
    let extrinsic = required(&mut npz, "extrinsic")?;
    check(path, "extrinsic", &extrinsic.shape, &[&[s, 3, 4]], &grid)?;
    let intrinsic = required(&mut npz, "intrinsic")?;
    check(path, "intrinsic", &intrinsic.shape, &[&[s, 3, 3]], &grid)?;
    if let Some(shape) = npz.shape("images")? {
        check(
            path,
            "images",
            &shape,
            &[&[s, 3, h, w], &[s, h, w, 3]],
            &grid,
        )?;
    }
    let cameras: Vec<Camera> = (0..s)
        .map(|i| {
            Camera::from_f32(
                &extrinsic.data[i * 12..(i + 1) * 12],
                &intrinsic.data[i * 9..(i + 1) * 9],
            )
        })
        .collect();
    let views = parse_views(path, None, s, w, h)?.views;

    let g = if npz.contains("world_points") && npz.contains("world_points_conf") {
        let world_points = required(&mut npz, "world_points")?;
        check(
            path,
            "world_points",
            &world_points.shape,
            &[&[s, h, w, 3]],
            &grid,
        )?;
        let world_points_conf = required(&mut npz, "world_points_conf")?;
        check(
            path,
            "world_points_conf",
            &world_points_conf.shape,
            &[&[s, h, w]],
            &grid,
        )?;
        Geometry {
            views,
            width: w,
            height: h,
            world_points: world_points.data.into(),
            world_points_conf: world_points_conf.data.into(),
            depth: depth.data.into(),
            depth_conf: depth_conf.data.into(),
            cameras,
        }
    } else {
        tracing::warn!(
            "{}: no `world_points` and `world_points_conf`; unprojecting `depth` with the cameras \
             instead, with `depth_conf` as the point confidence",
            path.display()
        );
        Geometry::from_depth(views, w, h, depth.data, Some(depth_conf.data), cameras)
    };
    g.validate()
        .map_err(|e| Error::format(path, e.to_string()))?;
    Ok(g)
}

/// Reads an array that must be present, naming the keys that are when it is not (a wrong file
/// is then obvious at a glance).
fn required(npz: &mut NpzArchive, key: &str) -> Result<NpyArray> {
    match npz.read(key)? {
        Some(a) => Ok(a),
        None => Err(Error::format(
            npz.path(),
            format!(
                "has no array `{key}`; a VGGT predictions.npz holds extrinsic, intrinsic, depth, \
                 depth_conf, world_points, world_points_conf (this one holds: {})",
                npz.names().join(", ")
            ),
        )),
    }
}

/// Checks a shape against the accepted alternatives, each also with a leading batch dimension of
/// 1. Dropping a leading 1 does not move any value in C order, so the data need no change.
fn check(path: &Path, key: &str, shape: &[usize], accepted: &[&[usize]], grid: &str) -> Result<()> {
    let unbatched = match shape {
        [1, rest @ ..] => Some(rest),
        _ => None,
    };
    if accepted
        .iter()
        .any(|a| shape == *a || unbatched.is_some_and(|u| u == *a))
    {
        return Ok(());
    }
    let want: Vec<String> = accepted.iter().map(|a| format!("{a:?}")).collect();
    Err(Error::format(
        path,
        format!(
            "array `{key}` has shape {shape:?}, expected {} ({grid}; a leading batch dimension of 1 is also accepted)",
            want.join(" or ")
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::npy::tests::{f4, npy, write_npz};

    const S: usize = 2;
    const H: usize = 2;
    const W: usize = 3;

    fn arr(shape: &[usize], data: &[f32]) -> Vec<u8> {
        assert_eq!(shape.iter().product::<usize>(), data.len());
        npy("<f4", false, shape, &f4(data), 1)
    }

    /// View 0 at the origin, view 1 moved by t = (1, 0, 0) (camera-from-world).
    fn cameras() -> (Vec<f32>, Vec<f32>) {
        let mut e = Vec::new();
        let mut k = Vec::new();
        for i in 0..S {
            e.extend_from_slice(&[
                1.0, 0.0, 0.0, i as f32, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ]);
            k.extend_from_slice(&[10.0, 0.0, 1.0, 0.0, 10.0, 0.5, 0.0, 0.0, 1.0]);
        }
        (e, k)
    }

    fn ramp(n: usize, start: f32) -> Vec<f32> {
        (0..n).map(|i| start + i as f32).collect()
    }

    /// A demo-like archive: batch dim squeezed except on `world_points` and `images`, plus an
    /// extra key that must be ignored.
    fn members() -> Vec<(&'static str, Vec<u8>)> {
        let n = S * H * W;
        let (e, k) = cameras();
        vec![
            ("extrinsic", arr(&[S, 3, 4], &e)),
            ("intrinsic", arr(&[S, 3, 3], &k)),
            ("depth", arr(&[S, H, W, 1], &ramp(n, 1.0))),
            ("depth_conf", arr(&[S, H, W], &ramp(n, 2.0))),
            ("world_points", arr(&[1, S, H, W, 3], &ramp(n * 3, 0.0))),
            ("world_points_conf", arr(&[S, H, W], &ramp(n, 5.0))),
            ("images", arr(&[1, S, 3, H, W], &vec![0.5; n * 3])),
            ("pose_enc", arr(&[S, 9], &[0.0; S * 9])),
        ]
    }

    #[test]
    fn reads_demo_predictions_stored_and_deflated() {
        let dir = tempfile::tempdir().unwrap();
        for deflate in [false, true] {
            let path = dir.path().join("predictions.npz");
            write_npz(&path, &members(), deflate);
            let g = read(&path).unwrap();
            assert_eq!((g.num_views(), g.width, g.height), (S, W, H));
            assert_eq!(g.views[1].name, "view_001");
            assert_eq!(
                (g.views[1].image_width, g.views[1].scale_x),
                (W as u32, 1.0)
            );
            // Point of view 1, row 1, column 2: flat pixel 6 + 3 + 2 = 11 -> values 33, 34, 35.
            let i = (H * W + W + 2) * 3;
            assert_eq!(&g.world_points[i..i + 3], &[33.0, 34.0, 35.0]);
            assert_eq!(g.world_points_conf[11], 16.0);
            assert_eq!((g.depth[11], g.depth_conf[11]), (12.0, 13.0));
            assert_eq!(g.cameras[1].extrinsic[0][3], 1.0);
            assert_eq!(g.cameras[1].intrinsic[1][2], 0.5);
        }
    }

    #[test]
    fn missing_key_and_bad_shape_name_file_key_and_shapes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("predictions.npz");
        let mut m = members();
        m.retain(|(k, _)| *k != "intrinsic");
        write_npz(&path, &m, false);
        let err = read(&path).unwrap_err().to_string();
        assert!(
            err.contains("predictions.npz") && err.contains("no array `intrinsic`"),
            "{err}"
        );
        assert!(
            err.contains("this one holds: depth, depth_conf, extrinsic"),
            "{err}"
        );

        let mut m = members();
        m[4].1 = arr(&[S, W, H, 3], &ramp(S * H * W * 3, 0.0));
        write_npz(&path, &m, false);
        let err = read(&path).unwrap_err().to_string();
        assert!(
            err.contains("array `world_points` has shape [2, 3, 2, 3], expected [2, 2, 3, 3]"),
            "{err}"
        );

        let mut m = members();
        m[6].1 = arr(&[S, 3, H, W + 1], &[0.0; S * 3 * H * (W + 1)]);
        write_npz(&path, &m, false);
        let err = read(&path).unwrap_err().to_string();
        assert!(err.contains("`images` has shape [2, 3, 2, 4]"), "{err}");
    }

    #[test]
    fn without_world_points_unprojects_depth() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("predictions.npz");
        let mut m = members();
        m.retain(|(k, _)| *k != "world_points");
        write_npz(&path, &m, true);
        let g = read(&path).unwrap();
        // View 1, pixel (u=2, v=1), depth 12: x_cam = ((2-1)/10*12, (1-0.5)/10*12, 12)
        // = (1.2, 0.6, 12); world = x_cam - t = (0.2, 0.6, 12).
        let i = (H * W + W + 2) * 3;
        let p = &g.world_points[i..i + 3];
        assert!(
            (p[0] - 0.2).abs() < 1e-5 && (p[1] - 0.6).abs() < 1e-5 && p[2] == 12.0,
            "{p:?}"
        );
        assert_eq!(g.world_points_conf, g.depth_conf);
    }
}
