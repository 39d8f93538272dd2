//! Outputs for GIS users beyond the rasters: the metadata tags of every
//! frame GeoTIFF ([`frame_tags`]), one GeoPackage per experiment
//! (`geo/experiment.gpkg`, through OGR: [`write_geopackage`]) and STAC 1.0
//! JSON beside the COGs (`geo/<id>_item.json` per accepted frame and
//! `geo/collection.json`: [`write_stac`]).
//!
//! GeoPackage layers (EPSG:4326):
//! - `frames`: each frame's footprint, the convex hull of its enabled GCPs
//!   on the ground (as in the report), with its QC state, stage, reason,
//!   time and metrics;
//! - `track`: the ISS ground track of `track.csv` as one line;
//! - `track_points`: its points with their UTC time and altitude;
//! - `gcps`: every row of every frame's `gcps/<id>.points`, enabled or
//!   not, with its source pixel and leave-one-out residuals.
//!
//! Everything here is a function of the experiment's files: the same files
//! give the same bytes (the GeoPackage's "last change" is the latest frame
//! time, not the clock).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use chrono::{DateTime, Utc};
use serde_json::{Value as Json, json};

use crate::io::gpkg::{FieldKind, GeometryKind, Value, VectorLayer};
use crate::pipeline::context::Context;
use crate::pipeline::layout::{Experiment, Frame, FrameStatus, StatusFile};
use crate::pipeline::stages::FrameCamera;
use crate::{Error, Result};

/// The issgeo version written into every product.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// Media type of a Cloud-Optimised GeoTIFF (STAC best practice).
pub const COG_MEDIA_TYPE: &str = "image/tiff; application=geotiff; profile=cloud-optimized";

/// The STAC projection extension's schema.
const PROJ_EXTENSION: &str = "https://stac-extensions.github.io/projection/v1.1.0/schema.json";

/// Shortest text that reads back as the same f64.
fn num(v: f64) -> String {
    format!("{v}")
}

/// The camera record of a frame: the fitted one (`gcps/<id>_camera.json`),
/// else the render's (`sim/<id>_sim.json`).
fn frame_camera(exp: &Experiment, f: &Frame) -> Option<(FrameCamera, &'static str)> {
    [
        (exp.camera_json(&f.id), "camera fit"),
        (
            exp.sim_camera_json(&f.id),
            "render pointing (no camera fit)",
        ),
    ]
    .into_iter()
    .find_map(|(p, what)| FrameCamera::load(&p).ok().map(|c| (c, what)))
}

/// Metadata tags of a frame's GeoTIFFs: issgeo version, frame, which
/// georeferencing (`georeferencing`: "first" or "second"), UTC time,
/// camera make/model/lens, focal length (EXIF and fitted), fitted pointing
/// (yaw/pitch/roll, degrees, with 1-σ uncertainties when the fit has
/// them), the epoch of the TLE used, and the QC state and metrics of
/// `status` (the frame's record when the file is written). Items that
/// cannot be known (no camera record, unreadable EXIF) are left out, never
/// guessed.
pub fn frame_tags(
    ctx: &Context,
    f: &Frame,
    georeferencing: &str,
    status: &FrameStatus,
) -> Vec<(String, String)> {
    let exp = &ctx.exp;
    let mut t: Vec<(String, String)> = Vec::new();
    let mut put = |k: &str, v: String| t.push((k.to_string(), v));
    put("TIFFTAG_SOFTWARE", format!("issgeo {VERSION}"));
    put("ISSGEO_VERSION", VERSION.to_string());
    put("ISSGEO_FRAME", f.id.to_string());
    put("ISSGEO_GEOREFERENCING", georeferencing.to_string());
    let cam = frame_camera(exp, f);
    let photo = f
        .photo
        .as_ref()
        .and_then(|p| crate::camera::exif::read_photo_info(p).ok());
    let time = cam.as_ref().map(|(c, _)| c.time_utc).or_else(|| {
        photo
            .as_ref()
            .map(|i| exp.config.time_offset().apply(i.time_utc))
    });
    if let Some(time) = time {
        put("ACQUISITION_TIME_UTC", rfc3339(time));
    }
    if let Some(i) = &photo {
        if let Some(m) = &i.make {
            put("CAMERA_MAKE", m.clone());
        }
        if let Some(m) = &i.model {
            put("CAMERA_MODEL", m.clone());
        }
        if let Some(l) = &i.lens {
            put("LENS_MODEL", l.clone());
        }
        put("FOCAL_LENGTH_MM", num(i.focal_mm));
    }
    if let Some((c, source)) = &cam {
        put("POINTING_SOURCE", (*source).to_string());
        put("POINTING_YAW_DEG", num(c.yaw_deg));
        put("POINTING_PITCH_DEG", num(c.pitch_deg));
        put("POINTING_ROLL_DEG", num(c.roll_deg));
        for (k, v) in [
            ("POINTING_YAW_SIGMA_DEG", c.sigma_yaw_deg),
            ("POINTING_PITCH_SIGMA_DEG", c.sigma_pitch_deg),
            ("POINTING_ROLL_SIGMA_DEG", c.sigma_roll_deg),
            ("FOCAL_SCALE_SIGMA", c.sigma_focal_scale),
        ] {
            if let Some(v) = v {
                put(k, num(v));
            }
        }
        put("FOCAL_SCALE", num(c.focal_scale));
        put("FOCAL_LENGTH_FITTED_MM", num(c.intrinsics.focal_m * 1000.0));
        let p = c.position_ecef_m;
        put(
            "ISS_POSITION_ECEF_M",
            format!("{} {} {}", num(p[0]), num(p[1]), num(p[2])),
        );
    }
    if let Some(time) = time {
        if let Ok(set) = ctx.ephemeris.closest(time) {
            put("TLE_EPOCH_UTC", rfc3339(set.epoch));
        }
    }
    put(
        "QC_STATE",
        crate::export::scene::state_name(status.state).to_string(),
    );
    put("QC_STAGE", status.stage.clone());
    if let Some(r) = &status.reason {
        put("QC_REASON", r.clone());
    }
    for (k, v) in &status.metrics {
        if k != "skipped" {
            put(
                &format!(
                    "QC_{}",
                    k.strip_prefix("qc_").unwrap_or(k).to_ascii_uppercase()
                ),
                num(*v),
            );
        }
    }
    t
}

fn rfc3339(t: DateTime<Utc>) -> String {
    t.to_rfc3339_opts(chrono::SecondsFormat::AutoSi, true)
}

/// One row of `track.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackRow {
    pub time_utc: DateTime<Utc>,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_km: f64,
}

/// Read `track.csv` (columns by name: `time_utc`, `lat_deg`, `lon_deg`,
/// `alt_km`); a bad value is an error naming the file and line.
pub fn read_track(path: &Path) -> Result<Vec<TrackRow>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines().enumerate();
    let [it, ilat, ilon, ialt] = crate::io::csv_columns(
        path,
        lines.next().map(|(_, h)| h),
        ["time_utc", "lat_deg", "lon_deg", "alt_km"],
    )?;
    let mut out = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let at =
            |what: &str| Error::decode_at(path, format!("line {}", n + 1), format!("bad {what}"));
        let num = |i: usize, name: &str| {
            f.get(i)
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| at(name))
        };
        let time_utc = f
            .get(it)
            .and_then(|s| DateTime::parse_from_rfc3339(s).ok())
            .map(|t| t.with_timezone(&Utc))
            .ok_or_else(|| at("time_utc"))?;
        out.push(TrackRow {
            time_utc,
            lat_deg: num(ilat, "lat_deg")?,
            lon_deg: num(ilon, "lon_deg")?,
            alt_km: num(ialt, "alt_km")?,
        });
    }
    Ok(out)
}

/// A closed WKT ring / GeoJSON ring of a convex hull, counter-clockwise.
fn closed_ring(hull: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut r = hull.to_vec();
    let area2: f64 = r
        .iter()
        .zip(r.iter().cycle().skip(1))
        .map(|(a, b)| a.0 * b.1 - b.0 * a.1)
        .sum();
    if area2 < 0.0 {
        r.reverse();
    }
    if let Some(&first) = r.first() {
        r.push(first);
    }
    r
}

fn wkt_coords(pts: &[(f64, f64)]) -> String {
    pts.iter()
        .map(|p| format!("{} {}", num(p.0), num(p.1)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// What one frame contributes to the GIS products.
#[derive(Clone, Debug)]
struct FrameGis {
    fid: crate::pipeline::layout::FrameId,
    id: String,
    number: u64,
    status: Option<FrameStatus>,
    time_utc: Option<DateTime<Utc>>,
    camera_model: Option<String>,
    /// Convex hull of the enabled GCPs, counter-clockwise, closed.
    footprint: Vec<(f64, f64)>,
    points: Option<crate::gcp::PointsFile>,
}

fn gather(exp: &Experiment, frames: &[Frame], status: &StatusFile) -> Vec<FrameGis> {
    frames
        .iter()
        .map(|f| {
            let id = f.id.to_string();
            let points = exp.points(&f.id);
            let pf = points
                .exists()
                .then(|| crate::gcp::read_points(&points).ok())
                .flatten();
            let footprint = pf
                .as_ref()
                .map(|pf| {
                    let enabled: Vec<_> = pf.rows.iter().filter(|r| r.enable).collect();
                    let c = enabled.first().map_or(0.0, |r| r.map_x);
                    let ll: Vec<(f64, f64)> = enabled
                        .iter()
                        .map(|r| (crate::report::unwrap_lon(r.map_x, c), r.map_y))
                        .collect();
                    crate::gcp::grid::convex_hull(&ll)
                })
                .filter(|h| h.len() >= 3)
                .map(|h| closed_ring(&h))
                .unwrap_or_default();
            let photo = f
                .photo
                .as_ref()
                .and_then(|p| crate::camera::exif::read_photo_info(p).ok());
            FrameGis {
                fid: f.id.clone(),
                id,
                number: f.id.number,
                status: status.frames.get(&f.id.to_string()).cloned(),
                time_utc: frame_camera(exp, f).map(|(c, _)| c.time_utc).or_else(|| {
                    photo
                        .as_ref()
                        .map(|i| exp.config.time_offset().apply(i.time_utc))
                }),
                camera_model: photo.and_then(|i| i.model),
                footprint,
                points: pf,
            }
        })
        .collect()
}

/// The metrics the `frames` layer has a column for (from `status.json`).
const FRAME_METRICS: [&str; 10] = [
    "gcps",
    "inliers",
    "fit_rms_px",
    "qc_loo_rms_px",
    "qc_hull_fraction",
    "qc_ssim",
    "ncc_viirs",
    "ncc_viirs_after",
    "qc_confidence",
    "gsd_m",
];

/// The layers of the experiment's GeoPackage.
fn gpkg_layers(rows: &[FrameGis], track: &[TrackRow]) -> Vec<VectorLayer> {
    let mut fields = vec![
        ("frame".to_string(), FieldKind::Text),
        ("number".to_string(), FieldKind::Integer),
        ("time_utc".to_string(), FieldKind::DateTime),
        ("state".to_string(), FieldKind::Text),
        ("stage".to_string(), FieldKind::Text),
        ("reason".to_string(), FieldKind::Text),
        ("camera".to_string(), FieldKind::Text),
    ];
    fields.extend(
        FRAME_METRICS
            .iter()
            .map(|m| (m.to_string(), FieldKind::Real)),
    );
    let text = |s: Option<String>| s.map_or(Value::Null, Value::Text);
    let frames = VectorLayer {
        name: "frames".into(),
        geometry: GeometryKind::Polygon,
        fields,
        features: rows
            .iter()
            .filter(|r| !r.footprint.is_empty())
            .map(|r| {
                let s = r.status.as_ref();
                let mut v = vec![
                    Value::Text(r.id.clone()),
                    Value::Integer(r.number as i64),
                    r.time_utc.map_or(Value::Null, Value::DateTime),
                    text(s.map(|s| crate::export::scene::state_name(s.state).to_string())),
                    text(s.map(|s| s.stage.clone())),
                    text(s.and_then(|s| s.reason.clone())),
                    text(r.camera_model.clone()),
                ];
                v.extend(FRAME_METRICS.iter().map(|m| {
                    s.and_then(|s| s.metrics.get(*m))
                        .map_or(Value::Null, |x| Value::Real(*x))
                }));
                (format!("POLYGON (({}))", wkt_coords(&r.footprint)), v)
            })
            .collect(),
    };
    let centre = track.first().map_or(0.0, |p| p.lon_deg);
    let line: Vec<(f64, f64)> = track
        .iter()
        .map(|p| (crate::report::unwrap_lon(p.lon_deg, centre), p.lat_deg))
        .collect();
    let mut layers = vec![frames];
    layers.push(VectorLayer {
        name: "track".into(),
        geometry: GeometryKind::LineString,
        fields: vec![
            ("start_utc".into(), FieldKind::DateTime),
            ("end_utc".into(), FieldKind::DateTime),
            ("points".into(), FieldKind::Integer),
        ],
        features: if line.len() >= 2 {
            vec![(
                format!("LINESTRING ({})", wkt_coords(&line)),
                vec![
                    Value::DateTime(track[0].time_utc),
                    Value::DateTime(track[track.len() - 1].time_utc),
                    Value::Integer(track.len() as i64),
                ],
            )]
        } else {
            Vec::new()
        },
    });
    layers.push(VectorLayer {
        name: "track_points".into(),
        geometry: GeometryKind::Point,
        fields: vec![
            ("time_utc".into(), FieldKind::DateTime),
            ("alt_km".into(), FieldKind::Real),
        ],
        features: track
            .iter()
            .map(|p| {
                (
                    format!("POINT ({} {})", num(p.lon_deg), num(p.lat_deg)),
                    vec![Value::DateTime(p.time_utc), Value::Real(p.alt_km)],
                )
            })
            .collect(),
    });
    let mut gcps = Vec::new();
    for r in rows {
        let Some(pf) = &r.points else { continue };
        for g in &pf.rows {
            gcps.push((
                format!("POINT ({} {})", num(g.map_x), num(g.map_y)),
                vec![
                    Value::Text(r.id.clone()),
                    Value::Integer(i64::from(g.enable)),
                    Value::Real(g.source_x),
                    Value::Real(-g.source_y),
                    Value::Real(g.dx),
                    Value::Real(g.dy),
                    Value::Real(g.residual),
                ],
            ));
        }
    }
    layers.push(VectorLayer {
        name: "gcps".into(),
        geometry: GeometryKind::Point,
        fields: vec![
            ("frame".into(), FieldKind::Text),
            ("enabled".into(), FieldKind::Integer),
            ("pixel".into(), FieldKind::Real),
            ("line".into(), FieldKind::Real),
            ("loo_dx_px".into(), FieldKind::Real),
            ("loo_dy_px".into(), FieldKind::Real),
            ("loo_residual_px".into(), FieldKind::Real),
        ],
        features: gcps,
    });
    layers
}

/// Path of the experiment's GeoPackage.
pub fn gpkg_path(exp: &Experiment) -> PathBuf {
    exp.geo_dir().join("experiment.gpkg")
}

/// Path of frame `id`'s STAC Item.
pub fn item_path(exp: &Experiment, id: &str) -> PathBuf {
    exp.geo_dir().join(format!("{id}_item.json"))
}

/// Path of the experiment's STAC Collection.
pub fn collection_path(exp: &Experiment) -> PathBuf {
    exp.geo_dir().join("collection.json")
}

/// What [`write_gis`] wrote.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GisSummary {
    pub gpkg: Option<PathBuf>,
    /// Feature counts of the layers: frames, track, track_points, gcps.
    pub gpkg_counts: [usize; 4],
    pub collection: Option<PathBuf>,
    pub items: Vec<PathBuf>,
    /// What could not be put in (an unreadable `track.csv`), naming the file.
    pub notes: Vec<String>,
}

/// Write the GeoPackage ([`write_geopackage`]) and the STAC JSON
/// ([`write_stac`]) of an experiment.
pub fn write_gis(exp: &Experiment, frames: &[Frame], status: &StatusFile) -> Result<GisSummary> {
    let rows = gather(exp, frames, status);
    let mut s = write_geopackage(exp, &rows)?;
    let (collection, items) = write_stac(exp, &rows)?;
    s.collection = collection;
    s.items = items;
    Ok(s)
}

fn write_geopackage(exp: &Experiment, rows: &[FrameGis]) -> Result<GisSummary> {
    let track_path = exp.track_csv();
    let mut notes = Vec::new();
    // As the report: a track that cannot be read leaves the track layers
    // empty, with a note naming the file and line.
    let track = if track_path.exists() {
        read_track(&track_path).unwrap_or_else(|e| {
            notes.push(format!("no ground track in the GeoPackage: {e}"));
            Vec::new()
        })
    } else {
        Vec::new()
    };
    let layers = gpkg_layers(rows, &track);
    let counts = [0, 1, 2, 3].map(|i| layers[i].features.len());
    // The "last change" of every table: the latest time the inputs show.
    let stamp = rows
        .iter()
        .filter_map(|r| r.time_utc)
        .chain(track.iter().map(|p| p.time_utc))
        .max()
        .unwrap_or(DateTime::UNIX_EPOCH);
    let path = gpkg_path(exp);
    crate::io::gpkg::write_gpkg(&path, &layers, stamp)?;
    Ok(GisSummary {
        gpkg: Some(path),
        gpkg_counts: counts,
        notes,
        ..Default::default()
    })
}

/// Accepted for the STAC catalogue: as the mosaic ([`super::mosaic::accepted`]).
fn stac_accepted(exp: &Experiment, r: &FrameGis) -> bool {
    r.status
        .as_ref()
        .is_some_and(|s| super::mosaic::accepted(s.state, exp.config.export.mosaic_low_confidence))
}

/// Relative href of `path` seen from `geo/` (paths inside the experiment).
fn href(exp: &Experiment, path: &Path) -> String {
    match path.strip_prefix(&exp.root) {
        Ok(rel) if rel.starts_with("geo") => {
            format!("./{}", rel.strip_prefix("geo").unwrap_or(rel).display())
        }
        Ok(rel) => format!("../{}", rel.display()),
        Err(_) => path.display().to_string(),
    }
}

fn asset(exp: &Experiment, path: &Path, media: &str, roles: &[&str], title: &str) -> Json {
    json!({
        "href": href(exp, path),
        "type": media,
        "roles": roles,
        "title": title,
    })
}

/// `proj:` fields of a raster (its EPSG code or PROJJSON, shape, transform).
fn proj_fields(path: &Path) -> Option<serde_json::Map<String, Json>> {
    let info = crate::io::cog::cog_info(path).ok()?;
    let mut m = serde_json::Map::new();
    let crs = crate::io::crs::Crs::parse(&info.crs_wkt).ok()?;
    m.insert(
        "proj:epsg".into(),
        crs.epsg.map_or(Json::Null, |c| json!(c)),
    );
    if crs.epsg.is_none() {
        if let Ok(pj) = serde_json::from_str::<Json>(&crs.projjson) {
            m.insert("proj:projjson".into(), pj);
        }
    }
    m.insert("proj:shape".into(), json!([info.height, info.width]));
    let g = info.geotransform;
    m.insert(
        "proj:transform".into(),
        json!([g[1], g[2], g[0], g[4], g[5], g[3]]),
    );
    Some(m)
}

fn write_json(path: &Path, v: &Json) -> Result<()> {
    let mut text = serde_json::to_string_pretty(v)
        .map_err(|e| Error::param("STAC JSON", format!("{}: {e}", path.display())))?;
    text.push('\n');
    crate::io::write_bytes_atomic(path, text.as_bytes())
}

fn remove_if_present(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(path, e)),
        _ => Ok(()),
    }
}

/// The collection's ID: the experiment folder's name.
fn collection_id(exp: &Experiment) -> String {
    exp.root.file_name().map_or_else(
        || "issgeo".to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// A STAC Item per accepted frame with a footprint and a rectified COG
/// (assets: the first and, when made, second georeferencing, their map
/// products, the GCP VRT, `.points`, the comparison PNG), and the
/// Collection over them (extent, item links, the GeoPackage and mosaic as
/// assets). Items of frames no longer accepted, and a collection with no
/// item, are removed. Every link and href is relative.
fn write_stac(exp: &Experiment, rows: &[FrameGis]) -> Result<(Option<PathBuf>, Vec<PathBuf>)> {
    let cid = collection_id(exp);
    let geo2 = crate::pipeline::refine::geo2_dir(exp);
    let mut items = Vec::new();
    let (mut bbox, mut t0, mut t1) = ([f64::MAX, f64::MAX, f64::MIN, f64::MIN], None, None);
    for r in rows {
        let path = item_path(exp, &r.id);
        let rect = exp.geo_dir().join(format!("{}_rect.tif", r.id));
        let (Some(time), true, true, true) = (
            r.time_utc,
            stac_accepted(exp, r),
            !r.footprint.is_empty(),
            rect.is_file(),
        ) else {
            remove_if_present(&path)?;
            continue;
        };
        let (mut w, mut s, mut e, mut n) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in &r.footprint {
            w = w.min(p.0);
            e = e.max(p.0);
            s = s.min(p.1);
            n = n.max(p.1);
        }
        bbox = [
            bbox[0].min(w),
            bbox[1].min(s),
            bbox[2].max(e),
            bbox[3].max(n),
        ];
        t0 = Some(t0.map_or(time, |t: DateTime<Utc>| t.min(time)));
        t1 = Some(t1.map_or(time, |t: DateTime<Utc>| t.max(time)));
        let st = r.status.as_ref();
        let mut props = serde_json::Map::new();
        props.insert("datetime".into(), json!(rfc3339(time)));
        props.insert("platform".into(), json!("ISS"));
        if let Some(m) = &r.camera_model {
            props.insert("instruments".into(), json!([m]));
        }
        if let Some(g) = st
            .and_then(|s| s.metrics.get("gsd_m"))
            .filter(|g| g.is_finite())
        {
            props.insert("gsd".into(), json!(g));
        }
        if let Some(pf) = proj_fields(&rect) {
            props.extend(pf);
        }
        props.insert("issgeo:version".into(), json!(VERSION));
        if let Some(s) = st {
            props.insert(
                "issgeo:state".into(),
                json!(crate::export::scene::state_name(s.state)),
            );
            props.insert("issgeo:stage".into(), json!(s.stage));
            if let Some(reason) = &s.reason {
                props.insert("issgeo:reason".into(), json!(reason));
            }
            let m: BTreeMap<&str, Json> = s
                .metrics
                .iter()
                .filter(|(k, v)| k.as_str() != "skipped" && v.is_finite())
                .map(|(k, v)| (k.as_str(), json!(v)))
                .collect();
            props.insert("issgeo:metrics".into(), json!(m));
        }
        let mut assets = serde_json::Map::new();
        assets.insert(
            "rect".into(),
            asset(
                exp,
                &rect,
                COG_MEDIA_TYPE,
                &["data"],
                "rectified frame, first georeferencing (EPSG:4326)",
            ),
        );
        let candidates = [
            (
                "map",
                crate::georef::map_path(&exp.geo_dir(), &r.id),
                COG_MEDIA_TYPE,
                "data",
                "map product ([georef] crs, resolution_m), first georeferencing",
            ),
            (
                "rect_refined",
                geo2.join(format!("{}_rect.tif", r.id)),
                COG_MEDIA_TYPE,
                "data",
                "rectified frame, second georeferencing after the VIIRS refinement (EPSG:4326)",
            ),
            (
                "map_refined",
                crate::georef::map_path(&geo2, &r.id),
                COG_MEDIA_TYPE,
                "data",
                "map product, second georeferencing",
            ),
            (
                "gcp_vrt",
                exp.geo_dir().join(format!("{}.vrt", r.id)),
                "application/xml",
                "metadata",
                "GDAL VRT over the photo with the GCPs (gdalwarp -tps)",
            ),
            (
                "gcps",
                exp.points(&r.fid),
                "text/csv",
                "metadata",
                "QGIS .points GCPs with leave-one-out residuals",
            ),
            (
                "overview",
                exp.geo_dir().join(format!("{}_compare.png", r.id)),
                "image/png",
                "overview",
                "photo with its GCPs beside the rectified frame",
            ),
        ];
        for (key, p, media, role, title) in candidates {
            if p.is_file() {
                assets.insert(key.into(), asset(exp, &p, media, &[role], title));
            }
        }
        let item = json!({
            "type": "Feature",
            "stac_version": "1.0.0",
            "stac_extensions": [PROJ_EXTENSION],
            "id": r.id,
            "collection": cid,
            "geometry": {
                "type": "Polygon",
                "coordinates": [r.footprint.iter().map(|p| [p.0, p.1]).collect::<Vec<_>>()],
            },
            "bbox": [w, s, e, n],
            "properties": props,
            "links": [
                {"rel": "collection", "href": "./collection.json", "type": "application/json"},
                {"rel": "parent", "href": "./collection.json", "type": "application/json"},
                {"rel": "root", "href": "./collection.json", "type": "application/json"},
            ],
            "assets": assets,
        });
        write_json(&path, &item)?;
        items.push(path);
    }
    let cpath = collection_path(exp);
    let (Some(t0), Some(t1)) = (t0, t1) else {
        remove_if_present(&cpath)?;
        return Ok((None, items));
    };
    let mut links =
        vec![json!({"rel": "root", "href": "./collection.json", "type": "application/json"})];
    for p in &items {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        links.push(
            json!({"rel": "item", "href": format!("./{name}"), "type": "application/geo+json"}),
        );
    }
    let mut assets = serde_json::Map::new();
    for (key, p, media, role, title) in [
        (
            "geopackage",
            gpkg_path(exp),
            "application/geopackage+sqlite3",
            "metadata",
            "footprints, ground track and GCPs",
        ),
        (
            "mosaic",
            exp.geo_dir().join("mosaic_cog.tif"),
            COG_MEDIA_TYPE,
            "data",
            "mosaic of the accepted frames",
        ),
        (
            "mosaic_vrt",
            exp.geo_dir().join("mosaic.vrt"),
            "application/xml",
            "data",
            "GDAL VRT mosaic of the accepted frames",
        ),
    ] {
        if p.is_file() {
            assets.insert(key.into(), asset(exp, &p, media, &[role], title));
        }
    }
    let collection = json!({
        "type": "Collection",
        "stac_version": "1.0.0",
        "stac_extensions": [],
        "id": cid,
        "title": format!("issgeo experiment {cid}"),
        "description": "Nighttime photographs taken from the ISS, georeferenced by issgeo.",
        "license": "various",
        "extent": {
            "spatial": {"bbox": [bbox]},
            "temporal": {"interval": [[rfc3339(t0), rfc3339(t1)]]},
        },
        "links": links,
        "assets": assets,
    });
    write_json(&cpath, &collection)?;
    Ok((Some(cpath), items))
}

/// The frame status the stages record, plus `extra` metrics, as the QC
/// state a GeoTIFF written now carries.
pub fn status_for_tags(
    previous: Option<&FrameStatus>,
    stage: &str,
    extra: &[(&str, f64)],
) -> FrameStatus {
    let mut s = previous.cloned().unwrap_or_else(|| FrameStatus::ok(stage));
    s.stage = stage.to_string();
    for (k, v) in extra {
        s.metrics.insert((*k).to_string(), *v);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The report's fixture (frames 1 ok, 2 low-confidence, 3 missing, 4
    /// rejected; `.points` of 20 GCPs for 1, 2, 4; a 3-point track) with
    /// rectified COGs for frames 1 and 2 and a map product for 1.
    fn experiment(root: &Path) -> (Experiment, Vec<Frame>, StatusFile) {
        let (exp, frames, status) = crate::report::tests::fixture(root);
        for (n, lon0) in [(1u64, 2.6), (2, 3.2)] {
            let id = format!("ISS999-E-00000{n}");
            let rgba = vec![128u8; 60 * 40 * 4];
            crate::io::cog::write_cog_rgba(
                &exp.geo_dir().join(format!("{id}_rect.tif")),
                &crate::io::cog::CogFrame {
                    width: 60,
                    height: 40,
                    rgba: &rgba,
                    geotransform: [lon0, 0.025, 0.0, 48.9, 0.0, -0.025],
                    crs: "EPSG:4326",
                    metadata: &[],
                    options: &[],
                },
            )
            .unwrap();
        }
        std::fs::write(
            exp.geo_dir().join("ISS999-E-000001_map.tif"),
            b"not checked here",
        )
        .unwrap();
        (exp, frames, status)
    }

    /// Every asset and link href of a STAC document, resolved from `dir`.
    fn hrefs(v: &Json) -> Vec<String> {
        let mut out: Vec<String> = v["assets"]
            .as_object()
            .unwrap()
            .values()
            .map(|a| a["href"].as_str().unwrap().to_string())
            .collect();
        out.extend(
            v["links"]
                .as_array()
                .unwrap()
                .iter()
                .map(|l| l["href"].as_str().unwrap().to_string()),
        );
        out
    }

    #[test]
    fn geopackage_layers_and_stac_items_resolve() {
        let dir = tempfile::tempdir().unwrap();
        let (exp, frames, status) = experiment(dir.path());
        let s = write_gis(&exp, &frames, &status).unwrap();
        // OGR reads the layers back with the expected counts: footprints
        // of the 3 frames with GCPs, one track line of 3 points, 60 GCPs.
        let gpkg = s.gpkg.clone().unwrap();
        let layers = crate::io::gpkg::layer_counts(&gpkg).unwrap();
        let names: Vec<(&str, &str, u64)> = layers
            .iter()
            .map(|(n, k, c)| (n.as_str(), k.as_str(), *c))
            .collect();
        assert_eq!(
            names,
            vec![
                ("frames", "POLYGON", 3),
                ("track", "LINESTRING", 1),
                ("track_points", "POINT", 3),
                ("gcps", "POINT", 60)
            ]
        );
        assert_eq!(s.gpkg_counts, [3, 1, 3, 60]);
        let states = crate::io::gpkg::field_text(&gpkg, "frames", "state").unwrap();
        assert_eq!(states, ["ok", "low_confidence", "rejected"]);
        let enabled = crate::io::gpkg::field_text(&gpkg, "gcps", "enabled").unwrap();
        assert!(enabled.iter().all(|e| e == "1"));
        let times = crate::io::gpkg::field_text(&gpkg, "track_points", "time_utc").unwrap();
        assert!(times[0].starts_with("2022/03/01 02:00:02"), "{times:?}");

        // STAC: only the ok frame is accepted (mosaic_low_confidence = false).
        assert_eq!(s.items, vec![item_path(&exp, "ISS999-E-000001")]);
        let geo = exp.geo_dir();
        let item: Json =
            serde_json::from_str(&std::fs::read_to_string(&s.items[0]).unwrap()).unwrap();
        assert_eq!(item["type"], "Feature");
        assert_eq!(item["stac_version"], "1.0.0");
        assert_eq!(item["properties"]["datetime"], "2022-03-01T02:00:02Z");
        assert_eq!(item["properties"]["proj:epsg"], 4326);
        assert_eq!(item["properties"]["proj:shape"], json!([40, 60]));
        assert_eq!(item["properties"]["issgeo:state"], "ok");
        assert_eq!(item["assets"]["rect"]["type"], COG_MEDIA_TYPE);
        assert_eq!(item["assets"]["rect"]["roles"], json!(["data"]));
        assert!(item["assets"]["map"].is_object());
        assert_eq!(
            item["assets"]["gcps"]["href"],
            "../gcps/ISS999-E-000001.points"
        );
        // bbox = the footprint's: GCPs at lon 2.6..3.6, lat 48..48.75.
        let bbox: Vec<f64> = serde_json::from_value(item["bbox"].clone()).unwrap();
        for (got, want) in bbox.iter().zip([2.6, 48.0, 3.6, 48.75]) {
            assert!((got - want).abs() < 1e-9, "{bbox:?}");
        }
        let ring = item["geometry"]["coordinates"][0].as_array().unwrap();
        assert_eq!(ring.first(), ring.last(), "closed ring");
        let collection: Json =
            serde_json::from_str(&std::fs::read_to_string(s.collection.as_ref().unwrap()).unwrap())
                .unwrap();
        assert_eq!(collection["type"], "Collection");
        assert_eq!(
            collection["extent"]["temporal"]["interval"][0][0],
            "2022-03-01T02:00:02Z"
        );
        for doc in [&item, &collection] {
            for h in hrefs(doc) {
                assert!(!h.starts_with('/'), "relative: {h}");
                assert!(geo.join(&h).is_file(), "{h} resolves from geo/");
            }
        }
        // The same inputs give the same bytes (the GeoPackage included).
        let before: Vec<Vec<u8>> = [&gpkg, &s.items[0], s.collection.as_ref().unwrap()]
            .iter()
            .map(|p| std::fs::read(p).unwrap())
            .collect();
        let again = write_gis(&exp, &frames, &status).unwrap();
        let after: Vec<Vec<u8>> = [&gpkg, &again.items[0], again.collection.as_ref().unwrap()]
            .iter()
            .map(|p| std::fs::read(p).unwrap())
            .collect();
        assert!(before == after);
        // A track that cannot be read: empty track layers and a note.
        let track = std::fs::read_to_string(exp.track_csv()).unwrap();
        std::fs::write(exp.track_csv(), track.replace(",420.0,", ",oops,")).unwrap();
        let bad = write_gis(&exp, &frames, &status).unwrap();
        assert_eq!(bad.gpkg_counts, [3, 0, 0, 60]);
        assert!(
            bad.notes[0].contains("track.csv") && bad.notes[0].contains("alt_km"),
            "{:?}",
            bad.notes
        );
        // A frame no longer accepted loses its item; none left: no collection.
        let mut none = status.clone();
        none.frames.get_mut("ISS999-E-000001").unwrap().state =
            crate::pipeline::layout::FrameState::Rejected;
        let s = write_gis(&exp, &frames, &none).unwrap();
        assert!(s.items.is_empty() && s.collection.is_none());
        assert!(!item_path(&exp, "ISS999-E-000001").exists());
        assert!(!collection_path(&exp).exists());
    }

    #[test]
    fn a_bad_track_is_an_error_naming_the_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("track.csv");
        std::fs::write(
            &p,
            format!(
                "{}\n2022-03-01T02:00:00Z,48,oops,420,0,0,0\n",
                crate::orbit::track::TRACK_CSV_HEADER
            ),
        )
        .unwrap();
        let e = read_track(&p).unwrap_err().to_string();
        assert!(
            e.contains("track.csv") && e.contains("line 2") && e.contains("lon_deg"),
            "{e}"
        );
    }
}
