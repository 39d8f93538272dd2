//! Photo metadata: pixel size from the JPEG itself, capture time and optics
//! from EXIF (paper §2.1–2.2.2).
//!
//! Conventions:
//! - `width_px` × `height_px` are the dimensions of the stored pixels (the
//!   JPEG frame header), never EXIF `ExifImageWidth/Length`, which the EOL
//!   archive rewrites when it exports its small copies.
//! - The capture time is `DateTimeOriginal` + `SubSecTimeOriginal` (a decimal
//!   fraction of a second with any number of digits: "05" = 0.05 s,
//!   "5" = 0.5 s). When `OffsetTimeOriginal` is present the EXIF time is
//!   local time at that offset ("+02:00" = two hours ahead of UTC, so UTC is
//!   the EXIF time minus two hours). When it is absent the camera clock is
//!   taken to be UTC, which is the convention on board the ISS (EOL).
//! - Focal length in millimetres as EXIF stores it; SI conversion happens in
//!   [`crate::camera::sensor::intrinsics_for_photo`].

use std::io::Cursor;
use std::path::{Path, PathBuf};

use ::exif::{Field, In, Tag, Value};
use chrono::{DateTime, NaiveDateTime, Utc};

use crate::{Error, Result};

/// What the pipeline needs to know about one photograph.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PhotoInfo {
    /// The file the information was read from.
    pub path: PathBuf,
    /// Width of the stored image in pixels (JPEG frame header).
    pub width_px: u32,
    /// Height of the stored image in pixels (JPEG frame header).
    pub height_px: u32,
    /// Capture time in UTC (see the module documentation for the rules).
    pub time_utc: DateTime<Utc>,
    /// Whether `SubSecTimeOriginal` contributed a fraction of a second.
    pub subsec_present: bool,
    /// Whether `OffsetTimeOriginal` was present (and applied).
    pub offset_present: bool,
    /// EXIF FocalLength, millimetres (> 0).
    pub focal_mm: f64,
    /// EXIF Make, trimmed; `None` when absent or empty.
    pub make: Option<String>,
    /// EXIF Model, trimmed ("NIKON D3S", "NIKON Z 9").
    pub model: Option<String>,
    /// EXIF LensModel, trimmed. Manual lenses without a CPU read
    /// "0.0 mm f/0.0"; the string is kept as the camera wrote it.
    pub lens: Option<String>,
    /// EXIF ExposureTime, seconds.
    pub exposure_s: Option<f64>,
    /// EXIF PhotographicSensitivity (ISO speed).
    pub iso: Option<u32>,
    /// EXIF FNumber (dimensionless).
    pub f_number: Option<f64>,
}

/// A clock correction added to every EXIF time of a pass (paper §2.1: the
/// same offset is applied to the start and the end of a sequence). The three
/// fields add up; any of them may be negative or fractional.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimeOffset {
    pub seconds: f64,
    pub minutes: f64,
    pub hours: f64,
}

impl TimeOffset {
    /// Largest accepted |offset|: a camera clock wrong by more than a year
    /// is a configuration mistake, not a correction.
    pub const MAX_ABS_S: f64 = 366.0 * 86_400.0;

    /// The offset in seconds.
    pub fn total_s(&self) -> f64 {
        self.seconds + 60.0 * self.minutes + 3600.0 * self.hours
    }

    /// Check that the offset is finite and at most [`TimeOffset::MAX_ABS_S`].
    /// Call this on user input; [`TimeOffset::total`] saturates instead of failing.
    pub fn validate(&self) -> Result<()> {
        let s = self.total_s();
        if !s.is_finite() || s.abs() > Self::MAX_ABS_S {
            return Err(Error::param(
                "time offset",
                format!(
                    "{} s (seconds {}, minutes {}, hours {}) is not finite or exceeds one year",
                    s, self.seconds, self.minutes, self.hours
                ),
            ));
        }
        Ok(())
    }

    /// The offset as a duration, rounded to the nanosecond (so sub-millisecond
    /// parts survive). A non-finite offset counts as zero and a huge one is
    /// clamped to ±[`TimeOffset::MAX_ABS_S`]; [`TimeOffset::validate`] rejects both.
    pub fn total(&self) -> chrono::Duration {
        let s = self.total_s();
        let s = if s.is_finite() {
            s.clamp(-Self::MAX_ABS_S, Self::MAX_ABS_S)
        } else {
            0.0
        };
        chrono::Duration::nanoseconds((s * 1e9).round() as i64)
    }

    /// `t` corrected by this offset.
    pub fn apply(&self, t: DateTime<Utc>) -> DateTime<Utc> {
        // Cannot overflow for |offset| ≤ one year and EXIF years 0…9999.
        t.checked_add_signed(self.total()).unwrap_or(t)
    }
}

/// Read the metadata of the JPEG photograph at `path`.
///
/// # Errors
/// [`Error::Io`] when the file cannot be read; [`Error::Decode`] naming the
/// file when it is not a JPEG, is truncated or corrupt ([`verify_jpeg`]), has
/// no EXIF block, or lacks a usable `DateTimeOriginal` or `FocalLength`
/// (the location names the EXIF field).
pub fn read_photo_info(path: &Path) -> Result<PhotoInfo> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    read_photo_info_from_bytes(&bytes, path)
}

/// [`read_photo_info`] on a file already in memory; `name` is used in the
/// result and in error messages.
pub fn read_photo_info_from_bytes(bytes: &[u8], name: &Path) -> Result<PhotoInfo> {
    verify_jpeg(bytes, name)?;
    let (width_px, height_px) = jpeg_dimensions(bytes, name)?;

    let exif = ::exif::Reader::new()
        .continue_on_error(true)
        .read_from_container(&mut Cursor::new(bytes))
        // Non-fatal problems (a bad maker note, an odd thumbnail IFD) must not
        // cost us the fields we need; the fatal ones still fail below.
        .or_else(|e| e.distill_partial_result(|_| {}))
        .map_err(|e| match e {
            ::exif::Error::NotFound(_) => {
                Error::decode_at(name, "EXIF", "the JPEG has no EXIF (APP1 Exif) block")
            }
            other => Error::decode_at(name, "EXIF", format!("unreadable EXIF block: {other}")),
        })?;
    let field = |tag: Tag| exif.get_field(tag, In::PRIMARY);

    let dto = field(Tag::DateTimeOriginal)
        .ok_or_else(|| Error::decode_at(name, "EXIF DateTimeOriginal", "missing"))?;
    let naive = parse_exif_datetime(&ascii(dto).unwrap_or_default())
        .map_err(|m| Error::decode_at(name, "EXIF DateTimeOriginal", m))?;

    let subsec = match field(Tag::SubSecTimeOriginal).and_then(ascii) {
        Some(s) => {
            parse_subsec_ns(&s).map_err(|m| Error::decode_at(name, "EXIF SubSecTimeOriginal", m))?
        }
        None => None,
    };
    let offset_s = match field(Tag::OffsetTimeOriginal).and_then(ascii) {
        Some(s) => parse_utc_offset_s(&s)
            .map_err(|m| Error::decode_at(name, "EXIF OffsetTimeOriginal", m))?,
        None => None,
    };
    let time_utc = naive.and_utc() + chrono::Duration::nanoseconds(subsec.unwrap_or(0) as i64)
        - chrono::Duration::seconds(offset_s.unwrap_or(0));

    let focal = field(Tag::FocalLength)
        .ok_or_else(|| Error::decode_at(name, "EXIF FocalLength", "missing"))?;
    let focal_mm = rational(focal)
        .ok_or_else(|| Error::decode_at(name, "EXIF FocalLength", "not a rational number"))?;
    if !(focal_mm.is_finite() && focal_mm > 0.0) {
        return Err(Error::decode_at(
            name,
            "EXIF FocalLength",
            format!("{focal_mm} mm is not a positive focal length"),
        ));
    }

    Ok(PhotoInfo {
        path: name.to_path_buf(),
        width_px,
        height_px,
        time_utc,
        subsec_present: subsec.is_some(),
        offset_present: offset_s.is_some(),
        focal_mm,
        make: field(Tag::Make).and_then(ascii),
        model: field(Tag::Model).and_then(ascii),
        lens: field(Tag::LensModel).and_then(ascii),
        exposure_s: field(Tag::ExposureTime)
            .and_then(rational)
            .filter(|v| v.is_finite()),
        iso: field(Tag::PhotographicSensitivity).and_then(|f| f.value.get_uint(0)),
        f_number: field(Tag::FNumber)
            .and_then(rational)
            .filter(|v| v.is_finite()),
    })
}

/// Check that `bytes` is a complete, decodable baseline or progressive JPEG.
///
/// Two checks: a walk over the marker segments (SOI, a frame header, at least
/// one scan, and an EOI after the last scan's entropy-coded data, every
/// segment inside the buffer), which catches truncated downloads precisely —
/// the decoder alone does not, it fills missing data with grey; then a full
/// decode, which catches corrupt tables and unsupported codings. The decode
/// costs about as much as reading the photo for matching later.
///
/// `name` is only used in error messages.
pub fn verify_jpeg(bytes: &[u8], name: &Path) -> Result<()> {
    use image::ImageDecoder;
    check_jpeg_structure(bytes, name)?;
    let decoder = image::codecs::jpeg::JpegDecoder::new(Cursor::new(bytes))
        .map_err(|e| Error::decode(name, format!("JPEG header: {e}")))?;
    // `JpegDecoder` alone applies no limits: without this check a few
    // hundred bytes declaring 65535×65535 pixels allocate 12.9 GB (see
    // docs/fuzzing.md).
    check_decode_size(decoder.total_bytes(), name)?;
    image::DynamicImage::from_decoder(decoder)
        .map_err(|e| Error::decode(name, format!("JPEG data: {e}")))?;
    Ok(())
}

/// Most bytes a photo may decode to: 512 MiB, the `image` crate's default
/// limit, is 178 megapixels of 8-bit RGB (the largest ISS cameras give
/// 46 megapixels).
pub const MAX_PHOTO_DECODE_BYTES: u64 = 512 << 20;

/// The `image` limits for decoding a photo ([`MAX_PHOTO_DECODE_BYTES`]).
pub fn photo_decode_limits() -> image::Limits {
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(MAX_PHOTO_DECODE_BYTES);
    limits
}

/// `Error::Limits` when a decoded photo would need more than
/// [`MAX_PHOTO_DECODE_BYTES`] (`total_bytes` as the decoder declares it).
fn check_decode_size(total_bytes: u64, name: &Path) -> Result<()> {
    if total_bytes > MAX_PHOTO_DECODE_BYTES {
        return Err(Error::Limits {
            message: format!(
                "{}: the JPEG declares {total_bytes} bytes of pixels, over the limit of {MAX_PHOTO_DECODE_BYTES}",
                name.display()
            ),
        });
    }
    Ok(())
}

/// The marker walk of [`verify_jpeg`] alone (no decode): cheap, and enough
/// to reject a truncated file before a lenient decoder pads it with grey.
pub fn check_jpeg_structure(bytes: &[u8], name: &Path) -> Result<()> {
    check_jpeg_markers(bytes).map_err(|m| Error::decode(name, m))
}

/// `jpg` with the size in its frame header replaced by `w`×`h` (the
/// entropy-coded data left as is): a JPEG that declares more than it holds.
#[cfg(test)]
pub(crate) fn jpeg_with_declared_size(jpg: &[u8], w: u16, h: u16) -> Vec<u8> {
    let mut out = jpg.to_vec();
    // Walk the segments (an EXIF thumbnail inside APP1 has its own SOF).
    let mut sof = 2;
    while !(0xC0..=0xC2).contains(&out[sof + 1]) {
        sof += 2 + usize::from(u16::from_be_bytes([out[sof + 2], out[sof + 3]]));
    }
    // FF Cn, length (2), precision (1), height (2), width (2).
    out[sof + 5..sof + 7].copy_from_slice(&h.to_be_bytes());
    out[sof + 7..sof + 9].copy_from_slice(&w.to_be_bytes());
    out
}

/// The JPEG's stored pixel size from its frame header.
fn jpeg_dimensions(bytes: &[u8], name: &Path) -> Result<(u32, u32)> {
    let (w, h) = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Jpeg)
        .into_dimensions()
        .map_err(|e| Error::decode(name, format!("JPEG header: {e}")))?;
    if w == 0 || h == 0 {
        return Err(Error::decode(
            name,
            format!("JPEG frame header gives {w}×{h} pixels"),
        ));
    }
    Ok((w, h))
}

/// Walk the marker segments of a JPEG; `Err` says what is wrong and where.
fn check_jpeg_markers(b: &[u8]) -> std::result::Result<(), String> {
    if b.len() < 3 || b[0] != 0xFF || b[1] != 0xD8 || b[2] != 0xFF {
        let head: Vec<String> = b.iter().take(4).map(|x| format!("{x:02X}")).collect();
        return Err(format!(
            "not a JPEG file (starts with bytes [{}], a JPEG starts with FF D8 FF)",
            head.join(" ")
        ));
    }
    let mut pos = 2usize;
    let mut frame = false;
    let mut scans = 0usize;
    loop {
        // A marker is one or more 0xFF fill bytes followed by its code.
        if pos >= b.len() {
            return Err(truncated(b.len(), scans, "before the EOI marker"));
        }
        if b[pos] != 0xFF {
            return Err(format!(
                "corrupt JPEG: expected a marker at byte {pos}, found {:02X}",
                b[pos]
            ));
        }
        while pos < b.len() && b[pos] == 0xFF {
            pos += 1;
        }
        let Some(&code) = b.get(pos) else {
            return Err(truncated(b.len(), scans, "inside a marker"));
        };
        let marker_at = pos - 1;
        pos += 1;
        match code {
            0xD9 => {
                if !frame {
                    return Err("corrupt JPEG: EOI marker before any frame header (SOF)".into());
                }
                if scans == 0 {
                    return Err("corrupt JPEG: EOI marker before any scan (SOS)".into());
                }
                return Ok(());
            }
            // Stand-alone markers without a length field.
            0x01 | 0xD0..=0xD7 => continue,
            0xD8 => {
                return Err(format!(
                    "corrupt JPEG: second SOI marker at byte {marker_at}"
                ));
            }
            0x00 => {
                return Err(format!(
                    "corrupt JPEG: invalid marker FF00 at byte {marker_at}"
                ));
            }
            _ => {}
        }
        if pos + 2 > b.len() {
            return Err(truncated(
                b.len(),
                scans,
                &format!("in the length of marker FF{code:02X}"),
            ));
        }
        let len = u16::from_be_bytes([b[pos], b[pos + 1]]) as usize;
        if len < 2 {
            return Err(format!(
                "corrupt JPEG: marker FF{code:02X} at byte {marker_at} has length {len}"
            ));
        }
        if pos + len > b.len() {
            return Err(truncated(
                b.len(),
                scans,
                &format!(
                    "inside segment FF{code:02X} that starts at byte {marker_at} and needs {len} bytes"
                ),
            ));
        }
        // SOF0…SOF15 except DHT (C4), JPG (C8) and DAC (CC).
        if (0xC0..=0xCF).contains(&code) && !matches!(code, 0xC4 | 0xC8 | 0xCC) {
            frame = true;
        }
        pos += len;
        if code == 0xDA {
            if !frame {
                return Err(format!(
                    "corrupt JPEG: scan (SOS) at byte {marker_at} before any frame header"
                ));
            }
            scans += 1;
            // Entropy-coded data runs until a marker other than a stuffed
            // 0xFF00 or a restart marker.
            loop {
                match b[pos..].iter().position(|&x| x == 0xFF) {
                    None => return Err(truncated(b.len(), scans, "inside the entropy-coded data")),
                    Some(k) => pos += k,
                }
                match b.get(pos + 1) {
                    None => return Err(truncated(b.len(), scans, "inside the entropy-coded data")),
                    Some(0x00) | Some(0xD0..=0xD7) | Some(0xFF) => pos += 1,
                    Some(_) => break,
                }
            }
        }
    }
}

fn truncated(len: usize, scans: usize, where_: &str) -> String {
    format!(
        "truncated JPEG: the file ends at byte {len} {where_} (after {scans} scan(s); no EOI marker)"
    )
}

/// First ASCII string of a field, trimmed of spaces and NULs; `None` if empty.
fn ascii(f: &Field) -> Option<String> {
    match &f.value {
        Value::Ascii(v) => v
            .first()
            .map(|s| {
                String::from_utf8_lossy(s)
                    .trim_matches(|c: char| c == '\0' || c.is_whitespace())
                    .to_string()
            })
            .filter(|s| !s.is_empty()),
        _ => None,
    }
}

/// First value of a RATIONAL / SRATIONAL / integer field as f64.
fn rational(f: &Field) -> Option<f64> {
    match &f.value {
        Value::Rational(v) => v.first().map(|r| r.to_f64()),
        Value::SRational(v) => v.first().map(|r| r.to_f64()),
        Value::Float(v) => v.first().map(|&x| x as f64),
        Value::Double(v) => v.first().copied(),
        other => other.get_uint(0).map(|u| u as f64),
    }
}

/// "YYYY:MM:DD HH:MM:SS" (EXIF 2.3 §4.6.4) as a naive date-time.
fn parse_exif_datetime(s: &str) -> std::result::Result<NaiveDateTime, String> {
    NaiveDateTime::parse_from_str(s, "%Y:%m:%d %H:%M:%S")
        .map_err(|e| format!("\"{s}\" is not a valid \"YYYY:MM:DD HH:MM:SS\" time ({e})"))
}

/// A SubSecTime string as nanoseconds: the digits are a decimal fraction of
/// a second ("05" → 50 ms). Digits beyond the ninth are dropped.
/// `Ok(None)` for a blank field.
fn parse_subsec_ns(s: &str) -> std::result::Result<Option<u32>, String> {
    let s = s.trim();
    if s.is_empty() {
        return Ok(None);
    }
    if !s.bytes().all(|c| c.is_ascii_digit()) {
        return Err(format!("\"{s}\" is not a string of decimal digits"));
    }
    let mut ns = 0u32;
    for k in 0..9 {
        let d = s.as_bytes().get(k).map_or(0, |c| (c - b'0') as u32);
        ns = ns * 10 + d;
    }
    Ok(Some(ns))
}

/// An OffsetTime string ("+02:00", "-05:30") as seconds east of UTC.
/// `Ok(None)` for a blank or "unknown" ("   :  ") field.
fn parse_utc_offset_s(s: &str) -> std::result::Result<Option<i64>, String> {
    let t = s.trim();
    if t.is_empty() || t == ":" {
        return Ok(None);
    }
    let bad = || format!("\"{s}\" is not a \"±HH:MM\" offset from UTC");
    let b = t.as_bytes();
    if b.len() != 6 || b[3] != b':' {
        return Err(bad());
    }
    let sign = match b[0] {
        b'+' => 1,
        b'-' => -1,
        _ => return Err(bad()),
    };
    let num = |x: &[u8]| -> std::result::Result<i64, String> {
        if x.iter().all(|c| c.is_ascii_digit()) {
            Ok(x.iter().fold(0i64, |a, c| a * 10 + (c - b'0') as i64))
        } else {
            Err(bad())
        }
    };
    let (h, m) = (num(&b[1..3])?, num(&b[4..6])?);
    if h > 23 || m > 59 {
        return Err(format!("\"{s}\": hours must be 0–23 and minutes 0–59"));
    }
    Ok(Some(sign * (h * 3600 + m * 60)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{repo_data, shared_data};
    use chrono::TimeZone;

    /// A JPEG made from scratch: `w`×`h` grey pixels, optionally with an
    /// EXIF block holding `fields`.
    fn synthetic_jpeg(w: u32, h: u32, fields: &[Field]) -> Vec<u8> {
        let img =
            image::RgbImage::from_fn(w, h, |x, y| image::Rgb([(x * 7) as u8, (y * 5) as u8, 40]));
        let mut jpg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpg, 90)
            .encode_image(&img)
            .unwrap();
        if fields.is_empty() {
            return jpg;
        }
        let mut writer = ::exif::experimental::Writer::new();
        for f in fields {
            writer.push_field(f);
        }
        let mut tiff = Cursor::new(Vec::new());
        writer.write(&mut tiff, false).unwrap();
        let tiff = tiff.into_inner();
        // APP1 "Exif\0\0" + TIFF, right after SOI.
        let mut out = jpg[..2].to_vec();
        out.extend_from_slice(&[0xFF, 0xE1]);
        out.extend_from_slice(&((tiff.len() + 8) as u16).to_be_bytes());
        out.extend_from_slice(b"Exif\0\0");
        out.extend_from_slice(&tiff);
        out.extend_from_slice(&jpg[2..]);
        out
    }

    fn ascii_field(tag: Tag, s: &str) -> Field {
        Field {
            tag,
            ifd_num: In::PRIMARY,
            value: Value::Ascii(vec![s.as_bytes().to_vec()]),
        }
    }

    fn focal_field(num: u32, denom: u32) -> Field {
        Field {
            tag: Tag::FocalLength,
            ifd_num: In::PRIMARY,
            value: Value::Rational(vec![::exif::Rational { num, denom }]),
        }
    }

    fn name() -> PathBuf {
        PathBuf::from("synthetic.jpg")
    }

    #[test]
    fn offset_time_is_subtracted_to_get_utc() {
        let jpg = synthetic_jpeg(
            48,
            32,
            &[
                ascii_field(Tag::Model, "NIKON D5"),
                ascii_field(Tag::DateTimeOriginal, "2022:09:17 11:44:49"),
                ascii_field(Tag::SubSecTimeOriginal, "123456"),
                ascii_field(Tag::OffsetTimeOriginal, "+02:00"),
                focal_field(28, 1),
            ],
        );
        let info = read_photo_info_from_bytes(&jpg, &name()).unwrap();
        let expected = Utc.with_ymd_and_hms(2022, 9, 17, 9, 44, 49).unwrap()
            + chrono::Duration::microseconds(123_456);
        assert_eq!(info.time_utc, expected);
        assert!(info.subsec_present && info.offset_present);
        assert_eq!((info.width_px, info.height_px), (48, 32));
        assert_eq!(info.model.as_deref(), Some("NIKON D5"));
        assert_eq!(info.focal_mm, 28.0);
        assert_eq!(info.exposure_s, None);

        // A negative offset adds, with minutes.
        let jpg = synthetic_jpeg(
            16,
            16,
            &[
                ascii_field(Tag::DateTimeOriginal, "2022:12:31 22:10:00"),
                ascii_field(Tag::OffsetTimeOriginal, "-05:30"),
                focal_field(50, 1),
            ],
        );
        let info = read_photo_info_from_bytes(&jpg, &name()).unwrap();
        assert_eq!(
            info.time_utc,
            Utc.with_ymd_and_hms(2023, 1, 1, 3, 40, 0).unwrap()
        );
    }

    #[test]
    fn time_without_subseconds_or_offset_is_whole_utc_second() {
        let jpg = synthetic_jpeg(
            16,
            24,
            &[
                ascii_field(Tag::DateTimeOriginal, "2017:09:10 01:14:26"),
                focal_field(240, 10),
            ],
        );
        let info = read_photo_info_from_bytes(&jpg, &name()).unwrap();
        assert_eq!(
            info.time_utc,
            Utc.with_ymd_and_hms(2017, 9, 10, 1, 14, 26).unwrap()
        );
        assert!(!info.subsec_present && !info.offset_present);
        assert_eq!(info.focal_mm, 24.0);
        assert_eq!((info.width_px, info.height_px), (16, 24));
    }

    #[test]
    fn subsec_digits_are_a_decimal_fraction() {
        assert_eq!(parse_subsec_ns("05"), Ok(Some(50_000_000)));
        assert_eq!(parse_subsec_ns("5"), Ok(Some(500_000_000)));
        assert_eq!(parse_subsec_ns("99"), Ok(Some(990_000_000)));
        assert_eq!(parse_subsec_ns("1234567891"), Ok(Some(123_456_789)));
        assert_eq!(parse_subsec_ns("   "), Ok(None));
        assert!(parse_subsec_ns("0.5").is_err());
        assert_eq!(parse_utc_offset_s("+00:00"), Ok(Some(0)));
        assert_eq!(parse_utc_offset_s("-09:30"), Ok(Some(-34_200)));
        assert_eq!(parse_utc_offset_s("   :  "), Ok(None));
        assert!(parse_utc_offset_s("+2:00").is_err());
        assert!(parse_utc_offset_s("+24:00").is_err());
    }

    #[test]
    fn missing_or_bad_fields_name_the_field() {
        let no_dto = synthetic_jpeg(
            16,
            16,
            &[ascii_field(Tag::Model, "NIKON D4"), focal_field(24, 1)],
        );
        match read_photo_info_from_bytes(&no_dto, &name()) {
            Err(Error::Decode { path, location, .. }) => {
                assert_eq!(path, name());
                assert_eq!(location.as_deref(), Some("EXIF DateTimeOriginal"));
            }
            other => panic!("expected a DateTimeOriginal error, got {other:?}"),
        }
        let bad_dto = synthetic_jpeg(
            16,
            16,
            &[
                ascii_field(Tag::DateTimeOriginal, "2017:13:10 01:14:26"),
                focal_field(24, 1),
            ],
        );
        let e = read_photo_info_from_bytes(&bad_dto, &name()).unwrap_err();
        assert!(e.to_string().contains("EXIF DateTimeOriginal"), "{e}");
        let no_focal = synthetic_jpeg(
            16,
            16,
            &[ascii_field(Tag::DateTimeOriginal, "2017:09:10 01:14:26")],
        );
        let e = read_photo_info_from_bytes(&no_focal, &name()).unwrap_err();
        assert!(
            matches!(&e, Error::Decode { location: Some(l), .. } if l == "EXIF FocalLength"),
            "{e}"
        );
        let zero_focal = synthetic_jpeg(
            16,
            16,
            &[
                ascii_field(Tag::DateTimeOriginal, "2017:09:10 01:14:26"),
                focal_field(0, 1),
            ],
        );
        let e = read_photo_info_from_bytes(&zero_focal, &name()).unwrap_err();
        assert!(e.to_string().contains("FocalLength"), "{e}");
        let bad_offset = synthetic_jpeg(
            16,
            16,
            &[
                ascii_field(Tag::DateTimeOriginal, "2017:09:10 01:14:26"),
                ascii_field(Tag::OffsetTimeOriginal, "CEST"),
                focal_field(24, 1),
            ],
        );
        let e = read_photo_info_from_bytes(&bad_offset, &name()).unwrap_err();
        assert!(e.to_string().contains("EXIF OffsetTimeOriginal"), "{e}");
    }

    #[test]
    fn time_offset_total_and_apply() {
        let off = TimeOffset {
            seconds: 1.25,
            minutes: -2.0,
            hours: 0.5,
        };
        assert_eq!(
            off.total(),
            chrono::Duration::milliseconds(1_800_000 - 120_000 + 1_250)
        );
        // Sub-millisecond parts survive.
        let tiny = TimeOffset {
            seconds: 0.000_123_4,
            ..Default::default()
        };
        assert_eq!(tiny.total(), chrono::Duration::nanoseconds(123_400));
        let t = Utc.with_ymd_and_hms(2022, 9, 17, 9, 44, 49).unwrap();
        assert_eq!(off.apply(t), t + off.total());
        assert_eq!(TimeOffset::default().apply(t), t);
        assert!(off.validate().is_ok());
        assert!(
            TimeOffset {
                hours: f64::NAN,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
        assert!(
            TimeOffset {
                hours: 1e7,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
        // From a TOML-like config: missing fields default to zero.
        let parsed: TimeOffset = serde_json::from_str(r#"{"seconds": -3.5}"#).unwrap();
        assert_eq!(parsed.total(), chrono::Duration::milliseconds(-3500));
        assert!(serde_json::from_str::<TimeOffset>(r#"{"second": 1}"#).is_err());
    }

    /// One row of `iss/photos_exif.csv` (a table made with other tools).
    struct CsvRow {
        file: String,
        cols: std::collections::HashMap<String, String>,
    }

    fn read_csv(path: &Path) -> Vec<CsvRow> {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .unwrap()
            .split(',')
            .map(str::to_string)
            .collect();
        lines
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                let vals: Vec<&str> = l.split(',').collect();
                assert_eq!(vals.len(), header.len(), "unexpected quoting in {l}");
                let cols: std::collections::HashMap<String, String> = header
                    .iter()
                    .cloned()
                    .zip(vals.iter().map(|s| s.to_string()))
                    .collect();
                CsvRow {
                    file: cols["file"].clone(),
                    cols,
                }
            })
            .collect()
    }

    fn frac(s: &str) -> f64 {
        match s.split_once('/') {
            Some((a, b)) => a.parse::<f64>().unwrap() / b.parse::<f64>().unwrap(),
            None => s.parse().unwrap(),
        }
    }

    #[test]
    fn real_photos_agree_with_the_shared_exif_table() {
        let Some(csv) = shared_data("iss/photos_exif.csv") else {
            return;
        };
        let root = csv.parent().unwrap().parent().unwrap().to_path_buf();
        let rows = read_csv(&csv);
        assert!(rows.len() >= 59, "{} rows", rows.len());
        for row in &rows {
            let c = &row.cols;
            let path = root.join(&row.file);
            let info = read_photo_info(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(info.width_px.to_string(), c["width"], "{}", row.file);
            assert_eq!(info.height_px.to_string(), c["height"], "{}", row.file);
            assert_eq!(
                info.make.as_deref().unwrap_or(""),
                c["Make"],
                "{}",
                row.file
            );
            assert_eq!(
                info.model.as_deref().unwrap_or(""),
                c["Model"],
                "{}",
                row.file
            );
            assert_eq!(
                info.lens.as_deref().unwrap_or(""),
                c["LensModel"],
                "{}",
                row.file
            );
            let utc = NaiveDateTime::parse_from_str(&c["utc_from_exif"], "%Y-%m-%dT%H:%M:%S%.f")
                .unwrap()
                .and_utc();
            assert_eq!(info.time_utc, utc, "{}", row.file);
            assert_eq!(
                info.subsec_present,
                !c["SubSecTimeOriginal"].is_empty(),
                "{}",
                row.file
            );
            assert_eq!(
                info.offset_present,
                !c["OffsetTimeOriginal"].is_empty(),
                "{}",
                row.file
            );
            assert!(
                (info.focal_mm - frac(&c["FocalLength_mm"])).abs() < 1e-9,
                "{}",
                row.file
            );
            assert!(
                (info.f_number.unwrap() - frac(&c["FNumber"])).abs() < 1e-9,
                "{}",
                row.file
            );
            assert!(
                (info.exposure_s.unwrap() - frac(&c["ExposureTime_s"])).abs() < 1e-12,
                "{}",
                row.file
            );
            assert_eq!(info.iso.unwrap().to_string(), c["ISO"], "{}", row.file);
        }
    }

    #[test]
    fn named_real_photos() {
        // D5 frame of the reference timelapse (Mexico City), 1/100 s clock.
        if let Some(p) = shared_data("iss/eol_small_night_sprites_lightning/ISS067-E-364481.JPG") {
            let info = read_photo_info(&p).unwrap();
            assert_eq!((info.width_px, info.height_px), (640, 427));
            let t = Utc.with_ymd_and_hms(2022, 9, 17, 9, 44, 49).unwrap()
                + chrono::Duration::milliseconds(30);
            assert_eq!(info.time_utc, t);
            assert_eq!(info.model.as_deref(), Some("NIKON D5"));
            assert_eq!(info.focal_mm, 28.0);
            assert!(info.subsec_present && !info.offset_present);
        }
        // Z9 writes OffsetTimeOriginal = +00:00 and SubSec "49".
        if let Some(p) = shared_data("iss/eol_small_night_sprites_lightning/ISS071-E-170351.JPG") {
            let info = read_photo_info(&p).unwrap();
            assert!(info.offset_present && info.subsec_present);
            let t = Utc.with_ymd_and_hms(2024, 6, 3, 21, 34, 14).unwrap()
                + chrono::Duration::milliseconds(490);
            assert_eq!(info.time_utc, t);
            assert_eq!(info.model.as_deref(), Some("NIKON Z 9"));
            assert_eq!(info.lens.as_deref(), Some("NIKKOR Z 50mm f/1.2 S"));
            assert_eq!(info.f_number, Some(1.2));
        }
        // Full-resolution D3S frame: the image is 4256×2832 (not EXIF's say-so).
        if let Some(p) = shared_data("iss/eol_fullres_aurora_with_wcs/ISS030-E-102170_dc.jpg") {
            let info = read_photo_info(&p).unwrap();
            assert_eq!((info.width_px, info.height_px), (4256, 2832));
            let t = Utc.with_ymd_and_hms(2012, 1, 25, 9, 27, 8).unwrap()
                + chrono::Duration::milliseconds(60);
            assert_eq!(info.time_utc, t);
            assert_eq!(info.focal_mm, 50.0);
            assert_eq!(info.iso, Some(6400));
            assert_eq!(info.exposure_s, Some(0.5));
        }
    }

    #[test]
    fn repository_fixtures_read() {
        let info = read_photo_info(&repo_data("photos/ISS053-E-13244.JPG")).unwrap();
        assert_eq!(
            info.time_utc,
            Utc.with_ymd_and_hms(2017, 9, 10, 1, 14, 26).unwrap()
        );
        assert_eq!(info.model.as_deref(), Some("NIKON D4"));
        assert_eq!(
            (info.width_px, info.height_px, info.focal_mm),
            (640, 426, 24.0)
        );
        let info = read_photo_info(&repo_data("photos/ISS067-E-364481.JPG")).unwrap();
        assert_eq!(info.model.as_deref(), Some("NIKON D5"));
        assert_eq!(info.iso, Some(6400));
        assert_eq!(info.exposure_s, Some(0.25));
    }

    #[test]
    fn huge_declared_size_is_a_limits_error_not_an_allocation() {
        // A small, complete JPEG whose frame header claims 65000×65000 px:
        // the marker walk passes, and the decode would need 12.7 GB.
        let jpg = synthetic_jpeg(24, 16, &[]);
        let huge = jpeg_with_declared_size(&jpg, 65_000, 65_000);
        match verify_jpeg(&huge, &name()) {
            Err(e @ Error::Limits { .. }) => {
                let msg = e.to_string();
                assert!(
                    msg.contains("synthetic.jpg"),
                    "the message names the file: {msg}"
                );
            }
            other => panic!("expected Error::Limits, got {other:?}"),
        }
        assert!(matches!(
            read_photo_info_from_bytes(&huge, &name()),
            Err(Error::Limits { .. })
        ));
        // The limit is on memory: exactly the limit passes, one byte more not.
        assert!(check_decode_size(MAX_PHOTO_DECODE_BYTES, &name()).is_ok());
        assert!(matches!(
            check_decode_size(MAX_PHOTO_DECODE_BYTES + 1, &name()),
            Err(Error::Limits { .. })
        ));
    }

    #[test]
    fn truncated_jpeg_is_rejected_with_its_name() {
        let good = std::fs::read(repo_data("photos/ISS067-E-364481.JPG")).unwrap();
        assert!(verify_jpeg(&good, &name()).is_ok());
        let dir = tempfile::tempdir().unwrap();
        // Cut inside the entropy-coded data, and just before the EOI marker.
        for cut in [good.len() / 2, good.len() - 2, 300] {
            let p = dir.path().join(format!("cut_{cut}.JPG"));
            std::fs::write(&p, &good[..cut]).unwrap();
            match read_photo_info(&p) {
                Err(e @ Error::Decode { .. }) => {
                    let msg = e.to_string();
                    assert!(msg.contains(&format!("cut_{cut}.JPG")), "{msg}");
                    assert!(msg.contains("truncated"), "{msg}");
                }
                other => panic!("cut at {cut}: expected a truncation error, got {other:?}"),
            }
        }
    }

    #[test]
    fn jpeg_without_exif_is_rejected() {
        // Re-encode the pixels of a real photo: the new file has no EXIF.
        let img = image::open(repo_data("photos/ISS053-E-13244.JPG")).unwrap();
        let mut jpg = Vec::new();
        img.write_to(&mut Cursor::new(&mut jpg), image::ImageFormat::Jpeg)
            .unwrap();
        verify_jpeg(&jpg, &name()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("stripped.jpg");
        std::fs::write(&p, &jpg).unwrap();
        let e = read_photo_info(&p).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("stripped.jpg") && msg.contains("no EXIF"),
            "{msg}"
        );
    }

    #[test]
    fn non_jpeg_and_missing_files_are_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("frame.JPG");
        image::RgbImage::new(8, 8)
            .save_with_format(&png, image::ImageFormat::Png)
            .unwrap();
        let e = read_photo_info(&png).unwrap_err();
        assert!(matches!(e, Error::Decode { .. }), "{e:?}");
        assert!(
            e.to_string().contains("frame.JPG") && e.to_string().contains("not a JPEG"),
            "{e}"
        );
        let text = dir.path().join("notes.jpg");
        std::fs::write(&text, "hello").unwrap();
        assert!(
            read_photo_info(&text)
                .unwrap_err()
                .to_string()
                .contains("not a JPEG")
        );
        let empty = dir.path().join("empty.jpg");
        std::fs::write(&empty, b"").unwrap();
        assert!(matches!(read_photo_info(&empty), Err(Error::Decode { .. })));
        let missing = dir.path().join("missing.jpg");
        assert!(matches!(read_photo_info(&missing), Err(Error::Io { .. })));
    }

    #[test]
    fn marker_walk_rejects_broken_structure_without_panicking() {
        let good = std::fs::read(repo_data("photos/ISS053-E-13244.JPG")).unwrap();
        // Every prefix of the header region, and a segment length that points
        // past the end: errors, never panics.
        for cut in (0..600).chain([good.len() - 1]) {
            assert!(
                check_jpeg_markers(&good[..cut]).is_err(),
                "prefix {cut} accepted"
            );
        }
        let mut bad = good.clone();
        bad[4] = 0xFF;
        bad[5] = 0xFF; // APP length 65535
        assert!(check_jpeg_markers(&bad).is_err());
        assert!(check_jpeg_markers(&[0xFF, 0xD8, 0xFF, 0xD9]).is_err()); // no frame, no scan
    }
}
