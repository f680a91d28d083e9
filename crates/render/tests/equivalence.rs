//! Issue #2: every acceleration, in any combination and with 1 or 2 threads, gives the reference image.
//! Asserted bit for bit on the floating-point image (and so on the 8-bit image too), on the built-in phantom and
//! on the real chest CT `lidc-chest-ct-dicom`, for 3 transfer functions × 4 views. Issue #11 adds the
//! instruction-set axis: every path the CPU has (scalar, AVX2, AVX-512) × every mode; a path it lacks is
//! skipped with its reason printed.

use brickcast_accel::ClassifyMode;
use brickcast_render::{
    Camera, GradientCache, Image, Isa, RenderOptions, Renderer, Skip, TransferFunction, Zoom,
};
use brickcast_volume::Volume;

const SIZE: usize = 96;

/// True when the two float images agree bit for bit (and so in every 8-bit value too).
fn bit_identical(a: &Image, b: &Image) -> bool {
    a.pixels.len() == b.pixels.len()
        && a.pixels
            .iter()
            .zip(&b.pixels)
            .all(|(p, q)| p.map(f32::to_bits) == q.map(f32::to_bits))
}

/// The instruction sets this CPU has; the others are reported as skipped.
fn isas() -> Vec<Isa> {
    Isa::CONCRETE
        .into_iter()
        .filter(|isa| {
            let ok = isa.available();
            if !ok {
                eprintln!(
                    "SKIP: {} paths: this CPU lacks {}",
                    isa.name(),
                    isa.requirement()
                );
            }
            ok
        })
        .collect()
}

fn views() -> Vec<Camera> {
    let c = Camera::new(SIZE, SIZE);
    vec![
        c,
        c.with_azimuth(90.0),
        c.with_azimuth(35.0)
            .with_elevation(20.0)
            .with_zoom(Zoom::Factor(2.5)),
        c.with_azimuth(200.0).with_elevation(-30.0),
    ]
}

fn check_volume(name: &str, vol: &Volume, filters: &[brickcast_render::GradientFilter]) {
    let mut r = Renderer::new(vol);
    let mut combos = 0;
    let isas = isas();
    for tf_name in ["ct-bone", "ct-soft-tissue", "ct-vessels"] {
        let tf = TransferFunction::preset(tf_name).unwrap();
        for mode in [ClassifyMode::Post, ClassifyMode::Pre] {
            r.prepare(&tf, 0.5, mode);
            for (vi, cam) in views().iter().enumerate() {
                let filter = filters[vi % filters.len()];
                let base = RenderOptions {
                    gradient: filter,
                    ..Default::default()
                };
                let reference = r.render(
                    cam,
                    &RenderOptions {
                        reference: true,
                        ..base
                    },
                );
                assert!(
                    reference.counters.samples_visible > 0,
                    "{name} {tf_name} view {vi}: the reference image is empty"
                );
                for &isa in &isas {
                    for skip in [Skip::None, Skip::Bricks, Skip::Octree, Skip::All] {
                        for cache in [
                            GradientCache::None,
                            GradientCache::Cell,
                            GradientCache::Brick,
                        ] {
                            for threads in [1, 2] {
                                let o = RenderOptions {
                                    skip,
                                    gradient_cache: cache,
                                    threads: Some(threads),
                                    isa,
                                    ..base
                                };
                                let f = r.render(cam, &o);
                                assert!(
                                    bit_identical(&f.image, &reference.image),
                                    "{name} {tf_name} {mode:?} view {vi} {isa:?} {skip:?} {cache:?} {threads} threads: differs from the reference (max 8-bit difference {})",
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
    let vol = brickcast_formats::phantom::generate(
        [160, 160, 160],
        u64::MAX,
        &brickcast_formats::no_progress,
    )
    .unwrap();
    use brickcast_render::GradientFilter::*;
    check_volume("phantom", &vol, &[Neumann, Sobel, Central]);
}

#[test]
fn issue2_lidc_accelerations_match_reference() {
    let Some(p) = brickcast_testing::data_path("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    let (vol, _) = brickcast_formats::load(
        p.to_str().unwrap(),
        &Default::default(),
        &brickcast_formats::no_progress,
    )
    .unwrap();
    use brickcast_render::GradientFilter::*;
    check_volume("lidc", &vol, &[Neumann, Central, Sobel]);
}

#[test]
fn issue2_cic_warm_and_after_tf_change_matches_reference() {
    // The CIC fills up over frames and is reset incrementally on TF changes: images must stay exact.
    let vol = brickcast_formats::phantom::generate(
        [128, 128, 128],
        u64::MAX,
        &brickcast_formats::no_progress,
    )
    .unwrap();
    let mut r = Renderer::new(&vol);
    let cam = Camera::new(SIZE, SIZE).with_azimuth(30.0);
    let isas = isas();
    for tf_name in ["ct-bone", "ct-vessels", "ct-soft-tissue", "ct-bone"] {
        let tf = TransferFunction::preset(tf_name).unwrap();
        let rep = r.prepare(&tf, 0.5, ClassifyMode::Post);
        let reference = r.render(
            &cam,
            &RenderOptions {
                reference: true,
                ..Default::default()
            },
        );
        for frame in 0..3 {
            let f = r.render(
                &cam,
                &RenderOptions {
                    isa: isas[frame % isas.len()],
                    ..Default::default()
                },
            );
            assert_eq!(
                f.image, reference.image,
                "{tf_name} frame {frame} (CIC reset {} bricks)",
                rep.cic_reset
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
/// a voxel or more, cell and node exits computed and rounded below that; CIC walks through marked cells) give
/// the reference image at other steps too, cold and warm, on the phantom and on the chest CT.
#[test]
fn issue2_other_steps_match_reference() {
    let phantom = brickcast_formats::phantom::generate(
        [128, 128, 128],
        u64::MAX,
        &brickcast_formats::no_progress,
    )
    .unwrap();
    let lidc = brickcast_testing::data_path("lidc-chest-ct-dicom/dicom").map(|p| {
        brickcast_formats::load(
            p.to_str().unwrap(),
            &Default::default(),
            &brickcast_formats::no_progress,
        )
        .unwrap()
        .0
    });
    let cams = [
        Camera::new(SIZE, SIZE)
            .with_azimuth(25.0)
            .with_elevation(10.0),
        Camera::new(SIZE, SIZE)
            .with_azimuth(120.0)
            .with_zoom(Zoom::Factor(1.7)),
    ];
    let mut renders = 0;
    for (name, vol) in
        std::iter::once(("phantom", &phantom)).chain(lidc.iter().map(|v| ("lidc", v)))
    {
        let mut r = Renderer::new(vol);
        for tf_name in ["ct-bone", "ct-soft-tissue"] {
            let tf = TransferFunction::preset(tf_name).unwrap();
            for step in [0.125f32, 0.3, 1.0, 1.7] {
                r.prepare(&tf, step, ClassifyMode::Post);
                for (ci, cam) in cams.iter().enumerate() {
                    let reference = r.render(
                        cam,
                        &RenderOptions {
                            reference: true,
                            ..Default::default()
                        },
                    );
                    assert!(reference.counters.samples_visible > 0);
                    // Twice with everything on (CIC cold, then warm), and the octree without the CIC, on every
                    // instruction set.
                    for isa in isas() {
                        for skip in [Skip::All, Skip::All, Skip::Octree] {
                            let f = r.render(
                                cam,
                                &RenderOptions {
                                    skip,
                                    threads: Some(2),
                                    isa,
                                    ..Default::default()
                                },
                            );
                            assert!(
                                bit_identical(&f.image, &reference.image),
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
