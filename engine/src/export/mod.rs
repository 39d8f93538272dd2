//! Exports of an experiment for other tools: the GDAL mosaic of the
//! accepted frames ([`mosaic`]) and the camera poses as a scene for
//! Blender ([`scene`]).

pub mod gis;
pub mod mosaic;
pub mod scene;
