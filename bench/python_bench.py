#!/usr/bin/env python3
"""The Python package measured: bc.render against the command line's frame time on the same frames,
numpy-to-Volume conversion speed, and bc.render against PyVista's off-screen `add_volume`.

    python bench/python_bench.py INPUT [--tf ct-bone] [--size 512] [--frames 6] [--rounds 2] [--cli PATH]

Run it with an interpreter that has the package (`pip install ./crates/python`) and, for the PyVista part,
`pyvista` (skipped with a note when it cannot be imported). Prints a Markdown report; ratios are from one run,
rounds alternate the command line and Python so that both see the same machine.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

import brickcast as bc

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import compare_vtk as cv  # noqa: E402  (camera, sampling and TF conventions shared with the VTK comparison)


def median_after_first(xs):
    """Frames after the first (which classifies and fills the caches)."""
    return statistics.median(xs[1:] if len(xs) > 1 else xs)


def cli_frames(cli, inp, tf, size, azimuths):
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run(
            [cli, "render", inp, "-o", os.path.join(d, "f.png"), "--tf", tf, "--size", f"{size}x{size}",
             "--azimuths", ",".join(map(str, azimuths)), "--json"],
            check=True, capture_output=True, text=True)
    return [f["frame_s"] for f in json.loads(r.stdout)["frames"]]


def python_frames(vol, tf, size, azimuths):
    """Wall times of `Renderer.render` and, per frame, the part outside the renderer (JSON, numpy, wrapping)
    over the renderer's own time."""
    r = bc.Renderer(vol, tf, size=(size, size))
    out, overhead = [], []
    for a in azimuths:
        t = time.perf_counter()
        img = r.render(azimuth=a)
        wall = time.perf_counter() - t
        out.append(wall)
        overhead.append((wall - img.frame_s) / img.frame_s)
    return out, overhead


def python_render_frames(vol, tf, size, azimuths):
    out = []
    for a in azimuths:
        t = time.perf_counter()
        bc.render(vol, tf, size=(size, size), azimuth=a)
        out.append(time.perf_counter() - t)
    return out


def conversion(vol, rounds):
    rows = []
    base = vol.to_numpy()  # array[x, y, z], Fortran order, data units
    cases = [
        ("int16 array[x,y,z] (Fortran order)", base),
        ("int16 array[z,y,x] (C order, axes=zyx)", np.ascontiguousarray(base.transpose(2, 1, 0))),
        ("float32 array[x,y,z]", base.astype(np.float32, order="F")),
        ("int16 strided view array[::-1, :, :]", base[::-1]),
    ]
    for name, a in cases:
        axes = "zyx" if "zyx" in name else "xyz"
        conv, copy = [], []
        for _ in range(rounds):
            t = time.perf_counter()
            np.copy(a, order="K")
            copy.append(time.perf_counter() - t)
            t = time.perf_counter()
            bc.Volume(a, spacing=vol.spacing, axes=axes)
            conv.append(time.perf_counter() - t)
        c, k = min(conv), min(copy)
        rows.append((name, a.nbytes, c, k))
    return rows


def pyvista_frames(vol, tf_name, size, azimuths, step, mapper):
    import pyvista as pv

    info = vol.info
    tf = json.loads(bc.TransferFunction.preset(tf_name).to_json())
    arr = vol.to_numpy()
    grid = pv.ImageData(dimensions=arr.shape, spacing=vol.spacing, origin=tuple(np.array(info["world_from_voxel"])[:3, 3]))
    grid.point_data["values"] = arr.ravel(order="F").astype(np.float32)
    pl = pv.Plotter(off_screen=True, window_size=(size, size))
    pl.set_background("black")
    actor = pl.add_volume(grid, scalars="values", mapper=mapper, shade=True, show_scalar_bar=False)
    unit_mm = cv.voxel_mm_along(info["world_from_voxel"], cv.view_dir(azimuths[0]))
    spec = cv.tf_to_vtk_spec(tf, tuple(info["value_range"]), step, unit_mm)
    prop = actor.prop
    op = prop.GetScalarOpacity()
    op.RemoveAllPoints()
    for x, a in spec["opacity"]:
        op.AddPoint(x, a)
    col = prop.GetRGBTransferFunction()
    col.RemoveAllPoints()
    for x, r, g, b in spec["color"]:
        col.AddRGBPoint(x, r, g, b)
    sh = spec["shading"]
    prop.SetAmbient(sh["ambient"])
    prop.SetDiffuse(sh["diffuse"])
    prop.SetSpecular(sh["specular"])
    prop.SetSpecularPower(sh["shininess"])
    prop.SetScalarOpacityUnitDistance(unit_mm)
    m = actor.mapper
    m.SetAutoAdjustSampleDistances(0)
    m.SetSampleDistance(step * unit_mm)
    if hasattr(m, "SetInteractiveSampleDistance"):
        m.SetInteractiveSampleDistance(step * unit_mm)
    # PyVista renders nothing before its first `show`.
    pl.show(auto_close=False, interactive=False)
    cam = pl.camera
    cam.SetParallelProjection(True)
    centre = cv.world_centre(info)
    zoom = cv.fit_zoom(info, size, size)
    out = []
    for a in azimuths:
        d = cv.view_dir(a)
        cam.SetFocalPoint(*centre)
        cam.SetPosition(*[centre[i] - d[i] * 2000.0 for i in range(3)])
        cam.SetViewUp(0, 0, 1)
        cam.SetParallelScale(size / 2 * min(vol.spacing) / zoom)
        cam.SetClippingRange(1, 7000)
        t = time.perf_counter()
        pl.render()
        out.append(time.perf_counter() - t)
    shot = pl.screenshot(return_img=True)[..., :3]
    pl.close()
    # A frame that drew nothing would time nothing.
    assert shot.any(), "PyVista's frame is black"
    return out, shot


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("input")
    ap.add_argument("--tf", default="ct-bone")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--step", type=float, default=0.5)
    ap.add_argument("--save", help="PNG: brickcast | PyVista fixed_point | reference, at the last azimuth")
    ap.add_argument("--cli", default=os.path.join(os.path.dirname(__file__), "..", "target", "release", "brickcast"))
    a = ap.parse_args()
    azimuths = [round(i * 360.0 / a.frames, 3) for i in range(a.frames)]
    vol = bc.load(a.input)
    print(f"## {a.input}, {a.tf}, {a.size}x{a.size}, step {a.step}, {a.frames} azimuths x {a.rounds} rounds\n")
    cli, rend, fn, over = [], [], [], []
    for _ in range(a.rounds):
        cli.append(median_after_first(cli_frames(a.cli, a.input, a.tf, a.size, azimuths)))
        walls, overhead = python_frames(vol, a.tf, a.size, azimuths)
        rend.append(median_after_first(walls))
        over += overhead[1:]
        fn.append(median_after_first(python_render_frames(vol, a.tf, a.size, azimuths)))
    c, r, f = min(cli), min(rend), min(fn)
    print("| frame (median after the first, best of the alternated rounds) | ms | / CLI |\n|---|---:|---:|")
    print(f"| CLI `render --azimuths` (frame_s) | {c * 1e3:.1f} | 1.000 |")
    print(f"| `bc.Renderer.render` (wall, in Python) | {r * 1e3:.1f} | {r / c:.3f} |")
    print(f"| `bc.render` (wall, in Python) | {f * 1e3:.1f} | {f / c:.3f} |\n")
    print(f"Python's own part of a `Renderer.render` call (wall minus the renderer's frame time, over the latter; "
          f"same call, so free of the machine's noise between processes): median {statistics.median(over) * 100:.2f}%, "
          f"max {max(over) * 100:.2f}% of {len(over)} frames.\n")

    print("| numpy -> Volume | MB | convert s | MB/s | / np.copy |\n|---|---:|---:|---:|---:|")
    for name, nbytes, conv, copy in conversion(vol, a.rounds + 1):
        print(f"| {name} | {nbytes / 1e6:.0f} | {conv:.3f} | {nbytes / 1e6 / conv:.0f} | {conv / copy:.2f}x |")
    print()

    try:
        import pyvista as pv
    except Exception as e:  # noqa: BLE001 - any import failure means PyVista does not run here
        print(f"PyVista: not run ({type(e).__name__}: {e})")
        return
    # The last azimuth's frames, for the side-by-side picture. No PSNR is claimed: PyVista's plotter places the
    # camera a few pixels off brickcast's (image quality at equal step against the same VTK mapper is
    # compare_vtk.py's measurement).
    last = azimuths[-1]
    ref = np.asarray(bc.render(vol, a.tf, size=(a.size, a.size), azimuth=last, step=0.0625))[..., :3]
    ours = np.asarray(bc.render(vol, a.tf, size=(a.size, a.size), azimuth=last, step=a.step))[..., :3]
    print(f"| {a.size}x{a.size} frame, off-screen | ms | / bc.Renderer |\n|---|---:|---:|")
    print(f"| brickcast `bc.Renderer.render` | {r * 1e3:.1f} | 1.00x |")
    shots = {}
    for mapper in ("fixed_point", "smart"):
        try:
            runs = [pyvista_frames(vol, a.tf, a.size, azimuths, a.step, mapper) for _ in range(a.rounds)]
            best = min(median_after_first(t) for t, _ in runs)
            shot = runs[-1][1]
            shots[mapper] = shot
            print(f"| PyVista {pv.__version__} `add_volume(mapper='{mapper}')` | {best * 1e3:.1f} | {best / r:.2f}x |")
        except Exception as e:  # noqa: BLE001
            print(f"| PyVista `add_volume(mapper='{mapper}')` | failed: {type(e).__name__}: {e} | |")
    if a.save and "fixed_point" in shots:
        # brickcast | PyVista (fixed_point) | brickcast at step 0.0625
        row = np.concatenate([ours, shots["fixed_point"], ref], axis=1).astype(np.uint8)
        with open(a.save, "wb") as f:
            f.write(bytes(bc._native.encode_png(np.ascontiguousarray(row))))


if __name__ == "__main__":
    main()
