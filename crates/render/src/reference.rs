//! The reference renderer (DESIGN.md §6): same lattice, filters and TF as the accelerated ray caster, but
//! no bricks skipped, no octree, no CIC, no gradient cache, one thread, pixel after pixel.

use crate::camera::CameraModel;
use crate::kernel::{jitter, Kernel};
use crate::project::ProjState;
use crate::Counters;

pub(crate) fn render(
    k: &Kernel,
    camera: &dyn CameraModel,
    jitter_seed: Option<u64>,
    counters: &mut Counters,
) -> Vec<[f32; 4]> {
    let (width, height) = camera.size();
    let mut out = vec![[0.0f32; 4]; width * height];
    let mut g8 = [[0.0f32; 4]; 8];
    for py in 0..height {
        for px in 0..width {
            counters.rays += 1;
            let j = jitter_seed.map(|s| jitter(px, py, s)).unwrap_or(0.0);
            let (origin, dir) = camera.ray(px, py);
            let Some(r) = k.setup(origin, dir, j) else {
                continue;
            };
            counters.rays_traced += 1;
            if let Some(p) = k.proj {
                // An intensity projection: the counted samples' values reduced, then made a pixel.
                let mut st = ProjState::EMPTY;
                for s in 0..r.k_end {
                    let (c, f) = k.locate(&r, s);
                    let v = k.corners(c);
                    counters.samples_taken += 1;
                    let Some(val) = k.classify_value(&v, f) else {
                        continue;
                    };
                    counters.samples_visible += 1;
                    if p.add(&mut st, val) {
                        break;
                    }
                }
                out[py * width + px] = p.pixel(&st);
                continue;
            }
            if let Some(iso) = k.iso {
                // An isosurface: the first sample that reaches the value, refined and shaded.
                for s in 0..r.k_end {
                    let (c, f) = k.locate(&r, s);
                    let v = k.corners(c);
                    counters.samples_taken += 1;
                    let Some(val) = k.classify_value(&v, f) else {
                        continue;
                    };
                    counters.samples_visible += 1;
                    if let Some(pixel) = k.iso_pixel(iso, &r, c, f, val) {
                        out[py * width + px] = pixel;
                        break;
                    }
                }
                continue;
            }
            let mut acc = [0.0f32; 3];
            let mut t = 1.0f32;
            for s in 0..r.k_end {
                let (c, f) = k.locate(&r, s);
                let v = k.corners(c);
                counters.samples_taken += 1;
                let Some((a, rgb)) = k.classify(&v, f) else {
                    continue;
                };
                counters.samples_visible += 1;
                // The label of the nearest voxel: its colour and opacity factor, before shading.
                let (rgb, a) = match k.labels {
                    Some(l) => l.sample(c, f, rgb, a),
                    None => (rgb, a),
                };
                let (rgb, a) = match &k.shade {
                    Some(sp) => {
                        for (i, g) in g8.iter_mut().enumerate() {
                            *g = k.gradient(c, i);
                        }
                        counters.gradients_computed += 8;
                        let (rgb, factor) = k.shade(sp, rgb, &g8, f);
                        // (Without a gradient opacity the factor is 1: the opacity is unchanged.)
                        (rgb, a * factor)
                    }
                    None => (rgb, a),
                };
                if k.composite(&mut acc, &mut t, rgb, a) {
                    break;
                }
            }
            out[py * width + px] = [acc[0], acc[1], acc[2], 1.0 - t];
        }
    }
    out
}
