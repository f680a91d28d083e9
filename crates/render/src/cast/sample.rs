//! Sampling in SIMD lanes: sample positions, a cell's corners, trilinear interpolation, the classification
//! lookups, gradients at grid points and shading.
//!
//! Each function computes, lane by lane, exactly the IEEE operations of its scalar counterpart in
//! [`crate::kernel`] and [`crate::gradient`], in the same order, so that every backend gives the reference
//! image bit for bit. Lanes outside the mask a function is given compute garbage that nobody reads (their
//! gathers read nothing or read clamped, valid memory).

use crate::gradient::GradientFilter;
use crate::simd::Simd;
use crate::tf::Lut;
use brickcast_volume::{BrickWindow, WINDOW_EDGE};

/// `2^-24`: the weight of one fraction bit kept from a fixed-point position (see [`crate::kernel::weights_of`]).
pub(crate) const FRACTION_UNIT: f32 = 1.0 / (1u32 << 24) as f32;

/// `a + (b − a)·t`.
#[inline(always)]
fn lerp<S: Simd>(a: S::F, b: S::F, t: S::F) -> S::F {
    a + (b - a) * t
}

/// Trilinear interpolation of corner values (corner `i` at offset `(i & 1, i >> 1 & 1, i >> 2 & 1)`).
#[inline(always)]
pub(crate) fn trilerp<S: Simd>(v: &[S::F; 8], f: &[S::F; 3]) -> S::F {
    let x00 = lerp::<S>(v[0], v[1], f[0]);
    let x10 = lerp::<S>(v[2], v[3], f[0]);
    let x01 = lerp::<S>(v[4], v[5], f[0]);
    let x11 = lerp::<S>(v[6], v[7], f[0]);
    let y0 = lerp::<S>(x00, x10, f[1]);
    let y1 = lerp::<S>(x01, x11, f[1]);
    lerp::<S>(y0, y1, f[2])
}

/// Low and high `u16` of gathered pairs.
#[inline(always)]
fn split<S: Simd>(s: S, p: S::I) -> (S::I, S::I) {
    (p & s.i_splat(0xffff), s.i_shr::<16>(p))
}

/// `t[o + i]` per active lane, zero-extended: a pair read, taking the high half for the storage's last element
/// (where a pair starting there would run past the end).
#[inline(always)]
pub(crate) fn gather_u16<S: Simd>(s: S, t: &[u16], o: usize, i: S::I, m: S::M) -> S::I {
    let last = i32::try_from(t.len() - 1 - o).unwrap_or(i32::MAX);
    let at_last = s.i_eq(i, s.i_splat(last));
    let p = s.gather_u16x2(t, o, i - s.i_select(at_last, s.i_splat(1), s.i_splat(0)), m);
    let (lo, hi) = split(s, p);
    s.i_select(at_last, hi, lo)
}

/// What the gradient reads of one brick pass need beyond its window: the window's offset tables as gather
/// indices, and whether the brick's reads of several voxels at once stay inside the storage (a gather clamps
/// such a read whole, which shifts it: see the [`Simd`] invariants). Built once per brick pass.
///
/// # Invariants
/// - `offsets[a]` is the window's table of axis `a` (`ox`, `oy`, `oz`) as `u32`, indexed by local `l + 1`.
/// - `rows_fit` holds only if every four-voxel row read of [`cell_corner_gradients`] lies in the storage.
/// - `pairs_fit` holds only if every pair read of [`gradients`]' interior path lies in the storage.
/// - `window_pairs_fit` holds only if a pair read starting at any voxel of the window lies in the storage.
pub(crate) struct WindowTables {
    pub offsets: [[u32; WINDOW_EDGE]; 3],
    pub rows_fit: bool,
    pub pairs_fit: bool,
    pub window_pairs_fit: bool,
}

/// The tables of window `w` into a storage of `len` voxels.
pub(crate) fn window_tables(w: &BrickWindow, len: usize) -> WindowTables {
    let o = w.origin as i64;
    // The row reads start at least at local x −1 (table index 1, less one) in the rows of local y and z −1,
    // and reach at most local 33 on every axis plus three (the tables grow with the local coordinate): only
    // the storage's first and last bricks can have reads that leave it.
    let first = o + w.ox[1] as i64 - 1 + w.oy[0] as i64 + w.oz[0] as i64;
    let last = o + [w.ox, w.oy, w.oz]
        .map(|t| t[WINDOW_EDGE - 1] as i64)
        .iter()
        .sum::<i64>();
    let reach = last + 3;
    WindowTables {
        offsets: [w.ox, w.oy, w.oz].map(|t| t.map(|v| v as u32)),
        rows_fit: first >= 0 && reach < len as i64,
        // The interior pair reads end one voxel past their stencil's last (the brick's last voxel at most, so
        // the next brick's first): inside the storage unless this is its last brick.
        pairs_fit: w.origin + brickcast_volume::BRICK_VOXELS < len,
        // The window's farthest voxel is its last on every axis.
        window_pairs_fit: last + 1 < len as i64,
    }
}

/// Stored values at the eight corners of the cells at brick-local `l` (each `0 ..= 31` in active lanes), in
/// the brick of window `w` and tables `tables`.
#[inline(always)]
pub(crate) fn corners<S: Simd>(
    s: S,
    data: &[u16],
    w: &BrickWindow,
    tables: &WindowTables,
    l: &[S::I; 3],
    m: S::M,
) -> [S::I; 8] {
    let rel = l[0] + s.i_shl::<5>(l[1]) + s.i_shl::<10>(l[2]);
    let edge = s.i_splat(31);
    // (Signed comparisons: active lanes' coordinates are not negative.)
    let inner = s.i_lt(l[0], edge) & s.i_lt(l[1], edge) & s.i_lt(l[2], edge);
    let o = w.origin;
    // The +1 neighbours of cells at the brick's far faces lie in the next brick (or, at the volume's end, are
    // the cell's own voxels).
    let dx = s.i_select(s.i_eq(l[0], edge), s.i_splat(w.step31[0]), s.i_splat(1));
    let dy = s.i_select(s.i_eq(l[1], edge), s.i_splat(w.step31[1]), s.i_splat(32));
    let dz = s.i_select(s.i_eq(l[2], edge), s.i_splat(w.step31[2]), s.i_splat(1024));
    if tables.pairs_fit || s.m_bits(m & !inner) == 0 {
        // x neighbours paired in one read, from the four (y, z) corners wherever they lie: exact for the lanes
        // off the x face. Lanes on it (a cell at x 31: some lane of most vectors of sixteen) read their x + 1
        // corners on their own. A pair read starting at a brick's last voxel ends at most at the next brick's
        // first (`pairs_fit`); with every cell inside the brick, none starts there.
        let (v0, v1) = split(s, s.gather_u16x2(data, o, rel, m));
        let (v2, v3) = split(s, s.gather_u16x2(data, o, rel + dy, m));
        let (v4, v5) = split(s, s.gather_u16x2(data, o, rel + dz, m));
        let (v6, v7) = split(s, s.gather_u16x2(data, o, rel + dy + dz, m));
        let xf = s.i_eq(l[0], edge) & m;
        if s.m_bits(xf) == 0 {
            return [v0, v1, v2, v3, v4, v5, v6, v7];
        }
        let r = rel + dx;
        let x1 = [
            split(s, s.gather_u16x2(data, o, r, xf)).0,
            split(s, s.gather_u16x2(data, o, r + dy, xf)).0,
            split(s, s.gather_u16x2(data, o, r + dz, xf)).0,
            split(s, s.gather_u16x2(data, o, r + dy + dz, xf)).0,
        ];
        return [
            v0,
            s.i_select(xf, x1[0], v1),
            v2,
            s.i_select(xf, x1[1], v3),
            v4,
            s.i_select(xf, x1[2], v5),
            v6,
            s.i_select(xf, x1[3], v7),
        ];
    }
    // The storage's last brick, with a cell on a far face: every corner read on its own (a pair starting at its
    // last voxel would run past the storage's end, and the gather's clamp would shift it).
    [
        gather_u16(s, data, o, rel, m),
        gather_u16(s, data, o, rel + dx, m),
        gather_u16(s, data, o, rel + dy, m),
        gather_u16(s, data, o, rel + dx + dy, m),
        gather_u16(s, data, o, rel + dz, m),
        gather_u16(s, data, o, rel + dx + dz, m),
        gather_u16(s, data, o, rel + dy + dz, m),
        gather_u16(s, data, o, rel + dx + dy + dz, m),
    ]
}

/// The corners as floats and their range `(min, max)`.
#[inline(always)]
pub(crate) fn corner_floats<S: Simd>(s: S, v: &[S::I; 8]) -> ([S::F; 8], S::F, S::F) {
    let mut vf = [s.f_splat(0.0); 8];
    for i in 0..8 {
        vf[i] = s.i_to_f(v[i]);
    }
    // Pairwise, as the scalar `corner_range`.
    let mn = s.f_min(
        s.f_min(s.f_min(vf[0], vf[1]), s.f_min(vf[2], vf[3])),
        s.f_min(s.f_min(vf[4], vf[5]), s.f_min(vf[6], vf[7])),
    );
    let mx = s.f_max(
        s.f_max(s.f_max(vf[0], vf[1]), s.f_max(vf[2], vf[3])),
        s.f_max(s.f_max(vf[4], vf[5]), s.f_max(vf[6], vf[7])),
    );
    (vf, mn, mx)
}

/// Post-classification: the interpolated value clamped to the corners' range (what the colour lookup needs
/// again) and its opacity.
#[inline(always)]
pub(crate) fn classify_post<S: Simd>(
    s: S,
    lut: &Lut,
    vf: &[S::F; 8],
    mn: S::F,
    mx: S::F,
    f: &[S::F; 3],
) -> (S::F, S::F) {
    let v = s.f_min(s.f_max(trilerp::<S>(vf, f), mn), mx);
    let x = v - s.f_splat(lut.lo as f32);
    let i = s.f_to_i(x);
    let fr = x - s.i_to_f(i);
    let (a0, a1) = s.gather_f32x2(&lut.alpha, i);
    (v, lerp::<S>(a0, a1, fr))
}

/// Post-classification colour of value `v` (as [`classify_post`] returned it).
#[inline(always)]
pub(crate) fn color_post<S: Simd>(s: S, lut: &Lut, v: S::F) -> [S::F; 3] {
    let x = v - s.f_splat(lut.lo as f32);
    let i = s.f_to_i(x);
    let fr = x - s.i_to_f(i);
    // Entries i and i + 1, interleaved: r0 g0 b0 r1 g1 b1.
    let c = s.gather_f32x6(&lut.rgb, s.i_shl::<1>(i) + i);
    [
        lerp::<S>(c[0], c[3], fr),
        lerp::<S>(c[1], c[4], fr),
        lerp::<S>(c[2], c[5], fr),
    ]
}

/// Pre-classification opacity: the corners' opacities, interpolated.
#[inline(always)]
pub(crate) fn classify_pre<S: Simd>(
    s: S,
    lut: &Lut,
    v: &[S::I; 8],
    f: &[S::F; 3],
    m: S::M,
) -> S::F {
    let lo = s.i_splat(lut.lo as i32);
    let mut al = [s.f_splat(0.0); 8];
    for i in 0..8 {
        al[i] = s.gather_f32(&lut.alpha, v[i] - lo, m);
    }
    trilerp::<S>(&al, f)
}

/// Pre-classification colour: the corners' opacity-weighted colours, interpolated, over the opacity `a`.
#[inline(always)]
pub(crate) fn color_pre<S: Simd>(
    s: S,
    lut: &Lut,
    v: &[S::I; 8],
    f: &[S::F; 3],
    a: S::F,
    m: S::M,
) -> [S::F; 3] {
    let lo = s.i_splat(lut.lo as i32);
    let zero = s.f_splat(0.0);
    let mut idx = [s.i_splat(0); 8];
    let mut al = [zero; 8];
    for i in 0..8 {
        idx[i] = v[i] - lo;
        al[i] = s.gather_f32(&lut.alpha, idx[i], m);
    }
    let mut out = [zero; 3];
    for ch in 0..3 {
        let mut w = [zero; 8];
        for i in 0..8 {
            let at = s.i_shl::<1>(idx[i]) + idx[i] + s.i_splat(ch as i32);
            w[i] = s.gather_f32(&lut.rgb, at, m) * al[i];
        }
        out[ch] = trilerp::<S>(&w, f) / a;
    }
    out
}

/// Sobel or Neumann from the 3³ neighbourhood `n[dz · 9 + dy · 3 + dx]` (offsets −1, 0, +1), in the operation
/// order of the scalar `combine27`.
#[inline(always)]
pub(crate) fn combine27<S: Simd>(s: S, n: &[S::F; 27], filter: GradientFilter) -> [S::F; 3] {
    // d[a][b]: the central difference along the axis at the other two axes' offsets a, b (n[z][y][x]).
    let zero = s.f_splat(0.0);
    let mut dx = [[zero; 3]; 3];
    let mut dy = [[zero; 3]; 3];
    let mut dz = [[zero; 3]; 3];
    for a in 0..3 {
        for b in 0..3 {
            dx[a][b] = n[a * 9 + b * 3 + 2] - n[a * 9 + b * 3];
            dy[a][b] = n[a * 9 + 6 + b] - n[a * 9 + b];
            dz[a][b] = n[18 + a * 3 + b] - n[a * 3 + b];
        }
    }
    let (w, norm) = crate::gradient::line_weights(filter);
    let w = [s.f_splat(w[0]), s.f_splat(w[1]), s.f_splat(w[2])];
    let norm = s.f_splat(norm);
    [
        combine3::<S>(&dx, &w, norm),
        combine3::<S>(&dy, &w, norm),
        combine3::<S>(&dz, &w, norm),
    ]
}

/// One component of [`combine27`]: centre line, edge lines, corner lines, weighted.
#[inline(always)]
fn combine3<S: Simd>(d: &[[S::F; 3]; 3], w: &[S::F; 3], norm: S::F) -> S::F {
    let edges = d[0][1] + d[2][1] + d[1][0] + d[1][2];
    let corners = d[0][0] + d[0][2] + d[2][0] + d[2][2];
    (w[0] * d[1][1] + w[1] * edges + w[2] * corners) / norm
}

/// The low `u16` of the pair at `o + rel + d`, as a float (a neighbour read inside the brick).
#[inline(always)]
fn pair_at<S: Simd>(s: S, data: &[u16], o: usize, rel: S::I, d: i32, m: S::M) -> (S::F, S::F) {
    let (a, b) = split(s, s.gather_u16x2(data, o, rel + s.i_splat(d), m));
    (s.i_to_f(a), s.i_to_f(b))
}

/// Gradients (stored units per voxel, voxel axes) at the grid points `g` (brick-local, each `0 ..= 32`) of the
/// brick of window `w`, as [`crate::gradient::gradient_at`] computes them.
#[inline(always)]
pub(crate) fn gradients<S: Simd>(
    s: S,
    data: &[u16],
    w: &BrickWindow,
    tables: &WindowTables,
    filter: GradientFilter,
    g: &[S::I; 3],
    m: S::M,
) -> [S::F; 3] {
    let o = w.origin;
    let one = s.i_splat(1);
    let thirty = s.i_splat(30);
    let interior =
        s.i_lt_u(g[0] - one, thirty) & s.i_lt_u(g[1] - one, thirty) & s.i_lt_u(g[2] - one, thirty);
    let zero = s.f_splat(0.0);
    // (Not in the storage's last brick, where the gathers' clamp would shift the last pair.)
    if tables.pairs_fit && s.m_bits(m & !interior) == 0 {
        // Every stencil inside the brick: neighbours at constant strides.
        let rel = g[0] + s.i_shl::<5>(g[1]) + s.i_shl::<10>(g[2]);
        if filter == GradientFilter::Central {
            let half = s.f_splat(0.5);
            let (xm, _) = pair_at(s, data, o, rel, -1, m);
            let (xp, _) = pair_at(s, data, o, rel, 1, m);
            let (ym, _) = pair_at(s, data, o, rel, -32, m);
            let (yp, _) = pair_at(s, data, o, rel, 32, m);
            let (zm, _) = pair_at(s, data, o, rel, -1024, m);
            let (zp, _) = pair_at(s, data, o, rel, 1024, m);
            return [(xp - xm) * half, (yp - ym) * half, (zp - zm) * half];
        }
        let mut n = [zero; 27];
        for dz in 0..3 {
            for dy in 0..3 {
                let row = (dy as i32 - 1) * 32 + (dz as i32 - 1) * 1024;
                let (a, b) = pair_at(s, data, o, rel, row - 1, m);
                let (c, _) = pair_at(s, data, o, rel, row + 1, m);
                n[dz * 9 + dy * 3] = a;
                n[dz * 9 + dy * 3 + 1] = b;
                n[dz * 9 + dy * 3 + 2] = c;
            }
        }
        return combine27(s, &n, filter);
    }
    // Some stencil reaches a neighbour brick: offsets per axis from the window's tables (local g + d − 1 is
    // table index g + d). A register lookup in the table's 32 entries from d serves g ≤ 31; g = 32 (the next
    // brick's first voxel) takes entry 32 + d.
    let mut off = [[s.i_splat(0); 3]; 3];
    let last = s.i_splat(EDGE_POINT);
    for a in 0..3 {
        let at_last = s.i_eq(g[a], last);
        for d in 0..3 {
            let t = &tables.offsets[a];
            off[a][d] = s.i_select(
                at_last,
                s.i_splat(t[EDGE_POINT as usize + d] as i32),
                s.table32(window32(t, d), g[a]),
            );
        }
    }
    // Pair reads (the low half kept) where none can reach past the storage's last voxel.
    let fits = tables.window_pairs_fit;
    if filter == GradientFilter::Central {
        let half = s.f_splat(0.5);
        let xm = read_at(s, data, o, fits, &off, 0, 1, 1, m);
        let xp = read_at(s, data, o, fits, &off, 2, 1, 1, m);
        let ym = read_at(s, data, o, fits, &off, 1, 0, 1, m);
        let yp = read_at(s, data, o, fits, &off, 1, 2, 1, m);
        let zm = read_at(s, data, o, fits, &off, 1, 1, 0, m);
        let zp = read_at(s, data, o, fits, &off, 1, 1, 2, m);
        return [(xp - xm) * half, (yp - ym) * half, (zp - zm) * half];
    }
    let mut n = [zero; 27];
    // Per lane, whether voxels x and x + 1 are neighbours in storage (else x − 1 and x are, unless the
    // volume's end folds the three onto fewer voxels).
    let one = s.i_splat(1);
    let c12 = s.i_eq(off[0][2], off[0][1] + one);
    let c01 = s.i_eq(off[0][1], off[0][0] + one);
    if fits && s.m_bits(m & !(c01 | c12)) == 0 {
        // Each stencil row's three voxels in two reads: a pair for the two neighbours in storage, and the
        // third on its own.
        let pair = s.i_select(c12, off[0][1], off[0][0]);
        let third = s.i_select(c12, off[0][0], off[0][2]);
        for z in 0..3 {
            for y in 0..3 {
                let row = off[1][y] + off[2][z];
                let (a, b) = split(s, s.gather_u16x2(data, o, row + pair, m));
                let c = split(s, s.gather_u16x2(data, o, row + third, m)).0;
                let at = z * 9 + y * 3;
                n[at] = s.i_to_f(s.i_select(c12, c, a));
                n[at + 1] = s.i_to_f(s.i_select(c12, a, b));
                n[at + 2] = s.i_to_f(s.i_select(c12, b, c));
            }
        }
        return combine27(s, &n, filter);
    }
    for z in 0..3 {
        for y in 0..3 {
            for x in 0..3 {
                n[z * 9 + y * 3 + x] = read_at(s, data, o, fits, &off, x, y, z, m);
            }
        }
    }
    combine27(s, &n, filter)
}

/// The brick-local coordinate of a brick's last grid point (the next brick's first voxel).
const EDGE_POINT: i32 = 32;

/// The 32 entries of a window table from index `d` (at most `WINDOW_EDGE − 32`).
#[inline(always)]
fn window32(t: &[u32; brickcast_volume::WINDOW_EDGE], d: usize) -> &[u32; 32] {
    const { assert!(brickcast_volume::WINDOW_EDGE >= 32 + 3) };
    t[d..d + 32]
        .try_into()
        .unwrap_or_else(|_| unreachable!("a window table has 32 entries from every d ≤ 3"))
}

/// True for the rows `(dy, dz)` of a cell's 4³ block that its corners' gradients never read: with central
/// differences, the four at the block's edges in both y and z (a quarter of the reads, each its own cache
/// line; they stay zero).
#[inline(always)]
fn unread_row(central: bool, dy: usize, dz: usize) -> bool {
    central && (dy == 0 || dy == 3) && (dz == 0 || dz == 3)
}

/// The gradients at the eight corners of the cells at brick-local `l` (each `0 ..= 31`) of the brick of window
/// `w`, as [`gradients`] computes them at those grid points, from the 4³ voxels their stencils share: sixteen
/// rows of four (twelve for central differences), each row one 64-bit read (27 reads per corner otherwise).
/// `g[a][q]` is component `a` at corner `q` (offset `(q & 1, q >> 1 & 1, q >> 2 & 1)`).
#[inline(always)]
pub(crate) fn cell_corner_gradients<S: Simd>(
    s: S,
    data: &[u16],
    w: &BrickWindow,
    tables: &WindowTables,
    filter: GradientFilter,
    l: &[S::I; 3],
    m: S::M,
) -> [[S::F; 8]; 3] {
    let o = w.origin;
    // Per axis, the offsets of local `l − 1 + d` (table index `l + d`), d = 0..4: `l` is below 32, so each d
    // reads a 32-entry window of the table (a register lookup, not a gather). Inactive lanes get some entry;
    // every read below is masked.
    let mut off = [[s.i_splat(0); 4]; 3];
    for a in 0..3 {
        for d in 0..4 {
            off[a][d] = s.table32(window32(&tables.offsets[a], d), l[a]);
        }
    }
    // A row's four voxels read from local x `l − 1` onwards, where x `l` lies at `off[0][1]`: exact while the
    // four lie in one brick row.
    let x0 = off[0][1] - s.i_splat(1);
    let zero = s.f_splat(0.0);
    let central = filter == GradientFilter::Central;
    // v[dz][dy][dx]: the voxel at local `l − 1 + d`.
    let mut v = [[[zero; 4]; 4]; 4];
    for dz in 0..4 {
        for dy in 0..4 {
            if unread_row(central, dy, dz) {
                continue;
            }
            let (p, q) = s.gather_u16x4(data, o, off[1][dy] + off[2][dz] + x0, m);
            let (a, b) = split(s, p);
            let (c, d) = split(s, q);
            v[dz][dy] = [s.i_to_f(a), s.i_to_f(b), s.i_to_f(c), s.i_to_f(d)];
        }
    }
    // Lanes whose voxel `dx` lies elsewhere (the brick's x faces, the volume's ends: about one lane in ten)
    // read it on their own, scalar reads set into the lane: a gather for them would cost as much as for all
    // sixteen lanes.
    let mut fix = [0u32; 4];
    for dx in [0, 2, 3] {
        fix[dx] = s.m_bits(!s.i_eq(off[0][dx], x0 + s.i_splat(dx as i32)) & m);
    }
    // In a brick whose row reads could leave the storage (its first and last), the gathers' clamp shifts
    // them: there every voxel of every lane is read on its own.
    if !tables.rows_fit {
        fix = [s.m_bits(m); 4];
    }
    let mut fixing = fix[0] | fix[1] | fix[2] | fix[3];
    if fixing != 0 {
        // (No closure: it would compile without the backend's instruction set.)
        let ox = [
            s.i_lanes(off[0][0]),
            s.i_lanes(off[0][1]),
            s.i_lanes(off[0][2]),
            s.i_lanes(off[0][3]),
        ];
        let oy = [
            s.i_lanes(off[1][0]),
            s.i_lanes(off[1][1]),
            s.i_lanes(off[1][2]),
            s.i_lanes(off[1][3]),
        ];
        let oz = [
            s.i_lanes(off[2][0]),
            s.i_lanes(off[2][1]),
            s.i_lanes(off[2][2]),
            s.i_lanes(off[2][3]),
        ];
        while fixing != 0 {
            let j = fixing.trailing_zeros() as usize;
            fixing &= fixing - 1;
            let lane = s.m_from_bits(1 << j);
            for dx in 0..4 {
                if fix[dx] & (1 << j) == 0 {
                    continue;
                }
                for dz in 0..4 {
                    for dy in 0..4 {
                        if unread_row(central, dy, dz) {
                            continue;
                        }
                        // In the storage by construction (the tables hold voxels of the volume).
                        let at = o as i64 + (ox[dx][j] + oy[dy][j] + oz[dz][j]) as i64;
                        debug_assert!(at >= 0 && (at as usize) < data.len());
                        let one = data.get(at as usize).copied().unwrap_or(0) as f32;
                        v[dz][dy][dx] = s.f_select(lane, s.f_splat(one), v[dz][dy][dx]);
                    }
                }
            }
        }
    }
    let mut g = [[zero; 8]; 3];
    for q in 0..8 {
        let (cx, cy, cz) = (q & 1, (q >> 1) & 1, (q >> 2) & 1);
        let r = if central {
            let half = s.f_splat(0.5);
            // (No closure: it would compile without the backend's instruction set.)
            [
                (v[cz + 1][cy + 1][cx + 2] - v[cz + 1][cy + 1][cx]) * half,
                (v[cz + 1][cy + 2][cx + 1] - v[cz + 1][cy][cx + 1]) * half,
                (v[cz + 2][cy + 1][cx + 1] - v[cz][cy + 1][cx + 1]) * half,
            ]
        } else {
            let mut n = [zero; 27];
            for dz in 0..3 {
                for dy in 0..3 {
                    for dx in 0..3 {
                        n[dz * 9 + dy * 3 + dx] = v[cz + dz][cy + dy][cx + dx];
                    }
                }
            }
            combine27(s, &n, filter)
        };
        for a in 0..3 {
            g[a][q] = r[a];
        }
    }
    g
}

/// The voxels [`gradients_row`] reads for the grid points `x0 .. x0 + LANES` (`x0 ≥ 1`): for `(dz, dy, dx)`
/// at `9dz + 3dy + dx`, the run of voxels `(x0 + dx − 1 + lane, gy + dy − 1, gz + dz − 1)`, where `row[dz][dy]`
/// is the storage index of voxel `(0, gy + dy − 1, gz + dz − 1)` (from the window's tables, so the rows may
/// lie in neighbour bricks); `None` when a run would leave `data`.
#[inline(always)]
pub(crate) fn run_voxels<S: Simd>(
    s: S,
    data: &[u16],
    row: &[[usize; 3]; 3],
    x0: usize,
) -> Option<[S::I; 27]> {
    debug_assert!(x0 >= 1);
    let mut starts = [0usize; 9];
    for (i, st) in starts.iter_mut().enumerate() {
        *st = row[i / 3][i % 3] + x0 - 1;
    }
    s.load_u16_rows(data, &starts)
}

/// Gradients at the grid points `(x0 + lane, gy, gz)` of a brick, for a run whose x stencils stay inside the
/// brick (every lane's x in `1 ..= 30`), from its neighbours' runs of consecutive voxels `v`
/// ([`run_voxels`]). Lanes past the run are not to be used.
#[inline(always)]
pub(crate) fn gradients_row<S: Simd>(s: S, v: &[S::I; 27], filter: GradientFilter) -> [S::F; 3] {
    // A macro, not a closure: a closure would be compiled outside the backend's instruction set.
    macro_rules! at {
        ($dz:literal, $dy:literal, $dx:literal) => {
            s.i_to_f(v[$dz * 9 + $dy * 3 + $dx])
        };
    }
    if filter == GradientFilter::Central {
        let half = s.f_splat(0.5);
        return [
            (at!(1, 1, 2) - at!(1, 1, 0)) * half,
            (at!(1, 2, 1) - at!(1, 0, 1)) * half,
            (at!(2, 1, 1) - at!(0, 1, 1)) * half,
        ];
    }
    let mut n = [s.f_splat(0.0); 27];
    for (o, &x) in n.iter_mut().zip(v) {
        *o = s.i_to_f(x);
    }
    combine27(s, &n, filter)
}

/// The voxel at table offsets `(x, y, z)` of `off` (per axis, the offsets of local g − 1, g, g + 1), as a float;
/// `fits` when a pair read from any voxel of the window stays in the storage (`window_pairs_fit` of
/// [`WindowTables`]): then a pair read keeps its low half.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn read_at<S: Simd>(
    s: S,
    data: &[u16],
    o: usize,
    fits: bool,
    off: &[[S::I; 3]; 3],
    x: usize,
    y: usize,
    z: usize,
    m: S::M,
) -> S::F {
    let at = off[0][x] + off[1][y] + off[2][z];
    let v = if fits {
        split(s, s.gather_u16x2(data, o, at, m)).0
    } else {
        gather_u16(s, data, o, at, m)
    };
    s.i_to_f(v)
}

/// Shading constants as lanes.
pub(crate) struct LaneShade<'a, S: Simd> {
    /// `m[i][j]` of the voxel-gradient-to-normal matrix.
    m: [[S::F; 3]; 3],
    light: [S::F; 3],
    ka: S::F,
    kd: S::F,
    /// `ka + kd`: the factor of a sample without a surface orientation.
    flat: S::F,
    /// Lighting on (off: the gradient opacity alone).
    lit: bool,
    /// `1 / min_gradient` in normal units, when positive.
    fade: Option<S::F>,
    /// The gradient opacity's table and its index scale.
    gop: Option<(&'a [f32], S::F)>,
}

impl<'a, S: Simd> LaneShade<'a, S> {
    /// The lanes of `p`.
    #[inline(always)]
    pub fn new(s: S, p: &'a crate::kernel::ShadeParams) -> Self {
        let c = [
            p.ncol[0].to_array(),
            p.ncol[1].to_array(),
            p.ncol[2].to_array(),
        ];
        let mut m = [[s.f_splat(0.0); 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                // `ncol[j]` holds column j: lane i is row i.
                m[i][j] = s.f_splat(c[j][i]);
            }
        }
        Self {
            m,
            light: [
                s.f_splat(p.light[0]),
                s.f_splat(p.light[1]),
                s.f_splat(p.light[2]),
            ],
            ka: s.f_splat(p.ka),
            kd: s.f_splat(p.kd),
            flat: s.f_splat(p.ka + p.kd),
            lit: p.lit,
            fade: if p.fade > 0.0 {
                Some(s.f_splat(p.fade))
            } else {
                None
            },
            gop: match &p.gop {
                Some(g) => Some((&g.table[..], s.f_splat(g.scale))),
                None => None,
            },
        }
    }
}

/// Blinn–Phong with a headlight of colour `rgb` with the (interpolated) gradient `g`, and the gradient
/// opacity factor when there is one, as [`crate::kernel::Kernel::shade_gradient`] (the same operations per
/// lane; where it branches, the lanes compute both sides and select).
#[inline(always)]
pub(crate) fn shade<S: Simd>(
    s: S,
    p: &LaneShade<S>,
    spec: &[f32],
    rgb: [S::F; 3],
    g: [S::F; 3],
) -> ([S::F; 3], Option<S::F>) {
    let m = &p.m;
    // Row i: n[i][2]·g2 + (n[i][1]·g1 + n[i][0]·g0), the packed scalar order.
    let w = [
        m[0][2] * g[2] + (m[0][1] * g[1] + m[0][0] * g[0]),
        m[1][2] * g[2] + (m[1][1] * g[1] + m[1][0] * g[0]),
        m[2][2] * g[2] + (m[2][1] * g[1] + m[2][0] * g[0]),
    ];
    let len2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
    let len = s.f_sqrt(len2);
    // Matches, not `Option::map`: a closure would be compiled outside the backend's instruction set.
    let factor = match p.gop {
        Some((table, scale)) => {
            let x = s.f_min(len * scale, s.f_splat(crate::kernel::GOP_STEPS as f32));
            let i = s.f_to_i(x);
            let (f0, f1) = s.gather_f32x2(table, i);
            Some(lerp::<S>(f0, f1, x - s.i_to_f(i)))
        }
        None => None,
    };
    if !p.lit {
        return (rgb, factor);
    }
    let flat = s.f_lt(len2, s.f_splat(1e-12));
    let l = &p.light;
    let ndl = s.f_abs((w[0] * l[0] + w[1] * l[1] + w[2] * l[2]) / len);
    let ndl = s.f_min(ndl, s.f_splat(1.0));
    let diffuse = p.ka + p.kd * ndl;
    let x = ndl * s.f_splat(crate::kernel::SPEC_STEPS as f32);
    let i = s.f_to_i(x);
    let (s0, s1) = s.gather_f32x2(spec, i);
    let sp = lerp::<S>(s0, s1, x - s.i_to_f(i));
    let unlit = [rgb[0] * p.flat, rgb[1] * p.flat, rgb[2] * p.flat];
    let mut out = [
        rgb[0] * diffuse + sp,
        rgb[1] * diffuse + sp,
        rgb[2] * diffuse + sp,
    ];
    if let Some(fade) = p.fade {
        // A weak gradient's direction is noise: fade towards the unshaded colour.
        let wgt = len * fade;
        let weak = s.f_lt(wgt, s.f_splat(1.0));
        for c in 0..3 {
            out[c] = s.f_select(weak, unlit[c] + (out[c] - unlit[c]) * wgt, out[c]);
        }
    }
    (
        [
            s.f_select(flat, unlit[0], out[0]),
            s.f_select(flat, unlit[1], out[1]),
            s.f_select(flat, unlit[2], out[2]),
        ],
        factor,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradient::gradient_at;
    use crate::simd::{Isa, Scalar};
    use brickcast_volume::BrickAccess;

    /// Runs the generic check `$check` with the scalar backend and every vector backend the CPU has (the
    /// others reported as skipped).
    macro_rules! on_every_backend {
        ($check:ident) => {
            $check(Scalar);
            crate::simd::tests::with_backends(|ok| {
                #[cfg(target_arch = "x86_64")]
                {
                    if ok(Isa::Avx2) {
                        $check(crate::simd::Avx2::detect().unwrap());
                    }
                    if ok(Isa::Avx512) {
                        $check(crate::simd::Avx512::detect().unwrap());
                    }
                }
                #[cfg(not(target_arch = "x86_64"))]
                let _ = ok;
            });
        };
    }

    const FILTERS: [GradientFilter; 3] = [
        GradientFilter::Central,
        GradientFilter::Sobel,
        GradientFilter::Neumann,
    ];

    /// Calls `f` for every brick of three test volumes (sizes a multiple of 32, which put cells next to the
    /// storage's last voxel, and odd ones, which leave partial bricks) with the brick's access, window, window
    /// tables, first voxel, the brick-local points whose every coordinate is one of `near` that lie inside
    /// the volume, and a name for failures.
    fn for_each_brick(
        near: &[i32],
        mut f: impl FnMut(&BrickAccess, &BrickWindow, &WindowTables, [i32; 3], &[[i32; 3]], &str),
    ) {
        for dims in [[64usize, 32, 64], [45, 37, 66], [33, 2, 32]] {
            let v = brickcast_testing::volume_from_fn(dims, |x, y, z| {
                (x * 37.0 + y * y * 1.3 + z * x * 0.7 + (y * 0.9).sin() * 200.0) % 4000.0
            });
            let bricks = BrickAccess::new(v.bricks());
            for b in 0..v.bricks().brick_count() {
                let w = bricks.window(b).expect("a small volume's window");
                let base = v.bricks().brick_coords(b).map(|c| (c * 32) as i32);
                let mut points = Vec::new();
                for &z in near {
                    for &y in near {
                        for &x in near {
                            let p = [x, y, z];
                            if (0..3).all(|a| base[a] + p[a] < dims[a] as i32) {
                                points.push(p);
                            }
                        }
                    }
                }
                f(
                    &bricks,
                    &w,
                    &window_tables(&w, bricks.storage().len()),
                    base,
                    &points,
                    &format!("{dims:?} brick {b}"),
                );
            }
        }
    }

    /// The points of `chunk` (at most `S::LANES`) as lanes of brick-local coordinates.
    fn lanes<S: Simd>(s: S, chunk: &[[i32; 3]]) -> [S::I; 3] {
        [0, 1, 2].map(|a| {
            let mut t = [0i32; crate::simd::MAX_LANES];
            for (j, c) in chunk.iter().enumerate() {
                t[j] = c[a];
            }
            s.i_load(&t)
        })
    }

    /// Asserts that lane `j` of `got` is [`gradient_at`] at `base + chunk[j] + p`, bit for bit, for every
    /// point of `chunk`.
    #[allow(clippy::too_many_arguments)]
    fn assert_gradient_at<S: Simd>(
        s: S,
        bricks: &BrickAccess,
        filter: GradientFilter,
        base: [i32; 3],
        chunk: &[[i32; 3]],
        p: [i32; 3],
        got: [S::F; 3],
        what: &str,
    ) {
        let got = got.map(|g| s.f_lanes(g));
        for (j, c) in chunk.iter().enumerate() {
            let at = [0, 1, 2].map(|a| base[a] + c[a] + p[a]);
            let want = gradient_at(bricks, filter, at[0], at[1], at[2]);
            assert_eq!(
                [got[0][j], got[1][j], got[2][j]].map(f32::to_bits),
                want.map(f32::to_bits),
                "{what} point {c:?} + {p:?} {filter:?}"
            );
        }
    }

    /// Every cell of every brick with local coordinates near a face (0, 1, 30 or 31 per axis), packed
    /// `S::LANES` to a vector: [`cell_corner_gradients`] equals [`gradient_at`] at the eight corners.
    fn corner_gradients_equal_gradient_at<S: Simd>(s: S) {
        for_each_brick(&[0, 1, 30, 31], |bricks, w, tables, base, cells, what| {
            for filter in FILTERS {
                for chunk in cells.chunks(S::LANES) {
                    let l = lanes(s, chunk);
                    let m = s.m_first(chunk.len());
                    let g = cell_corner_gradients(s, bricks.storage(), w, tables, filter, &l, m);
                    for q in 0..8 {
                        let p = [q & 1, q >> 1 & 1, q >> 2 & 1].map(|d| d as i32);
                        let got = [g[0][q], g[1][q], g[2][q]];
                        assert_gradient_at(s, bricks, filter, base, chunk, p, got, what);
                    }
                }
            }
        });
    }

    /// Every grid point of every brick with local coordinates near a face (0, 1, 2, 29, 30, 31 or 32 per
    /// axis), packed `S::LANES` to a vector, and the interior ones among them alone (the path of constant
    /// strides): [`gradients`] equals [`gradient_at`].
    fn grid_gradients_equal_gradient_at<S: Simd>(s: S) {
        for_each_brick(
            &[0, 1, 2, 29, 30, 31, 32],
            |bricks, w, tables, base, points, what| {
                let interior: Vec<[i32; 3]> = points
                    .iter()
                    .copied()
                    .filter(|g| g.iter().all(|&c| (1..=30).contains(&c)))
                    .collect();
                for filter in FILTERS {
                    for set in [points, &interior[..]] {
                        for chunk in set.chunks(S::LANES) {
                            let g = lanes(s, chunk);
                            let m = s.m_first(chunk.len());
                            let r = gradients(s, bricks.storage(), w, tables, filter, &g, m);
                            assert_gradient_at(s, bricks, filter, base, chunk, [0; 3], r, what);
                        }
                    }
                }
            },
        );
    }

    /// Regression (#11): grid points whose pair reads reach past the storage's last voxel (the gathers'
    /// clamp shifted them) and points on the bricks' faces, on every backend the CPU has.
    #[test]
    fn issue_11_grid_gradients_at_faces_and_storage_end() {
        on_every_backend!(grid_gradients_equal_gradient_at);
    }

    /// Regression (#11): cells whose row reads reach the storage's first or last voxels (the gathers' clamp
    /// shifted them) and cells at the bricks' x faces, on every backend the CPU has.
    #[test]
    fn issue_11_corner_gradients_at_faces_and_storage_end() {
        on_every_backend!(corner_gradients_equal_gradient_at);
    }
}
