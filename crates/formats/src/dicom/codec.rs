//! Decoders of encapsulated pixel data: one frame's codestream in, its samples out as native little-endian
//! bytes of BitsAllocated each, the layout uncompressed pixel data have (the caller then converts them as it
//! converts native slices).
//!
//! # Invariants
//! - The output holds exactly `rows * cols` samples, or the frame is refused: a codestream of other dimensions,
//!   components or precision, or one that ends early, is an error, never a partial slice.
//! - The codestreams are untrusted: every length and offset is checked before it is used; the decoders are
//!   memory-safe Rust except CharLS (JPEG-LS, C++), whose output size is checked against the header first.

use super::syntax::Codec;

/// What a frame must decode to.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FrameSpec {
    pub rows: usize,
    pub cols: usize,
    /// 8, 16 or 32.
    pub bits_allocated: u16,
}

impl FrameSpec {
    fn samples(&self) -> usize {
        self.rows * self.cols
    }
    fn bytes(&self) -> usize {
        self.samples() * (self.bits_allocated / 8) as usize
    }
    fn check_dims(&self, what: &str, cols: usize, rows: usize) -> Result<(), String> {
        if (cols, rows) != (self.cols, self.rows) {
            return Err(format!(
                "the {what} codestream is {cols}x{rows}, the header says {}x{}",
                self.cols, self.rows
            ));
        }
        Ok(())
    }
}

/// Decodes one frame into `out` (cleared first).
pub(crate) fn decode(
    codec: Codec,
    data: &[u8],
    spec: &FrameSpec,
    out: &mut Vec<u8>,
) -> Result<(), String> {
    out.clear();
    match codec {
        Codec::Rle => rle(data, spec, out)?,
        Codec::Jpeg => jpeg(data, spec, out)?,
        Codec::JpegLs => jpeg_ls(data, spec, out)?,
        Codec::Jpeg2000 => jpeg2000(data, spec, out)?,
    }
    debug_assert_eq!(out.len(), spec.bytes());
    Ok(())
}

/// Writes integer samples as little-endian words of BitsAllocated (two's complement when negative).
fn put_samples(spec: &FrameSpec, values: impl Iterator<Item = i64>, out: &mut Vec<u8>) {
    out.reserve(spec.bytes());
    match spec.bits_allocated {
        8 => out.extend(values.map(|v| v as u8)),
        16 => values.for_each(|v| out.extend_from_slice(&(v as u16).to_le_bytes())),
        _ => values.for_each(|v| out.extend_from_slice(&(v as u32).to_le_bytes())),
    }
}

/// Samples wider than 8 bits, two bytes each in native byte order (as jpeg-decoder and CharLS write them).
fn native_words(pixels: &[u8]) -> impl Iterator<Item = i64> + '_ {
    pixels
        .chunks_exact(2)
        .map(|c| u16::from_ne_bytes([c[0], c[1]]) as i64)
}

/// RLE Lossless (PS3.5 Annex G): a 64-byte header of segment offsets, one PackBits segment per byte plane,
/// most significant byte first.
fn rle(data: &[u8], spec: &FrameSpec, out: &mut Vec<u8>) -> Result<(), String> {
    if data.len() < 64 {
        return Err(format!("RLE header is {} bytes, not 64", data.len()));
    }
    let word =
        |i: usize| u32::from_le_bytes(data[4 * i..4 * i + 4].try_into().expect("4 bytes")) as usize;
    let bpp = (spec.bits_allocated / 8) as usize;
    let segments = word(0);
    if segments != bpp {
        return Err(format!(
            "RLE frame has {segments} segments; {bpp} expected for one sample of {} bits",
            spec.bits_allocated
        ));
    }
    let n = spec.samples();
    out.resize(n * bpp, 0);
    for s in 0..segments {
        let start = word(1 + s);
        let end = if s + 1 < segments {
            word(2 + s)
        } else {
            data.len()
        };
        if start < 64 || start > end || end > data.len() {
            return Err(format!(
                "RLE segment {s} spans bytes {start}..{end} of a {}-byte frame",
                data.len()
            ));
        }
        // Segment s holds byte (bpp - 1 - s) of every sample: the most significant first.
        let byte = bpp - 1 - s;
        let src = &data[start..end];
        let (mut i, mut o) = (0usize, 0usize);
        while o < n && i < src.len() {
            let c = src[i] as i8;
            i += 1;
            if c >= 0 {
                let run = c as usize + 1;
                if i + run > src.len() || o + run > n {
                    return Err(format!(
                        "RLE segment {s}: a literal run of {run} bytes at byte {} overruns the segment or the frame",
                        start + i - 1
                    ));
                }
                for (k, &b) in src[i..i + run].iter().enumerate() {
                    out[(o + k) * bpp + byte] = b;
                }
                i += run;
                o += run;
            } else if c != -128 {
                let run = 1 - c as isize;
                let run = run as usize;
                if i >= src.len() || o + run > n {
                    return Err(format!(
                        "RLE segment {s}: a repeat run of {run} bytes at byte {} overruns the segment or the frame",
                        start + i - 1
                    ));
                }
                let b = src[i];
                i += 1;
                for k in 0..run {
                    out[(o + k) * bpp + byte] = b;
                }
                o += run;
            }
        }
        if o < n {
            return Err(format!("RLE segment {s} ends after {o} of {n} samples"));
        }
    }
    Ok(())
}

/// JPEG (ISO 10918-1) baseline, extended and lossless, greyscale.
fn jpeg(data: &[u8], spec: &FrameSpec, out: &mut Vec<u8>) -> Result<(), String> {
    use jpeg_decoder::{Decoder, PixelFormat};
    let mut d = Decoder::new(data);
    let pixels = d.decode().map_err(|e| format!("JPEG: {e}"))?;
    let info = d.info().ok_or("JPEG: no frame header")?;
    spec.check_dims("JPEG", info.width as usize, info.height as usize)?;
    let n = spec.samples();
    match info.pixel_format {
        PixelFormat::L8 if pixels.len() == n => {
            put_samples(spec, pixels.iter().map(|&b| b as i64), out)
        }
        PixelFormat::L16 if pixels.len() == 2 * n && spec.bits_allocated >= 16 => {
            put_samples(spec, native_words(&pixels), out)
        }
        f => {
            return Err(format!(
                "JPEG frame of {f:?} ({} bytes) does not fit {}-bit greyscale samples",
                pixels.len(),
                spec.bits_allocated
            ))
        }
    }
    Ok(())
}

/// JPEG-LS (ISO 14495-1) by CharLS.
#[cfg(feature = "jpeg-ls")]
fn jpeg_ls(data: &[u8], spec: &FrameSpec, out: &mut Vec<u8>) -> Result<(), String> {
    // One decoder for the header, another for the samples (CharLS's decoder reads a header once).
    let info = charls::CharLS::default()
        .get_frame_info(data)
        .map_err(|e| format!("JPEG-LS header: {e}"))?;
    spec.check_dims("JPEG-LS", info.width as usize, info.height as usize)?;
    if info.component_count != 1 || !(2..=16).contains(&info.bits_per_sample) {
        return Err(format!(
            "JPEG-LS frame of {} components, {} bits: greyscale of at most 16 bits expected",
            info.component_count, info.bits_per_sample
        ));
    }
    if info.bits_per_sample > 8 && spec.bits_allocated < 16 {
        return Err(format!(
            "JPEG-LS frame of {} bits in {}-bit samples",
            info.bits_per_sample, spec.bits_allocated
        ));
    }
    let pixels = charls::CharLS::default()
        .decode(data)
        .map_err(|e| format!("JPEG-LS: {e}"))?;
    let n = spec.samples();
    if info.bits_per_sample <= 8 && pixels.len() == n {
        put_samples(spec, pixels.iter().map(|&b| b as i64), out);
    } else if pixels.len() == 2 * n {
        put_samples(spec, native_words(&pixels), out);
    } else {
        return Err(format!(
            "JPEG-LS decoded {} bytes for {n} samples",
            pixels.len()
        ));
    }
    Ok(())
}

#[cfg(not(feature = "jpeg-ls"))]
fn jpeg_ls(_: &[u8], _: &FrameSpec, _: &mut Vec<u8>) -> Result<(), String> {
    Err("JPEG-LS: this build of brickcast lacks the `jpeg-ls` feature".into())
}

/// The first component's signedness and precision from a JPEG 2000 codestream's SIZ segment.
fn j2k_component(data: &[u8]) -> Option<(bool, u8)> {
    // A JP2 file wraps the codestream in boxes; find its start (SOC then SIZ).
    let at = data
        .windows(4)
        .position(|w| w == [0xff, 0x4f, 0xff, 0x51])?;
    // SOC (2), SIZ marker (2), Lsiz (2), Rsiz (2), 8 four-byte sizes (32), Csiz (2): the first Ssiz.
    let ssiz = *data.get(at + 42)?;
    Some((ssiz & 0x80 != 0, (ssiz & 0x7f) + 1))
}

/// JPEG 2000 (ISO 15444-1), codestream or JP2, by hayro-jpeg2000 (pure Rust).
fn jpeg2000(data: &[u8], spec: &FrameSpec, out: &mut Vec<u8>) -> Result<(), String> {
    use hayro_jpeg2000::{DecodeSettings, DecoderContext, Image};
    let (signed, precision) = j2k_component(data).ok_or("JPEG 2000: no SIZ marker segment")?;
    if precision as u16 > spec.bits_allocated || precision > 24 {
        return Err(format!(
            "JPEG 2000 component of {precision} bits in {}-bit samples",
            spec.bits_allocated
        ));
    }
    let settings = DecodeSettings {
        resolve_palette_indices: false,
        strict: true,
        ..Default::default()
    };
    let image = Image::new(data, &settings).map_err(|e| format!("JPEG 2000: {e:?}"))?;
    spec.check_dims("JPEG 2000", image.width() as usize, image.height() as usize)?;
    let mut ctx = DecoderContext::default();
    let decoded = image
        .decode(&mut ctx)
        .map_err(|e| format!("JPEG 2000: {e:?}"))?;
    let comps = decoded.components();
    if comps.len() != 1 {
        return Err(format!(
            "JPEG 2000 frame has {} components; greyscale expected",
            comps.len()
        ));
    }
    let samples = comps[0].samples();
    if samples.len() != spec.samples() {
        return Err(format!(
            "JPEG 2000 decoded {} samples, {} expected",
            samples.len(),
            spec.samples()
        ));
    }
    // The decoder applies the DC level shift of unsigned components to signed ones too: take it back.
    let shift = if signed { 1i64 << (precision - 1) } else { 0 };
    let top = (1i64 << precision) - 1;
    put_samples(
        spec,
        samples
            .iter()
            .map(|&s| (s.round() as i64).clamp(0, top) - shift),
        out,
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(bits: u16) -> FrameSpec {
        FrameSpec {
            rows: 2,
            cols: 3,
            bits_allocated: bits,
        }
    }

    fn rle_frame(segments: &[&[u8]]) -> Vec<u8> {
        let mut d = vec![0u8; 64];
        d[..4].copy_from_slice(&(segments.len() as u32).to_le_bytes());
        let mut at = 64u32;
        for (i, s) in segments.iter().enumerate() {
            d[4 + 4 * i..8 + 4 * i].copy_from_slice(&at.to_le_bytes());
            at += s.len() as u32;
        }
        for s in segments {
            d.extend_from_slice(s);
        }
        d
    }

    #[test]
    fn rle_literal_and_repeat_runs_in_msb_first_planes() {
        // High bytes: a repeat of 0x01 ×3, then a literal 02 03 04; low bytes: literal 0..5.
        let d = rle_frame(&[
            &[0xfe, 0x01, 0x02, 0x02, 0x03, 0x04],
            &[0x05, 0, 1, 2, 3, 4, 5],
        ]);
        let mut out = Vec::new();
        decode(Codec::Rle, &d, &spec(16), &mut out).unwrap();
        let words: Vec<u16> = out
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect();
        assert_eq!(words, [0x0100, 0x0101, 0x0102, 0x0203, 0x0304, 0x0405]);
    }

    #[test]
    fn rle_errors_instead_of_partial_frames() {
        let mut out = Vec::new();
        // A segment one sample short.
        let d = rle_frame(&[&[0x04, 0, 1, 2, 3, 4]]);
        let e = decode(Codec::Rle, &d, &spec(8), &mut out).unwrap_err();
        assert!(e.contains("ends after 5 of 6"), "{e}");
        // A literal run past the segment's end.
        let d = rle_frame(&[&[0x7f, 0, 1]]);
        assert!(decode(Codec::Rle, &d, &spec(8), &mut out).is_err());
        // Wrong segment count, offsets past the end, a short header.
        let d = rle_frame(&[&[0x05, 0, 1, 2, 3, 4, 5]]);
        assert!(decode(Codec::Rle, &d, &spec(16), &mut out).is_err());
        let mut d = rle_frame(&[&[0x05, 0, 1, 2, 3, 4, 5]]);
        d[4] = 0xff;
        assert!(decode(Codec::Rle, &d, &spec(8), &mut out).is_err());
        assert!(decode(Codec::Rle, &d[..10], &spec(8), &mut out).is_err());
    }

    #[test]
    fn garbage_is_an_error_for_every_codec() {
        let junk: Vec<u8> = (0..4096u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect();
        let mut out = Vec::new();
        for codec in [Codec::Jpeg, Codec::JpegLs, Codec::Jpeg2000] {
            for cut in [0, 3, 100, 4096] {
                assert!(
                    decode(codec, &junk[..cut], &spec(16), &mut out).is_err(),
                    "{codec:?} {cut}"
                );
            }
        }
    }
}
