//! Per-view intrinsic maps of any predictor: albedo (3 channels), roughness and metallicity,
//! always in linear space in memory.
//!
//! Two interchangeable on-disk forms: a folder with one subfolder per view ([`folder`]) and one
//! `predictions.safetensors` ([`file`](mod@file)). Ground-truth maps use the same forms.

pub mod file;
pub mod folder;

use std::path::Path;

use crate::error::{Error, Result};
use crate::grid::ViewGrid;
use crate::map::Map;

/// An intrinsic modality. Modalities are separate everywhere: each has its own consensus, its own
/// targets and its own score.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Modality {
    /// Diffuse base colour, linear RGB.
    Albedo,
    /// Perceptual roughness in `[0, 1]`.
    Roughness,
    /// Metallicity in `[0, 1]`.
    Metallic,
}

impl Modality {
    /// Every modality, in file order.
    pub const ALL: [Modality; 3] = [Modality::Albedo, Modality::Roughness, Modality::Metallic];

    /// The name used in file and tensor names.
    pub fn name(self) -> &'static str {
        match self {
            Modality::Albedo => "albedo",
            Modality::Roughness => "roughness",
            Modality::Metallic => "metallic",
        }
    }

    /// Values per pixel.
    pub fn channels(self) -> usize {
        match self {
            Modality::Albedo => 3,
            Modality::Roughness | Modality::Metallic => 1,
        }
    }

    /// Position in [`Modality::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Predictions of S views. A modality is either present for every view or absent.
#[derive(Clone, Debug, PartialEq)]
pub struct Predictions {
    /// One grid per view: how the view's maps relate to its original image.
    pub views: Vec<ViewGrid>,
    /// True when the source carried no grid metadata: each map is then taken to cover its whole
    /// image, and the image size is taken from the geometry when the two are matched.
    pub grids_assumed: bool,
    /// Per modality (indexed by [`Modality::index`]), one map per view.
    pub maps: [Option<Vec<Map>>; 3],
}

impl Predictions {
    /// The maps of a modality, if present.
    pub fn get(&self, m: Modality) -> Option<&[Map]> {
        self.maps[m.index()].as_deref()
    }

    /// These predictions with clones that share their maps' values (see
    /// [`Floats::into_shared`](crate::buffer::Floats::into_shared)).
    pub fn into_shared(self) -> Self {
        Predictions {
            maps: self.maps.map(|maps| {
                maps.map(|v| {
                    v.into_iter()
                        .map(|m| Map {
                            data: m.data.into_shared(),
                            ..m
                        })
                        .collect()
                })
            }),
            ..self
        }
    }

    /// The modalities present.
    pub fn modalities(&self) -> Vec<Modality> {
        Modality::ALL
            .into_iter()
            .filter(|m| self.get(*m).is_some())
            .collect()
    }

    /// Checks channel counts and that each view's maps share one size.
    pub fn validate(&self, source: &Path) -> Result<()> {
        for m in self.modalities() {
            let maps = self.get(m).expect("present");
            if maps.len() != self.views.len() {
                return Err(Error::format(
                    source,
                    format!(
                        "{} has {} views, the file lists {}",
                        m.name(),
                        maps.len(),
                        self.views.len()
                    ),
                ));
            }
            for (map, view) in maps.iter().zip(&self.views) {
                if map.channels != m.channels() {
                    return Err(Error::format(
                        source,
                        format!(
                            "view `{}`: {} has {} channels, expected {}",
                            view.name,
                            m.name(),
                            map.channels,
                            m.channels()
                        ),
                    ));
                }
                if map.data.len() != map.width * map.height * map.channels
                    || map.width == 0
                    || map.height == 0
                {
                    return Err(Error::format(
                        source,
                        format!(
                            "view `{}`: {} map is empty or malformed",
                            view.name,
                            m.name()
                        ),
                    ));
                }
            }
        }
        for (i, view) in self.views.iter().enumerate() {
            let sizes: Vec<(usize, usize)> = self
                .modalities()
                .iter()
                .map(|m| {
                    let map = &self.get(*m).expect("present")[i];
                    (map.width, map.height)
                })
                .collect();
            if sizes.windows(2).any(|w| w[0] != w[1]) {
                return Err(Error::format(
                    source,
                    format!("view `{}`: modalities differ in size {sizes:?}; all maps of a view must share one grid", view.name),
                ));
            }
        }
        Ok(())
    }

    /// Size `(width, height)` of view `i`'s maps, if any modality is present.
    pub fn size_of(&self, i: usize) -> Option<(usize, usize)> {
        self.modalities().first().map(|m| {
            let map = &self.get(*m).expect("present")[i];
            (map.width, map.height)
        })
    }

    /// Reorders the views to follow `reference` (the geometry's views): by name, or by order when
    /// this source carries no names. Where grids were assumed, they are rebuilt to cover the
    /// reference view's original image. Views of this source that the reference lacks are dropped.
    pub fn matched_to(self, reference: &[ViewGrid], source: &Path) -> Result<Predictions> {
        let by_name: Vec<Option<usize>> = reference
            .iter()
            .map(|r| self.views.iter().position(|v| v.name == r.name))
            .collect();
        let order: Vec<usize> = if by_name.iter().all(|i| i.is_some()) {
            by_name.into_iter().map(|i| i.expect("all found")).collect()
        } else if self.grids_assumed && self.views.len() == reference.len() {
            (0..reference.len()).collect()
        } else {
            let missing: Vec<&str> = reference
                .iter()
                .zip(&by_name)
                .filter(|(_, i)| i.is_none())
                .map(|(r, _)| r.name.as_str())
                .take(5)
                .collect();
            return Err(Error::format(
                source,
                format!(
                    "has no predictions for view(s) {missing:?} of the geometry ({} views here, {} in the geometry); \
                     predict every view of the geometry, or pass the geometry of these views",
                    self.views.len(),
                    reference.len()
                ),
            ));
        };
        let Predictions {
            views,
            grids_assumed,
            maps,
        } = self;
        let maps = maps.map(|m| {
            m.map(|mut list| {
                order
                    .iter()
                    .map(|&i| std::mem::replace(&mut list[i], Map::filled(0, 0, 0, 0.0)))
                    .collect::<Vec<_>>()
            })
        });
        let mut out = Predictions {
            views: Vec::new(),
            grids_assumed: false,
            maps,
        };
        for (k, (&i, r)) in order.iter().zip(reference).enumerate() {
            let v = if grids_assumed {
                let (w, h) = out
                    .size_of(k)
                    .unwrap_or((r.image_width as usize, r.image_height as usize));
                ViewGrid::whole_image(r.name.clone(), r.image_width, r.image_height, w, h)
            } else {
                let v = views[i].clone();
                if (v.image_width, v.image_height) != (r.image_width, r.image_height) {
                    return Err(Error::format(
                        source,
                        format!(
                            "view `{}` comes from a {}x{} image here but from a {}x{} image in the geometry",
                            v.name, v.image_width, v.image_height, r.image_width, r.image_height
                        ),
                    ));
                }
                v
            };
            out.views.push(v);
        }
        Ok(out)
    }
}
