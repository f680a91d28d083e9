//! Stage 4 of a brick pass: every ray's visible samples of a chunk composited front to back, in sample order,
//! into its colour and transmittance, until the ray is opaque enough to stop (early ray termination).
//!
//! The samples of one ray are consecutive in the chunk; a ray's dependency chain is one multiplication per
//! sample ([`Kernel::composite`]), and the next ray's samples are independent of it, so the CPU overlaps them.

use super::march::{Ray, Samples};
use crate::kernel::Kernel;
use crate::Counters;

/// Composites the `buf.len` shaded samples of `buf` into `rays`; rays that become opaque are marked so, and
/// their later samples ignored. Returns true when a ray became opaque.
#[inline(always)]
pub(crate) fn integrate(k: &Kernel, buf: &Samples, rays: &mut [Ray], c: &mut Counters) -> bool {
    let t_stop = k.t_stop();
    let mut cur = usize::MAX;
    let (mut acc, mut t, mut opaque) = ([0f32; 3], 1f32, true);
    let mut visible = 0u64;
    let mut any = false;
    for e in 0..buf.len {
        let id = buf.ray[e] as usize;
        if id != cur {
            // The next ray's samples (each ray's are consecutive): its state in registers meanwhile.
            if cur != usize::MAX {
                let r = &mut rays[cur];
                (r.acc, r.t, r.opaque) = (acc, t, opaque);
            }
            cur = id;
            let r = &rays[id];
            (acc, t, opaque) = (r.acc, r.t, r.opaque);
        }
        if opaque {
            continue;
        }
        visible += 1;
        let rgb = [buf.r[e], buf.g[e], buf.b[e]];
        opaque = k.composite(&mut acc, &mut t, rgb, buf.alpha[e]);
        any |= opaque;
        debug_assert_eq!(opaque, t <= t_stop);
    }
    if cur != usize::MAX {
        let r = &mut rays[cur];
        (r.acc, r.t, r.opaque) = (acc, t, opaque);
    }
    c.samples_visible += visible;
    any
}
