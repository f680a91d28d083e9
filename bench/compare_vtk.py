#!/usr/bin/env python3
"""brickcast against VTK's CPU ray caster (vtkFixedPointVolumeRayCastMapper): same scan, same picture, same machine.

    python3 bench/compare_vtk.py INPUT [--tf ct-bone] [--size 512] [--step 0.5] [--frames 5] [--rounds 3]

INPUT is anything brickcast reads (a DICOM folder, .nii.gz, .nrrd, .mha, `demo:512x512x512`, ...). The script
creates its own virtual environment (bench/.venv, with `vtk` and `numpy` from PyPI) on first use, builds
brickcast in release mode, and then:

1. exports the volume once with `brickcast convert INPUT -o OUT/volume.mha` (values in data units, HU for CT);
   both renderers read that same file, so both setup times include the same load;
2. renders FRAMES azimuths with each renderer, alternating processes ROUNDS times (these machines are noisy);
   brickcast in one process (`brickcast render --azimuths ... --json`), VTK in another (this script with
   `--vtk-worker`), each reporting its setup time, frame times and peak resident memory;
3. renders a reference with brickcast at step 0.0625 and reports PSNR and max error of both renderers' images
   against it (8-bit RGB);
4. prints a Markdown table (and writes OUT/results.json and side-by-side PNGs OUT/side-by-side-*.png).

Conventions that make the two images match (checked by `--self-test`, which CI runs):

* Camera. brickcast's camera is orthographic about the volume centre in patient LPS: azimuth `a` looks along
  `d = (-sin a, cos a, 0)` (0 = anterior view, looking posteriorly), up = +z (superior), screen right = d x up.
  VTK gets ParallelProjection on, FocalPoint = the world centre of the voxel box, Position = centre - d * D,
  ViewUp = (0, 0, 1). brickcast's zoom (pixels per voxel of the smallest spacing) is passed explicitly and VTK's
  ParallelScale is half the image height in mm: `H / 2 * min_spacing / zoom`. VTK's fixed-point mapper ignores
  an image's direction matrix, so for an oblique scan (sag-anon-mr-dicom) both renderers read an axis-aligned
  copy: the .mha's TransformMatrix set to identity (origin and spacing kept). The picture is then not in patient
  orientation, but it is the same picture for both, which is what a comparison needs.
* Sampling. brickcast steps `step` voxels along the ray in voxel space; one voxel of ray length is
  `u = 1 / |L^-1 d|` mm (L = world_from_voxel's linear part). VTK's SampleDistance and InteractiveSampleDistance
  are `step * u` mm, AutoAdjustSampleDistances off, LockSampleDistanceToInputSpacing off, ImageSampleDistance 1.
* Opacity. brickcast's TF opacity is per voxel of ray length, corrected per sample as 1 - (1 - a)^step; VTK's
  ScalarOpacityUnitDistance = u mm gives 1 - (1 - a)^(SampleDistance / u), the same. Piecewise-linear opacity and
  colour points map to vtkPiecewiseFunction / vtkColorTransferFunction one to one (units `fraction` are
  converted to data units over the volume's value range); both clamp outside the end points. Interpolation is
  trilinear, classification after interpolation in both.
* Shading. Ambient, diffuse, specular and specular power are the TF's `shading`; VTK's default headlight (a light
  at the camera, intensity 1) is brickcast's headlight. Both composite front to back over a black background.
  What differs and cannot be set equal: VTK's gradients are central differences quantized to its encoded normals,
  brickcast's default is the Neumann filter; the PSNR columns show what that costs.
"""
import argparse
import json
import math
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
VENV = os.path.join(HERE, ".venv")


def ensure_venv():
    """Re-executes this script inside bench/.venv (created with vtk and numpy on first use)."""
    try:
        import numpy  # noqa: F401
        import vtk  # noqa: F401
        return
    except ImportError:
        pass
    py = os.path.join(VENV, "bin", "python")
    if os.path.abspath(sys.executable) == os.path.abspath(py):
        sys.exit("bench/.venv exists but lacks vtk/numpy; remove it and rerun")
    if not os.path.exists(py):
        print(f"creating {VENV} with vtk and numpy from PyPI ...", file=sys.stderr)
        subprocess.check_call([sys.executable, "-m", "venv", VENV])
        subprocess.check_call([py, "-m", "pip", "install", "-q", "vtk", "numpy"])
    os.execv(py, [py, *sys.argv])


# ---- geometry and TF translation (pure Python: the CI self-test runs these without vtk) ------------------

def mat3_inv(m):
    a, b, c = m[0]
    d, e, f = m[1]
    g, h, i = m[2]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return [[(e * i - f * h) / det, (c * h - b * i) / det, (b * f - c * e) / det],
            [(f * g - d * i) / det, (a * i - c * g) / det, (c * d - a * f) / det],
            [(d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det]]


def view_dir(azimuth_deg):
    a = math.radians(azimuth_deg)
    return [-math.sin(a), math.cos(a), 0.0]


def voxel_mm_along(world_from_voxel, d):
    """mm per voxel-space unit of ray length along world direction d."""
    lin = [row[:3] for row in world_from_voxel[:3]]
    inv = mat3_inv(lin)
    v = [sum(inv[r][c] * d[c] for c in range(3)) for r in range(3)]
    return 1.0 / math.sqrt(sum(x * x for x in v))


def world_centre(info):
    m = info["world_from_voxel"]
    c = [(n - 1) / 2 for n in info["dims"]]
    return [sum(m[r][k] * c[k] for k in range(3)) + m[r][3] for r in range(3)]


def fit_zoom(info, width, height):
    """A zoom (pixels per voxel of the smallest spacing) that shows the whole volume at every azimuth."""
    ext = [n * s for n, s in zip(info["dims"], info["spacing"])]
    horizontal = math.hypot(ext[0], ext[1])
    px_per_mm = min(width / horizontal, height / ext[2]) * 0.98
    return px_per_mm * min(info["spacing"])


def is_oblique(world_from_voxel):
    """True when the linear part of world_from_voxel is not diagonal (axes not along x, y, z)."""
    return any(abs(world_from_voxel[r][c]) > 1e-9 for r in range(3) for c in range(3) if r != c)


def axis_aligned_header(header):
    """A MetaImage header (text up to ElementDataFile) with TransformMatrix set to identity."""
    out = []
    for line in header.splitlines(keepends=True):
        key = line.split("=", 1)[0].strip()
        if key in ("TransformMatrix", "Rotation", "Orientation"):
            line = f"{key} = 1 0 0 0 1 0 0 0 1\n"
        out.append(line)
    return "".join(out)


def make_axis_aligned(path):
    """Rewrites the .mha at `path` with an identity direction (its voxels unchanged)."""
    raw = open(path, "rb").read()
    end = raw.index(b"ElementDataFile")
    end = raw.index(b"\n", end) + 1
    header = axis_aligned_header(raw[:end].decode("ascii"))
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(raw[end:])


def tf_points_in_data_units(tf, value_range):
    lo, hi = value_range
    to_data = (lambda x: lo + x * (hi - lo)) if tf.get("units") == "fraction" else (lambda x: x)
    opacity = [(to_data(x), a) for x, a in tf["opacity"]]
    color = [(to_data(p[0]), p[1], p[2], p[3]) for p in tf["color"]]
    return opacity, color


def tf_to_vtk_spec(tf, value_range, step, unit_mm):
    """Everything VTK needs, as plain data: point lists, shading, sample and unit distances (mm)."""
    opacity, color = tf_points_in_data_units(tf, value_range)
    sh = {"ambient": 0.15, "diffuse": 0.75, "specular": 0.3, "shininess": 24.0, **tf.get("shading", {})}
    return {
        "opacity": opacity,
        "color": color,
        "shading": sh,
        "sample_distance_mm": step * unit_mm,
        "opacity_unit_distance_mm": unit_mm,
    }


def self_test():
    """Fast checks of the conventions above (no vtk needed): run in CI."""
    # Azimuth 0 looks posteriorly (+y), 90 from the patient's left (-x).
    assert view_dir(0) == [-0.0, 1.0, 0.0]
    d = view_dir(90)
    assert abs(d[0] + 1) < 1e-12 and abs(d[1]) < 1e-12
    wfv = [[0.5, 0, 0, 10], [0, 0.5, 0, 20], [0, 0, 2.0, 30], [0, 0, 0, 1]]
    assert abs(voxel_mm_along(wfv, [0, 1, 0]) - 0.5) < 1e-12
    assert abs(voxel_mm_along(wfv, [0, 0, 1]) - 2.0) < 1e-12
    info = {"dims": [11, 21, 5], "spacing": [0.5, 0.5, 2.0], "world_from_voxel": wfv}
    assert world_centre(info) == [12.5, 25.0, 34.0]
    tf = {"units": "fraction", "opacity": [[0, 0], [1, 1]], "color": [[0.5, 1, 0, 0]],
          "shading": {"ambient": 0.1}}
    spec = tf_to_vtk_spec(tf, (-1000, 3000), 0.5, 0.8)
    assert spec["opacity"] == [(-1000, 0), (3000, 1)]
    assert spec["color"] == [(1000, 1, 0, 0)]
    assert spec["shading"]["ambient"] == 0.1 and spec["shading"]["diffuse"] == 0.75
    assert abs(spec["sample_distance_mm"] - 0.4) < 1e-12 and spec["opacity_unit_distance_mm"] == 0.8
    # VTK's opacity correction with unit distance u equals brickcast's per-step correction.
    a, step, u = 0.3, 0.5, 0.8
    vtk_corrected = 1 - (1 - a) ** (spec["sample_distance_mm"] / u)
    assert abs(vtk_corrected - (1 - (1 - a) ** step)) < 1e-12
    # Oblique scans are compared on an axis-aligned copy.
    assert not is_oblique(wfv)
    assert is_oblique([[0, 0.5, 0, 0], [0.5, 0, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]])
    h = "NDims = 3\nTransformMatrix = 0 1 0 1 0 0 0 0 1\nOffset = 1 2 3\nElementDataFile = LOCAL\n"
    assert axis_aligned_header(h) == ("NDims = 3\nTransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = 1 2 3\n"
                                      "ElementDataFile = LOCAL\n")
    print("compare_vtk self-test: ok")


# ---- VTK worker (a separate process, so that its memory and time are its own) ---------------------------

def vtk_worker(args):
    import vtk
    from vtk.util import numpy_support  # noqa: F401
    baseline_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    job = json.load(open(args.vtk_worker))
    vtk.vtkMultiThreader.SetGlobalDefaultNumberOfThreads(os.cpu_count())
    t0 = time.perf_counter()
    reader = vtk.vtkMetaImageReader()
    reader.SetFileName(job["volume"])
    reader.Update()
    load_s = time.perf_counter() - t0

    spec = job["spec"]
    opacity = vtk.vtkPiecewiseFunction()
    for x, a in spec["opacity"]:
        opacity.AddPoint(x, a)
    color = vtk.vtkColorTransferFunction()
    for x, r, g, b in spec["color"]:
        color.AddRGBPoint(x, r, g, b)
    prop = vtk.vtkVolumeProperty()
    prop.SetScalarOpacity(opacity)
    prop.SetColor(color)
    prop.SetInterpolationTypeToLinear()
    prop.SetShade(1)
    sh = spec["shading"]
    prop.SetAmbient(sh["ambient"])
    prop.SetDiffuse(sh["diffuse"])
    prop.SetSpecular(sh["specular"])
    prop.SetSpecularPower(sh["shininess"])
    prop.SetScalarOpacityUnitDistance(spec["opacity_unit_distance_mm"])

    mapper = vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputConnection(reader.GetOutputPort())
    mapper.SetAutoAdjustSampleDistances(0)
    mapper.SetLockSampleDistanceToInputSpacing(0)
    mapper.SetImageSampleDistance(1.0)
    mapper.SetNumberOfThreads(os.cpu_count())
    volume = vtk.vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)

    ren = vtk.vtkRenderer()
    ren.SetBackground(0, 0, 0)
    ren.AddVolume(volume)
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.AddRenderer(ren)
    win.SetSize(job["width"], job["height"])
    cam = ren.GetActiveCamera()
    cam.ParallelProjectionOn()
    centre = job["centre"]

    def set_view(az, unit_mm):
        d = view_dir(az)
        dist = 2000.0
        cam.SetFocalPoint(*centre)
        cam.SetPosition(*[centre[i] - d[i] * dist for i in range(3)])
        cam.SetViewUp(0, 0, 1)
        cam.SetParallelScale(job["height"] / 2 * job["min_spacing"] / job["zoom"])
        cam.SetClippingRange(dist - 5000, dist + 5000)
        mapper.SetSampleDistance(job["step"] * unit_mm)
        mapper.SetInteractiveSampleDistance(job["step"] * unit_mm)
        prop.SetScalarOpacityUnitDistance(unit_mm)

    frames = []
    first_s = None
    for i, (az, unit_mm) in enumerate(zip(job["azimuths"], job["units_mm"])):
        set_view(az, unit_mm)
        t = time.perf_counter()
        win.Render()
        dt = time.perf_counter() - t
        if i == 0:
            first_s = dt
        frames.append(dt)
        if job.get("save"):
            w2i = vtk.vtkWindowToImageFilter()
            w2i.SetInput(win)
            w2i.SetInputBufferTypeToRGB()
            w2i.ReadFrontBufferOff()
            w2i.Update()
            png = vtk.vtkPNGWriter()
            png.SetFileName(os.path.join(job["out"], f"vtk-{i:03}.png"))
            png.SetInputConnection(w2i.GetOutputPort())
            png.Write()
    # The first frame includes VTK's gradient precompute; a second render of the first view gives the frame
    # time without it, so setup = load + first render - that.
    set_view(job["azimuths"][0], job["units_mm"][0])
    t = time.perf_counter()
    win.Render()
    again_s = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    json.dump({
        "load_s": load_s,
        "setup_s": load_s + max(0.0, first_s - again_s),
        "first_image_s": load_s + first_s,
        "frames_s": [again_s] + frames[1:],
        "peak_rss_bytes": peak,
        "baseline_rss_bytes": baseline_rss,
    }, sys.stdout)


# ---- driver --------------------------------------------------------------------------------------------

def run(cmd, **kw):
    r = subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)
    return r.stdout


def read_png_rgb(path):
    import numpy as np
    import vtk
    from vtk.util import numpy_support
    r = vtk.vtkPNGReader()
    r.SetFileName(path)
    r.Update()
    img = r.GetOutput()
    w, h, _ = img.GetDimensions()
    a = numpy_support.vtk_to_numpy(img.GetPointData().GetScalars()).reshape(h, w, -1)[:, :, :3]
    # VTK images start at the bottom row.
    return np.flipud(a).astype(np.float64)


def psnr(a, b):
    import numpy as np
    mse = float(np.mean((a - b) ** 2))
    return (float("inf") if mse == 0 else 10 * math.log10(255.0 ** 2 / mse)), float(np.max(np.abs(a - b)))


def side_by_side(paths, out):
    import numpy as np
    import vtk
    from vtk.util import numpy_support
    imgs = [read_png_rgb(p) for p in paths]
    gap = np.full((imgs[0].shape[0], 8, 3), 64.0)
    row = np.concatenate([x for im in imgs for x in (im, gap)][:-1], axis=1)
    h, w, _ = row.shape
    arr = np.flipud(row).astype(np.uint8).reshape(-1, 3)
    img = vtk.vtkImageData()
    img.SetDimensions(w, h, 1)
    img.GetPointData().SetScalars(numpy_support.numpy_to_vtk(arr.copy(), deep=1))
    wr = vtk.vtkPNGWriter()
    wr.SetFileName(out)
    wr.SetInputData(img)
    wr.Write()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("input", nargs="?")
    ap.add_argument("--tf", default="ct-bone")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--step", type=float, default=0.5)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--extra-steps", default="1,2,3,4,5,6,8",
                    help="brickcast also at these steps (voxels), for frame time at equal quality")
    ap.add_argument("--out", default=None, help="output folder (default: target/compare-vtk/NAME-TF)")
    ap.add_argument("--brickcast", default=None, help="a brickcast binary (default: build target/release)")
    ap.add_argument("--self-test", action="store_true", help="check the conventions (no vtk needed)")
    ap.add_argument("--vtk-worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.self_test:
        return self_test()
    ensure_venv()
    if args.vtk_worker:
        return vtk_worker(args)
    if not args.input:
        ap.error("INPUT is required")

    bc = args.brickcast or os.path.join(REPO, "target", "release", "brickcast")
    if not args.brickcast:
        subprocess.check_call(["cargo", "build", "--release", "-q"], cwd=REPO)
    name = os.path.basename(os.path.normpath(args.input)).replace(":", "-")
    out = args.out or os.path.join(REPO, "target", "compare-vtk", f"{name}-{args.tf}")
    shutil.rmtree(out, ignore_errors=True)
    os.makedirs(out)
    vol = os.path.join(out, "volume.mha")
    run([bc, "convert", args.input, "-o", vol])
    info = json.loads(run([bc, "info", vol, "--json"]))
    oblique = is_oblique(info["world_from_voxel"])
    if oblique:
        make_axis_aligned(vol)
        info = json.loads(run([bc, "info", vol, "--json"]))
        print("oblique scan: both renderers read an axis-aligned copy (VTK's mapper ignores directions)",
              file=sys.stderr)
    tf = json.loads(run([bc, "tf", args.tf]))
    W = H = args.size
    zoom = fit_zoom(info, W, H)
    azimuths = [i * 360.0 / args.frames + 20.0 for i in range(args.frames)]
    units = [voxel_mm_along(info["world_from_voxel"], view_dir(a)) for a in azimuths]
    spec = tf_to_vtk_spec(tf, info["value_range"], args.step, units[0])
    job = {"volume": vol, "spec": spec, "width": W, "height": H, "zoom": zoom, "step": args.step,
           "min_spacing": min(info["spacing"]), "centre": world_centre(info), "azimuths": azimuths,
           "units_mm": units, "out": out}
    # No jitter: VTK's mapper starts every ray at its entry, and so does the fine-step reference (issue #14
    # measures jitter's effect on its own).
    common = ["--size", f"{W}x{H}", "--tf", args.tf, "--zoom", f"{zoom:.9g}", "--elevation", "0",
              "--azimuths", ",".join(f"{a:g}" for a in azimuths), "--no-jitter", "--json"]

    extra = [float(x) for x in args.extra_steps.split(",") if x.strip()]
    # Variants: brickcast at the locked step (the main comparison), brickcast at larger steps, VTK.
    variants = {"brickcast": args.step, **{f"brickcast-step{x:g}": x for x in extra}}
    results = {k: [] for k in [*variants, "vtk"]}
    for rnd in range(args.rounds):
        save = rnd == 0
        # brickcast in its own process (one per variant).
        for name, step in variants.items():
            rep = json.loads(run([bc, "render", vol, "-o", os.path.join(out, f"{name}.png"),
                                  "--step", f"{step:g}", *common]))
            results[name].append({
                "setup_s": rep["setup_s"], "first_image_s": rep["setup_s"] + rep["frames"][0]["frame_s"],
                "frames_s": [f["frame_s"] for f in rep["frames"]], "peak_rss_bytes": rep["peak_rss_bytes"],
                "counters": [f["counters"] for f in rep["frames"]]})
        # VTK in its own process.
        job["save"] = save
        jf = os.path.join(out, "vtk-job.json")
        json.dump(job, open(jf, "w"))
        results["vtk"].append(json.loads(run([sys.executable, os.path.abspath(__file__), "--vtk-worker", jf])))
        print(f"round {rnd + 1}/{args.rounds}: brickcast median "
              f"{statistics.median(results['brickcast'][-1]['frames_s']) * 1e3:.0f} ms, VTK median "
              f"{statistics.median(results['vtk'][-1]['frames_s']) * 1e3:.0f} ms", file=sys.stderr)

    # Reference: brickcast at step 0.0625 (every acceleration leaves the image unchanged; tests prove it).
    run([bc, "render", vol, "-o", os.path.join(out, "reference.png"), "--step", "0.0625", *common])
    quality = {k: [] for k in results}
    for i in range(args.frames):
        ref = read_png_rgb(os.path.join(out, f"reference-{i:03}.png"))
        for k in results:
            quality[k].append(psnr(read_png_rgb(os.path.join(out, f"{k}-{i:03}.png")), ref))
    for i in range(min(2, args.frames)):
        side_by_side([os.path.join(out, f"{k}-{i:03}.png") for k in ("brickcast", "vtk", "reference")],
                     os.path.join(out, f"side-by-side-{i:03}.png"))

    def summary(k):
        frames = [f for r in results[k] for f in r["frames_s"]]
        return {
            "median_frame_s": statistics.median(frames),
            "min_frame_s": min(frames), "max_frame_s": max(frames),
            "setup_s": statistics.median(r["setup_s"] for r in results[k]),
            "first_image_s": statistics.median(r["first_image_s"] for r in results[k]),
            "peak_rss_bytes": max(r["peak_rss_bytes"] for r in results[k]),
            "psnr_db": statistics.median(q[0] for q in quality[k]),
            "max_error": max(q[1] for q in quality[k]),
        }
    s = {k: summary(k) for k in results}
    b, v = s["brickcast"], s["vtk"]
    # At equal or better quality: the fastest brickcast variant whose PSNR is at least VTK's.
    eq_name = min((k for k in variants if s[k]["psnr_db"] >= v["psnr_db"]),
                  key=lambda k: s[k]["median_frame_s"], default=None)
    report = {"input": args.input, "tf": args.tf, "size": W, "step": args.step, "zoom": zoom,
              "axis_aligned_copy": oblique,
              "azimuths": azimuths, "dims": info["dims"], "cpus": os.cpu_count(), "summary": s,
              "vtk_baseline_rss_bytes": results["vtk"][0]["baseline_rss_bytes"], "raw": results,
              "quality": quality}
    json.dump(report, open(os.path.join(out, "results.json"), "w"), indent=1)
    mb = lambda x: f"{x / 2**20:.0f} MiB"  # noqa: E731
    print(f"\n{args.input}, {args.tf}, {W}x{H}, step {args.step}, {args.frames} azimuths x {args.rounds} rounds, "
          f"{os.cpu_count()} cores")
    print("| renderer | median frame ms (min–max) | setup s | first image s | peak memory | PSNR dB | max error |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    rows = [(f"brickcast, step {variants[k]:g}", s[k]) for k in variants] + [
        (f"VTK fixed-point, step {args.step:g}", v)]
    for k, x in rows:
        print(f"| {k} | {x['median_frame_s'] * 1e3:.0f} ({x['min_frame_s'] * 1e3:.0f}–{x['max_frame_s'] * 1e3:.0f})"
              f" | {x['setup_s']:.2f} | {x['first_image_s']:.2f} | {mb(x['peak_rss_bytes'])} | "
              f"{x['psnr_db']:.1f} | {x['max_error']:.0f} |")
    print(f"| brickcast / VTK | {b['median_frame_s'] / v['median_frame_s']:.2f}x frame time "
          f"({v['median_frame_s'] / b['median_frame_s']:.2f}x frame rate) | {b['setup_s'] / v['setup_s']:.2f}x | "
          f"{b['first_image_s'] / v['first_image_s']:.2f}x | {b['peak_rss_bytes'] / v['peak_rss_bytes']:.2f}x | | |")
    if eq_name:
        e = s[eq_name]
        print(f"| at equal or better PSNR: brickcast step {variants[eq_name]:g} / VTK | "
              f"{v['median_frame_s'] / e['median_frame_s']:.2f}x frame rate | | | | "
              f"{e['psnr_db']:.1f} vs {v['psnr_db']:.1f} | |")
    report["equal_quality"] = eq_name and {"variant": eq_name, "step": variants[eq_name],
                                           "frame_rate_ratio": v["median_frame_s"] / s[eq_name]["median_frame_s"]}
    json.dump(report, open(os.path.join(out, "results.json"), "w"), indent=1)
    print(f"(VTK's process holds {mb(report['vtk_baseline_rss_bytes'])} after importing vtk, before loading)")
    print(f"images and results.json in {out}")


if __name__ == "__main__":
    main()
