//! Readers for a real survey's files (Metashape cameras, GeoTIFF orthomosaics and DEMs,
//! TagLab projects, CoralNet annotations) and the geometry between them, so `reefscout
//! import` can build a site from them. Each reader returns typed records and refuses bad
//! input with one line naming the file and the element; nothing here writes a site.
//!
//! A layer above [`crate::site`] and [`crate::util`]: it uses those and [`crate::error`], and
//! nothing from `experiment`, `report`, `cli` or `label`.

pub mod coralnet;
pub mod crs;
pub mod export;
pub mod footprint;
pub mod geotiff;
pub mod metashape;
pub mod names;
pub mod reference;
pub mod taglab;
