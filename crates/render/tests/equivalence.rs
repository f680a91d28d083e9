//! Issue #2: every acceleration, in any combination and with 1 or 2 threads, gives the reference image.
//! Asserted bit for bit on the floating-point image (and so on the 8-bit image too), on the built-in phantom and
//! on the real chest CT `lidc-chest-ct-dicom`, for 3 transfer functions × 4 views. Issue #11 adds the
//! instruction-set axis: every path the CPU has (scalar, AVX2, AVX-512) × every mode; a path it lacks is
//! skipped with its reason printed.

mod common;

use brickcast_accel::ClassifyMode;
use brickcast_render::{
    Camera, GradientCache, GradientFilter, RenderRequest, Renderer, Skip, Zoom,
};
use brickcast_volume::Volume;
use common::isas;

const SIZE: u32 = 96;

fn views() -> Vec<Camera> {
    let c = Camera::default();
    vec![
        c,
        c.with_azimuth(90.0),
        c.with_azimuth(35.0)
            .with_elevation(20.0)
            .with_zoom(Zoom::Factor(2.5)),
        c.with_azimuth(200.0).with_elevation(-30.0),
    ]
}

fn render(r: &Renderer<&Volume>, req: &RenderRequest) -> brickcast_render::Frame {
    r.render(req).expect("valid request")
}

fn check_volume(name: &str, vol: &Volume, filters: &[GradientFilter]) {
    let r = Renderer::new(vol);
    let mut combos = 0;
    let isas = isas();
    for tf_name in ["ct-bone", "ct-soft-tissue", "ct-vessels"] {
        for classification in [ClassifyMode::Post, ClassifyMode::Pre] {
            for (vi, cam) in views().into_iter().enumerate() {
                let base = RenderRequest {
                    tf: tf_name.into(),
                    classification,
                    gradient: filters[vi % filters.len()],
                    camera: cam,
                    ..Default::default()
                }
                .with_size(SIZE, SIZE);
                let reference = render(
                    &r,
                    &RenderRequest {
                        reference: true,
                        ..base.clone()
                    },
                );
                assert!(
                    reference.counters.samples_visible > 0,
                    "{name} {tf_name} view {vi}: the reference image is empty"
                );
                for &isa in &isas {
                    for skip in [Skip::None, Skip::Bricks, Skip::Octree, Skip::All] {
                        for gradient_cache in [
                            GradientCache::None,
                            GradientCache::Cell,
                            GradientCache::Brick,
                        ] {
                            for threads in [1, 2] {
                                let f = render(
                                    &r,
                                    &RenderRequest {
                                        skip,
                                        gradient_cache,
                                        threads: Some(threads),
                                        isa,
                                        ..base.clone()
                                    },
                                );
                                assert_eq!(f.isa, isa);
                                assert!(
                                    f.image.bit_identical(&reference.image),
                                    "{name} {tf_name} {classification:?} view {vi} {isa:?} {skip:?} {gradient_cache:?} {threads} threads: differs from the reference (max 8-bit difference {})",
                                    f.image.max_diff_u8(&reference.image)
                                );
                                assert_eq!(
                                    f.counters.samples_visible,
                                    reference.counters.samples_visible
                                );
                                combos += 1;
                            }
                        }
                    }
                }
            }
        }
    }
    eprintln!("{name}: {combos} accelerated renders, all bit-identical to the reference");
}

#[test]
fn issue2_phantom_accelerations_match_reference() {
    let vol = common::phantom(160);
    use GradientFilter::*;
    check_volume("phantom", &vol, &[Neumann, Sobel, Central]);
}

#[test]
fn issue2_lidc_accelerations_match_reference() {
    let Some(vol) = common::scan("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    use GradientFilter::*;
    check_volume("lidc", &vol, &[Neumann, Central, Sobel]);
}

#[test]
fn issue2_cic_warm_and_after_tf_change_matches_reference() {
    // The CIC fills up over frames and is reset incrementally on TF changes: images must stay exact.
    let vol = common::phantom(128);
    let r = Renderer::new(&vol);
    let isas = isas();
    for tf_name in ["ct-bone", "ct-vessels", "ct-soft-tissue", "ct-bone"] {
        let base = RenderRequest {
            tf: tf_name.into(),
            camera: Camera::default().with_azimuth(30.0),
            ..Default::default()
        }
        .with_size(SIZE, SIZE);
        let rep = r
            .prepare(&base.tf.resolve().unwrap(), ClassifyMode::Post, base.step)
            .unwrap();
        let reference = render(
            &r,
            &RenderRequest {
                reference: true,
                ..base.clone()
            },
        );
        for frame in 0..3 {
            let f = render(
                &r,
                &RenderRequest {
                    isa: isas[frame % isas.len()],
                    ..base.clone()
                },
            );
            assert_eq!(
                f.image, reference.image,
                "{tf_name} frame {frame} ({:?})",
                rep.classified
            );
            if frame > 0 {
                assert_eq!(
                    f.counters.cic_marked, 0,
                    "a warm CIC marks nothing new for the same view"
                );
            }
        }
    }
}

/// Issue #2, session 4: the jump paths that depend on the step (cells walked sample by sample at steps of half
/// a voxel or more, cell and node exits computed and rounded below that) give the reference image at other
/// steps too, cold and warm, on the phantom and on the chest CT.
#[test]
fn issue2_other_steps_match_reference() {
    let phantom = common::phantom(128);
    let lidc = common::scan("lidc-chest-ct-dicom/dicom");
    let cams = [
        Camera::default().with_azimuth(25.0).with_elevation(10.0),
        Camera::default()
            .with_azimuth(120.0)
            .with_zoom(Zoom::Factor(1.7)),
    ];
    let mut renders = 0;
    for (name, vol) in
        std::iter::once(("phantom", &phantom)).chain(lidc.iter().map(|v| ("lidc", v)))
    {
        let r = Renderer::new(vol);
        for tf_name in ["ct-bone", "ct-soft-tissue"] {
            for step in [0.125f32, 0.3, 1.0, 1.7] {
                for (ci, cam) in cams.iter().enumerate() {
                    let base = RenderRequest {
                        tf: tf_name.into(),
                        step,
                        camera: *cam,
                        ..Default::default()
                    }
                    .with_size(SIZE, SIZE);
                    let reference = render(
                        &r,
                        &RenderRequest {
                            reference: true,
                            ..base.clone()
                        },
                    );
                    assert!(reference.counters.samples_visible > 0);
                    // Twice with everything on (CIC cold, then warm), and the octree without the CIC, on every
                    // instruction set.
                    for isa in isas() {
                        for skip in [Skip::All, Skip::All, Skip::Octree] {
                            let f = render(
                                &r,
                                &RenderRequest {
                                    skip,
                                    threads: Some(2),
                                    isa,
                                    ..base.clone()
                                },
                            );
                            assert!(
                                f.image.bit_identical(&reference.image),
                                "{name} {tf_name} step {step} view {ci} {isa:?} {skip:?}: differs from the reference (max 8-bit difference {})",
                                f.image.max_diff_u8(&reference.image)
                            );
                            renders += 1;
                        }
                    }
                }
            }
        }
    }
    eprintln!("{renders} accelerated renders at other steps, all identical to the reference");
}
