//! Issue #11: the brick gradient cache computes a chunk's gradients through the cache when its samples are
//! dense, and each sample's eight corners from its own 4³ voxels when they are sparse. Both ways, with every
//! gradient filter and instruction set, give the reference image bit for bit; the counters show that both ways
//! were taken.

mod common;

use brickcast_render::{
    Camera, GradientCache, GradientFilter, RenderRequest, Renderer, Skip, Zoom,
};
use brickcast_volume::Volume;
use common::isas;

fn check(name: &str, vol: &Volume) {
    let r = Renderer::new(vol);
    // Sparse: a small image at a long step; dense: a close view at a short step.
    let cases = [
        ("sparse", 96u32, 2.0f32, Zoom::Fit),
        ("dense", 96, 0.25, Zoom::Factor(3.0)),
    ];
    for filter in [
        GradientFilter::Neumann,
        GradientFilter::Sobel,
        GradientFilter::Central,
    ] {
        for (what, size, step, zoom) in cases {
            let base = RenderRequest {
                tf: "ct-soft-tissue".into(),
                step,
                gradient: filter,
                camera: Camera::default()
                    .with_azimuth(30.0)
                    .with_elevation(15.0)
                    .with_zoom(zoom),
                ..Default::default()
            }
            .with_size(size, size);
            let reference = common::reference(&r, &base);
            assert!(
                reference.counters.samples_visible > 0,
                "{name} {what}: empty"
            );
            for isa in isas() {
                let f = r
                    .render(&RenderRequest {
                        isa,
                        skip: Skip::All,
                        gradient_cache: GradientCache::Brick,
                        threads: Some(2),
                        ..base.clone()
                    })
                    .unwrap();
                assert!(
                    f.image.bit_identical(&reference.image),
                    "{name} {what} {filter:?} {isa:?}: differs from the reference (max 8-bit difference {})",
                    f.image.max_diff_u8(&reference.image)
                );
                let c = &f.counters;
                eprintln!(
                    "{name} {what} {filter:?} {isa:?}: {} of {} chunks without the cache",
                    c.chunks_uncached, c.chunks
                );
                if what == "sparse" {
                    assert!(c.chunks_uncached > 0, "{name} {what} {isa:?}: {c:?}");
                } else {
                    assert!(c.chunks_uncached < c.chunks, "{name} {what} {isa:?}: {c:?}");
                    assert!(c.gradients_cached > 0);
                }
            }
        }
    }
}

#[test]
fn issue11_sparse_and_dense_chunks_match_reference_lidc() {
    if let Some(vol) = common::scan("lidc-chest-ct-dicom/dicom") {
        check("lidc", &vol);
    }
}

#[test]
fn issue11_sparse_and_dense_chunks_match_reference_phantom() {
    check("phantom", &common::phantom(150));
}
