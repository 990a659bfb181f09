//! Pinhole cameras in OpenCV axes (x right, y down, z forward), camera-from-world extrinsics.
//!
//! Pixel (0, 0) is the centre of the top-left pixel of the camera's own grid, as VGGT's
//! unprojection uses it (integer pixels, no +0.5).

/// One camera: `x_cam = R x_world + t`, `u = K x_cam / z`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Camera-from-world `[R | t]`, row-major.
    pub extrinsic: [[f64; 4]; 3],
    /// Intrinsics in pixels of the camera's grid, row-major.
    pub intrinsic: [[f64; 3]; 3],
}

impl Camera {
    /// A camera from row-major f32 arrays as stored in geometry files (`[3,4]` and `[3,3]`).
    pub fn from_f32(extrinsic: &[f32], intrinsic: &[f32]) -> Self {
        let mut e = [[0.0; 4]; 3];
        let mut k = [[0.0; 3]; 3];
        for r in 0..3 {
            for c in 0..4 {
                e[r][c] = extrinsic[r * 4 + c] as f64;
            }
            for c in 0..3 {
                k[r][c] = intrinsic[r * 3 + c] as f64;
            }
        }
        Camera {
            extrinsic: e,
            intrinsic: k,
        }
    }

    /// Row-major f32 extrinsic `[3,4]`.
    pub fn extrinsic_f32(&self) -> [f32; 12] {
        let mut out = [0.0; 12];
        for r in 0..3 {
            for c in 0..4 {
                out[r * 4 + c] = self.extrinsic[r][c] as f32;
            }
        }
        out
    }

    /// Row-major f32 intrinsic `[3,3]`.
    pub fn intrinsic_f32(&self) -> [f32; 9] {
        let mut out = [0.0; 9];
        for r in 0..3 {
            for c in 0..3 {
                out[r * 3 + c] = self.intrinsic[r][c] as f32;
            }
        }
        out
    }

    /// World point to camera coordinates.
    pub fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let e = &self.extrinsic;
        [
            e[0][0] * p[0] + e[0][1] * p[1] + e[0][2] * p[2] + e[0][3],
            e[1][0] * p[0] + e[1][1] * p[1] + e[1][2] * p[2] + e[1][3],
            e[2][0] * p[0] + e[2][1] * p[1] + e[2][2] * p[2] + e[2][3],
        ]
    }

    /// World point to `(u, v, z)`: grid pixel and depth along the optical axis. `z <= 0` means
    /// the point is behind the camera and `u, v` are meaningless.
    pub fn project(&self, p: [f64; 3]) -> (f64, f64, f64) {
        let c = self.to_camera(p);
        let k = &self.intrinsic;
        let z = c[2];
        let x = c[0] / z;
        let y = c[1] / z;
        (
            k[0][0] * x + k[0][1] * y + k[0][2],
            k[1][1] * y + k[1][2],
            z,
        )
    }

    /// The world point seen at grid pixel `(u, v)` at depth `z` (depth along the optical axis).
    pub fn unproject(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        let k = &self.intrinsic;
        let y = (v - k[1][2]) / k[1][1];
        let x = (u - k[0][2] - k[0][1] * y) / k[0][0];
        let c = [x * z, y * z, z];
        // x_world = R^T (x_cam - t)
        let e = &self.extrinsic;
        let d = [c[0] - e[0][3], c[1] - e[1][3], c[2] - e[2][3]];
        [
            e[0][0] * d[0] + e[1][0] * d[1] + e[2][0] * d[2],
            e[0][1] * d[0] + e[1][1] * d[1] + e[2][1] * d[2],
            e[0][2] * d[0] + e[1][2] * d[1] + e[2][2] * d[2],
        ]
    }

    /// Whether every entry is finite, the focal lengths are positive and K's last row is
    /// `[0, 0, 1]` (the projection reads depth from it).
    pub fn is_valid(&self) -> bool {
        let k = &self.intrinsic;
        self.extrinsic.iter().flatten().all(|x| x.is_finite())
            && k.iter().flatten().all(|x| x.is_finite())
            && k[0][0] > 0.0
            && k[1][1] > 0.0
            && k[1][0].abs() < 1e-9
            && k[2][0].abs() < 1e-9
            && k[2][1].abs() < 1e-9
            && (k[2][2] - 1.0).abs() < 1e-6
    }

    /// Camera centre in world coordinates.
    pub fn centre(&self) -> [f64; 3] {
        let e = &self.extrinsic;
        let t = [e[0][3], e[1][3], e[2][3]];
        [
            -(e[0][0] * t[0] + e[1][0] * t[1] + e[2][0] * t[2]),
            -(e[0][1] * t[0] + e[1][1] * t[1] + e[2][1] * t[2]),
            -(e[0][2] * t[0] + e[1][2] * t[1] + e[2][2] * t[2]),
        ]
    }

    /// A camera at `eye` looking at `target` with image-up roughly along `-up`'s opposite, i.e.
    /// world `up` appears upwards in the image (OpenCV y down).
    pub fn look_at(
        eye: [f64; 3],
        target: [f64; 3],
        up: [f64; 3],
        intrinsic: [[f64; 3]; 3],
    ) -> Self {
        let z = normalize(sub(target, eye));
        let x = normalize(cross(z, up));
        let y = cross(z, x);
        let r = [x, y, z];
        let mut e = [[0.0; 4]; 3];
        for i in 0..3 {
            e[i][..3].copy_from_slice(&r[i]);
            e[i][3] = -(r[i][0] * eye[0] + r[i][1] * eye[1] + r[i][2] * eye[2]);
        }
        Camera {
            extrinsic: e,
            intrinsic,
        }
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> [[f64; 3]; 3] {
        [[100.0, 0.0, 50.0], [0.0, 100.0, 40.0], [0.0, 0.0, 1.0]]
    }

    #[test]
    fn identity_camera_projects_by_hand() {
        let cam = Camera {
            extrinsic: [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ],
            intrinsic: k(),
        };
        // (1, -0.5, 2) -> x/z = 0.5, y/z = -0.25 -> u = 100, v = 15.
        assert_eq!(cam.project([1.0, -0.5, 2.0]), (100.0, 15.0, 2.0));
        assert_eq!(cam.unproject(100.0, 15.0, 2.0), [1.0, -0.5, 2.0]);
    }

    #[test]
    fn look_at_round_trips_and_sees_target_at_principal_point() {
        let cam = Camera::look_at([3.0, -1.0, 2.0], [0.0, 0.0, 0.0], [0.0, -1.0, 0.0], k());
        let (u, v, z) = cam.project([0.0, 0.0, 0.0]);
        assert!((u - 50.0).abs() < 1e-9 && (v - 40.0).abs() < 1e-9);
        assert!((z - 14f64.sqrt()).abs() < 1e-9);
        let p = cam.unproject(12.0, 71.0, 3.5);
        let (u, v, z) = cam.project(p);
        assert!((u - 12.0).abs() < 1e-9 && (v - 71.0).abs() < 1e-9 && (z - 3.5).abs() < 1e-9);
        let c = cam.centre();
        assert!(
            (c[0] - 3.0).abs() < 1e-12 && (c[1] + 1.0).abs() < 1e-12 && (c[2] - 2.0).abs() < 1e-12
        );
    }
}
