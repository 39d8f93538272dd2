//! GeoPackages through OGR: layers of points, lines or polygons in
//! EPSG:4326 with typed attributes, written atomically and reproducibly.
//!
//! The caller describes each layer with plain data ([`VectorLayer`]:
//! geometries as WKT, values as [`Value`]); only this module speaks OGR.
//! GeoPackage stores a "last change" time per table; it is set to the
//! caller's `timestamp` (OGR's `OGR_CURRENT_DATE`, as a thread-local
//! configuration option) so that the same inputs give the same bytes.

use std::path::Path;

use chrono::{DateTime, Utc};
use gdal::spatial_ref::{AxisMappingStrategy, SpatialRef};
use gdal::vector::{
    Feature, Geometry, LayerAccess, LayerOptions, OGRFieldType, OGRwkbGeometryType,
};
use gdal::{Dataset, DriverManager};

use super::raster::{gdal_err, open_dataset};
use crate::{Error, Result};

/// Geometry type of a layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GeometryKind {
    Point,
    LineString,
    Polygon,
}

/// Type of an attribute column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldKind {
    Real,
    Integer,
    Text,
    DateTime,
}

/// One attribute value; `Null` (and a non-finite `Real`) is written as NULL.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Real(f64),
    Integer(i64),
    Text(String),
    DateTime(DateTime<Utc>),
    Null,
}

/// A layer to write: geometries as WKT in EPSG:4326 (longitude, latitude
/// degrees), one value per field for each feature.
#[derive(Clone, Debug, PartialEq)]
pub struct VectorLayer {
    pub name: String,
    pub geometry: GeometryKind,
    pub fields: Vec<(String, FieldKind)>,
    pub features: Vec<(String, Vec<Value>)>,
}

/// Write `layers` into a new GeoPackage at `path` (replacing it),
/// atomically; `timestamp` is recorded as every table's last change.
pub fn write_gpkg(path: &Path, layers: &[VectorLayer], timestamp: DateTime<Utc>) -> Result<()> {
    for l in layers {
        for (k, (wkt, values)) in l.features.iter().enumerate() {
            if values.len() != l.fields.len() {
                return Err(Error::param(
                    "GeoPackage layer",
                    format!(
                        "{}: feature {k} has {} values for {} fields ({wkt})",
                        l.name,
                        values.len(),
                        l.fields.len()
                    ),
                ));
            }
        }
    }
    let stamp = timestamp.format("%Y-%m-%dT%H:%M:%SZ").to_string();
    gdal::config::set_thread_local_config_option("OGR_CURRENT_DATE", &stamp)
        .map_err(|e| gdal_err(path, e))?;
    let r = crate::io::write_atomic(path, |tmp| write_layers(tmp, path, layers));
    let _ = gdal::config::clear_thread_local_config_option("OGR_CURRENT_DATE");
    r
}

fn write_layers(tmp: &Path, path: &Path, layers: &[VectorLayer]) -> Result<()> {
    let driver = DriverManager::get_driver_by_name("GPKG").map_err(|e| gdal_err(path, e))?;
    let mut ds = driver
        .create_vector_only(tmp)
        .map_err(|e| gdal_err(path, e))?;
    let mut srs = SpatialRef::from_epsg(4326).map_err(|e| gdal_err(path, e))?;
    srs.set_axis_mapping_strategy(AxisMappingStrategy::TraditionalGisOrder);
    for l in layers {
        let ty = match l.geometry {
            GeometryKind::Point => OGRwkbGeometryType::wkbPoint,
            GeometryKind::LineString => OGRwkbGeometryType::wkbLineString,
            GeometryKind::Polygon => OGRwkbGeometryType::wkbPolygon,
        };
        let mut txn = ds.start_transaction().map_err(|e| gdal_err(path, e))?;
        {
            let layer = txn
                .create_layer(LayerOptions {
                    name: &l.name,
                    srs: Some(&srs),
                    ty,
                    options: None,
                })
                .map_err(|e| gdal_err(path, e))?;
            let defs: Vec<(&str, OGRFieldType::Type)> = l
                .fields
                .iter()
                .map(|(n, k)| {
                    let t = match k {
                        FieldKind::Real => OGRFieldType::OFTReal,
                        FieldKind::Integer => OGRFieldType::OFTInteger64,
                        FieldKind::Text => OGRFieldType::OFTString,
                        FieldKind::DateTime => OGRFieldType::OFTDateTime,
                    };
                    (n.as_str(), t)
                })
                .collect();
            layer
                .create_defn_fields(&defs)
                .map_err(|e| gdal_err(path, e))?;
            for (wkt, values) in &l.features {
                let geom = Geometry::from_wkt(wkt).map_err(|e| {
                    Error::param("GeoPackage geometry", format!("{}: {wkt}: {e}", l.name))
                })?;
                let mut f = Feature::new(layer.defn()).map_err(|e| gdal_err(path, e))?;
                f.set_geometry(geom).map_err(|e| gdal_err(path, e))?;
                for (i, v) in values.iter().enumerate() {
                    let r = match v {
                        Value::Real(x) if x.is_finite() => f.set_field_double(i, *x),
                        Value::Integer(n) => f.set_field_integer64(i, *n),
                        Value::Text(s) => f.set_field_string(i, s),
                        Value::DateTime(t) => f.set_field_datetime(i, t.fixed_offset()),
                        Value::Real(_) | Value::Null => f.set_field_null(i),
                    };
                    r.map_err(|e| gdal_err(path, e))?;
                }
                f.create(&layer).map_err(|e| gdal_err(path, e))?;
            }
        }
        txn.commit().map_err(|e| gdal_err(path, e))?;
    }
    close(ds, path)
}

fn close(ds: Dataset, path: &Path) -> Result<()> {
    ds.close().map_err(|e| gdal_err(path, e))
}

/// Layer names, geometry type names and feature counts of any OGR
/// dataset (for checks and tests), in the file's order.
pub fn layer_counts(path: &Path) -> Result<Vec<(String, String, u64)>> {
    let ds = open_dataset(path)?;
    let mut out = Vec::new();
    for mut l in ds.layers() {
        let kind = l
            .features()
            .next()
            .and_then(|f| f.geometry().map(|g| g.geometry_name()))
            .unwrap_or_default();
        l.reset_feature_reading();
        out.push((l.name(), kind, l.feature_count()));
    }
    Ok(out)
}

/// The values of field `field` of every feature of layer `layer` as text
/// (NULL as ""), for checks and tests.
pub fn field_text(path: &Path, layer: &str, field: &str) -> Result<Vec<String>> {
    let ds = open_dataset(path)?;
    let mut l = ds.layer_by_name(layer).map_err(|e| gdal_err(path, e))?;
    let mut out = Vec::new();
    for f in l.features() {
        let i = f.field_index(field).map_err(|e| gdal_err(path, e))?;
        out.push(
            f.field_as_string(i)
                .map_err(|e| gdal_err(path, e))?
                .unwrap_or_default(),
        );
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layers() -> Vec<VectorLayer> {
        let t = DateTime::parse_from_rfc3339("2022-09-17T09:44:49Z")
            .unwrap()
            .with_timezone(&Utc);
        vec![
            VectorLayer {
                name: "frames".into(),
                geometry: GeometryKind::Polygon,
                fields: vec![
                    ("frame".into(), FieldKind::Text),
                    ("ncc".into(), FieldKind::Real),
                    ("gcps".into(), FieldKind::Integer),
                    ("time_utc".into(), FieldKind::DateTime),
                ],
                features: vec![(
                    "POLYGON ((10 50, 11 50, 11 49, 10 49, 10 50))".into(),
                    vec![
                        Value::Text("A".into()),
                        Value::Real(f64::NAN),
                        Value::Integer(12),
                        Value::DateTime(t),
                    ],
                )],
            },
            VectorLayer {
                name: "track_points".into(),
                geometry: GeometryKind::Point,
                fields: vec![("n".into(), FieldKind::Integer)],
                features: (0..3)
                    .map(|i| (format!("POINT ({i} 1)"), vec![Value::Integer(i)]))
                    .collect(),
            },
        ]
    }

    #[test]
    fn gpkg_layers_and_counts_read_back_and_bytes_are_reproducible() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("exp.gpkg");
        let t = DateTime::parse_from_rfc3339("2022-09-17T10:00:00Z")
            .unwrap()
            .with_timezone(&Utc);
        write_gpkg(&p, &layers(), t).unwrap();
        let c = layer_counts(&p).unwrap();
        assert_eq!(
            c,
            vec![
                ("frames".to_string(), "POLYGON".to_string(), 1),
                ("track_points".to_string(), "POINT".to_string(), 3)
            ]
        );
        assert_eq!(
            field_text(&p, "frames", "ncc").unwrap(),
            vec![String::new()]
        );
        assert_eq!(
            field_text(&p, "frames", "gcps").unwrap(),
            vec!["12".to_string()]
        );
        let first = std::fs::read(&p).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(1100));
        write_gpkg(&p, &layers(), t).unwrap();
        assert!(
            first == std::fs::read(&p).unwrap(),
            "same inputs, same bytes"
        );
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary left"
        );
        // A feature with the wrong number of values writes nothing.
        let mut bad = layers();
        bad[1].features[0].1.clear();
        let q = dir.path().join("bad.gpkg");
        assert!(write_gpkg(&q, &bad, t).is_err());
        assert!(!q.exists());
    }
}
