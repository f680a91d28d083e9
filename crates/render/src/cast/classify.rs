//! Stage 2 of a brick pass: the candidate samples of a chunk classified, whole vectors at a time.
//!
//! First the samples in cells the CIC has marked are dropped (one gather of its bits per batch). Then per
//! batch: the cell's corners, the range test (a cell found invisible is marked, and its samples dropped), the
//! interpolated value and its opacity. Batches do not depend on one another, so their gathers
//! overlap. The visible samples are kept, compacted in place: a batch is written at or before where it was
//! read, so the writes never pass the reads.

use super::march::{key_cell, Samples, SKIP_ALL};
use super::sample;
use super::BrickPass;
use crate::kernel::Kernel;
use crate::simd::Simd;
use crate::Counters;
use brickcast_accel::{ClassifyMode, OpacityTable};

/// Samples ahead of the batch being classified whose corners are prefetched.
const PREFETCH_AHEAD: usize = 64;

/// Chunks of at least this many samples (after the CIC's drop) are classified without prefetching. So many
/// samples in one brick touch its voxels' lines again and again, so the caches hold them after the first
/// samples, and the prefetches only cost (at step 0.5 on the chest CT and sag-anon-mr-dicom, classify took
/// 3–12% fewer cycles without them, 2026-12-24, Zen 5). Sparse chunks, as at step 5, need them.
const PREFETCH_BELOW: usize = 1024;

/// Lanes whose corner range `[mn, mx]` holds no visible value (the summed-table test of the paper, §5.1).
#[inline(always)]
fn range_invisible<S: Simd>(s: S, table: &OpacityTable, mn: S::F, mx: S::F, m: S::M) -> S::M {
    let (prefix, lo) = table.prefix();
    let lo = s.i_splat(lo as i32);
    let a = s.gather_u32(prefix, s.f_to_i(mn) - lo, m);
    let b = s.gather_u32(prefix, s.f_to_i(mx) - lo + s.i_splat(1), m);
    s.i_eq(a, b) & m
}

/// Lanes whose cell's CIC bit is set in the brick's snapshot `bits` (1024 words, cell `x + 32y + 1024z` is bit
/// `x` of word `y + 32z`).
#[inline(always)]
fn cic_marked<S: Simd>(s: S, bits: &[u32], l: &[S::I; 3], m: S::M) -> S::M {
    let word = s.gather_u32(bits, l[1] + s.i_shl::<5>(l[2]), m);
    let bit = s.i_shrv(word, l[0]) & s.i_splat(1);
    s.i_eq(bit, s.i_splat(1)) & m
}

/// Drops the samples of `buf` whose cell the CIC has marked (`bits`, as [`cic_marked`] reads it), keeping the
/// others in order (compacted in place: a batch is written at or before where it was read).
#[inline(always)]
fn drop_marked<S: Simd>(s: S, bits: &[u32], buf: &mut Samples, c: &mut Counters) {
    let len = buf.len.min(super::march::CHUNK);
    let c_key = &mut *buf.key;
    let (c_fx, c_fy, c_fz) = (&mut *buf.fx, &mut *buf.fy, &mut *buf.fz);
    let mut kept = 0;
    let mut i = 0;
    while i < len {
        let n = S::LANES.min(len - i);
        let m = s.m_first(n);
        let key = s.i_load(&c_key[i..]);
        let keep = m & !cic_marked(s, bits, &key_cell(s, key), m);
        // Loaded before the stores below, which may overwrite them (`kept ≤ i`).
        let f = [
            s.f_load(&c_fx[i..]),
            s.f_load(&c_fy[i..]),
            s.f_load(&c_fz[i..]),
        ];
        let plan = s.compress_plan(keep);
        s.i_store(s.i_compress_by(plan, key), &mut c_key[kept..]);
        s.f_store(s.f_compress_by(plan, f[0]), &mut c_fx[kept..]);
        s.f_store(s.f_compress_by(plan, f[1]), &mut c_fy[kept..]);
        s.f_store(s.f_compress_by(plan, f[2]), &mut c_fz[kept..]);
        let k = s.m_bits(keep).count_ones() as usize;
        c.skipped_cic += (n - k) as u64;
        kept += k;
        i += n;
    }
    buf.len = kept;
}

/// [`classify`] as a job of its own ([`Simd::outline`]): the stage's code does not depend on the stages
/// compiled around it.
pub(crate) struct ClassifyJob<'a, 'k, 'p, const SKIP: u8> {
    pub k: &'a Kernel<'k>,
    pub table: &'a OpacityTable,
    pub bp: &'a mut BrickPass<'p>,
    pub buf: &'a mut Samples,
    pub c: &'a mut Counters,
}

impl<const SKIP: u8> crate::simd::WithSimd for ClassifyJob<'_, '_, '_, SKIP> {
    type Output = ();
    #[inline(always)]
    fn with<S: Simd>(self, s: S) {
        classify::<S, SKIP>(s, self.k, self.table, self.bp, self.buf, self.c);
    }
}

/// Classifies the `buf.len` candidates of `buf` and keeps the visible ones (opacity above zero) with their
/// value and opacity.
#[inline(always)]
pub(crate) fn classify<S: Simd, const SKIP: u8>(
    s: S,
    k: &Kernel,
    table: &OpacityTable,
    bp: &mut BrickPass,
    buf: &mut Samples,
    c: &mut Counters,
) {
    let data = k.bricks.storage();
    let zero = s.f_splat(0.0);
    let cic = SKIP == SKIP_ALL && bp.has_cic();
    if cic {
        // The pass's snapshot (taken at its first chunk) holds the marks of earlier passes and chunks; marks
        // of this chunk go into it.
        if let Some(bits) = bp.cic_snapshot() {
            drop_marked(s, bits, buf, c);
        }
    }
    // The columns as separate borrows (their addresses stay in registers) and the length within a chunk (so that
    // every index below is in bounds by construction).
    let len = buf.len.min(super::march::CHUNK);
    let c_key = &mut *buf.key;
    let (c_fx, c_fy, c_fz) = (&mut *buf.fx, &mut *buf.fy, &mut *buf.fz);
    let (c_val, c_alpha) = (&mut *buf.val, &mut *buf.alpha);
    let prefetch = len < PREFETCH_BELOW;
    let mut kept = 0;
    let mut i = 0;
    while i < len {
        let n = S::LANES.min(len - i);
        let mut act = s.m_first(n);
        let key = s.i_load(&c_key[i..]);
        let l = key_cell(s, key);
        let f = [
            s.f_load(&c_fx[i..]),
            s.f_load(&c_fy[i..]),
            s.f_load(&c_fz[i..]),
        ];
        // The corners' cache lines of a batch further on, in a sparse chunk (keys past the chunk's end are
        // stale: a useless hint, never a wrong value): the line of the cell's row in its slice. The other
        // rows are left to the hardware, which brings the other line of a 128-byte pair (row y + 1) with one;
        // prefetching the next slice's row too cost as much as it saved (2026-12-24, Zen 5), all four rows
        // more (2026-12-22, Zen 3).
        if prefetch {
            let ahead = key_cell(s, s.i_load(&c_key[(i + PREFETCH_AHEAD).min(len)..]));
            let rel = ahead[0] + s.i_shl::<5>(ahead[1]) + s.i_shl::<10>(ahead[2]);
            s.prefetch_u16(data, bp.window.origin, rel);
        }
        let v = sample::corners(s, data, &bp.window, &bp.tables, &l, act);
        let (vf, mn, mx) = sample::corner_floats(s, &v);
        let (val, a) = match k.mode {
            ClassifyMode::Post => sample::classify_post(s, k.lut, &vf, mn, mx, &f),
            ClassifyMode::Pre => {
                let a = sample::classify_pre(s, k.lut, &v, &f, act);
                (a, a)
            }
        };
        // A lane with positive opacity has a visible value in its corners' range (post: the table entries it
        // interpolates lie in it; pre: a corner's own value does), so only the others need the range test.
        let unseen = act & !s.f_gt(a, zero);
        if cic && s.m_bits(unseen) != 0 {
            let inv = range_invisible(s, table, mn, mx, unseen);
            let inv_bits = s.m_bits(inv);
            if inv_bits != 0 {
                // Cells found invisible: marked for the samples and rays that follow.
                let cells = s.i_lanes(l[0] + s.i_shl::<5>(l[1]) + s.i_shl::<10>(l[2]));
                let mut bits = inv_bits;
                while bits != 0 {
                    let lane = bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    bp.mark(cells[lane] as usize);
                }
                c.skipped_cic += inv_bits.count_ones() as u64;
                act = act & !inv;
            }
        }
        c.samples_taken += s.m_bits(act).count_ones() as u64;
        let vis = act & s.f_gt(a, zero);
        let vis_bits = s.m_bits(vis);
        if vis_bits != 0 {
            // Written at or before where the batch was read (kept ≤ i).
            let at = kept.min(i);
            let plan = s.compress_plan(vis);
            s.i_store(s.i_compress_by(plan, key), &mut c_key[at..]);
            s.f_store(s.f_compress_by(plan, f[0]), &mut c_fx[at..]);
            s.f_store(s.f_compress_by(plan, f[1]), &mut c_fy[at..]);
            s.f_store(s.f_compress_by(plan, f[2]), &mut c_fz[at..]);
            s.f_store(s.f_compress_by(plan, val), &mut c_val[at..]);
            s.f_store(s.f_compress_by(plan, a), &mut c_alpha[at..]);
            kept = at + vis_bits.count_ones() as usize;
        }
        i += n;
    }
    buf.len = kept;
}
