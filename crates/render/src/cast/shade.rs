//! Stage 3 of a brick pass: the colour of every visible sample of a chunk — classification colour, gradient
//! (from the per-brick cache, per cell, or computed at the eight corners), shading — whole vectors of samples
//! at a time, from several rays at once.

use super::gcache::GradCache;
use super::march::Samples;
use super::sample::{self, LaneShade};
use super::BrickPass;
use crate::kernel::Kernel;
use crate::simd::{Simd, MAX_LANES};
use crate::Counters;
use brickcast_accel::ClassifyMode;

/// [`shade`]'s `GC` values: [`crate::GradientCache`] as a number.
pub(crate) const GC_NONE: u8 = 0;
pub(crate) const GC_CELL: u8 = 1;
pub(crate) const GC_BRICK: u8 = 2;

/// What pass 2 keeps between calls of one brick pass: the last sample's cell and corner gradients (the
/// per-cell cache, which lives as long as a ray stays in one cell).
pub(crate) struct CellMemo {
    /// Ray and packed cell of the last sample whose corner gradients are in `g`; `u32::MAX` for none.
    ray: u32,
    cell: i32,
    /// Corner gradients, per corner and component.
    g: [[f32; 3]; 8],
}

impl CellMemo {
    pub fn new() -> Self {
        Self {
            ray: u32::MAX,
            cell: 0,
            g: [[0.0; 3]; 8],
        }
    }
    /// Forgets the last cell (a new brick pass).
    pub fn clear(&mut self) {
        self.ray = u32::MAX;
    }
}

/// Corner offsets `(i & 1, i >> 1 & 1, i >> 2 & 1)`.
const CORNER: [[i32; 3]; 8] = [
    [0, 0, 0],
    [1, 0, 0],
    [0, 1, 0],
    [1, 1, 0],
    [0, 0, 1],
    [1, 0, 1],
    [0, 1, 1],
    [1, 1, 1],
];

/// Colours the `buf.len` visible samples of `buf` (into its `r`, `g`, `b`).
#[inline(always)]
pub(crate) fn shade<S: Simd, const GC: u8>(
    s: S,
    k: &Kernel,
    bp: &BrickPass,
    buf: &mut Samples,
    cache: &mut GradCache,
    memo: &mut CellMemo,
    c: &mut Counters,
) {
    let n_all = buf.len;
    if n_all == 0 {
        return;
    }
    let data = k.bricks.storage();
    // A match, not `Option::map`: a closure would be compiled outside the backend's instruction set.
    #[allow(clippy::manual_map)]
    let lanes_shade = match &k.shade {
        Some(p) => Some((LaneShade::new(s, p), &p.spec[..])),
        None => None,
    };
    if lanes_shade.is_some() && GC == GC_BRICK {
        let t0 = crate::simd::cycles();
        c.gradients_computed += cache.fill(s, data, &bp.window, &bp.tables, k.filter, buf);
        c.stage_cycles[4] += crate::simd::cycles() - t0;
    }
    let mask255 = s.i_splat(255);
    let mut i = 0;
    while i < n_all {
        let n = S::LANES.min(n_all - i);
        let m = s.m_first(n);
        let cell = s.i_load(&buf.cell[i..]);
        let l = [
            cell & mask255,
            s.i_shr::<8>(cell) & mask255,
            s.i_shr::<16>(cell),
        ];
        let f = [
            s.f_load(&buf.fx[i..]),
            s.f_load(&buf.fy[i..]),
            s.f_load(&buf.fz[i..]),
        ];
        let val = s.f_load(&buf.val[i..]);
        let mut rgb = match k.mode {
            ClassifyMode::Post => sample::color_post(s, k.lut, val),
            ClassifyMode::Pre => {
                let v = sample::corners(s, data, &bp.window, &l, m);
                sample::color_pre(s, k.lut, &v, &f, val, m)
            }
        };
        if let Some((lsh, spec)) = &lanes_shade {
            let g = match GC {
                GC_BRICK => {
                    c.gradients_cached += 8 * n as u64;
                    cache.interpolate(s, &l, &f)
                }
                GC_CELL => cell_gradients(s, k, bp, buf, memo, i, n, &l, &f, c),
                _ => {
                    c.gradients_computed += 8 * n as u64;
                    corner_gradients(s, k, bp, &l, &f, m)
                }
            };
            rgb = sample::shade(s, lsh, spec, rgb, g);
        }
        s.f_store(rgb[0], &mut buf.r[i..]);
        s.f_store(rgb[1], &mut buf.g[i..]);
        s.f_store(rgb[2], &mut buf.b[i..]);
        i += n;
    }
}

/// Gradients with the per-cell cache: the eight corners are computed once for each run of consecutive
/// samples of one ray in one cell (the run's first sample, its "leader"), in lanes over the leaders of the
/// batch, and the run's other samples reuse them. The last cell carries over to the next batch.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn cell_gradients<S: Simd>(
    s: S,
    k: &Kernel,
    bp: &BrickPass,
    e: &Samples,
    memo: &mut CellMemo,
    i: usize,
    n: usize,
    l: &[S::I; 3],
    f: &[S::F; 3],
    c: &mut Counters,
) -> [S::F; 3] {
    // Leaders: samples whose (ray, cell) differs from the sample before.
    let mut leaders = 0u32;
    let mut prev = (memo.ray, memo.cell);
    let mut slot = [0i32; MAX_LANES];
    let mut count = 0i32;
    for j in 0..n {
        let cur = (e.ray[i + j] as u32, e.cell[i + j]);
        if cur != prev {
            leaders |= 1 << j;
            count += 1;
            prev = cur;
        }
        // Which computed set this sample reads: 0 = the memo, 1.. = the leaders in order.
        slot[j] = count;
    }
    let nl = count as usize;
    c.gradients_computed += 8 * nl as u64;
    c.gradients_cached += 8 * (n - nl) as u64;
    // The leaders' cells, compacted to the first lanes.
    let lm = s.m_from_bits(leaders);
    let lc = [
        s.i_compress(lm, l[0]),
        s.i_compress(lm, l[1]),
        s.i_compress(lm, l[2]),
    ];
    let data = k.bricks.storage();
    // Back to the samples: lane j takes the leader set `slot[j] − 1`, or the memo for slot 0.
    let mut table = [[[0f32; MAX_LANES]; 3]; 8];
    for q in 0..8 {
        let p = [
            lc[0] + s.i_splat(CORNER[q][0]),
            lc[1] + s.i_splat(CORNER[q][1]),
            lc[2] + s.i_splat(CORNER[q][2]),
        ];
        let g = sample::gradients(s, data, &bp.window, &bp.tables, k.filter, &p, s.m_first(nl));
        for a in 0..3 {
            let computed = s.f_lanes(g[a]);
            for j in 0..n {
                table[q][a][j] = match slot[j] {
                    0 => memo.g[q][a],
                    t => computed[t as usize - 1],
                };
            }
        }
    }
    // The memo keeps the last sample's corners.
    memo.ray = e.ray[i + n - 1] as u32;
    memo.cell = e.cell[i + n - 1];
    for q in 0..8 {
        for a in 0..3 {
            memo.g[q][a] = table[q][a][n - 1];
        }
    }
    let mut out = [s.f_splat(0.0); 3];
    for a in 0..3 {
        let mut v = [s.f_splat(0.0); 8];
        for q in 0..8 {
            v[q] = s.f_load(&table[q][a]);
        }
        out[a] = sample::trilerp::<S>(&v, f);
    }
    out
}

/// Gradients without a cache: the eight corners' gradients computed for every sample, interpolated.
#[inline(always)]
fn corner_gradients<S: Simd>(
    s: S,
    k: &Kernel,
    bp: &BrickPass,
    l: &[S::I; 3],
    f: &[S::F; 3],
    m: S::M,
) -> [S::F; 3] {
    let data = k.bricks.storage();
    let zero = s.f_splat(0.0);
    let mut g8 = [[zero; 8]; 3];
    for q in 0..8 {
        let p = [
            l[0] + s.i_splat(CORNER[q][0]),
            l[1] + s.i_splat(CORNER[q][1]),
            l[2] + s.i_splat(CORNER[q][2]),
        ];
        let g = sample::gradients(s, data, &bp.window, &bp.tables, k.filter, &p, m);
        for a in 0..3 {
            g8[a][q] = g[a];
        }
    }
    [
        sample::trilerp::<S>(&g8[0], f),
        sample::trilerp::<S>(&g8[1], f),
        sample::trilerp::<S>(&g8[2], f),
    ]
}
