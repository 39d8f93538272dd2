//! A minimal EXIF writer for synthetic photographs: a hand-built TIFF
//! structure (IFD0 + Exif sub-IFD) in an APP1 segment placed right after the
//! SOI marker of a JPEG, with the fields [`crate::camera::read_photo_info`]
//! and [`crate::camera::intrinsics_for_photo`] need.
//!
//! Layout (little-endian TIFF, offsets from the start of the TIFF header,
//! EXIF 2.32 §4.6):
//! - IFD0: Make, Model, Orientation = 1, ExifIFDPointer;
//! - Exif IFD: ExifVersion "0232", DateTimeOriginal, OffsetTimeOriginal
//!   (optional), FocalLength (RATIONAL, 1/100 mm), SubSecTimeOriginal
//!   (milliseconds, three digits), PixelXDimension, PixelYDimension.
//!
//! Entries are sorted by tag, values longer than four bytes live in a data
//! area after each IFD, and every offset is even, as TIFF 6.0 requires.

use chrono::{DateTime, Timelike, Utc};

use crate::{Error, Result};

/// What goes into the EXIF block of a synthetic photo.
#[derive(Clone, Debug, PartialEq)]
pub struct ExifFields {
    /// EXIF Make ("NIKON CORPORATION").
    pub make: String,
    /// EXIF Model ("NIKON D5"); must be in the sensor table for the
    /// intrinsics to be found.
    pub model: String,
    /// The camera clock's reading, UTC; written to the millisecond
    /// (DateTimeOriginal + three-digit SubSecTimeOriginal), rounded.
    pub time_utc: DateTime<Utc>,
    /// When `Some(s)`, the time is written as local time `s` seconds east of
    /// UTC with OffsetTimeOriginal "±HH:MM" (whole minutes, |s| < 24 h);
    /// when `None` no offset is written (the camera clock is UTC, the ISS
    /// convention).
    pub utc_offset_s: Option<i32>,
    /// EXIF FocalLength, millimetres (stored to 1/100 mm).
    pub focal_mm: f64,
    /// PixelXDimension / PixelYDimension.
    pub width_px: u32,
    pub height_px: u32,
}

/// `t` rounded to the nearest millisecond (what the EXIF block can hold).
pub fn round_to_ms(t: DateTime<Utc>) -> DateTime<Utc> {
    let ns = t.timestamp_subsec_nanos() as i64;
    let whole = t - chrono::Duration::nanoseconds(ns);
    whole + chrono::Duration::milliseconds((ns + 500_000) / 1_000_000)
}

const ASCII: u16 = 2;
const SHORT: u16 = 3;
const LONG: u16 = 4;
const RATIONAL: u16 = 5;
const UNDEFINED: u16 = 7;

/// One IFD entry before layout: tag, TIFF type, count and value bytes.
struct Entry {
    tag: u16,
    kind: u16,
    count: u32,
    bytes: Vec<u8>,
}

fn ascii(tag: u16, s: &str) -> Entry {
    let mut bytes = s.as_bytes().to_vec();
    bytes.push(0);
    Entry {
        tag,
        kind: ASCII,
        count: bytes.len() as u32,
        bytes,
    }
}

fn long(tag: u16, v: u32) -> Entry {
    Entry {
        tag,
        kind: LONG,
        count: 1,
        bytes: v.to_le_bytes().to_vec(),
    }
}

/// The bytes of one IFD placed at `ifd_offset` (from the TIFF header), with
/// its data area right after it; the next-IFD link is 0.
fn ifd_bytes(mut entries: Vec<Entry>, ifd_offset: u32) -> Vec<u8> {
    entries.sort_by_key(|e| e.tag);
    let table_len = 2 + 12 * entries.len() + 4;
    let mut out = Vec::with_capacity(table_len + 64);
    let mut data: Vec<u8> = Vec::new();
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    for e in &entries {
        out.extend_from_slice(&e.tag.to_le_bytes());
        out.extend_from_slice(&e.kind.to_le_bytes());
        out.extend_from_slice(&e.count.to_le_bytes());
        if e.bytes.len() <= 4 {
            let mut v = [0u8; 4];
            v[..e.bytes.len()].copy_from_slice(&e.bytes);
            out.extend_from_slice(&v);
        } else {
            let at = ifd_offset + (table_len + data.len()) as u32;
            out.extend_from_slice(&at.to_le_bytes());
            data.extend_from_slice(&e.bytes);
            if data.len() % 2 == 1 {
                data.push(0); // keep the next offset even
            }
        }
    }
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&data);
    out
}

/// "±HH:MM" for an offset in seconds east of UTC.
fn offset_string(s: i32) -> Result<String> {
    if s % 60 != 0 || s.abs() >= 24 * 3600 {
        return Err(Error::param(
            "EXIF UTC offset",
            format!("{s} s is not a whole number of minutes within ±24 h"),
        ));
    }
    let sign = if s < 0 { '-' } else { '+' };
    let m = s.abs() / 60;
    Ok(format!("{sign}{:02}:{:02}", m / 60, m % 60))
}

/// The TIFF structure (header, IFD0, Exif IFD) of `f`.
pub fn tiff_bytes(f: &ExifFields) -> Result<Vec<u8>> {
    if !(f.focal_mm.is_finite() && f.focal_mm > 0.0 && f.focal_mm < 40_000_000.0) {
        return Err(Error::param(
            "EXIF FocalLength",
            format!("{} mm is not a positive focal length", f.focal_mm),
        ));
    }
    let offset = f.utc_offset_s.map(offset_string).transpose()?;
    let local =
        round_to_ms(f.time_utc) + chrono::Duration::seconds(f.utc_offset_s.unwrap_or(0) as i64);
    let dto = local.format("%Y:%m:%d %H:%M:%S").to_string();
    let subsec = format!("{:03}", local.nanosecond() / 1_000_000);

    let focal_num = (f.focal_mm * 100.0).round() as u32;
    let mut focal = focal_num.to_le_bytes().to_vec();
    focal.extend_from_slice(&100u32.to_le_bytes());
    let mut exif = vec![
        Entry {
            tag: 0x9000,
            kind: UNDEFINED,
            count: 4,
            bytes: b"0232".to_vec(),
        },
        ascii(0x9003, &dto),
        Entry {
            tag: 0x920A,
            kind: RATIONAL,
            count: 1,
            bytes: focal,
        },
        ascii(0x9291, &subsec),
        long(0xA002, f.width_px),
        long(0xA003, f.height_px),
    ];
    if let Some(o) = &offset {
        exif.push(ascii(0x9011, o));
    }

    let ifd0 = |exif_ptr: u32| {
        ifd_bytes(
            vec![
                ascii(0x010F, &f.make),
                ascii(0x0110, &f.model),
                Entry {
                    tag: 0x0112,
                    kind: SHORT,
                    count: 1,
                    bytes: 1u16.to_le_bytes().to_vec(),
                },
                long(0x8769, exif_ptr),
            ],
            8,
        )
    };
    // The length of IFD0 does not depend on the pointer's value.
    let exif_at = 8 + ifd0(0).len() as u32;
    let mut out = b"II\x2A\x00".to_vec();
    out.extend_from_slice(&8u32.to_le_bytes());
    out.extend_from_slice(&ifd0(exif_at));
    out.extend_from_slice(&ifd_bytes(exif, exif_at));
    Ok(out)
}

/// The complete APP1 segment (marker FFE1, length, "Exif\0\0", TIFF).
pub fn exif_app1(f: &ExifFields) -> Result<Vec<u8>> {
    let tiff = tiff_bytes(f)?;
    let len = tiff.len() + 8; // length field + "Exif\0\0" + TIFF
    if len > u16::MAX as usize {
        return Err(Error::param(
            "EXIF block",
            format!("{len} bytes do not fit in one APP1 segment"),
        ));
    }
    let mut out = vec![0xFF, 0xE1];
    out.extend_from_slice(&(len as u16).to_be_bytes());
    out.extend_from_slice(b"Exif\0\0");
    out.extend_from_slice(&tiff);
    Ok(out)
}

/// `jpeg` with `app1` inserted right after its SOI marker.
pub fn insert_after_soi(jpeg: &[u8], app1: &[u8]) -> Result<Vec<u8>> {
    if jpeg.len() < 4 || jpeg[0] != 0xFF || jpeg[1] != 0xD8 {
        return Err(Error::param(
            "JPEG",
            "the encoded image does not start with an SOI marker",
        ));
    }
    let mut out = Vec::with_capacity(jpeg.len() + app1.len());
    out.extend_from_slice(&jpeg[..2]);
    out.extend_from_slice(app1);
    out.extend_from_slice(&jpeg[2..]);
    Ok(out)
}

/// Encode `img` as a baseline JPEG of `quality` (1–100) with the EXIF block
/// of `fields`. The EXIF pixel dimensions are taken from `fields`; callers
/// normally give the image's own size.
pub fn encode_jpeg_with_exif(
    img: &image::RgbImage,
    quality: u8,
    fields: &ExifFields,
) -> Result<Vec<u8>> {
    if !(1..=100).contains(&quality) {
        return Err(Error::param(
            "JPEG quality",
            format!("{quality} is not in 1–100"),
        ));
    }
    let mut jpg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpg, quality)
        .encode_image(img)
        .map_err(|e| Error::param("JPEG", format!("encoding failed: {e}")))?;
    insert_after_soi(&jpg, &exif_app1(fields)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{intrinsics_for_photo, read_photo_info, verify_jpeg};
    use chrono::TimeZone;

    fn fields(t: DateTime<Utc>, offset: Option<i32>) -> ExifFields {
        ExifFields {
            make: "NIKON CORPORATION".into(),
            model: "NIKON D5".into(),
            time_utc: t,
            utc_offset_s: offset,
            focal_mm: 27.5,
            width_px: 96,
            height_px: 64,
        }
    }

    fn image() -> image::RgbImage {
        image::RgbImage::from_fn(96, 64, |x, y| {
            image::Rgb([(x * 2) as u8, (y * 3) as u8, 17])
        })
    }

    #[test]
    fn round_trip_through_the_photo_reader() {
        let dir = tempfile::tempdir().unwrap();
        // 0.0375 s: 37.5 ms rounds to 38 ms.
        let t = Utc.with_ymd_and_hms(2017, 9, 10, 1, 14, 26).unwrap()
            + chrono::Duration::microseconds(37_500);
        for offset in [None, Some(2 * 3600), Some(-(5 * 3600 + 30 * 60))] {
            let bytes = encode_jpeg_with_exif(&image(), 90, &fields(t, offset)).unwrap();
            let path = dir.path().join("ISS999-E-000001.JPG");
            std::fs::write(&path, &bytes).unwrap();
            verify_jpeg(&bytes, &path).unwrap();
            let info = read_photo_info(&path).unwrap();
            let want = Utc.with_ymd_and_hms(2017, 9, 10, 1, 14, 26).unwrap()
                + chrono::Duration::milliseconds(38);
            assert_eq!(info.time_utc, want, "offset {offset:?}");
            assert!(info.subsec_present);
            assert_eq!(info.offset_present, offset.is_some());
            assert_eq!((info.width_px, info.height_px), (96, 64));
            assert!((info.focal_mm - 27.5).abs() < 1e-12);
            assert_eq!(info.make.as_deref(), Some("NIKON CORPORATION"));
            assert_eq!(info.model.as_deref(), Some("NIKON D5"));
            let k = intrinsics_for_photo(&info, None).unwrap();
            assert!((k.sensor_width_m - 0.0359).abs() < 1e-12);
            assert!((k.sensor_height_m - 0.0239).abs() < 1e-12);
            assert!((k.focal_m - 0.0275).abs() < 1e-12);
        }
    }

    #[test]
    fn offsets_are_even_and_bad_inputs_are_refused() {
        let t = Utc.with_ymd_and_hms(2022, 9, 17, 9, 44, 49).unwrap();
        let tiff = tiff_bytes(&fields(t, Some(3600))).unwrap();
        // Every out-of-line offset (entries with > 4 value bytes) is even and
        // inside the block.
        let rd16 = |o: usize| u16::from_le_bytes([tiff[o], tiff[o + 1]]) as usize;
        let rd32 = |o: usize| u32::from_le_bytes(tiff[o..o + 4].try_into().unwrap()) as usize;
        let size = |kind: usize| match kind {
            2 | 7 => 1,
            3 => 2,
            4 => 4,
            5 => 8,
            _ => panic!("type {kind}"),
        };
        let mut ifds = vec![rd32(4)];
        let mut seen = 0;
        while let Some(at) = ifds.pop() {
            seen += 1;
            for k in 0..rd16(at) {
                let e = at + 2 + 12 * k;
                let (tag, kind, count) = (rd16(e), rd16(e + 2), rd32(e + 4));
                if tag == 0x8769 {
                    ifds.push(rd32(e + 8));
                }
                if size(kind) * count > 4 {
                    let o = rd32(e + 8);
                    assert!(
                        o % 2 == 0 && o + size(kind) * count <= tiff.len(),
                        "tag {tag:X}"
                    );
                }
            }
        }
        assert_eq!(seen, 2, "IFD0 and the Exif IFD");
        assert!(tiff_bytes(&fields(t, Some(61))).is_err());
        assert!(
            tiff_bytes(&ExifFields {
                focal_mm: 0.0,
                ..fields(t, None)
            })
            .is_err()
        );
        assert!(encode_jpeg_with_exif(&image(), 0, &fields(t, None)).is_err());
        assert!(insert_after_soi(b"not a jpeg", &[]).is_err());
    }
}
