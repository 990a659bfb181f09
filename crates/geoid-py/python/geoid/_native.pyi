"""Type stubs of the compiled core (crates/geoid-py/src/lib.rs). Users call the wrappers in
``geoid`` (documented there); these stubs let type checkers and editors follow the wrappers
into the extension. ``tests/test_stubs.py`` checks that they list what the module has."""

from os import PathLike
from typing import Dict, List, Optional, Sequence, Tuple, Union, final

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]
_F32 = npt.NDArray[np.float32]

__all__ = [
    "Geometry",
    "Predictions",
    "Consensus",
    "run_consensus",
    "run_consensus_stage",
    "run_evaluate",
    "default_config_json",
    "cli",
]

@final
class Geometry:
    def __new__(
        cls,
        world_points: _F32,
        conf: _F32,
        depth: _F32,
        extrinsic: _F32,
        intrinsic: _F32,
        names: Optional[Sequence[str]] = None,
        depth_conf: Optional[_F32] = None,
        grids_json: Optional[str] = None,
        copy: Optional[bool] = None,
    ) -> Geometry: ...
    @staticmethod
    def read(path: _Path, depth_maps: Optional[_Path] = None) -> Geometry: ...
    @property
    def num_views(self) -> int: ...
    @property
    def shape(self) -> Tuple[int, int]: ...
    @property
    def names(self) -> List[str]: ...
    @property
    def grids_json(self) -> str: ...
    @property
    def world_points(self) -> _F32: ...
    @property
    def conf(self) -> _F32: ...
    @property
    def depth(self) -> _F32: ...
    @property
    def extrinsic(self) -> _F32: ...
    @property
    def intrinsic(self) -> _F32: ...

@final
class Predictions:
    def __new__(
        cls,
        maps: Dict[str, _F32],
        names: Optional[Sequence[str]] = None,
        grids_json: Optional[str] = None,
        copy: Optional[bool] = None,
    ) -> Predictions: ...
    @staticmethod
    def read(path: _Path) -> Predictions: ...
    @staticmethod
    def read_truth(path: _Path) -> Predictions: ...
    @property
    def names(self) -> List[str]: ...
    @property
    def grids_json(self) -> str: ...
    @property
    def modalities(self) -> List[str]: ...
    def get(self, modality_name: str) -> _F32: ...

@final
class Consensus:
    @staticmethod
    def load(path: _Path) -> Consensus: ...
    def save(self, path: _Path) -> None: ...
    @property
    def names(self) -> List[str]: ...
    @property
    def summary_json(self) -> str: ...
    @property
    def config_json(self) -> str: ...
    @property
    def voxel_size(self) -> float: ...
    def __len__(self) -> int: ...
    def voxels(self) -> Dict[str, np.ndarray]: ...
    def targets(self, modality_name: str) -> List[Dict[str, np.ndarray]]: ...

def run_consensus(geometry: Geometry, predictions: Predictions, **settings: object) -> Consensus: ...
def run_consensus_stage(out: str, **settings: object) -> bool: ...
def run_evaluate(
    consensus: Consensus,
    predictions: Predictions,
    voxels: str = "heldout",
    truth: Optional[Predictions] = None,
) -> str: ...
def default_config_json() -> str: ...
def cli(args: List[str]) -> int: ...
