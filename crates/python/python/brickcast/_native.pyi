"""Type stubs of brickcast's compiled core (the Python layer in __init__.py documents the public API)."""

from os import PathLike
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

class Volume:
    """A scan, immutable: dimensions, geometry (``world_from_voxel``, patient LPS mm), values and bricked voxels.

    ``Volume(array, spacing=None, origin=None, direction=None, *, affine=None, space="LPS", axes="xyz",
    rescale=None, max_mib=16384)`` makes one from a 3-d numpy array of any integer or float dtype (bool,
    uint8 … uint64, int8 … int64, float32, float64), C or Fortran order or any strides, copied once, into
    the bricks. ``axes="xyz"``: ``array[x, y, z]`` (nibabel, PyVista); ``"zyx"``: ``array[z, y, x]``
    (SimpleITK/ITK, pydicom slice stacks). Geometry as ITK means it: ``spacing`` (mm), ``origin`` and
    ``direction`` (3 × 3, or SimpleITK's flat 9-tuple; column j is index axis j in patient coordinates), or
    a 4 × 4 voxel-to-world ``affine``; ``space="RAS"`` for NIfTI/nibabel affines (converted to LPS).
    ``rescale=(slope, intercept)``: data value = array × slope + intercept (a file's unscaled samples).
    The ``affine`` maps (x, y, z) indices whatever ``axes`` says; ``direction`` must be orthonormal. The
    array must not change while it is read (the GIL is released then).
    8- and 16-bit integers keep their values; wider integers and floats are stored in 16 bits over their
    range, as the file readers store them. Non-finite values warn (``BrickcastWarning``).
    """

    def __new__(
        cls,
        array: npt.ArrayLike,
        spacing: Optional[Sequence[float]] = None,
        origin: Optional[Sequence[float]] = None,
        direction: Optional[npt.ArrayLike] = None,
        *,
        affine: Optional[npt.ArrayLike] = None,
        space: str = "LPS",
        axes: str = "xyz",
        rescale: Optional[Tuple[float, float]] = None,
        max_mib: int = ...,
    ) -> "Volume": ...
    @property
    def dims(self) -> Tuple[int, int, int]:
        """Voxels along x, y, z."""
    @property
    def spacing(self) -> Tuple[float, float, float]:
        """Voxel spacing, mm."""
    @property
    def world_from_voxel(self) -> npt.NDArray[np.float64]:
        """The 4 × 4 map from voxel indices to patient coordinates (LPS, mm)."""
    @property
    def value_range(self) -> Tuple[float, float]:
        """``(min, max)`` of the data values (HU for CT)."""
    @property
    def info(self) -> Dict[str, Any]:
        """What ``brickcast info --json`` prints: format, geometry, values, series, bricks, acceleration bytes."""
    def to_numpy(self, axes: str = "xyz") -> np.ndarray:
        """The voxels in data units, ``array[x, y, z]`` (Fortran order) or ``array[z, y, x]`` (``"zyx"``)."""
    def _render(self, request: str, dtype: str = "uint8") -> Tuple[np.ndarray, str]:
        """Renders a render request's JSON with the volume's own renderer; ``brickcast.render`` wraps it."""
    def save(self, path: Union[str, PathLike]) -> None:
        """Writes the volume as MetaImage (.mha) or NRRD (.nrrd) in data units (``brickcast convert``)."""

class LabelMap:
    """A segmentation placed on a scan's grid by world coordinates (``brickcast.load_labels``)."""

    @property
    def volume(self) -> Volume: ...
    @property
    def labels(self) -> List[Tuple[int, int]]: ...
    def to_numpy(self, axes: str = "xyz") -> np.ndarray: ...
    def _render(self, request: str, dtype: str = "uint8") -> Tuple[np.ndarray, str]: ...

def place_labels(volume: Volume, labels: Volume) -> LabelMap: ...
def read_label_table(path: str) -> str: ...

class Renderer:
    """A renderer over one volume; classification and caches kept between frames."""

    def __new__(cls, volume: Volume, labels: Optional[LabelMap] = None) -> "Renderer": ...
    def render(self, request: str, dtype: str = "uint8") -> Tuple[np.ndarray, str]:
        """Renders a render request's JSON: the image and a JSON object of zoom, isa, frame_s, counters."""

class TransferFunction:
    """Piecewise-linear opacity and colour over data values (or fractions of the range), with shading."""

    def __new__(
        cls,
        points: Sequence[Tuple[float, float]],
        colors: Optional[Sequence[Tuple[float, float, float, float]]] = None,
        *,
        units: str = "data",
        name: str = "custom",
        ambient: Optional[float] = None,
        diffuse: Optional[float] = None,
        specular: Optional[float] = None,
        specular_power: Optional[float] = None,
        gradient_opacity: Optional[Sequence[Tuple[float, float]]] = None,
        min_gradient: Optional[float] = None,
    ) -> "TransferFunction": ...
    @staticmethod
    def preset(name: str) -> "TransferFunction":
        """A built-in transfer function (``brickcast.presets()``)."""
    @staticmethod
    def from_json(text: str) -> "TransferFunction":
        """From the JSON format ``brickcast tf`` prints."""
    def to_json(self) -> str: ...
    def with_shading(
        self,
        ambient: Optional[float] = None,
        diffuse: Optional[float] = None,
        specular: Optional[float] = None,
        specular_power: Optional[float] = None,
    ) -> "TransferFunction": ...
    def with_gradient_opacity(
        self,
        points: Optional[Sequence[Tuple[float, float]]] = None,
        min_gradient: Optional[float] = None,
    ) -> "TransferFunction":
        """A copy with ``(gradient magnitude in data units per mm, factor)`` points (``[]``: none) and/or the
        magnitude below which shading fades to unshaded."""
    @property
    def gradient_opacity(self) -> List[Tuple[float, float]]: ...
    @property
    def min_gradient(self) -> float: ...
    @property
    def name(self) -> str: ...
    @property
    def units(self) -> str: ...
    @property
    def points(self) -> List[Tuple[float, float]]: ...
    @property
    def colors(self) -> List[Tuple[float, float, float, float]]: ...
    @property
    def shading(self) -> Dict[str, float]: ...

def load(
    path: Union[str, PathLike],
    *,
    series: Optional[int] = None,
    resample: bool = True,
    raw_dims: Optional[Tuple[int, int, int]] = None,
    raw_type: str = "u16",
    raw_endian: str = "little",
    spacing: Optional[Sequence[float]] = None,
    max_mib: int = ...,
    progress: Optional[Callable[[int, int], None]] = None,
) -> Volume: ...
def encode_png(image: np.ndarray) -> bytes: ...
def view(
    volume: Volume,
    host: str = "127.0.0.1",
    port: int = 0,
    name: Optional[str] = None,
    root: Union[str, PathLike, None] = None,
) -> str: ...
def presets() -> List[str]: ...
def default_request() -> str: ...
