//! Input and output: the only module that touches GDAL.
//!
//! **Architecture invariant:** no other module imports `gdal`; they call the
//! functions here with plain buffers.
//! Every writer is atomic: it writes `<name>.tmp-<pid>` beside the target and
//! renames it into place only when the whole file has been written and closed,
//! so a crash never leaves a half-written file under the final name.

pub mod atomic;
pub mod dem;
pub mod mosaic;
pub mod raster;
pub mod vrt;

pub use atomic::{sweep_stale_temps, temp_path_for, write_atomic, write_bytes_atomic};
pub use raster::{
    GeoTransform, LonLatWindow, Raster, read_lonlat_window, read_raster, write_geotiff_f32,
    write_geotiff_f64, write_geotiff_f64_nodata, write_geotiff_rgba, write_geotiff_u8,
};
pub use vrt::{GeolocLayout, write_gcp_vrt, write_geolocation};
