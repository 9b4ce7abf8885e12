"""fiblets: read, convert, compress and render brain tractograms from Python.

The Rust toolkit of the same name, as one extension module (``fiblets._fiblets``). Every format is read into a :class:`Tractogram` whose ``points`` are a float32
``(N, 3)`` numpy array in RAS+ mm (handed over from the reader without a copy) and whose
``offsets`` (uint64, ``N_streamlines + 1`` entries from 0) cut them into streamlines::

    import fiblets
    t = fiblets.load("tracks.trk")                # tck, trk, vtk, trx, fft, .fiblet(.zst)
    t.save("tracks.fiblet")                        # compressed, best mode
    data, report = fiblets.encode(t.points, t.offsets)
    print(report["mean_error_um"], report["max_error_um"])
    rgba, ids, camera = fiblets.render(fiblets.decode(data), size=(800, 600))

Conversions: :meth:`Tractogram.to_nibabel` / :meth:`Tractogram.from_nibabel`
(``nibabel.streamlines``), :meth:`Tractogram.to_dipy` / :meth:`Tractogram.from_dipy`
(``StatefulTractogram`` in RASMM). Files larger than memory: ``fiblets.open(path).chunks()``.

Errors are Python exceptions: ``ValueError`` for bad input (a malformed file: the message
names the file and the byte or streamline), ``OSError`` (and its subclasses such as
``FileNotFoundError``) for the operating system's failures. The GIL is released while files
are read or written and while the codec and the renderer run.
"""

from __future__ import annotations

import os
import warnings
from typing import Any, Dict, Iterator, List, NamedTuple, Optional, Sequence, Tuple, Union

import numpy as np

from . import _fiblets

__all__ = [
    "Tractogram",
    "TractogramFile",
    "Rendering",
    "FibletWarning",
    "load",
    "save",
    "open",
    "encode",
    "decode",
    "compare",
    "render",
    "HAS_RENDER",
    "CHUNK_POINTS",
]

HAS_RENDER: bool = _fiblets.HAS_RENDER
"""Whether this build has :func:`render` (the ``render`` cargo feature, on by default)."""
CHUNK_POINTS: int = _fiblets.CHUNK_POINTS
"""Points a chunk of :meth:`TractogramFile.chunks` holds by default (about)."""

PathLike = Union[str, "os.PathLike[str]"]


class FibletWarning(UserWarning):
    """What a reader tolerated or a writer could not keep (e.g. data a format cannot hold)."""


def _warn(messages: Sequence[str]) -> None:
    for m in messages:
        warnings.warn(m, FibletWarning, stacklevel=3)


def _spatial(affine: Any, dimensions: Any, voxel_sizes: Any = None,
             voxel_order: Optional[str] = None) -> Dict[str, Any]:
    affine = np.asarray(affine, dtype=np.float64).reshape(4, 4)
    dims = np.asarray(dimensions).astype(np.uint32).reshape(3)
    if voxel_sizes is None:
        voxel_sizes = np.sqrt((affine[:3, :3] ** 2).sum(axis=0))
    d: Dict[str, Any] = {
        "affine": np.ascontiguousarray(affine),
        "dimensions": [int(x) for x in dims],
        "voxel_sizes": [float(x) for x in np.asarray(voxel_sizes).reshape(3)],
    }
    if voxel_order is None:
        import nibabel as nib  # the axis codes of the affine, as nibabel computes them

        voxel_order = "".join(nib.orientations.aff2axcodes(affine))
    d["voxel_order"] = str(voxel_order)
    return d


def _spatial_of(reference: Any) -> Optional[Dict[str, Any]]:
    """The spatial header of a Tractogram, a nibabel image/header, a DIPY StatefulTractogram
    or a TrackVis header dict; None for a path (read in Rust)."""
    if reference is None or isinstance(reference, (str, os.PathLike)):
        return None
    if isinstance(reference, Tractogram):
        if reference.spatial is None:
            raise ValueError("the reference tractogram has no spatial header")
        return reference.spatial
    if hasattr(reference, "space_attributes"):  # DIPY StatefulTractogram
        aff, dims, vs, order = reference.space_attributes
        return _spatial(aff, dims, vs, "".join(o.decode() if isinstance(o, bytes) else o
                                               for o in order))
    if isinstance(reference, dict) and "voxel_to_rasmm" in reference:  # TrackVis header
        order = reference.get("voxel_order")
        if isinstance(order, bytes):
            order = order.decode()
        return _spatial(reference["voxel_to_rasmm"], reference["dimensions"],
                        reference.get("voxel_sizes"), order)
    if hasattr(reference, "affine") and hasattr(reference, "shape"):  # nibabel image
        return _spatial(reference.affine, reference.shape[:3],
                        reference.header.get_zooms()[:3])
    if hasattr(reference, "get_best_affine"):  # nibabel header
        return _spatial(reference.get_best_affine(), reference.get_data_shape()[:3],
                        reference.get_zooms()[:3])
    raise ValueError(f"cannot use {type(reference).__name__} as a spatial reference: give a "
                     "NIfTI path or image, a .trk/.trx path, a Tractogram or a StatefulTractogram")


class Tractogram:
    """Streamlines as flat points plus offsets, with their data and header.

    Streamline ``i`` is ``points[offsets[i]:offsets[i + 1]]``.

    Attributes:
        points: ``(N, 3)`` float32, RAS+ millimetres.
        offsets: ``(S + 1,)`` uint64, from 0 to N.
        point_data: name → ``(N, columns)`` float32.
        streamline_data: name → ``(S, columns)`` float32.
        groups: name → uint32 streamline indices (TRX groups).
        group_data: group → {name → float32 values} (TRX ``dpg``).
        header: the file's free-text header as (key, value) pairs, in order.
        spatial: the reference grid (``affine`` voxel → RAS+ mm, ``dimensions``,
            ``voxel_sizes``, ``voxel_order``) or None (e.g. a ``.tck`` without reference).
        format: the format it was read from, or None.
        fiblet: for a decoded ``.fiblet``, its codec header and stored error report.
    """

    def __init__(self, points: Any, offsets: Any = None, *,
                 point_data: Optional[Dict[str, Any]] = None,
                 streamline_data: Optional[Dict[str, Any]] = None,
                 groups: Optional[Dict[str, Any]] = None,
                 group_data: Optional[Dict[str, Dict[str, Any]]] = None,
                 header: Optional[Sequence[Tuple[str, str]]] = None,
                 spatial: Optional[Dict[str, Any]] = None,
                 affine: Any = None, dimensions: Any = None,
                 format: Optional[str] = None) -> None:
        self.points = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        if offsets is None:
            offsets = [0, len(self.points)] if len(self.points) else [0]
        self.offsets = np.ascontiguousarray(offsets, dtype=np.uint64).reshape(-1)
        self.point_data = {k: np.ascontiguousarray(v, dtype=np.float32)
                           for k, v in (point_data or {}).items()}
        self.streamline_data = {k: np.ascontiguousarray(v, dtype=np.float32)
                                for k, v in (streamline_data or {}).items()}
        self.groups = {k: np.ascontiguousarray(v, dtype=np.uint32)
                       for k, v in (groups or {}).items()}
        self.group_data = {g: {k: np.ascontiguousarray(v, dtype=np.float32).reshape(-1)
                               for k, v in arrays.items()}
                           for g, arrays in (group_data or {}).items()}
        self.header: List[Tuple[str, str]] = [(str(k), str(v)) for k, v in (header or [])]
        if spatial is None and affine is not None:
            if dimensions is None:
                raise ValueError("an affine needs its grid's dimensions")
            spatial = _spatial(affine, dimensions)
        self.spatial: Optional[Dict[str, Any]] = spatial
        self.format = format
        self.fiblet: Optional[Dict[str, Any]] = None

    @classmethod
    def _from_dict(cls, d: Dict[str, Any]) -> "Tractogram":
        t = cls.__new__(cls)
        t.points = d["points"]
        t.offsets = d["offsets"]
        t.point_data = dict(d["point_data"])
        t.streamline_data = dict(d["streamline_data"])
        t.groups = dict(d["groups"])
        t.group_data = {g: dict(a) for g, a in d.get("group_data", {}).items()}
        t.header = [tuple(kv) for kv in d["header"]]
        t.spatial = d["spatial"]
        t.format = d.get("format")
        t.fiblet = d.get("fiblet")
        return t

    def _as_dict(self) -> Dict[str, Any]:
        return {
            "points": np.ascontiguousarray(self.points, dtype=np.float32).reshape(-1, 3),
            "offsets": np.ascontiguousarray(self.offsets, dtype=np.uint64),
            "point_data": {k: np.ascontiguousarray(v, dtype=np.float32)
                           for k, v in self.point_data.items()},
            "streamline_data": {k: np.ascontiguousarray(v, dtype=np.float32)
                                for k, v in self.streamline_data.items()},
            "groups": {k: np.ascontiguousarray(v, dtype=np.uint32)
                       for k, v in self.groups.items()},
            "group_data": {g: {k: np.ascontiguousarray(v, dtype=np.float32).reshape(-1)
                               for k, v in a.items()}
                           for g, a in getattr(self, "group_data", {}).items()},
            "header": list(self.header),
            "spatial": self.spatial,
        }

    @property
    def affine(self) -> Optional[np.ndarray]:
        """Voxel (0-based centres) → RAS+ mm of the reference grid, or None."""
        return None if self.spatial is None else self.spatial["affine"]

    @property
    def n_streamlines(self) -> int:
        return len(self.offsets) - 1

    @property
    def n_points(self) -> int:
        return len(self.points)

    def __len__(self) -> int:
        return self.n_streamlines

    def __getitem__(self, i: int) -> np.ndarray:
        """The points of streamline ``i`` (a view)."""
        n = self.n_streamlines
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"streamline {i} of {n}")
        return self.points[int(self.offsets[i]):int(self.offsets[i + 1])]

    def __iter__(self) -> Iterator[np.ndarray]:
        for i in range(self.n_streamlines):
            yield self[i]

    def __repr__(self) -> str:
        return (f"<fiblets.Tractogram {self.n_streamlines} streamlines, {self.n_points} points"
                f"{', ' + self.format if self.format else ''}>")

    def save(self, path: PathLike, reference: Any = None, **codec: Any) -> Optional[dict]:
        """Writes this tractogram; see :func:`save`."""
        return save(path, self, reference=reference, **codec)

    # -- nibabel -------------------------------------------------------------------------

    def _sequence(self, data: np.ndarray) -> Any:
        from nibabel.streamlines import ArraySequence

        s = ArraySequence()
        o = self.offsets.astype(np.intp)
        s._data = data  # shared, not copied
        s._offsets = o[:-1]
        s._lengths = np.diff(o)
        return s

    def to_nibabel(self) -> Any:
        """A ``nibabel.streamlines.Tractogram`` (streamlines and per-point data as
        ``ArraySequence`` sharing this tractogram's arrays, ``affine_to_rasmm`` the identity),
        ready for ``nib.streamlines.save(t.to_nibabel(), "x.tck")``; a ``.trk`` also needs
        ``header=t.nibabel_header()``."""
        import nibabel as nib

        dpp = {k: self._sequence(v.reshape(len(self.points), -1))
               for k, v in self.point_data.items()}
        dps = {k: v.reshape(self.n_streamlines, -1) for k, v in self.streamline_data.items()}
        return nib.streamlines.Tractogram(self._sequence(self.points), data_per_streamline=dps,
                                          data_per_point=dpp, affine_to_rasmm=np.eye(4))

    def nibabel_header(self) -> Optional[Dict[str, Any]]:
        """The spatial header as nibabel's ``Field`` keys (for ``nib.streamlines.save``)."""
        if self.spatial is None:
            return None
        from nibabel.streamlines import Field

        s = self.spatial
        return {
            Field.VOXEL_TO_RASMM: np.asarray(s["affine"], dtype=np.float64),
            Field.DIMENSIONS: np.asarray(s["dimensions"], dtype=np.int16),
            Field.VOXEL_SIZES: np.asarray(s["voxel_sizes"], dtype=np.float32),
            Field.VOXEL_ORDER: s["voxel_order"],
        }

    @classmethod
    def from_nibabel(cls, obj: Any) -> "Tractogram":
        """From a ``nibabel.streamlines.Tractogram`` (moved to RAS+ mm by its
        ``affine_to_rasmm``) or a loaded ``TractogramFile`` (``TrkFile``: with its grid)."""
        from nibabel.streamlines.tractogram_file import TractogramFile as NibFile
        from nibabel.streamlines.trk import TrkFile

        spatial = None
        header: List[Tuple[str, str]] = []
        tg = obj
        if isinstance(obj, NibFile):
            tg = obj.tractogram
            if isinstance(obj, TrkFile):
                spatial = _spatial_of(dict(obj.header))
        if not np.allclose(tg.affine_to_rasmm, np.eye(4)):
            tg = tg.copy().to_world()
        return cls._from_sequences(tg.streamlines, tg.data_per_point, tg.data_per_streamline,
                                   spatial)

    @classmethod
    def _from_sequences(cls, seq: Any, dpp: Any, dps: Any,
                        spatial: Optional[Dict[str, Any]]) -> "Tractogram":
        lengths = np.asarray(seq._lengths, dtype=np.uint64)
        offsets = np.zeros(len(lengths) + 1, dtype=np.uint64)
        np.cumsum(lengths, out=offsets[1:])
        points = np.asarray(seq.get_data(), dtype=np.float32).reshape(-1, 3)
        return cls(points, offsets,
                   point_data={k: np.asarray(v.get_data(), dtype=np.float32)
                               .reshape(len(points), -1) for k, v in dpp.items()},
                   streamline_data={k: np.asarray(v, dtype=np.float32).reshape(len(lengths), -1)
                                    for k, v in dps.items()},
                   spatial=spatial)

    # -- DIPY ----------------------------------------------------------------------------

    def _nifti_header(self) -> Any:
        import nibabel as nib

        s = self.spatial
        if s is None:
            raise ValueError("this tractogram has no spatial header: pass a reference "
                             "(a NIfTI image or path, or a .trk/.trx)")
        h = nib.Nifti1Header()
        h.set_data_shape(tuple(int(x) for x in s["dimensions"]))
        h.set_sform(np.asarray(s["affine"], dtype=np.float64), code="scanner")
        h.set_zooms(tuple(float(x) for x in s["voxel_sizes"]))
        return h

    def to_dipy(self, reference: Any = None) -> Any:
        """A DIPY ``StatefulTractogram`` in RASMM (origin at voxel centres). ``reference``:
        anything DIPY takes (a NIfTI path or image, a ``.trk``, ``"same"`` is not needed);
        None uses this tractogram's own spatial header."""
        from dipy.io.stateful_tractogram import Origin, Space, StatefulTractogram

        ref = self._nifti_header() if reference is None else reference
        return StatefulTractogram(
            self._sequence(self.points), ref, Space.RASMM, origin=Origin.NIFTI,
            data_per_point={k: self._sequence(v.reshape(len(self.points), -1))
                            for k, v in self.point_data.items()},
            data_per_streamline={k: v.reshape(self.n_streamlines, -1)
                                 for k, v in self.streamline_data.items()})

    @classmethod
    def from_dipy(cls, sft: Any) -> "Tractogram":
        """From a DIPY ``StatefulTractogram`` (in any space or origin; not modified)."""
        from dipy.io.stateful_tractogram import Origin, Space, StatefulTractogram

        if sft.space != Space.RASMM or sft.origin != Origin.NIFTI:
            sft = StatefulTractogram.from_sft(sft.streamlines, sft,
                                              data_per_point=sft.data_per_point,
                                              data_per_streamline=sft.data_per_streamline)
            sft.to_rasmm()
            sft.to_center()
        return cls._from_sequences(sft.streamlines, sft.data_per_point,
                                   sft.data_per_streamline, _spatial_of(sft))


def load(path: PathLike, reference: Any = None) -> Tractogram:
    """Reads a tractogram: ``.tck``, ``.trk``, ``.vtk``, ``.trx``, ``.fft``, ``.fiblet`` or
    ``.fiblet.zst`` (chosen by extension; a ``.fiblet`` is decoded). ``reference`` gives a
    file without a grid (``.tck``, ``.vtk``) its spatial header: a NIfTI (``.nii``,
    ``.nii.gz``), ``.trk`` or ``.trx`` path, a nibabel image, a Tractogram or a
    StatefulTractogram. Raises ``OSError`` if the file cannot be read, ``ValueError`` if it is
    malformed (the message names the file and the byte or streamline)."""
    ref_path = os.fspath(reference) if isinstance(reference, (str, os.PathLike)) else None
    d = _fiblets.load(os.fspath(path), ref_path)
    _warn(d.pop("warnings", []))
    t = Tractogram._from_dict(d)
    if t.spatial is None and reference is not None and ref_path is None:
        t.spatial = _spatial_of(reference)
    return t


def _as_tractogram(obj: Any) -> Tractogram:
    if isinstance(obj, Tractogram):
        return obj
    if isinstance(obj, (str, os.PathLike)):
        return load(obj)
    if hasattr(obj, "space_attributes"):
        return Tractogram.from_dipy(obj)
    if isinstance(obj, tuple) and len(obj) == 2:
        return Tractogram(obj[0], obj[1])
    mod = type(obj).__module__
    if mod.startswith("nibabel"):
        return Tractogram.from_nibabel(obj)
    raise ValueError(f"expected a fiblets.Tractogram, a path, (points, offsets), a nibabel or "
                     f"DIPY tractogram; got {type(obj).__name__}")


def save(path: PathLike, tractogram: Any, reference: Any = None, *, vtk_ascii: bool = False,
         mode: str = "best", points_per_fiblet: int = 60, beam: Optional[int] = None,
         irregular: str = "refuse", zstd_level: Optional[int] = None) -> Optional[dict]:
    """Writes a tractogram (a :class:`Tractogram`, a nibabel or DIPY tractogram) to ``.tck``,
    ``.trk``, ``.vtk``, ``.trx``, ``.fiblet`` or ``.fiblet.zst`` (by extension), through a
    temporary file renamed on success. ``.trk`` and ``.trx`` need a spatial header: the
    tractogram's, else ``reference``. A ``.fiblet`` is encoded with the codec options (as
    :func:`encode`) and its error report is returned; otherwise None. What the target cannot
    hold is named in a :class:`FibletWarning`."""
    t = _as_tractogram(tractogram)
    ref_path = None
    if isinstance(reference, (str, os.PathLike)):
        ref_path = os.fspath(reference)
    elif reference is not None and t.spatial is None:
        t = Tractogram._from_dict({**t._as_dict(), "spatial": _spatial_of(reference)})
    w, report = _fiblets.save(os.fspath(path), t._as_dict(), ref_path, vtk_ascii, mode,
                              points_per_fiblet, beam, irregular, zstd_level)
    _warn(w)
    return report


class TractogramFile:
    """A tractogram opened for reading in chunks (see :func:`open`)."""

    def __init__(self, path: PathLike) -> None:
        self._reader = _fiblets.Reader(os.fspath(path))
        self.meta: Dict[str, Any] = self._reader.meta()

    def chunks(self, points: int = CHUNK_POINTS) -> Iterator[Tractogram]:
        """Chunks of whole streamlines of about ``points`` points each (a chunk ends with the
        first streamline that reaches the count; a longer streamline comes alone), each a
        Tractogram with offsets from 0 and its share of the data. Memory stays bounded by a
        chunk for ``.tck``, ``.trk`` and ``.fiblet``."""
        while True:
            d = self._reader.next_chunk(points)
            if d is None:
                return
            d.pop("warnings", None)
            yield Tractogram._from_dict(d)

    def progress(self) -> Tuple[int, int]:
        """(bytes read, bytes in the file)."""
        return self._reader.progress()

    def __enter__(self) -> "TractogramFile":
        return self

    def __exit__(self, *exc: Any) -> None:
        self._reader = None  # type: ignore[assignment]


def open(path: PathLike) -> TractogramFile:  # noqa: A001 - the issue's name
    """Opens a tractogram for reading by chunks: ``for c in fiblets.open(p).chunks(points=…)``
    (``.tck`` / ``.trk`` read incrementally, a ``.fiblet`` decoded chunk by chunk from its
    map; other formats are read whole first)."""
    return TractogramFile(path)


def encode(points: Any, offsets: Any = None, mode: str = "best", points_per_fiblet: int = 60,
           *, beam: Optional[int] = None, irregular: str = "refuse",
           resample: Optional[float] = None,
           zstd_level: Optional[int] = None) -> Tuple[bytes, dict]:
    """Compresses streamlines with the fiblet codec. Returns the bytes of a ``.fiblet``
    container (a ``.fiblet.zst`` archive with ``zstd_level``) and the encoder's report, with
    the keys of ``fiblet convert --report``: ``mean_error_um``, ``p99_error_um``,
    ``max_error_um``, ``worst_streamline``, ``bytes_per_point``, …

    ``points``: ``(N, 3)`` float32 in mm (or a Tractogram, then no ``offsets``);
    ``mode``: ``"best"``, ``"best-fast"`` or ``"paper"``; ``points_per_fiblet``: a multiple of
    4 from 12 to 124; ``beam``: best mode's beam width; ``irregular``: ``"refuse"`` (a
    streamline whose step is not constant raises ValueError naming it) or ``"encode"``;
    ``resample``: first resample every streamline to this step in mm."""
    if offsets is None:
        t = _as_tractogram(points)
        points, offsets = t.points, t.offsets
    p = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
    o = np.ascontiguousarray(offsets, dtype=np.uint64)
    return _fiblets.encode(p, o, mode, points_per_fiblet, beam, irregular, resample,
                           zstd_level)


def decode(data: Union[bytes, bytearray, memoryview, PathLike]) -> Tractogram:
    """Decodes the bytes of a ``.fiblet`` container or ``.fiblet.zst`` archive (as
    :func:`encode` returns them), or a path to one, into a Tractogram."""
    if isinstance(data, (str, os.PathLike)):
        return load(data)
    return Tractogram._from_dict(_fiblets.decode(bytes(data)))


def compare(a: Any, b: Any) -> Dict[str, Any]:
    """Point error in µm between two tractograms of one topology (Tractograms, paths, or
    ``(points, offsets)``): ``mean_um``, ``p99_um`` (exact), ``max_um``,
    ``worst_streamline``, ``worst_point``, as ``fiblet compare`` measures it."""
    ta, tb = _as_tractogram(a), _as_tractogram(b)
    return _fiblets.compare(ta.points, ta.offsets, tb.points, tb.offsets)


class Rendering(NamedTuple):
    """What :func:`render` returns."""

    rgba: np.ndarray
    """``(H, W, 4)`` uint8, rows top to bottom."""
    ids: np.ndarray
    """``(H, W)`` uint32: 0 background, else the streamline index + 1."""
    camera: Dict[str, Any]
    """``view`` and ``projection`` (4×4 float32, RAS+ mm → Vulkan clip, column vectors:
    ``clip = projection @ view @ [x, y, z, 1]``; y points down in NDC), ``width``,
    ``height``."""


def render(tractogram_or_path: Any, size: Tuple[int, int] = (1920, 1080),
           camera: Any = None, shading: str = "orientation", *, pipeline: str = "auto",
           culling: str = "frustum", lod: bool = False, lighting: bool = False,
           ssao: bool = False, fxaa: bool = False, depth_cue: bool = False,
           background: Tuple[float, float, float] = (0.0, 0.0, 0.0),
           clip: Any = (), slab: Any = (), cut_box: Any = (), cut_mesh: Any = (),
           min_length: Optional[float] = None, max_length: Optional[float] = None,
           near: Any = (), keep: Any = None, color_by: Any = None, colormap: str = "viridis",
           range: Optional[Tuple[float, float]] = None, threshold: Optional[float] = None,
           reverse: bool = False, select: Any = None, highlight: bool = False,
           device: Optional[str] = None) -> Rendering:
    """Draws a tractogram headless on the GPU (Vulkan; lavapipe works), with the options of
    ``fiblet render``: ``size`` (width, height); ``camera`` a dict (or tuple) of
    ``azimuth`` and ``elevation`` in degrees and ``zoom`` (default 0, 0, 1: the whole
    tractogram seen from the left); ``shading`` ``"orientation"``, ``"illuminated"``,
    ``"endpoints"``, ``"fiber"``, ``"solid"`` or ``"colormap"``; ``pipeline`` ``"auto"`` (the fastest on the device), ``"mesh"``,
    ``"mesh-serial"``, ``"lines"`` or ``"compute"``; ``culling`` ``"none"``, ``"frustum"``,
    ``"two-pass"`` or ``"paper"``; ``lighting``, ``ssao``, ``fxaa``, ``depth_cue`` and
    ``background`` (RGB in [0, 1]) as the flags of the same names.

    Cuts, as the CLI writes them (a string or a list of strings, RAS+ mm): ``clip="x>10"``
    keeps one side of a plane, ``slab="z,-5,5"`` keeps a slab, ``cut_box="x0,y0,z0,x1,y1,z1"``
    removes a box's inside (``…:outside`` keeps only it), ``cut_mesh="tumour.ply"`` the same
    for a closed ``.obj``/``.ply``/``.stl`` mesh. Criteria: ``min_length``, ``max_length``
    (mm), ``near`` ((x, y, z, r) or a list of them: passes within r mm), ``keep`` (one bool a
    streamline, e.g. a numpy filter of your own). ``shading="colormap"`` colours by
    ``color_by``: ``"length"``, the name of a per-streamline array, or one value a streamline,
    through ``colormap`` (viridis, magma, grey, coolwarm) with ``range``, ``threshold``,
    ``reverse``. ``select`` (streamline indices) with ``highlight=True`` draws them highlighted.
    Not with ``pipeline="lines"``.

    A ``.fiblet`` (or ``.fiblet.zst``) path is drawn from its compressed blocks as stored; anything else is read
    (paths), converted, and compressed on the fly (or drawn as line strips with
    ``pipeline="lines"``). Returns a :class:`Rendering` ``(rgba, ids, camera)``."""
    if not HAS_RENDER:
        raise RuntimeError("this build of fiblets has no renderer (the `render` feature)")
    az, el, zoom = 0.0, 0.0, 1.0
    if isinstance(camera, dict):
        az = float(camera.get("azimuth", 0.0))
        el = float(camera.get("elevation", 0.0))
        zoom = float(camera.get("zoom", 1.0))
    elif camera is not None:
        vals = list(camera) + [0.0, 0.0, 1.0][len(list(camera)):]
        az, el, zoom = (float(v) for v in vals[:3])
    width, height = (int(x) for x in size)

    def strings(v: Any) -> List[str]:
        return [os.fspath(v)] if isinstance(v, (str, os.PathLike)) else [os.fspath(x) for x in v]

    near_list = [near] if len(near) and np.isscalar(near[0]) else list(near)
    is_fiblet = isinstance(tractogram_or_path, (str, os.PathLike)) and \
        os.fspath(tractogram_or_path).lower().endswith((".fiblet", ".fiblet.zst"))
    t = None if is_fiblet else _as_tractogram(tractogram_or_path)
    values = None
    if shading == "colormap":
        if color_by is None or (isinstance(color_by, str) and color_by == "length"):
            tt = t if t is not None else load(tractogram_or_path)
            values = np.array([np.linalg.norm(np.diff(s, axis=0), axis=1).sum() for s in tt],
                              dtype=np.float32)
        elif isinstance(color_by, str):
            tt = t if t is not None else load(tractogram_or_path)
            if color_by not in tt.streamline_data:
                raise ValueError(f"no per-streamline array {color_by!r}: "
                                 f"it has {sorted(tt.streamline_data)}")
            values = np.ascontiguousarray(tt.streamline_data[color_by][:, 0], dtype=np.float32)
        else:
            values = np.ascontiguousarray(color_by, dtype=np.float32).reshape(-1)
    rest = (strings(clip), strings(slab), strings(cut_box), strings(cut_mesh), min_length,
            max_length, [[float(x) for x in v] for v in near_list],
            None if keep is None else [bool(k) for k in np.asarray(keep).reshape(-1)],
            values, colormap, None if range is None else [float(range[0]), float(range[1])],
            threshold, reverse, None if select is None else [int(i) for i in select], highlight)
    if is_fiblet:
        out = _fiblets.render(None, None, os.fspath(tractogram_or_path), width, height, az, el,
                              zoom, shading, pipeline, culling, lod, device, lighting, ssao, fxaa,
                              depth_cue, list(background), *rest)
    else:
        out = _fiblets.render(t.points, t.offsets, None, width, height, az, el, zoom, shading,
                              pipeline, culling, lod, device, lighting, ssao, fxaa, depth_cue,
                              list(background), *rest)
    return Rendering(*out)
