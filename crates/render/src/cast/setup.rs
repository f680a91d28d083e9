//! Ray setup of parallel rays, [`LANES`] at a time: the operations of [`Kernel::setup_along`], lane by lane,
//! written over arrays (one per quantity) without branches, so that the compiler vectorizes them in the
//! backend's instruction set.
//!
//! Every lane computes exactly the IEEE and integer operations of `setup_along`, in its order, so each lane's
//! ray is the one `setup_along` gives. Its two trimming loops (a first or last sample that rounding put just
//! outside the box) run here for at most [`TRIMS`] samples at each end; a lane that needs more is set up again
//! by `setup_along` itself.

use crate::kernel::{Kernel, RayDirection, RaySetup, FIX_ONE, FIX_SHIFT};

/// Rays set up together.
pub(crate) const LANES: usize = 16;
/// Samples trimmed in lanes at each end of a ray (rounding moves a sample off the box by one fixed-point unit
/// at most, so one is the rule).
pub(crate) const TRIMS: usize = 2;

/// `1.5·2^52`: added to an integral `f64` below `2^51` in magnitude, it leaves the integer in the low bits of
/// the sum's bit pattern (an exact conversion to `i64` as plain vector arithmetic).
const MAGIC: f64 = (3u64 << 51) as f64;
/// Magnitudes from which [`to_i64_exact`] does not hold (the lane is set up by `setup_along` instead).
const EXACT_LIMIT: f64 = (1u64 << 51) as f64;

/// `x as i64` for an integral `x` with `|x| < 2^51` (checked by the caller).
#[inline(always)]
fn to_i64_exact(x: f64) -> i64 {
    ((x + MAGIC).to_bits() as i64).wrapping_sub(MAGIC.to_bits() as i64)
}

/// A row of rays along one direction: their origins and jitters in, their setups out.
pub(crate) struct SetupLanes {
    /// Ray origins per axis, voxel space.
    pub origin: [[f64; LANES]; 3],
    /// Jitter per ray, in steps.
    pub j: [f32; LANES],
    /// Whether the ray meets the box.
    hit: [bool; LANES],
    t0: [f32; LANES],
    k_end: [u32; LANES],
    p0: [[i64; LANES]; 3],
    exit_b: [[f32; LANES]; 3],
}

impl SetupLanes {
    pub fn new() -> Self {
        Self {
            origin: [[0.0; LANES]; 3],
            j: [0.0; LANES],
            hit: [false; LANES],
            t0: [0.0; LANES],
            k_end: [0; LANES],
            p0: [[0; LANES]; 3],
            exit_b: [[0.0; LANES]; 3],
        }
    }

    /// Sets up the first `n` rays along `d` (every lane is computed; lanes from `n` on are never read),
    /// trimming up to `MAX_TRIMS` samples at each end in lanes (the caster takes [`TRIMS`]; the tests also
    /// take 0, which sends every ray that needs a trim through `setup_along`); returns how many rays were set up
    /// by `setup_along`. The kernel clips nothing (a clip shortens rays in
    /// [`Kernel::setup_along`] only).
    #[inline(always)]
    pub fn run<const MAX_TRIMS: usize>(&mut self, k: &Kernel, d: &RayDirection, n: usize) -> usize {
        debug_assert!(k.clip.is_none() && n <= LANES);
        let dir = d.source;
        let step = k.step;
        let mut o = [[0f32; LANES]; 3];
        for a in 0..3 {
            for l in 0..LANES {
                o[a][l] = self.origin[a][l] as f32;
            }
        }
        // The box's slabs.
        let mut t_in = [f32::NEG_INFINITY; LANES];
        let mut t_out = [f32::INFINITY; LANES];
        let mut hit = [true; LANES];
        for a in 0..3 {
            let hi = (k.dims[a] - 1) as f32;
            if dir[a] == 0.0 {
                for l in 0..LANES {
                    hit[l] &= !(o[a][l] < 0.0 || o[a][l] > hi);
                }
                continue;
            }
            let inv = d.inv_dir[a];
            for l in 0..LANES {
                let (x, y) = ((0.0 - o[a][l]) * inv, (hi - o[a][l]) * inv);
                t_in[l] = t_in[l].max(x.min(y));
                t_out[l] = t_out[l].min(x.max(y));
            }
        }
        // The lattice: its sample count and the parameter of its first sample (`floor_f32` is `f32::floor`).
        let mut t0 = [0f32; LANES];
        let mut k_end = [0u32; LANES];
        let mut t_first = [0f64; LANES];
        for l in 0..LANES {
            let ti = t_in[l].max(0.0);
            let to = t_out[l];
            let nf = ((to - ti) / step - self.j[l]).floor();
            // (A NaN count passes, as in `setup_along`.)
            let negative = nf < 0.0;
            hit[l] &= !(ti.is_nan() || to.is_nan() || ti > to || negative);
            k_end[l] = (nf as u32).wrapping_add(1);
            t0[l] = ti;
            t_first[l] = ti as f64 + self.j[l] as f64 * step as f64;
        }
        // Its first position in fixed point (`round_i64` is `f64::round` then `as i64`).
        let mut p0 = [[0i64; LANES]; 3];
        let mut exact = [true; LANES];
        for a in 0..3 {
            for l in 0..LANES {
                let x = ((o[a][l] as f64 + dir[a] as f64 * t_first[l]) * FIX_ONE).round();
                exact[l] &= x.abs() < EXACT_LIMIT;
                p0[a][l] = to_i64_exact(x);
            }
        }
        let hi = k.dims.map(|n| ((n - 1) as i64) << FIX_SHIFT);
        let d_fix = d.d_fix;
        // The last sample pulled back into the box, then the first.
        for _ in 0..MAX_TRIMS {
            for l in 0..LANES {
                let last = k_end[l].wrapping_sub(1) as i64;
                let mut out = false;
                for a in 0..3 {
                    let p = p0[a][l].wrapping_add(last.wrapping_mul(d_fix[a]));
                    out |= p < 0 || p > hi[a];
                }
                k_end[l] -= (k_end[l] > 0 && out) as u32;
            }
        }
        for _ in 0..MAX_TRIMS {
            for l in 0..LANES {
                let mut out = false;
                for a in 0..3 {
                    out |= p0[a][l] < 0 || p0[a][l] > hi[a];
                }
                let trim = k_end[l] > 0 && out;
                for a in 0..3 {
                    p0[a][l] = p0[a][l].wrapping_add(if trim { d_fix[a] } else { 0 });
                }
                t0[l] = if trim { t0[l] + step } else { t0[l] };
                k_end[l] -= trim as u32;
            }
        }
        // Lanes whose trimming went on past `MAX_TRIMS` samples (or whose position is beyond `to_i64_exact`) are
        // set up one by one below.
        let mut again = [false; LANES];
        for l in 0..LANES {
            hit[l] &= k_end[l] != 0;
            let last = k_end[l].wrapping_sub(1) as i64;
            let mut out = false;
            for a in 0..3 {
                let p = p0[a][l].wrapping_add(last.wrapping_mul(d_fix[a]));
                out |= p < 0 || p > hi[a] || p0[a][l] < 0 || p0[a][l] > hi[a];
            }
            again[l] = hit[l] && (out || !exact[l]);
        }
        for a in 0..3 {
            for l in 0..LANES {
                self.exit_b[a][l] = if dir[a] == 0.0 {
                    -1e30
                } else {
                    (o[a][l] * d.inv_dir[a] + t0[l]) * d.inv_step + self.j[l]
                };
            }
        }
        self.hit = hit;
        self.t0 = t0;
        self.k_end = k_end;
        self.p0 = p0;
        let mut slow = 0;
        for l in 0..n {
            if again[l] {
                slow += 1;
                match k.setup_along(self.ray_origin(l), d, self.j[l]) {
                    Some(r) => {
                        self.t0[l] = r.t0;
                        self.k_end[l] = r.k_end;
                        for a in 0..3 {
                            self.p0[a][l] = r.p0[a];
                            self.exit_b[a][l] = r.exit_b[a];
                        }
                    }
                    None => self.hit[l] = false,
                }
            }
        }
        slow
    }

    /// Lane `l`'s ray origin.
    #[inline(always)]
    pub fn ray_origin(&self, l: usize) -> [f64; 3] {
        [self.origin[0][l], self.origin[1][l], self.origin[2][l]]
    }

    /// Lane `l`'s ray along `d` (as [`Kernel::setup_along`] returns it).
    #[inline(always)]
    pub fn get(&self, d: &RayDirection, l: usize) -> Option<RaySetup> {
        if !self.hit[l] {
            return None;
        }
        Some(RaySetup {
            t0: self.t0[l],
            k_end: self.k_end[l],
            p0: [self.p0[0][l], self.p0[1][l], self.p0[2][l]],
            d_fix: d.d_fix,
            exit_a: d.exit_a,
            exit_b: [self.exit_b[0][l], self.exit_b[1][l], self.exit_b[2][l]],
            far: d.far,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::{dispatch, Isa, Simd, WithSimd};
    use crate::tf::{Lut, TransferFunction};
    use brickcast_volume::BrickAccess;

    /// Rows of parallel rays set up in lanes against [`Kernel::setup_along`], ray by ray.
    struct Compare<'a> {
        k: &'a Kernel<'a>,
        seed: u64,
        /// Out: lanes compared, lanes that hit, and rays that needed a trim (in the rows trimmed by
        /// `setup_along` alone).
        counts: &'a mut [usize; 3],
    }

    impl WithSimd for Compare<'_> {
        type Output = ();
        #[inline(always)]
        fn with<S: Simd>(self, _: S) {
            let k = self.k;
            let mut rnd = brickcast_testing::uniform_rng(self.seed);
            let mut lanes = SetupLanes::new();
            for case in 0..600 {
                let mut d = match case % 6 {
                    0 => [1.0, 0.0, 0.0],
                    1 => [0.0, -1.0, 0.0],
                    2 => [1.0, 1.0, 1.0],
                    3 => [0.0, rnd() - 0.5, rnd() - 0.5],
                    _ => [rnd() - 0.5, rnd() - 0.5, rnd() - 0.5],
                };
                let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                d = d.map(|c: f64| c / norm);
                let dir = k.direction(d);
                // A row of origins 50 voxels back from points in and around the box: on integer points (rays
                // that graze faces), or spread, a pixel pitch apart.
                let grid = case % 3 == 0;
                let start = [0, 1, 2].map(|i| {
                    let t = rnd() * (k.dims[i] + 2) as f64 - 1.0;
                    if grid {
                        t.floor()
                    } else {
                        t
                    }
                });
                let pitch = [0, 1, 2].map(|_| if grid { 1.0 } else { rnd() - 0.5 });
                let n = 1 + case % LANES;
                for l in 0..LANES {
                    for a in 0..3 {
                        lanes.origin[a][l] = start[a] + l as f64 * pitch[a] - 50.0 * d[a];
                    }
                    lanes.j[l] = if case % 2 == 0 { 0.0 } else { rnd() as f32 };
                }
                // Every fourth row with no trims in lanes: each ray that needs one goes to `setup_along`.
                if case % 4 == 0 {
                    self.counts[2] += lanes.run::<0>(k, &dir, n);
                } else {
                    lanes.run::<TRIMS>(k, &dir, n);
                }
                for l in 0..n {
                    let want = k.setup_along(lanes.ray_origin(l), &dir, lanes.j[l]);
                    let got = lanes.get(&dir, l);
                    assert_eq!(
                        format!("{got:?}"),
                        format!("{want:?}"),
                        "case {case}, lane {l}"
                    );
                    self.counts[0] += 1;
                    self.counts[1] += want.is_some() as usize;
                }
            }
        }
    }

    /// Ray setup in lanes gives every ray exactly what `setup_along` gives it, in every backend this CPU has
    /// (the caster uses the lanes from AVX2 on), with the trims in lanes and with all of them left to
    /// `setup_along`.
    #[test]
    fn lanes_equal_setup_along() {
        let dims = [37, 20, 9];
        let v = brickcast_testing::volume_from_fn(dims.map(|n| n as usize), |x, y, z| x + y + z);
        let bricks = BrickAccess::new(v.bricks());
        let tf = TransferFunction::preset("ct-bone").unwrap();
        let lut = Lut::new(&tf, &v, 0.5);
        for (i, step) in [0.5f32, 1.0, 0.125, 0.3, 4.0].into_iter().enumerate() {
            let k = Kernel::plain(&bricks, &lut, dims, step);
            for isa in Isa::CONCRETE {
                if !isa.available() {
                    eprintln!("{}: not on this CPU, skipped", isa.name());
                    continue;
                }
                let mut counts = [0; 3];
                let seed = 0x9e37_79b9 + i as u64;
                dispatch(
                    isa,
                    Compare {
                        k: &k,
                        seed,
                        counts: &mut counts,
                    },
                );
                eprintln!(
                    "step {step}, {}: {} rays, {} hit, {} trimmed by setup_along",
                    isa.name(),
                    counts[0],
                    counts[1],
                    counts[2]
                );
                assert!(
                    counts[1] > counts[0] / 4 && counts[2] > 20,
                    "{}: {counts:?}",
                    isa.name()
                );
            }
        }
    }
}
