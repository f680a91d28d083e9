//! The renderer of brickcast: the paper's brick-wise ray caster with every acceleration switchable, and the
//! plain reference renderer that defines the right image.
//!
//! ```no_run
//! use brickcast_render::{Camera, Renderer, RenderOptions, TransferFunction};
//! # fn demo(volume: &brickcast_volume::Volume) {
//! let mut r = Renderer::new(volume);
//! r.prepare(&TransferFunction::preset("ct-bone").unwrap(), 0.5, brickcast_accel::ClassifyMode::Post);
//! let frame = r.render(&Camera::new(512, 512), &RenderOptions::default());
//! let rgba: Vec<u8> = frame.image.to_rgba8();
//! # }
//! ```
#![deny(unsafe_code)]
#![warn(missing_docs)]
// Loops over the three axes index several arrays at once; an index reads best there.
#![allow(clippy::needless_range_loop)]

pub mod camera;
mod cast;
pub mod gradient;
mod kernel;
mod reference;
mod simd;
pub mod tf;

use brickcast_accel::projection;
use brickcast_accel::{
    order, AccelBytes, BrickStats, Cic, Classification, ClassifyMode, OpacityTable,
};
use brickcast_volume::{BrickAccess, Volume, BRICK};
pub use camera::{Camera, RayFrame, Zoom};
pub use gradient::GradientFilter;
use kernel::{Kernel, ShadeParams};
pub use simd::Isa;
use simd::F4;
use std::collections::HashMap;
use std::ops::Deref;
use std::sync::{Arc, Mutex};
use std::time::Instant;
pub use tf::{Lut, TransferFunction};

/// Which transparent regions are skipped (the paper's Figure 10 columns).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Skip {
    /// Nothing skipped (all bricks processed).
    None,
    /// Transparent bricks removed (TBR).
    Bricks,
    /// TBR plus octree projection and transparent octree nodes (OPR).
    Octree,
    /// TBR + OPR + cell invisibility cache (CIC).
    All,
}

/// Gradient caching scheme (the paper's Figure 8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GradientCache {
    /// Every sample computes its eight corner gradients.
    None,
    /// Gradients kept while a ray stays in one cell.
    Cell,
    /// Gradients kept for the brick being processed (33³ per thread).
    Brick,
}

/// Per-frame options that do not change the classification.
#[derive(Clone, Copy, Debug)]
pub struct RenderOptions {
    /// Gradient filter.
    pub gradient: GradientFilter,
    /// Blinn–Phong shading on or off.
    pub shading: bool,
    /// Skipping of transparent regions.
    pub skip: Skip,
    /// Gradient caching.
    pub gradient_cache: GradientCache,
    /// Threads (None = all cores of the global pool).
    pub threads: Option<usize>,
    /// Early ray termination threshold on accumulated opacity.
    pub ert: f32,
    /// Image tile edge, pixels.
    pub tile: usize,
    /// Jitter seed (None = no jitter).
    pub jitter: Option<u64>,
    /// Use the reference renderer instead (single-threaded, nothing skipped or cached).
    pub reference: bool,
    /// Instruction set of the render core.
    pub isa: Isa,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            gradient: GradientFilter::Neumann,
            shading: true,
            skip: Skip::All,
            gradient_cache: GradientCache::Brick,
            threads: None,
            ert: 0.99,
            tile: 64,
            jitter: None,
            reference: false,
            isa: Isa::Auto,
        }
    }
}

/// What a frame did (DESIGN.md §7).
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Counters {
    /// Pixels.
    pub rays: u64,
    /// Rays that entered the volume and were traced.
    pub rays_traced: u64,
    /// Samples resampled and classified.
    pub samples_taken: u64,
    /// Of those, samples with non-zero opacity.
    pub samples_visible: u64,
    /// Samples skipped in transparent bricks.
    pub skipped_brick: u64,
    /// Samples before the first depth of the octree projection (whole rays where no node projects).
    pub skipped_projection: u64,
    /// Samples skipped in transparent octree nodes inside visible bricks.
    pub skipped_octree: u64,
    /// Samples skipped by the cell invisibility cache (including the test that set a bit).
    pub skipped_cic: u64,
    /// Jumps out of transparent bricks and out of transparent octree nodes (diagnostic).
    pub jumps: [u64; 2],
    /// CIC bits set in this frame.
    pub cic_marked: u64,
    /// Gradients computed at grid points.
    pub gradients_computed: u64,
    /// Gradients taken from a cache.
    pub gradients_cached: u64,
    /// Batches of consecutive samples tested by the march (one sample per lane; diagnostic).
    pub iterations: u64,
    /// Calls to march a ray through a brick (diagnostic).
    pub march_calls: u64,
    /// Chunks of samples classified, shaded and composited (diagnostic).
    pub chunks: u64,
    /// Brick passes (a tile processing one brick).
    pub bricks_visited: u64,
    /// Time-stamp-counter cycles per stage of the ray caster, summed over threads: march, classify, shade
    /// (including the gradient-cache fill), composite, and the fill alone (diagnostic; zero off x86-64).
    pub stage_cycles: [u64; 5],
    /// Seconds in pre-rendering (brick list, octree projection).
    pub prerender_s: f64,
    /// Seconds in rendering.
    pub render_s: f64,
}

impl Counters {
    fn add(&mut self, o: &Counters) {
        self.rays += o.rays;
        self.rays_traced += o.rays_traced;
        self.samples_taken += o.samples_taken;
        self.samples_visible += o.samples_visible;
        self.skipped_brick += o.skipped_brick;
        self.skipped_projection += o.skipped_projection;
        for i in 0..2 {
            self.jumps[i] += o.jumps[i];
        }
        self.skipped_octree += o.skipped_octree;
        self.skipped_cic += o.skipped_cic;
        self.cic_marked += o.cic_marked;
        self.gradients_computed += o.gradients_computed;
        self.gradients_cached += o.gradients_cached;
        self.bricks_visited += o.bricks_visited;
        self.iterations += o.iterations;
        self.chunks += o.chunks;
        for i in 0..5 {
            self.stage_cycles[i] += o.stage_cycles[i];
        }
        self.march_calls += o.march_calls;
    }
}

/// An RGBA image of premultiplied colour (over black), `f32` per channel.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixels, row-major, top row first.
    pub pixels: Vec<[f32; 4]>,
}

impl Image {
    /// 8-bit RGBA, colour premultiplied (as composited over black), alpha as accumulated.
    pub fn to_rgba8(&self) -> Vec<u8> {
        let q = |v: f32| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
        self.pixels
            .iter()
            .flat_map(|p| [q(p[0]), q(p[1]), q(p[2]), q(p[3])])
            .collect()
    }
    /// 8-bit RGB, composited over black (what the PNG writer and the viewer send).
    pub fn to_rgb8(&self) -> Vec<u8> {
        let q = |v: f32| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
        self.pixels
            .iter()
            .flat_map(|p| [q(p[0]), q(p[1]), q(p[2])])
            .collect()
    }
    /// Largest difference between two images' 8-bit channels.
    pub fn max_diff_u8(&self, o: &Image) -> u8 {
        self.to_rgba8()
            .iter()
            .zip(o.to_rgba8())
            .map(|(a, b)| a.abs_diff(b))
            .max()
            .unwrap_or(0)
    }
}

/// One rendered frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// The picture.
    pub image: Image,
    /// What it took.
    pub counters: Counters,
    /// The zoom factor in effect (pixels per voxel).
    pub zoom: f64,
}

/// What a TF change cost.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct ClassifyReport {
    /// Seconds to rebuild the lookup table and classify every brick's octree.
    pub seconds: f64,
    /// Bricks that may hold visible data.
    pub visible_bricks: usize,
    /// Bricks whose CIC was reset.
    pub cic_reset: usize,
}

struct ClassState {
    lut: Lut,
    visibility: OpacityTable,
    class: Classification,
    mode: ClassifyMode,
    shading: tf::Shading,
}

/// A volume ready to render: pre-processed once (statistics), classified per transfer function.
///
/// `V` is how the renderer holds its volume: a borrow (`&Volume`) for a one-shot render, or an
/// `Arc<Volume>` where the renderer must own it (the viewer's sessions, which outlive any stack frame).
pub struct Renderer<V: Deref<Target = Volume> = Arc<Volume>> {
    volume: V,
    stats: BrickStats,
    state: Option<ClassState>,
    cic: Cic,
    pools: Mutex<HashMap<usize, std::sync::Arc<rayon::ThreadPool>>>,
    scratch: cast::ScratchPool,
}

impl<V: Deref<Target = Volume>> Renderer<V> {
    /// Pre-processing: addressing tables and per-brick statistics.
    pub fn new(volume: V) -> Self {
        let stats = BrickStats::build(volume.bricks());
        Self {
            volume,
            cic: Cic::new(stats.brick_count()),
            stats,
            state: None,
            pools: Mutex::new(HashMap::new()),
            scratch: cast::ScratchPool::default(),
        }
    }

    /// The volume.
    pub fn volume(&self) -> &Volume {
        &self.volume
    }

    /// Pre-rendering after a TF, step or mode change: lookup table, octree classification, and an incremental
    /// CIC reset (only bricks whose range meets a value whose visibility changed).
    pub fn prepare(
        &mut self,
        tf: &TransferFunction,
        step: f32,
        mode: ClassifyMode,
    ) -> ClassifyReport {
        let t = Instant::now();
        let lut = Lut::new(tf, &self.volume, step);
        let visibility = tf::visibility(tf, &self.volume, |v| self.stats.bin(v));
        let class = Classification::new(&self.stats, &visibility, mode);
        let changed = match &self.state {
            Some(old) if old.mode == mode => Some(old.visibility.changed(&visibility)),
            _ => None,
        };
        let cic_reset = self.cic.update(&self.stats, &class, changed.as_ref());
        let visible_bricks = (0..self.stats.brick_count())
            .filter(|&b| class.brick_visible(b))
            .count();
        self.state = Some(ClassState {
            lut,
            visibility,
            class,
            mode,
            shading: tf.shading,
        });
        ClassifyReport {
            seconds: t.elapsed().as_secs_f64(),
            visible_bricks,
            cic_reset,
        }
    }

    /// Bytes of every volume-proportional acceleration structure.
    pub fn accel_bytes(&self) -> AccelBytes {
        AccelBytes {
            qbh: self.stats.qbh_bytes(),
            minmax_octree: self.stats.minmax_bytes(),
            classification: self
                .state
                .as_ref()
                .map(|s| s.class.bytes())
                .unwrap_or((self.stats.brick_count() * 66) as u64),
            cic: self.cic.bytes(),
        }
    }

    /// The cell invisibility cache.
    pub fn cic(&self) -> &Cic {
        &self.cic
    }

    /// The lookup table of the last [`Renderer::prepare`], if any.
    pub fn lut(&self) -> Option<&Lut> {
        self.state.as_ref().map(|s| &s.lut)
    }

    /// Which stored values the transfer function of the last [`Renderer::prepare`] makes visible, if any.
    pub fn visibility(&self) -> Option<&OpacityTable> {
        self.state.as_ref().map(|s| &s.visibility)
    }

    /// Number of CIC cells currently marked invisible.
    pub fn cic_marked(&self) -> u64 {
        self.cic.marked()
    }

    fn pool(&self, n: usize) -> std::sync::Arc<rayon::ThreadPool> {
        let mut pools = self.pools.lock().expect("pool map");
        pools
            .entry(n)
            .or_insert_with(|| {
                std::sync::Arc::new(
                    rayon::ThreadPoolBuilder::new()
                        .num_threads(n)
                        .build()
                        .expect("thread pool"),
                )
            })
            .clone()
    }

    /// Runs `f` on a pool of `threads` threads, or on the current pool when `None`.
    fn on_threads<R: Send>(&self, threads: Option<usize>, f: impl FnOnce() -> R + Send) -> R {
        match threads {
            Some(n) => self.pool(n.max(1)).install(f),
            None => f(),
        }
    }

    /// Renders one frame.
    ///
    /// # Panics
    /// When [`Renderer::prepare`] was not called.
    pub fn render(&self, camera: &Camera, opts: &RenderOptions) -> Frame {
        let state = self
            .state
            .as_ref()
            .expect("prepare() must be called before render()");
        let t_pre = Instant::now();
        let frame = RayFrame::new(camera, &self.volume);
        let dims = self.volume.dims().map(|d| d as i32);
        let f32m = |m: [[f64; 3]; 3]| m.map(|r| r.map(|v| v as f32));
        let shade = opts.shading.then(|| ShadeParams {
            ncol: {
                let m = f32m(frame.normal_from_gradient.m);
                std::array::from_fn(|j| F4::load(&[m[0][j], m[1][j], m[2][j], 0.0]))
            },
            light: frame.light.map(|v| v as f32),
            ka: state.shading.ambient,
            kd: state.shading.diffuse,
            spec: ShadeParams::spec_table(state.shading.specular, state.shading.shininess),
        });
        let bricks = BrickAccess::new(self.volume.bricks());
        let kernel = Kernel {
            bricks: &bricks,
            dims,
            lut: &state.lut,
            mode: state.mode,
            filter: opts.gradient,
            shade,
            step: state.lut.step,
            ert: opts.ert,
        };
        let mut counters = Counters::default();
        let isa = opts.isa.resolve();
        let pixels = if opts.reference || !cast::fits(&bricks) {
            counters.prerender_s = t_pre.elapsed().as_secs_f64();
            let t = Instant::now();
            let px = reference::render(&kernel, &frame, opts, &mut counters);
            counters.render_s = t.elapsed().as_secs_f64();
            px
        } else {
            let counts = self.volume.bricks().brick_counts();
            let brick_t = frame.projection.template(BRICK as f64);
            let (w, h) = (frame.width, frame.height);
            let skip = opts.skip != Skip::None;
            let bricks: Vec<(u32, projection::Rect)> = order::front_to_back(counts, frame.dir)
                .filter(|&b| !skip || state.class.brick_visible(b))
                .filter_map(|b| {
                    let bc = [
                        b % counts[0],
                        (b / counts[0]) % counts[1],
                        b / (counts[0] * counts[1]),
                    ];
                    let (mut r, _) =
                        brick_t.place(frame.projection.apply(bc.map(|c| (c * BRICK) as f64)), w, h);
                    // One pixel of slack: a ray is tested against a brick it might touch, never missed.
                    r = projection::Rect {
                        x0: (r.x0 - 1).max(0),
                        y0: (r.y0 - 1).max(0),
                        x1: (r.x1 + 1).min(w as i32 - 1),
                        y1: (r.y1 + 1).min(h as i32 - 1),
                    };
                    (!r.is_empty()).then_some((b as u32, r))
                })
                .collect();
            let zbuf = matches!(opts.skip, Skip::Octree | Skip::All).then(|| {
                let ids: Vec<usize> = bricks.iter().map(|b| b.0 as usize).collect();
                self.on_threads(opts.threads, || {
                    projection::project_parallel(
                        &state.class,
                        counts,
                        &ids,
                        &frame.projection,
                        w,
                        h,
                    )
                    .0
                })
            });
            let plan = cast::FramePlan {
                bricks,
                zbuf,
                class: &state.class,
                visibility: &state.visibility,
                cic: &self.cic,
                brick_counts: counts,
            };
            counters.prerender_s = t_pre.elapsed().as_secs_f64();
            let t = Instant::now();
            let pool = &self.scratch;
            let px = self.on_threads(opts.threads, || {
                cast::render(&kernel, &frame, &plan, opts, isa, pool, &mut counters)
            });
            counters.render_s = t.elapsed().as_secs_f64();
            px
        };
        Frame {
            image: Image {
                width: frame.width,
                height: frame.height,
                pixels,
            },
            counters,
            zoom: frame.zoom,
        }
    }
}
