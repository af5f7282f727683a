//! The importer's readers against real files and GDAL's own tools.

mod metashape;
