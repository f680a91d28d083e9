//! Stage 1 of a brick pass: which samples of a ray in one brick may be visible.
//!
//! A ray's samples are tested in batches of consecutive samples (one per lane): in the brick, in a level-2
//! octree node that may be visible, in a cell the CIC does not know to be invisible (a register lookup and one
//! gather). The samples that pass are appended to the pass's [`Samples`], compacted, with their cell and
//! trilinear weights; nothing here waits on what a gather returns, so batches follow each other without
//! stalls. Large transparent regions (bricks, level-0 and level-1 nodes; every node with a single lane) are
//! left by jumps: the sample nearest to where the ray leaves the box, then exact positions.

use super::sample;
use super::BrickPass;
use crate::kernel::{cell_of, Kernel, RaySetup};
use crate::simd::Simd;
use crate::Counters;
use brickcast_accel::BrickNodes;
use brickcast_volume::{BRICK, BRICK_SHIFT};

/// [`march`]'s `SKIP` values: [`crate::Skip`] as a number, each mode adding to the one before.
pub(crate) const SKIP_NONE: u8 = 0;
pub(crate) const SKIP_BRICKS: u8 = 1;
pub(crate) const SKIP_OCTREE: u8 = 2;
pub(crate) const SKIP_ALL: u8 = 3;

/// Samples a chunk holds before stages 2–4 must run.
pub(crate) const CHUNK: usize = 8192;

/// A chunk of samples of a brick pass, as columns (one vector load per field and batch). Stage 1 fills the
/// ray, cell and weights; stage 2 keeps the visible ones (compacting in place) with their value and opacity;
/// stage 3 adds their colour; stage 4 composites them.
///
/// # Invariants
/// A ray's samples are in sample order, and samples a ray adds later come after them, so that stage 4
/// composites every ray in order. Every column has `CHUNK + MAX_LANES` slots: batches are stored as whole
/// vectors.
pub(crate) struct Samples {
    pub len: usize,
    /// The ray (its index in the tile).
    pub ray: Vec<i32>,
    /// Brick-local cell: `x | y << 8 | z << 16`.
    pub cell: Vec<i32>,
    /// Trilinear weights.
    pub fx: Vec<f32>,
    pub fy: Vec<f32>,
    pub fz: Vec<f32>,
    /// Post-classification: the interpolated value (clamped to the cell's range); pre: the opacity.
    pub val: Vec<f32>,
    /// Opacity (corrected for the step).
    pub alpha: Vec<f32>,
    /// Shaded colour.
    pub r: Vec<f32>,
    pub g: Vec<f32>,
    pub b: Vec<f32>,
}

impl Samples {
    pub fn new() -> Self {
        let n = CHUNK + crate::simd::MAX_LANES;
        Self {
            len: 0,
            ray: vec![0; n],
            cell: vec![0; n],
            fx: vec![0.0; n],
            fy: vec![0.0; n],
            fz: vec![0.0; n],
            val: vec![0.0; n],
            alpha: vec![0.0; n],
            r: vec![0.0; n],
            g: vec![0.0; n],
            b: vec![0.0; n],
        }
    }
}

/// A ray in flight.
#[derive(Clone, Copy)]
pub(crate) struct Ray {
    pub setup: RaySetup,
    /// Next sample.
    pub k: u32,
    /// Accumulated premultiplied colour.
    pub acc: [f32; 3],
    /// Transmittance (1 − opacity).
    pub t: f32,
    pub px: u32,
    pub py: u32,
    /// No samples left to march.
    pub ended: bool,
    /// Opaque enough to stop (early ray termination).
    pub opaque: bool,
}

impl Ray {
    /// True when nothing more is to be done for the ray.
    #[inline(always)]
    pub fn finished(&self) -> bool {
        self.ended || self.opaque
    }
}

/// How [`march`] stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Marched {
    /// The ray left the brick.
    Left,
    /// The ray has no samples left.
    Ended,
    /// The chunk is full: run stages 2–4, then march again.
    Full,
}

/// Largest sample count for which [`exit_k`] rounds with [`ROUND_MAGIC`] (`2^22`: the trick is exact below it).
const ROUND_LIMIT: u32 = 1 << 22;
/// `1.5 · 2^23`: adding it to an `f32` of magnitude below `2^22` leaves the value rounded to the nearest integer
/// in the low mantissa bits (the float→int conversion without the saturation tests of `as`).
const ROUND_MAGIC: f32 = 12_582_912.0;

/// The integer nearest to `x` (ties to even), clamped to `lo ..= hi`; `x` is not NaN.
#[inline(always)]
pub(crate) fn nearest_index(x: f32, lo: u32, hi: u32) -> u32 {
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

/// Where a jump out of the aligned box of edge `2^shift` cells that holds cell `c` lands: the sample index
/// nearest to where the ray leaves the box, clamped to `lo ..= k_end`. Every sample before the returned one
/// lies at least half a step inside the box (a margin far larger than the rounding of positions), so it may
/// be skipped untested; the returned one may lie on either side of the face and is tested by the caller.
#[inline(always)]
fn exit_k(r: &RaySetup, c: [i32; 3], shift: u32, lo: u32) -> u32 {
    // Per axis, the lattice index of the box's far face along the ray: the face above the box when
    // travelling up the axis, the one below otherwise.
    let at = |i: usize| (((c[i] >> shift) + r.far[i]) << shift) as f32 * r.exit_a[i] - r.exit_b[i];
    // Plain comparisons: the distances are never NaN, so `f32::min`'s NaN handling is not needed.
    let min = |a: f32, b: f32| if b < a { b } else { a };
    nearest_index(min(min(at(0), at(1)), at(2)), lo, r.k_end)
}

/// Moves the ray past the aligned box of `2^shift` cells holding `cell` (at least one sample on); returns the
/// number of samples skipped.
///
/// Samples before [`exit_k`] lie half a step inside the box. The next one or two are located exactly as a
/// sample locates itself and skipped too while their cell is in the box, so that the sample the ray stops at
/// is the first outside. A single cell holds at most a few samples at steps of half a voxel or more: there the
/// samples after the current one are simply located one by one (exact, and cheaper than intersecting the box).
#[inline(always)]
pub(crate) fn jump(k: &Kernel, r: &RaySetup, at: &mut u32, cell: [i32; 3], shift: u32) -> u64 {
    let (mut next, tries) = if shift == 0 && k.step >= 0.5 {
        // At most ⌈√3 / step⌉ + 1 samples lie in a cell.
        (*at + 1, 5)
    } else {
        (exit_k(r, cell, shift, *at + 1), 2)
    };
    for _ in 0..tries {
        if next >= r.k_end {
            break;
        }
        let c = cell_of(k.position(r, next));
        if ((c[0] ^ cell[0]) | (c[1] ^ cell[1]) | (c[2] ^ cell[2])) >> shift != 0 {
            break;
        }
        next += 1;
    }
    let skipped = (next - *at) as u64;
    *at = next;
    skipped
}

/// `NODE_SPREAD[l]`: the three bits of `l >> 2` (a brick-local coordinate's level-0, -1 and -2 node bits)
/// spread to bit positions 6, 3 and 0, so that a level-2 node index is the three axes' values interleaved.
pub(crate) const NODE_SPREAD: [usize; 32] = {
    let mut t = [0usize; 32];
    let mut l = 0;
    while l < 32 {
        let b = l >> 2;
        t[l] = (b & 1) | ((b >> 1) & 1) << 3 | ((b >> 2) & 1) << 6;
        l += 1;
    }
    t
};

/// [`NODE_SPREAD`] by `l >> 2`, as a register table.
const SPREAD8: [i32; 16] = {
    let mut t = [0i32; 16];
    let mut b = 0;
    while b < 8 {
        t[b] = NODE_SPREAD[b << 2] as i32;
        b += 1;
    }
    t
};

/// Edge (as a power of two, in cells) of the largest transparent octree node holding brick-local cell `l`, or
/// `None` when its level-2 node may be visible. The level-2 bit decides (the classification clears the bits
/// under transparent ancestors); the ancestors only size the jump.
#[inline(always)]
pub(crate) fn transparent_node(nodes: &BrickNodes, l: [usize; 3]) -> Option<u32> {
    let i2 = NODE_SPREAD[l[0] & 31] | NODE_SPREAD[l[1] & 31] << 1 | NODE_SPREAD[l[2] & 31] << 2;
    if nodes.node_visible(i2) {
        return None;
    }
    if nodes.level0_transparent(i2 >> 6) {
        return Some(4);
    }
    if nodes.level1_transparent(i2 >> 3) {
        return Some(3);
    }
    Some(2)
}

/// The level-2 bits of a brick as sixteen 32-bit words (node `n` is bit `n & 31` of word `n >> 5`).
pub(crate) fn node_words(nodes: &BrickNodes) -> [i32; 16] {
    std::array::from_fn(|w| (nodes.l2[w >> 1] >> (32 * (w & 1))) as u32 as i32)
}

/// Lanes whose cell (brick-local `l`) lies in a level-2 node that may be visible.
#[inline(always)]
fn node_visible<S: Simd>(s: S, words: &[i32; 16], l: &[S::I; 3]) -> S::M {
    let sx = s.table16(&SPREAD8, s.i_shr::<2>(l[0]));
    let sy = s.table16(&SPREAD8, s.i_shr::<2>(l[1]));
    let sz = s.table16(&SPREAD8, s.i_shr::<2>(l[2]));
    let node = sx | s.i_shl::<1>(sy) | s.i_shl::<2>(sz);
    let word = s.table16(words, s.i_shr::<5>(node));
    let bit = s.i_shrv(word, node & s.i_splat(31)) & s.i_splat(1);
    s.i_eq(bit, s.i_splat(1))
}

/// Lanes whose cell's CIC bit is set in the brick's snapshot `bits` (1024 words, cell `x + 32y + 1024z` is bit
/// `x` of word `y + 32z`).
#[inline(always)]
fn cic_marked<S: Simd>(s: S, bits: &[u32], l: &[S::I; 3], m: S::M) -> S::M {
    let word = s.gather_u32(bits, l[1] + s.i_shl::<5>(l[2]), m);
    let bit = s.i_shrv(word, l[0]) & s.i_splat(1);
    s.i_eq(bit, s.i_splat(1)) & m
}

/// Marches `ray` through the brick of `bp` until it leaves it, ends, or the chunk fills up; appends the samples
/// that may be visible to `out`.
///
/// `SKIP` is the skipping mode (`SKIP_*`), a constant so that each mode compiles to a loop holding only its own
/// tests.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn march<S: Simd, const SKIP: u8>(
    s: S,
    k: &Kernel,
    class: &brickcast_accel::Classification,
    ray: &mut Ray,
    ray_id: u32,
    bp: &mut BrickPass,
    out: &mut Samples,
    c: &mut Counters,
) -> Marched {
    let r = ray.setup;
    let steps = bp.steps.get(s, r.d_fix);
    let base = bp.base;
    let base_v = [s.i_splat(base[0]), s.i_splat(base[1]), s.i_splat(base[2])];
    let brick = s.i_splat(BRICK as i32);
    let id = s.i_splat(ray_id as i32);
    let mut at = ray.k;
    let outcome = loop {
        if at >= r.k_end {
            ray.ended = true;
            break Marched::Ended;
        }
        if out.len + S::LANES > CHUNK {
            break Marched::Full;
        }
        let p = k.position(&r, at);
        let valid = s.m_first(S::LANES.min((r.k_end - at) as usize));
        let pos = sample::positions(s, p, &steps);
        let l = [
            pos.cell[0] - base_v[0],
            pos.cell[1] - base_v[1],
            pos.cell[2] - base_v[2],
        ];
        let inb = s.i_lt_u(l[0], brick) & s.i_lt_u(l[1], brick) & s.i_lt_u(l[2], brick) & valid;
        let inb_bits = s.m_bits(inb);
        if inb_bits & 1 == 0 {
            // The next sample lies in another brick: jump through it when it is transparent, else the ray waits
            // for that brick's turn.
            let cell0 = cell_of(p);
            if SKIP >= SKIP_BRICKS && !class.brick_visible(k.bricks.brick_of(cell0)) {
                c.skipped_brick += jump(k, &r, &mut at, cell0, BRICK_SHIFT as u32);
                c.jumps[0] += 1;
                continue;
            }
            break Marched::Left;
        }
        c.iterations += 1;
        // The brick is convex and the samples lie on a line: the lanes in it are the first `n_in`.
        let n_in = inb_bits.trailing_ones();
        debug_assert!(inb_bits == (1u32 << n_in) - 1, "{inb_bits:b}");
        let mut act = inb;
        if SKIP >= SKIP_OCTREE {
            act = act & node_visible(s, &bp.words, &l);
            if s.m_bits(act) == 0 {
                // Nothing visible in the batch: a large transparent node is left by one jump (every one when
                // there is a single lane), a small one by the next batch.
                let cell0 = cell_of(p);
                let lu = [0, 1, 2].map(|i| (cell0[i] - base[i]) as usize);
                if let Some(shift) = transparent_node(&bp.nodes, lu) {
                    if S::LANES == 1 || shift >= 3 {
                        c.skipped_octree += jump(k, &r, &mut at, cell0, shift);
                        c.jumps[1] += 1;
                        continue;
                    }
                }
            }
            c.skipped_octree += (inb_bits & !s.m_bits(act)).count_ones() as u64;
        }
        if SKIP == SKIP_ALL {
            if let Some(bits) = bp.cic_snapshot() {
                let marked = cic_marked(s, bits, &l, act);
                act = act & !marked;
                c.skipped_cic += s.m_bits(marked).count_ones() as u64;
            }
        }
        let act_bits = s.m_bits(act);
        if act_bits != 0 {
            let f = sample::weights(s, &pos.frac);
            let n = out.len;
            let packed = l[0] | s.i_shl::<8>(l[1]) | s.i_shl::<16>(l[2]);
            s.i_store(id, &mut out.ray[n..]);
            s.i_store(s.i_compress(act, packed), &mut out.cell[n..]);
            s.f_store(s.f_compress(act, f[0]), &mut out.fx[n..]);
            s.f_store(s.f_compress(act, f[1]), &mut out.fy[n..]);
            s.f_store(s.f_compress(act, f[2]), &mut out.fz[n..]);
            out.len += act_bits.count_ones() as usize;
        }
        at += n_in;
    };
    ray.k = at;
    outcome
}

/// The CIC of one brick for one pass: a snapshot of its bits (taken at the first test; bits other threads set
/// later are simply not seen) that new marks go into, written back to the shared bits, one atomic OR per
/// changed word, when the pass ends.
pub(crate) struct CicView<'a> {
    pub shared: Option<&'a [std::sync::atomic::AtomicU32]>,
    pub snapshot: Box<[u32; 1024]>,
    /// Words of `snapshot` with new marks, one bit each.
    dirty: [u32; 32],
    pub loaded: bool,
}

impl<'a> CicView<'a> {
    /// A pass over the brick whose shared bits are `shared`, with `snapshot` as room for its copy.
    pub fn new(
        shared: Option<&'a [std::sync::atomic::AtomicU32]>,
        snapshot: Box<[u32; 1024]>,
    ) -> Self {
        Self {
            shared,
            snapshot,
            dirty: [0; 32],
            loaded: false,
        }
    }
    /// The snapshot, taken now if it was not yet; `None` when the brick has no CIC.
    #[inline(always)]
    pub fn bits(&mut self) -> Option<&[u32]> {
        let shared = self.shared?;
        if !self.loaded {
            for (d, w) in self.snapshot.iter_mut().zip(shared) {
                *d = w.load(std::sync::atomic::Ordering::Relaxed);
            }
            self.loaded = true;
        }
        Some(&self.snapshot[..])
    }
    /// Marks cell `cell` (brick-local linear index) invisible in the snapshot (taken before, by [`Self::bits`]).
    #[inline(always)]
    pub fn mark(&mut self, cell: usize) {
        debug_assert!(self.loaded);
        let w = cell >> 5;
        self.snapshot[w] |= 1 << (cell & 31);
        self.dirty[w >> 5] |= 1 << (w & 31);
    }
    /// Ends the pass: writes the new marks to the shared bits; returns how many bits were newly set there, and
    /// the snapshot's room for the next pass.
    pub fn finish(mut self) -> (u64, Box<[u32; 1024]>) {
        (self.write_back(), self.snapshot)
    }

    fn write_back(&mut self) -> u64 {
        let Some(shared) = self.shared else {
            return 0;
        };
        let mut set = 0u64;
        for (i, d) in self.dirty.iter_mut().enumerate() {
            let mut bits = std::mem::take(d);
            while bits != 0 {
                let w = i * 32 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let old =
                    shared[w].fetch_or(self.snapshot[w], std::sync::atomic::Ordering::Relaxed);
                set += (self.snapshot[w] & !old).count_ones() as u64;
            }
        }
        set
    }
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
                    assert_eq!(want, brickcast_accel::node_index([x, y, z]));
                }
            }
        }
    }
}
