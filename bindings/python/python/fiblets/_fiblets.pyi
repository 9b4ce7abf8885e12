"""Type stubs of the extension module (the Rust half); use the `fiblets` package instead."""

from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import numpy.typing as npt

HAS_RENDER: bool
CHUNK_POINTS: int

# A tractogram dict: points (N, 3) float32, offsets (S+1,) uint64, point_data and
# streamline_data {name: (rows, columns) float32}, groups {name: uint32}, group_data
# {group: {name: float32}}, header
# [(key, value)], spatial {affine (4, 4) float64, dimensions, voxel_sizes, voxel_order} | None,
# format str | None; load/decode add warnings [str] and, for a .fiblet, fiblet {...}.
TractogramDict = Dict[str, Any]

def load(path: str, reference: Optional[str] = None) -> TractogramDict: ...
def save(
    path: str,
    tractogram: TractogramDict,
    reference: Optional[str] = None,
    vtk_ascii: bool = False,
    mode: str = "best",
    points_per_fiblet: int = 60,
    beam: Optional[int] = None,
    irregular: str = "refuse",
    zstd_level: Optional[int] = None,
) -> Tuple[List[str], Optional[Dict[str, Any]]]: ...
def encode(
    points: npt.NDArray[np.float32],
    offsets: npt.NDArray[np.uint64],
    mode: str = "best",
    points_per_fiblet: int = 60,
    beam: Optional[int] = None,
    irregular: str = "refuse",
    resample: Optional[float] = None,
    zstd_level: Optional[int] = None,
) -> Tuple[bytes, Dict[str, Any]]: ...
def decode(data: bytes, name: str = "<bytes>") -> TractogramDict: ...
def compare(
    points_a: npt.NDArray[np.float32],
    offsets_a: npt.NDArray[np.uint64],
    points_b: npt.NDArray[np.float32],
    offsets_b: npt.NDArray[np.uint64],
) -> Dict[str, Any]: ...
def render(
    points: Optional[npt.NDArray[np.float32]] = None,
    offsets: Optional[npt.NDArray[np.uint64]] = None,
    fiblet_path: Optional[str] = None,
    width: int = 1920,
    height: int = 1080,
    azimuth: float = 0.0,
    elevation: float = 0.0,
    zoom: float = 1.0,
    shading: str = "orientation",
    pipeline: str = "auto",
    culling: str = "frustum",
    lod: bool = False,
    device: Optional[str] = None,
    lighting: bool = False,
    ssao: bool = False,
    fxaa: bool = False,
    depth_cue: bool = False,
    background: List[float] = ...,
    clip: List[str] = ...,
    slab: List[str] = ...,
    cut_box: List[str] = ...,
    cut_mesh: List[str] = ...,
    min_length: Optional[float] = None,
    max_length: Optional[float] = None,
    near: List[List[float]] = ...,
    keep: Optional[List[bool]] = None,
    color_values: Optional[npt.NDArray[np.float32]] = None,
    colormap: str = "viridis",
    color_range: Optional[List[float]] = None,
    threshold: Optional[float] = None,
    reverse: bool = False,
    select: Optional[List[int]] = None,
    highlight: bool = False,
) -> Tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint32], Dict[str, Any]]: ...

class Reader:
    def __init__(self, path: str) -> None: ...
    def meta(self) -> Dict[str, Any]: ...
    def progress(self) -> Tuple[int, int]: ...
    def next_chunk(self, points: int = ...) -> Optional[TractogramDict]: ...
