//! The checks every export makes of the geometry before it writes anything.

use crate::error::{Error, Result};
use crate::geometry::Geometry;

/// Shapes, cameras and grids that both exports need.
pub(crate) fn check_geometry(g: &Geometry) -> Result<()> {
    if g.num_views() == 0 || g.width == 0 || g.height == 0 {
        return Err(Error::input(format!(
            "geometry is empty ({} views of {}x{}): nothing to export",
            g.num_views(),
            g.width,
            g.height
        )));
    }
    g.validate()?;
    if let Some(v) = g.views.iter().find(|v| !v.is_valid()) {
        return Err(Error::input(format!(
            "geometry: view `{}` has an unusable grid map (scale {} x {}, offset {} x {}, image \
             {}x{})",
            v.name, v.scale_x, v.scale_y, v.offset_x, v.offset_y, v.image_width, v.image_height
        )));
    }
    Ok(())
}
