//! Hand-checkable geometry and predictions shared by the export tests.

use crate::camera::Camera;
use crate::geometry::Geometry;
use crate::grid::ViewGrid;
use crate::map::Map;
use crate::predictions::Predictions;

/// One view `a` of a 4x2 image predicted on a 4x4 grid padded by one row above and below
/// (offset_y = 1): grid row r holds image row r - 1. Albedo (r, g, b) = (x / 4, y / 4,
/// 0.5), roughness x / 4, metallic y / 4, at grid pixel (x, y).
pub(crate) fn padded() -> Predictions {
    let grid = ViewGrid {
        name: "a".into(),
        image_width: 4,
        image_height: 2,
        scale_x: 1.0,
        scale_y: 1.0,
        offset_x: 0.0,
        offset_y: 1.0,
    };
    let px = |f: &dyn Fn(usize, usize) -> Vec<f32>, c: usize| Map {
        width: 4,
        height: 4,
        channels: c,
        data: (0..16).flat_map(|i| f(i % 4, i / 4)).collect(),
    };
    let q = |v: usize| v as f32 / 4.0;
    Predictions {
        views: vec![grid],
        grids_assumed: false,
        maps: [
            Some(vec![px(&|x, y| vec![q(x), q(y), 0.5], 3)]),
            Some(vec![px(&|x, _| vec![q(x)], 1)]),
            Some(vec![px(&|_, y| vec![q(y)], 1)]),
        ],
    }
}

/// One 4x2 view `a` (grid = image), 90 degrees about z, t = (1, 2, 3), K = [[2, 0, 1.5], [0, 3,
/// 0.5]], with the given depth (8 values).
pub(crate) fn hand(depth: Vec<f32>) -> Geometry {
    let cam = Camera {
        extrinsic: [
            [0.0, -1.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, 2.0],
            [0.0, 0.0, 1.0, 3.0],
        ],
        intrinsic: [[2.0, 0.0, 1.5], [0.0, 3.0, 0.5], [0.0, 0.0, 1.0]],
    };
    let view = ViewGrid::whole_image("a", 4, 2, 4, 2);
    Geometry::from_depth(vec![view], 4, 2, depth, None, vec![cam])
}
