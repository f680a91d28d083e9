//! The per-brick gradient cache in lanes (paper §4.1): gradients at the brick's 33³ grid points, each computed
//! at most once per brick pass.
//!
//! The paper checks a valid bit at every lookup and computes a missing gradient there. With a pass's visible
//! samples collected first ([`super::march::Samples`]), the same work is done in two sweeps: the grid points
//! lie in are marked in a bitmap, the grid points those cells touch follow by bit operations (one row of 33 bits
//! per `(y, z)`), and every one not yet computed in this pass is computed: inside the brick a run of
//! consecutive points at a time, whose neighbours are runs of consecutive voxels (plain vector loads); on the
//! brick's faces a vector of points gathered through the window. The `done` bitmap is the paper's valid bits;
//! a new brick pass clears it.
//!
//! The first sweep also prices the second. Where a chunk's samples are sparse (a small image, a long step),
//! their cells need more grid points than the samples have corners, and the fill gives way: each sample's
//! eight corners are then computed from its own 4³ voxels ([`super::sample::cell_corner_gradients`]), the
//! values the cache would have held.

use super::march::Samples;
use super::sample::{self, WindowTables};
use crate::gradient::GradientFilter;
use crate::simd::Simd;
use brickcast_volume::BrickWindow;

/// Words of a map of a brick's cells, a bit per cell.
const CELL_WORDS: usize = 32 * 32;
/// Maps of cells a fill's samples are marked in, in turn (see [`GradCache::fill`]), when there are at least
/// [`SPREAD_FROM`] samples.
const CELL_MAPS: usize = 4;
const SPREAD_FROM: usize = 1024;

/// Grid points per axis: a brick's cells touch 33.
pub(crate) const EDGE: usize = 33;
/// Rows of grid points, `y + 33·z`.
const ROWS: usize = EDGE * EDGE;
/// Grid points.
const POINTS: usize = EDGE * ROWS;
/// A run of consecutive grid points is computed as one (plain vector loads) when at least one point in this
/// many of it is needed; sparser needs are gathered point by point (about four times the cost per point).
const RUN_SHARE: usize = 4;
/// Estimated costs, in cycles (measured on the chest CT, AVX-512): a grid point computed in a run, a grid
/// point gathered, and a sample's eight corners computed from its 4³ voxels (less what interpolating the
/// cache costs).
const RUN_COST: usize = 8;
const GATHER_COST: usize = 30;
const SAMPLE_COST: usize = 38;

/// True when computing `run_points` grid points in runs and `gathered` one by one costs more than computing
/// the eight corners of `samples` samples from their own voxels.
#[inline(always)]
fn over_samples_cost(run_points: usize, gathered: usize, samples: usize) -> bool {
    run_points * RUN_COST + gathered * GATHER_COST > samples * SAMPLE_COST
}

/// The points of the runs of `lanes` consecutive grid points (from x = 1 on, the last one shorter) that are
/// computed as one, of the row's points `todo`: a run pays when at least one point in [`RUN_SHARE`] of it is
/// needed; fewer are gathered one by one.
#[inline(always)]
fn paying_runs(todo: u64, lanes: usize) -> u64 {
    let mut runs = 0;
    let mut x0 = 1;
    while x0 <= 30 {
        let n = lanes.min(31 - x0);
        let run = ((1u64 << n) - 1) << x0;
        if (todo & run).count_ones() as usize * RUN_SHARE >= n {
            runs |= run;
        }
        x0 += n;
    }
    runs
}

/// One thread's cache.
pub(crate) struct GradCache {
    /// Gradients per grid point `p = x + 33·y + 1089·z`: component `c` at `3p + c` (a point and the next one in
    /// x are six consecutive floats, one load per lane on AVX2), padded at the end for a vector of points and
    /// for [`Simd::gather_f32x6`]'s reads.
    g: Vec<f32>,
    /// Per row, the grid points computed in this pass.
    done: Vec<u64>,
    /// Cells the pending samples lie in: bit x of word `y + 32·z`, in [`CELL_MAPS`] maps of [`CELL_WORDS`]
    /// words filled in turn, then merged into the first (fewer samples than [`SPREAD_FROM`] use the first
    /// alone). Zero between fills.
    cells: Vec<u32>,
    /// Points to compute (packed `x | y << 8 | z << 16`) and their cache indices, padded by a vector.
    todo: Vec<i32>,
    todo_at: Vec<i32>,
    /// A fill's rows with points to compute: the row, its points, and those of them in runs that pay
    /// ([`paying_runs`]).
    plan: Vec<(u32, u64, u64)>,
}

impl GradCache {
    pub fn new() -> Self {
        Self {
            g: vec![0.0; 3 * (POINTS + crate::simd::MAX_LANES) + 8],
            done: vec![0; ROWS],
            cells: vec![0; CELL_MAPS * CELL_WORDS],
            todo: vec![0; POINTS + crate::simd::MAX_LANES],
            todo_at: vec![0; POINTS + crate::simd::MAX_LANES],
            plan: Vec::with_capacity(ROWS),
        }
    }

    /// Starts a brick pass: nothing is computed.
    pub fn begin_brick(&mut self) {
        self.done.fill(0);
    }

    /// Computes every gradient the cells of the samples `e` need that this pass has not computed yet; returns how
    /// many gradients were computed, or `None` (nothing computed) when that would cost more than computing each
    /// sample's corners on its own ([`sample::cell_corner_gradients`]).
    #[inline(always)]
    pub fn fill<S: Simd>(
        &mut self,
        s: S,
        data: &[u16],
        w: &BrickWindow,
        tables: &WindowTables,
        filter: GradientFilter,
        e: &Samples,
    ) -> Option<u64> {
        // The cells the samples lie in: one bit each (word `y + 32·z` is the key's bits 5 ..= 14); and the y
        // and z that hold cells at all.
        let keys = &e.key[..e.len];
        let (mut ys, mut zs) = (0u64, 0u64);
        let maps = if keys.len() >= SPREAD_FROM {
            // Consecutive samples go to different maps: neighbouring rays' samples often lie in one row of
            // cells, and setting bits of one word back to back would wait for each store in turn.
            let (maps, rest) = self.cells.split_at_mut(2 * CELL_WORDS);
            let (m0, m1) = maps.split_at_mut(CELL_WORDS);
            let (m2, m3) = rest.split_at_mut(CELL_WORDS);
            let mut quads = keys.chunks_exact(CELL_MAPS);
            for q in &mut quads {
                for (m, &c) in [&mut *m0, &mut *m1, &mut *m2, &mut *m3].into_iter().zip(q) {
                    m[(c >> 5) as usize & (CELL_WORDS - 1)] |= 1 << (c & 31);
                }
            }
            for &c in quads.remainder() {
                m0[(c >> 5) as usize & (CELL_WORDS - 1)] |= 1 << (c & 31);
            }
            // Merged into the first, which the rest reads; its rows and planes give y and z.
            for (i, w) in m0.iter_mut().enumerate() {
                *w |= m1[i] | m2[i] | m3[i];
            }
            let mut col = [0u32; 32];
            for (z, plane) in m0.chunks_exact(32).enumerate() {
                let mut any = 0;
                for (c, &w) in col.iter_mut().zip(plane) {
                    *c |= w;
                    any |= w;
                }
                zs |= ((any != 0) as u64) << z;
            }
            for (y, &c) in col.iter().enumerate() {
                ys |= ((c != 0) as u64) << y;
            }
            CELL_MAPS
        } else {
            // Few samples: one map (the others' clearing and merging would cost more than they save).
            for &c in keys {
                let (y, z) = ((c >> 5) & 31, (c >> 10) & 31);
                self.cells[(c >> 5) as usize & (CELL_WORDS - 1)] |= 1 << (c & 31);
                ys |= 1 << y;
                zs |= 1 << z;
            }
            1
        };
        // Grid rows a cell touches: its own y and z and the next ones.
        let (ys, zs) = (ys | ys << 1, zs | zs << 1);
        let lanes = S::LANES;
        // Sweep 1: per grid row the points still to compute, and what computing them would cost.
        self.plan.clear();
        let (mut run_points, mut gathered) = (0usize, 0usize);
        let mut zbits = zs;
        while zbits != 0 {
            let gz = zbits.trailing_zeros() as usize;
            zbits &= zbits - 1;
            // Cells of planes gz − 1 and gz merged, then rows gy − 1 and gy: the cells grid row (gy, gz) touches.
            let plane = |z: usize| -> [u32; 32] {
                if z < 32 {
                    self.cells[32 * z..32 * z + 32]
                        .try_into()
                        .expect("32 words")
                } else {
                    [0; 32]
                }
            };
            let (a, b) = (plane(gz), plane(gz.wrapping_sub(1)));
            let mut both = [0u32; EDGE + 1];
            for y in 0..32 {
                both[y + 1] = a[y] | b[y];
            }
            let mut ybits = ys;
            while ybits != 0 {
                let gy = ybits.trailing_zeros() as usize;
                ybits &= ybits - 1;
                let c = both[gy] | both[gy + 1];
                let need = c as u64 | (c as u64) << 1;
                let row = gy + EDGE * gz;
                let todo = need & !self.done[row];
                if todo == 0 {
                    continue;
                }
                // Runs computed as one, the rest gathered.
                let runs = paying_runs(todo, lanes);
                self.plan.push((row as u32, todo, runs));
                run_points += runs.count_ones() as usize;
                gathered += (todo & !runs).count_ones() as usize;
            }
            // The cost only grows: once over the samples' own, the rest of the plan cannot change the answer.
            if over_samples_cost(run_points, gathered, e.len) {
                break;
            }
        }
        self.cells[..maps * CELL_WORDS].fill(0);
        // Sparse samples (a small image, a long step) need more grid points than they have corners: then each
        // sample's eight corner gradients are cheaper computed from its own 4³ voxels.
        if over_samples_cost(run_points, gathered, e.len) {
            return None;
        }
        // Sweep 2: compute them.
        let mut computed = 0u64;
        // Gathered points: interior ones from the front of `todo`, face ones from the back.
        let (mut n_in, mut n_face) = (0usize, 0usize);
        for &(row, todo, runs) in &self.plan {
            let mut todo = todo;
            let row = row as usize;
            let (gy, gz) = (row % EDGE, row / EDGE);
            self.done[row] |= todo;
            let at = row * EDGE;
            // Points 1 ..= 30 in runs of a vector, read with plain loads (the rows of the stencil may lie in
            // neighbour bricks: their starts come from the window).
            let mut rows = [[0usize; 3]; 3];
            for (dz, r) in rows.iter_mut().enumerate() {
                for (dy, v) in r.iter_mut().enumerate() {
                    let off = w.oy[gy + dy] as i64 + w.oz[gz + dz] as i64;
                    *v = (w.origin as i64 + off) as usize;
                }
            }
            let inner_row = (1..=30).contains(&gy) && (1..=30).contains(&gz);
            let mut x0 = 1;
            while x0 <= 30 {
                let n = lanes.min(31 - x0);
                let run = ((1u64 << n) - 1) << x0;
                let voxels = if runs & run != 0 {
                    sample::run_voxels(s, data, &rows, x0)
                } else {
                    None
                };
                if let Some(v) = voxels {
                    let g = sample::gradients_row(s, &v, filter);
                    // Only the run's lanes, interleaved: the points after it may have been computed before.
                    let g = [s.f_lanes(g[0]), s.f_lanes(g[1]), s.f_lanes(g[2])];
                    let out = &mut self.g[3 * (at + x0)..][..3 * n];
                    for (j, p) in out.chunks_exact_mut(3).enumerate() {
                        p.copy_from_slice(&[g[0][j], g[1][j], g[2][j]]);
                    }
                    self.done[row] |= run;
                    computed += n as u64;
                    todo &= !run;
                }
                x0 += n;
            }
            // The rest, gathered a vector at a time: points whose stencils stay inside the brick apart from
            // those on its faces (which read through the window's tables).
            let (y, z) = (gy as i32, gz as i32);
            while todo != 0 {
                let x = todo.trailing_zeros() as i32;
                todo &= todo - 1;
                let packed = x | y << 8 | z << 16;
                if inner_row && (1..=30).contains(&x) {
                    self.todo[n_in] = packed;
                    self.todo_at[n_in] = (at as i32) + x;
                    n_in += 1;
                } else {
                    n_face += 1;
                    self.todo[POINTS - n_face] = packed;
                    self.todo_at[POINTS - n_face] = (at as i32) + x;
                }
            }
        }
        self.gather(s, data, w, tables, filter, 0, n_in);
        self.gather(s, data, w, tables, filter, POINTS - n_face, POINTS);
        Some(computed + (n_in + n_face) as u64)
    }

    /// Computes the gradients of the listed points `todo[from..to]`, a vector at a time.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn gather<S: Simd>(
        &mut self,
        s: S,
        data: &[u16],
        w: &BrickWindow,
        tables: &WindowTables,
        filter: GradientFilter,
        from: usize,
        to: usize,
    ) {
        let mask255 = s.i_splat(255);
        let mut i = from;
        while i < to {
            let m = S::LANES.min(to - i);
            let p = s.i_load(&self.todo[i..]);
            let g = [p & mask255, s.i_shr::<8>(p) & mask255, s.i_shr::<16>(p)];
            let grad = sample::gradients(s, data, w, tables, filter, &g, s.m_first(m));
            let v = [s.f_lanes(grad[0]), s.f_lanes(grad[1]), s.f_lanes(grad[2])];
            for j in 0..m {
                let at = 3 * self.todo_at[i + j] as usize;
                self.g[at..at + 3].copy_from_slice(&[v[0][j], v[1][j], v[2][j]]);
            }
            i += m;
        }
    }

    /// The gradient at a sample: the eight corners of its cell (brick-local `l`) interpolated with weights `f`.
    #[inline(always)]
    pub fn interpolate<S: Simd>(&self, s: S, l: &[S::I; 3], f: &[S::F; 3]) -> [S::F; 3] {
        // Grid point index x + 33y + 1089z, as shifts and adds.
        let ci = l[0] + s.i_shl::<5>(l[1]) + l[1] + s.i_shl::<10>(l[2]) + s.i_shl::<6>(l[2]) + l[2];
        // Per corner pair (x, x + 1), both points' three components: floats `3p .. 3p + 6`.
        let at = s.i_shl::<1>(ci) + ci;
        let p = [
            s.gather_f32x6(&self.g, at),
            s.gather_f32x6(&self.g, at + s.i_splat(3 * EDGE as i32)),
            s.gather_f32x6(&self.g, at + s.i_splat(3 * ROWS as i32)),
            s.gather_f32x6(&self.g, at + s.i_splat(3 * (ROWS + EDGE) as i32)),
        ];
        let mut out = [s.f_splat(0.0); 3];
        for c in 0..3 {
            let v = [
                p[0][c],
                p[0][c + 3],
                p[1][c],
                p[1][c + 3],
                p[2][c],
                p[2][c + 3],
                p[3][c],
                p[3][c + 3],
            ];
            out[c] = sample::trilerp::<S>(&v, f);
        }
        out
    }
}
