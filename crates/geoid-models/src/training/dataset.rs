//! The procedural training renders (`scripts/training/render_training.py`) as tensors: per
//! view the photo, the 5-channel target in the model's output space and the mask of pixels
//! that see a surface.

use std::path::{Path, PathBuf};

use geoid_core::io::image::{linear_to_srgb, read_image};
use geoid_core::map::Map;
use tch::Tensor;

use crate::error::{Error, Result};

/// Every `VALIDATION_EVERY`-th scene is held out for the validation loss.
pub const VALIDATION_EVERY: usize = 50;

/// Views of a split, stacked.
#[derive(Debug)]
pub struct Split {
    /// Photos [N, 3, S, S] in [-1, 1] (sRGB).
    pub images: Tensor,
    /// Targets [N, 5, S, S] in [-1, 1]: albedo sRGB-encoded, roughness, metallicity.
    pub targets: Tensor,
    /// 1 where the pixel sees a surface, 0 on the sky [N, 1, S, S].
    pub mask: Tensor,
}

impl Split {
    /// Number of views.
    pub fn len(&self) -> i64 {
        self.images.size()[0]
    }

    /// Whether it has none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The training and validation splits of a render folder.
#[derive(Debug)]
pub struct Dataset {
    /// Training views.
    pub train: Split,
    /// Validation views (every [`VALIDATION_EVERY`]-th scene).
    pub validation: Split,
    /// Scenes read.
    pub scenes: usize,
    /// Side of the renders.
    pub size: i64,
}

fn scene_dirs(root: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(root).map_err(|e| Error::io(root, e))?;
    let mut dirs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("done.json").is_file())
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        return Err(Error::NotFound(format!(
            "{}: no finished scenes (folders with done.json); render them with scripts/training/render_training.py",
            root.display()
        )));
    }
    Ok(dirs)
}

fn plane(map: &Map, channel: usize, path: &Path, size: usize) -> Result<Vec<f32>> {
    if map.width != size || map.height != size {
        return Err(Error::format(
            path,
            format!(
                "is {} x {}; the scene's photo is {size} x {size}",
                map.width, map.height
            ),
        ));
    }
    Ok(map
        .data
        .chunks_exact(map.channels)
        .map(|p| p[channel.min(map.channels - 1)])
        .collect())
}

/// One view, channel-major.
struct View {
    /// Photo [3 * S * S] in [-1, 1].
    image: Vec<f32>,
    /// Target [5 * S * S] in [-1, 1].
    target: Vec<f32>,
    /// Surface mask [S * S].
    mask: Vec<f32>,
    /// Side S.
    size: usize,
}

fn read_view(dir: &Path, k: usize) -> Result<View> {
    let photo_path = dir.join(format!("{k}.png"));
    let photo = read_image(&photo_path)?;
    let size = photo.width;
    let mut image = Vec::with_capacity(3 * size * size);
    for c in 0..3 {
        image.extend(
            plane(&photo, c, &photo_path, size)?
                .iter()
                .map(|v| v * 2.0 - 1.0),
        );
    }
    let albedo_path = dir.join(format!("{k}_albedo.exr"));
    let albedo = read_image(&albedo_path)?;
    let mut target = Vec::with_capacity(5 * size * size);
    for c in 0..3 {
        target.extend(
            plane(&albedo, c, &albedo_path, size)?
                .iter()
                .map(|v| linear_to_srgb(v.clamp(0.0, 1.0)) * 2.0 - 1.0),
        );
    }
    for m in ["roughness", "metallic"] {
        let path = dir.join(format!("{k}_{m}.png"));
        let map = read_image(&path)?;
        target.extend(plane(&map, 0, &path, size)?.iter().map(|v| v * 2.0 - 1.0));
    }
    let depth_path = dir.join(format!("{k}_depth.png"));
    let depth = read_image(&depth_path)?;
    let mask = plane(&depth, 0, &depth_path, size)?
        .iter()
        .map(|&d| if d > 0.0 { 1.0 } else { 0.0 })
        .collect();
    Ok(View {
        image,
        target,
        mask,
        size,
    })
}

#[derive(Default)]
struct Stack {
    images: Vec<f32>,
    targets: Vec<f32>,
    mask: Vec<f32>,
    n: i64,
}

impl Stack {
    fn into_split(self, s: i64) -> Split {
        Split {
            images: Tensor::from_slice(&self.images).reshape([self.n, 3, s, s]),
            targets: Tensor::from_slice(&self.targets).reshape([self.n, 5, s, s]),
            mask: Tensor::from_slice(&self.mask).reshape([self.n, 1, s, s]),
        }
    }
}

/// Reads every finished scene under `root` (at most `max_scenes` when given), calling
/// `progress` after each.
pub fn read_dataset(
    root: &Path,
    max_scenes: Option<usize>,
    mut progress: impl FnMut(usize, usize),
) -> Result<Dataset> {
    let mut dirs = scene_dirs(root)?;
    if let Some(m) = max_scenes {
        dirs.truncate(m);
    }
    let (mut train, mut validation) = (Stack::default(), Stack::default());
    let mut size = None;
    for (i, dir) in dirs.iter().enumerate() {
        let done_path = dir.join("done.json");
        let done: serde_json::Value = crate::config::read_json(&done_path)?;
        let views = done["views"]
            .as_u64()
            .ok_or_else(|| Error::format(&done_path, "has no 'views' count"))?;
        let stack = if i % VALIDATION_EVERY == VALIDATION_EVERY - 1 {
            &mut validation
        } else {
            &mut train
        };
        for k in 0..views as usize {
            let View {
                image,
                target,
                mask,
                size: s,
            } = read_view(dir, k)?;
            if *size.get_or_insert(s) != s {
                return Err(Error::format(
                    &dir.join(format!("{k}.png")),
                    format!("is {s} px; the other renders are {} px", size.unwrap_or(s)),
                ));
            }
            stack.images.extend(image);
            stack.targets.extend(target);
            stack.mask.extend(mask);
            stack.n += 1;
        }
        progress(i + 1, dirs.len());
    }
    let s = size.unwrap_or(0) as i64;
    Ok(Dataset {
        train: train.into_split(s),
        validation: validation.into_split(s),
        scenes: dirs.len(),
        size: s,
    })
}
