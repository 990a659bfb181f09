//! Reader of COLMAP sparse models (text or binary) plus dense depth maps.
//!
//! Input: a model folder with `cameras.txt` + `images.txt` or `cameras.bin` + `images.bin`
//! (`points3D` is not needed), and the folder of per-image depth maps that `colmap
//! patch_match_stereo` writes (`<workspace>/stereo/depth_maps`). Both must come from the same
//! undistorted workspace (`colmap image_undistorter`), whose `sparse` model holds the pinhole
//! cameras that the depth maps were computed with.
//!
//! Conventions, and how they are mapped to this project's:
//! - Poses: COLMAP stores `cam_from_world` as a unit quaternion `(qw, qx, qy, qz)` (Hamilton,
//!   as Eigen) plus a translation, in OpenCV axes. That is exactly the camera-from-world
//!   extrinsic of [`Camera`], so it is only converted to a matrix.
//! - Pixels: COLMAP puts the top-left image corner at (0, 0), so the centre of the top-left
//!   pixel is (0.5, 0.5); here that centre is (0, 0). The principal point therefore loses 0.5.
//! - Resolution: depth maps may be smaller than the camera (`--PatchMatchStereo.max_image_size`).
//!   COLMAP scales corner-based coordinates by `s = depth_w / cam_w`, so on the depth grid
//!   `fx' = fx * s` and `cx' = cx * s - 0.5` (the same per axis for y), which is what
//!   [`ViewGrid::from_image`] gives for the principal point.
//! - Depth maps (`mvs::Mat<float>`): an ASCII header `width&height&channels&` followed by
//!   `width * height * channels` little-endian f32 in the order COLMAP keeps them in memory,
//!   `data[channel * width * height + row * width + col]` (`Mat::Get`/`Set` in
//!   `src/colmap/mvs/mat.h`, written as-is by `Mat<float>::Write`): row-major per channel, so a
//!   one-channel depth map is already in this project's `[H, W]` order. Depth 0 means "no
//!   depth"; COLMAP has no confidence, so every pixel gets confidence 1.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::Geometry;
use crate::grid::ViewGrid;
use crate::io::views::check_unique_names;

/// How a camera model's parameters map to a pinhole camera.
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    /// `f, cx, cy, extra...`
    OneFocal,
    /// `fx, fy, cx, cy, extra...`
    TwoFocal,
    /// A fisheye projection: not a pinhole even when its distortion parameters are zero.
    Fisheye,
    /// A spherical (panorama) projection: no pinhole at all.
    Spherical,
}

/// COLMAP's camera models, indexed by model id (`src/colmap/sensor/models.h`): name, number
/// of parameters, and kind. The binary format stores only the id, so the parameter count of
/// every model is needed to parse a file, even for models this reader then rejects.
const MODELS: [(&str, usize, Kind); 18] = [
    ("SIMPLE_PINHOLE", 3, Kind::OneFocal),
    ("PINHOLE", 4, Kind::TwoFocal),
    ("SIMPLE_RADIAL", 4, Kind::OneFocal),
    ("RADIAL", 5, Kind::OneFocal),
    ("OPENCV", 8, Kind::TwoFocal),
    ("OPENCV_FISHEYE", 8, Kind::Fisheye),
    ("FULL_OPENCV", 12, Kind::TwoFocal),
    ("FOV", 5, Kind::TwoFocal),
    ("SIMPLE_RADIAL_FISHEYE", 4, Kind::Fisheye),
    ("RADIAL_FISHEYE", 5, Kind::Fisheye),
    ("THIN_PRISM_FISHEYE", 12, Kind::Fisheye),
    ("RAD_TAN_THIN_PRISM_FISHEYE", 16, Kind::Fisheye),
    ("SIMPLE_DIVISION", 4, Kind::OneFocal),
    ("DIVISION", 5, Kind::TwoFocal),
    ("SIMPLE_FISHEYE", 3, Kind::Fisheye),
    ("FISHEYE", 4, Kind::Fisheye),
    ("EUCM", 6, Kind::TwoFocal),
    ("EQUIRECTANGULAR", 2, Kind::Spherical),
];

/// One entry of `cameras.*`.
#[derive(Clone, Debug, PartialEq)]
struct ColmapCamera {
    /// Index into [`MODELS`].
    model: usize,
    width: u32,
    height: u32,
    params: Vec<f64>,
}

/// One entry of `images.*` (the 2-D observations are skipped).
#[derive(Clone, Debug, PartialEq)]
struct ColmapImage {
    /// `qw, qx, qy, qz` of `cam_from_world`.
    q: [f64; 4],
    t: [f64; 3],
    camera_id: u32,
    name: String,
}

/// A parsed model and the files it came from (for messages).
struct Model {
    cameras: BTreeMap<u32, ColmapCamera>,
    images: Vec<ColmapImage>,
    cameras_path: PathBuf,
    images_path: PathBuf,
}

/// Reads a COLMAP model (text or binary) from `model_dir` and one depth map per registered
/// image from `depth_dir`, and unprojects the depth maps into world points.
///
/// Views are ordered by image name and named by its file stem (no folder, no extension); the
/// depth map of image `name` is `<depth_dir>/<name>.geometric.bin`, or `.photometric.bin` when
/// there is no geometric one. Each view's grid covers its whole (undistorted) image, at the
/// depth maps' resolution, which must be the same for all images.
///
/// Cameras must be pinhole: `SIMPLE_PINHOLE`, `PINHOLE`, or a perspective model whose
/// distortion parameters are all zero; anything else is an error that says to run `colmap
/// image_undistorter` first.
pub fn read(model_dir: &Path, depth_dir: &Path) -> Result<Geometry> {
    let model = read_model(model_dir)?;
    let mut images = model.images;
    images.sort_by(|a, b| a.name.cmp(&b.name));
    if images.is_empty() {
        return Err(Error::format(
            &model.images_path,
            "the model has no registered images",
        ));
    }
    let mut views = Vec::with_capacity(images.len());
    let mut cameras = Vec::with_capacity(images.len());
    let mut depth = Vec::new();
    let mut first: Option<(PathBuf, usize, usize)> = None;
    for image in &images {
        let cam = model.cameras.get(&image.camera_id).ok_or_else(|| {
            Error::format(
                &model.images_path,
                format!(
                    "image `{}` uses camera {}, which {} does not list",
                    image.name,
                    image.camera_id,
                    model.cameras_path.display()
                ),
            )
        })?;
        let [fx, fy, cx, cy] = pinhole(cam, image.camera_id, &model.cameras_path)?;
        let depth_path = find_depth(depth_dir, &image.name)?;
        let (dw, dh, values) = read_depth_map(&depth_path)?;
        match &first {
            None => first = Some((depth_path.clone(), dw, dh)),
            Some((p, w, h)) if (*w, *h) != (dw, dh) => {
                return Err(Error::input(format!(
                "COLMAP depth maps differ in size: {} is {w}x{h} but {} is {dw}x{dh}; all views \
                     must share one grid (run patch_match_stereo with one max_image_size)",
                p.display(),
                depth_path.display()
            )))
            }
            Some(_) => {}
        }
        let sx = dw as f64 / cam.width as f64;
        let sy = dh as f64 / cam.height as f64;
        // COLMAP scales both axes by one factor and rounds each size; a larger disagreement
        // means the depth map belongs to another image or camera.
        if (cam.height as f64 * sx - dh as f64).abs() > 1.0 {
            tracing::warn!(
                "{}: depth map is {dw}x{dh} but its camera is {}x{}, a different aspect ratio; \
                 is it the depth map of image `{}`?",
                depth_path.display(),
                cam.width,
                cam.height,
                image.name
            );
        }
        let intrinsic = [
            [fx * sx, 0.0, cx * sx - 0.5],
            [0.0, fy * sy, cy * sy - 0.5],
            [0.0, 0.0, 1.0],
        ];
        let r = rotation(image.q).ok_or_else(|| {
            Error::format(
                &model.images_path,
                format!(
                    "image `{}` has an invalid quaternion {:?}",
                    image.name, image.q
                ),
            )
        })?;
        let mut extrinsic = [[0.0; 4]; 3];
        for i in 0..3 {
            extrinsic[i][..3].copy_from_slice(&r[i]);
            extrinsic[i][3] = image.t[i];
        }
        cameras.push(Camera {
            extrinsic,
            intrinsic,
        });
        views.push(ViewGrid::whole_image(
            stem(&image.name),
            cam.width,
            cam.height,
            dw,
            dh,
        ));
        depth.extend_from_slice(&values);
    }
    check_unique_names(&model.images_path, &views)?;
    let (_, w, h) = first.unwrap_or_default();
    let g = Geometry::from_depth(views, w, h, depth, None, cameras);
    g.validate()
        .map_err(|e| Error::format(&model.images_path, e.to_string()))?;
    Ok(g)
}

/// The view name of an image: its file stem, which is how images are matched across files.
fn stem(name: &str) -> String {
    Path::new(name)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| name.to_string())
}

/// `[fx, fy, cx, cy]` in COLMAP's pixel convention, or why the camera is not a pinhole.
fn pinhole(cam: &ColmapCamera, id: u32, path: &Path) -> Result<[f64; 4]> {
    let (name, _, kind) = MODELS[cam.model];
    let p = &cam.params;
    let (k, extra) = match kind {
        Kind::OneFocal => ([p[0], p[0], p[1], p[2]], &p[3..]),
        Kind::TwoFocal => ([p[0], p[1], p[2], p[3]], &p[4..]),
        Kind::Fisheye | Kind::Spherical => {
            return Err(Error::format(
                path,
                format!(
                    "camera {id} uses the {name} model, which is not a pinhole projection even \
                     without distortion; run `colmap image_undistorter` first and read the \
                     undistorted model and depth maps it produces"
                ),
            ))
        }
    };
    if extra.iter().any(|&x| x != 0.0) {
        return Err(Error::format(
            path,
            format!(
                "camera {id} is {name} with non-zero distortion parameters {extra:?}; depth maps \
                 need undistorted images: run `colmap image_undistorter` first and read the \
                 `sparse` model and `stereo/depth_maps` of its output folder"
            ),
        ));
    }
    Ok(k)
}

/// Rotation matrix of a quaternion `(w, x, y, z)`, normalised first because text files round
/// it; `None` for a zero or non-finite quaternion.
pub(crate) fn rotation(q: [f64; 4]) -> Option<[[f64; 3]; 3]> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(n.is_finite() && n > 0.0) {
        return None;
    }
    let [w, x, y, z] = q.map(|v| v / n);
    Some([
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ])
}

/// The depth map of image `name`: geometric (filtered by multi-view consistency) if there is
/// one, else photometric.
fn find_depth(depth_dir: &Path, name: &str) -> Result<PathBuf> {
    let geometric = depth_dir.join(format!("{name}.geometric.bin"));
    if geometric.is_file() {
        return Ok(geometric);
    }
    let photometric = depth_dir.join(format!("{name}.photometric.bin"));
    if photometric.is_file() {
        return Ok(photometric);
    }
    Err(Error::format(
        &geometric,
        format!(
            "no depth map for image `{name}`: neither this file nor {} exists (COLMAP's \
             patch_match_stereo writes them to <workspace>/stereo/depth_maps)",
            photometric.display()
        ),
    ))
}

/// Reads a one-channel COLMAP `.bin` depth map: `(width, height, values in [H, W] order)`.
fn read_depth_map(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bad_header = || {
        Error::format(
            path,
            "not a COLMAP depth map: it does not start with `width&height&channels&`",
        )
    };
    let mut pos = 0;
    let mut dims = [0usize; 3];
    for d in &mut dims {
        // COLMAP reads the header with `operator>>`, which skips leading whitespace.
        while bytes.get(pos).is_some_and(|b| b.is_ascii_whitespace()) {
            pos += 1;
        }
        let start = pos;
        while bytes.get(pos).is_some_and(|b| b.is_ascii_digit()) && pos - start < 19 {
            pos += 1;
        }
        if pos == start || bytes.get(pos) != Some(&b'&') {
            return Err(bad_header());
        }
        *d = std::str::from_utf8(&bytes[start..pos])
            .ok()
            .and_then(|s| s.parse().ok())
            .ok_or_else(bad_header)?;
        pos += 1;
    }
    let [w, h, c] = dims;
    if w == 0 || h == 0 {
        return Err(Error::format(path, format!("depth map has size {w}x{h}")));
    }
    if c != 1 {
        return Err(Error::format(
            path,
            format!("has {c} channels, a depth map has 1 (is this a normal map?)"),
        ));
    }
    let data = &bytes[pos..];
    let want = w.checked_mul(h).and_then(|n| n.checked_mul(4));
    if want != Some(data.len()) {
        return Err(Error::format(
            path,
            format!(
                "depth map header says {w}x{h}, which needs {} data bytes, but the file holds {}",
                w.saturating_mul(h).saturating_mul(4),
                data.len()
            ),
        ));
    }
    let values = data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((w, h, values))
}

/// Reads the binary model if both binary files exist, else the text one. COLMAP itself prefers
/// binary when both are present.
fn read_model(dir: &Path) -> Result<Model> {
    let (cb, ib) = (dir.join("cameras.bin"), dir.join("images.bin"));
    let (ct, it) = (dir.join("cameras.txt"), dir.join("images.txt"));
    if cb.is_file() && ib.is_file() {
        Ok(Model {
            cameras: read_cameras_bin(&cb)?,
            images: read_images_bin(&ib)?,
            cameras_path: cb,
            images_path: ib,
        })
    } else if ct.is_file() && it.is_file() {
        Ok(Model {
            cameras: read_cameras_text(&ct)?,
            images: read_images_text(&it)?,
            cameras_path: ct,
            images_path: it,
        })
    } else {
        Err(Error::format(
            dir,
            "no COLMAP model here: expected cameras.bin + images.bin or cameras.txt + images.txt \
             (for dense depth: the `sparse` folder of the image_undistorter output)",
        ))
    }
}

/// Checks what both formats need of a camera, so that later code may index its parameters.
fn check_camera(
    path: &Path,
    id: u32,
    model: usize,
    width: u64,
    height: u64,
    params: Vec<f64>,
) -> Result<ColmapCamera> {
    let (name, count, _) = MODELS[model];
    if params.len() != count {
        return Err(Error::format(
            path,
            format!(
                "camera {id}: {name} has {count} parameters, found {}",
                params.len()
            ),
        ));
    }
    if params.iter().any(|p| !p.is_finite()) {
        return Err(Error::format(
            path,
            format!("camera {id} has non-finite parameters {params:?}"),
        ));
    }
    let size = |v: u64| u32::try_from(v).ok().filter(|&v| v > 0);
    let (Some(width), Some(height)) = (size(width), size(height)) else {
        return Err(Error::format(
            path,
            format!("camera {id} has an invalid size {width}x{height}"),
        ));
    };
    Ok(ColmapCamera {
        model,
        width,
        height,
        params,
    })
}

/// `cameras.txt`: `CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]` per line, `#` comments.
fn read_cameras_text(path: &Path) -> Result<BTreeMap<u32, ColmapCamera>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut cameras = BTreeMap::new();
    for (no, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |what: &str| Error::format(path, format!("line {}: {what}: `{line}`", no + 1));
        let tok: Vec<&str> = line.split_whitespace().collect();
        if tok.len() < 4 {
            return Err(bad("expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]"));
        }
        let id: u32 = tok[0].parse().map_err(|_| bad("bad CAMERA_ID"))?;
        let model = MODELS
            .iter()
            .position(|m| m.0 == tok[1])
            .ok_or_else(|| bad("unknown camera model"))?;
        let width: u64 = tok[2].parse().map_err(|_| bad("bad WIDTH"))?;
        let height: u64 = tok[3].parse().map_err(|_| bad("bad HEIGHT"))?;
        let params = tok[4..]
            .iter()
            .map(|t| t.parse::<f64>())
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|_| bad("bad parameter"))?;
        cameras.insert(id, check_camera(path, id, model, width, height, params)?);
    }
    Ok(cameras)
}

/// The first `n` whitespace-separated fields of `line` and the rest, which must not be empty.
fn split_fields(line: &str, n: usize) -> Option<(Vec<&str>, &str)> {
    let mut rest = line;
    let mut fields = Vec::with_capacity(n);
    for _ in 0..n {
        rest = rest.trim_start();
        let end = rest.find(char::is_whitespace)?;
        fields.push(&rest[..end]);
        rest = &rest[end..];
    }
    let rest = rest.trim();
    (!rest.is_empty()).then_some((fields, rest))
}

/// `images.txt`: two lines per image, `IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME` and the
/// 2-D points (possibly an empty line), which is skipped. The name is the rest of the line, so
/// a name with spaces survives (COLMAP's own reader would cut it at the first space).
fn read_images_text(path: &Path) -> Result<Vec<ColmapImage>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut images = Vec::new();
    let mut lines = text.lines().enumerate();
    while let Some((no, line)) = lines.next() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |what: &str| Error::format(path, format!("line {}: {what}: `{line}`", no + 1));
        let (f, name) = split_fields(line, 9)
            .ok_or_else(|| bad("expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME"))?;
        let num = |i: usize| f[i].parse::<f64>().map_err(|_| bad("bad pose value"));
        images.push(ColmapImage {
            q: [num(1)?, num(2)?, num(3)?, num(4)?],
            t: [num(5)?, num(6)?, num(7)?],
            camera_id: f[8].parse().map_err(|_| bad("bad CAMERA_ID"))?,
            name: name.to_string(),
        });
        // The POINTS2D line belongs to this image even when it is empty, so it is consumed
        // unconditionally, as COLMAP does.
        lines.next();
    }
    Ok(images)
}

/// Sequential little-endian reads from a binary model file, with errors that say where the
/// file ended.
struct BinReader {
    path: PathBuf,
    r: BufReader<File>,
    pos: u64,
    len: u64,
}

impl BinReader {
    fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        Ok(BinReader {
            path: path.to_path_buf(),
            r: BufReader::new(file),
            pos: 0,
            len,
        })
    }

    fn truncated(&self) -> Error {
        Error::format(
            &self.path,
            format!(
                "truncated COLMAP binary file: ends at byte {} in the middle of an entry",
                self.len
            ),
        )
    }

    fn bytes<const N: usize>(&mut self) -> Result<[u8; N]> {
        if self.pos + N as u64 > self.len {
            return Err(self.truncated());
        }
        let mut b = [0u8; N];
        self.r
            .read_exact(&mut b)
            .map_err(|e| Error::io(&self.path, e))?;
        self.pos += N as u64;
        Ok(b)
    }

    fn u32(&mut self) -> Result<u32> {
        self.bytes().map(u32::from_le_bytes)
    }

    fn i32(&mut self) -> Result<i32> {
        self.bytes().map(i32::from_le_bytes)
    }

    fn u64(&mut self) -> Result<u64> {
        self.bytes().map(u64::from_le_bytes)
    }

    fn f64(&mut self) -> Result<f64> {
        self.bytes().map(f64::from_le_bytes)
    }

    fn skip(&mut self, n: Option<u64>) -> Result<()> {
        match n.and_then(|n| self.pos.checked_add(n)) {
            Some(end) if end <= self.len => {
                // `end <= len` and a file length fits in i64, so the cast is exact.
                self.r
                    .seek_relative((end - self.pos) as i64)
                    .map_err(|e| Error::io(&self.path, e))?;
                self.pos = end;
                Ok(())
            }
            _ => Err(self.truncated()),
        }
    }

    /// A NUL-terminated UTF-8 string.
    fn cstring(&mut self) -> Result<String> {
        let mut s = Vec::new();
        loop {
            match self.bytes::<1>()?[0] {
                0 => break,
                b => s.push(b),
            }
        }
        String::from_utf8(s).map_err(|e| {
            Error::format(
                &self.path,
                format!(
                    "image name {:?} is not UTF-8",
                    String::from_utf8_lossy(e.as_bytes())
                ),
            )
        })
    }

    /// Leftover bytes mean the file was misparsed (or is not what its name says).
    fn finish(&self) -> Result<()> {
        if self.pos == self.len {
            Ok(())
        } else {
            Err(Error::format(
                &self.path,
                format!(
                    "{} unexpected bytes after the last entry",
                    self.len - self.pos
                ),
            ))
        }
    }
}

/// `cameras.bin`: u64 count, then per camera u32 id, i32 model id, u64 width, u64 height and
/// the model's f64 parameters.
fn read_cameras_bin(path: &Path) -> Result<BTreeMap<u32, ColmapCamera>> {
    let mut r = BinReader::open(path)?;
    let mut cameras = BTreeMap::new();
    for _ in 0..r.u64()? {
        let id = r.u32()?;
        let model_id = r.i32()?;
        let model = usize::try_from(model_id)
            .ok()
            .filter(|&m| m < MODELS.len())
            .ok_or_else(|| {
                Error::format(path, format!("camera {id} has unknown model id {model_id}"))
            })?;
        let width = r.u64()?;
        let height = r.u64()?;
        let params = (0..MODELS[model].1)
            .map(|_| r.f64())
            .collect::<Result<Vec<_>>>()?;
        cameras.insert(id, check_camera(path, id, model, width, height, params)?);
    }
    r.finish()?;
    Ok(cameras)
}

/// `images.bin`: u64 count, then per image u32 id, f64 qw qx qy qz tx ty tz, u32 camera id,
/// the NUL-terminated name, u64 number of 2-D points and 24 bytes per point (f64 x, f64 y, u64
/// point3D id), which are skipped.
fn read_images_bin(path: &Path) -> Result<Vec<ColmapImage>> {
    let mut r = BinReader::open(path)?;
    let mut images = Vec::new();
    for _ in 0..r.u64()? {
        let _id = r.u32()?;
        let q = [r.f64()?, r.f64()?, r.f64()?, r.f64()?];
        let t = [r.f64()?, r.f64()?, r.f64()?];
        let camera_id = r.u32()?;
        let name = r.cstring()?;
        let points = r.u64()?;
        r.skip(points.checked_mul(24))?;
        images.push(ColmapImage {
            q,
            t,
            camera_id,
            name,
        });
    }
    r.finish()?;
    Ok(images)
}

#[cfg(test)]
mod tests {
    use super::*;

    type Cam = (u32, &'static str, u64, u64, Vec<f64>);
    type Img = (u32, [f64; 4], [f64; 3], u32, &'static str);

    const H45: f64 = std::f64::consts::FRAC_1_SQRT_2;

    fn write_text(dir: &Path, cams: &[Cam], imgs: &[Img]) {
        let mut c = String::from("# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n");
        for (id, model, w, h, p) in cams {
            let p: Vec<String> = p.iter().map(|v| v.to_string()).collect();
            c += &format!("{id} {model} {w} {h} {}\n", p.join(" "));
        }
        let mut i = String::from("# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n");
        for (k, (id, q, t, cam, name)) in imgs.iter().enumerate() {
            i += &format!(
                "{id} {} {} {} {} {} {} {} {cam} {name}\n",
                q[0], q[1], q[2], q[3], t[0], t[1], t[2]
            );
            // One image with observations, one with the empty line COLMAP writes.
            i += if k == 0 {
                "1.5 2.5 -1 3.0 4.0 12\n"
            } else {
                "\n"
            };
        }
        std::fs::write(dir.join("cameras.txt"), c).unwrap();
        std::fs::write(dir.join("images.txt"), i).unwrap();
    }

    fn write_bin(dir: &Path, cams: &[Cam], imgs: &[Img]) {
        let mut c = Vec::new();
        c.extend((cams.len() as u64).to_le_bytes());
        for (id, model, w, h, p) in cams {
            let m = MODELS.iter().position(|m| m.0 == *model).unwrap() as i32;
            c.extend(id.to_le_bytes());
            c.extend(m.to_le_bytes());
            c.extend(w.to_le_bytes());
            c.extend(h.to_le_bytes());
            p.iter().for_each(|v| c.extend(v.to_le_bytes()));
        }
        let mut i = Vec::new();
        i.extend((imgs.len() as u64).to_le_bytes());
        for (k, (id, q, t, cam, name)) in imgs.iter().enumerate() {
            i.extend(id.to_le_bytes());
            q.iter().chain(t).for_each(|v| i.extend(v.to_le_bytes()));
            i.extend(cam.to_le_bytes());
            i.extend(name.as_bytes());
            i.push(0);
            let points: &[(f64, f64, u64)] = if k == 0 {
                &[(1.5, 2.5, u64::MAX), (3.0, 4.0, 12)]
            } else {
                &[]
            };
            i.extend((points.len() as u64).to_le_bytes());
            for (x, y, p) in points {
                i.extend(x.to_le_bytes());
                i.extend(y.to_le_bytes());
                i.extend(p.to_le_bytes());
            }
        }
        std::fs::write(dir.join("cameras.bin"), c).unwrap();
        std::fs::write(dir.join("images.bin"), i).unwrap();
    }

    /// A depth map as `Mat<float>::Write` lays it out: header, then `data[row * w + col]`.
    fn write_depth(path: &Path, w: usize, h: usize, f: impl Fn(usize, usize) -> f32) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let mut b = format!("{w}&{h}&1&").into_bytes();
        for row in 0..h {
            for col in 0..w {
                b.extend(f(row, col).to_le_bytes());
            }
        }
        std::fs::write(path, b).unwrap();
    }

    /// Two images, listed out of name order: `sub/b.png` (PINHOLE, rotated 90 degrees about z,
    /// only a photometric depth map) and `a.png` (SIMPLE_RADIAL with k = 0, identity pose).
    /// Cameras are 40x30, depth maps 20x15.
    fn scene() -> (Vec<Cam>, Vec<Img>) {
        let cams = vec![
            (1, "PINHOLE", 40, 30, vec![100.0, 80.0, 20.5, 15.5]),
            (2, "SIMPLE_RADIAL", 40, 30, vec![90.0, 20.0, 15.0, 0.0]),
        ];
        let imgs = vec![
            (1, [H45, 0.0, 0.0, H45], [1.0, 2.0, 3.0], 1, "sub/b.png"),
            (2, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 2, "a.png"),
        ];
        (cams, imgs)
    }

    fn write_depths(depth_dir: &Path) {
        write_depth(&depth_dir.join("a.png.geometric.bin"), 20, 15, |_, _| 1.0);
        // b: 2.0 at row 7, column 9; no depth at the top-left pixel; 3.0 elsewhere.
        write_depth(
            &depth_dir.join("sub/b.png.photometric.bin"),
            20,
            15,
            |r, c| match (r, c) {
                (7, 9) => 2.0,
                (0, 0) => 0.0,
                _ => 3.0,
            },
        );
    }

    /// Equality that treats NaN points (pixels without depth) as equal to each other.
    fn same(a: &Geometry, b: &Geometry) -> bool {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        a.views == b.views
            && (a.width, a.height) == (b.width, b.height)
            && a.cameras == b.cameras
            && bits(&a.world_points) == bits(&b.world_points)
            && a.world_points_conf == b.world_points_conf
            && a.depth == b.depth
            && a.depth_conf == b.depth_conf
    }

    #[test]
    fn text_and_binary_models_give_the_hand_computed_geometry() {
        let dir = tempfile::tempdir().unwrap();
        let (text_dir, bin_dir, depth_dir) = (
            dir.path().join("t"),
            dir.path().join("b"),
            dir.path().join("d"),
        );
        std::fs::create_dir_all(&text_dir).unwrap();
        std::fs::create_dir_all(&bin_dir).unwrap();
        let (cams, imgs) = scene();
        write_text(&text_dir, &cams, &imgs);
        write_bin(&bin_dir, &cams, &imgs);
        write_depths(&depth_dir);

        let g = read(&text_dir, &depth_dir).unwrap();
        assert!(same(&g, &read(&bin_dir, &depth_dir).unwrap()));

        // Ordered by name, named by stem, grid = depth map over the camera's image.
        let names: Vec<&str> = g.views.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(names, ["a", "b"]);
        assert_eq!((g.width, g.height), (20, 15));
        assert_eq!(
            (
                g.views[1].image_width,
                g.views[1].image_height,
                g.views[1].scale_x
            ),
            (40, 30, 0.5)
        );

        // b's K on the 20x15 grid: fx = 100 * 0.5 = 50, fy = 80 * 0.5 = 40; COLMAP's principal
        // point (20.5, 15.5) is the centre of image pixel (20, 15) here, which the grid maps
        // to (20.5 * 0.5 - 0.5, 15.5 * 0.5 - 0.5) = (9.75, 7.25).
        let k = g.cameras[1].intrinsic;
        assert_eq!(k, [[50.0, 0.0, 9.75], [0.0, 40.0, 7.25], [0.0, 0.0, 1.0]]);
        assert_eq!(g.views[1].from_image(20.0, 15.0), (9.75, 7.25));
        // a: SIMPLE_RADIAL f = 90, (cx, cy) = (20, 15) -> 45, 45, 9.5, 7.0.
        assert_eq!(
            g.cameras[0].intrinsic,
            [[45.0, 0.0, 9.5], [0.0, 45.0, 7.0], [0.0, 0.0, 1.0]]
        );

        // b, row 7, column 9, depth 2 (row-major in the file):
        // x_cam = ((9 - 9.75) / 50 * 2, (7 - 7.25) / 40 * 2, 2) = (-0.03, -0.0125, 2);
        // R = rot_z(90) = [[0,-1,0],[1,0,0],[0,0,1]], world = R^T (x_cam - t) with t = (1,2,3):
        // R^T (-1.03, -2.0125, -1) = (-2.0125, 1.03, -1).
        let n = 20 * 15;
        let i = n + 7 * 20 + 9;
        assert_eq!(g.depth[i], 2.0);
        let p = &g.world_points[i * 3..i * 3 + 3];
        let want = [-2.0125f32, 1.03, -1.0];
        assert!(
            p.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-5),
            "{p:?}"
        );
        // No depth -> NaN point; confidence 1 everywhere.
        assert!(g.world_points[n * 3].is_nan());
        assert!(g
            .depth_conf
            .iter()
            .chain(&g.world_points_conf)
            .all(|&c| c == 1.0));
        // a, pixel (0, 0), depth 1, identity pose: ((0 - 9.5) / 45, (0 - 7) / 45, 1).
        let p = &g.world_points[..3];
        assert!(
            (p[0] + 9.5 / 45.0).abs() < 1e-6 && (p[1] + 7.0 / 45.0).abs() < 1e-6 && p[2] == 1.0
        );
    }

    #[test]
    fn distortion_and_fisheye_are_rejected_with_the_fix() {
        let dir = tempfile::tempdir().unwrap();
        let depth_dir = dir.path().join("d");
        write_depths(&depth_dir);
        let (mut cams, imgs) = scene();
        cams[1].4[3] = 0.01;
        write_bin(dir.path(), &cams, &imgs);
        let err = read(dir.path(), &depth_dir).unwrap_err().to_string();
        assert!(
            err.contains("cameras.bin") && err.contains("camera 2 is SIMPLE_RADIAL"),
            "{err}"
        );
        assert!(
            err.contains("[0.01]") && err.contains("colmap image_undistorter"),
            "{err}"
        );

        let (mut cams, imgs) = scene();
        cams[0] = (
            1,
            "OPENCV_FISHEYE",
            40,
            30,
            vec![100.0, 80.0, 20.5, 15.5, 0.0, 0.0, 0.0, 0.0],
        );
        write_text(dir.path(), &cams, &imgs);
        std::fs::remove_file(dir.path().join("cameras.bin")).unwrap();
        let err = read(dir.path(), &depth_dir).unwrap_err().to_string();
        assert!(
            err.contains("cameras.txt") && err.contains("OPENCV_FISHEYE"),
            "{err}"
        );
        assert!(
            err.contains("not a pinhole") && err.contains("image_undistorter"),
            "{err}"
        );
    }

    #[test]
    fn missing_or_mismatched_depth_maps_name_the_files() {
        let dir = tempfile::tempdir().unwrap();
        let depth_dir = dir.path().join("d");
        let (cams, imgs) = scene();
        write_text(dir.path(), &cams, &imgs);
        write_depths(&depth_dir);
        std::fs::remove_file(depth_dir.join("a.png.geometric.bin")).unwrap();
        let err = read(dir.path(), &depth_dir).unwrap_err().to_string();
        let geometric = depth_dir.join("a.png.geometric.bin");
        let photometric = depth_dir.join("a.png.photometric.bin");
        assert!(err.contains(&geometric.display().to_string()), "{err}");
        assert!(err.contains(&photometric.display().to_string()), "{err}");
        assert!(err.contains("no depth map for image `a.png`"), "{err}");

        write_depth(&geometric, 10, 8, |_, _| 1.0);
        let err = read(dir.path(), &depth_dir).unwrap_err().to_string();
        assert!(err.contains("a.png.geometric.bin is 10x8"), "{err}");
        assert!(err.contains("b.png.photometric.bin is 20x15"), "{err}");
    }

    #[test]
    fn depth_map_header_and_size_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.bin");
        std::fs::write(&p, b"3&2&1&\x00\x00").unwrap();
        let err = read_depth_map(&p).unwrap_err().to_string();
        assert!(
            err.contains("needs 24 data bytes, but the file holds 2"),
            "{err}"
        );
        std::fs::write(&p, b"3&2&3&").unwrap();
        let err = read_depth_map(&p).unwrap_err().to_string();
        assert!(err.contains("has 3 channels"), "{err}");
        std::fs::write(&p, b"PK\x03\x04").unwrap();
        let err = read_depth_map(&p).unwrap_err().to_string();
        assert!(err.contains("not a COLMAP depth map"), "{err}");
        // Values come back row-major: (row 1, col 0) is the 4th value of a 3x2 map.
        let mut b = b"3&2&1&".to_vec();
        (0..6).for_each(|v| b.extend((v as f32).to_le_bytes()));
        std::fs::write(&p, b).unwrap();
        assert_eq!(
            read_depth_map(&p).unwrap(),
            (3, 2, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
        );
    }

    #[test]
    fn quaternion_matches_hand_rotation() {
        let r = rotation([H45, 0.0, 0.0, H45]).unwrap();
        let want = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(r
            .iter()
            .flatten()
            .zip(want.iter().flatten())
            .all(|(a, b)| (a - b).abs() < 1e-15));
        // Not normalised (as rounded text may be): same rotation.
        assert_eq!(
            rotation([2.0, 0.0, 0.0, 0.0]).unwrap(),
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        );
        assert!(rotation([0.0; 4]).is_none());
    }
}
