//! `geoid._native`: the engine-free core of geoid (geometry and prediction files, the voxel
//! consensus, the guidance targets, the held-out consistency metric) on NumPy arrays. The
//! Python package `geoid` wraps it with docstrings and type hints; see `python/geoid`.
//!
//! Arrays come in as float32 (anything else is refused by the argument's name). C-contiguous
//! ones are lent to the core (`geoid_core::buffer::Floats`: the array is held and read in place),
//! others copied once in C order; the work runs with the GIL released. Errors are the CLI's messages as Python exceptions: `FileNotFoundError` /
//! `OSError` for files the system refused, `ValueError` for content and inputs.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use std::sync::Arc;

use geoid_core::buffer::{Floats, Lender};
use geoid_core::camera::Camera;
use geoid_core::consensus::{self, file as consensus_file, ConsensusConfig};
use geoid_core::evaluation::consistency::{consistency, VoxelSet};
use geoid_core::evaluation::quality::quality;
use geoid_core::geometry::Geometry as CoreGeometry;
use geoid_core::grid::ViewGrid;
use geoid_core::map::Map;
use geoid_core::predictions::{Modality, Predictions as CorePredictions};
use numpy::{
    PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A core error as the Python exception a user expects, with the CLI's message.
fn py_err(e: geoid_core::Error) -> PyErr {
    let msg = e.to_string();
    match &e {
        geoid_core::Error::Io { cause, .. } if cause.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(msg)
        }
        geoid_core::Error::Io { .. } => PyOSError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// An error of the CLI's readers (anyhow), with its chain of causes as the CLI prints it.
fn any_err(e: anyhow::Error) -> PyErr {
    match e.downcast_ref::<geoid_core::Error>() {
        Some(geoid_core::Error::Io { cause, .. })
            if cause.kind() == std::io::ErrorKind::NotFound =>
        {
            PyFileNotFoundError::new_err(format!("{e:#}"))
        }
        _ => PyValueError::new_err(format!("{e:#}")),
    }
}

/// A float32 NumPy array lent to the core: the array object is held, so its memory lives as
/// long as any geometry or map that reads it.
struct NumpyLender {
    _array: Py<PyArrayDyn<f32>>,
    ptr: *const f32,
    len: usize,
}

// SAFETY: the array's buffer lives while `_array` holds a reference (NumPy's `resize` refuses an
// array that others reference, unless told `refcheck=False`), and `ptr` is its aligned,
// C-contiguous data. Not writing to it while geoid holds it is the caller's part of the
// `Lender` contract, as documented on the Python side (as for `torch.from_numpy`).
unsafe impl Lender for NumpyLender {
    fn values(&self) -> &[f32] {
        // SAFETY: as above.
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }
}

// SAFETY: `Py` is Send + Sync and the pointed-to memory is only read.
unsafe impl Send for NumpyLender {}
// SAFETY: as above.
unsafe impl Sync for NumpyLender {}

/// The values of an array in C order with its shape. `copy` as NumPy's: `None` lends the
/// array's memory to the core when its layout allows (C-contiguous, aligned) and copies it
/// otherwise, `True` always copies, `False` refuses an array that would need a copy.
fn values(
    name: &str,
    a: &PyReadonlyArrayDyn<'_, f32>,
    dims: usize,
    copy: Option<bool>,
) -> PyResult<(Vec<usize>, Floats)> {
    let shape = a.shape().to_vec();
    if shape.len() != dims {
        return Err(PyValueError::new_err(format!(
            "`{name}` has shape {shape:?}: expected {dims} dimensions"
        )));
    }
    // as_slice also accepts Fortran order (its memory order): only C order is lent as is.
    let in_place = match a.as_slice() {
        Ok(s) if a.is_c_contiguous() && s.as_ptr().is_aligned() => Some(s),
        _ => None,
    };
    let data = match (in_place, copy) {
        (Some(s), None | Some(false)) => Floats::lent(Arc::new(NumpyLender {
            _array: a.as_unbound().clone_ref(a.py()),
            ptr: s.as_ptr(),
            len: s.len(),
        })),
        (Some(s), Some(true)) => Floats::from(s.to_vec()),
        (None, Some(false)) => {
            return Err(PyValueError::new_err(format!(
                "`{name}` is not a C-contiguous, aligned array, so geoid would have to copy it: \
                 pass copy=None, or np.ascontiguousarray({name})"
            )))
        }
        (None, _) => a.as_array().iter().copied().collect(),
    };
    Ok((shape, data))
}

fn check_shape(name: &str, shape: &[usize], want: &[usize]) -> PyResult<()> {
    if shape != want {
        return Err(PyValueError::new_err(format!(
            "`{name}` has shape {shape:?}, expected {want:?}"
        )));
    }
    Ok(())
}

fn view_names(names: Option<Vec<String>>, s: usize) -> PyResult<Vec<String>> {
    match names {
        None => Ok((0..s).map(ViewGrid::default_name).collect()),
        Some(n) if n.len() == s => Ok(n),
        Some(n) => Err(PyValueError::new_err(format!(
            "{} view names for {s} views",
            n.len()
        ))),
    }
}

/// The views' grids: the given maps from each grid to its image (JSON list of
/// `{name, image_width, image_height, scale_x, scale_y, offset_x, offset_y}`), or grids that
/// cover whole images of the grid's own size.
fn grids(
    names: Vec<String>,
    grids_json: Option<&str>,
    w: usize,
    h: usize,
) -> PyResult<Vec<ViewGrid>> {
    let Some(text) = grids_json else {
        return Ok(names
            .into_iter()
            .map(|n| ViewGrid::whole_image(n, w as u32, h as u32, w, h))
            .collect());
    };
    let given: Vec<ViewGrid> =
        serde_json::from_str(text).map_err(|e| PyValueError::new_err(format!("grids: {e}")))?;
    if given.len() != names.len() {
        return Err(PyValueError::new_err(format!(
            "{} grids for {} views",
            given.len(),
            names.len()
        )));
    }
    if let Some(g) = given.iter().find(|g| !g.is_valid()) {
        return Err(PyValueError::new_err(format!(
            "grid of view `{}`: scales must be positive and finite, offsets finite, image sizes positive",
            g.name
        )));
    }
    Ok(given)
}

/// The names of `views`, in order (Geometry, Predictions and Consensus each list theirs).
fn names_of(views: &[ViewGrid]) -> Vec<String> {
    views.iter().map(|v| v.name.clone()).collect()
}

/// `views` as the JSON list of grids the Python side reads.
fn grids_json_of(views: &[ViewGrid]) -> String {
    serde_json::to_string(views).unwrap_or_default()
}

/// Scene geometry: per-view world points, confidences, depth and cameras on one grid.
#[pyclass(module = "geoid._native", frozen)]
pub struct Geometry {
    inner: CoreGeometry,
}

#[pymethods]
impl Geometry {
    /// Geometry from arrays (see the Python docstring).
    #[new]
    #[pyo3(signature = (world_points, conf, depth, extrinsic, intrinsic, names=None, depth_conf=None, grids_json=None, copy=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        world_points: PyReadonlyArrayDyn<'_, f32>,
        conf: PyReadonlyArrayDyn<'_, f32>,
        depth: PyReadonlyArrayDyn<'_, f32>,
        extrinsic: PyReadonlyArrayDyn<'_, f32>,
        intrinsic: PyReadonlyArrayDyn<'_, f32>,
        names: Option<Vec<String>>,
        depth_conf: Option<PyReadonlyArrayDyn<'_, f32>>,
        grids_json: Option<&str>,
        copy: Option<bool>,
    ) -> PyResult<Self> {
        let (ps, points) = values("world_points", &world_points, 4, copy)?;
        let (s, h, w) = (ps[0], ps[1], ps[2]);
        check_shape("world_points", &ps, &[s, h, w, 3])?;
        let (cs, conf) = values("conf", &conf, 3, copy)?;
        check_shape("conf", &cs, &[s, h, w])?;
        let (ds, depth) = values("depth", &depth, 3, copy)?;
        check_shape("depth", &ds, &[s, h, w])?;
        let (es, ext) = values("extrinsic", &extrinsic, 3, Some(true))?;
        check_shape("extrinsic", &es, &[s, 3, 4])?;
        let (is, int) = values("intrinsic", &intrinsic, 3, Some(true))?;
        check_shape("intrinsic", &is, &[s, 3, 3])?;
        let depth_conf = match depth_conf {
            Some(dc) => {
                let (dcs, dc) = values("depth_conf", &dc, 3, copy)?;
                check_shape("depth_conf", &dcs, &[s, h, w])?;
                dc
            }
            None => vec![1.0; s * h * w].into(),
        };
        if s == 0 {
            return Err(PyValueError::new_err("geometry of zero views"));
        }
        let views = grids(view_names(names, s)?, grids_json, w, h)?;
        py.detach(|| {
            let inner = CoreGeometry {
                views,
                width: w,
                height: h,
                world_points: points,
                world_points_conf: conf,
                depth,
                depth_conf,
                cameras: (0..s)
                    .map(|i| Camera::from_f32(&ext[i * 12..(i + 1) * 12], &int[i * 9..(i + 1) * 9]))
                    .collect(),
            };
            inner.validate().map_err(py_err)?;
            Ok(Geometry {
                inner: inner.into_shared(),
            })
        })
    }

    /// Reads geometry.safetensors, a VGGT predictions.npz, a COLMAP model folder or a rendered
    /// scene folder, as `geoid consensus --geometry` does.
    #[staticmethod]
    #[pyo3(signature = (path, depth_maps=None))]
    fn read(py: Python<'_>, path: PathBuf, depth_maps: Option<PathBuf>) -> PyResult<Self> {
        if !path.exists() {
            return Err(PyFileNotFoundError::new_err(format!(
                "{}: no such geometry file or COLMAP model folder",
                path.display()
            )));
        }
        py.detach(|| {
            let inner = geoid_method::inputs::read_geometry(&path, depth_maps.as_deref())
                .map_err(any_err)?
                .into_shared();
            Ok(Geometry { inner })
        })
    }

    /// Number of views.
    #[getter]
    fn num_views(&self) -> usize {
        self.inner.num_views()
    }

    /// Grid width and height.
    #[getter]
    fn shape(&self) -> (usize, usize) {
        (self.inner.height, self.inner.width)
    }

    /// View names, in order.
    #[getter]
    fn names(&self) -> Vec<String> {
        names_of(&self.inner.views)
    }

    /// The views' grids (name, image size, scale and offset) as JSON text.
    #[getter]
    fn grids_json(&self) -> String {
        grids_json_of(&self.inner.views)
    }

    /// `[S, H, W, 3]` world points (a copy).
    #[getter]
    fn world_points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let g = &self.inner;
        shaped(py, &g.world_points, &[g.num_views(), g.height, g.width, 3])
    }

    /// `[S, H, W]` point confidences (a copy).
    #[getter]
    fn conf<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let g = &self.inner;
        shaped(
            py,
            &g.world_points_conf,
            &[g.num_views(), g.height, g.width],
        )
    }

    /// `[S, H, W]` depth (a copy).
    #[getter]
    fn depth<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let g = &self.inner;
        shaped(py, &g.depth, &[g.num_views(), g.height, g.width])
    }

    /// `[S, 3, 4]` camera-from-world [R|t], OpenCV axes.
    #[getter]
    fn extrinsic<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let e: Vec<f32> = self
            .inner
            .cameras
            .iter()
            .flat_map(|c| c.extrinsic_f32())
            .collect();
        shaped(py, &e, &[self.inner.num_views(), 3, 4])
    }

    /// `[S, 3, 3]` intrinsics in grid pixels.
    #[getter]
    fn intrinsic<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let k: Vec<f32> = self
            .inner
            .cameras
            .iter()
            .flat_map(|c| c.intrinsic_f32())
            .collect();
        shaped(py, &k, &[self.inner.num_views(), 3, 3])
    }

    fn __repr__(&self) -> String {
        format!(
            "Geometry({} views of {}x{})",
            self.inner.num_views(),
            self.inner.width,
            self.inner.height
        )
    }
}

fn shaped<'py>(
    py: Python<'py>,
    data: &[f32],
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
    PyArray1::from_slice(py, data).reshape(shape.to_vec())
}

fn modality(name: &str) -> PyResult<Modality> {
    Modality::ALL
        .into_iter()
        .find(|m| m.name() == name)
        .ok_or_else(|| {
            PyValueError::new_err(format!(
                "unknown modality `{name}` (albedo, roughness, metallic)"
            ))
        })
}

/// Per-view intrinsic maps (albedo, roughness, metallic), linear values.
#[pyclass(module = "geoid._native", frozen)]
pub struct Predictions {
    inner: CorePredictions,
}

#[pymethods]
impl Predictions {
    /// Predictions from `{modality: [S, h, w, C] float32}` (C = 3 for albedo, 1 otherwise).
    #[new]
    #[pyo3(signature = (maps, names=None, grids_json=None, copy=None))]
    fn new(
        maps: &Bound<'_, PyDict>,
        names: Option<Vec<String>>,
        grids_json: Option<&str>,
        copy: Option<bool>,
    ) -> PyResult<Self> {
        let mut out: [Option<Vec<Map>>; 3] = [None, None, None];
        let mut views: Option<usize> = None;
        let mut size = (0, 0);
        for (k, v) in maps.iter() {
            let name: String = k.extract()?;
            let m = modality(&name)?;
            let arr: PyReadonlyArrayDyn<'_, f32> = v.extract().map_err(|e| {
                PyValueError::new_err(format!(
                    "maps[{name:?}]: {e} (a float32 NumPy array is needed)"
                ))
            })?;
            let (shape, data) = values(&format!("maps[{name:?}]"), &arr, 4, copy)?;
            let (s, h, w, c) = (shape[0], shape[1], shape[2], shape[3]);
            if c != m.channels() {
                return Err(PyValueError::new_err(format!(
                    "maps[{name:?}] has {c} channels, {name} has {}",
                    m.channels()
                )));
            }
            if views.is_some_and(|n| n != s) {
                return Err(PyValueError::new_err(format!(
                    "maps[{name:?}] holds {s} views, another modality {}",
                    views.unwrap_or_default()
                )));
            }
            views = Some(s);
            size = (w, h);
            // Shared first, so that the per-view parts of a copied array are not copied again.
            let data = data.into_shared();
            let per = h * w * c;
            out[m.index()] = Some(
                (0..s)
                    .map(|i| Map {
                        width: w,
                        height: h,
                        channels: c,
                        data: data.part(i * per..(i + 1) * per),
                    })
                    .collect(),
            );
        }
        let Some(s) = views else {
            return Err(PyValueError::new_err(
                "no maps: give at least one of albedo, roughness, metallic",
            ));
        };
        let inner = CorePredictions {
            views: grids(view_names(names, s)?, grids_json, size.0, size.1)?,
            grids_assumed: grids_json.is_none(),
            maps: out,
        };
        inner.validate(Path::new("predictions")).map_err(py_err)?;
        Ok(Predictions { inner })
    }

    /// Reads a predictions folder or predictions.safetensors, as the CLI does.
    #[staticmethod]
    fn read(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        py.detach(|| {
            let inner = geoid_method::inputs::read_predictions(&path)
                .map_err(any_err)?
                .into_shared();
            Ok(Predictions { inner })
        })
    }

    /// Reads true maps as `geoid eval --gt` does: a rendered scene's `gt/` folder with NaN
    /// wherever the scene's depth sees no surface, any other truth as it is.
    #[staticmethod]
    fn read_truth(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        py.detach(|| {
            let inner = geoid_method::inputs::read_truth(&path)
                .map_err(any_err)?
                .into_shared();
            Ok(Predictions { inner })
        })
    }

    /// View names, in order.
    #[getter]
    fn names(&self) -> Vec<String> {
        names_of(&self.inner.views)
    }

    /// The views' grids (name, image size, scale and offset) as JSON text.
    #[getter]
    fn grids_json(&self) -> String {
        grids_json_of(&self.inner.views)
    }

    /// The modalities present.
    #[getter]
    fn modalities(&self) -> Vec<&'static str> {
        self.inner
            .modalities()
            .into_iter()
            .map(Modality::name)
            .collect()
    }

    /// The maps of `modality` as `[S, h, w, C]` (views must share one size).
    fn get<'py>(
        &self,
        py: Python<'py>,
        modality_name: &str,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let m = modality(modality_name)?;
        let maps = self.inner.get(m).ok_or_else(|| {
            PyValueError::new_err(format!("the predictions hold no {modality_name}"))
        })?;
        let (w, h) = (maps[0].width, maps[0].height);
        if maps.iter().any(|x| (x.width, x.height) != (w, h)) {
            return Err(PyValueError::new_err(
                "the views' maps differ in size: read them one view at a time",
            ));
        }
        let data: Vec<f32> = maps.iter().flat_map(|x| x.data.iter().copied()).collect();
        shaped(py, &data, &[maps.len(), h, w, m.channels()])
    }
}

/// The voxel consensus and the per-view guidance targets.
#[pyclass(module = "geoid._native", frozen)]
pub struct Consensus {
    inner: consensus::Consensus,
}

#[pymethods]
impl Consensus {
    /// Reads a consensus file (`geoid consensus` output).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        py.detach(|| {
            let mut inner = consensus_file::read(&path).map_err(py_err)?;
            // The file holds the counts; the run's seconds and peak memory are in the `.json`
            // beside it, when it is there (so that a loaded consensus saved again keeps them).
            let measured = std::fs::read_to_string(consensus_file::summary_path(&path))
                .ok()
                .and_then(|t| serde_json::from_str::<consensus::Summary>(&t).ok());
            if let Some(m) = measured {
                inner.summary.seconds = m.seconds;
                inner.summary.peak_rss_bytes = m.peak_rss_bytes;
            }
            Ok(Consensus { inner })
        })
    }

    /// Writes the consensus file and its `.json` summary, as `geoid consensus --out` does.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| {
            if consensus_file::summary_path(&path) == path {
                return Err(PyValueError::new_err(format!(
                    "{}: the summary goes next to the file with `.json`; use e.g. consensus.safetensors",
                    path.display()
                )));
            }
            consensus_file::write(&path, &self.inner).map_err(py_err)?;
            consensus_file::write_summary(&path, &self.inner.summary).map_err(py_err)
        })
    }

    /// View names, in order.
    #[getter]
    fn names(&self) -> Vec<String> {
        names_of(&self.inner.views)
    }

    /// The summary (counts, voxel size, seconds per stage) as JSON text.
    #[getter]
    fn summary_json(&self) -> String {
        serde_json::to_string(&self.inner.summary).unwrap_or_default()
    }

    /// The settings as JSON text.
    #[getter]
    fn config_json(&self) -> String {
        serde_json::to_string(&self.inner.config).unwrap_or_default()
    }

    /// Voxel side.
    #[getter]
    fn voxel_size(&self) -> f64 {
        self.inner.voxel_size
    }

    /// Number of voxels.
    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Voxel arrays: `center` [N, 3], `views` [N], `points` [N], `heldout` [N] (bool), and per
    /// modality `<m>` and `<m>_sigma` [N, C].
    fn voxels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = &self.inner;
        let n = c.len();
        let d = PyDict::new(py);
        let centre: Vec<f64> = (0..n).flat_map(|v| c.centre(v)).collect();
        d.set_item("center", PyArray1::from_vec(py, centre).reshape([n, 3])?)?;
        d.set_item("views", PyArray1::from_slice(py, &c.n_views))?;
        d.set_item("points", PyArray1::from_slice(py, &c.n_points))?;
        d.set_item("heldout", PyArray1::from_slice(py, &c.heldout))?;
        for m in &c.modalities {
            let ch = m.modality.channels();
            let name = m.modality.name();
            d.set_item(name, PyArray1::from_slice(py, &m.value).reshape([n, ch])?)?;
            d.set_item(
                format!("{name}_sigma"),
                PyArray1::from_slice(py, &m.sigma).reshape([n, ch])?,
            )?;
        }
        Ok(d)
    }

    /// The targets of `modality`, one dict per view: `pixel` [T, 2] (x, y on the view's
    /// prediction grid, pixel centres at integers), `value` [T, C], `weight` [T], `voxel` [T].
    fn targets<'py>(
        &self,
        py: Python<'py>,
        modality_name: &str,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let m = modality(modality_name)?;
        let t = self
            .inner
            .targets
            .iter()
            .find(|t| t.modality == m)
            .ok_or_else(|| {
                PyValueError::new_err(format!("the consensus has no {modality_name} targets"))
            })?;
        t.views
            .iter()
            .map(|l| {
                let d = PyDict::new(py);
                let n = l.pixel.len();
                let pixel: Vec<f32> = l.pixel.iter().flatten().copied().collect();
                d.set_item("pixel", PyArray1::from_vec(py, pixel).reshape([n, 2])?)?;
                let value: Bound<'py, PyArray2<f32>> =
                    PyArray1::from_slice(py, &l.value).reshape([n, m.channels()])?;
                d.set_item("value", value)?;
                d.set_item("weight", PyArray1::from_slice(py, &l.weight))?;
                d.set_item("voxel", PyArray1::from_slice(py, &l.voxels))?;
                Ok(d)
            })
            .collect()
    }
}

/// A setting that names one of several choices (`conf_mode="quantile"`), parsed as the CLI
/// parses it.
fn named_choice<T: std::str::FromStr<Err = String>>(
    key: &str,
    v: &Bound<'_, PyAny>,
) -> PyResult<T> {
    let text: String = v
        .extract()
        .map_err(|e| PyValueError::new_err(format!("consensus setting `{key}`: {e}")))?;
    text.parse()
        .map_err(|e| PyValueError::new_err(format!("consensus setting `{key}`: {e}")))
}

/// The consensus settings from keyword arguments: the defaults of `geoid consensus`, each
/// named key replacing one; an unknown key or a value of the wrong type is an error naming it.
fn config_from(settings: Option<&Bound<'_, PyDict>>) -> PyResult<ConsensusConfig> {
    let mut c = ConsensusConfig::default();
    let Some(settings) = settings else {
        return Ok(c);
    };
    for (k, v) in settings.iter() {
        let key: String = k.extract()?;
        let bad = |e: PyErr| PyValueError::new_err(format!("consensus setting `{key}`: {e}"));
        match key.as_str() {
            "conf_mode" => c.conf_mode = named_choice(&key, &v)?,
            "tau_c" => c.tau_c = v.extract().map_err(bad)?,
            "alpha" => c.alpha = v.extract().map_err(bad)?,
            "voxel_size" => c.voxel_size = v.extract().map_err(bad)?,
            "n_min" => c.n_min = v.extract().map_err(bad)?,
            "holdout" => c.holdout = v.extract().map_err(bad)?,
            "seed" => c.seed = v.extract().map_err(bad)?,
            "eps" => c.eps = v.extract().map_err(bad)?,
            "outlier_k" => c.outlier_k = v.extract().map_err(bad)?,
            "sigma_floor" => c.sigma_floor = v.extract().map_err(bad)?,
            "nn_samples" => c.nn_samples = v.extract().map_err(bad)?,
            "targets" => c.targets = named_choice(&key, &v)?,
            "estimator" => c.estimator = named_choice(&key, &v)?,
            _ => {
                return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                    "unknown consensus setting `{key}` (conf_mode, tau_c, alpha, voxel_size, n_min, holdout, seed, eps, outlier_k, sigma_floor, nn_samples, targets, estimator)"
                )))
            }
        }
    }
    Ok(c)
}

/// Runs phase 2 with the settings of `geoid consensus` as keyword arguments.
#[pyfunction]
#[pyo3(signature = (geometry, predictions, **settings))]
fn run_consensus(
    py: Python<'_>,
    geometry: &Geometry,
    predictions: &Predictions,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<Consensus> {
    let config = config_from(settings)?;
    py.detach(|| {
        let matched = predictions
            .inner
            .clone()
            .matched_to(&geometry.inner.views, Path::new("predictions"))
            .map_err(py_err)?;
        let inner = consensus::run(geometry.inner.clone(), &matched, &config).map_err(py_err)?;
        Ok(Consensus { inner })
    })
}

/// The consensus stage of a `geoid run` output folder (OUT/geometry.safetensors and
/// OUT/unguided/ in, OUT/consensus.safetensors out), skipped when OUT/manifest.json has it done
/// with the same inputs and settings, as `geoid run` skips it; True when it was computed.
#[pyfunction]
#[pyo3(signature = (out, **settings))]
fn run_consensus_stage(
    py: Python<'_>,
    out: PathBuf,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<bool> {
    let config = config_from(settings)?;
    py.detach(|| {
        geoid_method::consensus::run(&out, &config, &mut geoid_method::progress::Silent)
            .map_err(any_err)
    })
}

/// The held-out (or all-voxel) consistency of `predictions` on the consensus's voxels, and
/// with `truth` the quality against it (`quality`); JSON text of the shape `geoid eval --json`
/// writes.
#[pyfunction]
#[pyo3(signature = (consensus, predictions, voxels="heldout", truth=None))]
fn run_evaluate(
    py: Python<'_>,
    consensus: &Consensus,
    predictions: &Predictions,
    voxels: &str,
    truth: Option<&Predictions>,
) -> PyResult<String> {
    let set: VoxelSet = voxels.parse().map_err(PyValueError::new_err)?;
    py.detach(|| {
        let c = &consensus.inner;
        let p = predictions
            .inner
            .clone()
            .matched_to(&c.views, Path::new("predictions"))
            .map_err(py_err)?;
        let report = consistency(c, &p, set).map_err(py_err)?;
        let mut out = serde_json::to_value(report).unwrap_or_default();
        if let Some(t) = truth {
            let t = t
                .inner
                .clone()
                .matched_to(&c.views, Path::new("truth"))
                .map_err(py_err)?;
            let q = quality(&p, &t).map_err(py_err)?;
            out["quality"] = serde_json::to_value(q).unwrap_or_default();
        }
        Ok(out.to_string())
    })
}

/// The engine-free `geoid` command on `args` (program name first); its exit code.
#[pyfunction]
fn cli(py: Python<'_>, args: Vec<OsString>) -> u8 {
    py.detach(|| geoid_cli::engine_free::main(args))
}

/// The default settings of `geoid consensus`, as JSON text.
#[pyfunction]
fn default_config_json() -> String {
    serde_json::to_string(&ConsensusConfig::default()).unwrap_or_default()
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Geometry>()?;
    m.add_class::<Predictions>()?;
    m.add_class::<Consensus>()?;
    m.add_function(wrap_pyfunction!(run_consensus, m)?)?;
    m.add_function(wrap_pyfunction!(run_consensus_stage, m)?)?;
    m.add_function(wrap_pyfunction!(run_evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(default_config_json, m)?)?;
    m.add_function(wrap_pyfunction!(cli, m)?)?;
    Ok(())
}
