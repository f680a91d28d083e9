"""bc.load reads every format the command line reads, and vol.info is `brickcast info --json`."""

import warnings

import brickcast as bc
import numpy as np
import pytest

from conftest import cli_info

# (path under the data folder, extra reader options as (python kwargs, CLI args))
INPUTS = [
    ("lidc-chest-ct-dicom/dicom", {}, []),
    ("lidc-chest-ct-compressed-dicom/jpeg-ls-lossless", {}, []),
    ("lidc-chest-ct-compressed-dicom/jpeg-lossless", {}, []),
    ("lidc-chest-ct-compressed-dicom/rle", {}, []),
    ("sag-anon-mr-dicom", {}, []),
    ("dcmqa-ct-tilt-dicom/In/GE", {}, []),
    ("totalseg-ct-nifti/example_ct.nii.gz", {}, []),
    ("prism-avm-cta-nifti/AVM.nii.gz", {}, []),
    ("pyradiomics-brain-mr-nrrd/brain1_image.nrrd", {}, []),
    ("vtkjs-lidc2-ct-mha/LIDC2.mha", {}, []),
    ("vtk-headsq-raw/quarter.nhdr", {}, []),
    ("vtk-headsq-raw/quarter.1", {"raw_dims": (64, 64, 1), "raw_endian": "big", "spacing": (3.2, 3.2, 1.5)},
     ["--raw-dims", "64,64,1", "--raw-endian", "big", "--spacing", "3.2,3.2,1.5"]),
]

# Fields of `info --json` that describe this process or this run, not the scan.
VOLATILE = {"input", "load_s", "preprocess_s", "load_peak_rss_bytes", "peak_rss_bytes", "peak_rss_over_voxel_bytes"}


def _find(data, rel):
    p = data / rel
    if p.is_dir() and not any(p.glob("*.dcm")) and (p / "dicom").is_dir():
        p = p / "dicom"
    return p


@pytest.mark.parametrize("rel,kw,args", INPUTS, ids=[i[0] for i in INPUTS])
def test_every_format_loads_as_the_cli_reads_it(data, cli, rel, kw, args):
    p = _find(data, rel)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bc.BrickcastWarning)
        vol = bc.load(p, **kw)
    got = {k: v for k, v in vol.info.items() if k not in VOLATILE}
    want = {k: v for k, v in cli_info(cli, p, *args).items() if k not in VOLATILE}
    assert got == want
    assert vol.dims == tuple(want["dims"])
    assert vol.value_range == tuple(want["value_range"])
    np.testing.assert_array_equal(vol.world_from_voxel, np.array(want["world_from_voxel"]))
    assert str(vol.dims[0]) in repr(vol)


def test_demo_phantom_loads():
    vol = bc.load("demo:40x30x20")
    assert vol.dims == (40, 30, 20)
    assert vol.info["format"] == "phantom"


def test_progress_reports_reach_the_total(data):
    seen = []
    bc.load(data / "lidc-chest-ct-dicom" / "dicom", progress=lambda d, t: seen.append((d, t)))
    assert seen and seen[-1][0] == seen[-1][1] > 0
    assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))


def test_an_exception_in_the_progress_callback_is_raised_after_the_load(data):
    def boom(done, total):
        raise KeyError("stop")

    with pytest.raises(KeyError):
        bc.load(data / "lidc-chest-ct-dicom" / "dicom", progress=boom)


def test_series_option_and_its_error(data):
    p = data / "lidc-chest-ct-dicom" / "dicom"
    assert bc.load(p, series=0).info["chosen_series"] == 0
    with pytest.raises(bc.ReadError):
        bc.load(p, series=99)


def test_save_writes_what_bc_load_reads_back(data, tmp_path):
    vol = bc.load(data / "pyradiomics-brain-mr-nrrd" / "brain1_image.nrrd")
    for name in ("copy.mha", "copy.nrrd"):
        vol.save(tmp_path / name)
        back = bc.load(tmp_path / name)
        assert back.dims == vol.dims and back.value_range == vol.value_range
        np.testing.assert_array_equal(back.to_numpy(), vol.to_numpy())
    with pytest.raises(bc.ReadError):
        vol.save(tmp_path / "copy.png")
