//! Cameras from the pose encoding and depth unprojection (`vggt/utils/pose_enc.py`
//! `pose_encoding_to_extri_intri`, `rotation.py` `quat_to_mat`, `geometry.py`
//! `unproject_depth_map_to_point_map` and `closed_form_inverse_se3`). Extrinsics are
//! camera-from-world [R | t] in OpenCV axes (x right, y down, z forward).

use tch::{Kind, Tensor};

use crate::error::{Error, Result};

/// Rotation matrices [..., 3, 3] of quaternions [..., 4] in xyzw order (scalar last; need not
/// be unit: `2 / |q|^2` normalises).
pub fn quat_to_mat(q: &Tensor) -> Tensor {
    let c = |i: i64| q.select(-1, i);
    let (i, j, k, r) = (c(0), c(1), c(2), c(3));
    let two_s = (q * q).sum_dim_intlist(-1, false, None).reciprocal() * 2.0;
    let entries = [
        1.0 - &two_s * (&j * &j + &k * &k),
        &two_s * (&i * &j - &k * &r),
        &two_s * (&i * &k + &j * &r),
        &two_s * (&i * &j + &k * &r),
        1.0 - &two_s * (&i * &i + &k * &k),
        &two_s * (&j * &k - &i * &r),
        &two_s * (&i * &k - &j * &r),
        &two_s * (&j * &k + &i * &r),
        1.0 - &two_s * (&i * &i + &j * &j),
    ];
    let mut shape = q.size();
    shape.pop();
    shape.extend([3, 3]);
    Tensor::stack(&entries, -1).reshape(shape)
}

/// Extrinsics [S, 3, 4] and intrinsics [S, 3, 3] of pose encodings [S, 9]
/// (T, quaternion xyzw, fov_h, fov_w) for images of `h` x `w`: fy = (H/2) / tan(fov_h/2),
/// fx = (W/2) / tan(fov_w/2), principal point at the image centre.
pub fn pose_encoding_to_extri_intri(pose_enc: &Tensor, h: i64, w: i64) -> Result<(Tensor, Tensor)> {
    let size = pose_enc.size();
    if size.last() != Some(&9) {
        return Err(Error::Input(format!(
            "a pose encoding has 9 values per camera, got {size:?}"
        )));
    }
    let t = pose_enc.narrow(-1, 0, 3);
    let quat = pose_enc.narrow(-1, 3, 4);
    let fov_h = pose_enc.select(-1, 7);
    let fov_w = pose_enc.select(-1, 8);
    let extrinsic = Tensor::cat(&[quat_to_mat(&quat), t.unsqueeze(-1)], -1);
    let focal = |fov: &Tensor, side: i64| {
        // As PyTorch evaluates `scalar / tensor`: reciprocal, then the product.
        (fov / 2.0).tan().reciprocal() * (side as f64 / 2.0)
    };
    let fy = focal(&fov_h, h);
    let fx = focal(&fov_w, w);
    let zero = fx.zeros_like();
    let one = fx.ones_like();
    let cx = &one * (w as f64 / 2.0);
    let cy = &one * (h as f64 / 2.0);
    let rows = [
        Tensor::stack(&[&fx, &zero, &cx], -1),
        Tensor::stack(&[&zero, &fy, &cy], -1),
        Tensor::stack(&[&zero, &zero, &one], -1),
    ];
    let intrinsic = Tensor::stack(&rows, -2).to_kind(Kind::Float);
    Ok((extrinsic, intrinsic))
}

/// Inverse [N, 4, 4] of SE(3) matrices [N, 3, 4] or [N, 4, 4]: [R^T | -R^T t].
pub fn closed_form_inverse_se3(se3: &Tensor) -> Result<Tensor> {
    let size = se3.size();
    if size.len() != 3 || !(size[1] == 3 || size[1] == 4) || size[2] != 4 {
        return Err(Error::Input(format!(
            "se3 must be [N, 3, 4] or [N, 4, 4], got {size:?}"
        )));
    }
    let n = size[0];
    let r = se3.narrow(1, 0, 3).narrow(2, 0, 3);
    let t = se3.narrow(1, 0, 3).narrow(2, 3, 1);
    let rt = r.transpose(1, 2);
    let top = Tensor::cat(&[rt.shallow_clone(), -rt.bmm(&t)], 2);
    let bottom = Tensor::from_slice(&[0.0f64, 0.0, 0.0, 1.0])
        .to_kind(se3.kind())
        .to_device(se3.device())
        .view([1, 1, 4])
        .expand([n, 1, 4], false);
    Ok(Tensor::cat(&[top, bottom], 1))
}

/// World points [S, H, W, 3] of depth maps [S, H, W, 1] (or [S, H, W]) seen by cameras
/// `extrinsic` [S, 3, 4] (camera-from-world) and `intrinsic` [S, 3, 3] (zero skew): pixel
/// (u, v) at depth d goes to ((u - cx) d / fx, (v - cy) d / fy, d) in the camera, then to the
/// world. Computed in f64 like the reference's NumPy, returned in f32.
pub fn unproject_depth_map_to_point_map(
    depth: &Tensor,
    extrinsic: &Tensor,
    intrinsic: &Tensor,
) -> Result<Tensor> {
    let depth = match depth.dim() {
        4 => depth.squeeze_dim(-1),
        3 => depth.shallow_clone(),
        _ => {
            return Err(Error::Input(format!(
                "depth maps must be [S, H, W, 1] or [S, H, W], got {:?}",
                depth.size()
            )))
        }
    };
    let (s, h, w) = depth.size3()?;
    if extrinsic.size() != [s, 3, 4] || intrinsic.size() != [s, 3, 3] {
        return Err(Error::Input(format!(
            "{s} depth maps need extrinsics [{s}, 3, 4] and intrinsics [{s}, 3, 3], got {:?} and {:?}",
            extrinsic.size(),
            intrinsic.size()
        )));
    }
    let device = depth.device();
    let d = depth.to_kind(Kind::Double);
    let k = intrinsic.to_kind(Kind::Double);
    let entry = |r: i64, c: i64| k.select(1, r).select(1, c).view([s, 1, 1]);
    let (fu, fv, cu, cv) = (entry(0, 0), entry(1, 1), entry(0, 2), entry(1, 2));
    let u = Tensor::arange(w, (Kind::Double, device)).view([1, 1, w]);
    let v = Tensor::arange(h, (Kind::Double, device)).view([1, h, 1]);
    let x_cam = (u - cu) * &d / fu;
    let y_cam = (v - cv) * &d / fv;
    // The reference rounds the camera points to f32 before the rigid transform.
    let cam = Tensor::stack(&[x_cam, y_cam, d], -1)
        .to_kind(Kind::Float)
        .to_kind(Kind::Double);
    let inv = closed_form_inverse_se3(&extrinsic.to_kind(Kind::Float))?.to_kind(Kind::Double);
    let r = inv.narrow(1, 0, 3).narrow(2, 0, 3);
    let t = inv.narrow(1, 0, 3).select(2, 3);
    let world = cam
        .view([s, h * w, 3])
        .bmm(&r.transpose(1, 2))
        .view([s, h, w, 3])
        + t.view([s, 1, 1, 3]);
    Ok(world.to_kind(Kind::Float))
}
