//! Issue #14: label volumes. A segmentation is placed on the scan by world coordinates (not by voxel
//! index), every display (colour, mask, surfaces) gives the reference image under every acceleration, and the
//! displays mean what they say.

mod common;

use brickcast_accel::ClassifyMode;
use brickcast_render::{
    Camera, LabelDisplay, LabelEntry, LabelError, LabelVolume, Labels, Projection, RenderError,
    RenderRequest, Renderer, RequestError, TfSpec,
};
use brickcast_volume::{BrickedVolumeBuilder, Mat4, ValueEncoding, Volume};
use common::{assert_accelerated_match, phantom, scan, EVERY_CACHE};
use std::sync::Arc;

/// A volume of `dims` with geometry `world_from_voxel` and stored values `f(x, y, z)`.
fn volume_with(
    dims: [usize; 3],
    world_from_voxel: Mat4,
    encoding: ValueEncoding,
    f: impl Fn([usize; 3]) -> u16 + Sync,
) -> Volume {
    let mut b = BrickedVolumeBuilder::new(dims, u64::MAX).unwrap();
    b.fill_slices::<(), _>(|w| {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                w.values[y * dims[0] + x] = f([x, y, w.z]);
            }
        }
        Ok(())
    })
    .unwrap();
    let l = world_from_voxel.linear();
    let spacing = [0, 1, 2].map(|j| l.col(j).iter().map(|v| v * v).sum::<f64>().sqrt());
    Volume::new(b.finish(), spacing, world_from_voxel, encoding).unwrap()
}

fn affine(diag: [f64; 3], t: [f64; 3]) -> Mat4 {
    Mat4::from_linear_translation(&brickcast_volume::Mat3::diag(diag), t)
}

/// A segmentation whose rows run the other way (its second axis flipped, as the TotalSegmentator NIfTI of
/// the DICOM series): placed by world coordinates it lands where it belongs, not upside down.
#[test]
fn issue14_a_flipped_label_volume_is_placed_by_world_coordinates() {
    let d = [40, 30, 20];
    let scan = brickcast_testing::volume_from_fn(d, |x, _, _| x * 10.0);
    // Label voxel (x, y', z) lies at world (x, 29 − y', z): scan voxel (x, 29 − y', z).
    let labels = volume_with(
        d,
        affine([1.0, -1.0, 1.0], [0.0, 29.0, 0.0]),
        ValueEncoding::identity(),
        |p| if p[1] >= 25 { 5 } else { 0 },
    );
    let placed = LabelVolume::place(&scan, &labels).unwrap();
    for z in 0..d[2] {
        for y in 0..d[1] {
            for x in 0..d[0] {
                let want = if y <= 4 { 5 } else { 0 };
                assert_eq!(placed.label_at([x, y, z]).unwrap(), want, "({x}, {y}, {z})");
            }
        }
    }
    assert_eq!(
        placed.labels().collect::<Vec<_>>(),
        vec![(0, 40 * 25 * 20), (5, 40 * 5 * 20)]
    );

    // A coarser grid (2 mm) starting at the scan's origin: scan voxel x takes the nearest label voxel,
    // round(x / 2) (halves up); label values are the coarse x index + 1. Voxels beyond it get 0.
    let coarse = volume_with(
        [10, 15, 10],
        affine([2.0; 3], [0.0; 3]),
        ValueEncoding::identity(),
        |p| p[0] as u16 + 1,
    );
    let placed = LabelVolume::place(&scan, &coarse).unwrap();
    for x in 0..d[0] {
        let want = if x <= 18 {
            (x as u32).div_ceil(2) + 1
        } else {
            0
        };
        assert_eq!(placed.label_at([x, 3, 3]).unwrap(), want, "x = {x}");
    }
    // z beyond the coarse grid's last voxel centre (18 mm) plus half a voxel: background.
    assert_eq!(placed.label_at([4, 3, 19]).unwrap(), 0);
    assert_eq!(placed.label_at([40, 0, 0]), None);
    assert_eq!(placed.label_at([4, 3, 18]).unwrap(), 3);
}

/// A float label file (as a float32 NIfTI segmentation) is stored in 16 bits over its range, as every
/// float scan is: its whole numbers come back within half a step, and keep their labels.
#[test]
fn issue14_float_label_files_keep_their_labels() {
    let d = [24, 16, 8];
    let scan = brickcast_testing::volume_from_fn(d, |_, _, _| 0.0);
    let slope = 117.0 / 65535.0;
    let value = |p: [usize; 3]| ((p[0] + p[1] * 24 + p[2] * 7) % 118) as u32;
    let labels = volume_with(
        d,
        Mat4::identity(),
        ValueEncoding {
            slope,
            intercept: 0.0,
        },
        |p| (value(p) as f64 / slope).round() as u16,
    );
    let placed = LabelVolume::place(&scan, &labels).unwrap();
    for z in 0..d[2] {
        for y in 0..d[1] {
            for x in 0..d[0] {
                assert_eq!(placed.label_at([x, y, z]), Some(value([x, y, z])));
            }
        }
    }
    assert_eq!(placed.labels().count(), 118);
}

#[test]
fn issue14_label_volumes_that_do_not_fit_are_clear_errors() {
    let scan = brickcast_testing::volume_from_fn([16, 16, 16], |_, _, _| 0.0);
    // Entirely outside the scan.
    let away = volume_with(
        [8, 8, 8],
        affine([1.0; 3], [100.0, 0.0, 0.0]),
        ValueEncoding::identity(),
        |_| 3,
    );
    let e = LabelVolume::place(&scan, &away).unwrap_err();
    assert!(matches!(e, LabelError::NoOverlap { labelled: 512 }), "{e}");
    assert!(e.to_string().contains("another scan"), "{e}");
    // Values that are not whole numbers (a slope of 0.5 on odd stored values).
    let half = volume_with(
        [8, 8, 8],
        Mat4::identity(),
        ValueEncoding {
            slope: 0.5,
            intercept: 0.0,
        },
        |p| p[0] as u16,
    );
    let e = LabelVolume::place(&scan, &half).unwrap_err();
    assert!(
        matches!(e, LabelError::NotALabel { value } if value == 0.5),
        "{e}"
    );
    // Too many distinct labels.
    let e = LabelVolume::from_fn([32, 32, 1], |p| (p[1] * 32 + p[0]) as u32).unwrap_err();
    assert!(matches!(e, LabelError::TooMany { found: 256 }), "{e}");
    // A label volume of another grid than the renderer's volume.
    let other = Arc::new(LabelVolume::from_fn([8, 8, 8], |_| 1).unwrap());
    assert!(matches!(
        Renderer::new(&scan).with_labels(other),
        Err(LabelError::Dims { .. })
    ));
    // Labels asked for without a label volume, or in a mode without compositing.
    let req = RenderRequest {
        labels: Some(Labels::default()),
        ..Default::default()
    }
    .with_size(16, 16);
    assert!(matches!(
        Renderer::new(&scan).render(&req),
        Err(RenderError::NoLabels)
    ));
    let mip = RenderRequest {
        mode: brickcast_render::BlendMode::Maximum,
        ..req.clone()
    };
    assert!(matches!(mip.validate(), Err(RequestError::Labels(_))));
    let bad = RenderRequest {
        labels: Some(Labels {
            table: vec![LabelEntry {
                opacity: 1.5,
                ..LabelEntry::new(2)
            }],
            ..Default::default()
        }),
        ..req
    };
    let e = bad.validate().unwrap_err();
    assert!(e.to_string().contains("label 2: opacity 1.5"), "{e}");
}

/// The TotalSegmentator segmentation of the DICOM series: its NIfTI's rows run opposite to the DICOM's, so
/// the placed label of scan row y is the file's row 511 − y, and an index overlay would be upside down.
#[test]
fn issue14_totalseg_dicom_labels_land_on_their_ct() {
    let (Some(ct), Some(seg)) = (
        scan("totalseg-ct-dicom-seg/dicom"),
        scan("totalseg-ct-dicom-seg/example_seg_dicom.nii.gz"),
    ) else {
        return;
    };
    assert_eq!(ct.dims(), seg.dims());
    let placed = LabelVolume::place(&ct, &seg).unwrap();
    let d = ct.dims();
    let (mut same, mut flipped, mut labelled) = (0u64, 0u64, 0u64);
    for z in 0..d[2] {
        for y in 0..d[1] {
            for x in 0..d[0] {
                let got = placed.label_at([x, y, z]).unwrap();
                let by_world = seg.bricks().voxel([x, d[1] - 1 - y, z]) as u32;
                assert_eq!(got, by_world, "({x}, {y}, {z})");
                labelled += (got != 0) as u64;
                same += (got != 0 && got == seg.bricks().voxel([x, y, z]) as u32) as u64;
                flipped += (got != 0) as u64;
            }
        }
    }
    assert!(labelled > 100_000, "{labelled} labelled voxels");
    // Placed by index, most labelled voxels would carry another label.
    assert!(
        (same as f64) < 0.5 * flipped as f64,
        "{same} of {flipped} agree with the index overlay"
    );
    assert_eq!(placed.labels().count(), 32);
}

/// `example_seg` is on `example_ct_sm`'s grid; on `example_ct` (112 slices, the same x-y grid and origin)
/// world placement puts every labelled voxel in the first 30 slices.
#[test]
fn issue14_totalseg_nifti_labels_land_on_both_cts() {
    let (Some(sm), Some(full), Some(seg)) = (
        scan("totalseg-ct-nifti/example_ct_sm.nii.gz"),
        scan("totalseg-ct-nifti/example_ct.nii.gz"),
        scan("totalseg-ct-nifti/example_seg.nii.gz"),
    ) else {
        return;
    };
    let on_sm = LabelVolume::place(&sm, &seg).unwrap();
    let d = sm.dims();
    let mut n = 0u64;
    for z in 0..d[2] {
        for y in 0..d[1] {
            for x in 0..d[0] {
                let v = seg.bricks().voxel([x, y, z]) as u32;
                assert_eq!(on_sm.label_at([x, y, z]).unwrap(), v);
                n += (v != 0) as u64;
            }
        }
    }
    let on_full = LabelVolume::place(&full, &seg).unwrap();
    let counts = |v: &LabelVolume| v.labels().skip(1).collect::<Vec<_>>();
    assert_eq!(counts(&on_sm), counts(&on_full));
    // 41 labels and the background.
    assert_eq!(on_sm.labels().count(), 42);
    assert!(n > 50_000, "{n}");
}

/// Labels of the scan's own grid for the equivalence tests: a slab, a ball, an intensity-derived label
/// (bone, above 300 data units) and a corner box.
fn derived_labels(vol: &Volume) -> LabelVolume {
    let d = vol.dims();
    let enc = vol.encoding();
    let b = vol.bricks();
    LabelVolume::from_fn(d, |p| {
        let c = [0, 1, 2].map(|i| p[i] as f64 - d[i] as f64 / 2.0);
        let r2 = (0..3).map(|i| (c[i] / d[i] as f64).powi(2)).sum::<f64>();
        if r2 < 0.04 {
            2
        } else if p[0] < d[0] / 3 {
            1
        } else if enc.to_value(b.voxel(p) as f64) > 300.0 {
            7
        } else if p[1] > d[1] * 2 / 3 && p[2] < d[2] / 2 {
            9
        } else {
            0
        }
    })
    .unwrap()
}

fn table() -> Vec<LabelEntry> {
    vec![
        LabelEntry {
            color: Some([0.9, 0.2, 0.2]),
            ..LabelEntry::new(1)
        },
        LabelEntry {
            opacity: 0.4,
            ..LabelEntry::new(2)
        },
        LabelEntry {
            visible: false,
            ..LabelEntry::new(9)
        },
    ]
}

fn check_volume(name: &str, vol: &Volume, labels: LabelVolume) {
    let r = Renderer::new(vol).with_labels(Arc::new(labels)).unwrap();
    let style = |display| Labels {
        display,
        table: table(),
        ..Default::default()
    };
    // (labels, tf, classification, camera)
    let cases = [
        (
            style(LabelDisplay::Color),
            "ct-soft-tissue",
            ClassifyMode::Post,
            Camera::default().with_azimuth(30.0),
        ),
        (
            style(LabelDisplay::Mask),
            "ct-bone",
            ClassifyMode::Pre,
            Camera::default().with_azimuth(120.0).with_elevation(25.0),
        ),
        (
            style(LabelDisplay::Surfaces),
            "ct-bone",
            ClassifyMode::Post,
            Camera {
                projection: Projection::Perspective,
                ..Camera::default().with_azimuth(200.0).with_elevation(-20.0)
            },
        ),
        (
            style(LabelDisplay::Mask),
            "ct-soft-tissue",
            ClassifyMode::Post,
            Camera::default().with_azimuth(300.0),
        ),
    ];
    let mut combos = 0;
    for (ci, (labels, tf, classification, camera)) in cases.into_iter().enumerate() {
        let base = RenderRequest {
            tf: TfSpec::Preset(tf.into()),
            classification,
            camera,
            labels: Some(labels),
            ..Default::default()
        }
        .with_size(80, 80);
        let reference = common::reference(&r, &base);
        let plain = r
            .render(&RenderRequest {
                reference: true,
                labels: None,
                ..base.clone()
            })
            .unwrap();
        assert!(
            !reference.image.bit_identical(&plain.image),
            "{name} case {ci}: the labels change nothing"
        );
        assert!(
            reference.image.pixels.iter().any(|p| p[3] > 0.0),
            "{name} case {ci}: an empty image"
        );
        if base.labels.as_ref().unwrap().display == LabelDisplay::Mask {
            // Bricks whose labels all hide are skipped as transparent ones are.
            let count = |labels| {
                r.render(&RenderRequest {
                    labels,
                    ..base.clone()
                })
                .unwrap()
                .counters
            };
            let (masked, unmasked) = (count(base.labels.clone()), count(None));
            // (Skipped before the first projected node or in transparent bricks: hidden bricks project no
            // node either.)
            let skipped = |c: brickcast_render::Counters| c.skipped_brick + c.skipped_projection;
            assert!(
                skipped(masked) > skipped(unmasked),
                "{name} case {ci}: {} vs {} samples skipped",
                skipped(masked),
                skipped(unmasked)
            );
        }
        combos += assert_accelerated_match(
            &r,
            &base,
            &reference.image,
            &EVERY_CACHE,
            &format!("{name} case {ci}"),
        );
    }
    eprintln!("{name}: {combos} accelerated renders with labels, all identical to the reference");
}

#[test]
fn issue14_phantom_labels_match_reference() {
    let vol = phantom(120);
    let labels = derived_labels(&vol);
    check_volume("phantom", &vol, labels);
}

#[test]
fn issue14_lidc_labels_match_reference() {
    if let Some(vol) = scan("lidc-chest-ct-dicom/dicom") {
        let labels = derived_labels(&vol);
        check_volume("lidc", &vol, labels);
    }
}

#[test]
fn issue14_totalseg_labels_match_reference() {
    if let (Some(ct), Some(seg)) = (
        scan("totalseg-ct-nifti/example_ct.nii.gz"),
        scan("totalseg-ct-nifti/example_seg.nii.gz"),
    ) {
        let labels = LabelVolume::place(&ct, &seg).unwrap();
        check_volume("totalseg", &ct, labels);
    }
}

/// What the displays mean, on a slab (x < 32) and a ball (label 2) in a cube of soft tissue.
#[test]
fn issue14_label_displays_mean_what_they_say() {
    let vol = brickcast_testing::volume_from_fn([64, 64, 64], |_, _, _| 1100.0);
    let labels = LabelVolume::from_fn([64, 64, 64], |p| {
        let r2: f64 = p.iter().map(|&v| (v as f64 - 31.5).powi(2)).sum();
        if r2 < 15.0 * 15.0 {
            2
        } else if p[0] < 32 {
            1
        } else {
            0
        }
    })
    .unwrap();
    let r = Renderer::new(&vol).with_labels(Arc::new(labels)).unwrap();
    let tf = brickcast_render::TransferFunction {
        name: "grey".into(),
        units: brickcast_render::tf::Units::Data,
        opacity: vec![[1000.0, 0.0], [1050.0, 0.02]],
        color: vec![[0.0, 0.7, 0.7, 0.7]],
        shading: Default::default(),
        gradient_opacity: vec![],
    };
    let frame = |labels: Option<Labels>| {
        r.render(
            &RenderRequest {
                tf: tf.clone().into(),
                shading: false,
                labels,
                jitter: None,
                ..Default::default()
            }
            .with_size(64, 64),
        )
        .unwrap()
        .image
    };
    let red = LabelEntry {
        color: Some([1.0, 0.0, 0.0]),
        ..LabelEntry::new(1)
    };
    let plain = frame(None);
    let color = frame(Some(Labels {
        display: LabelDisplay::Color,
        table: vec![red.clone()],
        ..Default::default()
    }));
    let mask = frame(Some(Labels {
        display: LabelDisplay::Mask,
        table: vec![red.clone()],
        ..Default::default()
    }));
    let hide_all = |display| Labels {
        display,
        table: vec![
            LabelEntry {
                visible: false,
                ..LabelEntry::new(1)
            },
            LabelEntry {
                visible: false,
                ..LabelEntry::new(2)
            },
        ],
        ..Default::default()
    };
    let nothing = frame(Some(hide_all(LabelDisplay::Mask)));
    // Listing no label and hiding the others hides them all too.
    let none_listed = frame(Some(Labels {
        display: LabelDisplay::Mask,
        hide_others: true,
        ..Default::default()
    }));
    assert!(none_listed.bit_identical(&nothing));
    // The rays that cross the cube's depth are grey.
    let inside: Vec<usize> = (0..plain.pixels.len())
        .filter(|&i| plain.pixels[i][3] > 0.5)
        .collect();
    assert!(inside.len() > 64 * 64 / 2, "{}", inside.len());
    assert!(plain.pixels.iter().all(|p| p[0] == p[1]));
    // Coloured: the slab's half reddens (red over green).
    let reddish = inside
        .iter()
        .filter(|&&i| color.pixels[i][0] > 2.0 * color.pixels[i][1])
        .count();
    assert!(reddish > inside.len() / 3, "{reddish} red pixels");
    // Masked: the slab and the ball in the TF's grey, nothing outside the labels: the slab's half and the
    // ball's disc have pixels, the rest of the other half does not.
    let lit = mask.pixels.iter().filter(|p| p[3] > 0.0).count();
    assert!(mask.pixels.iter().all(|p| p[0] == p[1]));
    assert!(
        lit > inside.len() / 3 && lit < inside.len() * 9 / 10,
        "{lit} of {} pixels",
        inside.len()
    );
    assert!(nothing.pixels.iter().all(|p| p[3] == 0.0));
    // Surfaces: only the labels' boundaries, opaque, in their colours; with both hidden, nothing.
    let surfaces = frame(Some(Labels {
        display: LabelDisplay::Surfaces,
        table: vec![red],
        ..Default::default()
    }));
    let opaque = surfaces.pixels.iter().filter(|p| p[3] == 1.0).count();
    assert!(opaque > 64 * 64 / 3, "{opaque}");
    assert!(surfaces.pixels.iter().all(|p| p[3] == 0.0 || p[3] == 1.0));
    let empty = frame(Some(hide_all(LabelDisplay::Surfaces)));
    assert!(empty.pixels.iter().all(|p| p[3] == 0.0));
}
