//! What an image file's bytes say before any decoding: its format and
//! size from the header (PNG IHDR, JPEG SOF, TIFF's first directory), and
//! whether a PNG or JPEG is whole.
//!
//! Why here and not in OpenCV: OpenCV decodes an image before refusing it
//! for its size (a 30 000 x 30 000 PNG costs seconds and gigabytes), and
//! libpng and libjpeg report a truncated or corrupt file on standard error
//! from C (`libpng error: ...`, `Premature end of JPEG file`), where no
//! caller can catch it. Checking the structure first turns both into one
//! error naming the file.

use std::borrow::Cow;

/// The most pixels (width x height) an image may have: larger ones are
/// refused from their header, before decoding. 2^28 (268 megapixels,
/// 16384 x 16384) is far above any camera itertag is meant for, and a
/// quarter of OpenCV's own limit (2^30), which it checks only after reading
/// the file.
pub(crate) const MAX_IMAGE_PIXELS: u64 = 1 << 28;

/// The formats whose headers are read here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Format {
    Png,
    Jpeg,
    Tiff,
}

impl Format {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Format::Png => "PNG",
            Format::Jpeg => "JPEG",
            Format::Tiff => "TIFF",
        }
    }
}

/// A checked image file: its format, its size (when the header gives one)
/// and the bytes to hand to the decoder (a PNG without the ancillary
/// chunks that only make libpng print warnings).
#[derive(Debug)]
pub(crate) struct Checked<'a> {
    pub format: Option<Format>,
    pub size: Option<(u64, u64)>,
    pub bytes: Cow<'a, [u8]>,
}

/// Reads the header of `bytes`: `Err(reason)` when it is a PNG or JPEG that
/// is cut short or corrupt, or a TIFF whose first directory is missing;
/// an unknown format passes with no size (the decoder decides).
pub(crate) fn check(bytes: &[u8]) -> Result<Checked<'_>, String> {
    let format = sniff(bytes);
    if format == Some(Format::Png) {
        let (size, bytes) =
            check_png(bytes).map_err(|e| format!("truncated or corrupt PNG: {e}"))?;
        return Ok(Checked {
            format: Some(Format::Png),
            size: Some(size),
            bytes,
        });
    }
    if format == Some(Format::Jpeg) {
        let size = jpeg_size(bytes).map_err(|e| format!("truncated or corrupt JPEG: {e}"))?;
        return Ok(Checked {
            format: Some(Format::Jpeg),
            size,
            bytes: Cow::Borrowed(bytes),
        });
    }
    if format == Some(Format::Tiff) {
        let size = tiff_size(bytes).map_err(|e| format!("truncated or corrupt TIFF: {e}"))?;
        return Ok(Checked {
            format: Some(Format::Tiff),
            size,
            bytes: Cow::Borrowed(bytes),
        });
    }
    Ok(Checked {
        format: None,
        size: None,
        bytes: Cow::Borrowed(bytes),
    })
}

/// The image format the first bytes name, if one of those read here.
pub(crate) fn sniff(bytes: &[u8]) -> Option<Format> {
    if bytes.starts_with(PNG_SIGNATURE) {
        Some(Format::Png)
    } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Some(Format::Jpeg)
    } else if bytes.starts_with(b"II*\0") || bytes.starts_with(b"MM\0*") {
        Some(Format::Tiff)
    } else {
        None
    }
}

const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";

/// The ancillary PNG chunks kept for the decoder: transparency changes
/// the channels OpenCV returns. The others (colour profiles, gamma, text,
/// EXIF) change no pixel OpenCV reads with `IMREAD_UNCHANGED`, and some
/// make libpng print warnings (`iCCP: known incorrect sRGB profile`).
const PNG_KEPT_ANCILLARY: &[&[u8; 4]] = &[b"tRNS"];

fn be32(b: &[u8], at: usize) -> Option<u32> {
    let s = b.get(at..at.checked_add(4)?)?;
    Some(u32::from_be_bytes([s[0], s[1], s[2], s[3]]))
}

fn be16(b: &[u8], at: usize) -> Option<u16> {
    let s = b.get(at..at.checked_add(2)?)?;
    Some(u16::from_be_bytes([s[0], s[1]]))
}

/// A PNG's size (width, height) from its IHDR, and its bytes with only the
/// chunks the decoder needs.
type CheckedPng<'a> = ((u64, u64), Cow<'a, [u8]>);

/// Walks a PNG's chunks up to IEND, checking each length and CRC.
fn check_png(bytes: &[u8]) -> Result<CheckedPng<'_>, String> {
    let mut at = PNG_SIGNATURE.len();
    let mut size = None;
    let mut image_data = false;
    let mut kept: Vec<(usize, usize)> = Vec::new();
    let mut dropped = false;
    // A palette image (colour type 3) needs PLTE before IDAT.
    let mut palette_needed = false;
    loop {
        let (Some(length), Some(kind)) = (be32(bytes, at), bytes.get(at + 4..at + 8)) else {
            return Err(format!(
                "the file ends at byte {} without an IEND chunk",
                bytes.len()
            ));
        };
        let name = String::from_utf8_lossy(kind).into_owned();
        if !kind.iter().all(u8::is_ascii_alphabetic) {
            return Err(format!("no chunk name at byte {at} (bytes {kind:02x?})"));
        }
        if length > 0x7FFF_FFFF {
            return Err(format!(
                "chunk {name} at byte {at} has an impossible length ({length})"
            ));
        }
        let end = at + 12 + length as usize;
        if end > bytes.len() {
            return Err(format!(
                "chunk {name} at byte {at} needs {} bytes, the file ends {} bytes early",
                12 + length as usize,
                end - bytes.len()
            ));
        }
        let stored = be32(bytes, end - 4).unwrap_or(0);
        let critical = kind[0].is_ascii_uppercase();
        if crc32(&bytes[at + 4..end - 4]) != stored {
            if critical || size.is_none() {
                return Err(format!("chunk {name} at byte {at} fails its CRC check"));
            }
            // libpng drops an ancillary chunk with a bad CRC (with a
            // warning): drop it here, silently.
            dropped = true;
            at = end;
            continue;
        }
        if size.is_none() {
            if kind != b"IHDR" || length != 13 {
                return Err(format!(
                    "the first chunk is {name} of {length} bytes, not IHDR of 13"
                ));
            }
            let (image_size, palette) = png_ihdr(&bytes[at + 8..at + 21])?;
            palette_needed = palette;
            size = Some(image_size);
        }
        if kind == b"IDAT" && palette_needed {
            return Err(format!(
                "a palette image without a PLTE chunk before its data (IDAT at byte {at})"
            ));
        }
        palette_needed &= kind != b"PLTE";
        image_data |= kind == b"IDAT";
        if critical || PNG_KEPT_ANCILLARY.iter().any(|k| *k == kind) {
            kept.push((at, end));
        } else {
            dropped = true;
        }
        if kind == b"IEND" {
            break;
        }
        at = end;
    }
    if !image_data {
        return Err("no image data (IDAT chunk)".into());
    }
    let size = size.unwrap_or((0, 0));
    if !dropped {
        return Ok((size, Cow::Borrowed(bytes)));
    }
    let mut out = Vec::with_capacity(bytes.len());
    out.extend_from_slice(PNG_SIGNATURE);
    for (start, end) in kept {
        out.extend_from_slice(&bytes[start..end]);
    }
    Ok((size, Cow::Owned(out)))
}

/// The 13 bytes of a PNG's IHDR chunk: the image size, and whether it is
/// a palette image (colour type 3, which needs PLTE before IDAT); an error
/// names an impossible size or layout.
fn png_ihdr(ihdr: &[u8]) -> Result<((u64, u64), bool), String> {
    let (w, h) = (be32(ihdr, 0).unwrap_or(0), be32(ihdr, 4).unwrap_or(0));
    if w == 0 || h == 0 || w > 0x7FFF_FFFF || h > 0x7FFF_FFFF {
        return Err(format!("IHDR gives an impossible size of {w}x{h}"));
    }
    let fields = &ihdr[8..13];
    let (depth, colour) = (fields[0], fields[1]);
    let depths: &[u8] = match colour {
        0 => &[1, 2, 4, 8, 16],
        3 => &[1, 2, 4, 8],
        2 | 4 | 6 => &[8, 16],
        _ => &[],
    };
    if !depths.contains(&depth) || fields[2] != 0 || fields[3] != 0 || fields[4] > 1 {
        return Err(format!(
            "IHDR gives no valid PNG layout (bit depth {depth}, colour type {colour}, compression {}, filter {}, interlace {})",
            fields[2], fields[3], fields[4]
        ));
    }
    Ok(((u64::from(w), u64::from(h)), colour == 3))
}

/// CRC-32 (ISO 3309, as PNG uses it), one table lookup per byte.
fn crc32(bytes: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut table = [0u32; 256];
        let mut n = 0;
        while n < 256 {
            let mut c = n as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
                k += 1;
            }
            table[n] = c;
            n += 1;
        }
        table
    };
    let mut c = !0u32;
    for &b in bytes {
        c = TABLE[((c ^ u32::from(b)) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

/// A JPEG's size from its frame header (SOF), checking that the segments
/// before the scan fit in the file and that an end-of-image marker follows
/// the scan (libjpeg pads a cut file with grey and says so on stderr).
/// `None` when the frame header gives the height later (DNL, height 0).
fn jpeg_size(bytes: &[u8]) -> Result<Option<(u64, u64)>, String> {
    let mut at = 2;
    let mut size = None;
    loop {
        // Markers may be preceded by fill bytes 0xFF.
        while bytes.get(at) == Some(&0xFF) && bytes.get(at + 1) == Some(&0xFF) {
            at += 1;
        }
        let (Some(&0xFF), Some(&marker)) = (bytes.get(at), bytes.get(at + 1)) else {
            return Err(match bytes.get(at) {
                None => format!(
                    "the file ends at byte {} before the image data",
                    bytes.len()
                ),
                Some(_) => format!("no segment marker at byte {at}"),
            });
        };
        // Markers without a length: TEM, RST0-7.
        if marker == 0x01 || (0xD0..=0xD7).contains(&marker) {
            at += 2;
            continue;
        }
        if marker == 0xD9 {
            return Err(format!("it ends (EOI at byte {at}) before any image data"));
        }
        let Some(length) = be16(bytes, at + 2).map(usize::from) else {
            return Err(format!(
                "the file ends at byte {} inside a segment header",
                bytes.len()
            ));
        };
        if length < 2 || at + 2 + length > bytes.len() {
            return Err(format!(
                "the segment at byte {at} needs {length} bytes, the file has {}",
                bytes.len().saturating_sub(at + 2)
            ));
        }
        let is_sof = matches!(marker, 0xC0..=0xCF) && !matches!(marker, 0xC4 | 0xC8 | 0xCC);
        if is_sof {
            let (h, w) = (
                be16(bytes, at + 5).unwrap_or(0),
                be16(bytes, at + 7).unwrap_or(0),
            );
            if w == 0 {
                return Err(format!("its frame header gives a width of 0 at byte {at}"));
            }
            size = (h > 0).then_some((u64::from(w), u64::from(h)));
        }
        if marker == 0xDA {
            // Inside the entropy-coded data a 0xFF byte is followed by 0x00
            // or a restart marker, so FF D9 is the end-of-image marker.
            let scan = at + 2 + length;
            if !bytes[scan..].windows(2).any(|w| w == [0xFF, 0xD9]) {
                return Err(format!(
                    "no end-of-image marker after the image data (the file ends at byte {})",
                    bytes.len()
                ));
            }
            return Ok(size);
        }
        at += 2 + length;
    }
}

/// A TIFF's size from its first directory (tags ImageWidth and
/// ImageLength); `None` when they are missing (the decoder says why).
fn tiff_size(bytes: &[u8]) -> Result<Option<(u64, u64)>, String> {
    let little = bytes[0] == b'I';
    let u16_at = |at: usize| {
        let s = bytes.get(at..at + 2)?;
        Some(if little {
            u16::from_le_bytes([s[0], s[1]])
        } else {
            u16::from_be_bytes([s[0], s[1]])
        })
    };
    let u32_at = |at: usize| {
        let s = bytes.get(at..at + 4)?;
        Some(if little {
            u32::from_le_bytes([s[0], s[1], s[2], s[3]])
        } else {
            u32::from_be_bytes([s[0], s[1], s[2], s[3]])
        })
    };
    let ifd = u32_at(4).unwrap_or(0) as usize;
    let Some(count) = u16_at(ifd) else {
        return Err(format!(
            "its first directory (IFD) at byte {ifd} is past the end of the file ({} bytes)",
            bytes.len()
        ));
    };
    let (mut width, mut height) = (None, None);
    for k in 0..usize::from(count) {
        let entry = ifd + 2 + 12 * k;
        let (Some(tag), Some(kind)) = (u16_at(entry), u16_at(entry + 2)) else {
            return Err(format!(
                "its first directory (IFD) at byte {ifd} is cut short by the end of the file"
            ));
        };
        let value = match kind {
            3 => u16_at(entry + 8).map(u64::from),
            4 => u32_at(entry + 8).map(u64::from),
            _ => None,
        };
        match tag {
            256 => width = value,
            257 => height = value,
            _ => {}
        }
    }
    Ok(width.zip(height))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn an_ihdr_gives_the_size_and_palette_or_names_what_is_impossible() {
        let ihdr = |w: u32, h: u32, layout: [u8; 5]| {
            let mut b = w.to_be_bytes().to_vec();
            b.extend_from_slice(&h.to_be_bytes());
            b.extend_from_slice(&layout);
            b
        };
        assert_eq!(
            png_ihdr(&ihdr(640, 480, [8, 0, 0, 0, 0])),
            Ok(((640, 480), false))
        );
        assert_eq!(png_ihdr(&ihdr(3, 2, [4, 3, 0, 0, 1])), Ok(((3, 2), true)));
        let err = png_ihdr(&ihdr(0, 480, [8, 0, 0, 0, 0])).unwrap_err();
        assert!(err.contains("impossible size of 0x480"), "{err}");
        for layout in [
            [16, 3, 0, 0, 0],
            [8, 5, 0, 0, 0],
            [8, 0, 1, 0, 0],
            [8, 0, 0, 0, 2],
        ] {
            let err = png_ihdr(&ihdr(4, 4, layout)).unwrap_err();
            assert!(err.contains("no valid PNG layout"), "{layout:?}: {err}");
        }
    }

    /// One PNG chunk with its length and CRC.
    pub(crate) fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
        let mut out = (data.len() as u32).to_be_bytes().to_vec();
        out.extend_from_slice(kind);
        out.extend_from_slice(data);
        let mut crc_input = kind.to_vec();
        crc_input.extend_from_slice(data);
        out.extend_from_slice(&crc32(&crc_input).to_be_bytes());
        out
    }

    /// A PNG whose IHDR says `width x height` (8-bit greyscale) and whose
    /// IDAT holds `idat` (not necessarily the pixels).
    pub(crate) fn png(width: u32, height: u32, idat: &[u8]) -> Vec<u8> {
        let mut ihdr = width.to_be_bytes().to_vec();
        ihdr.extend_from_slice(&height.to_be_bytes());
        ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
        let mut out = PNG_SIGNATURE.to_vec();
        out.extend(chunk(b"IHDR", &ihdr));
        out.extend(chunk(b"IDAT", idat));
        out.extend(chunk(b"IEND", b""));
        out
    }

    #[test]
    fn crc_is_png_s() {
        // The IEND chunk's CRC, as in every PNG file.
        assert_eq!(crc32(b"IEND"), 0xAE42_6082);
    }

    #[test]
    fn a_png_header_gives_its_size_without_decoding() {
        let bytes = png(30_000, 30_000, &[0x78, 0x9C, 0x03, 0x00]);
        let c = check(&bytes).expect("valid structure");
        assert_eq!(c.format, Some(Format::Png));
        assert_eq!(c.size, Some((30_000, 30_000)));
        assert!(matches!(c.bytes, Cow::Borrowed(_)));
    }

    #[test]
    fn a_cut_or_damaged_png_is_named_so() {
        let bytes = png(4, 4, &[0u8; 40]);
        let cut = check(&bytes[..bytes.len() - 20]).expect_err("cut");
        assert!(cut.contains("chunk IDAT") && cut.contains("early"), "{cut}");
        let no_end = check(&bytes[..bytes.len() - 12]).expect_err("no IEND");
        assert!(no_end.contains("without an IEND chunk"), "{no_end}");
        let mut flipped = bytes.clone();
        flipped[50] ^= 0x10;
        let e = check(&flipped).expect_err("bad CRC");
        assert!(e.contains("IDAT") && e.contains("CRC"), "{e}");
        assert!(check(&bytes[..20]).is_err());
        let mut depth = bytes.clone();
        depth[24] = 7;
        // The CRC is that of the IHDR as it was: recompute it.
        let ihdr = chunk(b"IHDR", &depth[16..29]);
        depth.splice(8..33, ihdr);
        let e = check(&depth).expect_err("bit depth 7");
        assert!(e.contains("bit depth 7"), "{e}");
    }

    #[test]
    fn ancillary_png_chunks_are_left_out_for_the_decoder() {
        let mut bytes = png(1, 1, &[1, 2, 3]);
        let iend = bytes.len() - 12;
        let text = chunk(b"tEXt", b"Comment\0hello");
        let mut bad = chunk(b"iCCP", b"profile");
        let last = bad.len() - 1;
        bad[last] ^= 1;
        bytes.splice(iend..iend, text.into_iter().chain(bad));
        let c = check(&bytes).expect("ancillary chunks do not make it invalid");
        assert_eq!(c.bytes.as_ref(), png(1, 1, &[1, 2, 3]).as_slice());
    }

    #[test]
    fn jpeg_and_tiff_headers_give_their_size() {
        // SOI, APP0 (4 bytes of payload), SOF0 for 640x480, SOS, data, EOI.
        let mut jpeg = vec![0xFF, 0xD8, 0xFF, 0xE0, 0, 6, b'J', b'F', b'I', b'F'];
        jpeg.extend_from_slice(&[0xFF, 0xC0, 0, 11, 8, 0x01, 0xE0, 0x02, 0x80, 1, 1, 0x11, 0]);
        jpeg.extend_from_slice(&[0xFF, 0xDA, 0, 8, 1, 1, 0, 0, 0x3F, 0]);
        jpeg.extend_from_slice(&[0x12, 0xFF, 0x00, 0x34, 0xFF, 0xD9]);
        assert_eq!(jpeg_size(&jpeg), Ok(Some((640, 480))));
        let e = jpeg_size(&jpeg[..jpeg.len() - 2]).expect_err("cut");
        assert!(e.contains("end-of-image"), "{e}");
        assert!(jpeg_size(&jpeg[..14]).is_err());

        // Little-endian TIFF: one directory with width (SHORT) 300 and
        // height (LONG) 200.
        let mut tiff = b"II*\0".to_vec();
        tiff.extend_from_slice(&8u32.to_le_bytes());
        tiff.extend_from_slice(&2u16.to_le_bytes());
        for (tag, kind, value) in [(256u16, 3u16, 300u32), (257, 4, 200)] {
            tiff.extend_from_slice(&tag.to_le_bytes());
            tiff.extend_from_slice(&kind.to_le_bytes());
            tiff.extend_from_slice(&1u32.to_le_bytes());
            tiff.extend_from_slice(&value.to_le_bytes());
        }
        assert_eq!(tiff_size(&tiff), Ok(Some((300, 200))));
        assert!(tiff_size(&tiff[..12]).is_err());
    }
}
