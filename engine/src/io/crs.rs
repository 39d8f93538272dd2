//! Coordinate reference systems through OSR: parsing a user's CRS string
//! and transforming points between it and longitude/latitude (EPSG:4326).
//!
//! Coordinates are always in "traditional GIS order" (x = easting or
//! longitude, y = northing or latitude), whatever axis order the CRS's
//! authority defines, as GeoTIFF geotransforms are.

use gdal::spatial_ref::{AxisMappingStrategy, CoordTransform, SpatialRef};

use crate::{Error, Result};

/// A parsed CRS: what the rest of the engine needs to know about it,
/// without GDAL types.
#[derive(Clone, Debug, PartialEq)]
pub struct Crs {
    /// The string the user gave (e.g. "EPSG:3035").
    pub definition: String,
    /// Its WKT (2019 flavour as GDAL writes it).
    pub wkt: String,
    /// PROJJSON, for STAC's `proj:projjson` (empty when GDAL cannot write it).
    pub projjson: String,
    /// The EPSG code when the CRS is one (`proj:epsg` in STAC).
    pub epsg: Option<u32>,
    /// Geographic (degrees) rather than projected.
    pub geographic: bool,
    /// Metres per unit of a projected CRS's axes (1 for metres, 0.3048 for
    /// feet); for a geographic CRS, radians per unit (π/180 for degrees).
    pub unit: f64,
}

fn srs(def: &str) -> Result<SpatialRef> {
    let mut s = SpatialRef::from_definition(def).map_err(|e| {
        Error::param(
            "crs",
            format!("'{def}' is not a CRS GDAL/OSR understands ({e})"),
        )
    })?;
    s.set_axis_mapping_strategy(AxisMappingStrategy::TraditionalGisOrder);
    Ok(s)
}

impl Crs {
    /// Parse any definition `OSRSetFromUserInput` accepts ("EPSG:3035",
    /// WKT, a PROJ string, "ESRI:54009"…). Geocentric, vertical, local and
    /// compound CRSs are refused: a frame is a map in two horizontal axes.
    pub fn parse(definition: &str) -> Result<Crs> {
        let def = definition.trim();
        if def.is_empty() {
            return Err(Error::param("crs", "the CRS string is empty"));
        }
        let s = srs(def)?;
        if !(s.is_geographic() || s.is_projected()) || s.is_compound() || s.is_geocentric() {
            return Err(Error::param(
                "crs",
                format!("'{def}' is neither a geographic nor a projected 2-D CRS"),
            ));
        }
        let wkt = s
            .to_wkt()
            .map_err(|e| Error::param("crs", format!("'{def}': {e}")))?;
        let epsg = match (s.auth_name().as_deref(), s.auth_code()) {
            (Some("EPSG"), Ok(c)) if c > 0 => Some(c as u32),
            _ => None,
        };
        let geographic = s.is_geographic();
        let unit = if geographic {
            s.angular_units()
        } else {
            s.linear_units()
        };
        if !(unit.is_finite() && unit > 0.0) {
            return Err(Error::param(
                "crs",
                format!("'{def}' has no usable axis unit ({unit})"),
            ));
        }
        Ok(Crs {
            definition: def.to_string(),
            wkt,
            projjson: s.to_projjson().unwrap_or_default(),
            epsg,
            geographic,
            unit,
        })
    }

    /// Whether this is EPSG:4326 itself.
    pub fn is_wgs84_lonlat(&self) -> bool {
        self.epsg == Some(4326)
    }
}

fn transform(
    from: &SpatialRef,
    to: &SpatialRef,
    pts: &[(f64, f64)],
    what: &str,
) -> Result<Vec<(f64, f64)>> {
    let ct = CoordTransform::new(from, to)
        .map_err(|e| Error::param("crs", format!("no transformation {what}: {e}")))?;
    let mut x: Vec<f64> = pts.iter().map(|p| p.0).collect();
    let mut y: Vec<f64> = pts.iter().map(|p| p.1).collect();
    ct.transform_coords(&mut x, &mut y, &mut [])
        .map_err(|e| Error::no_data(format!("the points cannot be transformed {what}: {e}")))?;
    let out: Vec<(f64, f64)> = x.into_iter().zip(y).collect();
    if let Some(p) = out.iter().find(|p| !(p.0.is_finite() && p.1.is_finite())) {
        return Err(Error::no_data(format!(
            "a point transformed {what} is not finite ({}, {})",
            p.0, p.1
        )));
    }
    Ok(out)
}

fn wgs84() -> Result<SpatialRef> {
    srs("EPSG:4326")
}

/// (longitude, latitude) degrees on WGS84 → (x, y) in `crs`.
pub fn lonlat_to_crs(crs: &Crs, lonlat_deg: &[(f64, f64)]) -> Result<Vec<(f64, f64)>> {
    let to = srs(&crs.wkt)?;
    transform(
        &wgs84()?,
        &to,
        lonlat_deg,
        &format!("to {}", crs.definition),
    )
}

/// (x, y) in `crs` → (longitude, latitude) degrees on WGS84.
pub fn crs_to_lonlat(crs: &Crs, xy: &[(f64, f64)]) -> Result<Vec<(f64, f64)>> {
    let from = srs(&crs.wkt)?;
    transform(&from, &wgs84()?, xy, &format!("from {}", crs.definition))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laea_europe_round_trips_and_bad_strings_are_named() {
        let c = Crs::parse("EPSG:3035").unwrap();
        assert_eq!(c.epsg, Some(3035));
        assert!(!c.geographic);
        assert!((c.unit - 1.0).abs() < 1e-12);
        // EPSG:3035's false origin: (10° E, 52° N) ↦ (4321000, 3210000).
        let xy = lonlat_to_crs(&c, &[(10.0, 52.0), (2.35, 48.85)]).unwrap();
        assert!((xy[0].0 - 4_321_000.0).abs() < 1e-3, "{xy:?}");
        assert!((xy[0].1 - 3_210_000.0).abs() < 1e-3, "{xy:?}");
        let back = crs_to_lonlat(&c, &xy).unwrap();
        // PROJ inverts the ellipsoidal LAEA by a series: ~1e-8° (1 mm).
        assert!(
            (back[1].0 - 2.35).abs() < 1e-7 && (back[1].1 - 48.85).abs() < 1e-7,
            "{back:?}"
        );
        let g = Crs::parse("EPSG:4326").unwrap();
        assert!(g.geographic && g.is_wgs84_lonlat());
        assert!((g.unit - 1f64.to_radians()).abs() < 1e-12);
        for bad in ["EPSG:999999", "not a crs", "", "EPSG:4978"] {
            let e = Crs::parse(bad).unwrap_err().to_string();
            assert!(e.contains("crs"), "{bad}: {e}");
        }
    }
}
