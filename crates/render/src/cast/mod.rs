//! The accelerated ray caster: image tiles in parallel; within a tile, bricks in front-to-back order, every
//! live ray advanced through a brick before the next (image-order rays, object-order processing: the paper's
//! §3), in SIMD lanes.
//!
//! A tile's pass over one brick runs in chunks of samples, each through four stages:
//! 1. [`march`]: the rays crossing the brick, one per lane, a sample per step, skipped by transparent bricks,
//!    octree nodes and CIC cells; the rest collected, compacted;
//! 2. [`classify`]: all rays' collected samples, whole vectors at a time: corners, the CIC's range test,
//!    value and opacity; the visible ones kept;
//! 3. [`shade`]: their colour: classification, gradient (the brick's gradient cache, [`gcache`]), shading;
//! 4. [`integrate`]: each ray's samples composited in order, with early ray termination.
//!
//! Stages 2 and 3 never branch on one ray's state, so their gathers overlap; stage 4 is the only place where a
//! ray's samples depend on one another. The code is generic over the backend [`Simd`]; [`render`] picks one
//! per frame ([`Isa`]).

mod ahead;
mod classify;
mod gcache;
mod integrate;
mod march;
mod sample;
mod setup;
mod shade;

use crate::camera::CameraModel;
use crate::kernel::{jitter, Kernel};
use crate::simd::{dispatch, Isa, Simd, WithSimd};
use crate::{Counters, GradientCache, Skip};
use brickcast_accel::projection::{Rect, ZBuffer};
use brickcast_accel::{Cic, Classification, OpacityTable};
use brickcast_volume::{BrickWindow, BRICK};
use gcache::GradCache;
use march::{CicView, Marched, Ray, Samples, SKIP_ALL, SKIP_BRICKS, SKIP_NONE, SKIP_OCTREE};
use rayon::prelude::*;
use sample::WindowTables;
use shade::{CellMemo, GC_BRICK, GC_CELL, GC_NONE};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The request's settings the ray caster reads.
pub(crate) struct CastOptions {
    /// Tile edge, pixels.
    pub tile: usize,
    pub jitter: Option<u64>,
    pub skip: Skip,
    pub gradient_cache: GradientCache,
}

/// What pre-rendering decided for one frame.
pub(crate) struct FramePlan<'a> {
    /// Bricks to process, front to back, with the pixels their rays may cover.
    pub bricks: Vec<(u32, Rect)>,
    /// First possibly-visible depth per pixel (octree projection), if on.
    pub zbuf: Option<ZBuffer>,
    pub class: &'a Classification,
    /// Which stored values are visible (the CIC's range test).
    pub visibility: &'a OpacityTable,
    pub cic: &'a Cic,
    pub brick_counts: [usize; 3],
}

/// One tile's pass over one brick: where its voxels are, its octree bits, its CIC.
pub(crate) struct BrickPass<'a> {
    pub base: [i32; 3],
    pub window: BrickWindow,
    pub tables: WindowTables,
    /// The brick's level-2 octree bits as sixteen words (a register table).
    pub words: [i32; 16],
    pub cic: CicView<'a>,
    /// Projection frames that skip by node values: per level-2 node,
    /// [`crate::project::Projector::node_entry`].
    pub node_values: Option<Box<[u32; 512]>>,
    /// The neighbouring bricks a ray leaving this one stops in without a jump ([`march::open_neighbours`]).
    pub open: u32,
    /// The voxels of the tile's next brick pass still to prefetch.
    pub ahead: ahead::Ahead,
}

impl<'a> BrickPass<'a> {
    /// The CIC bits as this pass sees them; `None` when the brick has none.
    #[inline(always)]
    pub fn cic_snapshot(&mut self) -> Option<&[u32]> {
        self.cic.bits()
    }
    /// True when the brick has a CIC.
    #[inline(always)]
    pub fn has_cic(&self) -> bool {
        self.cic.shared.is_some()
    }
    /// Marks a cell invisible.
    #[inline(always)]
    pub fn mark(&mut self, cell: usize) {
        self.cic.mark(cell);
    }
}

/// Per-thread scratch, reused across tiles and frames ([`ScratchPool`]).
pub(crate) struct Scratch {
    /// The tile's rays that are traced (and, in projection frames, those that enter the volume), row by row.
    rays: Vec<Ray>,
    /// Per pixel of the tile (row by row), its ray's index in `rays`, or [`NO_RAY`].
    slot: Vec<u16>,
    /// Per pixel of the tile, its ray's index while the ray is unfinished (as of the last brick pass), else
    /// [`NO_RAY`]; padded by a vector of `NO_RAY`. What building a pass's queue reads, a vector of pixels at a
    /// time, instead of the rays' cache lines.
    live: Vec<u16>,
    /// The unfinished rays that may cross the brick of the current pass (indices into `rays`), padded by a
    /// vector.
    queue: Vec<i32>,
    /// The frame's bricks whose pixel rectangles overlap the tile's, in visibility order.
    tile_bricks: Vec<(u32, Rect)>,
    lanes: march::RayLanes,
    /// A row's rays being set up.
    setup: setup::SetupLanes,
    samples: Samples,
    cache: GradCache,
    memo: CellMemo,
    /// Room for a brick pass's CIC snapshot.
    snapshot: Option<Box<[u32; 1024]>>,
    /// Room for a brick pass's node values (projections).
    node_values: Option<Box<[u32; 512]>>,
    counters: Counters,
}

impl Scratch {
    fn new() -> Self {
        Self {
            rays: Vec::new(),
            slot: Vec::new(),
            live: Vec::new(),
            queue: Vec::new(),
            tile_bricks: Vec::new(),
            lanes: march::RayLanes::new(),
            setup: setup::SetupLanes::new(),
            samples: Samples::new(),
            cache: GradCache::new(),
            memo: CellMemo::new(),
            snapshot: Some(Box::new([0; 1024])),
            node_values: Some(Box::new([0; 512])),
            counters: Counters::default(),
        }
    }
}

/// Scratch kept between frames (a megabyte per thread: allocating and zeroing it per frame showed in profiles).
#[derive(Default)]
pub(crate) struct ScratchPool(std::sync::Mutex<Vec<Scratch>>);

/// A scratch taken from a pool, given back when dropped.
struct Lease<'p> {
    s: Option<Scratch>,
    pool: &'p ScratchPool,
}

impl ScratchPool {
    fn lease(&self) -> Lease<'_> {
        let s = self
            .0
            .lock()
            .ok()
            .and_then(|mut v| v.pop())
            .unwrap_or_else(Scratch::new);
        Lease {
            s: Some(s),
            pool: self,
        }
    }
}

impl Drop for Lease<'_> {
    fn drop(&mut self) {
        if let (Some(s), Ok(mut v)) = (self.s.take(), self.pool.0.lock()) {
            v.push(s);
        }
    }
}

/// Everything a tile needs.
struct Ctx<'a> {
    k: &'a Kernel<'a>,
    camera: &'a dyn CameraModel,
    plan: &'a FramePlan<'a>,
    opts: &'a CastOptions,
    skip: u8,
    gc: u8,
}

/// Renders the frame's pixels on the current rayon pool with backend `isa` (available on this CPU).
///
/// # Panics
/// When a brick's window does not fit `i32` offsets (the caller checks [`fits`] first).
pub(crate) fn render(
    k: &Kernel,
    camera: &dyn CameraModel,
    plan: &FramePlan,
    opts: &CastOptions,
    isa: Isa,
    pool: &ScratchPool,
    counters: &mut Counters,
) -> Vec<[f32; 4]> {
    let tile = opts.tile.max(1);
    let (w, h) = camera.size();
    let tiles_x = w.div_ceil(tile);
    let tiles = costliest_first(&plan.bricks, tile, tiles_x, h.div_ceil(tile));
    let ctx = Ctx {
        k,
        camera,
        plan,
        opts,
        skip: match opts.skip {
            Skip::None => SKIP_NONE,
            Skip::Bricks => SKIP_BRICKS,
            Skip::Octree => SKIP_OCTREE,
            Skip::All => SKIP_ALL,
        },
        gc: match opts.gradient_cache {
            GradientCache::None => GC_NONE,
            GradientCache::Cell => GC_CELL,
            GradientCache::Brick => GC_BRICK,
        },
    };
    // One worker per thread, each taking the next tile of the queue until it is empty: the costliest tiles go
    // first, so that the last ones, which decide how long one thread waits for the other, are short.
    let next = AtomicUsize::new(0);
    let workers = rayon::current_num_threads().clamp(1, tiles.len().max(1));
    let results: Vec<Vec<TileOut>> = (0..workers)
        .into_par_iter()
        .map(|_| {
            let mut lease = pool.lease();
            let mut done = Vec::new();
            while let Some(&t) = tiles.get(next.fetch_add(1, Ordering::Relaxed)) {
                let sc = lease.s.as_mut().expect("leased");
                let rect = Rect {
                    x0: ((t % tiles_x) * tile) as i32,
                    y0: ((t / tiles_x) * tile) as i32,
                    x1: (((t % tiles_x) + 1) * tile).min(w) as i32 - 1,
                    y1: (((t / tiles_x) + 1) * tile).min(h) as i32 - 1,
                };
                dispatch(
                    isa,
                    TileJob {
                        ctx: &ctx,
                        sc,
                        rect,
                    },
                );
                let rays = &sc.rays;
                let px = match k.proj {
                    Some(p) => sc
                        .slot
                        .iter()
                        .map(|&i| match rays.get(i as usize) {
                            // Every ray kept entered the volume (a miss keeps none): it has samples, even
                            // if none was traced.
                            Some(r) => p.pixel(&r.proj),
                            None => [0.0; 4],
                        })
                        .collect(),
                    None => sc
                        .slot
                        .iter()
                        .map(|&i| match rays.get(i as usize) {
                            Some(r) => [r.acc[0], r.acc[1], r.acc[2], 1.0 - r.t],
                            // Missed, or no visible node on its way: nothing composited.
                            None => [0.0; 4],
                        })
                        .collect(),
                };
                done.push((t, px, std::mem::take(&mut sc.counters)));
            }
            done
        })
        .collect();
    let mut out = vec![[0.0f32; 4]; w * h];
    for (t, px, c) in results.into_iter().flatten() {
        counters.add(&c);
        let (x0, y0) = ((t % tiles_x) * tile, (t / tiles_x) * tile);
        let tw = tile.min(w - x0);
        for (row, chunk) in px.chunks(tw).enumerate() {
            let o = (y0 + row) * w + x0;
            out[o..o + tw].copy_from_slice(chunk);
        }
    }
    out
}

/// A rendered tile: its index, its pixels (row by row), its counters.
type TileOut = (usize, Vec<[f32; 4]>, Counters);

/// The `tiles_x × tiles_y` tiles of edge `tile`, costliest first: by the pixels of each tile that the frame's
/// `bricks` (their rectangles) cover, summed over the bricks, which is the number of the tile's ray segments
/// the march may take; ties in tile order.
fn costliest_first(
    bricks: &[(u32, Rect)],
    tile: usize,
    tiles_x: usize,
    tiles_y: usize,
) -> Vec<usize> {
    let mut cost = vec![0u64; tiles_x * tiles_y];
    let t = tile as i32;
    for (_, r) in bricks {
        if r.is_empty() {
            continue;
        }
        // The tiles the rectangle overlaps (rectangles lie inside the image).
        let (tx0, tx1) = ((r.x0 / t).max(0), (r.x1 / t).min(tiles_x as i32 - 1));
        let (ty0, ty1) = ((r.y0 / t).max(0), (r.y1 / t).min(tiles_y as i32 - 1));
        for ty in ty0..=ty1 {
            let rows = (r.y1.min((ty + 1) * t - 1) - r.y0.max(ty * t) + 1).max(0) as u64;
            for tx in tx0..=tx1 {
                let cols = (r.x1.min((tx + 1) * t - 1) - r.x0.max(tx * t) + 1).max(0) as u64;
                cost[ty as usize * tiles_x + tx as usize] += rows * cols;
            }
        }
    }
    let mut order: Vec<usize> = (0..cost.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(cost[i]));
    order
}

/// True when every brick's window fits `i32` offsets (slices of up to about 8192 × 8192 voxels), which the
/// vector gathers need.
pub(crate) fn fits(bricks: &brickcast_volume::BrickAccess) -> bool {
    // The farthest-apart neighbours are those of brick 0 (windows are translation-invariant in storage).
    bricks.window(0).is_some()
}

struct TileJob<'a, 'b> {
    ctx: &'a Ctx<'a>,
    sc: &'b mut Scratch,
    rect: Rect,
}

impl WithSimd for TileJob<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn with<S: Simd>(self, s: S) {
        render_tile(s, self.ctx, self.sc, self.rect);
    }
}

/// The constants of the rays along `dir`: those of the last direction asked for when it is the same (all
/// of a parallel projection's rays share one).
#[inline(always)]
fn direction_of(
    k: &Kernel,
    along: &mut Option<([f64; 3], crate::kernel::RayDirection)>,
    dir: [f64; 3],
) -> crate::kernel::RayDirection {
    match *along {
        Some((last, d)) if last == dir => d,
        _ => {
            let d = k.direction(dir);
            *along = Some((dir, d));
            d
        }
    }
}

/// One tile: its rays set up, then every brick that may hold their samples, in order.
#[inline(always)]
fn render_tile<'a, S: Simd>(s: S, ctx: &'a Ctx<'a>, sc: &mut Scratch, rect: Rect) {
    let (k, camera, plan, opts) = (ctx.k, ctx.camera, ctx.plan, ctx.opts);
    sc.rays.clear();
    sc.slot.clear();
    sc.live.clear();
    // Rays not finished yet: only the rays of a pass's queue can finish during it.
    let mut unfinished = 0usize;
    // The tile's counts, added to the counters once.
    let mut skipped_projection = 0u64;
    // Rays along one direction (all of a parallel projection's) share its constants.
    let mut along: Option<([f64; 3], crate::kernel::RayDirection)> = None;
    for py in rect.y0..=rect.y1 {
        let mut px0 = rect.x0 as usize;
        while px0 <= rect.x1 as usize {
            let n = (rect.x1 as usize + 1 - px0).min(setup::LANES);
            // The chunk's rays: set up in lanes when they are parallel and nothing clips them, else one by one
            // (as the scalar backend always does: its instruction set has no vector rounding).
            let mut dirs = [[0.0f64; 3]; setup::LANES];
            let mut parallel = S::LANES > 1 && k.clip.is_none();
            for l in 0..n {
                sc.setup.j[l] = match opts.jitter {
                    Some(sd) => jitter(px0 + l, py as usize, sd),
                    None => 0.0,
                };
                let (origin, dir) = camera.ray(px0 + l, py as usize);
                for a in 0..3 {
                    sc.setup.origin[a][l] = origin[a];
                }
                dirs[l] = dir;
                parallel &= dir == dirs[0];
            }
            let d0 = direction_of(k, &mut along, dirs[0]);
            if parallel {
                sc.setup.run::<{ setup::TRIMS }>(k, &d0, n);
            }
            for (l, &dir) in dirs.iter().enumerate().take(n) {
                let (px, j) = ((px0 + l) as u32, sc.setup.j[l]);
                let r = if parallel {
                    sc.setup.get(&d0, l)
                } else {
                    let d = direction_of(k, &mut along, dir);
                    k.setup_along(sc.setup.ray_origin(l), &d, j)
                };
                let Some(r) = r else {
                    // Missed: no ray kept.
                    sc.slot.push(NO_RAY);
                    sc.live.push(NO_RAY);
                    continue;
                };
                let (mut k_start, mut ended) = (0, false);
                if let Some(z) = &plan.zbuf {
                    let depth = z.depth[py as usize * z.width + px as usize];
                    if depth == f32::INFINITY {
                        // No visible node projects onto this pixel: the ray is never traced.
                        skipped_projection += r.k_end as u64;
                        ended = true;
                    } else {
                        // Start one sample before the first depth (margin for rounding).
                        let k0 = crate::kernel::floor_f32((depth - r.t0) / k.step - j) - 1.0;
                        if k0 > 0.0 {
                            k_start = (k0 as u32).min(r.k_end);
                            skipped_projection += k_start as u64;
                        }
                    }
                }
                // A ray never traced composites nothing: only a projection's pixel needs it (it entered).
                if ended && k.proj.is_none() {
                    sc.slot.push(NO_RAY);
                    sc.live.push(NO_RAY);
                    continue;
                }
                unfinished += !ended as usize;
                // Tiles hold at most 128² pixels (the request checks): indices stay below `NO_RAY`.
                debug_assert!(sc.rays.len() < NO_RAY as usize);
                let slot = sc.rays.len() as u16;
                sc.slot.push(slot);
                sc.live.push(if ended { NO_RAY } else { slot });
                sc.rays.push(Ray {
                    setup: r,
                    k: k_start,
                    acc: [0.0; 3],
                    t: 1.0,
                    proj: crate::project::ProjState::EMPTY,
                    px,
                    py: py as u32,
                    ended,
                    opaque: false,
                });
            }
            px0 += n;
        }
    }
    // (The padding: a vector load at the last pixel stays in bounds.)
    sc.live.resize(sc.slot.len() + S::LANES, NO_RAY);
    // The step every ray of the tile takes, when they share one (a parallel projection): the march's lanes then
    // keep it rather than take each ray's.
    let uniform = sc
        .rays
        .first()
        .map(|r| r.setup.d_fix)
        .filter(|d| sc.rays.iter().all(|r| r.setup.d_fix == *d));
    let c = &mut sc.counters;
    c.rays += sc.slot.len() as u64;
    c.rays_traced += unfinished as u64;
    c.skipped_projection += skipped_projection;
    let mut tile_bricks = std::mem::take(&mut sc.tile_bricks);
    tile_bricks.clear();
    tile_bricks.extend(plan.bricks.iter().filter(|(_, r)| r.overlaps(&rect)));
    for (bi, &(b, brect)) in tile_bricks.iter().enumerate() {
        if unfinished == 0 {
            break;
        }
        // The next pass of this tile with voxels that may be visible, prefetched during this one.
        let ahead = tile_bricks[bi + 1..]
            .iter()
            .take(AHEAD_PASSES)
            .map(|&(nb, _)| {
                let nb = nb as usize;
                ahead::Ahead::new(k.bricks.brick_origin(nb), &plan.class.brick_nodes(nb))
            })
            .find(ahead::Ahead::pending)
            .unwrap_or_else(ahead::Ahead::none);
        let b = b as usize;
        let bc = k.bricks.volume().brick_coords(b);
        let window = k.bricks.window(b).expect("windows fit (checked per frame)");
        let nodes = plan.class.brick_nodes(b);
        let words = march::node_words(&nodes);
        let cic = CicView::new(
            if ctx.skip == SKIP_ALL {
                plan.cic.brick_bits(b)
            } else {
                None
            },
            sc.snapshot.take().unwrap_or_else(|| Box::new([0; 1024])),
        );
        // Projections that skip by value: the brick's level-2 node values (margins included).
        let node_values = match (k.proj, k.stats) {
            (Some(p), Some(stats)) if p.skips_nodes() && ctx.skip >= SKIP_OCTREE => {
                let mut t = sc.node_values.take().unwrap_or_else(|| Box::new([0; 512]));
                for (n, e) in t.iter_mut().enumerate() {
                    *e = p.node_entry(stats.node_range(b, 2, n), nodes.node_visible(n));
                }
                Some(t)
            }
            _ => None,
        };
        let mut bp = BrickPass {
            base: bc.map(|v| (v * BRICK) as i32),
            tables: sample::window_tables(&window, k.bricks.storage().len()),
            window,
            words,
            cic,
            node_values,
            open: march::open_neighbours(k, plan.class, ctx.skip, bc, plan.brick_counts),
            ahead,
        };
        sc.cache.begin_brick();
        if ctx.gc == GC_CELL {
            sc.memo.clear(sc.rays.len());
        }
        sc.counters.bricks_visited += 1;
        // The unfinished rays of the brick's pixels, row by row (the tile's rays are stored so), a vector of
        // pixels at a time: no branch on which rays are finished (hard to predict).
        let (x0, x1) = (brect.x0.max(rect.x0), brect.x1.min(rect.x1));
        let (y0, y1) = (brect.y0.max(rect.y0), brect.y1.min(rect.y1));
        let row_len = (x1 - x0 + 1) as usize;
        sc.queue.clear();
        sc.queue
            .resize(row_len * (y1 - y0 + 1) as usize + S::LANES, 0);
        let tw = (rect.x1 - rect.x0 + 1) as usize;
        let no_ray = s.i_splat(NO_RAY as i32);
        let mut n = 0;
        for py in y0..=y1 {
            let row = (py - rect.y0) as usize * tw + (x0 - rect.x0) as usize;
            let mut i = 0;
            while i < row_len {
                let m = S::LANES.min(row_len - i);
                let ids = s.load_u16(&sc.live, row + i);
                let keep = s.m_first(m) & !s.i_eq(ids, no_ray);
                s.i_store(s.i_compress(keep, ids), &mut sc.queue[n..]);
                n += s.m_bits(keep).count_ones() as usize;
                i += m;
            }
        }
        debug_assert!((y0..=y1).all(|py| (x0..=x1).all(|px| {
            let pixel = (py - rect.y0) as usize * tw + (px - rect.x0) as usize;
            let (id, live) = (sc.slot[pixel], sc.live[pixel]);
            sc.rays.get(id as usize).is_none_or(|r| {
                (r.px, r.py) == (px as u32, py as u32) && r.finished() == (live == NO_RAY)
            }) && (live == NO_RAY || live == id)
        })));
        sc.queue.truncate(n);
        sc.lanes.begin(uniform);
        loop {
            let (class, buf, cc) = (plan.class, &mut sc.samples, &mut sc.counters);
            let (rays, queue, st) = (&mut sc.rays[..], &sc.queue[..], &mut sc.lanes);
            let t0 = crate::simd::cycles();
            macro_rules! march {
                ($skip:expr) => {
                    s.outline(march::MarchJob::<{ $skip }> {
                        k,
                        class,
                        rays,
                        queue,
                        st,
                        bp: &mut bp,
                        out: buf,
                        c: cc,
                    })
                };
            }
            let outcome = match ctx.skip {
                SKIP_NONE => march!(SKIP_NONE),
                SKIP_BRICKS => march!(SKIP_BRICKS),
                SKIP_OCTREE => march!(SKIP_OCTREE),
                _ => march!(SKIP_ALL),
            };
            cc.stage_cycles[0] += crate::simd::cycles() - t0;
            if outcome == Marched::Done {
                break;
            }
            chunk(s, ctx, &mut bp, sc);
        }
        chunk(s, ctx, &mut bp, sc);
        if let Some(t) = bp.node_values.take() {
            sc.node_values = Some(t);
        }
        let (marked, snapshot) = bp.cic.finish();
        sc.counters.cic_marked += marked;
        sc.snapshot = Some(snapshot);
        // Only the rays of a pass's queue can finish during it.
        for &i in &sc.queue {
            let r = &sc.rays[i as usize];
            if r.finished() {
                sc.live[(r.py as i32 - rect.y0) as usize * tw + (r.px as i32 - rect.x0) as usize] =
                    NO_RAY;
                unfinished -= 1;
            }
        }
    }
    sc.tile_bricks = tile_bricks;
}

/// Passes looked ahead for the next one with voxels to prefetch ([`ahead`]).
const AHEAD_PASSES: usize = 4;

/// [`Scratch::slot`] of a pixel without a ray.
const NO_RAY: u16 = u16::MAX;

/// Stages 2–4 on the chunk's samples, which it then empties.
#[inline(always)]
fn chunk<S: Simd>(s: S, ctx: &Ctx, bp: &mut BrickPass, sc: &mut Scratch) -> bool {
    let k = ctx.k;
    let (buf, c) = (&mut sc.samples, &mut sc.counters);
    if buf.len == 0 {
        return false;
    }
    c.chunks += 1;
    let t0 = crate::simd::cycles();
    match ctx.skip {
        SKIP_ALL => s.outline(classify::ClassifyJob::<SKIP_ALL> {
            k,
            table: ctx.plan.visibility,
            bp,
            buf,
            c,
        }),
        _ => s.outline(classify::ClassifyJob::<SKIP_NONE> {
            k,
            table: ctx.plan.visibility,
            bp,
            buf,
            c,
        }),
    }
    let t1 = crate::simd::cycles();
    let (cache, memo) = (&mut sc.cache, &mut sc.memo);
    // Projections need the value alone; an isosurface shades its one hit per ray itself.
    match ctx.gc {
        _ if k.proj.is_some() || k.iso.is_some() => {}
        GC_NONE => s.outline(shade::ShadeJob::<GC_NONE> {
            k,
            bp,
            buf,
            cache,
            memo,
            c,
        }),
        GC_CELL => s.outline(shade::ShadeJob::<GC_CELL> {
            k,
            bp,
            buf,
            cache,
            memo,
            c,
        }),
        _ => s.outline(shade::ShadeJob::<GC_BRICK> {
            k,
            bp,
            buf,
            cache,
            memo,
            c,
        }),
    }
    let t2 = crate::simd::cycles();
    let opaque = integrate::integrate(k, buf, &mut sc.rays, bp.base, c);
    let t3 = crate::simd::cycles();
    c.stage_cycles[1] += t1 - t0;
    c.stage_cycles[2] += t2 - t1;
    c.stage_cycles[3] += t3 - t2;
    buf.len = 0;
    opaque
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tiles are ordered by the brick pixels over them, most first and ties in tile order, and every tile is
    /// in the order once.
    #[test]
    fn tiles_costliest_first() {
        let r = |x0, x1, y0, y1| Rect { x0, x1, y0, y1 };
        // A 3 × 2 grid of 10-pixel tiles (the last column 5 pixels wide: a 25 × 20 image).
        let bricks = [
            // 10 × 10 over tile 4 (x 10..19, y 10..19) alone.
            (0, r(10, 19, 10, 19)),
            // Across tiles 0 and 1: 6 × 3 in each.
            (1, r(4, 15, 2, 4)),
            // Empty: counts nothing.
            (2, r(5, 4, 0, 9)),
            // Tile 5 (x 20..24): 5 × 1 in it, 1 × 1 in tile 4.
            (3, r(19, 24, 19, 19)),
        ];
        let order = costliest_first(&bricks, 10, 3, 2);
        assert_eq!(order, vec![4, 0, 1, 5, 2, 3]);
    }
}
