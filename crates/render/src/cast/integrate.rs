//! Stage 4 of a brick pass: every visible sample of a chunk composited front to back into its ray's colour
//! and transmittance, until the ray is opaque enough to stop (early ray termination); or, for an intensity
//! projection, added to its ray's maximum, minimum or sum, until nothing more can change the pixel; or, for
//! an isosurface, the first that reaches the value made the ray's pixel.
//!
//! A ray's samples are in sample order in the chunk, between other rays' (stage 1 advances several rays at
//! once); each ray's state is updated in place. A ray's dependency chain is one multiplication per sample
//! ([`Kernel::composite`]), and the samples of the other rays in between are independent of it, so the CPU
//! overlaps them.

use super::march::{key_ray, Ray, Samples};
use crate::kernel::{composite_until, Kernel};
use crate::Counters;

/// Composites the `buf.len` shaded samples of `buf` into `rays`; rays that become opaque are marked so, and
/// their later samples ignored. Returns true when a ray became opaque.
#[inline(always)]
pub(crate) fn integrate(
    k: &Kernel,
    buf: &Samples,
    rays: &mut [Ray],
    base: [i32; 3],
    c: &mut Counters,
) -> bool {
    let mut visible = 0u64;
    let mut any = false;
    if let Some(iso) = k.iso {
        // An isosurface: a ray's first sample that reaches the value is its pixel (stage 3 did not run).
        for e in 0..buf.len {
            let r = &mut rays[key_ray(buf.key[e])];
            if r.opaque {
                continue;
            }
            visible += 1;
            let key = buf.key[e];
            let cell = [key & 31, (key >> 5) & 31, (key >> 10) & 31];
            let cell = [0, 1, 2].map(|i| base[i] + cell[i]);
            let f = [buf.fx[e], buf.fy[e], buf.fz[e]];
            if let Some(px) = k.iso_pixel(iso, &r.setup, cell, f, buf.val[e]) {
                r.acc = [px[0], px[1], px[2]];
                r.t = 1.0 - px[3];
                r.opaque = true;
                any = true;
            }
        }
        c.samples_visible += visible;
        return any;
    }
    if let Some(p) = k.proj {
        // An intensity projection: each sample's value into its ray's reduction (stage 3 did not run).
        for e in 0..buf.len {
            let r = &mut rays[key_ray(buf.key[e])];
            if r.opaque {
                continue;
            }
            visible += 1;
            let stop = p.add(&mut r.proj, buf.val[e]);
            r.opaque = stop;
            any |= stop;
        }
        c.samples_visible += visible;
        return any;
    }
    let len = buf.len.min(super::march::CHUNK);
    let (visible, any) = front_to_back(
        k.t_stop(),
        rays,
        &buf.key[..len],
        &buf.alpha[..len],
        [&buf.r[..len], &buf.g[..len], &buf.b[..len]],
    );
    c.samples_visible += visible;
    any
}

/// Front-to-back compositing of the samples `keys` (opacity `alpha`, colour `rgb`) into their rays, until
/// each is opaque enough to stop (transmittance at most `t_stop`); returns the samples composited and whether
/// a ray became opaque.
///
/// The columns as zipped slices (no index checks but the ray's), the count of composited samples from those
/// skipped (rare), and a ray's `opaque` stored only when it becomes set (a branch almost never taken): three
/// instructions and a store per sample fewer than a loop over indices.
#[inline(always)]
fn front_to_back(
    t_stop: f32,
    rays: &mut [Ray],
    keys: &[i32],
    alpha: &[f32],
    rgb: [&[f32]; 3],
) -> (u64, bool) {
    let [red, green, blue] = rgb;
    let mut skipped = 0u64;
    let mut any = false;
    for ((((&key, &a), &r), &g), &b) in keys.iter().zip(alpha).zip(red).zip(green).zip(blue) {
        let ray = &mut rays[key_ray(key)];
        if ray.opaque {
            skipped += 1;
            continue;
        }
        if composite_until(t_stop, &mut ray.acc, &mut ray.t, [r, g, b], a) {
            ray.opaque = true;
            any = true;
        }
    }
    (keys.len() as u64 - skipped, any)
}
