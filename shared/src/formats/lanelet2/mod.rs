//! Lanelet2 maps (OSM XML), the map format of the INTERACTION, inD and rounD datasets, imported
//! into a [`Scene`].
//!
//! # What is read
//!
//! - `node`s: `id`, `lat`, `lon`, and the tags `local_x` / `local_y` (metres) that some
//!   releases of the INTERACTION maps and Autoware maps carry.
//! - `way`s (Lanelet2 linestrings): their `nd` references and the `type` tag (`line_thin`,
//!   `line_thick`, `curbstone`, `road_border`, `virtual`, `stop_line`, `pedestrian_marking`, ...).
//! - `relation`s of `type=lanelet` (members with roles `left` and `right`), `type=multipolygon`
//!   (Lanelet2 areas, members with roles `outer` and `inner`). Regulatory elements and other
//!   relations are counted and otherwise ignored.
//!
//! # What becomes of it
//!
//! | map element | scene |
//! |---|---|
//! | lanelet with `subtype` road, highway, play_street, emergency_lane, bus_lane, bicycle_lane (or no subtype, Lanelet2's default) | part of the `road`: its polygon (the left bound, then the right bound reversed) joins the union of all road lanelets and areas, with the obstacles cut out, so the scene has one drivable surface whose only edges are where the road ends |
//! | lanelet with `subtype=crosswalk` | a `crosswalk` polygon, built the same way |
//! | two roughly parallel `pedestrian_marking` ways (not bounds of a crosswalk lanelet), 0.5–10 m apart, overlapping along their length; or one closed `pedestrian_marking` way | a `crosswalk` polygon |
//! | multipolygon area with `subtype` parking or freespace | `road` |
//! | multipolygon area with `subtype` building, keepout, vegetation or traffic_island | `obstacle` |
//! | multipolygon area with `subtype=crosswalk` | `crosswalk` |
//! | a closed way of `type` curbstone, road_border, guard_rail, fence or wall that bounds no lanelet and encloses no road lanelet's centre (a traffic island, a building) | `obstacle` (one that encloses road is the map's outer kerb and is left out) |
//! | road lanelet without a successor (by default wherever it ends; with a finite `exit_margin_m`, only when going on that far in its final direction leaves the bounding box of all road lanelets) | an `exit` line across its end |
//!
//! Walkway and stairs lanelets, other areas, and unpaired pedestrian markings are left out and
//! listed in the [`ImportReport`].
//!
//! **Bound orientation.** Lanelet2 lets two lanelets of opposite directions share a way, so one
//! bound may point against the driving direction. As in the CommonRoad converter, when the two
//! bounds point in opposite directions (the first points of the bounds are further apart than
//! the first of one and the last of the other) the **left** bound is reversed: in right-hand
//! traffic the shared centre line is the left bound of the oncoming lane. The lanelet's
//! direction is then its right bound's.
//!
//! **Successors and exits.** Lanelet B follows lanelet A when B's bounds start where A's end:
//! the first node of B's left (right) bound is the last node of A's left (right) bound, by node
//! id or by position within 1 cm (maps that duplicate nodes). A road lanelet that nothing follows
//! is where cars leave the map, and by default it is an exit wherever it ends: recorded maps
//! (INTERACTION's roundabouts) often stop their roads well inside the bounding box of the other
//! roads, so the box says nothing about where roads end. With a finite
//! [`ImportOptions::exit_margin_m`] such a lanelet is an exit only when it points out of the map
//! at its end: going on that far from its end (the midpoint of the line between its bounds' last
//! points) in its final direction (the mean direction of its bounds' last segments) leaves the
//! bounding box of all road lanelets; dead ends inside the map, and lanes that stop beside its
//! edge (a bay along the boundary), are then not exits and are listed in the report. Adjacent exit lanelets whose end lines
//! share a node (two lanes of one road leaving together) become one exit. Exits are numbered
//! 1, 2, ... in the order of their smallest lanelet id, so the numbering does not depend on the
//! order of the file; each exit's name records its lanelets (`lanelets 1012,1013`).
//!
//! # Projection
//!
//! Positions become local metres by one of [`Projection`]:
//!
//! - **UTM about an origin** (the default, origin lat = 0, lon = 0): the transverse Mercator
//!   projection of the UTM zone that holds the origin (zone = ⌊(lon + 180) / 6⌋ + 1, scale 0.9996
//!   on the central meridian, WGS84 ellipsoid), minus the projection of the origin itself. This
//!   is what the INTERACTION dataset's own tools do: `map_vis_without_lanelet.py` builds
//!   `pyproj.Proj(proj='utm', zone=…, ellps='WGS84')` about `lat_origin = lon_origin = 0`
//!   ("we decided to use (0|0) for every scenario") and `map_vis_lanelet2.py` loads the map with
//!   `lanelet2.projection.UtmProjector(lanelet2.io.Origin(0, 0))`, which does the same through
//!   GeographicLib. The INTERACTION maps' lat/lon were made by this projection from the local
//!   frame of their track files, so the imported scene lines up with the tracks. The series is
//!   Krüger's to sixth order in the third flattening (Karney 2011), accurate to well under a
//!   millimetre within the zone. The zone exceptions of Norway and Svalbard are not applied.
//! - **UTM minus a given UTM position** ([`Projection::UtmOffset`]): for inD, rounD and exiD,
//!   whose track files are in UTM minus the recording's `xUtmOrigin`, `yUtmOrigin` (zone 32).
//! - **`local_x` / `local_y` tags** ([`Projection::LocalXy`]); [`Projection::Auto`] uses them when
//!   every node has both, and UTM about its origin otherwise.
//!
//! # Errors
//!
//! Malformed XML, a missing or non-numeric `id`, `lat`, `lon`, `ref`, `local_x` or `local_y`, a
//! duplicate id, a way that references a node that does not exist, a lanelet without exactly one
//! `left` and one `right` way, and a lanelet or area member that does not exist are errors that
//! name the file, the line and the element, e.g.
//! ``map.osm:41: field `relation 20 left`: way 99 does not exist``. Nothing here panics on input.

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
    let bytes = std::fs::read(path).map_err(|e| FormatError::io(path, &e))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let offset = e.utf8_error().valid_up_to();
        let line = 1 + e.as_bytes().get(..offset).map_or(0, |b| b.iter().filter(|&&c| c == b'\n').count());
        FormatError::line(path, line, "not UTF-8 text")
    })?;
    parse_lanelet2(&text, path, options)
}

/// Parse Lanelet2 OSM text into a scene; `source` is the name used in errors.
pub fn parse_lanelet2(text: &str, source: &Path, options: &ImportOptions) -> Result<Imported> {
    let map = OsmMap::parse(text, source)?;
    build(&map, source, options)
}

#[cfg(test)]
mod tests;
