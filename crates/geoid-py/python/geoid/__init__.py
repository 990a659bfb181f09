"""Geo-ID from Python: make per-view intrinsic maps consistent across the views of a scene.

The engine-free core of geoid on NumPy arrays - no tensor engine, no libtorch:

- :class:`Geometry` - per-view world points, confidences, depth and cameras (VGGT's output, a
  COLMAP model, or your own), from arrays or from a file;
- :class:`Predictions` - per-view albedo / roughness / metallic maps of any single-view
  predictor, from arrays or from a folder;
- :func:`consensus` - phase 2 of the paper: the voxel consensus (weighted median, MAD) and,
  for every view, the sparse guidance targets (pixel, value, weight) that a guided sampling
  loop pulls the view towards;
- :func:`evaluate` - the held-out consistency metric (and quality against ground truth).

Settings and defaults are those of ``geoid consensus`` (the paper's). Errors carry the
command line's messages: ``FileNotFoundError`` / ``OSError`` for files, ``ValueError`` for
content and mismatched inputs. Arrays must be float32 (other dtypes are refused by name).

C-contiguous arrays are used in place, not copied (``copy=None``, the default, as
``torch.from_numpy`` shares memory): the geometry or predictions then read your array's memory
for as long as they live - and a consensus made from a geometry keeps its depth array for
evaluation - so don't write to them meanwhile (writing while geoid works, from another thread,
is a data race). Other layouts are copied once in C
order; ``copy=True`` always copies, ``copy=False`` refuses an array that would need a copy.
Cameras (a few numbers per view) are always copied. The work runs with the GIL released.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Dict, List, Mapping, Optional, Sequence, Union

import numpy as np

from . import _native

__all__ = [
    "Geometry",
    "Predictions",
    "Consensus",
    "ViewTargets",
    "consensus",
    "consensus_stage",
    "evaluate",
    "grid",
    "DEFAULTS",
]

PathLike = Union[str, "os.PathLike[str]"]

#: The defaults of ``geoid consensus`` (the paper's, section 3.5).
DEFAULTS: Dict[str, object] = json.loads(_native.default_config_json())


def _f32(name: str, a: object) -> np.ndarray:
    """A float32 array, or a TypeError that names the argument."""
    if not isinstance(a, np.ndarray):
        raise TypeError(f"`{name}` must be a NumPy array, got {type(a).__name__}")
    if a.dtype != np.float32:
        raise TypeError(
            f"`{name}` has dtype {a.dtype}; geoid takes float32 (use `{name}.astype(np.float32)`)"
        )
    return a


def grid(
    image_width: int,
    image_height: int,
    scale_x: float,
    scale_y: float,
    offset_x: float = 0.0,
    offset_y: float = 0.0,
) -> Dict[str, float]:
    """How a view's grid relates to its original image: grid = scale * image + offset per axis
    (pixel centres at integers; a positive offset is padding on the left / top, a negative one
    a crop). VGGT's pad mode on a 1036 x 784 photo: ``grid(1036, 784, 0.5, 0.5, 0, 63)``."""
    return {
        "image_width": int(image_width),
        "image_height": int(image_height),
        "scale_x": float(scale_x),
        "scale_y": float(scale_y),
        "offset_x": float(offset_x),
        "offset_y": float(offset_y),
    }


def _grids_json(grids: Optional[Sequence[Mapping[str, float]]], names: Optional[Sequence[str]]) -> Optional[str]:
    if grids is None:
        return None
    grids = list(grids)
    if names is not None and len(names) != len(grids):
        raise ValueError(f"{len(names)} view names for {len(grids)} grids")
    out: List[Dict[str, object]] = []
    for i, g in enumerate(grids):
        d: Dict[str, object] = dict(g)
        d["name"] = names[i] if names is not None else d.get("name", f"view_{i:03d}")
        out.append(d)
    return json.dumps(out)


class Geometry:
    """Scene geometry on one grid of ``H x W`` pixels per view.

    Args:
        world_points: ``[S, H, W, 3]`` world coordinates of every pixel (NaN where unknown).
        conf: ``[S, H, W]`` confidence of each point (VGGT's ``world_points_conf``).
        depth: ``[S, H, W]`` depth along the optical axis.
        extrinsic: ``[S, 3, 4]`` camera-from-world ``[R|t]``, OpenCV axes.
        intrinsic: ``[S, 3, 3]`` intrinsics in pixels of this grid.
        names: view names (default ``view_000``, ...); predictions are matched by name.
        depth_conf: ``[S, H, W]`` depth confidence (default 1).
        grids: per view, how the grid relates to the original image (:func:`grid`); default:
            the grid is the whole image at its own size. Needed whenever the geometry and the
            predictions were made at different sizes, crops or paddings of the same photos.
        copy: ``None`` uses C-contiguous arrays in place and copies others, ``True`` always
            copies, ``False`` raises ``ValueError`` for an array that would need a copy.
    """

    def __init__(
        self,
        world_points: np.ndarray,
        conf: np.ndarray,
        depth: np.ndarray,
        extrinsic: np.ndarray,
        intrinsic: np.ndarray,
        names: Optional[Sequence[str]] = None,
        depth_conf: Optional[np.ndarray] = None,
        grids: Optional[Sequence[Mapping[str, float]]] = None,
        copy: Optional[bool] = None,
    ) -> None:
        self._g = _native.Geometry(
            _f32("world_points", world_points),
            _f32("conf", conf),
            _f32("depth", depth),
            _f32("extrinsic", extrinsic),
            _f32("intrinsic", intrinsic),
            None if names is None else list(names),
            None if depth_conf is None else _f32("depth_conf", depth_conf),
            _grids_json(grids, names),
            copy,
        )

    @classmethod
    def read(cls, path: PathLike, depth_maps: Optional[PathLike] = None) -> "Geometry":
        """Reads ``geometry.safetensors``, a VGGT ``predictions.npz``, a COLMAP model folder
        (dense depth in ``depth_maps``, default ``<model>/../stereo/depth_maps``) or a rendered
        scene folder, as ``geoid consensus --geometry`` does."""
        g = cls.__new__(cls)
        g._g = _native.Geometry.read(os.fspath(path), None if depth_maps is None else os.fspath(depth_maps))
        return g

    @property
    def num_views(self) -> int:
        return self._g.num_views

    @property
    def shape(self) -> tuple:
        """``(H, W)`` of the grid."""
        return self._g.shape

    @property
    def names(self) -> List[str]:
        return self._g.names

    @property
    def grids(self) -> List[Dict[str, object]]:
        """Per view, how the grid relates to its original image (the keys of :func:`grid`
        and the view's ``name``)."""
        return json.loads(self._g.grids_json)

    @property
    def world_points(self) -> np.ndarray:
        return self._g.world_points

    @property
    def conf(self) -> np.ndarray:
        return self._g.conf

    @property
    def depth(self) -> np.ndarray:
        return self._g.depth

    @property
    def extrinsic(self) -> np.ndarray:
        return self._g.extrinsic

    @property
    def intrinsic(self) -> np.ndarray:
        return self._g.intrinsic

    def __repr__(self) -> str:
        return repr(self._g)


class Predictions:
    """Per-view intrinsic maps in linear values.

    Args:
        maps: ``{"albedo": [S, h, w, 3], "roughness": [S, h, w, 1], "metallic": [S, h, w, 1]}``
            (any subset), float32; each map covers its whole image.
        names: view names (default ``view_000``, ...), matched to the geometry's.
        grids: per view, how the maps' grid relates to the original image (:func:`grid`);
            default: each map covers its whole image.
        copy: as for :class:`Geometry`.
    """

    def __init__(
        self,
        maps: Mapping[str, np.ndarray],
        names: Optional[Sequence[str]] = None,
        grids: Optional[Sequence[Mapping[str, float]]] = None,
        copy: Optional[bool] = None,
    ) -> None:
        checked = {k: _f32(f"maps[{k!r}]", v) for k, v in maps.items()}
        self._p = _native.Predictions(
            checked, None if names is None else list(names), _grids_json(grids, names), copy
        )

    @classmethod
    def read(cls, path: PathLike) -> "Predictions":
        """Reads a predictions folder or ``predictions.safetensors`` (``geoid predict`` output)."""
        p = cls.__new__(cls)
        p._p = _native.Predictions.read(os.fspath(path))
        return p

    @classmethod
    def read_truth(cls, path: PathLike) -> "Predictions":
        """Reads true maps as ``geoid eval --gt`` and the benchmark score them: a rendered
        scene's ``gt/`` folder with NaN wherever the scene's depth map sees no surface (the
        renderer writes zeros there, which are no truth), any other truth as :meth:`read`
        does. ``evaluate(..., truth=Predictions.read_truth(path))`` equals ``geoid eval --gt
        path``."""
        p = cls.__new__(cls)
        p._p = _native.Predictions.read_truth(os.fspath(path))
        return p

    @property
    def names(self) -> List[str]:
        return self._p.names

    @property
    def grids(self) -> List[Dict[str, object]]:
        """Per view, how the maps' grid relates to its original image (see :func:`grid`)."""
        return json.loads(self._p.grids_json)

    @property
    def modalities(self) -> List[str]:
        return self._p.modalities

    def __getitem__(self, modality: str) -> np.ndarray:
        """The maps of ``modality`` as ``[S, h, w, C]``."""
        return self._p.get(modality)


@dataclass(frozen=True)
class ViewTargets:
    """One view's guidance targets for one modality (section 3.4 of the paper).

    ``pixel`` [T, 2] are (x, y) on the view's prediction grid with pixel centres at integers,
    ``value`` [T, C] the consensus value, ``weight`` [T] the weight w = ln(1 + |V|) /
    max(sigma, floor), ``voxel`` [T] the voxel each came from.
    """

    pixel: np.ndarray
    value: np.ndarray
    weight: np.ndarray
    voxel: np.ndarray


class Consensus:
    """The result of :func:`consensus`: voxels, their consensus values and per-view targets."""

    def __init__(self, native: "_native.Consensus") -> None:
        self._c = native

    @classmethod
    def load(cls, path: PathLike) -> "Consensus":
        """Reads a consensus file (``geoid consensus`` output)."""
        return cls(_native.Consensus.load(os.fspath(path)))

    def save(self, path: PathLike) -> None:
        """Writes the consensus file and its ``.json`` summary, as ``geoid consensus`` does."""
        self._c.save(os.fspath(path))

    @property
    def names(self) -> List[str]:
        return self._c.names

    @property
    def voxel_size(self) -> float:
        return self._c.voxel_size

    @property
    def summary(self) -> dict:
        """Counts, voxel size and seconds per stage (the ``.json`` summary). A loaded consensus
        takes its seconds and peak memory from the ``.json`` beside the file (the file itself
        holds only what was computed); they are zero when that file is missing."""
        return json.loads(self._c.summary_json)

    @property
    def settings(self) -> dict:
        return json.loads(self._c.config_json)

    def __len__(self) -> int:
        return len(self._c)

    def voxels(self) -> Dict[str, np.ndarray]:
        """``center`` [N, 3], ``views`` [N], ``points`` [N], ``heldout`` [N], and per modality
        ``<m>`` and ``<m>_sigma`` [N, C]."""
        return self._c.voxels()

    def targets(self, modality: str) -> List[ViewTargets]:
        """The targets of ``modality`` (albedo, roughness, metallic), one entry per view."""
        return [ViewTargets(**d) for d in self._c.targets(modality)]


def consensus(geometry: Geometry, predictions: Predictions, **settings: object) -> Consensus:
    """Phase 2: voxel consensus (eq. 1), visibility (eq. 2) and per-view guidance targets.

    Settings (keyword arguments; defaults in :data:`DEFAULTS`, those of ``geoid consensus``):
    ``conf_mode`` (quantile | absolute | normalized), ``tau_c``, ``alpha``, ``voxel_size``,
    ``n_min``, ``holdout``, ``seed`` (the split seed, ``--split-seed``), ``eps``,
    ``outlier_k``, ``sigma_floor``, ``nn_samples``, ``targets`` (pixel | voxel), ``estimator``
    (median | mean). Predictions are matched to the geometry's views by name.
    """
    return Consensus(_native.run_consensus(geometry._g, predictions._p, **settings))


def consensus_stage(out: PathLike, **settings: object) -> bool:
    """The consensus stage of a ``geoid run`` output folder, as ``geoid run`` runs it: the
    consensus of ``out/geometry.safetensors`` and the unguided pass in ``out/unguided/``,
    written to ``out/consensus.safetensors`` and recorded in ``out/manifest.json``; skipped when
    the manifest has it done with the same inputs and settings (the settings of
    :func:`consensus`). Returns whether it was computed."""
    return _native.run_consensus_stage(os.fspath(out), **settings)


def evaluate(
    consensus: Consensus,
    predictions: Predictions,
    voxels: str = "heldout",
    truth: Optional[Predictions] = None,
) -> dict:
    """Consistency of ``predictions`` on the consensus's held-out voxels (``voxels="all"`` for
    every voxel), the dict ``geoid eval --json`` writes: per modality (``"albedo"``, ...) the
    mean ``mad``, ``mad_std`` and ``mad_median`` of the per-voxel MAD over views (lower is more
    consistent) and ``voxels_scored``, plus the voxel counts; with ``truth`` also
    ``"quality"``: albedo PSNR / SSIM and roughness / metallic RMSE."""
    text = _native.run_evaluate(consensus._c, predictions._p, voxels, None if truth is None else truth._p)
    return json.loads(text)
