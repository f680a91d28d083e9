"""Issue #14: label volumes from Python: placed by world coordinates, shown as the command line shows them."""

import brickcast as bc
import numpy as np
import pytest

from conftest import cli_png

SEG = "totalseg-ct-nifti/example_seg.nii.gz"
CT = "totalseg-ct-nifti/example_ct.nii.gz"
CT_SM = "totalseg-ct-nifti/example_ct_sm.nii.gz"

_vols = {}


def volume(data, rel):
    if rel not in _vols:
        _vols[rel] = bc.load(data / rel)
    return _vols[rel]


def test_labels_on_their_own_grid_are_the_file_voxel_for_voxel(data):
    seg = volume(data, SEG)
    lm = bc.load_labels(seg, volume(data, CT_SM))
    assert np.array_equal(lm.to_numpy(), seg.to_numpy().astype(np.uint32))
    assert len(lm.labels) == 41 and all(n > 0 for _, n in lm.labels)
    assert lm.volume is volume(data, CT_SM)
    assert "41 labels" in repr(lm)


def test_a_flipped_segmentation_lands_upside_down_in_the_file_but_right_on_the_scan(data):
    ct = volume(data, "totalseg-ct-dicom-seg/dicom")
    lm = bc.load_labels(data / "totalseg-ct-dicom-seg/example_seg_dicom.nii.gz", ct)
    seg = bc.load(data / "totalseg-ct-dicom-seg/example_seg_dicom.nii.gz").to_numpy()
    # array[x, y, z]: the file's rows run the other way.
    assert np.array_equal(lm.to_numpy(), seg[:, ::-1, :].astype(np.uint32))
    assert not np.array_equal(lm.to_numpy(), seg.astype(np.uint32))
    assert lm.to_numpy("zyx").shape == (20, 512, 512)


SHOWN = [
    (dict(label_display="color"), ["--label-display", "color"]),
    (dict(label_display="mask", tf="ct-soft-tissue", hide_labels=[1, 2]),
     ["--label-display", "mask", "--tf", "ct-soft-tissue", "--hide-labels", "1,2"]),
    (dict(label_display="surfaces", show_labels=[5, 51, 52], azimuth=30),
     ["--label-display", "surfaces", "--show-labels", "5,51,52", "--azimuth", "30"]),
]


@pytest.mark.parametrize("kw,args", SHOWN, ids=[k["label_display"] for k, _ in SHOWN])
def test_labelled_frames_equal_the_cli_png_pixel_for_pixel(data, cli, tmp_path, kw, args):
    ct = volume(data, CT)
    lm = bc.load_labels(data / SEG, ct)
    img = bc.render(ct, labels=lm, size=(128, 112), **kw)
    want = cli_png(cli, tmp_path, data / CT, "--labels", data / SEG, "--size", "128x112", *args)
    assert np.array_equal(np.asarray(img)[..., :3], want)
    assert not np.array_equal(img, bc.render(ct, size=(128, 112), **{k: v for k, v in kw.items() if "label" not in k}))


def test_label_colour_tables_from_files_dicts_and_lists_agree(data, cli, tmp_path):
    ct = volume(data, CT)
    lm = bc.load_labels(data / SEG, ct)
    slicer = tmp_path / "colors.ctbl"
    slicer.write_text("# Color table\n0 Background 0 0 0 0\n5 liver 255 0 0 255\n51 heart 0 0 255 128\n")
    want = cli_png(cli, tmp_path, data / CT, "--labels", data / SEG, "--label-colors", slicer, "--size", "96x96")
    by_file = bc.render(ct, labels=lm, label_colors=slicer, size=(96, 96))
    by_dict = bc.render(ct, labels=lm, size=(96, 96),
                        label_colors={5: (1, 0, 0), 51: {"color": [0, 0, 1], "opacity": 128 / 255}})
    assert np.array_equal(np.asarray(by_file)[..., :3], want)
    assert np.array_equal(by_file, by_dict)
    assert by_file.request["labels"]["table"][1]["name"] == "liver"


def test_a_renderer_keeps_its_labels_and_frames_change_their_look(data):
    ct = volume(data, CT)
    lm = bc.load_labels(data / SEG, ct)
    r = bc.Renderer(ct, labels=lm, label_display="mask", size=(96, 96))
    masked = r.render()
    assert np.array_equal(masked, bc.render(ct, labels=lm, label_display="mask", size=(96, 96)))
    surfaces = r.render(label_display="surfaces")
    assert not np.array_equal(surfaces, masked)
    assert r.request["labels"]["display"] == "mask"
    plain = r.render(labels=False)
    assert np.array_equal(plain, bc.render(ct, size=(96, 96)))
    with pytest.raises(bc.InvalidRequest, match="made with"):
        r.render(labels=bc.load_labels(data / SEG, ct))
    # Showing some labels shows only those, frame after frame and over a colour table.
    only5 = r.render(show_labels=[5])
    assert only5.request["labels"]["hide_others"] and [e["value"] for e in only5.request["labels"]["table"] if e.get("visible", True)] == [5]
    only51 = bc.Renderer(ct, labels=lm, show_labels=[5], size=(96, 96)).render(show_labels=[51])
    assert [e["value"] for e in only51.request["labels"]["table"] if e.get("visible", True)] == [51]


def test_labels_that_do_not_fit_are_clear_errors(data):
    ct, sm = volume(data, CT), volume(data, CT_SM)
    lm = bc.load_labels(data / SEG, sm)
    with pytest.raises(bc.InvalidRequest, match="another volume"):
        bc.render(ct, labels=lm)
    with pytest.raises(bc.InvalidRequest, match="another volume"):
        bc.Renderer(ct, labels=lm)
    with pytest.raises(bc.InvalidRequest, match="not a LabelMap"):
        bc.render(ct, labels="seg.nii.gz")
    with pytest.raises(bc.InvalidRequest, match="composite"):
        bc.render(sm, labels=lm, blending="maximum", size=(32, 32))
    with pytest.raises(bc.InvalidRequest, match="opacity 2"):
        bc.render(sm, labels=lm, label_colors=[{"value": 5, "opacity": 2}], size=(32, 32))
    with pytest.raises(bc.InvalidRequest, match="display"):
        bc.render(sm, labels=lm, label_display="outline", size=(32, 32))
    with pytest.raises(bc.InvalidRequest, match="label_colors"):
        bc.render(sm, labels=lm, label_colors={1: "#ff0000"}, size=(32, 32))
    # Labels asked for without a label map.
    with pytest.raises(bc.InvalidRequest, match="no label volume"):
        bc.render(sm, label_display="mask", size=(32, 32))
    # A CT is no segmentation: negative values.
    with pytest.raises(bc.InvalidArray, match="not a label"):
        bc.load_labels(ct, sm)
    with pytest.raises(bc.ReadError):
        bc.load_labels(data / "no-such-file.nii.gz", sm)
