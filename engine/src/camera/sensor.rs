//! Physical sensor sizes of the cameras used on the ISS, and the pinhole
//! intrinsics of a photo (paper §2.2.2, eq. 3).
//!
//! EXIF does not carry the sensor size, so it comes from this table (the
//! makers' published active-area dimensions, landscape, millimetres) or from
//! the user. The EOL "small" JPEGs are whole frames resized to 640 px, so
//! the full sensor maps onto the full stored image.

use super::Intrinsics;
use super::exif::PhotoInfo;
use crate::{Error, Result};

/// (normalised model, width mm, height mm), landscape orientation.
/// Normalised = upper case, "NIKON" and every space, '-' and '_' removed
/// ("NIKON Z 6_2" → "Z62", the Z 6II).
const NIKON_SENSORS_MM: &[(&str, f64, f64)] = &[
    ("D1", 23.7, 15.6),
    ("D1H", 23.7, 15.6),
    ("D1X", 23.7, 15.6),
    ("D2X", 23.7, 15.7),
    ("D2XS", 23.7, 15.7),
    ("D200", 23.6, 15.8),
    ("D3", 36.0, 23.9),
    ("D3S", 36.0, 23.9),
    ("D3X", 35.9, 24.0),
    ("D4", 36.0, 23.9),
    ("D4S", 36.0, 23.9),
    ("D5", 35.9, 23.9),
    ("D6", 35.9, 23.9),
    ("D800", 35.9, 24.0),
    ("D800E", 35.9, 24.0),
    ("D810", 35.9, 24.0),
    ("D850", 35.9, 23.9),
    ("Z6", 35.9, 23.9),
    ("Z62", 35.9, 23.9),
    ("Z7", 35.9, 23.9),
    ("Z72", 35.9, 23.9),
    ("Z8", 35.9, 23.9),
    ("Z9", 35.9, 23.9),
];

/// The model string reduced to the table's key.
fn normalise_model(model: &str) -> String {
    let up = model.to_ascii_uppercase();
    let up = up.replace("CORPORATION", "").replace("NIKON", "");
    up.chars()
        .filter(|c| !matches!(c, ' ' | '-' | '_' | '\0'))
        .collect()
}

/// Physical sensor size (width, height) in metres, landscape, for a camera
/// in the table, matched case-insensitively on the EXIF Model ("NIKON D3S",
/// "nikon z 9"). When `make` is given it must be Nikon's.
pub fn sensor_size_m(make: Option<&str>, model: &str) -> Option<(f64, f64)> {
    if let Some(m) = make
        && !m.to_ascii_uppercase().contains("NIKON")
    {
        return None;
    }
    let key = normalise_model(model);
    NIKON_SENSORS_MM
        .iter()
        .find(|(k, _, _)| *k == key)
        .map(|&(_, w, h)| (w / 1000.0, h / 1000.0))
}

/// Pinhole intrinsics of a photo: its pixel size, its EXIF focal length and
/// the sensor size from the table, or from `sensor_override_mm` = (width,
/// height) in millimetres. The long side of the sensor is matched to the long
/// side of the image, so a portrait image (height > width) gets the sensor
/// dimensions swapped and `sensor_width_m` always goes with `width_px`.
/// No distortion (k1 = 0).
///
/// # Errors
/// [`Error::Decode`] naming the photo and its model when the camera is not in
/// the table and no override is given; [`Error::Parameter`] for a
/// non-positive override.
pub fn intrinsics_for_photo(
    info: &PhotoInfo,
    sensor_override_mm: Option<(f64, f64)>,
) -> Result<Intrinsics> {
    let (w_m, h_m) = match sensor_override_mm {
        Some((w, h)) => {
            if !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0) {
                return Err(Error::param(
                    "sensor size",
                    format!("{w} × {h} mm for {}: both must be > 0", info.path.display()),
                ));
            }
            (w / 1000.0, h / 1000.0)
        }
        None => {
            let model = info.model.as_deref().unwrap_or("");
            sensor_size_m(info.make.as_deref(), model).ok_or_else(|| {
                Error::decode_at(
                    &info.path,
                    "EXIF Model",
                    format!(
                        "no sensor size known for camera \"{}\" (make \"{}\"); give the sensor \
                         width and height in mm explicitly",
                        model,
                        info.make.as_deref().unwrap_or("")
                    ),
                )
            })?
        }
    };
    // The long side of the sensor goes with the long side of the image.
    let (long, short) = (w_m.max(h_m), w_m.min(h_m));
    let (w_m, h_m) = match info.height_px.cmp(&info.width_px) {
        std::cmp::Ordering::Greater => (short, long),
        std::cmp::Ordering::Less => (long, short),
        std::cmp::Ordering::Equal => (w_m, h_m),
    };
    let k = Intrinsics {
        width_px: info.width_px,
        height_px: info.height_px,
        focal_m: info.focal_mm / 1000.0,
        sensor_width_m: w_m,
        sensor_height_m: h_m,
        k1: 0.0,
    };
    k.validate()?;
    Ok(k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::exif::read_photo_info;
    use crate::testing::{repo_data, shared_data};

    /// Sensor sizes equal to within 1 nm (decimal mm → m rounding).
    fn same_size(got: Option<(f64, f64)>, want_m: (f64, f64)) -> bool {
        got.is_some_and(|(w, h)| (w - want_m.0).abs() < 1e-9 && (h - want_m.1).abs() < 1e-9)
    }

    #[test]
    fn table_matches_exif_model_strings() {
        let cases: &[(Option<&str>, &str, (f64, f64))] = &[
            (Some("NIKON CORPORATION"), "NIKON D3S", (0.036, 0.0239)),
            (None, "nikon d3s", (0.036, 0.0239)),
            (None, "NIKON D4", (0.036, 0.0239)),
            (None, "NIKON D5", (0.0359, 0.0239)),
            (Some("NIKON CORPORATION"), "NIKON Z 9", (0.0359, 0.0239)),
            (None, "NIKON D2Xs", (0.0237, 0.0157)),
            (None, "NIKON D3X", (0.0359, 0.024)),
            (None, "NIKON D200", (0.0236, 0.0158)),
            (None, "NIKON D800E", (0.0359, 0.024)),
            (None, "NIKON D850", (0.0359, 0.0239)),
            (None, "NIKON Z 6_2", (0.0359, 0.0239)),
            // An exact match: D3 is not taken for D3S or D3X.
            (None, "NIKON D3", (0.036, 0.0239)),
        ];
        for &(make, model, want) in cases {
            let got = sensor_size_m(make, model);
            assert!(same_size(got, want), "{model}: {got:?}");
        }
        // Unknown Nikons and other makers are not guessed.
        assert_eq!(sensor_size_m(None, "NIKON D7000"), None);
        assert_eq!(sensor_size_m(Some("Canon"), "D5"), None);
        assert_eq!(sensor_size_m(None, ""), None);
    }

    #[test]
    fn every_camera_in_the_shared_photos_is_known() {
        let Some(csv) = shared_data("iss/photos_exif.csv") else {
            return;
        };
        let text = std::fs::read_to_string(csv).unwrap();
        for line in text.lines().skip(1) {
            let cols: Vec<&str> = line.split(',').collect();
            assert!(
                sensor_size_m(Some(cols[3]), cols[4]).is_some(),
                "{}",
                cols[4]
            );
        }
    }

    #[test]
    fn d5_fixture_intrinsics() {
        let info = read_photo_info(&repo_data("photos/ISS067-E-364481.JPG")).unwrap();
        let k = intrinsics_for_photo(&info, None).unwrap();
        assert_eq!((k.width_px, k.height_px), (640, 427));
        assert_eq!((k.focal_m, k.k1), (0.028, 0.0));
        assert!(same_size(
            Some((k.sensor_width_m, k.sensor_height_m)),
            (0.0359, 0.0239)
        ));
        // 28 mm on a 35.9 mm wide sensor: θh = 65.3°.
        assert!(
            (k.hfov_rad().to_degrees() - 65.3).abs() < 0.05,
            "{}",
            k.hfov_rad().to_degrees()
        );
        let o = intrinsics_for_photo(&info, Some((36.0, 28.0))).unwrap();
        assert!(same_size(
            Some((o.sensor_width_m, o.sensor_height_m)),
            (0.036, 0.028)
        ));
        assert!(intrinsics_for_photo(&info, Some((0.0, 24.0))).is_err());
    }

    #[test]
    fn portrait_photo_swaps_the_sensor() {
        let Some(p) = shared_data("iss/eol_small_japan_cities/ISS038-E-11205.JPG") else {
            return;
        };
        let info = read_photo_info(&p).unwrap();
        assert_eq!((info.width_px, info.height_px), (426, 640));
        let k = intrinsics_for_photo(&info, None).unwrap();
        assert!(same_size(
            Some((k.sensor_width_m, k.sensor_height_m)),
            (0.0239, 0.036)
        ));
        // Square pixels: the same focal length in pixels along both axes.
        let fy = k.height_px as f64 * k.focal_m / k.sensor_height_m;
        assert!((k.focal_px() - fy).abs() / fy < 0.01);
    }

    #[test]
    fn unknown_camera_names_photo_and_model() {
        let mut info = read_photo_info(&repo_data("photos/ISS053-E-13244.JPG")).unwrap();
        info.model = Some("NIKON D7500".into());
        let e = intrinsics_for_photo(&info, None).unwrap_err().to_string();
        assert!(
            e.contains("ISS053-E-13244.JPG") && e.contains("NIKON D7500"),
            "{e}"
        );
        assert!(intrinsics_for_photo(&info, Some((23.5, 15.6))).is_ok());
    }
}
