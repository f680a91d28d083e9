//! Stage 1 of a brick pass: which samples of the rays crossing one brick may be visible.
//!
//! Each lane holds a ray ([`RayLanes`]): its sample index and exact fixed-point position, advanced one sample
//! per step. Per step every lane's sample is tested: in the brick, in a level-2 octree node that may be
//! visible (a register lookup in the brick's 512 node bits). The samples that pass are appended to the pass's
//! [`Samples`], compacted, with their ray, cell and trilinear weights; nothing reads memory but the lanes'
//! state and nothing branches on one ray, so steps follow each other without stalls. (The CIC's test, a
//! gather, is made on the appended samples by stage 2, whole vectors at a time: a third of the gathers it
//! took per step here.) A lane whose ray leaves the brick hands it back — jumped through any transparent
//! bricks that follow (the sample nearest to where it leaves the brick, then exact positions) — and takes the
//! next ray of the brick's queue.

use super::sample::FRACTION_UNIT;
use super::BrickPass;
use crate::kernel::{cell_of, Kernel, RaySetup};
use crate::simd::Simd;
use crate::Counters;
use brickcast_accel::BrickNodes;
use brickcast_volume::{BRICK, BRICK_SHIFT};

/// [`march_rays`]'s `SKIP` values: [`crate::Skip`] as a number, each mode adding to the one before.
pub(crate) const SKIP_NONE: u8 = 0;
pub(crate) const SKIP_BRICKS: u8 = 1;
pub(crate) const SKIP_OCTREE: u8 = 2;
pub(crate) const SKIP_ALL: u8 = 3;

/// Samples a chunk holds before stages 2–4 must run.
pub(crate) const CHUNK: usize = 8192;
/// Block slices (four cache lines each) of the next pass's brick asked for at each hand-over
/// ([`super::ahead`]). On the chest CT, Zen 5, at step 5: two left a third of classify's gain, six was no
/// better than four (2026-12-24).
const AHEAD_SLICES: u32 = 4;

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
    /// The sample's ray and brick-local cell: `ray << 15 | z << 10 | y << 5 | x` (read back by [`key_ray`] and
    /// [`key_cell`]).
    pub key: Column<i32>,
    /// Trilinear weights.
    pub fx: Column<f32>,
    pub fy: Column<f32>,
    pub fz: Column<f32>,
    /// Post-classification: the interpolated value (clamped to the cell's range); pre: the opacity.
    pub val: Column<f32>,
    /// Opacity (corrected for the step).
    pub alpha: Column<f32>,
    /// Shaded colour.
    pub r: Column<f32>,
    pub g: Column<f32>,
    pub b: Column<f32>,
}

/// Bits of a sample key holding the cell (5 per axis); the ray's index in the tile is above them.
pub(crate) const CELL_BITS: u32 = 15;

/// The ray of a sample key.
#[inline(always)]
pub(crate) fn key_ray(key: i32) -> usize {
    (key as u32 >> CELL_BITS) as usize
}

/// The cell of sample keys, as lanes of brick-local coordinates.
#[inline(always)]
pub(crate) fn key_cell<S: Simd>(s: S, key: S::I) -> [S::I; 3] {
    let m = s.i_splat(31);
    [key & m, s.i_shr::<5>(key) & m, s.i_shr::<10>(key) & m]
}

/// Slots of a chunk's column: a chunk and a vector more.
pub(crate) const COLUMN: usize = CHUNK + crate::simd::MAX_LANES;

/// One field of a chunk. A fixed size, so that indexing with a position below [`CHUNK`] needs no check at run
/// time, and its own allocation, so that stores into it cannot change another column's address (which the
/// compiler would otherwise reload after every store).
pub(crate) type Column<T> = Box<[T; COLUMN]>;

fn column<T: Copy + Default>() -> Column<T> {
    vec![T::default(); COLUMN]
        .into_boxed_slice()
        .try_into()
        .unwrap_or_else(|_| unreachable!("the vector has COLUMN elements"))
}

impl Samples {
    pub fn new() -> Self {
        Self {
            len: 0,
            key: column(),
            fx: column(),
            fy: column(),
            fz: column(),
            val: column(),
            alpha: column(),
            r: column(),
            g: column(),
            b: column(),
        }
    }
}

/// A ray in flight.
///
/// In declaration order and 16-byte aligned, so that what compositing reads and writes per sample, `acc` and
/// `t`, are 16 bytes that never straddle two cache lines (such an access costs more, and a later load of it
/// may not be forwarded from the store). The alignment adds no padding: the fields take 144 bytes.
#[derive(Clone, Copy)]
#[repr(C, align(16))]
pub(crate) struct Ray {
    /// Accumulated premultiplied colour.
    pub acc: [f32; 3],
    /// Transmittance (1 − opacity).
    pub t: f32,
    /// Opaque enough to stop (early ray termination).
    pub opaque: bool,
    /// No samples left to march.
    pub ended: bool,
    /// Next sample.
    pub k: u32,
    pub px: u32,
    pub py: u32,
    /// The intensity projection so far (projection frames).
    pub proj: crate::project::ProjState,
    pub setup: RaySetup,
}

const _: () = assert!(std::mem::size_of::<Ray>() == 144, "Ray's alignment pads it");

impl Ray {
    /// True when nothing more is to be done for the ray.
    #[inline(always)]
    pub fn finished(&self) -> bool {
        self.ended || self.opaque
    }
    /// Leaves the ray at sample `at` for a later pass (`ended`: it has no samples left).
    #[inline(always)]
    fn stop_at(&mut self, at: u32, ended: bool) {
        self.k = at;
        self.ended |= ended;
    }
}

/// How [`march_rays`] stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Marched {
    /// Every ray of the pass's queue left the brick or ended.
    Done,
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
/// is the first outside.
#[inline(always)]
pub(crate) fn jump(k: &Kernel, r: &RaySetup, at: &mut u32, cell: [i32; 3], shift: u32) -> u64 {
    let mut next = exit_k(r, cell, shift, *at + 1);
    for _ in 0..2 {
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
const SPREAD8: [i32; 8] = {
    let mut t = [0i32; 8];
    let mut b = 0;
    while b < 8 {
        t[b] = NODE_SPREAD[b << 2] as i32;
        b += 1;
    }
    t
};

/// The level-2 bits of a brick as sixteen 32-bit words (node `n` is bit `n & 31` of word `n >> 5`).
pub(crate) fn node_words(nodes: &BrickNodes) -> [i32; 16] {
    std::array::from_fn(|w| (nodes.l2[w >> 1] >> (32 * (w & 1))) as u32 as i32)
}

/// The level-2 node of each lane's cell (brick-local `l`; lanes outside the brick get some node).
#[inline(always)]
fn node_of<S: Simd>(s: S, l: &[S::I; 3]) -> S::I {
    // `l >> 2` is below 8 inside the brick: one eight-entry permute per axis.
    let sx = s.table8(&SPREAD8, s.i_shr::<2>(l[0]));
    let sy = s.table8(&SPREAD8, s.i_shr::<2>(l[1]));
    let sz = s.table8(&SPREAD8, s.i_shr::<2>(l[2]));
    sx | s.i_shl::<1>(sy) | s.i_shl::<2>(sz)
}

/// Lanes whose cell (brick-local `l`) lies in a level-2 node that may be visible.
#[inline(always)]
fn node_visible<S: Simd>(s: S, words: &[i32; 16], l: &[S::I; 3]) -> S::M {
    let node = node_of(s, l);
    let word = s.table16(words, s.i_shr::<5>(node));
    let bit = s.i_shrv(word, node & s.i_splat(31)) & s.i_splat(1);
    s.i_eq(bit, s.i_splat(1))
}

/// Lanes of rays in flight through one brick pass ([`march_rays`]), spilled to arrays between calls.
///
/// # Invariants
/// Lane `l` is live iff bit `l` of `live` is set; then it holds ray `id[l]` at sample `at[l] < kend[l]`, whose
/// fixed-point position (high and low 32 bits per axis) is `hi`/`lo`, and whose step is `dhi`/`dlo`.
pub(crate) struct RayLanes {
    id: [i32; 16],
    at: [i32; 16],
    kend: [i32; 16],
    hi: [[i32; 16]; 3],
    lo: [[i32; 16]; 3],
    dhi: [[i32; 16]; 3],
    dlo: [[i32; 16]; 3],
    /// Projection frames: the lane's ray's value when it entered the lane, as [`Projector::lane_bound`]
    /// gives it (a sample can change the ray only in a node whose table entry is above it).
    ///
    /// [`Projector::lane_bound`]: crate::project::Projector::lane_bound
    bound: [f32; 16],
    live: u32,
    /// Next entry of the pass's queue of rays.
    next: usize,
    /// Every ray of the pass has the same step (a parallel projection): `dhi`/`dlo` hold it in every lane,
    /// set by [`RayLanes::begin`], and [`refill`] leaves them.
    uniform: bool,
}

impl RayLanes {
    pub fn new() -> Self {
        Self {
            id: [0; 16],
            at: [0; 16],
            kend: [0; 16],
            hi: [[0; 16]; 3],
            lo: [[0; 16]; 3],
            dhi: [[0; 16]; 3],
            dlo: [[0; 16]; 3],
            bound: [0.0; 16],
            live: 0,
            next: 0,
            uniform: false,
        }
    }

    /// Starts a brick pass: no lanes, the queue from its start; `uniform` is the step of every ray of the
    /// queue when they share one.
    pub fn begin(&mut self, uniform: Option<[i64; 3]>) {
        self.live = 0;
        self.next = 0;
        self.uniform = uniform.is_some();
        if let Some(d) = uniform {
            for a in 0..3 {
                let (h, l) = halves(d[a]);
                self.dhi[a] = [h; 16];
                self.dlo[a] = [l; 16];
            }
        }
    }
}

/// A fixed-point value as the lanes hold it: its high word, and its low word's bits as a signed word.
#[inline(always)]
fn halves(v: i64) -> (i32, i32) {
    ((v >> 32) as i32, v as u32 as i32)
}

/// Where `ray` at sample `at` goes next for the pass over the brick at `base`: `Some((at, position))` when that
/// sample lies in the brick (after jumping through transparent bricks, when skipping them); `None` when the ray ends first
/// or lies in another brick that may be visible (its turn comes with that brick), with `ray` moved there.
#[inline(always)]
fn enter<const SKIP: u8>(
    k: &Kernel,
    class: &brickcast_accel::Classification,
    mut at: u32,
    base: [i32; 3],
    ray: &mut Ray,
    c: &mut Counters,
) -> Option<(u32, [i64; 3])> {
    // Read in place (a copy of the setup would be stored and loaded again per ray).
    let r = &ray.setup;
    let ended = loop {
        if at >= r.k_end {
            break true;
        }
        let p = k.position(r, at);
        let cell = cell_of(p);
        let local = [0, 1, 2].map(|i| cell[i] - base[i]);
        if (local[0] | local[1] | local[2]) as u32 >= BRICK as u32 {
            if SKIP >= SKIP_BRICKS {
                let b = k.bricks.brick_of(cell);
                if !class.brick_visible(b) || k.settled(b, &ray.proj) || k.labels_hide(b) {
                    // Out of the brick, or of its whole block of bricks when none of them is visible.
                    let shift = match k.blocks {
                        Some(m) if m.transparent(cell) => crate::prepare::BLOCK_SHIFT,
                        _ => BRICK_SHIFT as u32,
                    };
                    c.skipped_brick += jump(k, r, &mut at, cell, shift);
                    c.jumps[0] += 1;
                    continue;
                }
            }
            break false;
        }
        if SKIP >= SKIP_BRICKS && k.proj.is_some() {
            // A projection whose value this brick cannot change passes through it (its value is the one its
            // earlier bricks' samples left: samples still in the chunk only raise a maximum or lower a
            // minimum, so the test errs safe).
            let b = k.bricks.brick_of(cell);
            if k.settled(b, &ray.proj) {
                c.skipped_brick += jump(k, r, &mut at, cell, BRICK_SHIFT as u32);
                c.jumps[0] += 1;
                continue;
            }
            // (Jumping this brick's level-0 and level-1 nodes that cannot change the ray, at entry, was
            // tried: a third of the steps on the chest CT, but the scalar jumps cost more than the steps.)
        }
        return Some((at, p));
    };
    ray.stop_at(at, ended);
    None
}

/// Neighbour bits of [`open_neighbours`] for the brick itself: never set (a ray leaving the brick is outside it).
const SELF_NEIGHBOUR: i32 = 13;

/// The bricks around the brick at brick coordinates `bc` (of `counts`) in which [`enter`], for a ray whose next
/// sample lies there, stops without jumping: bit `(dx + 1) + 3 (dy + 1) + 9 (dz + 1)` for the neighbour at brick
/// offset `(dx, dy, dz)`. Set for every neighbour in the grid when bricks are not skipped; when they are, for
/// those that may be visible and that no label hides; never in projection frames (whether a brick is settled
/// depends on the ray).
pub(crate) fn open_neighbours(
    k: &Kernel,
    class: &brickcast_accel::Classification,
    skip: u8,
    bc: [usize; 3],
    counts: [usize; 3],
) -> u32 {
    if skip >= SKIP_BRICKS && k.proj.is_some() {
        return 0;
    }
    let mut open = 0u32;
    for n in 0..27 {
        let d = [n % 3, n / 3 % 3, n / 9];
        if n == SELF_NEIGHBOUR as usize {
            continue;
        }
        // The neighbour's coordinates, `None` outside the grid.
        let at = |a: usize| (bc[a] + d[a]).checked_sub(1).filter(|&v| v < counts[a]);
        let (Some(x), Some(y), Some(z)) = (at(0), at(1), at(2)) else {
            continue;
        };
        // The brick of the neighbour's first voxel.
        let b = k.bricks.brick_of([x, y, z].map(|v| (v * BRICK) as i32));
        if skip < SKIP_BRICKS || (class.brick_visible(b) && !k.labels_hide(b)) {
            open |= 1 << n;
        }
    }
    open
}

/// The lanes of `pending` (rays that left the brick, `exit` the brick-local cell of the sample they stopped at)
/// that [`hand_back`] may finish without [`enter`]: the ray has ended, or its sample lies in a neighbour that
/// `open` ([`open_neighbours`]) has.
#[inline(always)]
fn handed_directly<S: Simd>(
    s: S,
    open: u32,
    exit: &[S::I; 3],
    at: S::I,
    kend: S::I,
    pending: u32,
) -> u32 {
    let ended = !s.i_lt_u(at, kend);
    // Per axis, the neighbour's offset plus one (0, 1 or 2) for local coordinates −32 ..= 63; a lane outside
    // that range on any axis (only possible for steps longer than a brick) is not near.
    let edge = s.i_splat(BRICK as i32);
    let span = s.i_splat(3 * BRICK as i32);
    let (x, y, z) = (exit[0] + edge, exit[1] + edge, exit[2] + edge);
    let near = s.i_lt_u(x, span) & s.i_lt_u(y, span) & s.i_lt_u(z, span);
    let (dx, dy, dz) = (
        s.i_shr::<{ BRICK_SHIFT as u32 }>(x),
        s.i_shr::<{ BRICK_SHIFT as u32 }>(y),
        s.i_shr::<{ BRICK_SHIFT as u32 }>(z),
    );
    // dx + 3 dy + 9 dz, as shifts and adds.
    let n = dx + dy + s.i_shl::<1>(dy) + dz + s.i_shl::<3>(dz);
    let n = s.i_select(near, n, s.i_splat(SELF_NEIGHBOUR));
    let one = s.i_splat(1);
    let is_open = s.i_eq(s.i_shrv(s.i_splat(open as i32), n) & one, one);
    pending & s.m_bits(ended | is_open)
}

/// Puts rays from `queue` into the free lanes of `st` (their current sample in the brick at `base`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn refill<const SKIP: u8>(
    k: &Kernel,
    class: &brickcast_accel::Classification,
    rays: &mut [Ray],
    queue: &[i32],
    st: &mut RayLanes,
    lanes: usize,
    base: [i32; 3],
    c: &mut Counters,
) {
    let all = ((1u64 << lanes) - 1) as u32;
    while st.live != all && st.next < queue.len() {
        let id = queue[st.next];
        st.next += 1;
        let ray = &mut rays[id as usize];
        if ray.finished() {
            continue;
        }
        let Some((at, p)) = enter::<SKIP>(k, class, ray.k, base, ray, c) else {
            continue;
        };
        let r = &ray.setup;
        c.march_calls += 1;
        let l = (!st.live).trailing_zeros() as usize;
        st.id[l] = id;
        st.at[l] = at as i32;
        // (The march compares sample indices as signed numbers.)
        debug_assert!(r.k_end <= i32::MAX as u32);
        st.kend[l] = r.k_end as i32;
        if let Some(p) = k.proj {
            st.bound[l] = p.lane_bound(&ray.proj);
        }
        for a in 0..3 {
            (st.hi[a][l], st.lo[a][l]) = halves(p[a]);
        }
        debug_assert!(
            !st.uniform || (0..3).all(|a| (st.dhi[a][l], st.dlo[a][l]) == halves(r.d_fix[a]))
        );
        if !st.uniform {
            for a in 0..3 {
                (st.dhi[a][l], st.dlo[a][l]) = halves(r.d_fix[a]);
            }
        }
        st.live |= 1 << l;
    }
}

/// [`march_rays`] as a job of its own ([`Simd::outline`]): the stage's code does not depend on the stages
/// compiled around it.
pub(crate) struct MarchJob<'a, 'k, 'p, const SKIP: u8> {
    pub k: &'a Kernel<'k>,
    pub class: &'a brickcast_accel::Classification,
    pub rays: &'a mut [Ray],
    pub queue: &'a [i32],
    pub st: &'a mut RayLanes,
    pub bp: &'a mut BrickPass<'p>,
    pub out: &'a mut Samples,
    pub c: &'a mut Counters,
}

impl<const SKIP: u8> crate::simd::WithSimd for MarchJob<'_, '_, '_, SKIP> {
    type Output = Marched;
    #[inline(always)]
    fn with<S: Simd>(self, s: S) -> Marched {
        march_rays::<S, SKIP>(
            s, self.k, self.class, self.rays, self.queue, self.st, self.bp, self.out, self.c,
        )
    }
}

/// Stage 1 with a ray per lane: the rays of `queue` (tile indices into `rays`) that may cross the brick of
/// `bp`, each advanced one sample per step until it leaves the brick, ends, or the chunk fills up; a lane whose
/// ray leaves takes the next ray of the queue. Appends the samples that may be visible to `out` (rays
/// interleaved, each in sample order) and returns `Full` when stages 2–4 must run before it is called again.
///
/// `SKIP` is the skipping mode (`SKIP_*`), a constant so that each mode compiles to a loop holding only its own
/// tests.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn march_rays<S: Simd, const SKIP: u8>(
    s: S,
    k: &Kernel,
    class: &brickcast_accel::Classification,
    rays: &mut [Ray],
    queue: &[i32],
    st: &mut RayLanes,
    bp: &mut BrickPass,
    out: &mut Samples,
    c: &mut Counters,
) -> Marched {
    let base = bp.base;
    let base_v = [s.i_splat(base[0]), s.i_splat(base[1]), s.i_splat(base[2])];
    // The bits of a brick-local coordinate above those of `0 .. BRICK`.
    let outside = s.i_splat(!(BRICK as i32 - 1));
    let one = s.i_splat(1);
    let unit = s.f_splat(FRACTION_UNIT);
    if let Some(p) = k.proj {
        // The lanes' rays' values as the chunks composited so far left them (a tighter bound).
        let mut bits = st.live;
        while bits != 0 {
            let l = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            st.bound[l] = p.lane_bound(&rays[st.id[l] as usize].proj);
        }
    }
    refill::<SKIP>(k, class, rays, queue, st, S::LANES, base, c);
    let mut id = s.i_load(&st.id);
    let mut at = s.i_load(&st.at);
    let mut kend = s.i_load(&st.kend);
    let mut hi = [
        s.i_load(&st.hi[0]),
        s.i_load(&st.hi[1]),
        s.i_load(&st.hi[2]),
    ];
    let mut lo = [
        s.i_load(&st.lo[0]),
        s.i_load(&st.lo[1]),
        s.i_load(&st.lo[2]),
    ];
    let mut dhi = [
        s.i_load(&st.dhi[0]),
        s.i_load(&st.dhi[1]),
        s.i_load(&st.dhi[2]),
    ];
    let mut dlo = [
        s.i_load(&st.dlo[0]),
        s.i_load(&st.dlo[1]),
        s.i_load(&st.dlo[2]),
    ];
    let mut live = s.m_from_bits(st.live);
    // Lanes whose ray has left and waits to be handed back; handed back when this many lanes wait: half the
    // lanes. (A quarter, as before 2026-12-24, handed over twice as often; on the chest CT, Zen 5, half took
    // 10-13% fewer march cycles at step 5, 5% at step 1, 2-3% at step 0.5, in AVX-512 and AVX2 alike; three
    // quarters was no better.)
    let mut pending = 0u32;
    let batch = (S::LANES / 2).max(1);
    let mut ray_key = s.i_shl::<CELL_BITS>(id);
    // Per lane, the brick-local cell of the sample its ray stopped at when it left (lanes in `pending`).
    let zero = s.i_splat(0);
    let mut exit = [zero, zero, zero];
    // Projections: the brick's node table and the lanes' bounds (see `RayLanes::bound`).
    let node_table = if SKIP >= SKIP_OCTREE {
        bp.node_values.as_deref()
    } else {
        None
    };
    let mut bound = s.f_load(&st.bound);
    // (Tried and dropped, on the chest CT: raising the bound within a pass from the minimum of nodes all of
    // whose samples count skipped 0.03% more samples for a gather per step; level-1 node values in register
    // tables instead of the level-2 gather cost the same and skipped 11% fewer samples.)
    // The columns as arrays (not their boxes: one address load each, here).
    let out_key = &mut *out.key;
    let (out_fx, out_fy, out_fz) = (&mut *out.fx, &mut *out.fy, &mut *out.fz);
    let mut n = out.len;
    // Counted in registers, added once.
    let (mut steps, mut skipped_octree) = (0u64, 0u64);
    let outcome = loop {
        if s.m_bits(live) == 0 {
            break Marched::Done;
        }
        if n >= CHUNK - S::LANES {
            break Marched::Full;
        }
        steps += 1;
        let l = [hi[0] - base_v[0], hi[1] - base_v[1], hi[2] - base_v[2]];
        // Inside the brick iff every coordinate is in `0 .. 32`: no bit above the low five is set in any (a
        // negative one has its sign bit set). Sample indices are below 2^31 (`refill`): a signed comparison.
        let inb = s.i_eq((l[0] | l[1] | l[2]) & outside, zero);
        let stay = live & inb & s.i_lt(at, kend);
        // Rays leaving the brick or ending: their lanes stop (`at` frozen) and wait, so that the lanes are
        // handed back and refilled several at a time. (No branch on whether one left: a lane leaves every few
        // steps, at random, so such a branch would be mispredicted often.)
        let leaving = live & !stay;
        pending |= s.m_bits(leaving);
        for a in 0..3 {
            exit[a] = s.i_select(leaving, l[a], exit[a]);
        }
        live = stay;
        if s.m_bits(live).count_ones() as usize <= S::LANES - batch && st.next < queue.len() {
            let direct = handed_directly(s, bp.open, &exit, at, kend, pending);
            st.live = s.m_bits(live);
            s.i_store(id, &mut st.id);
            s.i_store(at, &mut st.at);
            s.i_store(kend, &mut st.kend);
            for a in 0..3 {
                s.i_store(hi[a], &mut st.hi[a]);
                s.i_store(lo[a], &mut st.lo[a]);
                s.i_store(dhi[a], &mut st.dhi[a]);
                s.i_store(dlo[a], &mut st.dlo[a]);
            }
            hand_back::<SKIP>(k, class, rays, st, pending, direct, base, c);
            bp.ahead.issue(k.bricks.storage(), AHEAD_SLICES);
            pending = 0;
            refill::<SKIP>(k, class, rays, queue, st, S::LANES, base, c);
            id = s.i_load(&st.id);
            at = s.i_load(&st.at);
            kend = s.i_load(&st.kend);
            for a in 0..3 {
                hi[a] = s.i_load(&st.hi[a]);
                lo[a] = s.i_load(&st.lo[a]);
                dhi[a] = s.i_load(&st.dhi[a]);
                dlo[a] = s.i_load(&st.dlo[a]);
            }
            live = s.m_from_bits(st.live);
            ray_key = s.i_shl::<CELL_BITS>(id);
            bound = s.f_load(&st.bound);
            continue;
        }
        let mut act = stay;
        if SKIP >= SKIP_OCTREE {
            if let Some(t) = node_table {
                // A projection: only nodes that may be visible (the table's entry is below every bound
                // otherwise) and whose values may change the ray's.
                let entry = s.i_to_f(s.gather_u32(&t[..], node_of(s, &l), act));
                act = act & s.f_gt(entry, bound);
            } else {
                act = act & node_visible(s, &bp.words, &l);
            }
            skipped_octree += (s.m_bits(stay) & !s.m_bits(act)).count_ones() as u64;
        }
        // Appended whatever the mask (no branch on it): with no lane set, nothing counts.
        let key = ray_key | l[0] | s.i_shl::<5>(l[1]) | s.i_shl::<10>(l[2]);
        let f = [
            s.i_to_f(s.i_shr::<8>(lo[0])) * unit,
            s.i_to_f(s.i_shr::<8>(lo[1])) * unit,
            s.i_to_f(s.i_shr::<8>(lo[2])) * unit,
        ];
        let plan = s.compress_plan(act);
        s.i_store(s.i_compress_by(plan, key), &mut out_key[n..]);
        s.f_store(s.f_compress_by(plan, f[0]), &mut out_fx[n..]);
        s.f_store(s.f_compress_by(plan, f[1]), &mut out_fy[n..]);
        s.f_store(s.f_compress_by(plan, f[2]), &mut out_fz[n..]);
        n += s.m_bits(act).count_ones() as usize;
        // Every lane one sample on, in exact fixed point: the low words' unsigned wrap carries.
        for a in 0..3 {
            let new_lo = lo[a] + dlo[a];
            hi[a] = s.i_add_if(s.i_lt_u(new_lo, lo[a]), hi[a] + dhi[a], one);
            lo[a] = new_lo;
        }
        at = s.i_add_if(live, at, one);
    };
    out.len = n;
    c.iterations += steps;
    c.skipped_octree += skipped_octree;
    // Spill the lanes for the next call.
    let direct = handed_directly(s, bp.open, &exit, at, kend, pending);
    st.live = s.m_bits(live);
    s.i_store(id, &mut st.id);
    s.i_store(at, &mut st.at);
    s.i_store(kend, &mut st.kend);
    for a in 0..3 {
        s.i_store(hi[a], &mut st.hi[a]);
        s.i_store(lo[a], &mut st.lo[a]);
        s.i_store(dhi[a], &mut st.dhi[a]);
        s.i_store(dlo[a], &mut st.dlo[a]);
    }
    hand_back::<SKIP>(k, class, rays, st, pending, direct, base, c);
    outcome
}

/// Hands back the rays of the lanes in `pending` (spilled in `st`, not live): each moves on from the sample
/// where it left the brick, through any transparent bricks that follow. Those in `direct`
/// ([`handed_directly`]) stop at that sample (ended, or in a brick [`enter`] would stop in) without `enter`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn hand_back<const SKIP: u8>(
    k: &Kernel,
    class: &brickcast_accel::Classification,
    rays: &mut [Ray],
    st: &RayLanes,
    pending: u32,
    direct: u32,
    base: [i32; 3],
    c: &mut Counters,
) {
    debug_assert_eq!(pending & st.live, 0);
    debug_assert_eq!(direct & !pending, 0);
    let mut bits = pending;
    while bits != 0 {
        let lane = bits.trailing_zeros() as usize;
        bits &= bits - 1;
        let ray = &mut rays[st.id[lane] as usize];
        if direct & (1 << lane) != 0 {
            // What `enter` gives for this sample, without locating it again.
            let at = st.at[lane] as u32;
            ray.stop_at(at, at >= st.kend[lane] as u32);
            continue;
        }
        let _ = enter::<SKIP>(k, class, st.at[lane] as u32, base, ray, c);
    }
}

/// The CIC of one brick for one pass: a snapshot of its bits (taken at the first test; bits other threads set
/// later are simply not seen) that new marks go into, written back to the shared bits, one atomic OR per
/// changed word, when the pass ends.
///
/// # Invariants
/// The snapshot holds the shared 64-bit words as 32-bit halves (word `j` as `2j`, low half, and `2j + 1`): cell
/// `c` is bit `c & 31` of snapshot word `c >> 5`. Bit `j` of `dirty` is set when shared word `j` has new marks.
pub(crate) struct CicView<'a> {
    pub shared: Option<&'a [std::sync::atomic::AtomicU64]>,
    pub snapshot: Box<[u32; 1024]>,
    dirty: [u32; 16],
    pub loaded: bool,
}

impl<'a> CicView<'a> {
    /// A pass over the brick whose shared bits are `shared`, with `snapshot` as room for its copy.
    pub fn new(
        shared: Option<&'a [std::sync::atomic::AtomicU64]>,
        snapshot: Box<[u32; 1024]>,
    ) -> Self {
        Self {
            shared,
            snapshot,
            dirty: [0; 16],
            loaded: false,
        }
    }
    /// The snapshot, taken now if it was not yet; `None` when the brick has no CIC.
    #[inline(always)]
    pub fn bits(&mut self) -> Option<&[u32]> {
        let shared = self.shared?;
        if !self.loaded {
            for (d, w) in self.snapshot.chunks_exact_mut(2).zip(shared) {
                let v = w.load(std::sync::atomic::Ordering::Relaxed);
                d[0] = v as u32;
                d[1] = (v >> 32) as u32;
            }
            self.loaded = true;
        }
        Some(&self.snapshot[..])
    }
    /// Marks cell `cell` (brick-local linear index) invisible in the snapshot (taken before, by [`Self::bits`]).
    #[inline(always)]
    pub fn mark(&mut self, cell: usize) {
        debug_assert!(self.loaded);
        self.snapshot[cell >> 5] |= 1 << (cell & 31);
        let j = cell >> 6;
        self.dirty[j >> 5] |= 1 << (j & 31);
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
                let j = i * 32 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let v = self.snapshot[2 * j] as u64 | (self.snapshot[2 * j + 1] as u64) << 32;
                let old = shared[j].fetch_or(v, std::sync::atomic::Ordering::Relaxed);
                set += (v & !old).count_ones() as u64;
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

    /// `handed_directly` on lanes of random exit cells (inside and around the brick's neighbours), ends and
    /// open neighbours, in every available backend, against the neighbour offsets computed in plain integers.
    #[test]
    fn handed_directly_finds_the_open_neighbour() {
        struct Check(u64);
        impl crate::simd::WithSimd for Check {
            type Output = ();
            fn with<S: Simd>(self, s: S) {
                let mut rnd = brickcast_testing::uniform_rng(self.0);
                let n = S::LANES;
                for _ in 0..20_000 {
                    let exit: [[i32; 16]; 3] = std::array::from_fn(|_| {
                        std::array::from_fn(|_| (rnd() * 112.0) as i32 - 40)
                    });
                    let at: [i32; 16] = std::array::from_fn(|_| (rnd() * 8.0) as i32);
                    let kend: [i32; 16] = std::array::from_fn(|_| (rnd() * 8.0) as i32);
                    let open = (rnd() * (1u32 << 27) as f64) as u32 & !(1 << SELF_NEIGHBOUR);
                    let pending = (rnd() * 65536.0) as u32 & ((1u64 << n) - 1) as u32;
                    let v = [s.i_load(&exit[0]), s.i_load(&exit[1]), s.i_load(&exit[2])];
                    let got = handed_directly(s, open, &v, s.i_load(&at), s.i_load(&kend), pending);
                    let mut want = 0u32;
                    for l in 0..n {
                        let d = [0, 1, 2].map(|a| exit[a][l].div_euclid(BRICK as i32) + 1);
                        let near = d.iter().all(|&d| (0..3).contains(&d));
                        let bit = d[0] + 3 * d[1] + 9 * d[2];
                        let ended = at[l] >= kend[l];
                        if pending >> l & 1 == 1 && (ended || near && open >> bit & 1 == 1) {
                            want |= 1 << l;
                        }
                    }
                    assert_eq!(got, want, "{} lanes", n);
                }
            }
        }
        for isa in crate::simd::Isa::CONCRETE {
            if !isa.available() {
                brickcast_testing::skipped(&format!("{} not available on this CPU", isa.name()));
                continue;
            }
            crate::simd::dispatch(isa, Check(0x5851_f42d_4c95_7f2d));
        }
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
