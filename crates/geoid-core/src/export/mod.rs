//! Exports of a [`Geometry`](crate::geometry::Geometry) that other 3-D tools open: a COLMAP model in both of COLMAP's
//! formats (text and binary, plus dense depth maps in COLMAP's `.bin` format) and a binary PLY
//! point cloud. The per-view material maps go out through [`materials`] (the folders the 3DGS
//! material pipelines read), [`nerfstudio`] (`transforms.json`) and [`gltf`] (packed textures),
//! all on the cameras written here.
//!
//! Conventions, chosen so that [`colmap::read`](crate::geometry::colmap::read) reads an export back as
//! the same cameras and depth maps:
//! - Cameras: one `PINHOLE` camera per view, at the size of the view's ORIGINAL image
//!   (`image_width x image_height` of its [`ViewGrid`](crate::grid::ViewGrid)). This project's grid intrinsics use
//!   `grid_u = (image_u + 0.5) * scale_x - 0.5 + offset_x` with pixel centres at integers;
//!   COLMAP puts the centre of the top-left pixel at (0.5, 0.5), so `colmap_u = image_u + 0.5`
//!   and `grid_u = colmap_u * scale_x - 0.5 + offset_x`. Hence `fx = fx_grid / scale_x` and
//!   `cx = (cx_grid + 0.5 - offset_x) / scale_x`, the same per axis for y: the exact inverse of
//!   the reader. COLMAP's pinhole has no skew, so a camera with skew is refused.
//! - Poses: the camera-from-world `[R | t]` is COLMAP's `cam_from_world`; `R` becomes a unit
//!   Hamilton quaternion `(qw, qx, qy, qz)` with `qw >= 0`. Camera and image ids are the view
//!   index + 1.
//! - Image names: `opts.image_names` when given, else view name + `opts.image_extension`. They
//!   must be relative, without `..` or whitespace (COLMAP cuts names at the first space).
//! - Depth maps: `<depth_dir>/<image name>.geometric.bin`, an ASCII header
//!   `width&height&1&` and little-endian f32 in row-major `[H, W]` order, as COLMAP's
//!   `Mat<float>::Write` lays them out; 0 where there is no valid depth. COLMAP depth maps cover
//!   the whole image, so a grid with padding or a crop (offsets, or a scale that does not fill
//!   the grid) is resampled, nearest pixel, onto the whole-image grid of
//!   `round(image_width * scale_x) x round(image_height * scale_y)` pixels; a whole-image grid
//!   is written as it is. Depth is along the optical axis, so the values need no change.
//!   Only what the reader (and tools that read COLMAP depth maps) need is written: COLMAP's
//!   own `stereo_fusion` also wants the images, normal maps and `.cfg` files of a workspace.
//! - Points: the confident points, as the consensus picks them: finite point and confidence,
//!   on the image (not padding), and `world_points_conf >=` the `conf_quantile` quantile of
//!   those candidates' confidences pooled over views ([`stats::quantile`](crate::stats::quantile)). At most
//!   `max_points` are kept by an even, deterministic stride over the candidates in view then
//!   pixel order.
//! - Colours: see [`Colors`]; values in `[0, 1]` become `round(255 * v)` with no transfer
//!   curve applied, so pass display-encoded (sRGB) values, e.g. images as
//!   [`read_image`](crate::io::image::read_image) returns them; grey 128 without colours.

mod cameras;
mod check;
pub mod colmap;
mod colmap_bin;
pub mod gltf;
pub mod materials;
pub mod nerfstudio;
pub mod ply;
pub mod points;
#[cfg(test)]
mod testing;
#[cfg(test)]
mod tests;

pub use colmap::{write_colmap, ColmapExport, ColmapSummary};
pub use ply::{write_ply, PlyExport};
pub use points::{Colors, PointOptions, MAX_POINTS};
