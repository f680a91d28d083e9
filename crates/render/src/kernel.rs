//! The per-sample pipeline shared by the reference renderer and the accelerated ray caster: sample position on
//! the fixed lattice, trilinear resampling, classification, shading and compositing. Both renderers call these
//! same functions in the same order for every sample they do not skip, which is what makes their images equal.

use crate::gradient::{gradient_at_dims, GradientFilter};
use crate::project::Projector;
use crate::simd::F4;
use crate::tf::Lut;
use brickcast_accel::ClassifyMode;
use brickcast_volume::BrickAccess;

/// Shading parameters in the gradient's space.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ShadeParams {
    /// Voxel-index gradient to patient-space normal, by columns: lane `i` of `ncol[j]` is row `i`, column `j`
    /// (lane 3 zero), so that the product is three four-lane multiply-adds on the four-lane gradient.
    pub ncol: [F4; 3],
    /// Unit vector towards the light (the viewer).
    pub light: [f32; 3],
    pub ka: f32,
    pub kd: f32,
    /// `ks · x^shininess` at `x = i / SPEC_STEPS`, for linear interpolation (no `powf` per sample).
    pub spec: [f32; SPEC_STEPS + 2],
    /// Lighting on; off, the gradient serves the gradient opacity alone and colours pass unchanged.
    pub lit: bool,
    /// `1 / min_gradient` in normal units (stored units per mm): shading fades to unshaded below it; 0 for
    /// none.
    pub fade: f32,
    /// The gradient opacity, if any.
    pub gop: Option<GradOpacity>,
}

/// Intervals of the gradient opacity table.
pub(crate) const GOP_STEPS: usize = 256;

/// A gradient opacity tabulated over the normal's length (the gradient in stored units per mm).
///
/// # Invariants
/// Every entry lies in `[0, 1]` (the factor only lowers opacity, so every skip stays exact); entry
/// `GOP_STEPS + 1` repeats entry `GOP_STEPS`, so that interpolation at the last index reads in bounds.
#[derive(Clone, Copy, Debug)]
pub(crate) struct GradOpacity {
    /// The factor at `i / scale` for `i` in `0..=GOP_STEPS`, then the last one again.
    pub table: [f32; GOP_STEPS + 2],
    /// Table index per unit of normal length.
    pub scale: f32,
}

impl GradOpacity {
    /// Tabulates `tf`'s gradient opacity for normals in stored units per mm, where a stored unit is `slope`
    /// data units; `None` when `tf` has none.
    pub fn new(tf: &crate::TransferFunction, slope: f64) -> Option<Self> {
        let points = &tf.gradient_opacity;
        let end = points.last()?[1];
        // The table spans the points up to where the factor stops changing (a trailing constant far out
        // would squeeze the ramp into a few intervals); at least a tiny span: a single point is a constant.
        let settled = points
            .iter()
            .rposition(|p| p[1] != end)
            .map_or(0, |i| i + 1);
        let span = points[settled][0].max(1e-6);
        let mut table = [0f32; GOP_STEPS + 2];
        for (i, v) in table.iter_mut().enumerate() {
            let g = span * i.min(GOP_STEPS) as f64 / GOP_STEPS as f64;
            *v = tf.gradient_factor(g).clamp(0.0, 1.0) as f32;
        }
        Some(Self {
            table,
            scale: (slope.abs() * GOP_STEPS as f64 / span) as f32,
        })
    }

    /// The factor at normal length `len` (finite, ≥ 0), interpolated.
    #[inline(always)]
    pub fn factor(&self, len: f32) -> f32 {
        let x = len * self.scale;
        // A plain comparison: x is never NaN.
        let x = if x < GOP_STEPS as f32 {
            x
        } else {
            GOP_STEPS as f32
        };
        let i = x as i32 as usize;
        self.table[i] + (self.table[i + 1] - self.table[i]) * (x - i as f32)
    }
}

/// Intervals of the specular lookup table.
pub(crate) const SPEC_STEPS: usize = 256;
/// Smallest specular term kept (2^-100, about 8e-31): a steep power of `N·L` falls towards zero through values
/// that, interpolated, would be denormal floats (a hundred times slower to add and multiply on x86, which
/// Rust runs without flush-to-zero); terms this small cannot change an image. With entries at least 2^-100 and
/// interpolation fractions at least 2^-16, every interpolated term stays a normal float.
pub(crate) const SPEC_FLOOR: f32 = f32::from_bits(27 << 23);

impl ShadeParams {
    /// Tabulates the specular term for `ks` and `shininess`. Terms below [`SPEC_FLOOR`] are zero.
    pub fn spec_table(ks: f32, shininess: f32) -> [f32; SPEC_STEPS + 2] {
        let mut t = [0f32; SPEC_STEPS + 2];
        for (i, v) in t.iter_mut().enumerate() {
            let x =
                ks * ((i.min(SPEC_STEPS) as f64 / SPEC_STEPS as f64).powf(shininess as f64)) as f32;
            *v = if x < SPEC_FLOOR { 0.0 } else { x };
        }
        t
    }
}

/// Everything constant over a frame that does not depend on the ray: the volume, the tables, the filter.
pub(crate) struct Kernel<'a> {
    /// The voxels.
    pub bricks: &'a BrickAccess<'a>,
    /// Volume dimensions, voxels.
    pub dims: [i32; 3],
    pub lut: &'a Lut,
    /// Classification order.
    pub mode: ClassifyMode,
    pub filter: GradientFilter,
    pub shade: Option<ShadeParams>,
    /// Object sample distance, voxels.
    pub step: f32,
    /// Early ray termination threshold on accumulated opacity.
    pub ert: f32,
    /// The intensity projection, when the frame is one (then classification is post, shading off).
    pub proj: Option<&'a Projector>,
    /// Per-brick value ranges, for the projections' skipping of bricks that cannot change a ray's value.
    pub stats: Option<&'a brickcast_accel::BrickStats>,
    /// Crop box and clip planes: rays are shortened to the part inside them.
    pub clip: Option<&'a crate::clip::Clipper>,
    /// The isosurface, when the frame is one (then classification is post; stage 3 does not run).
    pub iso: Option<&'a crate::iso::IsoSurface>,
    /// The label volume's look, when the frame shows labels.
    pub labels: Option<&'a crate::labels::LabelLook<'a>>,
    /// The blocks of bricks rays may jump whole: only in frames where a brick's transparency is the
    /// classification's alone (no projection, whose bricks may also be settled per ray, and no labels, which
    /// may hide bricks).
    pub blocks: Option<&'a crate::prepare::BlockMap>,
}

#[cfg(test)]
impl<'a> Kernel<'a> {
    /// A kernel for tests of the ray lattice: post-classification, no shading, no projection, nothing clipped.
    pub(crate) fn plain(
        bricks: &'a BrickAccess<'a>,
        lut: &'a Lut,
        dims: [i32; 3],
        step: f32,
    ) -> Self {
        Kernel {
            bricks,
            dims,
            lut,
            mode: ClassifyMode::Post,
            filter: GradientFilter::Central,
            shade: None,
            step,
            ert: 0.99,
            proj: None,
            stats: None,
            clip: None,
            iso: None,
            labels: None,
            blocks: None,
        }
    }
}

/// Sample positions are fixed point: `2^FIX_SHIFT` units per voxel in an `i64` (32.32). Position `k` is
/// `p0 + k · d_fix` in exact integer arithmetic, so a ray located after a jump lands on exactly the point that
/// stepping would reach, the cell is a shift and the weights are the fraction bits.
pub(crate) const FIX_SHIFT: u32 = 32;
/// Fixed-point units per voxel.
pub(crate) const FIX_ONE: f64 = (1u64 << FIX_SHIFT) as f64;

/// `x.round() as i64` (halves away from zero), without the call into the C library that `f64::round` makes on
/// CPUs without SSE4.1 (the x86-64 baseline). Below `2^52` the truncation and the fraction it leaves are exact;
/// from there on every `f64` is an integer already.
#[inline(always)]
pub(crate) fn round_i64(x: f64) -> i64 {
    if x.is_nan() || x.abs() >= (1u64 << 52) as f64 {
        return x as i64;
    }
    let t = x as i64;
    let frac = x - t as f64;
    if frac >= 0.5 {
        t + 1
    } else if frac <= -0.5 {
        t - 1
    } else {
        t
    }
}

/// `x.floor()` inline (see [`round_i64`]; from `2^23` on, for zeros, infinities and NaN, `x` is its own floor).
#[inline(always)]
pub(crate) fn floor_f32(x: f32) -> f32 {
    if x.is_nan() || x.abs() >= (1u32 << 23) as f32 || x == 0.0 {
        return x;
    }
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `d_fix` of a step of `step` voxels along the unit direction `dir`.
pub(crate) fn fixed_step(dir: [f32; 3], step: f32) -> [i64; 3] {
    dir.map(|d| round_i64(d as f64 * step as f64 * FIX_ONE))
}

/// What the rays along one direction share in [`Kernel::setup`]: computed once per direction, the same values
/// (the same operations) as for each ray alone.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RayDirection {
    /// The direction as the rays use it (`f32`).
    pub source: [f32; 3],
    pub d_fix: [i64; 3],
    /// `1 / dir` per axis, 0 where the direction is 0.
    pub inv_dir: [f32; 3],
    pub inv_step: f32,
    pub exit_a: [f32; 3],
    pub far: [i32; 3],
}

/// A ray: the lattice `t_k = t0 + (k + j)·step` (positions in fixed point), how many samples lie in the
/// volume, and the per-ray constants of its jumps.
///
/// # Invariants
/// Every sample `k < k_end` lies in the sampled box: `0 ≤ p0 + k·d_fix ≤ (n − 1)·2^FIX_SHIFT` on each axis
/// (checked in integers by [`Kernel::setup`]), so [`Kernel::locate`] needs no clamping.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RaySetup {
    /// Ray parameter of the lattice origin, voxels.
    pub t0: f32,
    pub k_end: u32,
    /// Position of sample 0, fixed point.
    pub p0: [i64; 3],
    /// One step along the ray, `dir · step`, in fixed-point units ([`FIX_SHIFT`]).
    pub d_fix: [i64; 3],
    /// Per axis, the lattice index where the ray crosses coordinate `x` is `x · exit_a − exit_b`
    /// (`exit_a = 1 / (dir · step)`, 0 on axes the ray runs parallel to, where `exit_b` is `−1e30`: never the
    /// nearest face).
    pub exit_a: [f32; 3],
    pub exit_b: [f32; 3],
    /// 1 where the ray travels up the axis, else 0: which face of a box it leaves by.
    pub far: [i32; 3],
}

impl Kernel<'_> {
    /// Intersects the ray from `origin` along the unit vector `dir` (voxel space) with the sampled box
    /// `[0, n−1]³` (from the origin on: `t ≥ 0`), for jitter `j`; `None` when it misses.
    pub fn setup(&self, origin: [f64; 3], dir: [f64; 3], j: f32) -> Option<RaySetup> {
        self.setup_along(origin, &self.direction(dir), j)
    }

    /// The per-direction part of [`Kernel::setup`]: what every ray along `dir` shares (one per frame for
    /// parallel rays).
    pub fn direction(&self, dir: [f64; 3]) -> RayDirection {
        let dir = dir.map(|v| v as f32);
        // Axes the ray runs parallel to (zero in f32) get no inverse and a face that is never nearest.
        let inv_dir = dir.map(|d| if d == 0.0 { 0.0 } else { 1.0 / d });
        RayDirection {
            source: dir,
            d_fix: fixed_step(dir, self.step),
            inv_dir,
            inv_step: 1.0 / self.step,
            exit_a: inv_dir.map(|v| v / self.step),
            far: dir.map(|d| (d > 0.0) as i32),
        }
    }

    /// [`Kernel::setup`] for a ray along the direction `d` (from [`Kernel::direction`]).
    pub fn setup_along(&self, origin: [f64; 3], d: &RayDirection, j: f32) -> Option<RaySetup> {
        let o = origin.map(|v| v as f32);
        let dir = d.source;
        let d_fix = d.d_fix;
        let (mut t_in, mut t_out) = (f32::NEG_INFINITY, f32::INFINITY);
        for i in 0..3 {
            let hi = (self.dims[i] - 1) as f32;
            if dir[i] == 0.0 {
                if o[i] < 0.0 || o[i] > hi {
                    return None;
                }
                continue;
            }
            let inv = d.inv_dir[i];
            let (a, b) = ((0.0 - o[i]) * inv, (hi - o[i]) * inv);
            t_in = t_in.max(a.min(b));
            t_out = t_out.min(a.max(b));
        }
        // Rays start at their origin: a perspective eye inside the volume samples from the eye on (every
        // orthographic origin lies in front of the volume, where this changes nothing).
        t_in = t_in.max(0.0);
        if let Some(c) = self.clip {
            // The ray enters at the clipped surface: its lattice starts there.
            if !c.clip(o, dir, &mut t_in, &mut t_out) {
                return None;
            }
        }
        if t_in.is_nan() || t_out.is_nan() || t_in > t_out {
            return None;
        }
        let n = floor_f32((t_out - t_in) / self.step - j);
        if n < 0.0 {
            return None;
        }
        let mut k_end = n as u32 + 1;
        let mut t0 = t_in;
        let t_first = t_in as f64 + j as f64 * self.step as f64;
        let mut p0: [i64; 3] =
            std::array::from_fn(|i| round_i64((o[i] as f64 + dir[i] as f64 * t_first) * FIX_ONE));
        let hi = self.dims.map(|n| ((n - 1) as i64) << FIX_SHIFT);
        let at = |p0: [i64; 3], k: u32| -> [i64; 3] {
            std::array::from_fn(|i| p0[i] + k as i64 * d_fix[i])
        };
        let inside = |p: [i64; 3]| (0..3).all(|i| p[i] >= 0 && p[i] <= hi[i]);
        // Rounding may put the first or last sample just outside the box: drop those samples, so that every
        // sample lies inside exactly (the positions are linear in k, so the inside ones form an interval).
        while k_end > 0 && !inside(at(p0, k_end - 1)) {
            k_end -= 1;
        }
        while k_end > 0 && !inside(p0) {
            p0 = at(p0, 1);
            t0 += self.step;
            k_end -= 1;
        }
        if k_end == 0 {
            return None;
        }
        let exit_b = std::array::from_fn(|i| {
            if dir[i] == 0.0 {
                -1e30
            } else {
                (o[i] * d.inv_dir[i] + t0) * d.inv_step + j
            }
        });
        Some(RaySetup {
            t0,
            k_end,
            p0,
            d_fix,
            exit_a: d.exit_a,
            exit_b,
            far: d.far,
        })
    }

    /// The cell holding sample `k` of ray `r` and the sample's weights inside it (each in `[0, 1]`).
    #[inline(always)]
    pub fn locate(&self, r: &RaySetup, k: u32) -> ([i32; 3], [f32; 3]) {
        let p = self.position(r, k);
        (cell_of(p), weights_of(p))
    }

    /// The fixed-point position of sample `k` of ray `r`.
    #[inline(always)]
    pub fn position(&self, r: &RaySetup, k: u32) -> [i64; 3] {
        debug_assert!(k < r.k_end);
        std::array::from_fn(|i| {
            let p = r.p0[i] + k as i64 * r.d_fix[i];
            debug_assert!(p >= 0 && p <= ((self.dims[i] - 1) as i64) << FIX_SHIFT);
            p
        })
    }

    /// True when no sample of brick `b` can change a projection that is `st` so far: every value in the brick
    /// (its margin included) is at most a running maximum, or at least a running minimum.
    #[inline(always)]
    pub fn settled(&self, b: usize, st: &crate::project::ProjState) -> bool {
        match (self.proj, self.stats) {
            (Some(p), Some(stats)) => p.settled(st, stats.brick_range(b)),
            _ => false,
        }
    }

    /// True when the frame's labels hide every sample of brick `b` (skipped as a transparent brick is).
    #[inline(always)]
    pub fn labels_hide(&self, b: usize) -> bool {
        match self.labels {
            Some(l) => l.brick_hidden(b),
            None => false,
        }
    }

    /// Stored values at the cell's eight corners; corner `i` is offset `(i & 1, i >> 1 & 1, i >> 2 & 1)`.
    #[inline(always)]
    pub fn corners(&self, c: [i32; 3]) -> [u16; 8] {
        self.bricks.corners(c)
    }

    /// Opacity and colour of a sample, or `None` when its opacity is zero (it contributes nothing).
    #[inline(always)]
    pub fn classify(&self, v: &[u16; 8], f: [f32; 3]) -> Option<(f32, [f32; 3])> {
        self.classify_in_range(v, &v.map(|c| c as f32), corner_range(v), f)
    }

    /// The interpolated value of a sample (clamped to its cell's corner range, as post-classification sees
    /// it), or `None` when its opacity is zero: what an intensity projection counts.
    #[inline(always)]
    pub fn classify_value(&self, v: &[u16; 8], f: [f32; 3]) -> Option<f32> {
        let (mn, mx) = corner_range(v);
        let lut = self.lut;
        let s = trilerp(&v.map(|c| c as f32), f)
            .max(mn as f32)
            .min(mx as f32);
        let x = s - lut.lo as f32;
        let i = x as i32 as usize;
        let fr = x - i as f32;
        let (a0, a1) = (lut.alpha[i], lut.alpha[i + 1]);
        (a0 + (a1 - a0) * fr > 0.0).then_some(s)
    }

    /// [`Kernel::classify`] with the corners as floats (`vf`) and their range `(min, max)` already known.
    #[inline(always)]
    pub fn classify_in_range(
        &self,
        v: &[u16; 8],
        vf: &[f32; 8],
        (mn, mx): (u16, u16),
        f: [f32; 3],
    ) -> Option<(f32, [f32; 3])> {
        let lut = self.lut;
        match self.mode {
            ClassifyMode::Post => {
                // Clamped to the corners' range so the value never leaves what the range tests saw.
                let s = trilerp(vf, f).max(mn as f32).min(mx as f32);
                let x = s - lut.lo as f32;
                // x ≥ 0 (s is at least the corners' minimum); through i32, a cheaper conversion than usize.
                let i = x as i32 as usize;
                let fr = x - i as f32;
                let (a0, a1) = (lut.alpha[i], lut.alpha[i + 1]);
                let a = a0 + (a1 - a0) * fr;
                if a <= 0.0 {
                    return None;
                }
                let (c0, c1) = (lut.rgb(i), lut.rgb(i + 1));
                Some((
                    a,
                    [
                        c0[0] + (c1[0] - c0[0]) * fr,
                        c0[1] + (c1[1] - c0[1]) * fr,
                        c0[2] + (c1[2] - c0[2]) * fr,
                    ],
                ))
            }
            ClassifyMode::Pre => {
                let idx = v.map(|c| (c - lut.lo) as usize);
                let al = idx.map(|i| lut.alpha[i]);
                let a = trilerp(&al, f);
                if a <= 0.0 {
                    return None;
                }
                let mut rgb = [0.0f32; 3];
                for (ch, out) in rgb.iter_mut().enumerate() {
                    let w: [f32; 8] = std::array::from_fn(|k| lut.rgb(idx[k])[ch] * al[k]);
                    *out = trilerp(&w, f) / a;
                }
                Some((a, rgb))
            }
        }
    }

    /// Gradient at a cell corner (grid point), computed directly.
    #[inline(always)]
    pub fn gradient(&self, c: [i32; 3], corner: usize) -> Grad {
        let [x, y, z] = gradient_at_dims(
            self.bricks,
            self.dims,
            self.filter,
            c[0] + (corner & 1) as i32,
            c[1] + ((corner >> 1) & 1) as i32,
            c[2] + ((corner >> 2) & 1) as i32,
        );
        [x, y, z, 0.0]
    }

    /// Shades `rgb` with the gradient interpolated from the eight corner gradients; also returns the
    /// gradient opacity factor (1 without one).
    #[inline(always)]
    pub fn shade(
        &self,
        s: &ShadeParams,
        rgb: [f32; 3],
        g8: &[Grad; 8],
        f: [f32; 3],
    ) -> ([f32; 3], f32) {
        self.shade_gradient(s, rgb, trilerp4(g8, f))
    }

    /// Shades `rgb` with the (interpolated) gradient `g`; also returns the gradient opacity factor (1
    /// without one).
    ///
    /// The steps, which the lanes ([`crate::cast`]'s `sample::shade`) repeat operation for operation: the
    /// normal `w` (the gradient in patient space), its squared length; the factor from `|w|`; unlit, the
    /// colour as it is; without a normal (`|w|² < 1e-12`), the colour times `ka + kd`; else Blinn–Phong,
    /// faded towards that unshaded colour by `|w|·fade` when that is below 1.
    #[inline(always)]
    pub fn shade_gradient(&self, s: &ShadeParams, rgb: [f32; 3], g: F4) -> ([f32; 3], f32) {
        let n = &s.ncol;
        // Per row i: (n[i][0]·g0 + n[i][1]·g1) + n[i][2]·g2.
        let w = n[2]
            .mul_add(
                g.broadcast::<2>(),
                n[1].mul_add(g.broadcast::<1>(), n[0].mul(g.broadcast::<0>())),
            )
            .to_array();
        let len2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
        let len = len2.sqrt();
        let factor = s.gop.as_ref().map_or(1.0, |t| t.factor(len));
        if !s.lit {
            return (rgb, factor);
        }
        let k = s.ka + s.kd;
        if len2 < 1e-12 {
            // No surface orientation: lit as if facing the light, without highlight.
            return (rgb.map(|c| c * k), factor);
        }
        // Two-sided: gradients point into denser tissue, away from the viewer on front faces.
        let ndl = ((w[0] * s.light[0] + w[1] * s.light[1] + w[2] * s.light[2]) / len).abs();
        // A plain comparison: ndl is never NaN (len2 is positive).
        let ndl = if ndl > 1.0 { 1.0 } else { ndl };
        let diffuse = s.ka + s.kd * ndl;
        // Headlight: the half vector is the light direction, so N·H = N·L.
        let x = ndl * SPEC_STEPS as f32;
        let i = x as i32 as usize;
        let spec = s.spec[i] + (s.spec[i + 1] - s.spec[i]) * (x - i as f32);
        let lit = [
            rgb[0] * diffuse + spec,
            rgb[1] * diffuse + spec,
            rgb[2] * diffuse + spec,
        ];
        if s.fade > 0.0 {
            // A weak gradient's direction is noise: fade towards the unshaded colour.
            let wgt = len * s.fade;
            if wgt < 1.0 {
                return (
                    std::array::from_fn(|c| rgb[c] * k + (lit[c] - rgb[c] * k) * wgt),
                    factor,
                );
            }
        }
        (lit, factor)
    }

    /// Front-to-back compositing of premultiplied colour into `acc` (colour) and `t` (transmittance, the
    /// fraction of light still passing); returns true when the ray is opaque enough to stop.
    ///
    /// The order of operations is this crate's definition of compositing (every renderer uses this function
    /// or its lane twin): the sample's weight is `t · α`, the colour grows by `weight · rgb`, and
    /// `t ← t · (1 − α)`, so that a ray's dependency chain is one multiplication per sample. The ray stops once
    /// `t ≤ 1 − ert` (its opacity `1 − t` reached `ert`).
    #[inline(always)]
    pub fn composite(&self, acc: &mut [f32; 3], t: &mut f32, rgb: [f32; 3], a: f32) -> bool {
        composite_until(self.t_stop(), acc, t, rgb, a)
    }

    /// The transmittance at which rays stop (early ray termination): `1 − ert`.
    #[inline(always)]
    pub fn t_stop(&self) -> f32 {
        1.0 - self.ert
    }
}

/// [`Kernel::composite`] with its stopping transmittance `t_stop` given (computed once for a loop of samples).
#[inline(always)]
pub(crate) fn composite_until(
    t_stop: f32,
    acc: &mut [f32; 3],
    t: &mut f32,
    rgb: [f32; 3],
    a: f32,
) -> bool {
    let w = *t * a;
    acc[0] += w * rgb[0];
    acc[1] += w * rgb[1];
    acc[2] += w * rgb[2];
    *t *= 1.0 - a;
    *t <= t_stop
}

/// The cell holding fixed-point position `p`.
#[inline(always)]
pub(crate) fn cell_of(p: [i64; 3]) -> [i32; 3] {
    p.map(|p| (p >> FIX_SHIFT) as i32)
}

/// The weights of fixed-point position `p` inside its cell, each in `[0, 1)`: the top 24 fraction bits, exact
/// in an `f32`.
#[inline(always)]
pub(crate) fn weights_of(p: [i64; 3]) -> [f32; 3] {
    p.map(|p| ((p as u32) >> 8) as f32 * (1.0 / (1u32 << 24) as f32))
}

/// Smallest and largest of a cell's corner values.
#[inline(always)]
pub(crate) fn corner_range(v: &[u16; 8]) -> (u16, u16) {
    // Pairwise, so the chains are three deep instead of seven.
    let m4: [(u16, u16); 4] = std::array::from_fn(|i| {
        let (a, b) = (v[2 * i], v[2 * i + 1]);
        (a.min(b), a.max(b))
    });
    let (a, b) = (m4[0].0.min(m4[1].0), m4[2].0.min(m4[3].0));
    let (c, d) = (m4[0].1.max(m4[1].1), m4[2].1.max(m4[3].1));
    (a.min(b), c.max(d))
}

/// Trilinear interpolation of corner values (corner `i` at offset `(i & 1, i >> 1 & 1, i >> 2 & 1)`).
#[inline(always)]
pub(crate) fn trilerp(v: &[f32; 8], f: [f32; 3]) -> f32 {
    let x00 = v[0] + (v[1] - v[0]) * f[0];
    let x10 = v[2] + (v[3] - v[2]) * f[0];
    let x01 = v[4] + (v[5] - v[4]) * f[0];
    let x11 = v[6] + (v[7] - v[6]) * f[0];
    let y0 = x00 + (x10 - x00) * f[1];
    let y1 = x01 + (x11 - x01) * f[1];
    y0 + (y1 - y0) * f[2]
}

/// A gradient in the first three lanes and 0 in the fourth: four lanes, so that interpolating eight of them
/// is packed arithmetic.
pub(crate) type Grad = [f32; 4];

/// [`trilerp`] of four-lane corner values (the same operations per lane, so the same results).
#[inline(always)]
pub(crate) fn trilerp4(v: &[Grad; 8], f: [f32; 3]) -> F4 {
    trilerp4_with(|i| F4::load(&v[i]), f)
}

/// [`trilerp4`] of the corner values `v(0) .. v(7)`, read where they lie (no copy into an array first).
#[inline(always)]
pub(crate) fn trilerp4_with(v: impl Fn(usize) -> F4, f: [f32; 3]) -> F4 {
    let [fx, fy, fz] = f.map(F4::splat);
    let x00 = v(0).lerp(v(1), fx);
    let x10 = v(2).lerp(v(3), fx);
    let x01 = v(4).lerp(v(5), fx);
    let x11 = v(6).lerp(v(7), fx);
    let y0 = x00.lerp(x10, fy);
    let y1 = x01.lerp(x11, fy);
    y0.lerp(y1, fz)
}

/// Jitter of pixel `(px, py)` in `[0, 1)`: a hash of the pixel and the seed, independent of threads.
pub(crate) fn jitter(px: usize, py: usize, seed: u64) -> f32 {
    let mut x = seed ^ ((px as u64) << 32 | py as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    x ^= x >> 31;
    x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x ^= x >> 27;
    (x >> 40) as f32 / (1u64 << 24) as f32
}

#[cfg(test)]
mod tests {

    /// The gradient opacity table spans its points up to where the factor settles: a trailing constant far
    /// out does not coarsen the ramp before it.
    #[test]
    fn gradient_opacity_table_keeps_short_ramps() {
        let mut tf = crate::TransferFunction::preset("ct-bone").unwrap();
        tf.gradient_opacity = vec![[0.0, 0.0], [5.0, 1.0], [3000.0, 1.0]];
        let t = super::GradOpacity::new(&tf, 1.0).unwrap();
        for (g, want) in [(0.0, 0.0), (1.0, 0.2), (2.5, 0.5), (5.0, 1.0), (400.0, 1.0)] {
            assert!((t.factor(g) - want).abs() < 1e-5, "{g}: {}", t.factor(g));
        }
        // Stored units of a tenth of a data unit: the same factors at ten times the normal.
        let t = super::GradOpacity::new(&tf, 0.1).unwrap();
        assert!((t.factor(25.0) - 0.5).abs() < 1e-5);
        tf.gradient_opacity.clear();
        assert!(super::GradOpacity::new(&tf, 1.0).is_none());
    }

    /// The inline roundings equal the standard library's, at halves, near integers, at large magnitudes and
    /// for the special values.
    #[test]
    fn inline_rounding_equals_std() {
        let mut rnd = brickcast_testing::uniform_rng(7);
        let mut xs: Vec<f64> = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            0.49999999999999994,
            4.5e15,
            -4.5e15,
        ];
        xs.extend([f64::INFINITY, f64::NEG_INFINITY, 1e300, -1e300]);
        for _ in 0..100_000 {
            let e = (rnd() * 60.0) as i32;
            let x = (rnd() - 0.5) * 2f64.powi(e);
            xs.extend([x, x.round() + 0.5, x.round() - 0.5]);
        }
        for &x in &xs {
            assert_eq!(round_i64(x), x.round() as i64, "{x}");
            let f = x as f32;
            let (a, b) = (floor_f32(f), f.floor());
            assert!(
                a == b && a.is_sign_negative() == b.is_sign_negative()
                    || (a.is_nan() && b.is_nan()),
                "{f}"
            );
        }
        assert!(floor_f32(f32::NAN).is_nan());
    }

    use super::*;
    use crate::tf::TransferFunction;

    /// Fixed-point lattice (issue #2, session 3): every sample `setup` admits lies inside the sampled box
    /// exactly, its weights are in `[0, 1]`, and it is within rounding of the float formula
    /// `o + dir · (t0 + (k + j) · step)`; rays along and across axes, grazing faces and corners included.
    #[test]
    fn fixed_point_samples_lie_inside_and_on_the_float_lattice() {
        let v = brickcast_testing::volume_from_fn([37, 20, 9], |x, y, z| x + y + z);
        let bricks = BrickAccess::new(v.bricks());
        let tf = TransferFunction::preset("ct-bone").unwrap();
        let lut = Lut::new(&tf, &v, 0.5);
        let dims = [37, 20, 9];
        let mut rnd = brickcast_testing::uniform_rng(0x2545_f491_4f6c_dd1d);
        let mut checked = 0;
        for case in 0..400 {
            let step = [0.5f32, 1.0, 0.125, 0.3][case % 4];
            let mut d = match case % 5 {
                0 => [1.0, 0.0, 0.0],
                1 => [0.0, -1.0, 0.0],
                2 => [1.0, 1.0, 1.0],
                _ => [rnd() - 0.5, rnd() - 0.5, rnd() - 0.5],
            };
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            d = d.map(|c: f64| c / n);
            let dir = d.map(|c| c as f32);
            let k = Kernel::plain(&bricks, &lut, dims, step);
            // Origins 50 voxels back from points in and around the box (integer points graze faces).
            let target = if case % 3 == 0 {
                [0, 1, 2].map(|i| (rnd() * dims[i] as f64).floor())
            } else {
                [0, 1, 2].map(|i| rnd() * (dims[i] + 2) as f64 - 1.0)
            };
            let origin = [0, 1, 2].map(|i| target[i] - 50.0 * d[i]);
            let j = if case % 2 == 0 { 0.0 } else { rnd() as f32 };
            let Some(r) = k.setup(origin, d, j) else {
                continue;
            };
            for s in [0, r.k_end / 3, r.k_end / 2, r.k_end - 1] {
                let (c, f) = k.locate(&r, s);
                let t = r.t0 as f64 + (s as f64 + j as f64) * step as f64;
                for i in 0..3 {
                    assert!(c[i] >= 0 && c[i] < dims[i], "case {case}: cell {c:?}");
                    assert!((0.0..=1.0).contains(&f[i]), "case {case}: weight {f:?}");
                    let p = origin[i] as f32 as f64 + dir[i] as f64 * t;
                    let got = c[i] as f64 + f[i] as f64;
                    assert!(
                        (got - p).abs() < 1e-3,
                        "case {case}, sample {s}: {got} vs {p}"
                    );
                }
                checked += 1;
            }
        }
        assert!(checked > 400, "only {checked} samples checked");
    }
}
