"""brickcast: CPU volume rendering of large medical scans (CT, MR).

Load anything the ``brickcast`` command line reads, or make a volume from a numpy array, and render it::

    import brickcast as bc
    vol = bc.load("scan/dicom")                  # DICOM folder/file, .nii(.gz), .nrrd/.nhdr, .mha/.mhd, raw
    img = bc.render(vol, tf="ct-bone", size=(512, 512), azimuth=30)   # (H, W, 4) uint8 RGBA
    r = bc.Renderer(vol, tf="ct-soft-tissue")    # keeps classification and caches between frames
    frames = [r.render(azimuth=a) for a in range(0, 360, 10)]

Every render setting is a field of the renderer's one render request type (``brickcast.default_request()``
lists them with their defaults); the keyword arguments here map onto it, with PyVista's names where they
overlap (``blending``, ``shade``, ``opacity``, ``clim``, ``ambient``, ``diffuse``, ``specular``,
``specular_power``). Loading and rendering release the GIL; several threads may render at once.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any, Callable, Dict, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native
from ._errors import (
    BrickcastWarning,
    Error,
    InvalidArray,
    InvalidRequest,
    ReadError,
    ResourceError,
)
from ._native import LabelMap, TransferFunction, Volume

__all__ = [
    "BrickcastWarning",
    "Error",
    "Image",
    "InvalidArray",
    "InvalidRequest",
    "LabelMap",
    "ReadError",
    "Renderer",
    "ResourceError",
    "TransferFunction",
    "Volume",
    "default_request",
    "load",
    "load_labels",
    "presets",
    "render",
    "view",
]

__version__: str = _native.__version__

TfLike = Union[str, "os.PathLike[str]", TransferFunction, Mapping[str, Any]]


def presets() -> list:
    """The names of the built-in transfer functions (``ct-bone``, ``ct-soft-tissue``, ...)."""
    return list(_native.presets())


def default_request() -> Dict[str, Any]:
    """The render request with every field at its default: what a frame is when nothing is given."""
    return json.loads(_native.default_request())


def _stderr_bar(done: int, total: int) -> None:
    width = 40
    filled = width if total == 0 else width * done // total
    sys.stderr.write("\rloading [%s%s] %d/%d" % ("=" * filled, " " * (width - filled), done, total))
    if done >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _count(name: str, value: Any) -> int:
    """A non-negative whole number, or ``InvalidRequest`` naming the argument."""
    if isinstance(value, (bool, float)) or not isinstance(value, (int, np.integer)) or value < 0:
        raise InvalidRequest("`%s` = %r is not a non-negative whole number" % (name, value))
    return int(value)


def load(
    path: Union[str, "os.PathLike[str]"],
    *,
    series: Optional[int] = None,
    resample: bool = True,
    raw_dims: Optional[Tuple[int, int, int]] = None,
    raw_type: str = "u16",
    raw_endian: str = "little",
    spacing: Optional[Sequence[float]] = None,
    max_mib: Optional[int] = None,
    progress: Union[bool, Callable[[int, int], None], None] = None,
) -> Volume:
    """Reads a scan: a DICOM folder or file (every transfer syntax the CLI reads), ``.nii``/``.nii.gz``,
    ``.nrrd``/``.nhdr``, ``.mha``/``.mhd``, a raw file (with ``raw_dims``), or ``"demo"`` /
    ``"demo:XxYxZ"`` for the built-in phantom.

    ``series`` picks a DICOM series (as ``vol.info["series"]`` lists them; default: the one with the most
    slices); ``resample=False`` refuses variable slice spacing instead of resampling it; ``spacing`` (mm)
    overrides the file's; ``max_mib`` is the largest volume to allocate. ``progress`` is ``True`` for a bar
    on stderr or a callable ``progress(done, total)`` (called from loader threads, at most once per percent).

    Raises ``ReadError`` (an ``OSError``) when the scan cannot be read and ``InvalidRequest`` (a
    ``ValueError``) for refused options. Warnings about the scan are issued as ``BrickcastWarning``.
    """
    kw: Dict[str, Any] = {}
    if max_mib is not None:
        kw["max_mib"] = _count("max_mib", max_mib)
    if series is not None:
        series = _count("series", series)
    if raw_dims is not None:
        try:
            raw_dims = tuple(_count("raw_dims", d) for d in raw_dims)
        except TypeError:
            raise InvalidRequest("raw_dims %r is not (x, y, z)" % (raw_dims,)) from None
        if len(raw_dims) != 3:
            raise InvalidRequest("raw_dims %r is not (x, y, z)" % (raw_dims,))
    cb = _stderr_bar if progress is True else (progress or None)
    return _native.load(
        os.fspath(path),
        series=series,
        resample=resample,
        raw_dims=tuple(raw_dims) if raw_dims is not None else None,
        raw_type=raw_type,
        raw_endian=raw_endian,
        spacing=list(spacing) if spacing is not None else None,
        progress=cb,
        **kw,
    )



def load_labels(source: Union[str, "os.PathLike[str]", Volume], volume: Volume, **load_options: Any) -> LabelMap:
    """Places a segmentation (integer labels: ``.nii.gz``, NRRD, MetaImage, DICOM; a path, read with
    ``brickcast.load(source, **load_options)``, or a ``Volume``) on ``volume`` by world coordinates: each voxel
    of ``volume`` holds the label of the segmentation's voxel nearest to it (labels are never interpolated).
    Show it with ``render(volume, labels=the_map, label_display="color" | "mask" | "surfaces")``.

    Raises ``InvalidArray`` when the values are not labels (whole numbers >= 0, at most 255 distinct besides
    0) or none lies inside ``volume``, ``ReadError`` when the file cannot be read.
    """
    labels = source if isinstance(source, Volume) else load(source, **load_options)
    return _native.place_labels(volume, labels)


_LABEL_KEYS = ("label_display", "label_colors", "show_labels", "hide_labels")


def _label_table(colors: Any) -> list:
    """``label_colors`` as the request's label table: a table file (JSON or a 3D Slicer colour table), a list
    of the request's entries, or a dict ``{value: (r, g, b)}`` / ``{value: {"color": .., "opacity": ..}}``."""
    if isinstance(colors, (str, os.PathLike)):
        return json.loads(_native.read_label_table(os.fspath(colors)))
    try:
        if isinstance(colors, Mapping):
            table = []
            for value, look in colors.items():
                e = dict(look) if isinstance(look, Mapping) else {"color": [float(c) for c in look]}
                e["value"] = _count("label value", value)
                table.append(e)
            return table
        return [dict(e) for e in colors]
    except (TypeError, ValueError):
        raise InvalidRequest(
            "label_colors %r is not a table file, a list of entries or a dict {value: (r, g, b)}" % (colors,)
        ) from None


def _labels(settings: Dict[str, Any], base: Optional[Mapping[str, Any]]) -> Optional[Dict[str, Any]]:
    """The request's ``labels`` from the label keywords (removed from ``settings``) over ``base``'s; ``None``
    to leave ``base``'s as it is."""
    given = {k: settings.pop(k) for k in _LABEL_KEYS if settings.get(k) is not None}
    for k in _LABEL_KEYS:
        settings.pop(k, None)
    if not given:
        return None
    old = (base or {}).get("labels") or {}
    lab: Dict[str, Any] = {"display": old.get("display", "color"), "table": [dict(e) for e in old.get("table", [])]}
    if old.get("hide_others"):
        lab["hide_others"] = True
    if "label_display" in given:
        lab["display"] = given["label_display"]
    if "label_colors" in given:
        lab["table"] = _label_table(given["label_colors"])
    if "show_labels" in given:
        # Only the labels named show, whatever the table (or the base request) says of the others.
        for e in lab["table"]:
            e["visible"] = False
    by_value = {e["value"]: e for e in lab["table"]}
    for key, visible in (("show_labels", True), ("hide_labels", False)):
        for v in given.get(key, ()):
            v = _count(key, v)
            e = by_value.setdefault(v, {"value": v})
            if e not in lab["table"]:
                lab["table"].append(e)
            e["visible"] = visible
    if "show_labels" in given:
        lab["hide_others"] = True
    return lab


class Image(np.ndarray):
    """A rendered frame: a numpy array ``(H, W, 4)``, RGBA ``uint8`` (colour premultiplied, as composited over
    black) or linear ``float32``, that shows itself in Jupyter and knows how it was made.

    Attributes: ``request`` (the render request, a dict), ``zoom`` (pixels per voxel), ``isa`` (the
    instruction set it ran on), ``frame_s`` (seconds the frame took, GIL released) and ``counters`` (the
    renderer's counters: samples, bricks, pre-render and render seconds).
    """

    request: Dict[str, Any]
    zoom: float
    isa: str
    frame_s: float
    counters: Dict[str, Any]

    def __array_finalize__(self, obj: Any) -> None:
        for k in ("request", "zoom", "isa", "frame_s", "counters"):
            setattr(self, k, getattr(obj, k, None))

    def to_uint8(self) -> np.ndarray:
        """The frame as a plain ``(H, W, 4)`` ``uint8`` array (a float frame quantized as the PNG writer does)."""
        a = np.asarray(self)
        if a.dtype == np.uint8:
            return a
        return (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

    def png(self, alpha: bool = True) -> bytes:
        """The frame as PNG bytes: RGBA, or RGB composited over black (what ``brickcast render`` writes) when
        ``alpha`` is false."""
        a = self.to_uint8()
        if not alpha:
            a = a[..., :3]
        return bytes(_native.encode_png(np.ascontiguousarray(a)))

    def save(self, path: Union[str, "os.PathLike[str]"], alpha: bool = False) -> None:
        """Writes the frame as a PNG (RGB over black by default, as ``brickcast render`` does)."""
        with open(path, "wb") as f:
            f.write(self.png(alpha=alpha))

    def _repr_png_(self) -> bytes:
        return self.png(alpha=False)


# Keyword arguments that are fields of the camera, of the request, or PyVista's names for them.
_CAMERA = ("projection", "azimuth", "elevation", "roll", "zoom", "pan", "fov", "eye")
_FIELDS = (
    "step",
    "gradient",
    "shading",
    "classification",
    "mode",
    "window",
    "iso",
    "crop",
    "clip",
    "skip",
    "gradient_cache",
    "isa",
    "threads",
    "ert",
    "jitter",
    "reference",
    "tile",
)
_ALIASES = {"shade": "shading", "blending": "mode"}
_SHADING = ("ambient", "diffuse", "specular", "specular_power")


def _resolve_tf(tf: Any) -> Union[str, TransferFunction]:
    """A preset name or a ``TransferFunction`` from what the user gave (a name, a JSON file, a dict)."""
    if isinstance(tf, TransferFunction):
        return tf
    if isinstance(tf, Mapping):
        return TransferFunction.from_json(json.dumps(dict(tf)))
    if isinstance(tf, (str, os.PathLike)):
        s = os.fspath(tf)
        if s in _native.presets():
            return s
        if os.path.isfile(s):
            with open(s, encoding="utf-8") as f:
                return TransferFunction.from_json(f.read())
        raise InvalidRequest(
            "`%s` is neither a preset (%s) nor a file" % (s, ", ".join(_native.presets()))
        )
    raise InvalidRequest("tf must be a preset name, a JSON file, a dict or a TransferFunction, not %r" % type(tf).__name__)


_OPACITY_CURVES: Dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "linear": lambda x: x,
    "linear_r": lambda x: 1.0 - x,
    "geom": lambda x: np.geomspace(1e-6, 1.0, x.size),
    "geom_r": lambda x: np.geomspace(1e-6, 1.0, x.size)[::-1],
    "sigmoid": lambda x: 1.0 / (1.0 + np.exp(-10.0 * (x - 0.5))),
    "sigmoid_r": lambda x: 1.0 / (1.0 + np.exp(10.0 * (x - 0.5))),
}


def _with_opacity(
    tf: Union[str, TransferFunction],
    volume: Volume,
    opacity: Any,
    clim: Optional[Sequence[float]],
) -> TransferFunction:
    """PyVista's ``opacity`` (a curve's name or opacities spread evenly over ``clim``) over ``tf``'s colours."""
    base = TransferFunction.preset(tf) if isinstance(tf, str) else tf
    lo, hi = (float(clim[0]), float(clim[1])) if clim is not None else volume.value_range
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise InvalidRequest("clim %r must be two finite values, low < high" % ((lo, hi),))
    if isinstance(opacity, str):
        if opacity not in _OPACITY_CURVES:
            raise InvalidRequest(
                "opacity `%s` is not one of %s (or give a sequence of opacities)" % (opacity, ", ".join(_OPACITY_CURVES))
            )
        alphas = _OPACITY_CURVES[opacity](np.linspace(0.0, 1.0, 256))
    else:
        alphas = np.asarray(opacity, dtype=np.float64).ravel()
        if alphas.size == 1:
            alphas = np.repeat(alphas, 2)
    if alphas.size == 0 or not np.all(np.isfinite(alphas)):
        raise InvalidRequest("opacity must be finite values in 0..1")
    xs = np.linspace(lo, hi, alphas.size)
    colors = base.colors
    if base.units == "fraction":
        vlo, vhi = volume.value_range
        colors = [(vlo + x * (vhi - vlo), r, g, b) for (x, r, g, b) in colors]
    tf2 = TransferFunction(
        [(float(x), float(a)) for x, a in zip(xs, alphas)],
        colors,
        units="data",
        name="%s+opacity" % base.name,
    )
    return tf2.with_shading(**base.shading).with_gradient_opacity(base.gradient_opacity, base.min_gradient)


def _check_finite(key: str, value: Any) -> None:
    """JSON has no NaN or infinity: a non-finite number is refused here, by name."""
    values = value if isinstance(value, (list, tuple)) else [value]
    for v in values:
        if isinstance(v, (float, np.floating)) and not np.isfinite(v):
            raise InvalidRequest("`%s` = %r is not a finite number" % (key, value))


def _request(volume: Volume, tf: Any, settings: Mapping[str, Any], base: Optional[Mapping[str, Any]] = None) -> str:
    """The render request's JSON for ``settings`` over ``base`` (a request dict; default: the defaults)."""
    req: Dict[str, Any] = json.loads(json.dumps(dict(base))) if base else {}
    settings = dict(settings)
    lab = _labels(settings, base)
    shown = settings.pop("labels", None)
    if shown is False:
        req.pop("labels", None)
    elif lab is not None:
        req["labels"] = lab
    elif shown is not None and "labels" not in req:
        # Labels given without a look: coloured by label, the default palette.
        req["labels"] = {"display": "color", "table": []}
    camera: Dict[str, Any] = dict(req.get("camera", {}))
    shading: Dict[str, Any] = {}
    opacity = clim = None
    for key, value in settings.items():
        if value is None:
            continue
        key = _ALIASES.get(key, key)
        _check_finite(key, value)
        if key == "size":
            try:
                w, h = value
                req["width"], req["height"] = _count("size", w), _count("size", h)
            except (TypeError, ValueError):
                raise InvalidRequest("size %r is not (width, height) in pixels" % (value,)) from None
        elif key in ("width", "height"):
            req[key] = _count(key, value)
        elif key == "pan":
            try:
                x, y = value
                camera["pan"] = [float(x), float(y)]
            except (TypeError, ValueError):
                raise InvalidRequest("pan %r is not (x, y) in pixels" % (value,)) from None
            _check_finite("pan", camera["pan"])
        elif key == "eye":
            # Patient mm; False takes the eye away (the perspective camera orbits again).
            if value is False:
                camera["eye"] = None
            else:
                try:
                    x, y, z = value
                    camera["eye"] = [float(x), float(y), float(z)]
                except (TypeError, ValueError):
                    raise InvalidRequest("eye %r is not (x, y, z) in patient mm" % (value,)) from None
                _check_finite("eye", camera["eye"])
        elif key == "projection":
            camera["projection"] = value
            # Only the perspective projection has an eye: leaving it drops one set before.
            if value != "perspective" and "eye" not in settings:
                camera["eye"] = None
        elif key == "jitter":
            # A seed; False turns it off (None, as everywhere, leaves the default: on).
            if value is False:
                req["jitter"] = None
            elif value is True:
                req.pop("jitter", None)
            else:
                req["jitter"] = value
        elif key == "crop":
            # The request's {"space", "min", "max"}, or three (low, high) pairs in patient mm.
            if isinstance(value, Mapping):
                req["crop"] = dict(value)
            else:
                try:
                    (x0, x1), (y0, y1), (z0, z1) = value
                    req["crop"] = {"space": "patient", "min": [float(x0), float(y0), float(z0)],
                                   "max": [float(x1), float(y1), float(z1)]}
                except (TypeError, ValueError):
                    raise InvalidRequest("crop %r is not ((x0, x1), (y0, y1), (z0, z1)) in mm" % (value,)) from None
        elif key == "clip":
            # Planes as the request's {"normal", "d"} or (nx, ny, nz, d): keeps normal · p >= d (patient mm).
            planes = []
            try:
                for p in value:
                    if isinstance(p, Mapping):
                        planes.append(dict(p))
                    else:
                        nx, ny, nz, d = p
                        planes.append({"normal": [float(nx), float(ny), float(nz)], "d": float(d)})
            except (TypeError, ValueError):
                raise InvalidRequest("clip %r is not a list of (nx, ny, nz, d) planes" % (value,)) from None
            req["clip"] = planes
        elif key == "window":
            # (level, width) in data units, or the request's own {"level": .., "width": ..}.
            if isinstance(value, Mapping):
                req["window"] = dict(value)
            else:
                try:
                    level, width = value
                    req["window"] = {"level": float(level), "width": float(width)}
                except (TypeError, ValueError):
                    raise InvalidRequest("window %r is not (level, width) in data units" % (value,)) from None
            _check_finite("window", list(req["window"].values()))
        elif key in _CAMERA:
            camera[key] = value
        elif key in _FIELDS:
            req[key] = value
        elif key in _SHADING:
            shading[key] = float(value)
        elif key == "opacity":
            opacity = value
        elif key == "clim":
            clim = value
        else:
            raise InvalidRequest(
                "unknown setting `%s` (the render request's fields: %s; PyVista's names: %s)"
                % (key, ", ".join(("size",) + _CAMERA + _FIELDS), ", ".join(tuple(_ALIASES) + _SHADING + ("opacity", "clim")))
            )
    if camera:
        req["camera"] = camera
    if tf is not None or opacity is not None or shading:
        t = _resolve_tf(tf if tf is not None else req.get("tf", "ct-bone"))
        if opacity is not None:
            t = _with_opacity(t, volume, opacity, clim)
        elif clim is not None:
            raise InvalidRequest("clim is the range `opacity` is spread over; give opacity too")
        if shading:
            t = (TransferFunction.preset(t) if isinstance(t, str) else t).with_shading(**shading)
        req["tf"] = t if isinstance(t, str) else json.loads(t.to_json())
    elif clim is not None:
        raise InvalidRequest("clim is the range `opacity` is spread over; give opacity too")
    # numpy scalars (np.float32(30)) are numbers too.
    try:
        return json.dumps(req, allow_nan=False, default=lambda o: o.item() if isinstance(o, np.generic) else str(o))
    except ValueError as e:
        raise InvalidRequest("render request: %s" % e) from None


def _image(array: np.ndarray, meta: str, request: str) -> Image:
    img = array.view(Image)
    m = json.loads(meta)
    img.request = json.loads(request)
    img.zoom, img.isa, img.frame_s, img.counters = m["zoom"], m["isa"], m["frame_s"], m["counters"]
    return img


def render(
    volume: Volume,
    tf: Optional[TfLike] = None,
    *,
    size: Optional[Tuple[int, int]] = None,
    azimuth: Optional[float] = None,
    elevation: Optional[float] = None,
    roll: Optional[float] = None,
    zoom: Union[float, str, None] = None,
    pan: Optional[Tuple[float, float]] = None,
    step: Optional[float] = None,
    gradient: Optional[str] = None,
    shade: Optional[bool] = None,
    classification: Optional[str] = None,
    blending: Optional[str] = None,
    window: Optional[Tuple[float, float]] = None,
    skip: Optional[str] = None,
    gradient_cache: Optional[str] = None,
    isa: Optional[str] = None,
    threads: Optional[int] = None,
    ert: Optional[float] = None,
    jitter: Union[int, bool, None] = None,
    reference: Optional[bool] = None,
    tile: Optional[int] = None,
    opacity: Any = None,
    clim: Optional[Tuple[float, float]] = None,
    ambient: Optional[float] = None,
    diffuse: Optional[float] = None,
    specular: Optional[float] = None,
    specular_power: Optional[float] = None,
    labels: Optional[LabelMap] = None,
    label_display: Optional[str] = None,
    label_colors: Any = None,
    show_labels: Optional[Sequence[int]] = None,
    hide_labels: Optional[Sequence[int]] = None,
    request: Optional[Mapping[str, Any]] = None,
    dtype: str = "uint8",
    **settings: Any,
) -> Image:
    """Renders one frame of ``volume``; returns an ``Image`` ``(H, W, 4)`` (``uint8`` RGBA, or linear
    ``float32`` for ``dtype="float32"``). The same frame as ``brickcast render`` with the same settings,
    pixel for pixel.

    ``tf``: a preset name (``brickcast.presets()``), a transfer function JSON file, a dict of that JSON or a
    ``TransferFunction``; default ``ct-bone``. ``size`` is ``(width, height)`` pixels (default 512 x 512).
    Camera: ``azimuth`` about the superior axis (90 = from the patient's left), ``elevation`` (positive looks
    down), ``roll`` (degrees), ``zoom`` (pixels per voxel or ``"fit"``), ``pan`` (pixels);
    ``projection="perspective"`` casts rays from one eye with a vertical field of view ``fov`` (degrees,
    default 30): orbiting the volume's centre, or from ``eye=(x, y, z)`` (patient mm, inside the volume too: a
    fly-through; ``eye=False`` takes it away), looking along ``azimuth``/``elevation``. ``step`` is the
    sample distance in voxels; ``gradient`` ``"neumann"``/``"central"``...; ``shade`` Blinn-Phong shading;
    ``classification`` ``"post"``/``"pre"``; ``blending`` (``mode``) ``"composite"``, an intensity
    projection ``"maximum"``/``"minimum"``/``"average"``, shown in grey through ``window`` ``(level, width)``
    (data units) or, without it, through the transfer function's colours, or ``"isosurface"`` at ``iso``
    (data units); ``crop`` ``((x0, x1), (y0, y1),
    (z0, z1))`` in patient mm (or the request's ``{"space": "voxel", "min": .., "max": ..}``) and ``clip``, a
    list of planes ``(nx, ny, nz, d)`` keeping ``n · p >= d`` (patient mm); ``skip``
    ``"none"``/``"bricks"``/``"octree"``/``"all"``; ``gradient_cache`` ``"none"``/``"cell"``/``"brick"``;
    ``isa`` ``"auto"``/``"scalar"``/``"avx2"``/``"avx512"``; ``threads``; ``ert`` (early ray termination
    opacity); ``jitter`` (a seed of the per-pixel offset of each ray's first sample, on by default;
    ``False`` turns it off); ``reference`` (the plain reference renderer); ``tile`` (pixels).

    PyVista's ``opacity`` (a curve name such as ``"linear"`` or ``"sigmoid"``, or opacities spread evenly over
    ``clim``, default the value range) replaces the transfer function's opacity; ``ambient``, ``diffuse``,
    ``specular`` and ``specular_power`` its shading. ``request`` is a render request dict to start from.

    Raises ``InvalidRequest`` (a ``ValueError``) for a refused setting.
    """
    s = dict(
        size=size, azimuth=azimuth, elevation=elevation, roll=roll, zoom=zoom, pan=pan, step=step,
        gradient=gradient, shading=shade, classification=classification, mode=blending, window=window, skip=skip,
        gradient_cache=gradient_cache, isa=isa, threads=threads, ert=ert, jitter=jitter, reference=reference,
        tile=tile, opacity=opacity, clim=clim, ambient=ambient, diffuse=diffuse, specular=specular,
        specular_power=specular_power, labels=labels, label_display=label_display, label_colors=label_colors,
        show_labels=show_labels, hide_labels=hide_labels,
    )
    s.update(settings)
    req = _request(volume, tf, s, request)
    if labels is not None:
        if not isinstance(labels, LabelMap):
            raise InvalidRequest("labels %r is not a LabelMap (brickcast.load_labels)" % (labels,))
        if labels.volume is not volume:
            raise InvalidRequest("the labels are placed on another volume: load_labels(source, this_volume)")
        array, meta = labels._render(req, dtype)
    else:
        array, meta = volume._render(req, dtype)
    return _image(array, meta, req)


class Renderer:
    """Renders frames of one volume with settings kept between them (``Renderer(vol, tf="ct-bone",
    size=(256, 256))``, then ``r.render(azimuth=a)``); the classification, its caches and the per-thread
    scratch stay warm. The settings are those of ``brickcast.render``; a frame's keyword arguments override
    them for that frame. Frames may be rendered from several threads at once.
    """

    def __init__(self, volume: Volume, tf: Optional[TfLike] = None, **settings: Any) -> None:
        self.volume = volume
        labels = settings.get("labels")
        if labels is not None and labels is not False:
            if not isinstance(labels, LabelMap):
                raise InvalidRequest("labels %r is not a LabelMap (brickcast.load_labels)" % (labels,))
            if labels.volume is not volume:
                raise InvalidRequest("the labels are placed on another volume: load_labels(source, this_volume)")
        else:
            labels = None
        self._labels = labels
        # Checked now: a refused setting is an error here, not at the first frame.
        self._base = json.loads(_request(volume, tf, settings))
        self._native = _native.Renderer(volume, labels)

    @property
    def request(self) -> Dict[str, Any]:
        """The render request every frame starts from."""
        return json.loads(json.dumps(self._base))

    def render(
        self,
        tf: Optional[TfLike] = None,
        *,
        dtype: str = "uint8",
        request: Optional[Mapping[str, Any]] = None,
        **settings: Any,
    ) -> Image:
        """Renders a frame: the renderer's settings (or ``request``, a render request dict) with ``settings``
        (and ``tf``) changed for this frame (``labels=False`` leaves the labels out; the label map itself is
        the constructor's)."""
        labels = settings.get("labels")
        if labels is not None and labels is not False and labels is not self._labels:
            raise InvalidRequest("a Renderer shows the labels it was made with; make another Renderer for these")
        req = _request(self.volume, tf, settings, request if request is not None else self._base)
        array, meta = self._native.render(req, dtype)
        return _image(array, meta, req)


def view(
    volume: Volume,
    host: str = "127.0.0.1",
    port: int = 0,
    name: Optional[str] = None,
    root: Union[str, "os.PathLike[str]", None] = None,
) -> str:
    """Starts the web viewer over ``volume`` on a background thread and returns its URL (loopback unless
    ``host`` says otherwise; ``port`` 0 picks a free one; ``name`` is what the page calls the scan; ``root`` a
    folder whose scans the page's Open… may read, as ``brickcast view --root``). The server runs until the
    interpreter exits (there is no stop: each call keeps its own server and its reference to the volume)."""
    port = _count("port", port)
    if port > 65535:
        raise InvalidRequest("port %d is not 0 ..= 65535" % port)
    return _native.view(volume, host=host, port=port, name=name, root=os.fspath(root) if root is not None else None)
