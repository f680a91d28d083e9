//! Issue #14: jitter of each ray's first sample. It is on by default; it removes the wood-grain rings that a
//! fixed sampling lattice leaves on `totalseg-ct-nifti/example_ct.nii.gz` at the default step, and every
//! acceleration gives the reference image with it on, off, and with another seed.

mod common;

use brickcast_render::{Camera, RenderRequest, Renderer, Skip, Zoom};
use common::{isas, phantom, scan};

/// Root-mean-square of `a − b` (8-bit RGB), after averaging the difference over blocks of `k × k` pixels:
/// the error that has structure at that scale (rings), with the pixel-to-pixel noise averaged out.
fn block_rms(a: &brickcast_render::Image, b: &brickcast_render::Image, k: usize) -> f64 {
    let (ra, rb) = (a.to_rgb8(), b.to_rgb8());
    let (w, h) = (a.width, a.height);
    let mut sum = 0.0;
    let mut n = 0usize;
    for by in 0..h / k {
        for bx in 0..w / k {
            for c in 0..3 {
                let mut d = 0.0;
                for y in by * k..(by + 1) * k {
                    for x in bx * k..(bx + 1) * k {
                        let i = (y * w + x) * 3 + c;
                        d += ra[i] as f64 - rb[i] as f64;
                    }
                }
                d /= (k * k) as f64;
                sum += d * d;
                n += 1;
            }
        }
    }
    (sum / n as f64).sqrt()
}

#[test]
fn issue14_jitter_removes_the_rings_of_example_ct() {
    let Some(vol) = scan("totalseg-ct-nifti/example_ct.nii.gz") else {
        return;
    };
    let r = Renderer::new(&vol);
    let base = RenderRequest {
        tf: "ct-soft-tissue".into(),
        ..Default::default()
    }
    .with_size(256, 256);
    assert!(base.jitter.is_some(), "jitter is on by default");
    let frame = |req: RenderRequest| r.render(&req).unwrap().image;
    // The image the lattice approximates: sixteen samples per voxel (no rings left at 8 bits).
    let fine = frame(RenderRequest {
        step: 0.0625,
        jitter: None,
        ..base.clone()
    });
    let plain = frame(RenderRequest {
        jitter: None,
        ..base.clone()
    });
    let jittered = frame(base.clone());
    let (e_plain, e_jit) = (block_rms(&plain, &fine, 4), block_rms(&jittered, &fine, 4));
    eprintln!("structured error (4×4 blocks) against step 0.0625: no jitter {e_plain:.3}, jitter {e_jit:.3}");
    // Measured 2026-12-16: 1.4 against 0.4 at 512²; the rings are the structured part of the error.
    assert!(
        e_jit < 0.5 * e_plain,
        "jitter left the rings: {e_jit:.3} against {e_plain:.3} without"
    );
}

#[test]
fn issue14_jitter_on_off_and_reseeded_matches_reference() {
    let lidc = scan("lidc-chest-ct-dicom/dicom");
    let phantom = phantom(128);
    let mut renders = 0;
    for (name, vol) in
        std::iter::once(("phantom", &phantom)).chain(lidc.iter().map(|v| ("lidc", v)))
    {
        let r = Renderer::new(vol);
        for jitter in [None, Some(0), Some(0x5eed_1234_abcd)] {
            for (tf, step, cam) in [
                ("ct-bone", 0.5f32, Camera::default().with_azimuth(30.0)),
                (
                    "ct-soft-tissue",
                    1.3,
                    Camera::default()
                        .with_azimuth(200.0)
                        .with_elevation(25.0)
                        .with_zoom(Zoom::Factor(1.4)),
                ),
            ] {
                let base = RenderRequest {
                    tf: tf.into(),
                    step,
                    camera: cam,
                    jitter,
                    ..Default::default()
                }
                .with_size(96, 96);
                let reference = common::reference(&r, &base);
                for isa in isas() {
                    for skip in [Skip::None, Skip::Bricks, Skip::Octree, Skip::All] {
                        let f = r
                            .render(&RenderRequest {
                                isa,
                                skip,
                                threads: Some(2),
                                ..base.clone()
                            })
                            .unwrap();
                        assert!(
                            f.image.bit_identical(&reference.image),
                            "{name} {tf} jitter {jitter:?} {isa:?} {skip:?}: differs from the reference (max 8-bit difference {})",
                            f.image.max_diff_u8(&reference.image)
                        );
                        renders += 1;
                    }
                }
            }
        }
        // Jitter changes the image, and the seed changes the jitter.
        let img = |jitter| {
            r.render(&RenderRequest {
                jitter,
                ..Default::default()
            })
            .unwrap()
            .image
        };
        let (off, on, other) = (img(None), img(Some(0)), img(Some(7)));
        assert!(
            !off.bit_identical(&on) && !on.bit_identical(&other),
            "{name}"
        );
    }
    eprintln!(
        "{renders} accelerated renders with and without jitter, all identical to the reference"
    );
}
