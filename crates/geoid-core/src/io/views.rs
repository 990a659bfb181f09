//! The `views` metadata entry that every per-view file carries: which image each slice of its
//! tensors came from and how its grid maps to that image.

use std::path::Path;

use crate::error::{Error, Result};
use crate::grid::ViewGrid;

/// The metadata key.
pub const VIEWS_KEY: &str = "views";

/// Views of a file, and whether they were assumed because the file carried none.
pub struct ParsedViews {
    /// One grid per view, in tensor order.
    pub views: Vec<ViewGrid>,
    /// True when the file had no `views` entry and whole-image grids named `view_000`, ... were
    /// assumed (the image size is then the grid size until a file that knows better says so).
    pub assumed: bool,
}

/// Parses the `views` entry of `path`, or assumes whole-image views when it is absent.
pub fn parse_views(
    path: &Path,
    json: Option<&str>,
    count: usize,
    grid_w: usize,
    grid_h: usize,
) -> Result<ParsedViews> {
    let Some(json) = json else {
        tracing::warn!(
            "{}: no `views` metadata; taking each view to cover its whole image, named view_000, view_001, ...",
            path.display()
        );
        let views = (0..count)
            .map(|i| {
                ViewGrid::whole_image(
                    ViewGrid::default_name(i),
                    grid_w as u32,
                    grid_h as u32,
                    grid_w,
                    grid_h,
                )
            })
            .collect();
        return Ok(ParsedViews {
            views,
            assumed: true,
        });
    };
    let views = parse_view_list(path, json)?;
    if views.len() != count {
        return Err(Error::format(
            path,
            format!(
                "`views` metadata lists {} views but the tensors hold {count}",
                views.len()
            ),
        ));
    }
    Ok(ParsedViews {
        views,
        assumed: false,
    })
}

/// Parses a JSON list of view grids (a `views` entry or a `views.json` file) and checks that
/// every grid map is usable and every name unique.
pub fn parse_view_list(path: &Path, json: &str) -> Result<Vec<ViewGrid>> {
    let views: Vec<ViewGrid> = serde_json::from_str(json).map_err(|e| {
        Error::format(
            path,
            format!("`views` is not a list of {{name, image_width, image_height, scale_x, scale_y, offset_x, offset_y}}: {e}"),
        )
    })?;
    if let Some(bad) = views.iter().find(|v| !v.is_valid()) {
        return Err(Error::format(
            path,
            format!(
                "view `{}` has an invalid grid map (sizes must be > 0, scales > 0 and finite)",
                bad.name
            ),
        ));
    }
    check_unique_names(path, &views)?;
    Ok(views)
}

/// View names must be unique: they are the key that matches views across files.
pub fn check_unique_names(path: &Path, views: &[ViewGrid]) -> Result<()> {
    let mut names: Vec<&str> = views.iter().map(|v| v.name.as_str()).collect();
    names.sort_unstable();
    if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
        return Err(Error::format(
            path,
            format!("view name `{}` appears twice", w[0]),
        ));
    }
    Ok(())
}

/// The JSON of a `views` entry.
pub fn views_json(views: &[ViewGrid]) -> String {
    serde_json::to_string(views).expect("views serialise")
}
