//! Issue #2: acceleration memory, counted by the structures themselves, stays within 10% of the volume's
//! bytes; and the CIC never calls a cell invisible that holds a visible sample.

mod common;

use brickcast_accel::ClassifyMode;
use brickcast_render::tf::Units;
use brickcast_render::{Camera, RenderRequest, Renderer, TransferFunction};
use brickcast_volume::Volume;

fn everything_visible() -> TransferFunction {
    TransferFunction {
        name: "all".into(),
        units: Units::Fraction,
        opacity: vec![[0.0, 0.5]],
        color: vec![[0.0, 1.0, 1.0, 1.0]],
        shading: Default::default(),
        gradient_opacity: Vec::new(),
    }
}

fn check_budget(name: &str, vol: &Volume) {
    let r = Renderer::new(vol);
    // Worst case: every brick visible, so every brick has its CIC.
    r.prepare(&everything_visible(), ClassifyMode::Post, 0.5)
        .unwrap();
    let b = r.accel_bytes();
    let pct = 100.0 * b.total() as f64 / vol.storage_bytes() as f64;
    eprintln!("{name}: {b:?} = {pct:.2}% of {} bytes", vol.storage_bytes());
    assert!(
        pct <= 10.0,
        "{name}: acceleration structures take {pct:.2}% of the volume"
    );
    // Per brick exactly the paper's numbers: QBH 4, octree 2340, classification 66, CIC 4096 (+ a slot pointer).
    let n = vol.bricks().brick_count() as u64;
    assert_eq!(
        (b.qbh, b.minmax_octree, b.classification),
        (4 * n, 2340 * n, 66 * n)
    );
    assert_eq!(b.cic, (4096 + std::mem::size_of::<usize>() as u64 * 2) * n);
    // A real TF allocates the CIC only for visible bricks.
    r.prepare(
        &TransferFunction::preset("ct-bone").unwrap(),
        ClassifyMode::Post,
        0.5,
    )
    .unwrap();
    assert!(r.accel_bytes().cic < b.cic);
}

#[test]
fn issue2_accel_memory_within_budget_phantom() {
    let vol = common::phantom(192);
    check_budget("phantom", &vol);
}

#[test]
fn issue2_accel_memory_within_budget_lidc() {
    let Some(vol) = common::scan("lidc-chest-ct-dicom/dicom") else {
        return;
    };
    check_budget("lidc", &vol);
}

#[test]
fn issue2_cic_is_conservative() {
    // After frames from several directions, every cell the CIC marked must have an invisible corner range,
    // so no visible sample can lie in it. Checked through the public image contract: the accelerated image with a
    // warm CIC equals the reference for new views, and the marked count only grows.
    let vol = common::phantom(96);
    let r = Renderer::new(&vol);
    let mut marked = 0;
    for az in [0.0, 70.0, 140.0, 210.0, 280.0] {
        let req = RenderRequest {
            tf: "ct-vessels".into(),
            camera: Camera::default().with_azimuth(az).with_elevation(az / 10.0),
            ..Default::default()
        }
        .with_size(64, 64);
        let fast = r.render(&req).unwrap();
        let reference = r
            .render(&RenderRequest {
                reference: true,
                ..req
            })
            .unwrap();
        assert_eq!(fast.image, reference.image, "azimuth {az}");
        assert!(r.cic_marked() >= marked);
        marked = r.cic_marked();
    }
    assert!(marked > 0, "the CIC was used");
    // Brute force: every marked cell's eight corners classify invisible.
    let table = r.visibility().unwrap();
    let bv = vol.bricks();
    let mut checked = 0;
    for b in 0..bv.brick_count() {
        let bc = bv.brick_coords(b);
        for cell in 0..32 * 32 * 32 {
            if !r.cic_invisible(b, cell) {
                continue;
            }
            let l = [cell % 32, (cell / 32) % 32, cell / 1024];
            let (mut lo, mut hi) = (u16::MAX, 0);
            for c in 0..8 {
                let p = [0, 1, 2].map(|i| (bc[i] * 32 + l[i] + ((c >> i) & 1)) as i64);
                let v = bv.voxel_clamped(p[0], p[1], p[2]);
                lo = lo.min(v);
                hi = hi.max(v);
            }
            assert!(
                table.invisible(lo, hi),
                "brick {b} cell {cell} marked but its range {lo}..{hi} is visible"
            );
            checked += 1;
        }
    }
    assert_eq!(checked as u64, marked);
}
