//! Initial noise of the sampler: from a seeded generator per view (the same numbers on every
//! device and batch size, keyed by the view's name), or from a file another implementation
//! wrote, so two implementations can be compared on the same draws.

use std::path::Path;

use geoid_core::io::safetensors::SafetensorsFile;
use geoid_core::rng::{hash_str, mix64, SplitMix64};
use tch::Tensor;

use crate::error::{Error, Result};

/// Standard normal noise of `shape` for the view `name`, ensemble member `member`: a
/// SplitMix64 stream seeded from (seed, name, member), Box-Muller.
pub fn seeded(seed: u64, name: &str, member: usize, shape: &[i64]) -> Tensor {
    let key = mix64(seed ^ mix64(hash_str(name) ^ mix64(member as u64 + 1)));
    let mut rng = SplitMix64::new(key);
    let n: i64 = shape.iter().product();
    let data: Vec<f32> = (0..n).map(|_| rng.next_normal() as f32).collect();
    Tensor::from_slice(&data).reshape(shape)
}

/// Noise read from a safetensors file: one tensor per view named by its stem, shape
/// [E?, C, h, w], or a single tensor `noise` [S, C, h, w] (or [S, E, C, h, w]) in the order of
/// `names`.
pub struct NoiseFile {
    file: SafetensorsFile,
    names: Vec<String>,
}

impl NoiseFile {
    /// Opens `path` for the views `names` (in the sorted order the images were taken in).
    pub fn open(path: &Path, names: &[String]) -> Result<Self> {
        let file = SafetensorsFile::open(path)?;
        let has_all = names.iter().all(|n| file.info(n).is_some());
        if !has_all && file.info("noise").is_none() {
            let missing: Vec<&str> = names
                .iter()
                .filter(|n| file.info(n).is_none())
                .map(String::as_str)
                .take(5)
                .collect();
            return Err(Error::format(
                path,
                format!(
                    "needs one tensor per view named by its image stem, or one tensor `noise` [S, C, h, w]; missing: {}",
                    missing.join(", ")
                ),
            ));
        }
        Ok(Self {
            file,
            names: names.to_vec(),
        })
    }

    /// The noise of the view `name` for `members` ensemble members, checked against `shape`
    /// [C, h, w]; returns [members, C, h, w]. The single `noise` tensor is indexed by the
    /// view's position among all the images' names.
    pub fn get(&mut self, name: &str, members: usize, shape: &[i64]) -> Result<Tensor> {
        let path = self.file.path().to_path_buf();
        let index = self.names.iter().position(|n| n == name).ok_or_else(|| {
            Error::format(
                &path,
                format!("has no noise for view {name} (not among the images it was opened for)"),
            )
        })?;
        let want: Vec<usize> = shape.iter().map(|&d| d as usize).collect();
        let (dims, data, label) = if self.file.info(name).is_some() {
            let (dims, data) = self.file.read_f32(name)?;
            (dims, data, format!("tensor {name}"))
        } else {
            let (dims, data) = self.file.read_f32("noise")?;
            if dims.first() != Some(&self.names.len()) {
                return Err(Error::format(
                    &path,
                    format!(
                        "tensor noise has shape {dims:?}; its first axis must be the {} views",
                        self.names.len()
                    ),
                ));
            }
            let per: usize = dims[1..].iter().product();
            let slice = data[index * per..(index + 1) * per].to_vec();
            (
                dims[1..].to_vec(),
                slice,
                format!("noise[{index}] (view {name})"),
            )
        };
        let ok_single = members == 1 && dims == want;
        let mut with_members = vec![members];
        with_members.extend_from_slice(&want);
        if !ok_single && dims != with_members {
            return Err(Error::format(
                &path,
                format!(
                    "{label} has shape {dims:?}; the processing grid needs {want:?}{}",
                    if members > 1 {
                        format!(" per slice, [{members}, ...] in all (one per ensemble member, or per RGB<->X modality)")
                    } else {
                        String::new()
                    }
                ),
            ));
        }
        let mut full = vec![members as i64];
        full.extend_from_slice(shape);
        Ok(Tensor::from_slice(&data).reshape(&full))
    }
}
