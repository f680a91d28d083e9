//! DICOM transfer syntaxes: each UID's name and how brickcast reads its pixel data.

/// How the pixel data of a transfer syntax are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Encoding {
    /// Uncompressed samples in the data set's byte order.
    Native {
        /// Explicit VR Big Endian.
        big_endian: bool,
    },
    /// A deflated data set: dicom-rs inflates it, then the samples are native little endian.
    Deflated,
    /// Encapsulated pixel data: frames in fragments, compressed by `Codec`.
    Encapsulated(Codec),
}

/// The decoders brickcast has for encapsulated pixel data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Codec {
    /// RLE Lossless (PS3.5 Annex G), decoded here.
    Rle,
    /// JPEG baseline, extended and lossless (ISO 10918-1), by `jpeg-decoder`.
    Jpeg,
    /// JPEG-LS lossless and near-lossless (ISO 14495-1), by CharLS.
    JpegLs,
    /// JPEG 2000 (ISO 15444-1), by `hayro-jpeg2000`.
    Jpeg2000,
}

/// Every transfer syntax of PS3.6 with its name; `None` where brickcast cannot read the pixel data.
const SYNTAXES: &[(&str, &str, Option<Encoding>)] = &[
    (
        "1.2.840.10008.1.2",
        "Implicit VR Little Endian",
        Some(Encoding::Native { big_endian: false }),
    ),
    (
        "1.2.840.10008.1.2.1",
        "Explicit VR Little Endian",
        Some(Encoding::Native { big_endian: false }),
    ),
    (
        "1.2.840.10008.1.2.1.98",
        "Encapsulated Uncompressed Explicit VR Little Endian",
        None,
    ),
    (
        "1.2.840.10008.1.2.1.99",
        "Deflated Explicit VR Little Endian",
        Some(Encoding::Deflated),
    ),
    (
        "1.2.840.10008.1.2.2",
        "Explicit VR Big Endian",
        Some(Encoding::Native { big_endian: true }),
    ),
    (
        "1.2.840.10008.1.2.4.50",
        "JPEG Baseline (Process 1)",
        Some(Encoding::Encapsulated(Codec::Jpeg)),
    ),
    (
        "1.2.840.10008.1.2.4.51",
        "JPEG Extended (Process 2 & 4)",
        Some(Encoding::Encapsulated(Codec::Jpeg)),
    ),
    (
        "1.2.840.10008.1.2.4.57",
        "JPEG Lossless, Non-Hierarchical (Process 14)",
        Some(Encoding::Encapsulated(Codec::Jpeg)),
    ),
    (
        "1.2.840.10008.1.2.4.70",
        "JPEG Lossless, Non-Hierarchical, First-Order Prediction (Process 14 [Selection Value 1])",
        Some(Encoding::Encapsulated(Codec::Jpeg)),
    ),
    (
        "1.2.840.10008.1.2.4.80",
        "JPEG-LS Lossless Image Compression",
        Some(Encoding::Encapsulated(Codec::JpegLs)),
    ),
    (
        "1.2.840.10008.1.2.4.81",
        "JPEG-LS Lossy (Near-Lossless) Image Compression",
        Some(Encoding::Encapsulated(Codec::JpegLs)),
    ),
    (
        "1.2.840.10008.1.2.4.90",
        "JPEG 2000 Image Compression (Lossless Only)",
        Some(Encoding::Encapsulated(Codec::Jpeg2000)),
    ),
    (
        "1.2.840.10008.1.2.4.91",
        "JPEG 2000 Image Compression",
        Some(Encoding::Encapsulated(Codec::Jpeg2000)),
    ),
    (
        "1.2.840.10008.1.2.4.92",
        "JPEG 2000 Part 2 Multi-component Image Compression (Lossless Only)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.93",
        "JPEG 2000 Part 2 Multi-component Image Compression",
        None,
    ),
    ("1.2.840.10008.1.2.4.94", "JPIP Referenced", None),
    ("1.2.840.10008.1.2.4.95", "JPIP Referenced Deflate", None),
    (
        "1.2.840.10008.1.2.4.100",
        "MPEG2 Main Profile / Main Level (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.100.1",
        "Fragmentable MPEG2 Main Profile / Main Level (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.101",
        "MPEG2 Main Profile / High Level (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.101.1",
        "Fragmentable MPEG2 Main Profile / High Level (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.102",
        "MPEG-4 AVC/H.264 High Profile / Level 4.1 (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.102.1",
        "Fragmentable MPEG-4 AVC/H.264 High Profile / Level 4.1 (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.103",
        "MPEG-4 AVC/H.264 BD-compatible High Profile / Level 4.1 (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.103.1",
        "Fragmentable MPEG-4 AVC/H.264 BD-compatible High Profile / Level 4.1 (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.104",
        "MPEG-4 AVC/H.264 High Profile / Level 4.2 For 2D Video",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.104.1",
        "Fragmentable MPEG-4 AVC/H.264 High Profile / Level 4.2 For 2D Video",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.105",
        "MPEG-4 AVC/H.264 High Profile / Level 4.2 For 3D Video",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.105.1",
        "Fragmentable MPEG-4 AVC/H.264 High Profile / Level 4.2 For 3D Video",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.106",
        "MPEG-4 AVC/H.264 Stereo High Profile / Level 4.2 (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.106.1",
        "Fragmentable MPEG-4 AVC/H.264 Stereo High Profile / Level 4.2 (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.107",
        "HEVC/H.265 Main Profile / Level 5.1 (video)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.108",
        "HEVC/H.265 Main 10 Profile / Level 5.1 (video)",
        None,
    ),
    ("1.2.840.10008.1.2.4.110", "JPEG XL Lossless", None),
    (
        "1.2.840.10008.1.2.4.111",
        "JPEG XL JPEG Recompression",
        None,
    ),
    ("1.2.840.10008.1.2.4.112", "JPEG XL", None),
    (
        "1.2.840.10008.1.2.4.201",
        "High-Throughput JPEG 2000 Image Compression (Lossless Only)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.202",
        "High-Throughput JPEG 2000 with RPCL Options Image Compression (Lossless Only)",
        None,
    ),
    (
        "1.2.840.10008.1.2.4.203",
        "High-Throughput JPEG 2000 Image Compression",
        None,
    ),
    ("1.2.840.10008.1.2.4.204", "JPIP HTJ2K Referenced", None),
    (
        "1.2.840.10008.1.2.4.205",
        "JPIP HTJ2K Referenced Deflate",
        None,
    ),
    (
        "1.2.840.10008.1.2.5",
        "RLE Lossless",
        Some(Encoding::Encapsulated(Codec::Rle)),
    ),
    ("1.2.840.10008.1.2.6.1", "RFC 2557 MIME encapsulation", None),
    ("1.2.840.10008.1.2.6.2", "XML Encoding", None),
    (
        "1.2.840.10008.1.2.7.1",
        "SMPTE ST 2110-20 Uncompressed Progressive Active Video",
        None,
    ),
    (
        "1.2.840.10008.1.2.7.2",
        "SMPTE ST 2110-20 Uncompressed Interlaced Active Video",
        None,
    ),
    (
        "1.2.840.10008.1.2.7.3",
        "SMPTE ST 2110-30 PCM Digital Audio",
        None,
    ),
    (
        "1.2.840.10008.1.2.8.1",
        "Deflated Image Frame Compression",
        None,
    ),
];

/// A transfer syntax as `info` reports it.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct TransferSyntax {
    /// The UID, e.g. `1.2.840.10008.1.2.4.70`.
    pub uid: String,
    /// Its name in PS3.6, or `unknown transfer syntax` for a UID the standard does not list.
    pub name: String,
}

/// The name of `uid` and how to read it (`None`: not readable by brickcast).
pub(crate) fn lookup(uid: &str) -> (TransferSyntax, Option<Encoding>) {
    let found = SYNTAXES.iter().find(|(u, ..)| *u == uid);
    let name = found.map_or("unknown transfer syntax", |s| s.1);
    let encoding = found.and_then(|s| s.2);
    // JPEG-LS is a cargo feature: without it the syntax is known and refused.
    let encoding = match encoding {
        Some(Encoding::Encapsulated(Codec::JpegLs)) if !cfg!(feature = "jpeg-ls") => None,
        e => e,
    };
    (
        TransferSyntax {
            uid: uid.into(),
            name: name.into(),
        },
        encoding,
    )
}

/// Why a file of transfer syntax `ts` is refused (its UID and name, and what brickcast reads).
pub(crate) fn refusal(ts: &TransferSyntax) -> String {
    let hint = if ts.uid.starts_with("1.2.840.10008.1.2.4.8") && !cfg!(feature = "jpeg-ls") {
        " (this build of brickcast lacks the `jpeg-ls` feature)"
    } else {
        ""
    };
    format!(
        "transfer syntax {} ({}) is not supported{hint}; brickcast reads native, deflated, RLE, JPEG \
         baseline/extended/lossless, JPEG-LS and JPEG 2000 pixel data",
        ts.uid, ts.name
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_uid_is_listed_once_and_named() {
        for (i, (uid, name, _)) in SYNTAXES.iter().enumerate() {
            assert!(uid.starts_with("1.2.840.10008.1.2"), "{uid}");
            assert!(!name.is_empty());
            assert!(
                SYNTAXES[i + 1..].iter().all(|s| s.0 != *uid),
                "{uid} listed twice"
            );
        }
        let (ts, enc) = lookup("1.2.840.10008.1.2.4.110");
        assert_eq!(ts.name, "JPEG XL Lossless");
        assert!(enc.is_none());
        assert!(refusal(&ts).contains("1.2.840.10008.1.2.4.110 (JPEG XL Lossless)"));
        assert_eq!(lookup("1.2.3").0.name, "unknown transfer syntax");
    }
}
