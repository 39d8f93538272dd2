//! QGIS georeferencer `.points` files (DESIGN §4).
//!
//! Layout: a first line `#CRS: ` + the CRS (WKT or `EPSG:4326`), then the
//! header `mapX,mapY,sourceX,sourceY,enable,dX,dY,residual`, then one row
//! per GCP: mapX = longitude, mapY = latitude (degrees), sourceX = column,
//! **sourceY = −row** (QGIS's convention), enable 1/0, dX/dY/residual in
//! pixels. `_corrected.points` files add columns (`u,v,flag`); any extra
//! column is kept as text.
//!
//! Reading is by column *name* (case-insensitive; `pixelX`/`pixelY` of
//! older QGIS versions are accepted for sourceX/sourceY), comma or tab
//! delimited. mapX, mapY, sourceX and sourceY are required; enable
//! defaults to 1 and dX, dY, residual to 0 when their columns are absent.
//! A file without a `#CRS:` line (older QGIS) is read as EPSG:4326, with
//! its map coordinates checked to be degrees; a CRS other than WGS 84
//! geographic is an error that names it.
//!
//! **Duplicates**: two rows with the same source pixel *and* the same map
//! point are merged (the first is kept, the pair of line numbers is
//! reported in [`PointsFile::merged`]); two rows that share only one of
//! them contradict each other (one pixel in two places, or two pixels on
//! one point, which makes a ground → image spline singular) and are an
//! error naming both lines. Comparisons are exact on the parsed values.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use crate::warp::Gcp;
use crate::{Error, Result};

/// EPSG:4326 as WKT2:2019, the way QGIS writes it after `#CRS: `.
pub const WGS84_WKT: &str = concat!(
    r#"GEOGCRS["WGS 84",DATUM["World Geodetic System 1984",ELLIPSOID["WGS 84",6378137,298.257223563,"#,
    r#"LENGTHUNIT["metre",1]]],PRIMEM["Greenwich",0,ANGLEUNIT["degree",0.0174532925199433]],"#,
    r#"CS[ellipsoidal,2],AXIS["geodetic latitude (Lat)",north,ORDER[1],ANGLEUNIT["degree",0.0174532925199433]],"#,
    r#"AXIS["geodetic longitude (Lon)",east,ORDER[2],ANGLEUNIT["degree",0.0174532925199433]],"#,
    r#"USAGE[SCOPE["Horizontal component of 3D system."],AREA["World."],BBOX[-90,-180,90,180]],"#,
    r#"ID["EPSG",4326]]"#
);

/// The standard columns, in the order they are written.
pub const COLUMNS: [&str; 8] = [
    "mapX", "mapY", "sourceX", "sourceY", "enable", "dX", "dY", "residual",
];

/// One GCP row.
#[derive(Clone, Debug, PartialEq)]
pub struct PointsRow {
    /// Longitude, degrees.
    pub map_x: f64,
    /// Latitude, degrees.
    pub map_y: f64,
    /// Column, px (continuous, centres at +0.5).
    pub source_x: f64,
    /// Minus the row, px (QGIS's convention).
    pub source_y: f64,
    pub enable: bool,
    /// Residuals in px along sourceX and sourceY, and their length.
    pub dx: f64,
    pub dy: f64,
    pub residual: f64,
    /// Values of [`PointsFile::extra_columns`], as text.
    pub extra: Vec<String>,
    /// 1-based line of the file the row was read from (0 if built in memory).
    pub line: usize,
}

impl PointsRow {
    /// A row for `g` with residuals `(dx, dy)` px along sourceX and sourceY.
    pub fn from_gcp(g: &Gcp, enable: bool, dx: f64, dy: f64) -> PointsRow {
        PointsRow {
            map_x: g.lon_deg,
            map_y: g.lat_deg,
            source_x: g.pixel,
            // No "-0" in the file for row 0.
            source_y: if g.line == 0.0 { 0.0 } else { -g.line },
            enable,
            dx,
            dy,
            residual: dx.hypot(dy),
            extra: Vec::new(),
            line: 0,
        }
    }

    /// The GCP of this row (line = −sourceY).
    pub fn gcp(&self) -> Gcp {
        Gcp {
            pixel: self.source_x,
            line: -self.source_y,
            lon_deg: self.map_x,
            lat_deg: self.map_y,
        }
    }
}

/// A `.points` file.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct PointsFile {
    /// The CRS text after `#CRS: ` (None when the file had no CRS line).
    /// The writer writes [`WGS84_WKT`] when it is None.
    pub crs: Option<String>,
    /// Names of the columns after the standard ones.
    pub extra_columns: Vec<String>,
    pub rows: Vec<PointsRow>,
    /// `(kept line, dropped line)` of merged duplicate rows (reading only).
    pub merged: Vec<(usize, usize)>,
}

impl PointsFile {
    /// The enabled rows as GCPs.
    pub fn enabled_gcps(&self) -> Vec<Gcp> {
        self.rows
            .iter()
            .filter(|r| r.enable)
            .map(|r| r.gcp())
            .collect()
    }
}

/// Shortest text that parses back to the same f64 (Rust's `Display` never
/// uses exponents, which every CSV reader accepts).
fn num(v: f64) -> String {
    if v == 0.0 {
        "0".to_string()
    } else {
        format!("{v}")
    }
}

/// The file's text (see the module docs for the layout).
pub fn format_points(file: &PointsFile) -> Result<String> {
    let mut s = String::new();
    let crs = file.crs.as_deref().unwrap_or(WGS84_WKT);
    if crs.contains('\n') || crs.contains('\r') {
        return Err(Error::param(
            "crs",
            "a CRS for a .points file must fit on one line",
        ));
    }
    if let Err(m) = check_crs(crs) {
        return Err(Error::param("crs", m));
    }
    let _ = writeln!(s, "#CRS: {crs}");
    let mut header: Vec<&str> = COLUMNS.to_vec();
    header.extend(file.extra_columns.iter().map(|c| c.as_str()));
    let _ = writeln!(s, "{}", header.join(","));
    for (i, r) in file.rows.iter().enumerate() {
        let vals = [
            r.map_x, r.map_y, r.source_x, r.source_y, r.dx, r.dy, r.residual,
        ];
        if let Some(v) = vals.iter().find(|v| !v.is_finite()) {
            return Err(Error::param(
                "points",
                format!("row {i} has a non-finite value {v}; a .points file cannot hold it"),
            ));
        }
        if r.extra.len() != file.extra_columns.len()
            || r.extra.iter().any(|e| e.contains([',', '\t', '\n', '\r']))
        {
            return Err(Error::param(
                "points",
                format!(
                    "row {i}: {} extra values for {} extra columns, or a value with a delimiter",
                    r.extra.len(),
                    file.extra_columns.len()
                ),
            ));
        }
        let _ = write!(
            s,
            "{},{},{},{},{},{},{},{}",
            num(r.map_x),
            num(r.map_y),
            num(r.source_x),
            num(r.source_y),
            u8::from(r.enable),
            num(r.dx),
            num(r.dy),
            num(r.residual)
        );
        for e in &r.extra {
            let _ = write!(s, ",{e}");
        }
        s.push('\n');
    }
    Ok(s)
}

/// Writes `file` to `path` atomically (temporary file, then rename).
pub fn write_points(path: &Path, file: &PointsFile) -> Result<()> {
    let text = format_points(file)?;
    crate::io::write_bytes_atomic(path, text.as_bytes())
}

/// Reads a `.points` file (see the module docs for what is accepted).
pub fn read_points(path: &Path) -> Result<PointsFile> {
    let text = crate::Limits::default().read_text(path)?;
    parse_points(&text, path)
}

/// Whether `crs` is WGS 84 geographic; the error text names what it is.
pub fn check_crs(crs: &str) -> std::result::Result<(), String> {
    let c = crs.trim();
    let up = c.to_ascii_uppercase();
    let compact: String = up.chars().filter(|ch| !ch.is_whitespace()).collect();
    if [
        "EPSG:4326",
        "WGS84",
        "OGC:CRS84",
        "CRS84",
        "URN:OGC:DEF:CRS:EPSG::4326",
    ]
    .contains(&compact.as_str())
    {
        return Ok(());
    }
    let first_quoted = || c.split('"').nth(1).unwrap_or("").to_string();
    let wkt_kind = [
        "GEOGCRS[",
        "GEOGCS[",
        "GEODCRS[",
        "GEOGRAPHICCRS[",
        "GEODETICCRS[",
    ]
    .iter()
    .any(|k| compact.starts_with(k));
    if wkt_kind {
        let name = first_quoted();
        let n = name.to_ascii_uppercase();
        let epsg_4326 = compact.ends_with("ID[\"EPSG\",4326]]")
            || compact.ends_with("AUTHORITY[\"EPSG\",\"4326\"]]");
        if n == "WGS 84" || n == "WGS84" || epsg_4326 {
            return Ok(());
        }
        return Err(format!(
            "the CRS is \"{name}\", a geographic CRS other than WGS 84 (EPSG:4326)"
        ));
    }
    if up.contains("+PROJ=LONGLAT") || up.contains("+PROJ=LATLONG") {
        if up.contains("+DATUM=WGS84") || up.contains("+ELLPS=WGS84") {
            return Ok(());
        }
        return Err(format!("the CRS \"{c}\" is geographic but not on WGS 84"));
    }
    let what = if c.contains('[') {
        let kind = c.split('[').next().unwrap_or("");
        format!("{kind} \"{}\"", first_quoted())
    } else {
        format!("\"{}\"", c.chars().take(80).collect::<String>())
    };
    Err(format!(
        "the CRS is {what}, not WGS 84 geographic (EPSG:4326); reproject the GCPs first"
    ))
}

/// Parses the text of a `.points` file; `path` names it in errors.
pub fn parse_points(text: &str, path: &Path) -> Result<PointsFile> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text
        .split('\n')
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty());
    let at = |line: usize, msg: String| Error::decode_at(path, format!("line {line}"), msg);
    let mut crs = None;
    let (header_line, header) = loop {
        let Some((n, l)) = lines.next() else {
            return Err(Error::decode(
                path,
                "empty .points file: no header and no GCPs",
            ));
        };
        let t = l.trim();
        if let Some(rest) = t.strip_prefix("#CRS:") {
            let c = rest.trim().to_string();
            check_crs(&c).map_err(|m| at(n, m))?;
            crs = Some(c);
        } else if !t.starts_with('#') {
            break (n, l);
        }
    };
    let delim = if header.contains('\t') { '\t' } else { ',' };
    let names: Vec<String> = header.split(delim).map(|s| s.trim().to_string()).collect();
    let find = |aliases: &[&str]| -> std::result::Result<Option<usize>, Error> {
        let hits: Vec<usize> = names
            .iter()
            .enumerate()
            .filter(|(_, n)| aliases.iter().any(|a| n.eq_ignore_ascii_case(a)))
            .map(|(i, _)| i)
            .collect();
        match hits.len() {
            0 => Ok(None),
            1 => Ok(Some(hits[0])),
            _ => Err(at(
                header_line,
                format!("column {} appears {} times", aliases[0], hits.len()),
            )),
        }
    };
    let col = [
        find(&["mapX"])?,
        find(&["mapY"])?,
        find(&["sourceX", "pixelX"])?,
        find(&["sourceY", "pixelY"])?,
        find(&["enable"])?,
        find(&["dX"])?,
        find(&["dY"])?,
        find(&["residual"])?,
    ];
    let missing: Vec<&str> = (0..4)
        .filter(|&k| col[k].is_none())
        .map(|k| COLUMNS[k])
        .collect();
    if !missing.is_empty() {
        return Err(at(
            header_line,
            format!(
                "missing column(s) {} in the header \"{}\" (need mapX, mapY, sourceX, sourceY)",
                missing.join(", "),
                header.trim()
            ),
        ));
    }
    let known: Vec<usize> = col.iter().flatten().copied().collect();
    let extra_idx: Vec<usize> = (0..names.len()).filter(|i| !known.contains(i)).collect();
    let extra_columns: Vec<String> = extra_idx.iter().map(|&i| names[i].clone()).collect();
    let mut rows = Vec::new();
    let mut merged = Vec::new();
    let mut by_source: HashMap<(u64, u64), usize> = HashMap::new();
    let mut by_map: HashMap<(u64, u64), usize> = HashMap::new();
    for (n, l) in lines {
        if l.trim_start().starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = l.split(delim).map(|s| s.trim()).collect();
        if fields.len() != names.len() {
            return Err(at(
                n,
                format!("{} fields for {} columns", fields.len(), names.len()),
            ));
        }
        let value = |k: usize, default: f64| -> Result<f64> {
            let Some(i) = col[k] else { return Ok(default) };
            let v: f64 = fields[i].parse().map_err(|_| {
                at(
                    n,
                    format!("{} = \"{}\" is not a number", names[i], fields[i]),
                )
            })?;
            if !v.is_finite() {
                return Err(at(
                    n,
                    format!("{} = {} is not a finite number", names[i], fields[i]),
                ));
            }
            Ok(v)
        };
        let (map_x, map_y) = (value(0, 0.0)?, value(1, 0.0)?);
        let (source_x, source_y) = (value(2, 0.0)?, value(3, 0.0)?);
        let enable = match col[4] {
            None => true,
            Some(i) => match fields[i].to_ascii_lowercase().as_str() {
                "1" | "true" => true,
                "0" | "false" => false,
                other => return Err(at(n, format!("enable = \"{other}\" is not 1 or 0"))),
            },
        };
        if !(map_y.abs() <= 90.0 && map_x.abs() <= 360.0) {
            return Err(at(
                n,
                format!(
                    "map point ({map_x}, {map_y}) is not a longitude/latitude in degrees (a projected CRS?)"
                ),
            ));
        }
        let (dx, dy, residual) = (value(5, 0.0)?, value(6, 0.0)?, value(7, 0.0)?);
        let canon = |v: f64| if v == 0.0 { 0.0f64 } else { v }.to_bits();
        let ks = (canon(source_x), canon(source_y));
        let km = (canon(map_x), canon(map_y));
        match (by_source.get(&ks).copied(), by_map.get(&km).copied()) {
            (Some(a), Some(b)) if a == b => {
                merged.push((a, n));
                continue;
            }
            (Some(a), _) => {
                return Err(at(
                    n,
                    format!(
                        "source pixel ({source_x}, {source_y}) also on line {a}, with a different map point"
                    ),
                ));
            }
            (None, Some(b)) => {
                return Err(at(
                    n,
                    format!(
                        "map point ({map_x}, {map_y}) also on line {b}, with a different source pixel"
                    ),
                ));
            }
            (None, None) => {}
        }
        by_source.insert(ks, n);
        by_map.insert(km, n);
        rows.push(PointsRow {
            map_x,
            map_y,
            source_x,
            source_y,
            enable,
            dx,
            dy,
            residual,
            extra: extra_idx.iter().map(|&i| fields[i].to_string()).collect(),
            line: n,
        });
    }
    if rows.is_empty() {
        return Err(Error::decode_at(
            path,
            format!("line {header_line}"),
            "the .points file has a header but no GCP rows",
        ));
    }
    Ok(PointsFile {
        crs,
        extra_columns,
        rows,
        merged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PointsFile {
        let r = crate::testing::uniform_f64(400, 21);
        let rows = (0..100)
            .map(|i| {
                let g = Gcp {
                    pixel: r[4 * i] * 4256.0,
                    line: if i == 0 { 0.0 } else { r[4 * i + 1] * 2832.0 },
                    lon_deg: -75.0 + r[4 * i + 2] * 10.0,
                    lat_deg: 38.0 + r[4 * i + 3] * 5.0,
                };
                let mut row =
                    PointsRow::from_gcp(&g, i % 7 != 0, 0.25 * r[i] - 0.1, -0.3 * r[i + 1]);
                row.extra = vec![
                    format!("{}", r[i + 2]),
                    "0.5".into(),
                    ["corrected", "outside", "noflow"][i % 3].into(),
                ];
                row
            })
            .collect();
        PointsFile {
            crs: None,
            extra_columns: vec!["u".into(), "v".into(), "flag".into()],
            rows,
            merged: vec![],
        }
    }

    #[test]
    fn round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.points");
        let file = sample();
        write_points(&path, &file).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("#CRS: GEOGCRS[\"WGS 84\""));
        assert_eq!(
            text.lines().nth(1).unwrap(),
            "mapX,mapY,sourceX,sourceY,enable,dX,dY,residual,u,v,flag"
        );
        assert!(!text.contains("-0,"), "row 0 writes sourceY 0, not -0");
        let back = read_points(&path).unwrap();
        assert_eq!(back.crs.as_deref(), Some(WGS84_WKT));
        assert_eq!(back.extra_columns, file.extra_columns);
        assert_eq!(back.rows.len(), 100);
        for (a, b) in file.rows.iter().zip(&back.rows) {
            assert_eq!(
                PointsRow {
                    line: b.line,
                    ..a.clone()
                },
                *b
            );
            assert_eq!(a.gcp(), b.gcp());
        }
        // sourceY = −row.
        assert_eq!(back.rows[5].source_y, -file.rows[5].gcp().line);
        assert!(back.rows[5].source_y < 0.0);
    }

    /// Written by hand from the QGIS 3 georeferencer's format: WKT2 CRS
    /// line, standard header, QGIS's number formatting.
    #[test]
    fn reads_a_qgis_georeferencer_file() {
        let path = crate::testing::repo_data("gcp/qgis_georeferencer.points");
        let f = read_points(&path).unwrap();
        assert!(f.crs.as_deref().unwrap().contains("ID[\"EPSG\",4326]"));
        assert_eq!(f.rows.len(), 6);
        assert!(f.extra_columns.is_empty());
        let r = &f.rows[0];
        assert_eq!((r.map_x, r.map_y), (-3.70379, 40.41678));
        assert_eq!((r.source_x, r.source_y), (1523.25, -987.5));
        assert_eq!(r.gcp().line, 987.5);
        assert!(r.enable && !f.rows[4].enable);
        assert!((r.residual - r.dx.hypot(r.dy)).abs() < 1e-3);
        assert_eq!(r.line, 3);
    }

    #[test]
    fn columns_are_found_by_name_in_any_order_and_with_tabs() {
        let text = "#CRS: EPSG:4326\nenable\tsourceY\tflag\tmapY\tsourceX\tmapX\n1\t-10.5\tok\t45.0\t20.5\t7.25\n0\t-30.5\tno\t45.5\t40.5\t7.75\n";
        let f = parse_points(text, Path::new("t.points")).unwrap();
        assert_eq!(f.extra_columns, vec!["flag".to_string()]);
        assert_eq!(
            f.rows[1].gcp(),
            Gcp {
                pixel: 40.5,
                line: 30.5,
                lon_deg: 7.75,
                lat_deg: 45.5
            }
        );
        assert!(!f.rows[1].enable && f.rows[1].dx == 0.0);
        assert_eq!(f.rows[0].extra, vec!["ok".to_string()]);
        // Older QGIS: no CRS line, pixelX/pixelY.
        let old = "mapX,mapY,pixelX,pixelY,enable\n7.25,45,20.5,-10.5,1\n";
        let f = parse_points(old, Path::new("old.points")).unwrap();
        assert_eq!(f.crs, None);
        assert_eq!(f.rows[0].gcp().pixel, 20.5);
    }

    #[test]
    fn bad_files_name_file_and_line() {
        let p = Path::new("bad.points");
        let err = |t: &str| parse_points(t, p).unwrap_err().to_string();
        let h = "#CRS: EPSG:4326\nmapX,mapY,sourceX,sourceY,enable,dX,dY,residual\n";
        let e = err(&format!("{h}1,2,3,-4,1,0,0,0\n1,2.5,NaN,-4,1,0,0,0\n"));
        assert!(
            e.contains("bad.points") && e.contains("line 4") && e.contains("sourceX"),
            "{e}"
        );
        let e = err(&format!("{h}1,2,3,-4,1,0,inf,0\n"));
        assert!(e.contains("line 3") && e.contains("dY"), "{e}");
        let e = err("#CRS: EPSG:4326\nmapX,mapY,sourceX,enable\n1,2,3,1\n");
        assert!(
            e.contains("line 2") && e.contains("missing column(s) sourceY"),
            "{e}"
        );
        let e = err("#CRS: EPSG:32633\nmapX,mapY,sourceX,sourceY\n1,2,3,4\n");
        assert!(e.contains("line 1") && e.contains("EPSG:32633"), "{e}");
        let e = err(r#"#CRS: PROJCRS["WGS 84 / UTM zone 33N",BASEGEOGCRS["WGS 84"]]"#);
        assert!(
            e.contains("WGS 84 / UTM zone 33N") && e.contains("PROJCRS"),
            "{e}"
        );
        let e = err(r#"#CRS: GEOGCRS["NAD83",DATUM["North American Datum 1983"]]"#);
        assert!(e.contains("NAD83"), "{e}");
        assert!(err("").contains("empty"));
        assert!(err(h).contains("no GCP rows"));
        let e = err(&format!("{h}1,2,3,-4,1,0,0,0\n5,6,3,-4,1,0,0,0\n"));
        assert!(
            e.contains("line 4") && e.contains("line 3") && e.contains("source pixel"),
            "{e}"
        );
        let e = err(&format!("{h}1,2,3,-4,1,0,0,0\n1,2,7,-8,1,0,0,0\n"));
        assert!(
            e.contains("line 4") && e.contains("line 3") && e.contains("map point"),
            "{e}"
        );
        let e = err(&format!("{h}500000,4000000,3,-4,1,0,0,0\n"));
        assert!(e.contains("line 3") && e.contains("projected"), "{e}");
        let e = err(&format!("{h}1,2,3,-4,1,0,0\n"));
        assert!(e.contains("line 3") && e.contains("7 fields for 8"), "{e}");
        // Identical rows are merged and reported.
        let f = parse_points(&format!("{h}1,2,3,-4,1,0,0,0\n\n1,2,3,-4,1,0,0,0\n"), p).unwrap();
        assert_eq!(f.rows.len(), 1);
        assert_eq!(f.merged, vec![(3, 5)]);
        // The error type names the file for a missing one too.
        let e = read_points(Path::new("/nonexistent/x.points"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/x.points"), "{e}");
    }

    #[test]
    fn crs_rules() {
        assert!(check_crs("EPSG:4326").is_ok());
        assert!(check_crs(WGS84_WKT).is_ok());
        assert!(check_crs(r#"GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563]],AUTHORITY["EPSG","4326"]]"#).is_ok());
        assert!(check_crs("+proj=longlat +datum=WGS84 +no_defs").is_ok());
        assert!(check_crs("EPSG:3857").unwrap_err().contains("EPSG:3857"));
    }
}
