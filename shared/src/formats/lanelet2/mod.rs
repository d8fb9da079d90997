//! Lanelet2 maps (OSM XML), the map format of the INTERACTION, inD and rounD datasets, imported
//! into a [`Scene`].
//!
//! Why here: the trainer and the policy runtime read maps alike, and this crate links no native
//! stack (the fuzz target runs it). The rule book (what is read, what becomes of it, the
//! projection, the errors) is `docs/lanelet2-import.md`, included below.
#![doc = include_str!("../../../../docs/lanelet2-import.md")]

use crate::error::{FormatError, Result};
use crate::formats::scene::{Exit, ExitGeometry, Polygon, Scene};
use crate::GroundPoint;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::Path;

mod build;
mod osm;
mod projection;

use build::*;
use osm::*;
use projection::*;
pub use projection::{utm_forward, utm_zone};

/// A geographic origin, degrees (WGS84).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoOrigin {
    /// Latitude, degrees north.
    pub lat: f64,
    /// Longitude, degrees east.
    pub lon: f64,
}

impl GeoOrigin {
    /// The INTERACTION dataset's origin for every scenario: lat = 0, lon = 0.
    pub const INTERACTION: GeoOrigin = GeoOrigin { lat: 0.0, lon: 0.0 };

    /// Parse `LAT,LON` (degrees), as the command line gives it.
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let (a, b) = text.split_once(',').ok_or_else(|| format!("expected LAT,LON, got {text:?}"))?;
        let num = |s: &str, what: &str| {
            s.trim().parse::<f64>().ok().filter(|v| v.is_finite()).ok_or_else(|| format!("{what}: not a number: {s:?}"))
        };
        let (lat, lon) = (num(a, "latitude")?, num(b, "longitude")?);
        if !(-80.0..=84.0).contains(&lat) {
            return Err(format!("latitude {lat} is outside UTM's range (-80..84)"));
        }
        if !(-180.0..=180.0).contains(&lon) {
            return Err(format!("longitude {lon} is outside -180..180"));
        }
        Ok(Self { lat, lon })
    }
}

/// How node positions become local metres (see the module notes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// `local_x` / `local_y` when every node has both tags, else UTM about this origin.
    Auto(GeoOrigin),
    /// UTM (the zone holding the origin) minus the origin's own projection.
    Utm(GeoOrigin),
    /// UTM in `zone` (1–60, northern-hemisphere convention: 500 km false easting, no false
    /// northing) minus the UTM position (`easting`, `northing`) in metres.
    UtmOffset {
        /// UTM zone, 1–60.
        zone: u8,
        /// Easting subtracted, metres (with UTM's 500 000 m false easting).
        easting: f64,
        /// Northing subtracted, metres.
        northing: f64,
    },
    /// The nodes' `local_x` / `local_y` tags, as written.
    LocalXy,
}

/// Settings of the importer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImportOptions {
    /// How positions become metres.
    pub projection: Projection,
    /// How far before the edge of the road lanelets' bounding box, along its final direction, a
    /// lanelet without successor may end and still count as an exit, metres (`f64::INFINITY`, the
    /// default: every lanelet without successor is an exit; negative: none).
    pub exit_margin_m: f64,
}

impl Default for ImportOptions {
    fn default() -> Self {
        Self { projection: Projection::Auto(GeoOrigin::INTERACTION), exit_margin_m: f64::INFINITY }
    }
}

/// What the importer made of a map, for a person to check.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ImportReport {
    /// The projection used, in words.
    pub projection: String,
    /// Nodes, ways and relations in the file.
    pub counts: (usize, usize, usize),
    /// Road lanelets and areas read (their union is the road).
    pub road: usize,
    /// Polygons of the drivable surface: the union of the road lanelets and areas, obstacles cut
    /// out as holes.
    pub surface: usize,
    /// Crosswalk polygons (from lanelets, areas and marking pairs).
    pub crosswalks: usize,
    /// Obstacle polygons (from areas and closed kerb ways).
    pub obstacles: usize,
    /// For each exit id, the lanelet ids it was made from.
    pub exits: Vec<(u32, Vec<i64>)>,
    /// Elements left out or judged, one line each (`lanelet 1042: walkway, left out`).
    pub notes: Vec<String>,
}

impl ImportReport {
    /// A few lines of text summarising the import.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let (n, w, r) = self.counts;
        let _ = writeln!(s, "projection: {}", self.projection);
        let _ = writeln!(s, "read {n} nodes, {w} ways, {r} relations");
        let _ = writeln!(
            s,
            "scene: {} road polygon(s) (the union of {} road lanelets and areas), {} crosswalks, {} obstacles, {} exits",
            self.surface,
            self.road,
            self.crosswalks,
            self.obstacles,
            self.exits.len()
        );
        for (id, lanelets) in &self.exits {
            let ids: Vec<String> = lanelets.iter().map(i64::to_string).collect();
            let _ = writeln!(s, "exit {id}: lanelets {}", ids.join(","));
        }
        for note in &self.notes {
            let _ = writeln!(s, "note: {note}");
        }
        s
    }
}

/// A scene imported from a Lanelet2 map, with the report of how.
#[derive(Debug, Clone, PartialEq)]
pub struct Imported {
    /// The scene (validated: it writes as GeoJSON).
    pub scene: Scene,
    /// What was made of what.
    pub report: ImportReport,
}

/// Read a Lanelet2 OSM file into a scene.
pub fn read_lanelet2(path: &Path, options: &ImportOptions) -> Result<Imported> {
    parse_lanelet2(&crate::formats::text::read_text(path)?, path, options)
}

/// Parse Lanelet2 OSM text into a scene; `source` is the name used in errors.
pub fn parse_lanelet2(text: &str, source: &Path, options: &ImportOptions) -> Result<Imported> {
    let map = OsmMap::parse(text, source)?;
    build(&map, source, options)
}

#[cfg(test)]
mod tests;
