//! The renderer of brickcast: the paper's brick-wise ray caster in SIMD lanes, with every acceleration
//! switchable, and the plain reference renderer that defines the right image.
//!
//! A frame is whatever a [`RenderRequest`] says; the [`Renderer`] keeps what frames share (the volume's
//! statistics, the classification and its CIC, step tables, scratch) and never panics on a request: a bad
//! one is a [`RenderError`].
//!
//! ```no_run
//! use brickcast_render::{Camera, Renderer, RenderRequest};
//! # fn demo(volume: &brickcast_volume::Volume) -> Result<(), brickcast_render::RenderError> {
//! let r = Renderer::new(volume);
//! let req = RenderRequest {
//!     tf: "ct-bone".into(),
//!     camera: Camera::default().with_azimuth(30.0),
//!     ..Default::default()
//! };
//! let frame = r.render(&req)?;
//! let rgba: Vec<u8> = frame.image.to_rgba8();
//! # Ok(()) }
//! ```
//!
//! The layers, from the volume to the image, are described in `docs/architecture.md`.
#![deny(unsafe_code)]
#![warn(missing_docs)]
// Loops over the three axes index several arrays at once; an index reads best there.
#![allow(clippy::needless_range_loop)]

pub mod camera;
mod cast;
mod clip;
pub mod gradient;
mod iso;
mod kernel;
pub mod labels;
mod plan;
mod prepare;
mod project;
mod reference;
pub mod request;
mod simd;
pub mod tf;

use brickcast_accel::{AccelBytes, BrickStats, ClassifyMode, OpacityTable};
use brickcast_volume::{BrickAccess, Volume};
pub use camera::{Camera, CameraModel, Projection, Zoom};
pub use gradient::GradientFilter;
use kernel::{GradOpacity, Kernel, ShadeParams};
pub use labels::{LabelDisplay, LabelEntry, LabelError, LabelVolume, Labels};
pub use prepare::{ClassifyReport, PrepareReport};
pub use request::{
    BlendMode, ClipPlane, Crop, CropSpace, GradientCache, RenderRequest, RequestError, Skip,
    TfSpec, Variants, Window,
};
pub use simd::Isa;
use simd::F4;
use std::collections::HashMap;
use std::ops::Deref;
use std::sync::{Arc, Mutex};
use std::time::Instant;
pub use tf::{Lut, TransferFunction};

impl From<&str> for TfSpec {
    fn from(name: &str) -> Self {
        TfSpec::Preset(name.into())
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
    /// Chunks whose samples were too sparse for the brick gradient cache: each sample's corner gradients
    /// computed from its own 4³ voxels instead (diagnostic).
    pub chunks_uncached: u64,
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
        self.chunks_uncached += o.chunks_uncached;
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
    /// True when the two float images agree bit for bit (and so in every 8-bit value too).
    pub fn bit_identical(&self, o: &Image) -> bool {
        (self.width, self.height) == (o.width, o.height)
            && self
                .pixels
                .iter()
                .zip(&o.pixels)
                .all(|(p, q)| p.map(f32::to_bits) == q.map(f32::to_bits))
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

/// One rendered frame and what it took.
#[derive(Clone, Debug)]
pub struct Frame {
    /// The picture.
    pub image: Image,
    /// What it took.
    pub counters: Counters,
    /// The zoom factor in effect (pixels per voxel of the smallest spacing).
    pub zoom: f64,
    /// The perspective camera's eye, patient coordinates (mm): where an orbiting camera stood, for a
    /// fly-through to start from.
    pub eye: Option<[f64; 3]>,
    /// The instruction set the frame ran on (`scalar` for the reference renderer).
    pub isa: Isa,
    /// What preparing it classified or built.
    pub prepare: PrepareReport,
}

/// Why a frame could not be rendered.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// The request is invalid.
    #[error(transparent)]
    Request(#[from] RequestError),
    /// The request shows labels, and the renderer has no label volume.
    #[error("`labels`: the request shows labels, but no label volume was given")]
    NoLabels,
    /// The `surfaces` display's indicator volume of the shown labels could not be made.
    #[error("`labels`: cannot make the volume of the shown labels: {reason}")]
    Indicator {
        /// Why.
        reason: String,
    },
    /// A thread pool of the requested size could not be started.
    #[error("cannot start a pool of {threads} threads: {reason}")]
    Threads {
        /// Threads asked for.
        threads: usize,
        /// What the system said.
        reason: String,
    },
}

/// A volume ready to render: pre-processed once (statistics), with the classification, its CIC and the step
/// tables of recent requests cached.
///
/// `V` is how the renderer holds its volume: a borrow (`&Volume`) for a one-shot render, or an `Arc<Volume>`
/// where the renderer must own it (the viewer's sessions, which outlive any stack frame). Frames may be
/// rendered from several threads at once.
pub struct Renderer<V: Deref<Target = Volume> = Arc<Volume>> {
    volume: V,
    stats: Arc<BrickStats>,
    prepared: prepare::Prepared,
    pools: Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>,
    scratch: cast::ScratchPool,
    labels: Option<Arc<LabelVolume>>,
    /// The `surfaces` display's indicator volume of the shown labels, and its renderer.
    indicator: Mutex<Option<Indicator>>,
}

/// The shown labels (per slot) and the renderer of their indicator volume.
type Indicator = (Vec<bool>, Arc<Renderer<Arc<Volume>>>);

impl<V: Deref<Target = Volume>> Renderer<V> {
    /// Pre-processing: per-brick statistics.
    pub fn new(volume: V) -> Self {
        let stats = Arc::new(BrickStats::build(volume.bricks()));
        Self {
            volume,
            stats,
            prepared: prepare::Prepared::default(),
            pools: Mutex::new(HashMap::new()),
            scratch: cast::ScratchPool::default(),
            labels: None,
            indicator: Mutex::new(None),
        }
    }

    /// The renderer with a label volume placed on its volume's grid ([`LabelVolume::place`]), for requests
    /// that show labels ([`RenderRequest::labels`]).
    pub fn with_labels(mut self, labels: Arc<LabelVolume>) -> Result<Self, LabelError> {
        if labels.dims() != self.volume.dims() {
            return Err(LabelError::Dims {
                labels: labels.dims(),
                scan: self.volume.dims(),
            });
        }
        self.labels = Some(labels);
        *self.indicator.get_mut().unwrap_or_else(|e| e.into_inner()) = None;
        Ok(self)
    }

    /// The label volume, if one was given.
    pub fn labels(&self) -> Option<&Arc<LabelVolume>> {
        self.labels.as_ref()
    }

    /// A renderer over `volume` that shares the pre-processing of another renderer of the same volume
    /// ([`Renderer::stats`]): the viewer's connections pre-process a scan once, not once per tab. `None` when
    /// the statistics are of a volume of another brick layout.
    pub fn with_stats(volume: V, stats: Arc<BrickStats>) -> Option<Self> {
        if stats.brick_count() != volume.bricks().brick_count()
            || stats.stored_range() != volume.stored_range()
        {
            return None;
        }
        Some(Self {
            volume,
            stats,
            prepared: prepare::Prepared::default(),
            pools: Mutex::new(HashMap::new()),
            scratch: cast::ScratchPool::default(),
            labels: None,
            indicator: Mutex::new(None),
        })
    }

    /// The per-brick statistics (the pre-processing), to share with [`Renderer::with_stats`].
    pub fn stats(&self) -> &Arc<BrickStats> {
        &self.stats
    }

    /// The volume.
    pub fn volume(&self) -> &Volume {
        &self.volume
    }

    /// Classifies for `tf` and `mode` and builds the step table for `step` now (a frame does it on demand;
    /// this measures it, or warms the caches). Only what is not cached is done.
    pub fn prepare(
        &self,
        tf: &TransferFunction,
        mode: ClassifyMode,
        step: f32,
    ) -> Result<PrepareReport, RenderError> {
        tf.validate().map_err(RequestError::from)?;
        if !request::STEP_RANGE.contains(&step) {
            return Err(RequestError::OutOfRange {
                field: "step",
                value: step.to_string(),
                expected: format!(
                    "{} ..= {} voxels",
                    request::STEP_RANGE.start(),
                    request::STEP_RANGE.end()
                ),
            }
            .into());
        }
        let (_, classified) = self
            .prepared
            .classified(&self.stats, &self.volume, tf, mode);
        let (_, table_s) = self.prepared.table(&self.volume, tf, step);
        Ok(PrepareReport {
            classified,
            table_s,
        })
    }

    /// Bytes of every volume-proportional acceleration structure (the classification and CIC of the last
    /// frame's transfer function; none before the first).
    pub fn accel_bytes(&self) -> AccelBytes {
        let c = self.prepared.current();
        AccelBytes {
            qbh: self.stats.qbh_bytes(),
            minmax_octree: self.stats.minmax_bytes(),
            classification: c
                .as_ref()
                .map(|c| c.class.bytes())
                .unwrap_or((self.stats.brick_count() * 66) as u64),
            cic: c.as_ref().map(|c| c.cic.bytes()).unwrap_or(0),
            brick_blocks: c.as_ref().map_or_else(
                || prepare::BlockMap::bytes_for(self.volume.bricks().brick_counts()),
                |c| c.blocks.bytes(),
            ),
        }
    }

    /// Which stored values the current classification's transfer function makes visible, if any.
    pub fn visibility(&self) -> Option<OpacityTable> {
        self.prepared.current().map(|c| c.visibility.clone())
    }

    /// Number of CIC cells currently marked invisible.
    pub fn cic_marked(&self) -> u64 {
        self.prepared.current().map(|c| c.cic.marked()).unwrap_or(0)
    }

    /// True when the CIC marks cell `cell` (brick-local linear index) of brick `b` invisible.
    pub fn cic_invisible(&self, b: usize, cell: usize) -> bool {
        self.prepared
            .current()
            .is_some_and(|c| c.cic.is_invisible(b, cell))
    }

    fn pool(&self, n: usize) -> Result<Arc<rayon::ThreadPool>, RenderError> {
        let mut pools = self.pools.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(p) = pools.get(&n) {
            return Ok(p.clone());
        }
        let p = Arc::new(
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| RenderError::Threads {
                    threads: n,
                    reason: e.to_string(),
                })?,
        );
        pools.insert(n, p.clone());
        Ok(p)
    }

    /// Runs `f` on a pool of `threads` threads, or on the current pool when `None`.
    fn on_threads<R: Send>(
        &self,
        threads: Option<usize>,
        f: impl FnOnce() -> R + Send,
    ) -> Result<R, RenderError> {
        Ok(match threads {
            Some(n) => self.pool(n)?.install(f),
            None => f(),
        })
    }

    /// Renders the frame `req` describes.
    pub fn render(&self, req: &RenderRequest) -> Result<Frame, RenderError> {
        req.validate()?;
        let Some(style) = &req.labels else {
            return self.render_frame(req, None);
        };
        let labels = self.labels.as_ref().ok_or(RenderError::NoLabels)?;
        if style.display != LabelDisplay::Surfaces {
            return self.render_frame(req, Some(&labels.look(style)));
        }
        // Surfaces: the isosurface at half of the shown labels' indicator, coloured by label.
        let shown = labels.shown(style);
        let inner = {
            let mut slot = self.indicator.lock().unwrap_or_else(|e| e.into_inner());
            match slot.as_ref().filter(|(s, _)| *s == shown) {
                Some((_, r)) => r.clone(),
                None => {
                    let vol = labels
                        .indicator(&self.volume, &shown)
                        .map_err(|reason| RenderError::Indicator { reason })?;
                    let r = Arc::new(Renderer::new(Arc::new(vol)));
                    *slot = Some((shown, r.clone()));
                    r
                }
            }
        };
        let tf = req.tf.resolve().map_err(RequestError::from)?;
        let surface_tf = TransferFunction {
            name: "label surfaces".into(),
            units: tf::Units::Data,
            opacity: vec![[0.0, 0.0], [labels::INDICATOR as f64, 1.0]],
            color: vec![[0.0, 1.0, 1.0, 1.0]],
            shading: tf::Shading {
                min_gradient: 0.0,
                ..tf.shading
            },
            gradient_opacity: Vec::new(),
        };
        let inner_req = RenderRequest {
            tf: surface_tf.into(),
            mode: BlendMode::Isosurface,
            iso: Some(labels::INDICATOR as f64 / 2.0),
            classification: ClassifyMode::Post,
            window: None,
            labels: None,
            ..req.clone()
        };
        inner.render_frame(&inner_req, Some(&labels.look(style)))
    }

    fn render_frame(
        &self,
        req: &RenderRequest,
        labels: Option<&labels::LabelLook>,
    ) -> Result<Frame, RenderError> {
        let t_pre = Instant::now();
        let tf = req.tf.resolve().map_err(RequestError::from)?;
        let (w, h) = (req.width as usize, req.height as usize);
        let camera = req.camera.model(&self.volume, w, h)?;
        // An intensity projection reduces interpolated values (post-classification) and shades nothing; a
        // window stands in for the transfer function's opacity (what counts) and colours.
        let projector = req
            .mode
            .is_projection()
            .then(|| project::Projector::new(req.mode, req.window, &tf, &self.volume));
        let isosurface = match (req.mode, req.iso) {
            (BlendMode::Isosurface, Some(v)) => Some(iso::IsoSurface::new(v, &tf, &self.volume)),
            _ => None,
        };
        let (tf, classification) = req.classification_tf().map_err(RequestError::from)?;
        let shading = req.shading && projector.is_none();
        // The gradient opacity is compositing's: it needs the gradient whether or not samples are lit.
        let gop = (req.mode == BlendMode::Composite)
            .then(|| GradOpacity::new(&tf, self.volume.encoding().slope))
            .flatten();
        let (classified, class_report) =
            self.prepared
                .classified(&self.stats, &self.volume, &tf, classification);
        let (lut, table_s) = self.prepared.table(&self.volume, &tf, req.step);
        let dims = self.volume.dims().map(|d| d as i32);
        let shade = (shading || gop.is_some()).then(|| {
            let nfg = self
                .volume
                .world_from_voxel()
                .linear()
                .inverse()
                .unwrap_or_else(brickcast_volume::Mat3::identity)
                .transpose();
            let m = nfg.m.map(|r| r.map(|v| v as f32));
            ShadeParams {
                ncol: std::array::from_fn(|j| F4::load(&[m[0][j], m[1][j], m[2][j], 0.0])),
                light: camera.light().map(|v| v as f32),
                ka: tf.shading.ambient,
                kd: tf.shading.diffuse,
                spec: ShadeParams::spec_table(tf.shading.specular, tf.shading.shininess),
                lit: shading,
                fade: if tf.shading.min_gradient > 0.0 {
                    // Normals are in stored units per mm, and a stored unit is `slope` data units.
                    (self.volume.encoding().slope.abs() / tf.shading.min_gradient as f64) as f32
                } else {
                    0.0
                },
                gop,
            }
        });
        let clipper = clip::Clipper::new(req.crop.as_ref(), &req.clip, &self.volume);
        let bricks = BrickAccess::new(self.volume.bricks());
        let kernel = Kernel {
            bricks: &bricks,
            dims,
            lut: &lut,
            mode: classification,
            filter: req.gradient,
            shade,
            step: req.step,
            ert: req.ert,
            proj: projector.as_ref(),
            stats: Some(&self.stats),
            clip: clipper.as_ref(),
            iso: isosurface.as_ref(),
            labels,
            blocks: (projector.is_none() && labels.is_none()).then_some(&classified.blocks),
        };
        let mut counters = Counters::default();
        // Vector gathers need every brick's neighbourhood within i32 offsets (slices up to about 8192 × 8192
        // voxels); wider volumes take the reference path.
        let reference = req.reference || !cast::fits(&bricks);
        let isa = if reference {
            Isa::Scalar
        } else {
            req.isa.resolve()
        };
        let pixels = if reference {
            counters.prerender_s = t_pre.elapsed().as_secs_f64();
            let t = Instant::now();
            let px = reference::render(&kernel, camera.as_ref(), req.jitter, &mut counters);
            counters.render_s = t.elapsed().as_secs_f64();
            px
        } else {
            let counts = self.volume.bricks().brick_counts();
            let plan = self.on_threads(req.threads, || {
                plan::plan(
                    camera.as_ref(),
                    &classified.class,
                    counts,
                    req.skip,
                    clipper.as_ref(),
                    labels,
                )
            })?;
            let frame = cast::FramePlan {
                bricks: plan.bricks,
                zbuf: plan.zbuf,
                class: &classified.class,
                visibility: &classified.visibility,
                cic: &classified.cic,
                brick_counts: counts,
            };
            counters.prerender_s = t_pre.elapsed().as_secs_f64();
            let t = Instant::now();
            let opts = cast::CastOptions {
                tile: req.tile as usize,
                jitter: req.jitter,
                skip: req.skip,
                gradient_cache: req.gradient_cache,
            };
            let pool = &self.scratch;
            let px = self.on_threads(req.threads, || {
                cast::render(
                    &kernel,
                    camera.as_ref(),
                    &frame,
                    &opts,
                    isa,
                    pool,
                    &mut counters,
                )
            })?;
            counters.render_s = t.elapsed().as_secs_f64();
            px
        };
        Ok(Frame {
            image: Image {
                width: w,
                height: h,
                pixels,
            },
            counters,
            zoom: camera.zoom(),
            eye: camera.eye(),
            isa,
            prepare: PrepareReport {
                classified: class_report,
                table_s,
            },
        })
    }
}
