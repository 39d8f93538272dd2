//! Resource limits: how big an input may be before issgeo refuses it with
//! an error that names the limit, instead of allocating without bound (a
//! corrupt JPEG header declaring 60000×60000 px, a `.points` file of a
//! billion rows, a GCP set that would make the TPS system 100 GB).
//!
//! The defaults fit a 24 GB machine with room to spare; `[limits]` in
//! `exp.toml` changes them per experiment. Every check is a pure function
//! of the limits and the sizes, so callers decide when to check (before
//! decoding, before allocating).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// The limits (`[limits]` in `exp.toml`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest photo or texture, in pixels (width × height). 250 Mpx is
    /// 5× the largest Nikon sensor flown on the ISS and the 86400×43200
    /// Black Marble plate would need a bigger value on purpose (3.7 Gpx,
    /// 15 GB as linear f32).
    pub max_image_pixels: u64,
    /// Most GCPs a frame may carry into a thin-plate spline (the TPS system
    /// is n² doubles: 20,000 GCPs = 3.2 GB).
    pub max_gcps: usize,
    /// Largest rectified output, in pixels (RGBA: 4 bytes each; 1 Gpx = 4 GB).
    pub max_output_pixels: u64,
    /// Largest file issgeo reads whole into memory (photos, TLE/OMM files,
    /// `.points`, configurations), in bytes.
    pub max_file_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_image_pixels: 250_000_000,
            max_gcps: 20_000,
            max_output_pixels: 1_000_000_000,
            max_file_bytes: 1 << 30,
        }
    }
}

impl Limits {
    /// Errors when any limit is zero (nothing could be processed).
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("limits.max_image_pixels", self.max_image_pixels),
            ("limits.max_gcps", self.max_gcps as u64),
            ("limits.max_output_pixels", self.max_output_pixels),
            ("limits.max_file_bytes", self.max_file_bytes),
        ] {
            if v == 0 {
                return Err(Error::param(name, "must be at least 1"));
            }
        }
        Ok(())
    }

    /// The file at `path` is no bigger than `max_file_bytes`.
    pub fn check_file(&self, path: &Path) -> Result<()> {
        let len = std::fs::metadata(path)
            .map_err(|e| Error::io(path, e))?
            .len();
        self.check_file_len(path, len)
    }

    /// A file (or buffer) of `len` bytes is within `max_file_bytes`.
    pub fn check_file_len(&self, path: &Path, len: u64) -> Result<()> {
        if len > self.max_file_bytes {
            return Err(Error::Limits {
                message: format!(
                    "{} is {} bytes, over limits.max_file_bytes = {}",
                    path.display(),
                    len,
                    self.max_file_bytes
                ),
            });
        }
        Ok(())
    }

    /// Read a whole file, refusing one over `max_file_bytes` (also when it
    /// grows while being read).
    pub fn read_file(&self, path: &Path) -> Result<Vec<u8>> {
        use std::io::Read;
        self.check_file(path)?;
        let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut buf = Vec::new();
        f.take(self.max_file_bytes.saturating_add(1))
            .read_to_end(&mut buf)
            .map_err(|e| Error::io(path, e))?;
        self.check_file_len(path, buf.len() as u64)?;
        Ok(buf)
    }

    /// [`Limits::read_file`] of a text file: not UTF-8 is a decode error
    /// naming the first bad byte.
    pub fn read_text(&self, path: &Path) -> Result<String> {
        String::from_utf8(self.read_file(path)?).map_err(|e| {
            Error::decode(
                path,
                format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
            )
        })
    }

    /// An image of `width × height` px (declared by `what`'s header) is
    /// within `max_image_pixels`.
    pub fn check_image(&self, what: &Path, width: u64, height: u64) -> Result<()> {
        let px = width.saturating_mul(height);
        if px > self.max_image_pixels {
            return Err(Error::Limits {
                message: format!(
                    "{} is {width}×{height} = {:.1} Mpx, over limits.max_image_pixels = {:.1} Mpx",
                    what.display(),
                    px as f64 / 1e6,
                    self.max_image_pixels as f64 / 1e6
                ),
            });
        }
        Ok(())
    }

    /// image-rs decoding limits matching `max_image_pixels` (the decoder
    /// refuses a bigger declared size before allocating).
    pub fn image_decode_limits(&self) -> image::Limits {
        let side = u32::try_from(self.max_image_pixels).unwrap_or(u32::MAX);
        let mut l = image::Limits::default();
        l.max_image_width = Some(side);
        l.max_image_height = Some(side);
        // RGBA f32 is the widest buffer a decoder makes for our formats.
        l.max_alloc = Some(self.max_image_pixels.saturating_mul(16));
        l
    }

    /// `n` GCPs (from `what`) are within `max_gcps`.
    pub fn check_gcps(&self, what: &str, n: usize) -> Result<()> {
        if n > self.max_gcps {
            return Err(Error::Limits {
                message: format!(
                    "{what} has {n} GCPs, over limits.max_gcps = {}",
                    self.max_gcps
                ),
            });
        }
        Ok(())
    }

    /// An output raster of `width × height` px is within `max_output_pixels`.
    pub fn check_output(&self, what: &str, width: u64, height: u64) -> Result<()> {
        let px = width.saturating_mul(height);
        if px > self.max_output_pixels {
            return Err(Error::Limits {
                message: format!(
                    "{what} would be {width}×{height} = {:.1} Mpx, over limits.max_output_pixels = {:.1} Mpx",
                    px as f64 / 1e6,
                    self.max_output_pixels as f64 / 1e6
                ),
            });
        }
        Ok(())
    }
}

/// Decode an image from memory with the limits: the declared size is
/// checked before the pixels are allocated. `path` names the source in
/// errors.
pub fn decode_image(
    bytes: &[u8],
    format: image::ImageFormat,
    path: &Path,
    limits: &Limits,
) -> Result<image::DynamicImage> {
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(bytes), format);
    reader.limits(limits.image_decode_limits());
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| Error::decode(path, e.to_string()))?;
    limits.check_image(path, u64::from(w), u64::from(h))?;
    let mut reader = image::ImageReader::with_format(std::io::Cursor::new(bytes), format);
    reader.limits(limits.image_decode_limits());
    reader.decode().map_err(|e| match e {
        image::ImageError::Limits(l) => Error::Limits {
            message: format!("{}: {l} (limits.max_image_pixels)", path.display()),
        },
        e => Error::decode(path, e.to_string()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Limits {
        Limits {
            max_image_pixels: 100,
            max_gcps: 10,
            max_output_pixels: 50,
            max_file_bytes: 64,
        }
    }

    #[test]
    fn every_limit_names_itself_and_the_input() {
        let l = small();
        let p = Path::new("/x/a.jpg");
        let e = l.check_image(p, 11, 10).unwrap_err().to_string();
        assert!(
            e.contains("limits.max_image_pixels") && e.contains("a.jpg"),
            "{e}"
        );
        assert!(l.check_image(p, 10, 10).is_ok());
        let e = l.check_gcps("frame X", 11).unwrap_err().to_string();
        assert!(
            e.contains("limits.max_gcps") && e.contains("frame X"),
            "{e}"
        );
        let e = l
            .check_output("geo/x_rect.tif", 10, 6)
            .unwrap_err()
            .to_string();
        assert!(e.contains("limits.max_output_pixels"), "{e}");
        let e = l.check_file_len(p, 65).unwrap_err().to_string();
        assert!(
            e.contains("limits.max_file_bytes") && e.contains("65"),
            "{e}"
        );
        // Overflowing products are over any limit, not wrapped.
        assert!(l.check_image(p, u64::MAX, 2).is_err());
        assert!(Limits { max_gcps: 0, ..l }.validate().is_err());
        assert!(Limits::default().validate().is_ok());
    }

    #[test]
    fn read_file_refuses_big_files_and_reads_small_ones() {
        let dir = tempfile::tempdir().unwrap();
        let big = dir.path().join("big.tle");
        std::fs::write(&big, vec![b'1'; 65]).unwrap();
        let e = small().read_file(&big).unwrap_err().to_string();
        assert!(e.contains("big.tle") && e.contains("max_file_bytes"), "{e}");
        let ok = dir.path().join("ok.tle");
        std::fs::write(&ok, b"hello").unwrap();
        assert_eq!(small().read_file(&ok).unwrap(), b"hello");
    }

    #[test]
    fn a_jpeg_declaring_more_pixels_than_allowed_is_refused_before_decoding() {
        let img = image::RgbImage::from_pixel(20, 10, image::Rgb([9, 9, 9]));
        let mut bytes = Vec::new();
        image::DynamicImage::ImageRgb8(img)
            .write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Jpeg,
            )
            .unwrap();
        let p = Path::new("raw/ISS1-E-1.JPG");
        let e = decode_image(&bytes, image::ImageFormat::Jpeg, p, &small())
            .unwrap_err()
            .to_string();
        assert!(e.contains("20×10") && e.contains("max_image_pixels"), "{e}");
        let ok = decode_image(&bytes, image::ImageFormat::Jpeg, p, &Limits::default()).unwrap();
        assert_eq!((ok.width(), ok.height()), (20, 10));
        // Garbage is a decode error naming the file, not a panic.
        let e = decode_image(
            b"\xff\xd8\xff garbage",
            image::ImageFormat::Jpeg,
            p,
            &small(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("ISS1-E-1.JPG"), "{e}");
    }
}
