//! Helpers shared by the render crate's integration tests.
#![allow(dead_code)]

use brickcast_render::{Frame, GradientCache, Image, Isa, RenderRequest, Renderer, Skip};
use brickcast_volume::Volume;

/// The instruction sets this CPU has; the others are reported as skipped.
pub fn isas() -> Vec<Isa> {
    Isa::CONCRETE
        .into_iter()
        .filter(|isa| {
            let ok = isa.available();
            if !ok {
                brickcast_testing::skipped(&format!(
                    "{} paths: this CPU lacks {}",
                    isa.name(),
                    isa.requirement()
                ));
            }
            ok
        })
        .collect()
}

/// A scan of `../shared/data` by its relative path; `None` (reported) when the data folder is absent.
pub fn scan(rel: &str) -> Option<Volume> {
    let p = brickcast_testing::data_path(rel)?;
    let (vol, _) = brickcast_formats::load(
        p.to_str().expect("UTF-8 path"),
        &Default::default(),
        &brickcast_formats::no_progress,
    )
    .unwrap_or_else(|e| panic!("{rel}: {e}"));
    Some(vol)
}

/// The built-in phantom, `n` voxels a side.
pub fn phantom(n: usize) -> Volume {
    brickcast_formats::phantom::generate([n, n, n], u64::MAX, &brickcast_formats::no_progress)
        .expect("phantom")
}

/// The plain reference renderer's frame of `base` (one thread, nothing skipped or cached): what every
/// accelerated frame of it must equal.
pub fn reference<V: std::ops::Deref<Target = Volume>>(
    r: &Renderer<V>,
    base: &RenderRequest,
) -> Frame {
    r.render(&RenderRequest {
        reference: true,
        ..base.clone()
    })
    .expect("a valid request")
}

/// Every gradient cache, on 1 and 2 threads: the `caches` of [`assert_accelerated_match`] for a feature
/// that the shading stage sees.
pub const EVERY_CACHE: [(GradientCache, usize); 3] = [
    (GradientCache::Brick, 2),
    (GradientCache::Cell, 1),
    (GradientCache::None, 2),
];

/// Renders `base` with every instruction set of this CPU, every skip mode and each `(gradient cache, threads)`
/// of `caches`, and asserts each frame equals `reference` bit for bit (`what` names the case in a failure);
/// returns how many frames it compared.
pub fn assert_accelerated_match(
    r: &Renderer<&Volume>,
    base: &RenderRequest,
    reference: &Image,
    caches: &[(GradientCache, usize)],
    what: &str,
) -> usize {
    let mut combos = 0;
    for isa in isas() {
        for skip in [Skip::None, Skip::Bricks, Skip::Octree, Skip::All] {
            for &(gradient_cache, threads) in caches {
                let f = r
                    .render(&RenderRequest {
                        isa,
                        skip,
                        gradient_cache,
                        threads: Some(threads),
                        ..base.clone()
                    })
                    .unwrap();
                assert!(
                    f.image.bit_identical(reference),
                    "{what} {isa:?} {skip:?} {gradient_cache:?} {threads}: differs from the reference (max 8-bit difference {})",
                    f.image.max_diff_u8(reference)
                );
                combos += 1;
            }
        }
    }
    combos
}
