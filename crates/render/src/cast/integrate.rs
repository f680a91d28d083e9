//! Stage 4 of a brick pass: every visible sample of a chunk composited front to back into its ray's colour
//! and transmittance, until the ray is opaque enough to stop (early ray termination); or, for an intensity
//! projection, added to its ray's maximum, minimum or sum, until nothing more can change the pixel.
//!
//! A ray's samples are in sample order in the chunk, between other rays' (stage 1 advances several rays at
//! once); each ray's state is updated in place. A ray's dependency chain is one multiplication per sample
//! ([`Kernel::composite`]), and the samples of the other rays in between are independent of it, so the CPU
//! overlaps them.

use super::march::{key_ray, Ray, Samples};
use crate::kernel::Kernel;
use crate::Counters;

/// Composites the `buf.len` shaded samples of `buf` into `rays`; rays that become opaque are marked so, and
/// their later samples ignored. Returns true when a ray became opaque.
#[inline(always)]
pub(crate) fn integrate(k: &Kernel, buf: &Samples, rays: &mut [Ray], c: &mut Counters) -> bool {
    let mut visible = 0u64;
    let mut any = false;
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
    for e in 0..buf.len {
        let r = &mut rays[key_ray(buf.key[e])];
        if r.opaque {
            continue;
        }
        visible += 1;
        let rgb = [buf.r[e], buf.g[e], buf.b[e]];
        let opaque = k.composite(&mut r.acc, &mut r.t, rgb, buf.alpha[e]);
        r.opaque = opaque;
        any |= opaque;
    }
    c.samples_visible += visible;
    any
}
