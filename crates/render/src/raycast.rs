//! The accelerated ray caster: image tiles in parallel; within a tile, bricks in front-to-back order, all live
//! rays advanced through a brick before the next (image-order rays, object-order processing).

use crate::camera::RayFrame;
use crate::kernel::{
    cell_of, corner_range, jitter, trilerp4, trilerp4_with, weights_of, Grad, Kernel, RaySetup,
};
use crate::simd::F4;
use crate::{Counters, GradientCache, RenderOptions, Skip};
use brickcast_accel::projection::{Rect, ZBuffer};
use brickcast_accel::{BrickNodes, Cic, Classification};
use brickcast_volume::{BRICK, BRICK_SHIFT};
use rayon::prelude::*;

/// Grid points of the per-brick gradient cache per axis: a brick's cells touch 33 grid points.
const CACHE_EDGE: usize = BRICK + 1;

/// What pre-rendering decided for one frame.
pub(crate) struct FramePlan<'a> {
    /// Bricks to process, front to back, with the pixels their rays may cover.
    pub bricks: Vec<(u32, Rect)>,
    /// First possibly-visible depth per pixel (octree projection), if on.
    pub zbuf: Option<ZBuffer>,
    pub class: &'a Classification,
    pub cic: &'a Cic,
    pub brick_counts: [usize; 3],
}

/// The per-brick gradient cache (paper §4.1): gradients at the brick's 33³ grid points, computed on first use.
/// A generation counter marks valid entries, so moving to the next brick clears nothing.
struct BrickGradientCache {
    /// Gradient per grid point (x fastest).
    grads: Vec<Grad>,
    /// The generation that computed `grads[i]`.
    gens: Vec<u32>,
    generation: u32,
    base: [i32; 3],
}

/// Offsets of a cell's eight corners in the cache (corner `i` at `(i & 1, i >> 1 & 1, i >> 2 & 1)`).
const CORNER_OFFSETS: [usize; 8] = {
    let e = CACHE_EDGE;
    [0, 1, e, e + 1, e * e, e * e + 1, e * e + e, e * e + e + 1]
};

impl BrickGradientCache {
    fn new() -> Self {
        let n = CACHE_EDGE * CACHE_EDGE * CACHE_EDGE;
        Self {
            grads: vec![[0.0; 4]; n],
            gens: vec![0; n],
            generation: 0,
            base: [0; 3],
        }
    }
    fn begin_brick(&mut self, base: [i32; 3]) {
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.gens.iter_mut().for_each(|g| *g = 0);
            self.generation = 1;
        }
        self.base = base;
    }
}

/// A ray in flight.
#[derive(Clone, Copy)]
struct Ray {
    setup: RaySetup,
    k: u32,
    acc: [f32; 4],
    px: u32,
    py: u32,
    done: bool,
    /// Gradients at the corners of `last_cell` (exact values, so valid across bricks).
    g8: [Grad; 8],
    last_cell: [i32; 3],
}

/// Per-thread scratch, reused across tiles.
struct Scratch {
    rays: Vec<Ray>,
    live: Vec<u32>,
    cache: BrickGradientCache,
    counters: Counters,
}

pub(crate) fn render(
    k: &Kernel,
    frame: &RayFrame,
    plan: &FramePlan,
    opts: &RenderOptions,
    counters: &mut Counters,
) -> Vec<[f32; 4]> {
    let tile = opts.tile.max(1);
    let (w, h) = (frame.width, frame.height);
    let tiles_x = w.div_ceil(tile);
    let tiles: Vec<usize> = (0..tiles_x * h.div_ceil(tile)).collect();
    let tile_fn = tile_renderer(opts);
    let results: Vec<(usize, Vec<[f32; 4]>, Counters)> = tiles
        .par_iter()
        .map_init(
            || Scratch {
                rays: Vec::with_capacity(tile * tile),
                live: Vec::with_capacity(tile * tile),
                cache: BrickGradientCache::new(),
                counters: Counters::default(),
            },
            |s, &t| {
                let rect = Rect {
                    x0: ((t % tiles_x) * tile) as i32,
                    y0: ((t / tiles_x) * tile) as i32,
                    x1: (((t % tiles_x) + 1) * tile).min(w) as i32 - 1,
                    y1: (((t / tiles_x) + 1) * tile).min(h) as i32 - 1,
                };
                let px = tile_fn(k, frame, plan, opts, s, rect);
                (t, px, std::mem::take(&mut s.counters))
            },
        )
        .collect();
    let mut out = vec![[0.0f32; 4]; w * h];
    for (t, px, c) in results {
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

fn render_tile<const SKIP: u8, const GC: u8>(
    k: &Kernel,
    frame: &RayFrame,
    plan: &FramePlan,
    opts: &RenderOptions,
    s: &mut Scratch,
    rect: Rect,
) -> Vec<[f32; 4]> {
    s.rays.clear();
    s.live.clear();
    let c = &mut s.counters;
    for py in rect.y0..=rect.y1 {
        for px in rect.x0..=rect.x1 {
            c.rays += 1;
            let j = opts
                .jitter
                .map(|sd| jitter(px as usize, py as usize, sd))
                .unwrap_or(0.0);
            let mut ray = Ray {
                setup: RaySetup {
                    t0: 0.0,
                    k_end: 0,
                    p0: [0; 3],
                    exit_b: [0.0; 3],
                },
                k: 0,
                acc: [0.0; 4],
                px: px as u32,
                py: py as u32,
                done: true,
                g8: [[0.0; 4]; 8],
                last_cell: [i32::MIN; 3],
            };
            if let Some(r) = k.setup(frame.ray_origin(px as usize, py as usize), j) {
                ray.setup = r;
                ray.done = false;
                if let Some(z) = &plan.zbuf {
                    let depth = z.depth[py as usize * z.width + px as usize];
                    if depth == f32::INFINITY {
                        // No visible node projects onto this pixel: the ray is never traced.
                        c.skipped_projection += r.k_end as u64;
                        ray.done = true;
                    } else {
                        // Start one sample before the first depth (margin for rounding).
                        let k0 = ((depth - r.t0) / k.step - j).floor() - 1.0;
                        if k0 > 0.0 {
                            ray.k = (k0 as u32).min(r.k_end);
                            c.skipped_projection += ray.k as u64;
                        }
                    }
                }
                if !ray.done {
                    c.rays_traced += 1;
                }
            }
            if !ray.done {
                s.live.push(s.rays.len() as u32);
            }
            s.rays.push(ray);
        }
    }
    for &(b, brect) in &plan.bricks {
        if s.live.is_empty() {
            break;
        }
        if !brect.overlaps(&rect) {
            continue;
        }
        let b = b as usize;
        let bc = [
            b % plan.brick_counts[0],
            (b / plan.brick_counts[0]) % plan.brick_counts[1],
            b / (plan.brick_counts[0] * plan.brick_counts[1]),
        ];
        let base = bc.map(|v| (v * BRICK) as i32);
        s.cache.begin_brick(base);
        s.counters.bricks_visited += 1;
        // Every live ray of the tile that may cross this brick, advanced until it leaves it.
        for li in 0..s.live.len() {
            let ray = &mut s.rays[s.live[li] as usize];
            if !brect.contains(ray.px as i32, ray.py as i32) {
                continue;
            }
            s.counters.march_calls += 1;
            march::<SKIP, GC>(k, plan, ray, b, base, &mut s.cache, &mut s.counters);
        }
        let rays = &s.rays;
        s.live.retain(|&i| !rays[i as usize].done);
    }
    s.rays.iter().map(|r| r.acc).collect()
}

/// `a == b` for cells, as one test (the array comparison branches per element).
#[inline(always)]
fn same_cell(a: [i32; 3], b: [i32; 3]) -> bool {
    ((a[0] ^ b[0]) | (a[1] ^ b[1]) | (a[2] ^ b[2])) == 0
}

#[inline]
fn brick_of(c: [i32; 3], counts: [usize; 3]) -> usize {
    let b = c.map(|v| (v as usize) >> BRICK_SHIFT);
    (b[2] * counts[1] + b[1]) * counts[0] + b[0]
}

/// Largest sample count for which [`exit_k`] rounds with [`ROUND_MAGIC`] (`2^22`: the trick is exact below it).
const ROUND_LIMIT: u32 = 1 << 22;
/// `1.5 · 2^23`: adding it to an `f32` of magnitude below `2^22` leaves the value rounded to the nearest integer
/// in the low mantissa bits (the float→int conversion without the saturation tests of `as`).
const ROUND_MAGIC: f32 = 12_582_912.0;

/// Where a jump out of the aligned box of edge `2^shift` cells that holds cell `c` lands: the sample index
/// nearest to where the ray leaves the box, clamped to `lo ..= k_end`. Every sample before the returned one
/// lies at least half a step inside the box (a margin far larger than the rounding of positions), so it may
/// be skipped untested; the returned one may lie on either side of the face and is tested by the caller.
#[inline(always)]
fn exit_k(k: &Kernel, r: &RaySetup, c: [i32; 3], shift: u32, lo: u32) -> u32 {
    // Per axis, the lattice index of the box's far face along the ray: the face above the box when
    // travelling up the axis, the one below otherwise.
    let at = |i: usize| (((c[i] >> shift) + k.far[i]) << shift) as f32 * k.exit_a[i] - r.exit_b[i];
    // Plain comparisons: the distances are never NaN, so `f32::min`'s NaN handling is not needed.
    let min = |a: f32, b: f32| if b < a { b } else { a };
    nearest_index(min(min(at(0), at(1)), at(2)), lo, r.k_end)
}

/// The integer nearest to `x` (ties to even), clamped to `lo ..= hi`; `x` is not NaN.
#[inline(always)]
fn nearest_index(x: f32, lo: u32, hi: u32) -> u32 {
    debug_assert!(lo <= hi && !x.is_nan());
    if hi < ROUND_LIMIT {
        // Clamped in f32 (exact: both bounds are below 2^22), then 0 ≤ x < 2^22: the nearest integer sits in
        // the mantissa's low bits.
        let x = if x < lo as f32 { lo as f32 } else { x };
        let x = if x > hi as f32 { hi as f32 } else { x };
        (x + ROUND_MAGIC).to_bits() - ROUND_MAGIC.to_bits()
    } else {
        // Bounds this large need not be exact in f32: clamp after rounding, in integers.
        (x.round_ties_even() as i64).clamp(lo as i64, hi as i64) as u32
    }
}

/// A sample's fixed-point position ([`Kernel::position`]): its cell is a shift away, and its weights are
/// derived only for a sample that is classified.
type Located = [i64; 3];

/// Moves the ray past the aligned box of `2^shift` cells holding `cell` (at least one sample on); returns the
/// number of samples skipped and, when known, where the new sample lies.
///
/// Samples before [`exit_k`] lie half a step inside the box. The next one or two are located exactly as a
/// sample locates itself and skipped too while their cell is in the box; the first found outside is returned, so
/// that the caller does not locate it again.
///
/// A single cell holds at most a few samples at steps of half a voxel or more: there the samples after the
/// current one are simply located one by one (exact, and cheaper than intersecting the box).
#[inline(always)]
fn jump(
    k: &Kernel,
    r: &RaySetup,
    at: &mut u32,
    cell: [i32; 3],
    shift: u32,
) -> (u64, Option<Located>) {
    let (mut next, tries) = if shift == 0 && k.step >= 0.5 {
        // At most ⌈√3 / step⌉ + 1 samples lie in a cell.
        (*at + 1, 5)
    } else {
        (exit_k(k, r, cell, shift, *at + 1), 2)
    };
    let mut found = None;
    for _ in 0..tries {
        if next >= r.k_end {
            break;
        }
        let loc = k.position(r, next);
        let c = cell_of(loc);
        if ((c[0] ^ cell[0]) | (c[1] ^ cell[1]) | (c[2] ^ cell[2])) >> shift != 0 {
            found = Some(loc);
            break;
        }
        next += 1;
    }
    let skipped = (next - *at) as u64;
    *at = next;
    (skipped, found)
}

/// Moves the ray out of the CIC-marked cell `cell` of the brick at `base` and on through every marked cell of
/// that brick that follows it; returns where the first sample not skipped lies, when known.
///
/// A marked cell is invisible whatever octree node holds it, so the cells walked here need no other test:
/// this is the loop of [`march`] reduced to the CIC bit (most invisible cells next to a visible one are
/// followed by more of them).
#[inline(always)]
fn cic_walk(
    k: &Kernel,
    r: &RaySetup,
    at: &mut u32,
    mut cell: [i32; 3],
    base: [i32; 3],
    bits: &[std::sync::atomic::AtomicU32],
    c: &mut Counters,
) -> Option<Located> {
    loop {
        let (n, found) = jump(k, r, at, cell, 0);
        c.skipped_cic += n;
        c.jumps[2] += 1;
        let loc = found?;
        let lc = cell_of(loc);
        let local = [0, 1, 2].map(|i| lc[i] - base[i]);
        if (local[0] | local[1] | local[2]) as u32 >= BRICK as u32 {
            return Some(loc);
        }
        let lu = local.map(|v| v as usize);
        if !Cic::bit(bits, (lu[2] * BRICK + lu[1]) * BRICK + lu[0]) {
            return Some(loc);
        }
        // The sample lies in another marked cell: skipped too, the walk goes on from it.
        cell = lc;
    }
}

/// Edge (as a power of two, in cells) of the largest transparent octree node holding brick-local cell `l`,
/// or `None` when its level-2 node may be visible; also returns the level-2 node's index. The level-2 bit
/// decides (the classification clears the bits under transparent ancestors); the ancestors only size the jump.
#[inline(always)]
fn transparent_node(nodes: &BrickNodes, l: [usize; 3]) -> (usize, Option<u32>) {
    // Level-2 index: the bits of l >> 2 interleaved (x, y, z) with level 0 on top, level 1, then level 2.
    let i2 = NODE_SPREAD[l[0] & 31] | NODE_SPREAD[l[1] & 31] << 1 | NODE_SPREAD[l[2] & 31] << 2;
    if nodes.node_visible(i2) {
        return (i2, None);
    }
    if nodes.level0_transparent(i2 >> 6) {
        return (i2, Some(4));
    }
    if nodes.level1_transparent(i2 >> 3) {
        return (i2, Some(3));
    }
    (i2, Some(2))
}

/// `NODE_SPREAD[l]`: the three bits of `l >> 2` (a brick-local coordinate's level-0, -1 and -2 node bits)
/// spread to bit positions 6, 3 and 0, so that a level-2 node index is the three axes' values interleaved.
const NODE_SPREAD: [usize; 32] = {
    let mut t = [0usize; 32];
    let mut l = 0;
    while l < 32 {
        let b = l >> 2;
        t[l] = (b & 1) | ((b >> 1) & 1) << 3 | ((b >> 2) & 1) << 6;
        l += 1;
    }
    t
};

/// [`march`]'s `SKIP` values: [`Skip`] as a number, each mode adding to the one before.
const SKIP_NONE: u8 = 0;
const SKIP_BRICKS: u8 = 1;
const SKIP_OCTREE: u8 = 2;
const SKIP_ALL: u8 = 3;
/// [`march`]'s `GC` values: [`GradientCache`] as a number.
const GC_NONE: u8 = 0;
const GC_CELL: u8 = 1;
const GC_BRICK: u8 = 2;

/// [`render_tile`] for the modes of `opts`.
type TileFn =
    fn(&Kernel, &RayFrame, &FramePlan, &RenderOptions, &mut Scratch, Rect) -> Vec<[f32; 4]>;

fn tile_renderer(opts: &RenderOptions) -> TileFn {
    macro_rules! pick {
        ($s:expr) => {
            match opts.gradient_cache {
                GradientCache::None => render_tile::<$s, GC_NONE> as TileFn,
                GradientCache::Cell => render_tile::<$s, GC_CELL>,
                GradientCache::Brick => render_tile::<$s, GC_BRICK>,
            }
        };
    }
    match opts.skip {
        Skip::None => pick!(SKIP_NONE),
        Skip::Bricks => pick!(SKIP_BRICKS),
        Skip::Octree => pick!(SKIP_OCTREE),
        Skip::All => pick!(SKIP_ALL),
    }
}

/// Advances `ray` through brick `b` until it leaves the brick, terminates or ends: samples taken, or skipped
/// by transparent bricks, octree nodes and CIC cells.
///
/// Per ray it remembers the last level-2 node found visible (not tested again while the ray stays in it) and
/// the last cell's corner values and range (samples in the same cell reuse them); both are exact, so every
/// sample taken computes what the reference renderer computes for it.
///
/// `SKIP` and `GC` are the skipping and gradient-cache modes as constants ([`tile_renderer`]), so that each
/// combination compiles to a loop holding only its own tests.
#[inline(always)]
fn march<const SKIP: u8, const GC: u8>(
    k: &Kernel,
    plan: &FramePlan,
    ray: &mut Ray,
    b: usize,
    base: [i32; 3],
    cache: &mut BrickGradientCache,
    c: &mut Counters,
) {
    let skip_bricks = SKIP >= SKIP_BRICKS;
    let skip_octree = SKIP >= SKIP_OCTREE;
    let cic_bits = if SKIP == SKIP_ALL {
        plan.cic.brick_bits(b)
    } else {
        None
    };
    let nodes = plan.class.brick_nodes(b);
    debug_assert_eq!(cache.base, base);
    let r = ray.setup;
    // The ray's sample index and colour as locals for the loop, written back when it leaves the brick.
    let mut at = ray.k;
    let mut acc = ray.acc;
    let mut vis_node = usize::MAX;
    let mut vcell = [i32::MIN; 3];
    let mut v = [0u16; 8];
    let mut vf = [0f32; 8];
    let mut range = (0u16, 0u16);
    // Brick-local coordinates of `vcell`.
    let mut lu = [0usize; 3];
    // Where sample `at` lies, when a jump already located it.
    let mut located: Option<Located> = None;
    let done = loop {
        c.iterations += 1;
        if at >= r.k_end {
            break true;
        }
        let pos = match located.take() {
            Some(p) => p,
            None => k.position(&r, at),
        };
        let cell = cell_of(pos);
        // A sample in the cell whose corners are loaded passed every test below already (an invisible cell
        // is left by a jump, and a ray does not come back to a cell): straight to classification.
        if !same_cell(cell, vcell) {
            let local = [cell[0] - base[0], cell[1] - base[1], cell[2] - base[2]];
            // Outside this brick when any local coordinate is outside 0..32.
            if (local[0] | local[1] | local[2]) as u32 >= BRICK as u32 {
                let cb = brick_of(cell, plan.brick_counts);
                if skip_bricks && !plan.class.brick_visible(cb) {
                    // The ray is in a transparent brick: jump to where it leaves it.
                    let (n, l) = jump(k, &r, &mut at, cell, BRICK_SHIFT as u32);
                    c.skipped_brick += n;
                    c.jumps[0] += 1;
                    located = l;
                    continue;
                }
                break false;
            }
            lu = local.map(|v| v as usize);
            if skip_octree {
                let (node, transparent) = transparent_node(&nodes, lu);
                if node != vis_node {
                    if let Some(shift) = transparent {
                        // Jump out of the largest transparent node holding the sample.
                        let (n, l) = jump(k, &r, &mut at, cell, shift);
                        c.skipped_octree += n;
                        c.jumps[1] += 1;
                        located = l;
                        continue;
                    }
                    vis_node = node;
                }
            }
            let cell_index = (lu[2] * BRICK + lu[1]) * BRICK + lu[0];
            if let Some(bits) = cic_bits {
                if Cic::bit(bits, cell_index) {
                    // Known-invisible cell: walk out of it, and on through the marked cells after it.
                    located = cic_walk(k, &r, &mut at, cell, base, bits, c);
                    continue;
                }
            }
            v = k.corners(cell);
            vf = v.map(|c| c as f32);
            range = corner_range(&v);
            vcell = cell;
            if k.lut.table.invisible(range.0, range.1) {
                if let Some(bits) = cic_bits {
                    Cic::set_bit(bits, cell_index);
                    c.cic_marked += 1;
                    located = cic_walk(k, &r, &mut at, cell, base, bits, c);
                    continue;
                }
            }
        }
        c.samples_taken += 1;
        let f = weights_of(pos);
        if let Some((a, rgb)) = k.classify_in_range(&v, &vf, range, f) {
            c.samples_visible += 1;
            let rgb = match &k.shade {
                Some(sp) => {
                    let g = match GC {
                        GC_NONE => {
                            for (i, g) in ray.g8.iter_mut().enumerate() {
                                *g = k.gradient(cell, i);
                            }
                            c.gradients_computed += 8;
                            trilerp4(&ray.g8, f)
                        }
                        GC_CELL => {
                            if !same_cell(cell, ray.last_cell) {
                                for (i, g) in ray.g8.iter_mut().enumerate() {
                                    *g = k.gradient(cell, i);
                                }
                                c.gradients_computed += 8;
                                ray.last_cell = cell;
                            } else {
                                c.gradients_cached += 8;
                            }
                            trilerp4(&ray.g8, f)
                        }
                        _ => {
                            let idx0 = (lu[2] * CACHE_EDGE + lu[1]) * CACHE_EDGE + lu[0];
                            // One bounds check for the cell's corners, then constant offsets.
                            let grads = &mut cache.grads[idx0..=idx0 + CORNER_OFFSETS[7]];
                            if same_cell(cell, ray.last_cell) {
                                // The corners were looked up for this cell in this brick pass already.
                                c.gradients_cached += 8;
                            } else {
                                ray.last_cell = cell;
                                let generation = cache.generation;
                                let gens = &mut cache.gens[idx0..=idx0 + CORNER_OFFSETS[7]];
                                // The corners not yet computed in this brick pass, as a bit mask: one
                                // branch for the cell instead of one per corner (hits and misses mix).
                                let mut missing = 0u32;
                                for (i, &o) in CORNER_OFFSETS.iter().enumerate() {
                                    missing |= ((gens[o] != generation) as u32) << i;
                                }
                                let computed = missing.count_ones() as u64;
                                while missing != 0 {
                                    let i = missing.trailing_zeros() as usize;
                                    missing &= missing - 1;
                                    let o = CORNER_OFFSETS[i];
                                    grads[o] = k.gradient(cell, i);
                                    gens[o] = generation;
                                }
                                c.gradients_computed += computed;
                                c.gradients_cached += 8 - computed;
                            }
                            // Interpolated straight from the cache.
                            let grads = &*grads;
                            trilerp4_with(|i| F4::load(&grads[CORNER_OFFSETS[i]]), f)
                        }
                    };
                    k.shade_gradient(sp, rgb, g)
                }
                None => rgb,
            };
            if k.composite(&mut acc, rgb, a) {
                break true;
            }
        }
        at += 1;
    };
    ray.k = at;
    ray.acc = acc;
    ray.done = done;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_index_rounds_and_clamps() {
        let mut rnd = brickcast_testing::uniform_rng(0x2545_f491_4f6c_dd1d);
        for hi in [0u32, 1, 7, 1000, ROUND_LIMIT - 1, ROUND_LIMIT, 50_000_000] {
            for _ in 0..20_000 {
                let lo = (rnd() * hi as f64) as u32;
                // Values around and outside the range, and exact halves (ties go to even).
                let x = match (rnd() * 4.0) as u32 {
                    0 => (rnd() * 3.0 - 1.0) as f32 * hi as f32,
                    1 => ((rnd() * hi as f64).floor() + 0.5) as f32,
                    2 => -1e30,
                    _ => (lo as f64 + rnd() * 4.0) as f32,
                };
                let want = (x as f64).round_ties_even().clamp(lo as f64, hi as f64) as u32;
                assert_eq!(nearest_index(x, lo, hi), want, "x {x} lo {lo} hi {hi}");
            }
        }
        assert_eq!(nearest_index(1e30, 3, 9), 9);
    }

    #[test]
    fn node_spread_matches_the_octree_index() {
        for x in 0..32usize {
            for y in 0..32usize {
                for z in 0..32usize {
                    let bit =
                        |s: usize| ((x >> s) & 1) | (((y >> s) & 1) << 1) | (((z >> s) & 1) << 2);
                    let want = (((bit(4) << 3) | bit(3)) << 3) | bit(2);
                    let got = NODE_SPREAD[x] | NODE_SPREAD[y] << 1 | NODE_SPREAD[z] << 2;
                    assert_eq!(got, want);
                }
            }
        }
    }
    use crate::gradient::{gradient_at, GradientFilter};
    use brickcast_volume::Addressing;

    #[test]
    fn brick_cache_returns_the_direct_gradients() {
        let v = brickcast_testing::volume_from_fn([70, 40, 36], |x, y, z| {
            (x * 13.0 + y * y * 0.7 + (z * 0.3).sin() * 300.0) % 4000.0
        });
        let addr = Addressing::new(v.bricks());
        let data = v.bricks().data();
        let mut cache = BrickGradientCache::new();
        for filter in [
            GradientFilter::Central,
            GradientFilter::Sobel,
            GradientFilter::Neumann,
        ] {
            for b in [[0usize, 0, 0], [1, 1, 1], [2, 0, 1]] {
                let base = b.map(|c| (c * BRICK) as i32);
                cache.begin_brick(base);
                // Fill in a scattered order, twice: the second pass must hit the cache and agree.
                for pass in 0..2 {
                    for i in (0..CACHE_EDGE * CACHE_EDGE * CACHE_EDGE).step_by(7) {
                        let l = [
                            i % CACHE_EDGE,
                            (i / CACHE_EDGE) % CACHE_EDGE,
                            i / (CACHE_EDGE * CACHE_EDGE),
                        ];
                        let p = [0, 1, 2].map(|a| base[a] + l[a] as i32);
                        let direct = gradient_at(data, &addr, filter, p[0], p[1], p[2]);
                        if cache.gens[i] != cache.generation {
                            assert_eq!(pass, 0, "entry lost between passes");
                            cache.grads[i] = [direct[0], direct[1], direct[2], 0.0];
                            cache.gens[i] = cache.generation;
                        }
                        assert_eq!(
                            cache.grads[i][..3]
                                .iter()
                                .map(|v| v.to_bits())
                                .collect::<Vec<_>>(),
                            direct.map(f32::to_bits)
                        );
                    }
                }
            }
        }
        // A new brick invalidates everything without clearing.
        let g = cache.generation;
        cache.begin_brick([0; 3]);
        assert!(cache.gens.iter().all(|&e| e != cache.generation) && cache.generation == g + 1);
    }
}
