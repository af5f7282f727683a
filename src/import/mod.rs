//! A real survey's files (Metashape cameras, GeoTIFF orthomosaics and DEMs, TagLab
//! projects, CoralNet annotations) read, and the site directory `reefscout import` builds
//! from them. Each reader returns typed records and refuses bad input with one line naming
//! the file and the element; [`site`] writes a whole site and [`exemplars`] a site's clicks
//! files, after every input was read and checked. [`export`] writes the same formats from
//! a rendered reef, so the import has a round trip to test against.
//!
//! A layer above [`crate::site`], [`crate::embed`] and [`crate::util`]: it uses those and
//! [`crate::error`], and nothing from `survey`, `experiment`, `report`, `cli` or `label`.

pub mod coralnet;
pub mod crs;
pub mod exemplars;
pub mod exif;
pub mod export;
pub mod footprint;
pub mod geotiff;
pub mod metashape;
pub mod names;
pub mod reference;
pub mod site;
pub mod taglab;
