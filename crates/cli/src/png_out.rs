//! PNG output.

use anyhow::{Context, Result};
use brickcast_render::Image;
use std::io::BufWriter;
use std::path::Path;

/// Writes the image as an 8-bit RGB PNG, composited over black.
pub(crate) fn write(path: &Path, img: &Image) -> Result<()> {
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(BufWriter::new(f), img.width as u32, img.height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc
        .write_header()
        .with_context(|| format!("writing {}", path.display()))?;
    w.write_image_data(&img.to_rgb8())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
