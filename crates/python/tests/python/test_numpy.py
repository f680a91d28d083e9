"""Volumes from numpy: SimpleITK's and nibabel's readings of a file render as bc.load of that file does;
any dtype, order or strides; to_numpy gives the data back."""

import warnings

import brickcast as bc
import nibabel as nib
import numpy as np
import pytest
import SimpleITK as sitk


def sitk_series(folder):
    r = sitk.ImageSeriesReader()
    r.SetFileNames(r.GetGDCMSeriesFileNames(str(folder)))
    return r.Execute()


def frames_equal(a, b, **kw):
    fa = bc.render(a, dtype="float32", **kw)
    fb = bc.render(b, dtype="float32", **kw)
    return np.array_equal(fa, fb)


def test_simpleitk_oblique_mr_renders_as_bc_load_does(data):
    folder = data / "sag-anon-mr-dicom"
    im = sitk_series(folder)
    arr = sitk.GetArrayFromImage(im)  # array[z, y, x]
    vol = bc.Volume(arr, spacing=im.GetSpacing(), origin=im.GetOrigin(), direction=im.GetDirection(), axes="zyx")
    ref = bc.load(folder)
    assert vol.dims == ref.dims
    # The direction is oblique: every axis has components on all three patient axes.
    assert np.count_nonzero(np.abs(vol.world_from_voxel[:3, :3]) > 1e-3) == 9
    np.testing.assert_allclose(vol.world_from_voxel, ref.world_from_voxel, rtol=0, atol=1e-9)
    for az in (0, 60, 200):
        assert frames_equal(vol, ref, tf="mr-default", size=(160, 160), azimuth=az, elevation=15)


@pytest.mark.parametrize("rel", ["totalseg-ct-nifti/example_ct.nii.gz", "totalseg-ct-nifti/example_ct_sm.nii.gz",
                                 "nilearn-mni152-t1-nifti/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz"])
def test_nibabel_ras_affine_renders_as_bc_load_does(data, rel):
    img = nib.load(data / rel)
    assert nib.aff2axcodes(img.affine) == ("R", "A", "S")
    # nibabel's ArrayProxy is taken as it is (it makes its array).
    vol = bc.Volume(img.dataobj, affine=img.affine, space="RAS")
    ref = bc.load(data / rel)
    np.testing.assert_array_equal(vol.world_from_voxel, ref.world_from_voxel)
    tf = "mr-default" if "mni" in rel else "ct-soft-tissue"
    assert frames_equal(vol, ref, tf=tf, size=(128, 128), azimuth=30, elevation=20)


def test_nibabel_scaled_data_with_its_rescale_renders_as_bc_load_does(data):
    p = data / "prism-avm-cta-nifti" / "AVM.nii.gz"
    img = nib.load(p)
    assert img.dataobj.slope != 1
    raw = img.dataobj.get_unscaled()
    vol = bc.Volume(raw, affine=img.affine, space="RAS", rescale=(img.dataobj.slope, img.dataobj.inter))
    ref = bc.load(p)
    assert vol.info["encoding"] == ref.info["encoding"]
    assert frames_equal(vol, ref, tf="ct-vessels", size=(128, 128), azimuth=10)


def test_simpleitk_ct_series_matches_bc_load_in_values_and_geometry(data):
    folder = data / "lidc-chest-ct-dicom" / "dicom"
    im = sitk_series(folder)
    vol = bc.Volume(sitk.GetArrayFromImage(im), spacing=im.GetSpacing(), origin=im.GetOrigin(),
                    direction=im.GetDirection(), axes="zyx")
    ref = bc.load(folder)
    np.testing.assert_allclose(vol.world_from_voxel, ref.world_from_voxel, rtol=0, atol=1e-6)
    assert vol.value_range == ref.value_range
    np.testing.assert_array_equal(vol.to_numpy(), ref.to_numpy())
    # Same values, stored with another offset (SimpleITK's int16 HU against the DICOM's raw unsigned bits):
    # interpolation rounds differently in the last float bits, so frames agree to an 8-bit step or two, not
    # bit for bit (the oblique MR, unsigned in both, is bit for bit above). Measured: at most 1 without
    # jitter, 2 with it (a rounding can end a ray one sample sooner or later).
    for tf in ("ct-bone", "ct-soft-tissue"):
        for jitter in (False, None):
            a = np.asarray(bc.render(vol, tf, size=(128, 128), azimuth=30, jitter=jitter), dtype=int)
            b = np.asarray(bc.render(ref, tf, size=(128, 128), azimuth=30, jitter=jitter), dtype=int)
            tol = 1 if jitter is False else 2
            assert np.abs(a - b).max() <= tol and np.count_nonzero(a != b) <= a.size // 1000, (tf, jitter)


def test_to_numpy_gives_the_data_back_in_both_axis_orders(data):
    p = data / "totalseg-ct-nifti" / "example_ct.nii.gz"
    arr = np.asanyarray(nib.load(p).dataobj)
    vol = bc.load(p)
    back = vol.to_numpy()
    assert back.shape == arr.shape and back.flags.f_contiguous
    np.testing.assert_array_equal(back, arr)
    zyx = vol.to_numpy(axes="zyx")
    assert zyx.flags.c_contiguous and np.array_equal(zyx, arr.transpose(2, 1, 0))
    # Data units: a stored shift or slope is undone.
    assert bc.Volume(np.array([[[-5, 7]]], dtype=np.int16)).to_numpy().tolist() == [[[-5, 7]]]
    assert bc.Volume(np.array([[[2, 4]]], dtype=np.uint8), rescale=(0.5, -1)).to_numpy().tolist() == [[[0, 1]]]


def cube(dtype, shape=(37, 33, 35)):
    x, y, z = np.meshgrid(*[np.linspace(-1, 1, n) for n in shape], indexing="ij")
    v = np.exp(-4 * (x * x + y * y + z * z))
    if np.issubdtype(dtype, np.integer):
        v = v * min(np.iinfo(dtype).max, 3000)
    return v.astype(dtype)


TF = bc.TransferFunction([(0, 0), (1, 0.8)], units="fraction")


@pytest.mark.parametrize("dtype", [np.bool_, np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32,
                                   np.uint64, np.int64, np.float32, np.float64])
def test_every_dtype_makes_a_volume_in_its_value_range(dtype):
    a = cube(dtype)
    vol = bc.Volume(a, spacing=(0.5, 0.6, 0.7))
    assert vol.dims == a.shape and vol.spacing == (0.5, 0.6, 0.7)
    lo, hi = vol.value_range
    assert np.isclose(lo, float(a.min()), atol=1e-3 * max(1, float(a.max()))) and np.isclose(hi, float(a.max()))
    assert vol.info["format"] == "numpy"
    if dtype is not np.bool_:
        assert bc.render(vol, TF, size=(48, 48)).any()


def test_order_and_strides_do_not_change_the_volume():
    a = cube(np.int16, (40, 36, 34))
    ref = bc.Volume(a)
    assert frames_equal(bc.Volume(np.asfortranarray(a)), ref, tf=TF, size=(64, 64), azimuth=33)
    view = a[::2, :, ::-1]
    assert not view.flags.c_contiguous and not view.flags.f_contiguous
    assert frames_equal(bc.Volume(view), bc.Volume(np.ascontiguousarray(view)), tf=TF, size=(64, 64), azimuth=33)
    # axes="zyx" of the transposed array is the same volume.
    assert frames_equal(bc.Volume(a.transpose(2, 1, 0), axes="zyx"), ref, tf=TF, size=(64, 64), azimuth=33)


def test_nan_voxels_are_a_warning_and_the_rest_renders():
    a = cube(np.float32)
    a[0:5] = np.nan
    a[6, 6, 6] = np.inf
    with pytest.warns(bc.BrickcastWarning, match="not finite"):
        vol = bc.Volume(a)
    assert np.isfinite(vol.value_range).all()
    assert bc.render(vol, TF, size=(48, 48)).any()
    with pytest.warns(bc.BrickcastWarning, match="renders blank"):
        bc.Volume(np.full((4, 4, 4), np.nan))


def test_geometry_from_spacing_origin_direction_and_from_an_affine():
    a = cube(np.int16, (8, 9, 10))
    d = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], dtype=float)
    vol = bc.Volume(a, spacing=(2, 3, 4), origin=(10, 20, 30), direction=d)
    want = np.eye(4)
    want[:3, :3] = d * [2, 3, 4]
    want[:3, 3] = [10, 20, 30]
    np.testing.assert_array_equal(vol.world_from_voxel, want)
    assert vol.spacing == (2, 3, 4)
    same = bc.Volume(a, affine=want)
    np.testing.assert_array_equal(same.world_from_voxel, want)
    ras = bc.Volume(a, affine=want, space="RAS")
    np.testing.assert_array_equal(ras.world_from_voxel, np.diag([-1, -1, 1, 1]) @ want)
    # SimpleITK's flat direction tuple is the same matrix.
    flat = bc.Volume(a, spacing=(2, 3, 4), origin=(10, 20, 30), direction=tuple(d.ravel()))
    np.testing.assert_array_equal(flat.world_from_voxel, want)


def test_a_numpy_volume_is_not_kept_alive_or_copied_beyond_the_bricks():
    import sys
    import tracemalloc

    a = cube(np.int16, (64, 64, 96))
    refs = sys.getrefcount(a)
    # numpy reports its buffers to tracemalloc: a copy of the array would show as a peak of its size.
    tracemalloc.start()
    try:
        vol = bc.Volume(a)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < a.nbytes // 10, peak
    assert sys.getrefcount(a) == refs
    # The same holds for a strided view and for axes="zyx".
    tracemalloc.start()
    try:
        bc.Volume(a[::-1, ::2], axes="zyx")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < a.nbytes // 10, peak
    assert vol.info["dtype"] == "i16"


def test_bool_arrays_are_read_by_their_bytes():
    raw = np.zeros((8, 8, 8), dtype=np.uint8)
    raw[2:6, 2:6, 2:6] = 2  # a numpy bool may hold any byte; non-zero is true
    vol = bc.Volume(raw.view(bool))
    assert vol.value_range == (0.0, 1.0) and vol.info["dtype"] == "bool"
    np.testing.assert_array_equal(vol.to_numpy(), (raw != 0).astype(np.uint8))


def test_float_ranges_up_to_what_f64_spans_are_stored_and_wider_ones_refused():
    vol = bc.Volume(np.array([[[-1e307, 0.0, 1e307]]]))
    lo, hi = vol.value_range
    assert np.isclose(lo, -1e307) and np.isclose(hi, 1e307)
    # The span overflows: an error, not a panic or infinite values.
    with pytest.raises(bc.InvalidArray, match="overflows"):
        bc.Volume(np.array([[[-1e308, 0.0, 1e308]]]))


def test_a_progress_callback_may_use_brickcast_itself(data):
    calls = []

    def cb(done, total):
        calls.append(done)
        bc.render(bc.Volume(cube(np.uint8, (20, 20, 20))), TF, size=(16, 16))

    vol = bc.load(data / "lidc-chest-ct-dicom" / "dicom", progress=cb)
    assert vol.dims == (512, 512, 275) and calls
