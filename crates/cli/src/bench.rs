//! `brickcast bench`: the render core's instruction sets against each other, and the paper's experiments
//! (Figures 8 and 10, threads, pre-processing) on any scan. Every comparison is measured alternately in the
//! same run (machines here are noisy): for each frame, each variant renders once, in turn, and medians are
//! taken per variant.

use crate::input::InputArgs;
use crate::ViewArgs;
use anyhow::Result;
use brickcast_render::{
    BlendMode, Camera, Counters, GradientCache, Isa, Projection, RenderRequest, Renderer, Skip,
    TransferFunction, Zoom,
};
use serde::Serialize;
use std::time::Instant;

#[derive(clap::Args)]
pub(crate) struct BenchArgs {
    #[command(flatten)]
    input: InputArgs,
    #[command(flatten)]
    view: ViewArgs,
    /// Print one JSON object instead of tables.
    #[arg(long)]
    json: bool,
    /// Fewer frames and configurations (a smoke run).
    #[arg(long)]
    quick: bool,
    /// Frames per measurement (each at a different azimuth); default 5 (3 with --quick).
    #[arg(long)]
    frames: Option<usize>,
    /// Also measure loading and reading from a cold page cache (drops the caches first: needs root).
    #[arg(long)]
    cold_cache: bool,
}

/// Drops the page cache (Linux, root) so the next read comes from disk.
fn drop_caches() -> Result<()> {
    std::process::Command::new("sync").status()?;
    std::fs::write("/proc/sys/vm/drop_caches", "3").map_err(|e| {
        anyhow::anyhow!("--cold-cache: cannot drop the page cache ({e}); run as root")
    })?;
    Ok(())
}

#[derive(Serialize, Default)]
struct SkipResult {
    median_s: f64,
    min_s: f64,
    max_s: f64,
    samples_taken: u64,
}

#[derive(Serialize)]
struct CacheRow {
    zoom: f64,
    step: f32,
    none_s: f64,
    cell_s: f64,
    brick_s: f64,
    speedup_brick_vs_none: f64,
}

/// One instruction set's frames.
#[derive(Serialize)]
struct IsaResult {
    median_s: f64,
    min_s: f64,
    max_s: f64,
}

/// The instruction sets, measured alternately on the same frames (`None`: this CPU lacks the set).
#[derive(Serialize)]
struct IsaOut {
    scalar: Option<IsaResult>,
    avx2: Option<IsaResult>,
    avx512: Option<IsaResult>,
    /// What `auto` runs on this CPU.
    selected: Isa,
    /// The selected set's median over the scalar path's.
    speedup_selected_vs_scalar: f64,
}

#[derive(Serialize)]
struct Out {
    input: String,
    tf: String,
    /// How samples make a pixel (the gradient-cache table is empty for the projections: no gradients).
    mode: BlendMode,
    size: [u32; 2],
    step: f32,
    /// Frames per measurement, each at its own azimuth.
    frames: usize,
    isa: IsaOut,
    volume: VolumeOut,
    accel: AccelOut,
    load_s: f64,
    read_s: Option<f64>,
    load_over_read: Option<f64>,
    cold_load_s: Option<f64>,
    cold_read_s: Option<f64>,
    cold_load_over_read: Option<f64>,
    preprocess_s: f64,
    classify_s: f64,
    classify_visible_bricks: usize,
    skip: SkipOut,
    gradient_cache: Vec<CacheRow>,
    threads: ThreadsOut,
    projection: ProjectionOut,
    counters: Counters,
}

/// Perspective against orthographic frames of the same size and views, alternately; the perspective camera
/// orbits at the distance where a pixel at the volume's centre covers what the orthographic one's does.
#[derive(Serialize)]
struct ProjectionOut {
    orthographic_s: f64,
    perspective_s: f64,
    /// Vertical field of view, degrees.
    fov: f64,
    perspective_over_orthographic: f64,
}

#[derive(Serialize)]
struct VolumeOut {
    dims: [usize; 3],
    bytes: u64,
    voxel_bytes: u64,
}
#[derive(Serialize)]
struct AccelOut {
    bytes: u64,
    percent: f64,
    percent_of_voxels: f64,
    parts: brickcast_accel::AccelBytes,
}
#[derive(Serialize)]
struct SkipOut {
    none: SkipResult,
    bricks: SkipResult,
    octree: SkipResult,
    all: SkipAll,
    speedup_all_vs_none: f64,
}
#[derive(Serialize)]
struct SkipAll {
    median_s: f64,
    min_s: f64,
    max_s: f64,
    samples_taken: u64,
    cold_s: f64,
    cold_cic_reset_bricks: usize,
    /// The view of the cold frame rendered again: the CIC warm for exactly this view.
    same_view_s: f64,
}
#[derive(Serialize)]
struct ThreadsOut {
    one_s: f64,
    all_s: f64,
    count: usize,
    speedup: f64,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn summarize(mut times: Vec<f64>, samples: u64) -> SkipResult {
    let min_s = times.iter().copied().fold(f64::INFINITY, f64::min);
    let max_s = times.iter().copied().fold(0.0, f64::max);
    SkipResult {
        median_s: median(&mut times),
        min_s,
        max_s,
        samples_taken: samples,
    }
}

pub(crate) fn run(a: BenchArgs) -> Result<()> {
    if a.view.labels.is_some() {
        crate::usage!(
            "bench does not take --labels (its sections render every mode); time labelled frames with `render --labels FILE --azimuths … --json`"
        );
    }
    let base = a.view.request()?;
    let tf_name = base.tf.resolve()?.name;
    // What the frames classify with (an intensity projection with a window classifies by the window).
    let (tf, mode) = base.classification_tf()?;
    if a.frames == Some(0) {
        crate::usage!("--frames 0: at least one frame is needed");
    }
    let frames = a.frames.unwrap_or(if a.quick { 3 } else { 5 });
    let log = |s: String| {
        if !a.json {
            eprintln!("{s}");
        }
    };
    // Loading against simply reading the same bytes, both with a warm page cache (each done twice, best kept).
    let mut read_s = crate::input::raw_read_seconds(&a.input.input);
    if read_s.is_some() {
        read_s = read_s
            .zip(crate::input::raw_read_seconds(&a.input.input))
            .map(|(x, y)| x.min(y));
        drop(a.input.load()?);
    }
    let (mut cold_read_s, mut cold_load_s) = (None, None);
    if a.cold_cache && read_s.is_some() {
        drop_caches()?;
        cold_read_s = crate::input::raw_read_seconds(&a.input.input);
        drop_caches()?;
        let t = Instant::now();
        drop(a.input.load()?);
        cold_load_s = Some(t.elapsed().as_secs_f64());
    }
    let t = Instant::now();
    let (vol, _) = a.input.load()?;
    let load_s = t.elapsed().as_secs_f64();
    if let Some(w) = brickcast_render::tf::transparency_warning(&tf, &vol) {
        eprintln!("brickcast: warning: {w}");
    }
    let t = Instant::now();
    let r = Renderer::new(&vol);
    let preprocess_s = t.elapsed().as_secs_f64();
    // Classification time after a TF change: median over a few changes between two TFs.
    let other = TransferFunction::preset(if tf_name == "ct-soft-tissue" {
        "ct-bone"
    } else {
        "ct-soft-tissue"
    })?;
    let mut ct = Vec::new();
    let mut visible = 0;
    for _ in 0..3 {
        r.prepare(&other, mode, base.step)?;
        let rep = r.prepare(&tf, mode, base.step)?;
        let c = rep.classified.unwrap_or_default();
        ct.push(c.seconds);
        visible = c.visible_bricks;
    }
    let classify_s = median(&mut ct);
    let (w, h) = (base.width, base.height);
    let cam = |i: usize| {
        base.camera
            .with_azimuth(i as f64 * 360.0 / frames as f64 + 10.0)
    };
    let frame_s = |req: &RenderRequest| -> Result<(f64, Counters)> {
        let f = r.render(req)?;
        Ok((f.counters.render_s + f.counters.prerender_s, f.counters))
    };
    log(format!("{}: {:?} voxels, load {load_s:.3} s, pre-processing {preprocess_s:.3} s, classification {:.1} ms", a.input.input, vol.dims(), classify_s * 1e3));

    // The instruction sets, alternately, everything else as asked (a warm frame of each view first).
    let isas: Vec<Isa> = Isa::CONCRETE
        .into_iter()
        .filter(|i| i.available())
        .collect();
    let mut isa_times = vec![Vec::new(); isas.len()];
    for i in 0..frames {
        let req = base.clone().with_camera(cam(i));
        r.render(&req)?;
        for (k, &isa) in isas.iter().enumerate() {
            isa_times[k].push(frame_s(&RenderRequest { isa, ..req.clone() })?.0);
        }
        log(format!(
            "  frame {i}: {}",
            isas.iter()
                .zip(&isa_times)
                .map(|(isa, t)| format!("{} {:.3} s", isa.name(), t[i]))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let isa_result = |isa: Isa| {
        isas.iter().position(|&i| i == isa).map(|k| {
            let s = summarize(isa_times[k].clone(), 0);
            IsaResult {
                median_s: s.median_s,
                min_s: s.min_s,
                max_s: s.max_s,
            }
        })
    };
    let selected = base.isa.resolve();
    let (scalar, avx2, avx512) = (
        isa_result(Isa::Scalar),
        isa_result(Isa::Avx2),
        isa_result(Isa::Avx512),
    );
    let sel_median = match selected {
        Isa::Avx512 => avx512.as_ref(),
        Isa::Avx2 => avx2.as_ref(),
        _ => scalar.as_ref(),
    }
    .map(|r| r.median_s)
    .unwrap_or(f64::NAN);
    let isa_out = IsaOut {
        speedup_selected_vs_scalar: scalar.as_ref().map(|s| s.median_s).unwrap_or(f64::NAN)
            / sel_median,
        scalar,
        avx2,
        avx512,
        selected,
    };
    log(format!(
        "instruction sets: {} selected, {:.2}x the scalar path",
        selected.name(),
        isa_out.speedup_selected_vs_scalar
    ));

    // Figure 10: skipping. The CIC cold frame is the first after a TF change; the warm frames follow.
    r.prepare(&other, mode, base.step)?;
    let rep = r.prepare(&tf, mode, base.step)?;
    let cold = frame_s(&base.clone().with_camera(cam(0)))?;
    let cold_s = cold.0;
    let modes = [Skip::None, Skip::Bricks, Skip::Octree, Skip::All];
    let mut times = vec![Vec::new(); 4];
    let mut samples = [0u64; 4];
    for i in 0..frames {
        for (m, &skip) in modes.iter().enumerate() {
            let (t, c) = frame_s(&RenderRequest {
                skip,
                ..base.clone().with_camera(cam(i))
            })?;
            times[m].push(t);
            samples[m] = c.samples_taken;
        }
        log(format!(
            "  frame {i}: none {:.3} s, bricks {:.3} s, octree {:.3} s, all {:.3} s",
            times[0][i], times[1][i], times[2][i], times[3][i]
        ));
    }
    let mut it = times.into_iter().zip(samples).map(|(t, s)| summarize(t, s));
    let (none, bricks, octree, all) = (
        it.next().expect("4 modes"),
        it.next().expect("4 modes"),
        it.next().expect("4 modes"),
        it.next().expect("4 modes"),
    );
    let speedup_all_vs_none = none.median_s / all.median_s;

    // Counters of one warm frame with everything on: the view of frame 0 again, so the CIC holds what that
    // view marked (the paper's progressive fill during an examination).
    let (same_view_s, counters) = frame_s(&base.clone().with_camera(cam(0)))?;

    // Threads: one against all cores, alternately.
    let count = rayon::current_num_threads();
    let (mut one, mut many) = (Vec::new(), Vec::new());
    for i in 0..frames {
        let req = base.clone().with_camera(cam(i));
        one.push(
            frame_s(&RenderRequest {
                threads: Some(1),
                ..req.clone()
            })?
            .0,
        );
        many.push(
            frame_s(&RenderRequest {
                threads: Some(count),
                ..req
            })?
            .0,
        );
    }
    let (one_s, all_s) = (median(&mut one), median(&mut many));
    log(format!(
        "threads: 1 → {one_s:.3} s, {count} → {all_s:.3} s ({:.2}x)",
        one_s / all_s
    ));

    // Perspective against orthographic, alternately, at the zoom the orthographic frame fits with.
    let (mut ortho_t, mut persp_t) = (Vec::new(), Vec::new());
    for i in 0..frames {
        let view = cam(i);
        let ortho = base.clone().with_camera(Camera {
            projection: Projection::Orthographic,
            eye: None,
            ..view
        });
        let zoom = r.render(&ortho)?.zoom;
        let persp = base.clone().with_camera(Camera {
            projection: Projection::Perspective,
            zoom: Zoom::Factor(zoom),
            ..view
        });
        r.render(&persp)?;
        ortho_t.push(frame_s(&ortho)?.0);
        persp_t.push(frame_s(&persp)?.0);
    }
    let (orthographic_s, perspective_s) = (median(&mut ortho_t), median(&mut persp_t));
    log(format!(
        "projection: orthographic {orthographic_s:.3} s, perspective {perspective_s:.3} s ({:.2}x)",
        perspective_s / orthographic_s
    ));

    // Figure 8: gradient caching over steps and zooms.
    let steps: &[f32] = if a.quick {
        &[1.0, 0.5]
    } else {
        &[1.0, 0.5, 0.25, 0.125]
    };
    let zooms: &[f64] = if a.quick {
        &[1.0, 2.0]
    } else {
        &[0.5, 1.0, 2.0]
    };
    let cache_frames = if a.quick { 1 } else { 3 };
    let mut rows = Vec::new();
    // The projections shade nothing: no gradients to cache.
    let steps = if base.mode.is_projection() {
        &[][..]
    } else {
        steps
    };
    for &step in steps {
        for &zoom in zooms {
            let mut t3 = [Vec::new(), Vec::new(), Vec::new()];
            for i in 0..cache_frames {
                let req = RenderRequest {
                    step,
                    ..base
                        .clone()
                        .with_camera(cam(i).with_zoom(Zoom::Factor(zoom)))
                };
                for (k, gradient_cache) in [
                    GradientCache::None,
                    GradientCache::Cell,
                    GradientCache::Brick,
                ]
                .into_iter()
                .enumerate()
                {
                    t3[k].push(
                        frame_s(&RenderRequest {
                            gradient_cache,
                            ..req.clone()
                        })?
                        .0,
                    );
                }
            }
            let [n, c, b] = t3.map(|mut v| median(&mut v));
            log(format!("gradient cache, zoom {zoom}, step {step}: none {n:.3} s, cell {c:.3} s, brick {b:.3} s ({:.2}x)", n / b));
            rows.push(CacheRow {
                zoom,
                step,
                none_s: n,
                cell_s: c,
                brick_s: b,
                speedup_brick_vs_none: n / b,
            });
        }
    }
    r.prepare(&tf, mode, base.step)?;
    let bytes = r.accel_bytes();
    let out = Out {
        input: a.input.input.clone(),
        tf: tf_name.clone(),
        mode: base.mode,
        size: [w, h],
        step: base.step,
        frames,
        isa: isa_out,
        volume: VolumeOut {
            dims: vol.dims(),
            bytes: vol.storage_bytes(),
            voxel_bytes: vol.voxel_bytes(),
        },
        accel: AccelOut {
            bytes: bytes.total(),
            percent: 100.0 * bytes.total() as f64 / vol.storage_bytes() as f64,
            percent_of_voxels: 100.0 * bytes.total() as f64 / vol.voxel_bytes() as f64,
            parts: bytes,
        },
        load_s,
        read_s,
        load_over_read: read_s.map(|r| load_s / r),
        cold_load_s,
        cold_read_s,
        cold_load_over_read: cold_load_s.zip(cold_read_s).map(|(l, r)| l / r),
        preprocess_s,
        classify_s,
        classify_visible_bricks: visible,
        skip: SkipOut {
            speedup_all_vs_none,
            none,
            bricks,
            octree,
            all: SkipAll {
                median_s: all.median_s,
                min_s: all.min_s,
                max_s: all.max_s,
                samples_taken: all.samples_taken,
                cold_s,
                cold_cic_reset_bricks: rep.classified.and_then(|c| c.cic_reset).unwrap_or(0),
                same_view_s,
            },
        },
        gradient_cache: rows,
        threads: ThreadsOut {
            one_s,
            all_s,
            count,
            speedup: one_s / all_s,
        },
        projection: ProjectionOut {
            orthographic_s,
            perspective_s,
            fov: base.camera.fov,
            perspective_over_orthographic: perspective_s / orthographic_s,
        },
        counters,
    };
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_tables(&out);
    }
    Ok(())
}

fn print_tables(o: &Out) {
    outln!(
        "## {} — {}x{} px, step {}, TF {}",
        o.input,
        o.size[0],
        o.size[1],
        o.step,
        o.tf
    );
    outln!();
    outln!(
        "Instruction sets (median frame seconds, min–max; `auto` selects {}):",
        o.isa.selected.name()
    );
    outln!();
    outln!("| scalar | avx2 | avx512 | selected vs scalar |");
    outln!("|---|---|---|---|");
    let isa = |r: &Option<IsaResult>| {
        r.as_ref()
            .map(|r| format!("{:.3} ({:.3}–{:.3})", r.median_s, r.min_s, r.max_s))
            .unwrap_or_else(|| "– (not on this CPU)".into())
    };
    outln!(
        "| {} | {} | {} | {:.2}x |",
        isa(&o.isa.scalar),
        isa(&o.isa.avx2),
        isa(&o.isa.avx512),
        o.isa.speedup_selected_vs_scalar
    );
    outln!();
    outln!("| volume | bricked bytes | accel bytes | accel % (of bricked / of voxels) | load s | read s | load/read | pre-processing s | classification ms |");
    outln!("|---|---|---|---|---|---|---|---|---|");
    let opt = |v: Option<f64>| v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "–".into());
    let d = o.volume.dims;
    outln!(
        "| {}x{}x{} | {} | {} | {:.2} / {:.2} | {:.3} | {} | {} | {:.3} | {:.1} |",
        d[0],
        d[1],
        d[2],
        o.volume.bytes,
        o.accel.bytes,
        o.accel.percent,
        o.accel.percent_of_voxels,
        o.load_s,
        opt(o.read_s),
        opt(o.load_over_read),
        o.preprocess_s,
        o.classify_s * 1e3
    );
    if let (Some(l), Some(r)) = (o.cold_load_s, o.cold_read_s) {
        outln!();
        outln!(
            "Cold page cache: load {l:.3} s, read {r:.3} s, load/read {:.2}",
            l / r
        );
    }
    outln!();
    outln!("Figure 10 (median frame seconds, min–max):");
    outln!();
    outln!(
        "Frames at {} azimuths, variants alternating; `all` warm = the CIC as the rotation left it; cold = first frame",
        o.frames
    );
    outln!("after a TF change; same view = the cold frame's view rendered again.");
    outln!();
    outln!("| none | bricks (TBR) | octree (TBR+OPR) | all (TBR+OPR+CIC) | all, CIC cold | all, same view again | all vs none |");
    outln!("|---|---|---|---|---|---|---|");
    let s = &o.skip;
    let f = |r: &SkipResult| format!("{:.3} ({:.3}–{:.3})", r.median_s, r.min_s, r.max_s);
    outln!(
        "| {} | {} | {} | {:.3} ({:.3}–{:.3}) | {:.3} | {:.3} | {:.2}x |",
        f(&s.none),
        f(&s.bricks),
        f(&s.octree),
        s.all.median_s,
        s.all.min_s,
        s.all.max_s,
        s.all.cold_s,
        s.all.same_view_s,
        s.speedup_all_vs_none
    );
    outln!();
    outln!("Figure 8 (gradient cache, median frame seconds):");
    outln!();
    outln!("| zoom | step | none | per cell | per brick | brick vs none |");
    outln!("|---|---|---|---|---|---|");
    for r in &o.gradient_cache {
        outln!(
            "| {} | {} | {:.3} | {:.3} | {:.3} | {:.2}x |",
            r.zoom,
            r.step,
            r.none_s,
            r.cell_s,
            r.brick_s,
            r.speedup_brick_vs_none
        );
    }
    outln!();
    outln!(
        "Threads: 1 → {:.3} s, {} → {:.3} s: {:.2}x",
        o.threads.one_s,
        o.threads.count,
        o.threads.all_s,
        o.threads.speedup
    );
    outln!();
    outln!(
        "Projection (same size, the orthographic frame's zoom at the centre, fov {}°): orthographic {:.3} s, perspective {:.3} s: {:.2}x",
        o.projection.fov,
        o.projection.orthographic_s,
        o.projection.perspective_s,
        o.projection.perspective_over_orthographic
    );
    outln!();
    outln!(
        "Counters (one warm frame, everything on): {}",
        serde_json::to_string(&o.counters).unwrap_or_default()
    );
}
