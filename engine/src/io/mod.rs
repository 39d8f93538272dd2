//! Input and output: the only module that touches GDAL.
//!
//! **Architecture invariant:** no other module imports `gdal`; they call the
//! functions here with plain buffers.
//! Every writer is atomic: it writes `<name>.tmp-<pid>` beside the target and
//! renames it into place only when the whole file has been written and closed,
//! so a crash never leaves a half-written file under the final name.

pub mod atomic;
pub mod cog;
pub mod crs;
pub mod dem;
pub mod gpkg;
pub mod mosaic;
pub mod raster;
pub mod refbuild;
pub mod reference;
pub mod vrt;

pub use atomic::{sweep_stale_temps, temp_path_for, write_atomic, write_bytes_atomic};
pub use raster::{
    GeoTransform, Raster, read_raster, write_geotiff_f32, write_geotiff_f64,
    write_geotiff_f64_nodata, write_geotiff_rgba, write_geotiff_u8,
};
pub use vrt::{GeolocLayout, write_gcp_vrt, write_geolocation};

/// The index of each of `names` in a CSV `header` line (comma separated,
/// trimmed) of the file at `path`; a missing header or column is a decode
/// error naming the file and the column.
pub fn csv_columns<const N: usize>(
    path: &std::path::Path,
    header: Option<&str>,
    names: [&str; N],
) -> crate::Result<[usize; N]> {
    let header = header.ok_or_else(|| crate::Error::decode(path, "empty file"))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut out = [0usize; N];
    for (o, name) in out.iter_mut().zip(names) {
        *o = cols.iter().position(|c| *c == name).ok_or_else(|| {
            crate::Error::decode_at(path, "line 1", format!("no column '{name}'"))
        })?;
    }
    Ok(out)
}
