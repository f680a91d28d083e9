//! Software projection of the visible octree nodes into a z-buffer (paper §5.3).
//!
//! [`project`] asks a [`Footprint`] — the camera's view of a box — where each visible node lands. Under an
//! orthographic view every node of one level has the same footprint up to translation, so [`Templates`] computes
//! the footprint of one node per level — a *template* — once per view and translates it to each node: the
//! paper's template projection. A footprint is the node's bounding box in screen space, dilated by
//! [`EPS_PIXELS`], with the depth of its nearest corner: conservative, since a ray that hits a node passes
//! through its box and enters it no earlier than the nearest corner's depth.

use crate::stats::node_origin;
use crate::{Classification, NodeState};
use brickcast_volume::BRICK;
use rayon::prelude::*;

/// Dilation of every footprint, in pixels: absorbs the rounding of template translation.
pub const EPS_PIXELS: f64 = 1e-3;
/// Depth margin subtracted from every footprint, in voxels (ray parameter units).
pub const EPS_DEPTH: f64 = 1e-3;

/// The affine map from voxel coordinates to screen `(u, v, depth)`: `u`, `v` in pixels (pixel centres at
/// integers), `depth` the ray parameter in voxel units.
#[derive(Clone, Copy, Debug)]
pub struct Projection {
    /// Linear part, rows `u`, `v`, `depth`.
    pub m: [[f64; 3]; 3],
    /// Translation.
    pub c: [f64; 3],
}

impl Projection {
    /// Screen coordinates of voxel point `p`.
    #[inline]
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let s = self.linear(p);
        [0, 1, 2].map(|r| s[r] + self.c[r])
    }
    /// The linear part alone: the screen offset of voxel offset `p`.
    #[inline]
    pub fn linear(&self, p: [f64; 3]) -> [f64; 3] {
        let m = &self.m;
        [0, 1, 2].map(|r| m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2])
    }
    /// The footprint of an axis-aligned box of edge `edge` voxels, relative to its lowest corner.
    pub fn template(&self, edge: f64) -> Template {
        let mut t = Template {
            u: [f64::INFINITY, f64::NEG_INFINITY],
            v: [f64::INFINITY, f64::NEG_INFINITY],
            depth: f64::INFINITY,
        };
        for c in 0..8 {
            let p = [
                (c & 1) as f64 * edge,
                ((c >> 1) & 1) as f64 * edge,
                ((c >> 2) & 1) as f64 * edge,
            ];
            let s = self.linear(p);
            t.u = [t.u[0].min(s[0]), t.u[1].max(s[0])];
            t.v = [t.v[0].min(s[1]), t.v[1].max(s[1])];
            t.depth = t.depth.min(s[2]);
        }
        t
    }
}

/// A footprint relative to the projected lowest corner of a box.
#[derive(Clone, Copy, Debug)]
pub struct Template {
    /// Range of `u` offsets, in pixels.
    pub u: [f64; 2],
    /// Range of `v` offsets, in pixels.
    pub v: [f64; 2],
    /// Offset of the nearest depth, in voxels.
    pub depth: f64,
}

/// A pixel rectangle, inclusive bounds; empty when `x0 > x1` or `y0 > y1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    /// First column.
    pub x0: i32,
    /// Last column.
    pub x1: i32,
    /// First row.
    pub y0: i32,
    /// Last row.
    pub y1: i32,
}

impl Rect {
    /// True when the rectangle holds no pixel.
    pub fn is_empty(&self) -> bool {
        self.x0 > self.x1 || self.y0 > self.y1
    }
    /// True when the two rectangles share a pixel.
    pub fn overlaps(&self, o: &Rect) -> bool {
        self.x0 <= o.x1 && o.x0 <= self.x1 && self.y0 <= o.y1 && o.y0 <= self.y1
    }
    /// True when pixel `(x, y)` is inside.
    #[inline]
    pub fn contains(&self, x: i32, y: i32) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }
}

impl Template {
    /// Pixels whose centre rays may hit the box whose lowest corner projects to `s`, clipped to the image,
    /// and the nearest depth.
    #[inline]
    pub fn place(&self, s: [f64; 3], width: usize, height: usize) -> (Rect, f32) {
        let r = Rect {
            x0: ceil_from_zero(s[0] + self.u[0] - EPS_PIXELS),
            x1: floor_below(s[0] + self.u[1] + EPS_PIXELS, width as f64 - 1.0),
            y0: ceil_from_zero(s[1] + self.v[0] - EPS_PIXELS),
            y1: floor_below(s[1] + self.v[1] + EPS_PIXELS, height as f64 - 1.0),
        };
        (r, (s[2] + self.depth - EPS_DEPTH) as f32)
    }
}

/// `v.ceil().max(0.0) as i32`, in integers: the baseline x86-64 target has no rounding instruction, and
/// rounding through `f64` conversions and branches took a third of the node placement's time (2026-12-25,
/// Zen 5).
#[inline(always)]
fn ceil_from_zero(v: f64) -> i32 {
    // Clamped first (a NaN to -1, as `max` takes the number), so the conversion is exact and the rounding
    // one comparison: truncation rounds positive values down, one more where it did.
    let c = v.max(-1.0).min(i32::MAX as f64);
    let t = c as i64;
    (t + i64::from((t as f64) < c)).max(0) as i32
}

/// `v.floor().min(hi) as i32` for `hi` a whole number of `i32` range, in integers (see [`ceil_from_zero`]).
#[inline(always)]
fn floor_below(v: f64, hi: f64) -> i32 {
    // A NaN becomes `hi`, as `min` takes the number.
    let c = v.min(hi).max(i32::MIN as f64);
    let t = c as i64;
    // Truncation rounds negative values up: one less where it did.
    (t - i64::from((t as f64) > c)) as i32
}

/// Widest footprint, pixels, that [`ZBuffer::splat`] updates row by row as one fixed-width block.
const SPLAT_LANES: usize = 8;

/// Nearest possibly-visible depth per pixel; `f32::INFINITY` where no visible node projects.
#[derive(Clone, Debug)]
pub struct ZBuffer {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Depths, row-major.
    pub depth: Vec<f32>,
}

impl ZBuffer {
    /// A buffer with nothing in it.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            depth: vec![f32::INFINITY; width * height],
        }
    }
    fn splat(&mut self, r: Rect, d: f32) {
        if r.is_empty() {
            return;
        }
        let (x0, n) = (r.x0 as usize, (r.x1 - r.x0 + 1) as usize);
        if n <= SPLAT_LANES && x0 + SPLAT_LANES <= self.width {
            // A narrow footprint (every level-2 node's at usual zooms): each row as one fixed-width block,
            // the lanes past its end left as they are.
            for y in r.y0..=r.y1 {
                let at = y as usize * self.width + x0;
                let block = &mut self.depth[at..at + SPLAT_LANES];
                for (j, z) in block.iter_mut().enumerate() {
                    *z = if j < n && d < *z { d } else { *z };
                }
            }
            return;
        }
        for y in r.y0..=r.y1 {
            let row = &mut self.depth[y as usize * self.width..(y as usize + 1) * self.width];
            for z in &mut row[r.x0 as usize..=r.x1 as usize] {
                // A select, not a conditional store: the loop vectorizes.
                *z = if d < *z { d } else { *z };
            }
        }
    }
}

/// Where a box lands on screen, as the camera sees it.
///
/// # Invariants
/// For the box of edge `NODE_EDGES[level]` voxels with lowest corner `lo`, the rectangle holds every pixel whose
/// ray may pass through the box, and the depth is at most the ray parameter at which any of them enters it.
pub trait Footprint: Sync {
    /// The pixels (clipped to the image) and nearest depth of the box at level `level` with lowest corner `lo`.
    fn place(&self, level: usize, lo: [f64; 3], width: usize, height: usize) -> (Rect, f32);
    /// What [`Footprint::place_node`] needs of the brick with lowest corner `lo`: by default `lo` itself.
    fn anchor(&self, lo: [f64; 3]) -> [f64; 3] {
        lo
    }
    /// [`Footprint::place`] for node `n` of level `level` of the brick whose [`Footprint::anchor`] is `a`.
    fn place_node(
        &self,
        level: usize,
        a: [f64; 3],
        n: usize,
        width: usize,
        height: usize,
    ) -> (Rect, f32) {
        let o = node_origin(level, n);
        self.place(
            level,
            [a[0] + o[0] as f64, a[1] + o[1] as f64, a[2] + o[2] as f64],
            width,
            height,
        )
    }
}

/// Edges of the boxes [`Footprint::place`] is asked about, voxels: octree levels 0, 1, 2 and the brick.
pub const NODE_EDGES: [f64; 4] = [16.0, 8.0, 4.0, BRICK as f64];

/// The orthographic footprints: one template per box size, translated.
///
/// # Invariants
/// `offsets[LEVEL_FIRST[l] + n]` is the screen offset (the linear part of `proj` applied) of node `n` of level
/// `l` from its brick's lowest corner.
#[derive(Clone, Debug)]
pub struct Templates {
    proj: Projection,
    t: [Template; 4],
    offsets: Box<[[f64; 3]; NODES]>,
}

/// Octree nodes of a brick, levels 0, 1 and 2 (8, 64 and 512).
const NODES: usize = 8 + 64 + 512;
/// Index in [`Templates`]' offsets of each level's first node.
const LEVEL_FIRST: [usize; 3] = [0, 8, 72];

impl Templates {
    /// The templates of the parallel projection `proj`.
    pub fn new(proj: Projection) -> Self {
        let mut offsets = Box::new([[0.0; 3]; NODES]);
        for level in 0..3 {
            for n in 0..8usize.pow(level as u32 + 1) {
                offsets[LEVEL_FIRST[level] + n] =
                    proj.linear(node_origin(level, n).map(|v| v as f64));
            }
        }
        Self {
            proj,
            t: NODE_EDGES.map(|e| proj.template(e)),
            offsets,
        }
    }
}

impl Footprint for Templates {
    #[inline]
    fn place(&self, level: usize, lo: [f64; 3], width: usize, height: usize) -> (Rect, f32) {
        self.t[level].place(self.proj.apply(lo), width, height)
    }
    /// The brick's corner on screen.
    #[inline]
    fn anchor(&self, lo: [f64; 3]) -> [f64; 3] {
        self.proj.apply(lo)
    }
    /// The node's corner on screen is the brick's plus the node's offset: three additions, not a
    /// projection (the result differs from [`Footprint::place`]'s by rounding, far inside the templates'
    /// margins [`EPS_PIXELS`] and [`EPS_DEPTH`]).
    #[inline]
    fn place_node(
        &self,
        level: usize,
        a: [f64; 3],
        n: usize,
        width: usize,
        height: usize,
    ) -> (Rect, f32) {
        debug_assert!(level < 3 && n < 8usize.pow(level as u32 + 1));
        // Masked to the level's node count, so that the index is in bounds by construction.
        let d = self.offsets[LEVEL_FIRST[level % 3] + (n & ((8 << (3 * (level % 3))) - 1))];
        self.t[level].place([a[0] + d[0], a[1] + d[1], a[2] + d[2]], width, height)
    }
}

/// Counts of what a projection splatted.
#[derive(Clone, Copy, Debug, Default)]
pub struct ProjectionStats {
    /// Footprints splatted per level (brick-level unused, levels 0, 1, 2).
    pub splats: [u64; 3],
}

/// Projects the visible octree nodes of the bricks in `bricks` (linear indices into a volume of
/// `brick_counts` bricks) into `zbuf`.
pub fn project(
    class: &Classification,
    brick_counts: [usize; 3],
    bricks: impl Iterator<Item = usize>,
    fp: &impl Footprint,
    zbuf: &mut ZBuffer,
) -> ProjectionStats {
    let mut stats = ProjectionStats::default();
    let (w, h) = (zbuf.width, zbuf.height);
    for b in bricks {
        if !class.brick_visible(b) {
            continue;
        }
        let bc = [
            b % brick_counts[0],
            (b / brick_counts[0]) % brick_counts[1],
            b / (brick_counts[0] * brick_counts[1]),
        ];
        let anchor = fp.anchor(bc.map(|c| (c * BRICK) as f64));
        for i0 in 0..8 {
            match class.level0(b, i0) {
                NodeState::Transparent => {}
                NodeState::Opaque => {
                    let (r, d) = fp.place_node(0, anchor, i0, w, h);
                    zbuf.splat(r, d);
                    stats.splats[0] += 1;
                }
                NodeState::Mixed => {
                    for i1 in i0 * 8..i0 * 8 + 8 {
                        let byte = class.level1_byte(b, i1);
                        if byte == 0xff {
                            let (r, d) = fp.place_node(1, anchor, i1, w, h);
                            zbuf.splat(r, d);
                            stats.splats[1] += 1;
                        } else {
                            // The visible children only: a test per child would be a branch as hard to
                            // predict as the data.
                            let mut bits = byte;
                            while bits != 0 {
                                let k = bits.trailing_zeros() as usize;
                                bits &= bits - 1;
                                let (r, d) = fp.place_node(2, anchor, i1 * 8 + k, w, h);
                                zbuf.splat(r, d);
                                stats.splats[2] += 1;
                            }
                        }
                    }
                }
            }
        }
    }
    stats
}

/// [`project`] on all threads of the current rayon pool: the bricks are split into chunks, each projected into
/// its own buffer, and the buffers merged by taking the smaller depth per pixel. The minimum does not depend on
/// the order of the splats, so the buffer equals the one [`project`] fills, whatever the thread count.
pub fn project_parallel(
    class: &Classification,
    brick_counts: [usize; 3],
    bricks: &[usize],
    fp: &impl Footprint,
    width: usize,
    height: usize,
) -> (ZBuffer, ProjectionStats) {
    // One chunk per thread: every chunk costs a buffer to clear and to merge.
    let threads = rayon::current_num_threads().max(1);
    if threads == 1 {
        let mut z = ZBuffer::new(width, height);
        let stats = project(class, brick_counts, bricks.iter().copied(), fp, &mut z);
        return (z, stats);
    }
    let chunk = bricks.len().div_ceil(threads).max(1);
    let merge = |(mut a, sa): (ZBuffer, ProjectionStats), (b, sb): (ZBuffer, ProjectionStats)| {
        for (x, y) in a.depth.iter_mut().zip(&b.depth) {
            if *y < *x {
                *x = *y;
            }
        }
        let mut stats = sa;
        for (s, t) in stats.splats.iter_mut().zip(sb.splats) {
            *s += t;
        }
        (a, stats)
    };
    bricks
        .par_chunks(chunk)
        .map(|c| {
            let mut z = ZBuffer::new(width, height);
            let stats = project(class, brick_counts, c.iter().copied(), fp, &mut z);
            (z, stats)
        })
        .reduce_with(merge)
        .unwrap_or_else(|| (ZBuffer::new(width, height), ProjectionStats::default()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn skewed() -> Projection {
        Projection {
            m: [[0.9, -0.4, 0.2], [0.3, 0.5, -0.8], [0.31, 0.62, 0.72]],
            c: [300.3, 400.7, 2.0],
        }
    }

    /// The integer rounding equals the library's rounding, clamping and saturating conversion on every kind of
    /// value.
    #[test]
    fn integer_rounding_equals_std() {
        let mut values = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0 - f64::EPSILON,
            -1.0 + f64::EPSILON,
            -1.0,
            -1.5,
            2.5,
            -2.5,
            510.999_999_999,
            511.0,
            511.000_000_001,
            1e9 + 0.25,
            -1e9 - 0.25,
            i32::MAX as f64 - 0.5,
            i32::MAX as f64 + 0.5,
            i32::MIN as f64 + 0.5,
            i32::MIN as f64 - 0.5,
            4_503_599_627_370_496.0,
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
        ];
        // A spread of fractions and magnitudes.
        let mut x = 0.123_456_789f64;
        for i in 0..4000 {
            x = (x * 7919.0 + 0.317).fract();
            values.push((x - 0.5) * 10f64.powi(i % 12));
        }
        for v in values {
            assert_eq!(ceil_from_zero(v), v.ceil().max(0.0) as i32, "ceil {v:e}");
            for hi in [0.0, 511.0, 8191.0] {
                assert_eq!(
                    floor_below(v, hi),
                    v.floor().min(hi) as i32,
                    "floor {v:e} {hi}"
                );
            }
        }
    }

    /// The parallel projection fills exactly the buffer of the serial one, on any number of threads.
    #[test]
    fn parallel_projection_equals_serial() {
        use crate::stats::BrickStats;
        use crate::{ClassifyMode, OpacityTable};
        let dims = [150, 90, 70];
        let v = brickcast_testing::volume_from_fn(dims, |x, y, z| {
            let r = ((x - 70.0).powi(2) + (y - 40.0).powi(2) + (z - 30.0).powi(2)).sqrt();
            if (20.0..24.0).contains(&r) || (x as i32 * 7 + y as i32 * 3 + z as i32) % 97 == 0 {
                3000.0
            } else {
                100.0
            }
        });
        let s = BrickStats::build(v.bricks());
        let (lo, hi) = s.stored_range();
        let alpha: Vec<f32> = (lo..=hi)
            .map(|x| if x >= 1000 { 0.5 } else { 0.0 })
            .collect();
        let c = crate::Classification::new(
            &s,
            &OpacityTable::new(lo, &alpha, |_| 0),
            ClassifyMode::Post,
        );
        let counts = v.bricks().brick_counts();
        let bricks: Vec<usize> = (0..v.bricks().brick_count()).collect();
        let p = Projection {
            m: [[0.9, -0.4, 0.2], [0.3, 0.5, -0.8], [0.31, 0.62, 0.72]],
            c: [60.3, 120.7, 2.0],
        };
        let (w, h) = (230, 190);
        let mut serial = ZBuffer::new(w, h);
        let fp = Templates::new(p);
        let st = project(&c, counts, bricks.iter().copied(), &fp, &mut serial);
        assert!(st.splats.iter().sum::<u64>() > 100, "{st:?}");
        assert!(serial.depth.iter().any(|d| d.is_finite()));
        for threads in [1, 2, 3, 8] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let (par, sp) = pool.install(|| project_parallel(&c, counts, &bricks, &fp, w, h));
            assert_eq!(sp.splats, st.splats, "{threads} threads");
            assert!(
                par.depth
                    .iter()
                    .zip(&serial.depth)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{threads} threads"
            );
        }
    }

    #[test]
    fn template_footprints_contain_direct_projections() {
        let p = skewed();
        for level in 0..3 {
            let edge = (16 >> level) as f64;
            let t = p.template(edge);
            for n in 0..[8, 64, 512][level] {
                let o = node_origin(level, n);
                let base = [64.0 + o[0] as f64, 32.0 + o[1] as f64, 96.0 + o[2] as f64];
                let (r, d) = t.place(p.apply(base), 1000, 1000);
                // Project every corner of this node directly.
                let mut u = [f64::INFINITY, f64::NEG_INFINITY];
                let mut v = u;
                let mut dmin = f64::INFINITY;
                for c in 0..8 {
                    let q = [0, 1, 2].map(|i| base[i] + ((c >> i) & 1) as f64 * edge);
                    let s = p.apply(q);
                    u = [u[0].min(s[0]), u[1].max(s[0])];
                    v = [v[0].min(s[1]), v[1].max(s[1])];
                    dmin = dmin.min(s[2]);
                }
                let direct = Rect {
                    x0: u[0].ceil() as i32,
                    x1: u[1].floor() as i32,
                    y0: v[0].ceil() as i32,
                    y1: v[1].floor() as i32,
                };
                assert!(
                    r.x0 <= direct.x0
                        && r.x1 >= direct.x1
                        && r.y0 <= direct.y0
                        && r.y1 >= direct.y1,
                    "{r:?} vs {direct:?}"
                );
                // And not more than one pixel larger on any side.
                assert!(direct.x0 - r.x0 <= 1 && r.x1 - direct.x1 <= 1);
                assert!((d as f64) <= dmin && (d as f64) > dmin - 0.01);
            }
        }
    }
}
