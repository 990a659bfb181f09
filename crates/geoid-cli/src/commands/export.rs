//! `geoid export`: geometry, and the per-view material maps on it, in the formats other 3D
//! tools open. The writers live in `geoid_core::export`; this wires the inputs.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use geoid_core::export::gltf::write_gltf_textures;
use geoid_core::export::materials::{copy_images, write_material_folders, MaterialFolders};
use geoid_core::export::nerfstudio::{write_transforms, NerfstudioExport};
use geoid_core::export::{write_colmap, write_ply, ColmapExport, Colors, PointOptions, MAX_POINTS};
use geoid_core::geometry::Geometry;
use geoid_core::io::image::{read_image, PngBits};
use geoid_core::io::photos::list_images;
use geoid_core::map::Map;
use geoid_core::predictions::Predictions;

use geoid_method::inputs::{check_output, read_geometry, read_predictions};

/// The export formats.
#[derive(Subcommand)]
pub enum Export {
    /// A COLMAP model, text (cameras.txt, images.txt, points3D.txt) and binary (.bin), with
    /// PINHOLE cameras on the original images and, unless --no-depth-maps, dense depth maps in
    /// COLMAP's .bin format under OUT/../stereo/depth_maps, so COLMAP, nerfstudio or gsplat
    /// tools take the scene.
    Colmap(Args),
    /// A binary PLY point cloud (x, y, z, red, green, blue) of the confident points.
    Ply(Args),
    /// A 3DGS material scene as MatSpray / Relightable 3DGS read it: OUT/images/ (the photos),
    /// OUT/sparse/0/ (COLMAP model, .bin and .txt), OUT/stereo/depth_maps/, and
    /// OUT/SPLIT/PREDICTOR_baseColor/IMAGE_basecolor.png (8-bit sRGB),
    /// .._roughness/IMAGE_roughness.png and .._metallic/IMAGE_metallic.png (8-bit linear),
    /// every map resampled onto its photo (IMAGE: the photo's file name up to its first dot). Train MatSpray with --base_color_folder
    /// train/geoid_baseColor --roughness_folder train/geoid_roughness --metallic_folder
    /// train/geoid_metallic.
    Matspray(MatsprayArgs),
    /// A nerfstudio dataset: OUT/transforms.json (OpenGL camera-to-world, per-frame fl_x, fl_y,
    /// cx, cy, w, h), OUT/images/, OUT/depth/ (16-bit PNG, millimetres), OUT/sparse_pc.ply, and
    /// the maps in OUT/albedo/ (sRGB), OUT/roughness/, OUT/metallic/ (linear) named by the
    /// non-standard per-frame keys albedo_file_path, roughness_file_path, metallic_file_path.
    /// nerfstudio's default dataparser (nerfstudio-data, as `ns-train splatfacto --data OUT` uses)
    /// loads it.
    Nerfstudio(NerfstudioArgs),
    /// glTF 2.0 metallic-roughness textures per view: OUT/VIEW_baseColor.png (sRGB) and
    /// OUT/VIEW_orm.png (R occlusion = 1, G roughness, B metallic; linear), on the photo's
    /// pixels. Needs only predictions (their grid maps say where each photo lies).
    Gltf(GltfArgs),
}

/// Options of the geometry exports.
#[derive(clap::Args)]
pub struct Args {
    /// Geometry: geometry.safetensors, a VGGT predictions.npz or a COLMAP model folder.
    #[arg(long, value_name = "FILE|DIR")]
    pub geometry: PathBuf,
    /// Output: a folder (colmap) or a .ply file (ply).
    #[arg(long, value_name = "PATH")]
    pub out: PathBuf,
    /// The photos: points take their colours, and COLMAP images their file names.
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    #[command(flatten)]
    pub points: PointArgs,
    /// colmap: no depth maps.
    #[arg(long)]
    pub no_depth_maps: bool,
}

/// Which points are exported.
#[derive(clap::Args)]
pub struct PointArgs {
    /// Keep points with confidence at or above this quantile (pooled over views).
    #[arg(long, default_value_t = 0.35)]
    pub conf_quantile: f64,
    /// At most this many points (an even stride over the confident ones).
    #[arg(long, default_value_t = MAX_POINTS)]
    pub max_points: usize,
}

/// Where the maps come from: a `geoid run` folder, or predictions (and geometry) given apart.
#[derive(clap::Args)]
pub struct MapSource {
    /// A `geoid run` output folder: its geometry.safetensors and guided/ predictions (the
    /// consistent maps), unless --geometry or --predictions say otherwise.
    #[arg(long, value_name = "OUT")]
    pub run: Option<PathBuf>,
    /// Predictions: a predictions folder or predictions.safetensors (e.g. OUT/unguided to
    /// export the unguided maps, or a scene's gt/ for the true ones).
    #[arg(long, value_name = "DIR|FILE")]
    pub predictions: Option<PathBuf>,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// PNG sample depth of the maps (MatSpray and most tools read 8).
    #[arg(long, value_enum, default_value = "8")]
    pub bits: Bits,
}

/// PNG sample depth.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Bits {
    /// 8 bits per sample.
    #[value(name = "8")]
    Eight,
    /// 16 bits per sample (linear data bands less in the darks).
    #[value(name = "16")]
    Sixteen,
}

/// Options of the exports that write cameras beside the maps.
#[derive(clap::Args)]
pub struct SceneArgs {
    #[command(flatten)]
    pub source: MapSource,
    /// Geometry: geometry.safetensors, a VGGT predictions.npz, a COLMAP model folder or a
    /// rendered scene folder (default with --run: OUT/geometry.safetensors).
    #[arg(long, value_name = "FILE|DIR")]
    pub geometry: Option<PathBuf>,
    /// The photos the geometry was estimated from (the views by file stem): copied into
    /// OUT/images/ and colouring the points.
    #[arg(long, value_name = "DIR")]
    pub images: PathBuf,
    #[command(flatten)]
    pub points: PointArgs,
}

/// Options of `geoid export matspray`.
#[derive(clap::Args)]
pub struct MatsprayArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// The split folder the maps go under.
    #[arg(long, default_value = "train")]
    pub split: String,
    /// The predictor name in the folder names (PREDICTOR_baseColor, ...).
    #[arg(long, default_value = "geoid")]
    pub predictor: String,
}

/// Options of `geoid export nerfstudio`.
#[derive(clap::Args)]
pub struct NerfstudioArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// No depth/ maps (and no depth_file_path keys).
    #[arg(long)]
    pub no_depth: bool,
}

/// Options of `geoid export gltf`.
#[derive(clap::Args)]
pub struct GltfArgs {
    #[command(flatten)]
    pub source: MapSource,
}

/// The photos of the geometry's views, by name: their pixels and files.
fn photos(g: &Geometry, dir: &Path) -> Result<(Vec<Map>, Vec<PathBuf>)> {
    let listed = list_images(dir)?;
    let mut maps = Vec::new();
    let mut paths = Vec::new();
    for v in &g.views {
        let img = listed.iter().find(|i| i.name == v.name).with_context(|| {
            format!(
                "{}: no image named {} for the geometry's view; pass the photos the geometry \
                 was estimated from",
                dir.display(),
                v.name
            )
        })?;
        maps.push(read_image(&img.path)?);
        paths.push(img.path.clone());
    }
    Ok((maps, paths))
}

fn file_names(paths: &[PathBuf]) -> Vec<String> {
    paths
        .iter()
        .map(|p| {
            p.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
        .collect()
}

impl PointArgs {
    fn options<'a>(&self, colors: Colors<'a>) -> PointOptions<'a> {
        PointOptions {
            conf_quantile: self.conf_quantile,
            max_points: self.max_points,
            colors,
        }
    }
}

impl MapSource {
    fn bits(&self) -> PngBits {
        match self.bits {
            Bits::Eight => PngBits::Eight,
            Bits::Sixteen => PngBits::Sixteen,
        }
    }

    /// The predictions file or folder: --predictions, else OUT/guided of --run.
    fn predictions_path(&self) -> Result<PathBuf> {
        match (&self.predictions, &self.run) {
            (Some(p), _) => Ok(p.clone()),
            (None, Some(run)) => Ok(run.join("guided")),
            (None, None) => {
                bail!("no maps to export: pass --run OUT (a geoid run folder) or --predictions P")
            }
        }
    }
}

/// What the scene exports write from.
struct Scene {
    g: Geometry,
    /// The photos' pixels (point colours).
    photos: Vec<Map>,
    /// Their file names under OUT/images/.
    names: Vec<String>,
    /// The maps, in the geometry's view order.
    p: Predictions,
}

impl SceneArgs {
    fn geometry_path(&self) -> Result<PathBuf> {
        match (&self.geometry, &self.source.run) {
            (Some(g), _) => Ok(g.clone()),
            (None, Some(run)) => Ok(run.join("geometry.safetensors")),
            (None, None) => {
                bail!("no cameras to export: pass --run OUT (a geoid run folder) or --geometry G")
            }
        }
    }

    /// Geometry, photos and predictions (matched to the geometry's views), after refusing an
    /// output in or around any of them, with the photos copied into OUT/images/.
    fn load(&self) -> Result<Scene> {
        let (geometry, predictions) = (self.geometry_path()?, self.source.predictions_path()?);
        check_output(&self.source.out, &[&geometry, &predictions, &self.images])?;
        let g = read_geometry(&geometry, None)?;
        let (photos, paths) = photos(&g, &self.images)?;
        let p = read_predictions(&predictions)?.matched_to(&g.views, &predictions)?;
        let names = copy_images(&self.source.out.join("images"), &paths)?;
        Ok(Scene {
            g,
            photos,
            names,
            p,
        })
    }
}

/// Runs an export.
pub fn run(e: Export) -> Result<()> {
    match e {
        Export::Colmap(a) => geometry_export(a, true),
        Export::Ply(a) => geometry_export(a, false),
        Export::Matspray(a) => matspray(a),
        Export::Nerfstudio(a) => nerfstudio(a),
        Export::Gltf(a) => gltf(a),
    }
}

fn geometry_export(a: Args, colmap: bool) -> Result<()> {
    let mut inputs: Vec<&Path> = vec![&a.geometry];
    inputs.extend(a.images.as_deref());
    check_output(&a.out, &inputs)?;
    let g = read_geometry(&a.geometry, None)?;
    let (maps, names) = match &a.images {
        Some(dir) => {
            let (m, paths) = photos(&g, dir)?;
            (Some(m), Some(file_names(&paths)))
        }
        None => (None, None),
    };
    let points = a
        .points
        .options(maps.as_deref().map_or(Colors::None, Colors::Image));
    if colmap {
        let opts = ColmapExport {
            points,
            image_names: names.as_deref(),
            depth_maps: !a.no_depth_maps,
            ..ColmapExport::default()
        };
        let s = write_colmap(&a.out, &g, &opts)?;
        eprintln!(
            "COLMAP model (.txt and .bin) in {}: {} images, {} points{}",
            s.model_dir.display(),
            s.images,
            s.points,
            s.depth_dir
                .map(|d| format!(", depth maps in {}", d.display()))
                .unwrap_or_default()
        );
    } else {
        let n = write_ply(&a.out, &g, &points)?;
        eprintln!("{n} points in {}", a.out.display());
    }
    Ok(())
}

fn matspray(a: MatsprayArgs) -> Result<()> {
    let Scene {
        g,
        photos,
        names,
        p,
    } = a.scene.load()?;
    let out = &a.scene.source.out;
    let opts = ColmapExport {
        points: a.scene.points.options(Colors::Image(&photos)),
        image_names: Some(&names),
        depth_dir: Some(out.join("stereo").join("depth_maps")),
        ..ColmapExport::default()
    };
    let s = write_colmap(&out.join("sparse").join("0"), &g, &opts)?;
    let folders = MaterialFolders {
        split: a.split,
        predictor: a.predictor,
        bits: a.scene.source.bits(),
    };
    let m = write_material_folders(out, &p, &names, &folders)?;
    eprintln!(
        "MatSpray scene in {}: {} images, {} points, maps in {}",
        out.display(),
        s.images,
        s.points,
        m.folders
            .iter()
            .map(|(_, d)| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}

fn nerfstudio(a: NerfstudioArgs) -> Result<()> {
    let scene = a.scene.load()?;
    let out = &a.scene.source.out;
    let opts = NerfstudioExport {
        image_names: &scene.names,
        maps: Some(&scene.p),
        bits: a.scene.source.bits(),
        depth: !a.no_depth,
        points: Some(a.scene.points.options(Colors::Image(&scene.photos))),
    };
    let s = write_transforms(out, &scene.g, &opts)?;
    eprintln!(
        "nerfstudio dataset in {}: {} frames, {} points{}",
        out.display(),
        s.frames,
        s.points.unwrap_or(0),
        if s.depth_clipped > 0 {
            format!(
                "; {} depth pixels beyond 65.535 m written as 0",
                s.depth_clipped
            )
        } else {
            String::new()
        }
    );
    Ok(())
}

fn gltf(a: GltfArgs) -> Result<()> {
    let predictions = a.source.predictions_path()?;
    check_output(&a.source.out, &[&predictions])?;
    let p = read_predictions(&predictions)?;
    let s = write_gltf_textures(&a.source.out, &p, a.source.bits())?;
    eprintln!(
        "glTF textures for {} views in {}",
        s.files.len(),
        a.source.out.display()
    );
    Ok(())
}
