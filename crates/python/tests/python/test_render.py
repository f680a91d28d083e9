"""bc.render and bc.Renderer: the command line's frames pixel for pixel, settings, threads, Jupyter."""

import io
import json
import threading

import brickcast as bc
import numpy as np
import pytest

from conftest import cli_png

# (scan, python settings, the same settings as CLI flags)
FRAMES = [
    ("lidc-chest-ct-dicom/dicom", dict(tf="ct-bone", size=(256, 192), azimuth=30, elevation=10, step=0.7),
     ["--tf", "ct-bone", "--size", "256x192", "--azimuth", "30", "--elevation", "10", "--step", "0.7"]),
    ("lidc-chest-ct-dicom/dicom", dict(tf="ct-soft-tissue", size=(160, 160), azimuth=-75, roll=20, zoom=0.5,
                                       shade=False, gradient_cache="cell", skip="octree"),
     ["--tf", "ct-soft-tissue", "--size", "160x160", "--azimuth", "-75", "--roll", "20", "--zoom", "0.5",
      "--no-shading", "--gradient-cache", "cell", "--skip", "octree"]),
    ("sag-anon-mr-dicom", dict(tf="mr-default", size=(200, 180), azimuth=90, classification="pre", threads=1),
     ["--tf", "mr-default", "--size", "200x180", "--azimuth", "90", "--classification", "pre", "--threads", "1"]),
    ("pyradiomics-brain-mr-nrrd/brain1_image.nrrd", dict(tf="mr-default", size=(128, 128), elevation=-30, ert=0.9),
     ["--tf", "mr-default", "--size", "128x128", "--elevation", "-30", "--ert", "0.9"]),
    ("totalseg-ct-nifti/example_ct.nii.gz", dict(tf="ct-vessels", size=(144, 112), gradient="central", reference=True),
     ["--tf", "ct-vessels", "--size", "144x112", "--gradient", "central", "--reference"]),
    # Issue #14: jitter off and reseeded; the intensity projections, in a grey window and through the TF.
    ("totalseg-ct-nifti/example_ct.nii.gz", dict(tf="ct-soft-tissue", size=(128, 128), jitter=False),
     ["--tf", "ct-soft-tissue", "--size", "128x128", "--no-jitter"]),
    ("totalseg-ct-nifti/example_ct.nii.gz", dict(tf="ct-soft-tissue", size=(128, 128), jitter=7),
     ["--tf", "ct-soft-tissue", "--size", "128x128", "--jitter", "7"]),
    ("prism-avm-cta-nifti/AVM.nii.gz", dict(blending="maximum", window=(280, 560), size=(160, 160), elevation=90),
     ["--mode", "maximum", "--window", "280,560", "--size", "160x160", "--elevation", "90"]),
    ("lidc-chest-ct-dicom/dicom", dict(mode="average", window={"level": -400, "width": 1200}, size=(128, 96)),
     ["--mode", "average", "--window", "-400,1200", "--size", "128x96"]),
    ("lidc-chest-ct-dicom/dicom", dict(tf="ct-vessels", blending="minimum", size=(120, 120), azimuth=60),
     ["--tf", "ct-vessels", "--mode", "minimum", "--size", "120x120", "--azimuth", "60"]),
    ("lidc-chest-ct-dicom/dicom", dict(blending="isosurface", iso=300, size=(128, 128), azimuth=200),
     ["--mode", "isosurface", "--iso", "300", "--size", "128x128", "--azimuth", "200"]),
    # Crop box and clip planes.
    ("lidc-chest-ct-dicom/dicom", dict(size=(128, 128), crop=((-176, 174), (-1000, 262.9), (-1000, 1000)),
                                       clip=[(0, 1, 0, 60)]),
     ["--size", "128x128", "--crop=-176:174,-1000:262.9,-1000:1000", "--clip", "0,1,0,60"]),
    ("lidc-chest-ct-dicom/dicom", dict(size=(96, 96), crop={"space": "voxel", "min": [0, 0, 0], "max": [511, 412, 274]},
                                       clip=[{"normal": [1, 0, 0.5], "d": -40}], azimuth=30),
     ["--size", "96x96", "--crop", "vox:0:511,0:412,0:274", "--clip=1,0,0.5,-40", "--azimuth", "30"]),
    # Gradient opacity and the shading fade.
    ("lidc-chest-ct-dicom/dicom",
     dict(tf=bc.TransferFunction.preset("ct-soft-tissue").with_gradient_opacity([(0, 0), (100, 1)], min_gradient=30),
          size=(128, 128), azimuth=30),
     ["--tf", "ct-soft-tissue", "--gradient-opacity", "0:0,100:1", "--min-gradient", "30", "--size", "128x128",
      "--azimuth", "30"]),
    # Perspective: orbiting, and from inside the trachea.
    ("lidc-chest-ct-dicom/dicom", dict(projection="perspective", fov=40, size=(128, 112), azimuth=35, elevation=15),
     ["--projection", "perspective", "--fov", "40", "--size", "128x112", "--azimuth", "35", "--elevation", "15"]),
    ("lidc-chest-ct-dicom/dicom", dict(projection="perspective", fov=90, eye=(-13.5, 122, -417.8), azimuth=9.5,
                                       elevation=52, blending="isosurface", iso=-500, size=(96, 96)),
     ["--projection", "perspective", "--fov", "90", "--eye=-13.5,122,-417.8", "--azimuth", "9.5", "--elevation",
      "52", "--mode", "isosurface", "--iso", "-500", "--size", "96x96"]),
]

_vols = {}


def volume(data, rel):
    if rel not in _vols:
        _vols[rel] = bc.load(data / rel)
    return _vols[rel]


@pytest.mark.parametrize("rel,kw,args", FRAMES, ids=[f"{f[0]}-{i}" for i, f in enumerate(FRAMES)])
def test_render_equals_the_cli_png_pixel_for_pixel(data, cli, tmp_path, rel, kw, args):
    img = bc.render(volume(data, rel), **kw)
    want = cli_png(cli, tmp_path, data / rel, *args)
    assert img.shape == (want.shape[0], want.shape[1], 4) and img.dtype == np.uint8
    assert np.array_equal(np.asarray(img)[..., :3], want)
    assert img.any()


def test_a_transfer_function_file_dict_and_object_render_the_same_as_the_cli(data, cli, tmp_path):
    tf = bc.TransferFunction([(-300, 0.0), (200, 0.3), (1200, 0.9)], [(-300, 1, 0.6, 0.4), (1200, 1, 1, 1)],
                             name="test", specular=0.1)
    path = tmp_path / "tf.json"
    path.write_text(tf.to_json())
    vol = volume(data, "lidc-chest-ct-dicom/dicom")
    want = cli_png(cli, tmp_path, data / "lidc-chest-ct-dicom/dicom", "--tf", path, "--size", "128x128")
    for t in (tf, str(path), path, json.loads(tf.to_json())):
        assert np.array_equal(np.asarray(bc.render(vol, t, size=(128, 128)))[..., :3], want)


def test_float32_frames_quantize_to_the_uint8_frame(data):
    vol = volume(data, "lidc-chest-ct-dicom/dicom")
    f = bc.render(vol, size=(96, 96), azimuth=45, dtype="float32")
    u = bc.render(vol, size=(96, 96), azimuth=45)
    assert f.dtype == np.float32 and f.shape == (96, 96, 4)
    assert np.array_equal(f.to_uint8(), np.asarray(u))


def test_accelerated_frames_equal_the_reference_renderer(data):
    vol = volume(data, "lidc-chest-ct-dicom/dicom")
    for skip in ("none", "all"):
        for threads in (1, 2):
            a = bc.render(vol, "ct-soft-tissue", size=(96, 80), azimuth=20, skip=skip, threads=threads, dtype="float32")
            r = bc.render(vol, "ct-soft-tissue", size=(96, 80), azimuth=20, reference=True, dtype="float32")
            assert np.array_equal(a, r), (skip, threads)


def test_renderer_keeps_settings_and_frames_override_them(data):
    vol = volume(data, "sag-anon-mr-dicom")
    r = bc.Renderer(vol, tf="mr-default", size=(120, 100), step=0.8)
    assert r.request["width"] == 120 and r.request["tf"] == "mr-default"
    for az in (0, 40):
        assert np.array_equal(r.render(azimuth=az), bc.render(vol, "mr-default", size=(120, 100), step=0.8, azimuth=az))
    # A frame may start from another request.
    other = dict(r.request, width=30, height=20)
    assert r.render(request=other).shape == (20, 30, 4)
    # A frame's override does not stick.
    assert r.render(size=(50, 40)).shape == (40, 50, 4)
    assert r.render().shape == (100, 120, 4)
    frame = r.render(azimuth=10)
    assert frame.request["camera"]["azimuth"] == 10 and frame.isa in ("scalar", "avx2", "avx512")
    assert frame.counters["samples_taken"] > 0 and frame.frame_s > 0 and frame.zoom > 0


def test_the_request_dict_is_the_render_request(data):
    vol = volume(data, "lidc-chest-ct-dicom/dicom")
    req = bc.default_request()
    assert req["width"] == 512 and req["camera"]["zoom"] == "fit" and req["tf"] == "ct-bone"
    req.update(width=64, height=48, step=1.0)
    req["camera"]["azimuth"] = 15
    assert np.array_equal(bc.render(vol, request=req), bc.render(vol, size=(64, 48), step=1.0, azimuth=15))


def test_pyvista_names_change_the_frame(data):
    vol = volume(data, "lidc-chest-ct-dicom/dicom")
    base = bc.render(vol, "ct-bone", size=(96, 96))
    ramp = bc.render(vol, "ct-bone", size=(96, 96), opacity="sigmoid", clim=(100, 1500))
    pts = ramp.request["tf"]["opacity"]
    assert len(pts) == 256 and pts[0][0] == 100 and pts[-1][0] == 1500
    assert not np.array_equal(base, ramp)
    shiny = bc.render(vol, "ct-bone", size=(96, 96), specular=0.9, specular_power=8, ambient=0.3, diffuse=0.5)
    assert shiny.request["tf"]["shading"] == {"ambient": 0.3, "diffuse": 0.5, "specular": 0.9, "shininess": 8.0}
    assert not np.array_equal(base, shiny)
    flat = bc.render(vol, "ct-bone", size=(96, 96), shade=False, blending="composite")
    assert flat.request["shading"] is False and not np.array_equal(base, flat)
    listed = bc.render(vol, "ct-bone", size=(96, 96), opacity=[0, 0, 0.5, 1.0])
    assert [p[1] for p in listed.request["tf"]["opacity"]] == [0, 0, 0.5, 1.0]


def test_threads_render_at_once_and_agree_with_serial_frames(data):
    vol = volume(data, "lidc-chest-ct-dicom/dicom")
    r = bc.Renderer(vol, "ct-soft-tissue", size=(128, 128))
    angles = [0, 30, 60, 90, 120, 150]
    serial = [np.asarray(r.render(azimuth=a)) for a in angles]
    out = [None] * len(angles)

    def work(i):
        # Half the threads use the shared renderer, half bc.render (the volume's own renderer).
        if i % 2:
            out[i] = np.asarray(r.render(azimuth=angles[i]))
        else:
            out[i] = np.asarray(bc.render(vol, "ct-soft-tissue", size=(128, 128), azimuth=angles[i]))

    ts = [threading.Thread(target=work, args=(i,)) for i in range(len(angles))]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    for s, o in zip(serial, out):
        assert np.array_equal(s, o)


def test_the_gil_is_released_while_a_frame_renders(data):
    vol = volume(data, "lidc-chest-ct-dicom/dicom")
    done = threading.Event()
    ticks = 0

    def frame():
        bc.render(vol, "ct-soft-tissue", size=(512, 512), step=0.25, skip="none", threads=1)
        done.set()

    t = threading.Thread(target=frame)
    t.start()
    # Python code runs in this thread while the frame renders: with the GIL held it could not.
    while not done.is_set():
        ticks += 1
        done.wait(0.001)
    t.join()
    assert ticks > 10


def test_an_image_shows_itself_in_jupyter_and_saves_as_the_cli_writes(data, cli, tmp_path):
    from PIL import Image as PILImage

    vol = volume(data, "lidc-chest-ct-dicom/dicom")
    img = bc.render(vol, size=(80, 60))
    png = img._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    with PILImage.open(io.BytesIO(png)) as im:
        assert np.array_equal(np.asarray(im.convert("RGB")), np.asarray(img)[..., :3])
    with PILImage.open(io.BytesIO(img.png(alpha=True))) as im:
        assert im.mode == "RGBA" and np.array_equal(np.asarray(im), np.asarray(img))
    img.save(tmp_path / "a.png")
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"


def test_transfer_functions_round_trip_and_list_presets():
    assert set(bc.presets()) >= {"ct-bone", "ct-soft-tissue", "ct-vessels", "mr-default"}
    for name in bc.presets():
        tf = bc.TransferFunction.preset(name)
        assert bc.TransferFunction.from_json(tf.to_json()) == tf
        assert tf.name and tf.points and tf.colors and set(tf.shading) == {"ambient", "diffuse", "specular", "specular_power"}
    tf = bc.TransferFunction([(0, 0), (1, 1)], units="fraction")
    assert tf.units == "fraction" and tf.colors == [(0, 1, 1, 1)]
    assert "fraction" in repr(tf)


def test_the_viewer_serves_the_volume(data):
    import urllib.request

    vol = volume(data, "pyradiomics-brain-mr-nrrd/brain1_image.nrrd")
    url = bc.view(vol, name="brain")
    assert url.startswith("http://127.0.0.1:")
    with urllib.request.urlopen(url, timeout=10) as r:
        page = r.read().decode()
    assert r.status == 200 and "brickcast" in page.lower()
    url2 = bc.view(vol, root=data)
    assert url2 != url
    with pytest.raises(bc.ReadError, match="root"):
        bc.view(vol, root=data / "no-such-folder")


def test_gradient_opacity_round_trips_and_is_checked():
    tf = bc.TransferFunction([(0, 0.0), (100, 1.0)], gradient_opacity=[(0, 0.0), (50, 1.0)], min_gradient=10)
    assert tf.gradient_opacity == [(0.0, 0.0), (50.0, 1.0)] and tf.min_gradient == 10
    again = bc.TransferFunction.from_json(tf.to_json())
    assert again.gradient_opacity == tf.gradient_opacity
    assert tf.with_gradient_opacity([]).gradient_opacity == []
    for bad in ([(10, 0.0), (5, 1.0)], [(0, 1.5)], [(-1, 0.5)]):
        with pytest.raises(bc.InvalidRequest):
            tf.with_gradient_opacity(bad)


def test_an_eye_can_be_taken_away_frame_by_frame(data):
    vol = volume(data, "lidc-chest-ct-dicom/dicom")
    r = bc.Renderer(vol, size=(48, 48), projection="perspective", eye=(-13.5, 122, -417.8), fov=90)
    inside = r.render()
    assert inside.request["camera"]["eye"] == [-13.5, 122.0, -417.8]
    ortho = r.render(projection="orthographic")
    assert ortho.request["camera"]["eye"] is None
    assert np.array_equal(np.asarray(ortho), np.asarray(bc.render(vol, size=(48, 48))))
    orbit = r.render(eye=False)
    assert orbit.request["camera"]["eye"] is None and not np.array_equal(np.asarray(orbit), np.asarray(inside))
    with pytest.raises(bc.InvalidRequest):
        r.render(eye=(1, 2))
    kept = bc.render(vol, tf=bc.TransferFunction.preset("ct-soft-tissue").with_gradient_opacity([(0, 0), (90, 1)]),
                     opacity="linear", size=(48, 48), request=None)
    assert kept.request["tf"]["gradient_opacity"] == [[0.0, 0.0], [90.0, 1.0]]
