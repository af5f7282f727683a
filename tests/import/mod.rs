//! The importer's readers against real files and GDAL's own tools.

mod crs;
mod gdal;
mod geotiff;
mod metashape;
mod taglab;
