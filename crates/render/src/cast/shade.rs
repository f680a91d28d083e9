//! Stage 3 of a brick pass: the colour of every visible sample of a chunk — classification colour, gradient
//! (from the per-brick cache, per cell, or computed at the eight corners), shading — whole vectors of samples
//! at a time, from several rays at once.

use super::gcache::GradCache;
use super::march::{key_cell, key_ray, Samples, CELL_BITS};
use super::sample::{self, LaneShade};
use super::BrickPass;
use crate::kernel::Kernel;
use crate::simd::{Simd, MAX_LANES};
use crate::Counters;
use brickcast_accel::ClassifyMode;

/// The cell bits of a sample key.
const CELL_MASK: i32 = (1 << CELL_BITS) - 1;

/// [`shade`]'s `GC` values: [`crate::GradientCache`] as a number.
pub(crate) const GC_NONE: u8 = 0;
pub(crate) const GC_CELL: u8 = 1;
pub(crate) const GC_BRICK: u8 = 2;

/// The per-cell gradient cache: per ray, the cell its last shaded sample lay in and that cell's corner
/// gradients (kept while the ray stays in the cell, as the paper's per-cell caching).
pub(crate) struct CellMemo {
    /// Packed cell per ray of the tile; `-1` for none.
    cell: Vec<i32>,
    /// Corner gradients per ray: corner `q`, component `a` at `24·ray + 3q + a`.
    g: Vec<f32>,
}

impl CellMemo {
    pub fn new() -> Self {
        Self {
            cell: Vec::new(),
            g: Vec::new(),
        }
    }
    /// Forgets every ray's cell (a new brick pass: cells are brick-local), for a tile of `rays` rays.
    pub fn clear(&mut self, rays: usize) {
        self.cell.clear();
        self.cell.resize(rays, -1);
        self.g.resize(rays * 24, 0.0);
    }
}

/// [`shade`] as a job of its own ([`Simd::outline`]): the stage's code does not depend on the stages
/// compiled around it.
pub(crate) struct ShadeJob<'a, 'k, const GC: u8> {
    pub k: &'a Kernel<'k>,
    pub bp: &'a BrickPass<'k>,
    pub buf: &'a mut Samples,
    pub cache: &'a mut GradCache,
    pub memo: &'a mut CellMemo,
    pub c: &'a mut Counters,
}

impl<const GC: u8> crate::simd::WithSimd for ShadeJob<'_, '_, GC> {
    type Output = ();
    #[inline(always)]
    fn with<S: Simd>(self, s: S) {
        shade::<S, GC>(s, self.k, self.bp, self.buf, self.cache, self.memo, self.c);
    }
}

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
    // The brick cache, unless this chunk's samples are too sparse for it.
    let mut cached = GC == GC_BRICK;
    if lanes_shade.is_some() && GC == GC_BRICK {
        let t0 = crate::simd::cycles();
        match cache.fill(s, data, &bp.window, &bp.tables, k.filter, buf) {
            Some(n) => c.gradients_computed += n,
            None => {
                cached = false;
                c.chunks_uncached += 1;
            }
        }
        c.stage_cycles[4] += crate::simd::cycles() - t0;
    }
    let n_all = n_all.min(super::march::CHUNK);
    let mut i = 0;
    while i < n_all {
        let n = S::LANES.min(n_all - i);
        let m = s.m_first(n);
        let l = key_cell(s, s.i_load(&buf.key[i..]));
        let f = [
            s.f_load(&buf.fx[i..]),
            s.f_load(&buf.fy[i..]),
            s.f_load(&buf.fz[i..]),
        ];
        let val = s.f_load(&buf.val[i..]);
        let mut rgb = match k.mode {
            ClassifyMode::Post => sample::color_post(s, k.lut, val),
            ClassifyMode::Pre => {
                let v = sample::corners(s, data, &bp.window, &bp.tables, &l, m);
                sample::color_pre(s, k.lut, &v, &f, val, m)
            }
        };
        if let Some(lab) = k.labels {
            rgb = label_lanes(s, lab, bp.base, buf, i, n, rgb);
        }
        if let Some((lsh, spec)) = &lanes_shade {
            let g = match GC {
                GC_BRICK if cached => {
                    c.gradients_cached += 8 * n as u64;
                    cache.interpolate(s, &l, &f)
                }
                GC_CELL => cell_gradients(s, k, bp, buf, memo, i, n, &l, &f, c),
                // No cache, or a sparse chunk with the brick cache.
                _ => {
                    c.gradients_computed += 8 * n as u64;
                    corner_gradients(s, k, bp, &l, &f, m)
                }
            };
            let (shaded, factor) = sample::shade(s, lsh, spec, rgb, g);
            rgb = shaded;
            if let Some(f) = factor {
                // The gradient opacity lowers the sample's opacity (stage 4 composites with it).
                let a = s.f_load(&buf.alpha[i..]);
                s.f_store(a * f, &mut buf.alpha[i..]);
            }
        }
        s.f_store(rgb[0], &mut buf.r[i..]);
        s.f_store(rgb[1], &mut buf.g[i..]);
        s.f_store(rgb[2], &mut buf.b[i..]);
        i += n;
    }
}

/// The labels of samples `i .. i + n` of `buf`: per lane, [`crate::labels::LabelLook::sample`] (the
/// reference's scalar code), which lowers `buf.alpha` and returns the colours.
#[inline(always)]
fn label_lanes<S: Simd>(
    s: S,
    lab: &crate::labels::LabelLook,
    base: [i32; 3],
    buf: &mut Samples,
    i: usize,
    n: usize,
    rgb: [S::F; 3],
) -> [S::F; 3] {
    let mut lr = [s.f_lanes(rgb[0]), s.f_lanes(rgb[1]), s.f_lanes(rgb[2])];
    for j in 0..n {
        let e = i + j;
        let key = buf.key[e];
        let c = [key & 31, (key >> 5) & 31, (key >> 10) & 31];
        let c = [base[0] + c[0], base[1] + c[1], base[2] + c[2]];
        let f = [buf.fx[e], buf.fy[e], buf.fz[e]];
        let (col, a) = lab.sample(c, f, [lr[0][j], lr[1][j], lr[2][j]], buf.alpha[e]);
        lr[0][j] = col[0];
        lr[1][j] = col[1];
        lr[2][j] = col[2];
        buf.alpha[e] = a;
    }
    [s.f_load(&lr[0]), s.f_load(&lr[1]), s.f_load(&lr[2])]
}

/// Gradients with the per-cell cache: a sample whose ray's last shaded sample lay in the same cell reuses that
/// cell's corner gradients; the others' eight corners are computed, in lanes over them (compacted), and kept.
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
    // Per lane, its corner gradients in `table` (filled from the memo for hits, computed for misses).
    let mut table = [[[0f32; MAX_LANES]; 3]; 8];
    let mut misses = 0u32;
    for j in 0..n {
        let key = e.key[i + j];
        let (ray, cell) = (key_ray(key), key & CELL_MASK);
        if memo.cell[ray] == cell {
            for q in 0..8 {
                for a in 0..3 {
                    table[q][a][j] = memo.g[ray * 24 + q * 3 + a];
                }
            }
        } else {
            misses |= 1 << j;
        }
    }
    let nm = misses.count_ones() as usize;
    c.gradients_computed += 8 * nm as u64;
    c.gradients_cached += 8 * (n - nm) as u64;
    if nm > 0 {
        // The missing cells, compacted to the first lanes.
        let mm = s.m_from_bits(misses);
        let plan = s.compress_plan(mm);
        let lc = [
            s.i_compress_by(plan, l[0]),
            s.i_compress_by(plan, l[1]),
            s.i_compress_by(plan, l[2]),
        ];
        let data = k.bricks.storage();
        let mut lanes = [0usize; MAX_LANES];
        let mut bits = misses;
        for slot in lanes.iter_mut().take(nm) {
            *slot = bits.trailing_zeros() as usize;
            bits &= bits - 1;
        }
        let g8 = sample::cell_corner_gradients(
            s,
            data,
            &bp.window,
            &bp.tables,
            k.filter,
            &lc,
            s.m_first(nm),
        );
        for q in 0..8 {
            for a in 0..3 {
                let computed = s.f_lanes(g8[a][q]);
                for (t, &j) in lanes[..nm].iter().enumerate() {
                    table[q][a][j] = computed[t];
                }
            }
        }
        // The memo keeps each ray's newest cell (a later sample of the same ray in this batch overwrites it).
        for &j in &lanes[..nm] {
            let key = e.key[i + j];
            let ray = key_ray(key);
            memo.cell[ray] = key & CELL_MASK;
            for q in 0..8 {
                for a in 0..3 {
                    memo.g[ray * 24 + q * 3 + a] = table[q][a][j];
                }
            }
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

/// Gradients without a cache: the eight corners' gradients computed for every sample (from the 4³ voxels
/// they share), interpolated.
#[inline(always)]
pub(crate) fn corner_gradients<S: Simd>(
    s: S,
    k: &Kernel,
    bp: &BrickPass,
    l: &[S::I; 3],
    f: &[S::F; 3],
    m: S::M,
) -> [S::F; 3] {
    let data = k.bricks.storage();
    let g8 = sample::cell_corner_gradients(s, data, &bp.window, &bp.tables, k.filter, l, m);
    [
        sample::trilerp::<S>(&g8[0], f),
        sample::trilerp::<S>(&g8[1], f),
        sample::trilerp::<S>(&g8[2], f),
    ]
}
