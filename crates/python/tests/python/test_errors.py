"""Every bad input is a brickcast exception with the error chain, never a crash."""

import math
import os

import brickcast as bc
import numpy as np
import pytest


def test_the_exception_classes():
    assert issubclass(bc.ReadError, bc.Error) and issubclass(bc.ReadError, OSError)
    assert issubclass(bc.InvalidRequest, bc.Error) and issubclass(bc.InvalidRequest, ValueError)
    assert issubclass(bc.InvalidArray, bc.Error) and issubclass(bc.InvalidArray, ValueError)
    assert issubclass(bc.ResourceError, OSError) and issubclass(bc.BrickcastWarning, UserWarning)


def test_unreadable_scans_are_read_errors_naming_the_file(data, tmp_path):
    with pytest.raises(bc.ReadError, match="no-such-scan"):
        bc.load(tmp_path / "no-such-scan.nii.gz")
    src = (data / "totalseg-ct-nifti" / "example_ct.nii.gz").read_bytes()
    cut = tmp_path / "cut.nii.gz"
    cut.write_bytes(src[: len(src) // 2])
    with pytest.raises(bc.ReadError, match="cut.nii.gz"):
        bc.load(cut)
    bad = tmp_path / "bad.nrrd"
    bad.write_bytes(b"NRRD0004\ntype: short\ndimension: 3\nsizes: 100000 100000 100000\nencoding: raw\n\n")
    with pytest.raises(bc.ReadError, match="bad.nrrd"):
        bc.load(bad)
    (tmp_path / "empty").mkdir()
    with pytest.raises(bc.ReadError):
        bc.load(tmp_path / "empty")
    junk = tmp_path / "junk.dcm"
    junk.write_bytes(os.urandom(4096))
    with pytest.raises(bc.ReadError):
        bc.load(junk)
    with pytest.raises(bc.ReadError, match="allocation limit"):
        bc.load(data / "lidc-chest-ct-dicom" / "dicom", max_mib=10)


def test_refused_reader_options(data):
    p = data / "vtk-headsq-raw" / "quarter.1"
    with pytest.raises(bc.InvalidRequest, match="raw_type"):
        bc.load(p, raw_dims=(64, 64, 1), raw_type="u12")
    with pytest.raises(bc.InvalidRequest, match="raw_endian"):
        bc.load(p, raw_dims=(64, 64, 1), raw_endian="middle")
    with pytest.raises(bc.InvalidRequest, match="raw_dims"):
        bc.load(p, raw_dims=(0, 64, 1))
    with pytest.raises(bc.InvalidRequest, match="spacing"):
        bc.load(p, raw_dims=(64, 64, 1), spacing=(1, -1, 1))
    with pytest.raises(bc.ReadError):
        bc.load(p, raw_dims=(640, 640, 10))
    with pytest.raises(bc.InvalidRequest, match="raw_dims"):
        bc.load(p, raw_dims=(64, 64))
    with pytest.raises(bc.InvalidRequest, match="series"):
        bc.load(p, series=-1)
    with pytest.raises(bc.InvalidRequest, match="max_mib"):
        bc.load(p, max_mib=-1)


@pytest.fixture(scope="module")
def vol():
    return bc.load("demo:48x40x36")


@pytest.mark.parametrize("kw,match", [
    (dict(tf="no-such-preset"), "neither a preset"),
    (dict(tf=42), "tf must be"),
    (dict(tf={"opacity": [[0, 2.0]], "color": [[0, 1, 1, 1]]}), "opacity"),
    (dict(size=(0, 10)), "width"),
    (dict(size=(20000, 10)), "width"),
    (dict(size=(8192, 8193)), "height"),
    (dict(size="big"), "size"),
    (dict(size=("a", "b")), "size"),
    (dict(size=(-5, 10)), "size"),
    (dict(pan=5), "pan"),
    (dict(pan=(0, math.nan)), "pan"),
    (dict(azimuth=math.nan), "azimuth"),
    (dict(elevation=math.inf), "elevation"),
    (dict(zoom=-1), "zoom"),
    (dict(zoom="huge"), "zoom"),
    (dict(step=0), "step"),
    (dict(step=math.nan), "step"),
    (dict(threads=0), "threads"),
    (dict(tile=2), "tile"),
    (dict(ert=1.5), "ert"),
    (dict(isa="sse9"), "isa"),
    (dict(skip="some"), "skip"),
    (dict(blending="additive"), "mode"),
    (dict(blending="maximum", window=(40, 0)), "window.width"),
    (dict(window=(40,)), "window"),
    (dict(window=(math.nan, 400)), "window"),
    (dict(blending="isosurface"), "iso"),
    (dict(crop=((0, 10), (5, 5), (0, 1))), "crop"),
    (dict(crop=(1, 2, 3)), "crop"),
    (dict(clip=[(0, 0, 0, 1)]), "clip.normal"),
    (dict(clip=[(1, 0, 0)]), "clip"),
    (dict(clip=[(1, 0, 0, 0)] * 7), "clip"),
    (dict(gradient="laplace"), "gradient"),
    (dict(classification="mid"), "classification"),
    (dict(colour="red"), "unknown setting"),
    (dict(opacity="wobbly"), "opacity"),
    (dict(opacity=[0.1, math.nan]), "opacity"),
    (dict(opacity="linear", clim=(5, 5)), "clim"),
    (dict(clim=(0, 100)), "clim"),
    (dict(specular=-1), "shading"),
    (dict(dtype="float16"), "dtype"),
])
def test_refused_render_settings(vol, kw, match):
    with pytest.raises(bc.InvalidRequest, match=match):
        bc.render(vol, **kw)


def test_refused_renderer_settings_fail_at_construction(vol):
    with pytest.raises(bc.InvalidRequest):
        bc.Renderer(vol, tf="nope")
    with pytest.raises(bc.InvalidRequest, match="step"):
        bc.Renderer(vol, step=-1).render()
    with pytest.raises(bc.InvalidRequest, match="unknown setting"):
        bc.Renderer(vol, sizee=(3, 3))


@pytest.mark.parametrize("array,match", [
    (np.array(3.0), "3-d array; this one has 0"),
    (np.float32(3), "this one has 0"),
    (np.zeros((4, 4)), "this one has 2"),
    (np.zeros((2, 3, 4, 5)), "this one has 4"),
    (np.zeros((0, 4, 4)), "empty"),
    (np.zeros((3, 3, 3), dtype=np.complex64), "dtype"),
    (np.zeros((3, 3, 3), dtype=object), "dtype"),
    (np.zeros((3, 3, 3), dtype=">i2"), "native byte order"),
    (np.zeros((3, 3, 3), dtype=np.float16), "dtype"),
    ([[[1, 2]]], "numpy array"),
    ("volume", "numpy array"),
])
def test_refused_arrays(array, match):
    with pytest.raises(bc.InvalidArray, match=match):
        bc.Volume(array)


@pytest.mark.parametrize("kw,match", [
    (dict(spacing=(1, 1)), "spacing"),
    (dict(spacing=(1, 0, 1)), "spacing"),
    (dict(spacing=(1, math.nan, 1)), "spacing"),
    (dict(spacing="wide"), "spacing"),
    (dict(origin=(0, 0)), "origin"),
    (dict(origin=(0, math.inf, 0)), "origin"),
    (dict(direction=np.zeros((3, 3))), "orthonormal"),
    (dict(direction=np.eye(4)), "direction"),
    (dict(affine=np.eye(3)), "affine"),
    (dict(affine=np.ones((4, 4))), "last row"),
    (dict(affine=np.diag([1, 0, 1, 1])), "singular"),
    (dict(affine=np.eye(4), spacing=(1, 1, 1)), "not both"),
    (dict(space="RAI"), "space"),
    (dict(axes="yxz"), "axes"),
    (dict(rescale=(0, 1)), "rescale"),
    (dict(rescale="x"), "rescale"),
    (dict(direction=np.diag([2.0, 2.0, 2.0])), "orthonormal"),
    (dict(max_mib=0), "limit"),
])
def test_refused_geometry_and_options(kw, match):
    with pytest.raises(bc.InvalidArray, match=match):
        bc.Volume(np.zeros((40, 40, 40), dtype=np.int16), **kw)


def test_refused_viewer_address(vol):
    with pytest.raises(bc.InvalidRequest, match="host"):
        bc.view(vol, host="localhost:80")
    with pytest.raises(bc.InvalidRequest, match="port"):
        bc.view(vol, port=70000)
    with pytest.raises(bc.InvalidArray, match="axes"):
        vol.to_numpy(axes="xy")
