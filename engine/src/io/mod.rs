//! Input and output of files; the only module that touches GDAL.

pub mod dem;
