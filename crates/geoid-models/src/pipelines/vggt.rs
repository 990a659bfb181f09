//! Phase 1: geometry of an unordered set of photos from VGGT (Wang et al., "VGGT: Visual
//! Geometry Grounded Transformer"; model `facebook/VGGT-1B`). Pre-processing follows the
//! reference's `load_and_preprocess_images`, and every view records the map from the VGGT grid
//! to its original image, so predictions at any resolution meet the geometry through it.

use std::path::{Path, PathBuf};

use geoid_core::camera::Camera;
use geoid_core::geometry::Geometry;
use geoid_core::grid::ViewGrid;
use geoid_core::io::image::{linear_to_srgb, read_image_and_alpha};
use geoid_core::io::resample::resize_bicubic;
use geoid_core::map::Map;
use tch::{nn::VarStore, Device, Kind, Tensor};

use crate::device::Precision;
use crate::error::{Error, Result};
use crate::hub;
use crate::models::vggt::{Vggt, VggtConfig};
use crate::predict::InputImage;
use crate::weights;

/// The Hub id of the model the paper uses (CC-BY-NC-4.0; `facebook/VGGT-1B-Commercial` for
/// commercial use).
pub const VGGT_1B: &str = "facebook/VGGT-1B";
/// The weights file of the Hub repository.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// The model config in the Hub repo (written by `PyTorchModelHubMixin`).
pub const CONFIG_FILE: &str = "config.json";
/// The PyTorch pickle the vggt README downloads.
const PICKLE_FILE: &str = "model.pt";
/// The track head is not ported (the method does not use it); its tensors are skipped.
const IGNORED: &[&str] = &["track_head."];
/// The reference loader's grid width.
pub const WIDTH: i64 = 518;
/// Value of the padding (the reference pads with white).
const PAD_VALUE: f32 = 1.0;

/// How images are brought to the VGGT grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Longer side to the width, the other a multiple of 14, padded to a square (all kept).
    Pad,
    /// Width to the width, height a multiple of 14, centre-cropped to at most the width.
    Crop,
}

/// The grid size of one image: resized (w, h) before padding or cropping.
fn resized_size(w: usize, h: usize, mode: Mode, target: i64, patch: i64) -> (usize, usize) {
    let t = target as f64;
    let p = patch as f64;
    let round14 = |x: f64| ((x / p).round_ties_even() * p) as usize;
    match mode {
        Mode::Pad if w < h => (
            round14(w as f64 * (t / h as f64)).max(patch as usize),
            target as usize,
        ),
        _ => (
            target as usize,
            round14(h as f64 * (t / w as f64)).max(patch as usize),
        ),
    }
}

/// Loads `images` and brings them to one VGGT grid: [S, 3, H, W] in [0, 1], and for each view
/// the map from that grid to its original image.
pub fn preprocess(
    images: &[InputImage],
    mode: Mode,
    width: i64,
    patch: i64,
) -> Result<(Tensor, Vec<ViewGrid>)> {
    if width <= 0 || width % patch != 0 {
        return Err(Error::Input(format!(
            "--width {width} must be a positive multiple of {patch}"
        )));
    }
    let mut maps: Vec<(Map, ViewGrid)> = Vec::with_capacity(images.len());
    for img in images {
        let map = photo(&img.path)?;
        let map = if map.channels == 1 {
            Map {
                width: map.width,
                height: map.height,
                channels: 3,
                data: map.data.iter().flat_map(|&v| [v, v, v]).collect(),
            }
        } else {
            map
        };
        let (w, h) = (map.width, map.height);
        let (nw, nh) = resized_size(w, h, mode, width, patch);
        let resized = resize_bicubic(&map, nw, nh, true);
        let mut grid = ViewGrid {
            name: img.name.clone(),
            image_width: w as u32,
            image_height: h as u32,
            scale_x: nw as f64 / w as f64,
            scale_y: nh as f64 / h as f64,
            offset_x: 0.0,
            offset_y: 0.0,
        };
        let target = width as usize;
        let placed = match mode {
            Mode::Crop if nh > target => {
                let y0 = (nh - target) / 2;
                grid.offset_y = -(y0 as f64);
                Map {
                    width: nw,
                    height: target,
                    channels: 3,
                    data: resized.data[y0 * nw * 3..(y0 + target) * nw * 3]
                        .to_vec()
                        .into(),
                }
            }
            Mode::Crop => resized,
            Mode::Pad => pad_centred(&resized, target, target, &mut grid),
        };
        maps.push((placed, grid));
    }
    let (hmax, wmax) = maps
        .iter()
        .fold((0, 0), |(h, w), (m, _)| (h.max(m.height), w.max(m.width)));
    let mut data: Vec<f32> = Vec::with_capacity(maps.len() * 3 * hmax * wmax);
    let mut grids = Vec::with_capacity(maps.len());
    for (m, mut g) in maps {
        let m = pad_centred(&m, wmax, hmax, &mut g);
        for c in 0..3 {
            data.extend(m.data.iter().skip(c).step_by(3));
        }
        grids.push(g);
    }
    let s = grids.len() as i64;
    Ok((
        Tensor::from_slice(&data).reshape([s, 3, hmax as i64, wmax as i64]),
        grids,
    ))
}

/// A photo with values in [0, 1] as the reference loader sees it: linear EXR sRGB-encoded and
/// clipped (VGGT sees display images), a transparent PNG composited onto white (`out = rgb * a + (1 - a)`; the reference does it in 8 bits, so values agree to
/// within its rounding).
fn photo(path: &Path) -> Result<Map> {
    let (mut map, alpha) = read_image_and_alpha(path)?;
    // PIL's RGBA only: a gray image's alpha is dropped by its convert("RGB").
    if let (Some(alpha), 3) = (alpha, map.channels) {
        let c = map.channels;
        for (px, a) in map.data.chunks_exact_mut(c).zip(alpha) {
            px.iter_mut()
                .for_each(|v| *v = *v * a + PAD_VALUE * (1.0 - a));
        }
    }
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("exr"))
    {
        map.data
            .iter_mut()
            .for_each(|v| *v = linear_to_srgb(v.clamp(0.0, 1.0)));
    }
    Ok(map)
}

/// `m` centred in a `w` x `h` canvas of white, the grid's offsets moved with it.
fn pad_centred(m: &Map, w: usize, h: usize, grid: &mut ViewGrid) -> Map {
    if (m.width, m.height) == (w, h) {
        return m.clone();
    }
    let (left, top) = ((w - m.width) / 2, (h - m.height) / 2);
    grid.offset_x += left as f64;
    grid.offset_y += top as f64;
    let mut out = Map::filled(w, h, 3, PAD_VALUE);
    for y in 0..m.height {
        let src = &m.data[y * m.width * 3..(y + 1) * m.width * 3];
        let dst = ((y + top) * w + left) * 3;
        out.data[dst..dst + src.len()].copy_from_slice(src);
    }
    out
}

/// The weights file of `spec`: a `.safetensors` file, a folder holding `model.safetensors`, or
/// a Hub id resolved through the Hugging Face cache. The PyTorch pickle the vggt README
/// downloads (`model.pt`) is refused with the command that converts it: reading a pickle means
/// running its code, which a file from elsewhere must not get to do.
pub fn weights_file(spec: &str) -> Result<PathBuf> {
    let p = Path::new(spec);
    if p.is_file() {
        return if is_pickle(p) {
            Err(pickle_refused(p))
        } else {
            Ok(p.to_path_buf())
        };
    }
    let files = hub::ModelFiles {
        required: vec![hub::Need::one(WEIGHTS_FILE)],
        optional: vec![CONFIG_FILE.to_string()],
    };
    let root = match hub::resolve(spec, &files) {
        Ok(root) => root,
        Err(_) if p.join(PICKLE_FILE).is_file() => {
            return Err(pickle_refused(&p.join(PICKLE_FILE)))
        }
        Err(e) => return Err(e),
    };
    let file = root.join(WEIGHTS_FILE);
    if file.is_file() {
        Ok(file)
    } else if root.join(PICKLE_FILE).is_file() {
        Err(pickle_refused(&root.join(PICKLE_FILE)))
    } else {
        Err(Error::NotFound(format!(
            "{}: no {WEIGHTS_FILE}; download {VGGT_1B} (`huggingface-cli download {VGGT_1B}`) or pass the file",
            root.display()
        )))
    }
}

/// The model config beside a weights file (`config.json`, what the Hub repo of a
/// `PyTorchModelHubMixin` model holds), if there is one.
pub fn config_beside(weights: &Path) -> Option<PathBuf> {
    weights
        .parent()
        .map(|d| d.join(CONFIG_FILE))
        .filter(|c| c.is_file())
}

/// Whether `path` is a PyTorch checkpoint: a zip (`torch.save` since 1.6) or a bare pickle
/// (protocol 2 and up start with 0x80), by its first bytes.
fn is_pickle(path: &Path) -> bool {
    let mut head = [0u8; 4];
    let read =
        std::fs::File::open(path).and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head));
    read.is_ok() && (head == *b"PK\x03\x04" || head[0] == 0x80)
}

fn pickle_refused(path: &Path) -> Error {
    let out = path.with_file_name(WEIGHTS_FILE);
    Error::format(
        path,
        format!(
            "is a PyTorch pickle, which geoid does not read (loading one runs code from the file). \
             Convert it once with torch and safetensors installed:\n  python -c \"import torch; from safetensors.torch import save_file; \
             sd = torch.load('{}', map_location='cpu', weights_only=True); \
             save_file({{k: v.contiguous().clone() for k, v in sd.items()}}, '{}')\"\n\
             then pass {} (or download {VGGT_1B}'s {WEIGHTS_FILE} with `huggingface-cli download {VGGT_1B} {WEIGHTS_FILE}`).",
            path.display(),
            out.display(),
            out.display()
        ),
    )
}

/// A loaded VGGT.
pub struct VggtGeometry {
    model: Vggt,
    _vs: VarStore,
    device: Device,
}

impl VggtGeometry {
    /// Builds `config`'s model on `device` and loads `file` strictly (the track head skipped);
    /// at bf16 or f16 the aggregator runs as under the reference's autocast.
    pub fn load(
        file: &Path,
        config: &VggtConfig,
        device: Device,
        precision: Precision,
    ) -> Result<Self> {
        let mut vs = VarStore::new(device);
        let model = Vggt::new(vs.root(), config)?;
        weights::load(&vs, file, IGNORED)?;
        if precision != Precision::F32 {
            model.autocast(precision.kind());
        }
        vs.freeze();
        Ok(Self {
            model,
            _vs: vs,
            device,
        })
    }

    /// The model's config.
    pub fn config(&self) -> &VggtConfig {
        &self.model.config
    }

    /// Geometry of the preprocessed `images` [S, 3, H, W] whose grids are `views`.
    pub fn geometry(&self, images: &Tensor, views: Vec<ViewGrid>) -> Result<Geometry> {
        check_memory(self.device, images, &self.model.config)?;
        let out = tch::no_grad(|| self.model.forward(&images.to_device(self.device)))?;
        let s = images.size();
        let (h, w) = (s[2] as usize, s[3] as usize);
        let flat = |t: &Tensor| -> Result<Vec<f32>> {
            Ok(Vec::<f32>::try_from(
                t.to_device(Device::Cpu)
                    .to_kind(Kind::Float)
                    .contiguous()
                    .flatten(0, -1),
            )?)
        };
        let extrinsic = flat(&out.extrinsic)?;
        let intrinsic = flat(&out.intrinsic)?;
        let cameras = (0..views.len())
            .map(|i| {
                Camera::from_f32(
                    &extrinsic[i * 12..(i + 1) * 12],
                    &intrinsic[i * 9..(i + 1) * 9],
                )
            })
            .collect();
        let g = Geometry {
            views,
            width: w,
            height: h,
            world_points: flat(&out.world_points)?.into(),
            world_points_conf: flat(&out.world_points_conf)?.into(),
            depth: flat(&out.depth)?.into(),
            depth_conf: flat(&out.depth_conf)?.into(),
            cameras,
        };
        g.validate()?;
        Ok(g)
    }
}

/// Refuses a run whose activations would not fit in the memory available, before allocating
/// them: the kept aggregator layers, the tokens of one block and a chunk of DPT features (the
/// residual stream is f32 at any precision), against MemAvailable on the CPU and the free
/// memory `nvidia-smi` reports for a GPU (libtorch does not report it through tch; without
/// `nvidia-smi` a GPU run that does not fit fails with libtorch's out-of-memory error).
fn check_memory(device: Device, images: &Tensor, cfg: &VggtConfig) -> Result<()> {
    let s = images.size();
    let (frames, h, w) = (s[0] as f64, s[2] as f64, s[3] as f64);
    let p = cfg.patch_size as f64;
    let tokens = frames * ((h / p) * (w / p) + 1.0 + cfg.num_register_tokens as f64);
    let c = cfg.embed_dim as f64;
    let kept = cfg.kept_layers().len() as f64;
    let chunk = frames.min(cfg.dpt.frames_chunk_size.max(1) as f64);
    let bytes = 4.0
        * (kept * tokens * 2.0 * c
            + 12.0 * tokens * c
            + chunk * h * w * cfg.dpt.features as f64 * 8.0);
    let (avail, place) = match device {
        Device::Cuda(i) => (gpu_free_bytes(i), format!("free on GPU {i}")),
        _ => (mem_available(), "available".to_string()),
    };
    if let Some(avail) = avail {
        if bytes > avail as f64 {
            return Err(Error::Input(format!(
                "{} frames of {}x{} need about {:.1} GB for VGGT's activations, {:.1} GB are {place}; use fewer views (--views) or a smaller --width",
                frames,
                w,
                h,
                bytes / 1e9,
                avail as f64 / 1e9
            )));
        }
    }
    Ok(())
}

/// The free memory of CUDA device `index` by `nvidia-smi` (a `nounits` query is in MiB).
fn gpu_free_bytes(index: usize) -> Option<u64> {
    let mib = crate::device::nvidia_smi(index, "memory.free")?;
    Some(mib.parse::<u64>().ok()? * 1024 * 1024)
}

fn mem_available() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    Some(line.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_sizes_follow_the_reference_loader() {
        // 4:3 landscape at 518: height round(392.1 / 14) * 14 = 392; portrait in pad mode swaps.
        assert_eq!(resized_size(1036, 784, Mode::Pad, 518, 14), (518, 392));
        assert_eq!(resized_size(784, 1036, Mode::Pad, 518, 14), (392, 518));
        assert_eq!(resized_size(784, 1036, Mode::Crop, 518, 14), (518, 686));
        // Already the right size: untouched.
        assert_eq!(resized_size(518, 392, Mode::Crop, 518, 14), (518, 392));
    }

    #[test]
    fn transparent_photos_are_composited_onto_white() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.png");
        // 14 x 14 RGBA, colour (51, 102, 153) = (0.2, 0.4, 0.6), alpha 0.6 (153) except the
        // first pixel, which is fully transparent.
        let mut px: Vec<u8> = (0..14 * 14).flat_map(|_| [51, 102, 153, 153]).collect();
        px[3] = 0;
        let file = std::fs::File::create(&path).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), 14, 14);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&px).unwrap();
        w.finish().unwrap();
        let images = [InputImage {
            name: "v".into(),
            path,
        }];
        // The image already fits a 14-wide crop grid: no resampling.
        let (t, _) = preprocess(&images, Mode::Crop, 14, 14).unwrap();
        let at = |c: i64, y: i64, x: i64| f64::try_from(t.get(0).get(c).get(y).get(x)).unwrap();
        // 0.2 * 0.6 + 0.4 = 0.52, 0.4 * 0.6 + 0.4 = 0.64, 0.6 * 0.6 + 0.4 = 0.76.
        for (c, want) in [(0, 0.52), (1, 0.64), (2, 0.76)] {
            assert!((at(c, 5, 5) - want).abs() < 1e-6, "{c}: {}", at(c, 5, 5));
            assert!((at(c, 0, 0) - 1.0).abs() < 1e-6);
        }
    }
}
