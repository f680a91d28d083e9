//! Frames as the page receives them: the volume's histogram and the encoded image.

use crate::protocol::Histogram;
use brickcast_volume::{Volume, BRICK};
use rayon::prelude::*;

/// Bins of the histogram sent to the page.
pub const HISTOGRAM_BINS: usize = 256;

/// Histogram of the volume's voxels (padding excluded) over its value range, in data units.
pub fn histogram(volume: &Volume) -> Histogram {
    let (lo, hi) = volume.stored_range();
    let span = (hi - lo) as usize + 1;
    let bins = HISTOGRAM_BINS.min(span);
    let b = volume.bricks();
    let dims = b.dims();
    let counts = (0..b.brick_count())
        .into_par_iter()
        .fold(
            || vec![0u64; bins],
            |mut acc, i| {
                let c = b.brick_coords(i);
                let ext = [0, 1, 2].map(|a| BRICK.min(dims[a] - c[a] * BRICK));
                let data = b.brick(i);
                for z in 0..ext[2] {
                    for y in 0..ext[1] {
                        let row = &data[(z * BRICK + y) * BRICK..][..ext[0]];
                        for &v in row {
                            // Stored values lie in [lo, hi] by the volume's invariant.
                            acc[(v - lo) as usize * bins / span] += 1;
                        }
                    }
                }
                acc
            },
        )
        .reduce(
            || vec![0u64; bins],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                a
            },
        );
    let enc = volume.encoding();
    Histogram {
        lo: enc.to_value(lo as f64),
        hi: enc.to_value(hi as f64 + 1.0),
        counts,
    }
}

/// JPEG quality while the user interacts (percent).
pub const JPEG_QUALITY: u8 = 85;

/// Encodes RGB as JPEG.
pub fn jpeg(rgb: &[u8], width: usize, height: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(rgb.len() / 8);
    let enc = jpeg_encoder::Encoder::new(&mut out, JPEG_QUALITY);
    enc.encode(
        rgb,
        width as u16,
        height as u16,
        jpeg_encoder::ColorType::Rgb,
    )
    .expect("JPEG of an in-memory RGB image within 4096 px");
    out
}

/// Encodes RGB as PNG (fast compression: the page shows it at once, losslessly).
pub fn png(rgb: &[u8], width: usize, height: usize) -> Vec<u8> {
    png_channels(rgb, width, height, 3)
}

/// Encodes 8-bit RGB (`channels` 3) or RGBA (`channels` 4) pixels, row-major, as PNG with fast compression.
///
/// # Panics
/// When `channels` is neither 3 nor 4, or `pixels` is not `width × height × channels` bytes.
pub fn png_channels(pixels: &[u8], width: usize, height: usize, channels: usize) -> Vec<u8> {
    let color = match channels {
        3 => png::ColorType::Rgb,
        4 => png::ColorType::Rgba,
        c => panic!("a PNG of {c} channels"),
    };
    let mut out = Vec::with_capacity(pixels.len() / 4);
    {
        let mut enc = png::Encoder::new(&mut out, width as u32, height as u32);
        enc.set_color(color);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header().expect("PNG header to memory");
        w.write_image_data(pixels).expect("PNG data to memory");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_every_voxel_once() {
        let v = brickcast_formats::load(
            "demo:40x33x70",
            &Default::default(),
            &brickcast_formats::no_progress,
        )
        .unwrap()
        .0;
        let h = histogram(&v);
        assert_eq!(h.counts.iter().sum::<u64>(), 40 * 33 * 70);
        let (lo, hi) = v.value_range();
        assert_eq!(h.lo, lo);
        assert!(h.hi > hi);
    }

    #[test]
    fn encoders_make_decodable_headers() {
        let rgb = vec![128u8; 3 * 20 * 10];
        let j = jpeg(&rgb, 20, 10);
        assert_eq!(&j[..2], &[0xFF, 0xD8]);
        let p = png(&rgb, 20, 10);
        assert_eq!(&p[1..4], b"PNG");
    }
}
