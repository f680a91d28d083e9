//! Image output: PNG or JPEG, chosen by the file's extension.

use anyhow::{Context, Result};
use brickcast_render::Image;
use std::io::BufWriter;
use std::path::Path;

/// JPEG quality of `-o x.jpg` (1–100): high, since a still picture is kept.
const JPEG_QUALITY: u8 = 95;

/// The image formats `-o` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Format {
    /// `.png`: lossless 8-bit RGB.
    Png,
    /// `.jpg`, `.jpeg`: baseline JPEG, quality [`JPEG_QUALITY`].
    Jpeg,
}

/// The format `path`'s extension names (case-insensitive); any other extension, or none, is a usage error
/// (checked before the scan is loaded).
pub(crate) fn format_of(path: &Path) -> Result<Format> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    match ext.as_deref() {
        Some("png") => Ok(Format::Png),
        Some("jpg" | "jpeg") => Ok(Format::Jpeg),
        Some(e) => crate::usage!(
            "-o {}: cannot write `.{e}` images (use .png, .jpg or .jpeg)",
            path.display()
        ),
        None => crate::usage!(
            "-o {}: the file name needs an extension that names the format (.png, .jpg or .jpeg)",
            path.display()
        ),
    }
}

/// Writes the image, composited over black, in the format its extension names.
pub(crate) fn write(path: &Path, img: &Image) -> Result<()> {
    let format = format_of(path)?;
    let rgb = img.to_rgb8();
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    match format {
        Format::Png => {
            let mut enc = png::Encoder::new(BufWriter::new(f), img.width as u32, img.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc
                .write_header()
                .with_context(|| format!("writing {}", path.display()))?;
            w.write_image_data(&rgb)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Format::Jpeg => {
            // JPEG holds at most 65535 pixels per edge; the request allows up to 16384.
            let (w, h) = (
                u16::try_from(img.width).context("image too wide for JPEG")?,
                u16::try_from(img.height).context("image too tall for JPEG")?,
            );
            jpeg_encoder::Encoder::new(BufWriter::new(f), JPEG_QUALITY)
                .encode(&rgb, w, h, jpeg_encoder::ColorType::Rgb)
                .with_context(|| format!("writing {}", path.display()))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn issue12_extension_names_the_format() {
        assert_eq!(format_of(Path::new("a/b.png")).unwrap(), Format::Png);
        assert_eq!(format_of(Path::new("b.JPG")).unwrap(), Format::Jpeg);
        assert_eq!(format_of(Path::new("b.jpeg")).unwrap(), Format::Jpeg);
        for bad in ["t2", "x.tif", "dir/"] {
            let e = format_of(Path::new(bad)).unwrap_err();
            assert!(e.is::<crate::UsageError>(), "{bad}: {e}");
        }
    }
}
