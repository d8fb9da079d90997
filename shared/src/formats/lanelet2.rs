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

// ---------------------------------------------------------------------------------------------
// Projection

/// WGS84 semi-major axis, metres.
const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// UTM's scale on the central meridian.
const UTM_K0: f64 = 0.9996;
/// UTM's false easting, metres.
const UTM_FALSE_EASTING: f64 = 500_000.0;

/// The UTM zone (1–60) that holds longitude `lon` (degrees), without the Norway / Svalbard
/// exceptions.
pub fn utm_zone(lon: f64) -> u8 {
    let z = ((lon + 180.0) / 6.0).floor() + 1.0;
    z.clamp(1.0, 60.0) as u8
}

/// UTM (easting, northing) in metres of (`lat`, `lon`) degrees in `zone`, northern-hemisphere
/// convention (500 km false easting, no false northing: south of the equator northing is
/// negative). Krüger's series to sixth order in n (Karney 2011).
pub fn utm_forward(lat: f64, lon: f64, zone: u8) -> (f64, f64) {
    let n = WGS84_F / (2.0 - WGS84_F);
    let (n2, n3) = (n * n, n * n * n);
    let (n4, n5, n6) = (n3 * n, n3 * n2, n3 * n3);
    let big_a = WGS84_A / (1.0 + n) * (1.0 + n2 / 4.0 + n4 / 64.0 + n6 / 256.0);
    let alpha = [
        n / 2.0 - 2.0 * n2 / 3.0 + 5.0 * n3 / 16.0 + 41.0 * n4 / 180.0 - 127.0 * n5 / 288.0 + 7891.0 * n6 / 37800.0,
        13.0 * n2 / 48.0 - 3.0 * n3 / 5.0 + 557.0 * n4 / 1440.0 + 281.0 * n5 / 630.0 - 1_983_433.0 * n6 / 1_935_360.0,
        61.0 * n3 / 240.0 - 103.0 * n4 / 140.0 + 15061.0 * n5 / 26880.0 + 167_603.0 * n6 / 181_440.0,
        49561.0 * n4 / 161_280.0 - 179.0 * n5 / 168.0 + 6_601_661.0 * n6 / 7_257_600.0,
        34729.0 * n5 / 80640.0 - 3_418_889.0 * n6 / 1_995_840.0,
        212_378_941.0 * n6 / 319_334_400.0,
    ];
    let lon0 = (6.0 * f64::from(zone) - 183.0).to_radians();
    let (phi, dlambda) = (lat.to_radians(), lon.to_radians() - lon0);
    let c = 2.0 * n.sqrt() / (1.0 + n);
    let s = phi.sin();
    let t = (s.atanh() - c * (c * s).atanh()).sinh();
    let xi = t.atan2(dlambda.cos());
    let eta = (dlambda.sin() / (1.0 + t * t).sqrt()).atanh();
    let (mut e, mut nn) = (eta, xi);
    for (j, a) in alpha.iter().enumerate() {
        let k = 2.0 * (j + 1) as f64;
        e += a * (k * xi).cos() * (k * eta).sinh();
        nn += a * (k * xi).sin() * (k * eta).cosh();
    }
    (UTM_FALSE_EASTING + UTM_K0 * big_a * e, UTM_K0 * big_a * nn)
}

/// A projection resolved against the map: what to subtract and how to project.
enum Resolved {
    Utm { zone: u8, east: f64, north: f64 },
    LocalXy,
}

impl Resolved {
    fn describe(&self, projection: &Projection) -> String {
        match (self, projection) {
            (Resolved::LocalXy, _) => "local_x / local_y tags".into(),
            (Resolved::Utm { zone, .. }, Projection::Auto(o) | Projection::Utm(o)) => {
                format!("UTM zone {zone} (WGS84) about lat {}, lon {}", o.lat, o.lon)
            }
            (Resolved::Utm { zone, east, north }, _) => format!("UTM zone {zone} (WGS84) minus E {east}, N {north}"),
        }
    }
}

fn resolve(projection: &Projection, map: &OsmMap, source: &Path) -> Result<Resolved> {
    let utm_about = |o: &GeoOrigin| -> Result<Resolved> {
        if !o.lat.is_finite() || !o.lon.is_finite() || !(-90.0..=90.0).contains(&o.lat) {
            return Err(FormatError::key(source, "origin", format!("not a usable origin: {}, {}", o.lat, o.lon)));
        }
        let zone = utm_zone(o.lon);
        let (east, north) = utm_forward(o.lat, o.lon, zone);
        Ok(Resolved::Utm { zone, east, north })
    };
    match projection {
        Projection::Utm(o) => utm_about(o),
        Projection::Auto(o) => {
            if !map.nodes.is_empty() && map.nodes.values().all(|n| n.local.is_some()) {
                Ok(Resolved::LocalXy)
            } else {
                utm_about(o)
            }
        }
        Projection::UtmOffset { zone, easting, northing } => {
            if !(1..=60).contains(zone) || !easting.is_finite() || !northing.is_finite() {
                return Err(FormatError::key(source, "origin", format!("not a usable UTM origin: zone {zone}")));
            }
            Ok(Resolved::Utm { zone: *zone, east: *easting, north: *northing })
        }
        Projection::LocalXy => Ok(Resolved::LocalXy),
    }
}

// ---------------------------------------------------------------------------------------------
// The OSM document

#[derive(Debug)]
struct OsmNode {
    line: usize,
    lat: Option<f64>,
    lon: Option<f64>,
    local: Option<(f64, f64)>,
}

#[derive(Debug)]
struct OsmWay {
    line: usize,
    nodes: Vec<i64>,
    /// The line of each `nd`.
    nd_lines: Vec<usize>,
    tags: BTreeMap<String, String>,
}

#[derive(Debug)]
struct OsmMember {
    line: usize,
    kind: String,
    id: i64,
    role: String,
}

#[derive(Debug)]
struct OsmRelation {
    line: usize,
    members: Vec<OsmMember>,
    tags: BTreeMap<String, String>,
}

#[derive(Debug, Default)]
struct OsmMap {
    nodes: BTreeMap<i64, OsmNode>,
    ways: BTreeMap<i64, OsmWay>,
    relations: BTreeMap<i64, OsmRelation>,
}

fn line_of(doc: &roxmltree::Document<'_>, node: roxmltree::Node<'_, '_>) -> usize {
    doc.text_pos_at(node.range().start).row as usize
}

fn tags_of(el: roxmltree::Node<'_, '_>) -> BTreeMap<String, String> {
    let mut tags = BTreeMap::new();
    for t in el.children().filter(|c| c.has_tag_name("tag")) {
        if let (Some(k), Some(v)) = (t.attribute("k"), t.attribute("v")) {
            tags.insert(k.to_string(), v.to_string());
        }
    }
    tags
}

fn parse_id(source: &Path, line: usize, what: &str, text: Option<&str>) -> Result<i64> {
    let t = text.ok_or_else(|| FormatError::field(source, line, format!("{what} id"), "missing attribute `id`"))?;
    t.trim()
        .parse::<i64>()
        .map_err(|_| FormatError::field(source, line, format!("{what} id"), format!("not an integer id: {t:?}")))
}

fn parse_number(source: &Path, line: usize, field: String, text: &str) -> Result<f64> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(FormatError::field(source, line, field, format!("not a finite number: {text:?}"))),
    }
}

impl OsmMap {
    fn parse(text: &str, source: &Path) -> Result<Self> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let doc = roxmltree::Document::parse(text)
            .map_err(|e| FormatError::line(source, e.pos().row as usize, format!("invalid XML: {e}")))?;
        let root = doc.root_element();
        if !root.has_tag_name("osm") {
            return Err(FormatError::line(
                source,
                line_of(&doc, root),
                format!("root element is <{}>, expected <osm>", root.tag_name().name()),
            ));
        }
        let mut map = OsmMap::default();
        for el in root.children().filter(roxmltree::Node::is_element) {
            let line = line_of(&doc, el);
            match el.tag_name().name() {
                "node" => {
                    let id = parse_id(source, line, "node", el.attribute("id"))?;
                    let coord = |name: &str, range: f64| -> Result<Option<f64>> {
                        let Some(t) = el.attribute(name) else { return Ok(None) };
                        let v = parse_number(source, line, format!("node {id} {name}"), t)?;
                        if v.abs() > range {
                            return Err(FormatError::field(
                                source,
                                line,
                                format!("node {id} {name}"),
                                format!("{v} is outside -{range}..{range}"),
                            ));
                        }
                        Ok(Some(v))
                    };
                    let (lat, lon) = (coord("lat", 90.0)?, coord("lon", 180.0)?);
                    let tags = tags_of(el);
                    let local = match (tags.get("local_x"), tags.get("local_y")) {
                        (Some(x), Some(y)) => Some((
                            parse_number(source, line, format!("node {id} local_x"), x)?,
                            parse_number(source, line, format!("node {id} local_y"), y)?,
                        )),
                        _ => None,
                    };
                    let node = OsmNode { line, lat, lon, local };
                    if let Some(first) = map.nodes.insert(id, node) {
                        return Err(duplicate(source, line, "node", id, first.line));
                    }
                }
                "way" => {
                    let id = parse_id(source, line, "way", el.attribute("id"))?;
                    let mut nodes = Vec::new();
                    for nd in el.children().filter(|c| c.has_tag_name("nd")) {
                        let l = line_of(&doc, nd);
                        let r = nd.attribute("ref").ok_or_else(|| {
                            FormatError::field(source, l, format!("way {id} nd"), "missing attribute `ref`")
                        })?;
                        let r = r.trim().parse::<i64>().map_err(|_| {
                            FormatError::field(source, l, format!("way {id} nd"), format!("not an integer ref: {r:?}"))
                        })?;
                        nodes.push((r, l));
                    }
                    let (nodes, nd_lines) = nodes.into_iter().unzip();
                    let way = OsmWay { line, nodes, nd_lines, tags: tags_of(el) };
                    if let Some(first) = map.ways.insert(id, way) {
                        return Err(duplicate(source, line, "way", id, first.line));
                    }
                }
                "relation" => {
                    let id = parse_id(source, line, "relation", el.attribute("id"))?;
                    let mut members = Vec::new();
                    for m in el.children().filter(|c| c.has_tag_name("member")) {
                        let l = line_of(&doc, m);
                        let field = || format!("relation {id} member");
                        let r = m
                            .attribute("ref")
                            .ok_or_else(|| FormatError::field(source, l, field(), "missing attribute `ref`"))?;
                        let r = r.trim().parse::<i64>().map_err(|_| {
                            FormatError::field(source, l, field(), format!("not an integer ref: {r:?}"))
                        })?;
                        members.push(OsmMember {
                            line: l,
                            kind: m.attribute("type").unwrap_or("").to_string(),
                            id: r,
                            role: m.attribute("role").unwrap_or("").to_string(),
                        });
                    }
                    let rel = OsmRelation { line, members, tags: tags_of(el) };
                    if let Some(first) = map.relations.insert(id, rel) {
                        return Err(duplicate(source, line, "relation", id, first.line));
                    }
                }
                _ => {} // bounds, meta and other elements carry nothing for the scene
            }
        }
        map.check_refs(source)?;
        Ok(map)
    }

    /// Every way's node references must exist (checked once every node is read: OSM puts the
    /// nodes first, but does not have to).
    fn check_refs(&self, source: &Path) -> Result<()> {
        for (way_id, way) in &self.ways {
            for (r, line) in way.nodes.iter().zip(&way.nd_lines) {
                if !self.nodes.contains_key(r) {
                    let field = format!("way {way_id} nd");
                    return Err(FormatError::field(source, *line, field, format!("node {r} does not exist")));
                }
            }
        }
        Ok(())
    }
}

fn duplicate(source: &Path, line: usize, kind: &str, id: i64, first: usize) -> FormatError {
    FormatError::field(
        source,
        line,
        format!("{kind} {id} id"),
        format!("duplicate {kind} id {id}: also on line {first}"),
    )
}

// ---------------------------------------------------------------------------------------------
// Building the scene

/// Positions closer than this are the same point (maps that duplicate nodes), metres.
const SAME_POINT_M: f64 = 0.01;
/// Pedestrian markings further apart than this are not one crosswalk, metres.
const MARKING_MAX_GAP_M: f64 = 10.0;
/// Pedestrian markings closer than this are not one crosswalk, metres.
const MARKING_MIN_GAP_M: f64 = 0.5;
/// Pedestrian markings must be this parallel (cosine of the angle between them).
const MARKING_MIN_COS: f64 = 0.94; // about 20°

const ROAD_SUBTYPES: [&str; 6] = ["road", "highway", "play_street", "emergency_lane", "bus_lane", "bicycle_lane"];
const ROAD_AREAS: [&str; 2] = ["parking", "freespace"];
const OBSTACLE_AREAS: [&str; 4] = ["building", "keepout", "vegetation", "traffic_island"];
const KERB_TYPES: [&str; 5] = ["curbstone", "road_border", "guard_rail", "fence", "wall"];

/// A point of a way: its node id and position.
#[derive(Debug, Clone, Copy)]
struct Pt {
    id: i64,
    p: GroundPoint,
}

fn same(a: Pt, b: Pt) -> bool {
    a.id == b.id || a.p.distance(b.p) <= SAME_POINT_M
}

/// A lanelet with its bounds oriented along the driving direction.
struct Lanelet {
    id: i64,
    left: Vec<Pt>,
    right: Vec<Pt>,
}

impl Lanelet {
    fn end_mid(&self) -> Option<GroundPoint> {
        let (l, r) = (self.left.last()?, self.right.last()?);
        Some(GroundPoint::new(0.5 * (l.p.x + r.p.x), 0.5 * (l.p.y + r.p.y)))
    }

    /// The unit direction at the end: the mean of the bounds' last segments.
    fn end_direction(&self) -> Option<GroundPoint> {
        let last = |b: &[Pt]| -> Option<(f64, f64)> {
            let (p, q) = (b.get(b.len().checked_sub(2)?)?.p, b.last()?.p);
            let d = p.distance(q);
            (d > 0.0).then(|| ((q.x - p.x) / d, (q.y - p.y) / d))
        };
        let (l, r) = (last(&self.left)?, last(&self.right)?);
        let (x, y) = (l.0 + r.0, l.1 + r.1);
        let n = x.hypot(y);
        (n > 1e-9).then(|| GroundPoint::new(x / n, y / n))
    }

    fn centre(&self) -> Option<GroundPoint> {
        let (l, r) = (self.left.get(self.left.len() / 2)?, self.right.get(self.right.len() / 2)?);
        Some(GroundPoint::new(0.5 * (l.p.x + r.p.x), 0.5 * (l.p.y + r.p.y)))
    }

    fn polygon(&self) -> Option<Polygon> {
        ring(self.left.iter().chain(self.right.iter().rev()).map(|q| q.p).collect())
    }
}

/// An open ring without repeated consecutive corners, if it has an area.
fn ring(mut pts: Vec<GroundPoint>) -> Option<Polygon> {
    pts.dedup_by(|a, b| a.distance(*b) <= SAME_POINT_M);
    while pts.len() > 1 && pts.first().zip(pts.last()).is_some_and(|(a, b)| a.distance(*b) <= SAME_POINT_M) {
        pts.pop();
    }
    let poly = Polygon::new(pts);
    let area = poly.area();
    (poly.exterior.len() >= 3 && area.is_finite() && area > 1e-6).then_some(poly)
}

struct Builder<'a> {
    map: &'a OsmMap,
    source: &'a Path,
    proj: Resolved,
    notes: Vec<String>,
}

impl Builder<'_> {
    fn position(&self, id: i64) -> Result<GroundPoint> {
        let Some(node) = self.map.nodes.get(&id) else {
            return Err(FormatError::key(self.source, format!("node {id}"), "does not exist"));
        };
        match self.proj {
            Resolved::LocalXy => {
                let (x, y) = node.local.ok_or_else(|| {
                    FormatError::field(
                        self.source,
                        node.line,
                        format!("node {id} local_x"),
                        "missing local_x / local_y tags",
                    )
                })?;
                Ok(GroundPoint::new(x, y))
            }
            Resolved::Utm { zone, east, north } => {
                let (lat, lon) = node.lat.zip(node.lon).ok_or_else(|| {
                    FormatError::field(self.source, node.line, format!("node {id} lat"), "missing lat / lon")
                })?;
                let (e, n) = utm_forward(lat, lon, zone);
                Ok(GroundPoint::new(e - east, n - north))
            }
        }
    }

    fn way_points(&self, way: &OsmWay) -> Result<Vec<Pt>> {
        way.nodes.iter().map(|&id| Ok(Pt { id, p: self.position(id)? })).collect()
    }

    /// The one way of `role` of relation `rid` (a lanelet's bound).
    fn bound(&self, rid: i64, rel: &OsmRelation, role: &str) -> Result<(i64, Vec<Pt>)> {
        let field = format!("relation {rid} {role}");
        let mut found = rel.members.iter().filter(|m| m.role == role);
        let m = found.next().ok_or_else(|| {
            FormatError::field(self.source, rel.line, field.clone(), format!("lanelet has no `{role}` member"))
        })?;
        if let Some(second) = found.next() {
            return Err(FormatError::field(
                self.source,
                second.line,
                field,
                format!("lanelet has more than one `{role}` member"),
            ));
        }
        if m.kind != "way" {
            return Err(FormatError::field(
                self.source,
                m.line,
                field,
                format!("the `{role}` member is a {:?}, expected a way", m.kind),
            ));
        }
        let way = self.map.ways.get(&m.id).ok_or_else(|| {
            FormatError::field(self.source, m.line, field.clone(), format!("way {} does not exist", m.id))
        })?;
        let pts = self.way_points(way)?;
        if pts.len() < 2 {
            return Err(FormatError::field(
                self.source,
                m.line,
                field,
                format!("way {} has {} node(s); a bound needs at least 2", m.id, pts.len()),
            ));
        }
        Ok((m.id, pts))
    }

    fn lanelet(&self, rid: i64, rel: &OsmRelation) -> Result<(Lanelet, [i64; 2])> {
        let (lw, mut left) = self.bound(rid, rel, "left")?;
        let (rw, right) = self.bound(rid, rel, "right")?;
        // both checked non-empty by `bound`
        let (l0, ln, r0, rn) = (left[0].p, left[left.len() - 1].p, right[0].p, right[right.len() - 1].p);
        if l0.distance(r0) + ln.distance(rn) > l0.distance(rn) + ln.distance(r0) {
            left.reverse();
        }
        Ok((Lanelet { id: rid, left, right }, [lw, rw]))
    }

    /// Rings of a multipolygon's members of `role`, joined end to end.
    fn area_rings(&self, rid: i64, rel: &OsmRelation, role: &str) -> Result<Vec<Vec<GroundPoint>>> {
        let mut pieces: Vec<Vec<Pt>> = Vec::new();
        for m in rel.members.iter().filter(|m| m.role == role && m.kind == "way") {
            let way = self.map.ways.get(&m.id).ok_or_else(|| {
                FormatError::field(
                    self.source,
                    m.line,
                    format!("relation {rid} {role}"),
                    format!("way {} does not exist", m.id),
                )
            })?;
            let pts = self.way_points(way)?;
            if !pts.is_empty() {
                pieces.push(pts);
            }
        }
        let mut rings = Vec::new();
        while let Some(mut cur) = pieces.pop() {
            while let (Some(&first), Some(&last)) = (cur.first(), cur.last()) {
                if cur.len() > 2 && same(first, last) {
                    break;
                }
                let next = pieces.iter().position(|p| {
                    p.first().is_some_and(|&a| same(a, last)) || p.last().is_some_and(|&b| same(b, last))
                });
                let Some(i) = next else {
                    return Err(FormatError::field(
                        self.source,
                        rel.line,
                        format!("relation {rid} {role}"),
                        format!("the `{role}` ways do not close into a ring (open at node {})", last.id),
                    ));
                };
                let mut p = pieces.swap_remove(i);
                if !p.first().is_some_and(|&a| same(a, last)) {
                    p.reverse();
                }
                cur.extend(p.into_iter().skip(1));
            }
            rings.push(cur.into_iter().map(|q| q.p).collect());
        }
        Ok(rings)
    }

    fn area(&mut self, rid: i64, rel: &OsmRelation) -> Result<Vec<Polygon>> {
        let outers = self.area_rings(rid, rel, "outer")?;
        let inners = self.area_rings(rid, rel, "inner")?;
        let mut polys: Vec<Polygon> = outers.into_iter().filter_map(ring).collect();
        for hole in inners.into_iter().filter_map(ring) {
            if let Some(p) = polys.iter_mut().find(|p| p.contains(hole.exterior[0])) {
                p.holes.push(hole.exterior);
            }
        }
        if polys.is_empty() {
            self.notes.push(format!("area {rid}: no outer ring with an area, left out"));
        }
        Ok(polys)
    }
}

fn build(map: &OsmMap, source: &Path, options: &ImportOptions) -> Result<Imported> {
    let proj = resolve(&options.projection, map, source)?;
    let mut report = ImportReport {
        projection: proj.describe(&options.projection),
        counts: (map.nodes.len(), map.ways.len(), map.relations.len()),
        ..ImportReport::default()
    };
    let mut b = Builder { map, source, proj, notes: Vec::new() };
    let mut scene = Scene { name: source.file_stem().map(|s| s.to_string_lossy().into_owned()), ..Scene::default() };
    let mut road_lanelets: Vec<Lanelet> = Vec::new();
    let mut bound_ways: BTreeSet<i64> = BTreeSet::new();
    let mut crosswalk_bounds: BTreeSet<i64> = BTreeSet::new();
    let mut regulatory = 0usize;

    for (&rid, rel) in &map.relations {
        let ty = rel.tags.get("type").map(String::as_str).unwrap_or("");
        let subtype = rel.tags.get("subtype").map(String::as_str);
        match ty {
            "lanelet" => {
                let (ll, ways) = b.lanelet(rid, rel)?;
                bound_ways.extend(ways);
                let sub = subtype.unwrap_or("road");
                if ROAD_SUBTYPES.contains(&sub) {
                    match ll.polygon() {
                        Some(p) => {
                            scene.road.push(p);
                            road_lanelets.push(ll);
                        }
                        None => b.notes.push(format!("lanelet {rid}: bounds enclose no area, left out")),
                    }
                } else if sub == "crosswalk" {
                    crosswalk_bounds.extend(ways);
                    match ll.polygon() {
                        Some(p) => scene.crosswalks.push(p),
                        None => b.notes.push(format!("lanelet {rid}: crosswalk bounds enclose no area, left out")),
                    }
                } else {
                    b.notes.push(format!("lanelet {rid}: subtype {sub}, left out"));
                }
            }
            "multipolygon" => {
                let sub = subtype.unwrap_or("");
                let target = if ROAD_AREAS.contains(&sub) {
                    Some(&mut scene.road)
                } else if OBSTACLE_AREAS.contains(&sub) {
                    Some(&mut scene.obstacles)
                } else if sub == "crosswalk" {
                    Some(&mut scene.crosswalks)
                } else {
                    None
                };
                match target {
                    Some(t) => t.extend(b.area(rid, rel)?),
                    None => b.notes.push(format!("area {rid}: subtype {sub:?}, left out")),
                }
            }
            "regulatory_element" => regulatory += 1,
            _ => {}
        }
    }
    if regulatory > 0 {
        b.notes.push(format!("{regulatory} regulatory element(s) (traffic rules), not part of a scene"));
    }
    report.road = scene.road.len();

    // crosswalks from pedestrian markings
    let mut markings: Vec<(i64, Vec<Pt>)> = Vec::new();
    for (&wid, way) in &map.ways {
        if way.tags.get("type").map(String::as_str) != Some("pedestrian_marking") || crosswalk_bounds.contains(&wid) {
            continue;
        }
        let pts = b.way_points(way)?;
        if pts.len() >= 4 && same(pts[0], pts[pts.len() - 1]) {
            if let Some(p) = ring(pts.iter().map(|q| q.p).collect()) {
                scene.crosswalks.push(p);
                continue;
            }
        }
        if pts.len() >= 2 {
            markings.push((wid, pts));
        }
    }
    let (pairs, unpaired) = pair_markings(&markings);
    for (i, j) in pairs {
        let a = &markings[i].1;
        let mut other: Vec<GroundPoint> = markings[j].1.iter().map(|q| q.p).collect();
        let (a0, an) = (a[0].p, a[a.len() - 1].p);
        if other.first().is_some_and(|&o| o.distance(a0) < o.distance(an)) {
            other.reverse();
        }
        // ring: a forwards, then the other from a's end back to a's start
        if let Some(p) = ring(a.iter().map(|q| q.p).chain(other).collect()) {
            scene.crosswalks.push(p);
        }
    }
    for i in unpaired {
        b.notes.push(format!("way {}: pedestrian_marking without a partner, left out", markings[i].0));
    }
    report.crosswalks = scene.crosswalks.len();

    // obstacles from closed kerb ways that enclose no road
    let centres: Vec<GroundPoint> = road_lanelets.iter().filter_map(Lanelet::centre).collect();
    for (&wid, way) in &map.ways {
        let ty = way.tags.get("type").map(String::as_str).unwrap_or("");
        if !KERB_TYPES.contains(&ty) || bound_ways.contains(&wid) || way.nodes.len() < 4 {
            continue;
        }
        let pts = b.way_points(way)?;
        if !same(pts[0], pts[pts.len() - 1]) {
            continue;
        }
        let Some(poly) = ring(pts.iter().map(|q| q.p).collect()) else { continue };
        if centres.iter().any(|&c| poly.contains(c)) {
            b.notes.push(format!("way {wid}: closed {ty} around road (the outer kerb), not an obstacle"));
        } else {
            scene.obstacles.push(poly);
        }
    }
    report.obstacles = scene.obstacles.len();

    let (exits, exit_report, dead_ends) = exits(&road_lanelets, options.exit_margin_m);
    for id in dead_ends {
        b.notes.push(format!(
            "lanelet {id}: no successor, but does not point out of the map within {} m, not an exit",
            options.exit_margin_m
        ));
    }
    scene.exits = exits;
    report.exits = exit_report;
    report.notes = b.notes;

    if scene.road.is_empty() {
        return Err(FormatError::file(source, "the map has no road lanelet or road area (a scene needs a road)"));
    }
    // one drivable surface: overlapping and merging lanelets become one polygon, obstacles holes
    scene.road = scene.drivable_surface();
    report.surface = scene.road.len();
    if scene.road.is_empty() {
        return Err(FormatError::file(
            source,
            "the obstacles cover every road lanelet and area (a scene needs a road)",
        ));
    }
    scene.validate(source)?;
    Ok(Imported { scene, report })
}

/// Pairs of pedestrian markings that bound one crosswalk (indices into `markings`), and the
/// markings left without a partner. Greedy by distance: the closest admissible pair first.
fn pair_markings(markings: &[(i64, Vec<Pt>)]) -> (Vec<(usize, usize)>, Vec<usize>) {
    let dir = |pts: &[Pt]| -> Option<(GroundPoint, GroundPoint, f64, f64)> {
        let (a, b) = (pts.first()?.p, pts.last()?.p);
        let len = a.distance(b);
        (len > 1e-6).then(|| (a, b, (b.x - a.x) / len, (b.y - a.y) / len))
    };
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for i in 0..markings.len() {
        let Some((a0, a1, ux, uy)) = dir(&markings[i].1) else { continue };
        let len_a = a0.distance(a1);
        for (j, (_, b)) in markings.iter().enumerate().skip(i + 1) {
            let Some((b0, b1, vx, vy)) = dir(b) else { continue };
            if (ux * vx + uy * vy).abs() < MARKING_MIN_COS {
                continue;
            }
            // offsets across a, and extents along a
            let across = |p: GroundPoint| ((p.x - a0.x) * -uy + (p.y - a0.y) * ux).abs();
            let along = |p: GroundPoint| (p.x - a0.x) * ux + (p.y - a0.y) * uy;
            let gap = 0.5 * (across(b0) + across(b1));
            if !(MARKING_MIN_GAP_M..=MARKING_MAX_GAP_M).contains(&gap) {
                continue;
            }
            let (s0, s1) = (along(b0).min(along(b1)), along(b0).max(along(b1)));
            let overlap = s1.min(len_a) - s0.max(0.0);
            if overlap < 0.5 * len_a.min(s1 - s0) {
                continue;
            }
            candidates.push((gap, i, j));
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut used = vec![false; markings.len()];
    let mut pairs = Vec::new();
    for (_, i, j) in candidates {
        if !used[i] && !used[j] {
            used[i] = true;
            used[j] = true;
            pairs.push((i, j));
        }
    }
    let unpaired = (0..markings.len()).filter(|&i| !used[i]).collect();
    (pairs, unpaired)
}

/// The exits, for each exit id the lanelets it was made from, and the lanelets without
/// successor that end inside the map.
type ExitsFound = (Vec<Exit>, Vec<(u32, Vec<i64>)>, Vec<i64>);

/// The exits of the road lanelets (see the module notes).
fn exits(lanelets: &[Lanelet], margin: f64) -> ExitsFound {
    let follows = |a: &Lanelet, b: &Lanelet| match (a.left.last(), a.right.last(), b.left.first(), b.right.first()) {
        (Some(&al), Some(&ar), Some(&bl), Some(&br)) => same(al, bl) && same(ar, br),
        _ => false,
    };
    let mut lo = GroundPoint::new(f64::INFINITY, f64::INFINITY);
    let mut hi = GroundPoint::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for q in lanelets.iter().flat_map(|l| l.left.iter().chain(&l.right)) {
        lo = GroundPoint::new(lo.x.min(q.p.x), lo.y.min(q.p.y));
        hi = GroundPoint::new(hi.x.max(q.p.x), hi.y.max(q.p.y));
    }
    let mut ends: Vec<&Lanelet> = Vec::new();
    let mut dead_ends = Vec::new();
    for a in lanelets {
        if lanelets.iter().any(|b| b.id != a.id && follows(a, b)) {
            continue;
        }
        let Some((m, dir)) = a.end_mid().zip(a.end_direction()) else { continue };
        let ahead = GroundPoint::new(m.x + margin * dir.x, m.y + margin * dir.y);
        let leaves = |p: GroundPoint| p.x <= lo.x || p.x >= hi.x || p.y <= lo.y || p.y >= hi.y;
        if margin == f64::INFINITY || (margin >= 0.0 && leaves(ahead)) {
            ends.push(a);
        } else {
            dead_ends.push(a.id);
        }
    }
    // group exit lanelets whose end lines share a point (lanes of one road), union–find
    let mut parent: Vec<usize> = (0..ends.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    let end_pts = |l: &Lanelet| [l.left.last().copied(), l.right.last().copied()];
    for i in 0..ends.len() {
        for j in i + 1..ends.len() {
            let shares =
                end_pts(ends[i]).iter().flatten().any(|&p| end_pts(ends[j]).iter().flatten().any(|&q| same(p, q)));
            if shares {
                let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                parent[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for i in 0..ends.len() {
        let r = root(&mut parent, i);
        groups.entry(r).or_default().push(i);
    }
    let mut grouped: Vec<(Vec<i64>, Vec<GroundPoint>)> = groups
        .values()
        .map(|members| {
            let mut ids: Vec<i64> = members.iter().map(|&i| ends[i].id).collect();
            ids.sort_unstable();
            let mut pts: Vec<GroundPoint> =
                members.iter().flat_map(|&i| end_pts(ends[i])).flatten().map(|q| q.p).collect();
            // order the end points along the line they lie on (the first lanelet's end line)
            let first = ends[members[0]];
            let (a, b) = match (first.left.last(), first.right.last()) {
                (Some(l), Some(r)) => (l.p, r.p),
                _ => (GroundPoint::new(0.0, 0.0), GroundPoint::new(1.0, 0.0)),
            };
            let key = |p: &GroundPoint| (p.x - a.x) * (b.x - a.x) + (p.y - a.y) * (b.y - a.y);
            pts.sort_by(|p, q| key(p).total_cmp(&key(q)));
            pts.dedup_by(|p, q| p.distance(*q) <= SAME_POINT_M);
            (ids, pts)
        })
        .collect();
    grouped.sort_by_key(|g| g.0.first().copied());
    let mut out = Vec::new();
    let mut report = Vec::new();
    for (k, (ids, pts)) in grouped.into_iter().enumerate() {
        if pts.len() < 2 {
            continue;
        }
        let id = k as u32 + 1;
        let names: Vec<String> = ids.iter().map(i64::to_string).collect();
        let plural = if ids.len() == 1 { "lanelet" } else { "lanelets" };
        out.push(Exit { id, name: Some(format!("{plural} {}", names.join(","))), geometry: ExitGeometry::Line(pts) });
        report.push((id, ids));
    }
    (out, report, dead_ends)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn p() -> &'static Path {
        Path::new("map.osm")
    }

    #[test]
    fn utm_matches_known_values() {
        // (0°, 0°) in zone 31: the well-known easting 166 021.443 m, northing 0
        let (e, n) = utm_forward(0.0, 0.0, 31);
        assert!((e - 166_021.443).abs() < 1e-3, "{e}");
        assert!(n.abs() < 1e-9, "{n}");
        // on the central meridian the northing is k0 times the meridian arc (45°: 4 984 944.378 m)
        let (e, n) = utm_forward(45.0, 3.0, 31);
        assert!((e - 500_000.0).abs() < 1e-6, "{e}");
        assert!((n - 0.9996 * 4_984_944.378).abs() < 1e-3, "{n}");
        assert_eq!(utm_zone(0.0), 31);
        assert_eq!(utm_zone(8.4), 32);
        assert_eq!(utm_zone(-180.0), 1);
        assert_eq!(utm_zone(180.0), 60);
    }

    #[test]
    fn origin_parses() {
        assert_eq!(GeoOrigin::parse("49.0, 8.4").unwrap(), GeoOrigin { lat: 49.0, lon: 8.4 });
        assert!(GeoOrigin::parse("49").is_err());
        assert!(GeoOrigin::parse("a,1").is_err());
        assert!(GeoOrigin::parse("95,1").is_err());
        assert!(GeoOrigin::parse("1,nan").is_err());
    }

    /// The INTERACTION repository's own test map (`maps/.TestScenarioForScripts.osm`) was
    /// written from local metres (1, 1), (101, 1), (1, 4), ... through the UTM projection about
    /// (0, 0): projecting it back must give those metres.
    #[test]
    fn interaction_lat_lon_project_to_their_metres() {
        let cases = [
            (0.00000903483, 0.00000897435, 1.0, 1.0),
            (0.00000903484, 0.00090640957, 101.0, 1.0),
            (0.00003613932, 0.00000897435, 1.0, 4.0),
            (0.00006324382, 0.00090640957, 101.0, 7.0),
        ];
        let (e0, n0) = utm_forward(0.0, 0.0, 31);
        for (lat, lon, x, y) in cases {
            let (e, n) = utm_forward(lat, lon, 31);
            assert!((e - e0 - x).abs() < 2e-3 && (n - n0 - y).abs() < 2e-3, "{lat},{lon}: {} {}", e - e0, n - n0);
        }
    }

    const SMALL: &str = r#"<?xml version="1.0"?>
<osm version="0.6" generator="lanelet2">
  <node id="1" lat="0.00000903483" lon="0.00000897435" />
  <node id="2" lat="0.00000903484" lon="0.00090640957" />
  <node id="3" lat="0.00003613932" lon="0.00000897435" />
  <node id="4" lat="0.00003613935" lon="0.00090640957" />
  <way id="10">
    <nd ref="1" />
    <nd ref="2" />
    <tag k="type" v="road_border" />
  </way>
  <way id="11">
    <nd ref="3" />
    <nd ref="4" />
    <tag k="type" v="line_thin" />
  </way>
  <relation id="20">
    <member type="way" ref="11" role="left" />
    <member type="way" ref="10" role="right" />
    <tag k="subtype" v="road" />
    <tag k="type" v="lanelet" />
  </relation>
</osm>
"#;

    #[test]
    fn one_lanelet_becomes_road_and_an_exit() {
        let got = parse_lanelet2(SMALL, p(), &ImportOptions::default()).unwrap();
        assert_eq!(got.scene.road.len(), 1);
        let area = got.scene.road[0].area();
        assert!((area - 300.0).abs() < 0.5, "{area}");
        assert_eq!(got.scene.exits.len(), 1, "{:?}", got.report);
        assert_eq!(got.report.exits, vec![(1, vec![20])]);
        let ExitGeometry::Line(l) = &got.scene.exits[0].geometry else { panic!() };
        assert!(l.iter().all(|q| (q.x - 101.0).abs() < 0.01), "{l:?}");
        assert!(got.report.projection.contains("UTM zone 31"), "{}", got.report.projection);
    }

    fn err(text: &str) -> FormatError {
        parse_lanelet2(text, p(), &ImportOptions::default()).unwrap_err()
    }

    #[test]
    fn errors_name_line_and_element() {
        let e = err(&SMALL.replace("role=\"left\"", "role=\"middle\""));
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(17), Some("relation 20 left")), "{e}");
        let e = err(&SMALL.replace("ref=\"11\" role=\"left\"", "ref=\"99\" role=\"left\""));
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(18), Some("relation 20 left")), "{e}");
        assert!(e.message.contains("way 99 does not exist"), "{e}");
        assert!(e.to_string().starts_with("map.osm:18: field `relation 20 left`"), "{e}");
        let e = err(&SMALL.replace("<nd ref=\"4\" />", "<nd ref=\"44\" />"));
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(14), Some("way 11 nd")), "{e}");
        assert!(e.message.contains("node 44"), "{e}");
        let e = err(&SMALL.replace("lat=\"0.00003613932\"", "lat=\"north\""));
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(5), Some("node 3 lat")), "{e}");
        let e = err(&SMALL.replace("lat=\"0.00003613932\"", "lat=\"91\""));
        assert_eq!(e.location.field.as_deref(), Some("node 3 lat"), "{e}");
        let e = err(&SMALL.replace("<node id=\"4\"", "<node id=\"3\""));
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(6), Some("node 3 id")), "{e}");
        let e = err(&SMALL.replace("<way id=\"11\">", "<way id=\"x\">"));
        assert_eq!(e.location.field.as_deref(), Some("way id"), "{e}");
        let e = err(&SMALL.replace("</way>\n  <relation", "\n  <relation"));
        assert!(e.message.starts_with("invalid XML"), "{e}");
        assert!(e.location.line.is_some(), "{e}");
        let e = err("<map/>");
        assert!(e.message.contains("<osm>"), "{e}");
        let e = err(&SMALL.replace("v=\"lanelet\"", "v=\"other\""));
        assert!(e.message.contains("no road"), "{e}");
        let e = parse_lanelet2(SMALL, p(), &ImportOptions { projection: Projection::LocalXy, ..Default::default() })
            .unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("node 3 local_x"), "{e}");
    }

    #[test]
    fn local_xy_tags_win_when_every_node_has_them() {
        let mut t = SMALL.to_string();
        for (id, x, y) in [(1, 0.0, 0.0), (2, 50.0, 0.0), (3, 0.0, 3.0), (4, 50.0, 3.0)] {
            let tag = format!(
                "<node id=\"{id}\" lat=\"0\" lon=\"0\"><tag k=\"local_x\" v=\"{x}\"/><tag k=\"local_y\" v=\"{y}\"/></node>"
            );
            let start = t.find(&format!("<node id=\"{id}\"")).unwrap();
            let end = start + t[start..].find("/>").unwrap() + 2;
            t.replace_range(start..end, &tag);
        }
        let got = parse_lanelet2(&t, p(), &ImportOptions::default()).unwrap();
        assert_eq!(got.report.projection, "local_x / local_y tags");
        assert!((got.scene.road[0].area() - 150.0).abs() < 1e-9);
        let utm = ImportOptions { projection: Projection::Utm(GeoOrigin::INTERACTION), ..Default::default() };
        assert!(parse_lanelet2(&t, p(), &utm).is_err(), "all nodes at one lat/lon: no area");
    }

    #[test]
    fn opposite_bounds_are_aligned() {
        // the left bound drawn against the driving direction still gives a simple polygon
        let t = SMALL.replace("<nd ref=\"3\" />\n    <nd ref=\"4\" />", "<nd ref=\"4\" />\n    <nd ref=\"3\" />");
        let got = parse_lanelet2(&t, p(), &ImportOptions::default()).unwrap();
        assert!((got.scene.road[0].area() - 300.0).abs() < 0.5);
        let ExitGeometry::Line(l) = &got.scene.exits[0].geometry else { panic!() };
        assert!(l.iter().all(|q| (q.x - 101.0).abs() < 0.01), "direction follows the right bound: {l:?}");
    }

    /// A small map in the layout of the INTERACTION maps (lat/lon about (0, 0), the tags they
    /// use): a two-way road of four lanelets, a crosswalk lanelet, a crosswalk drawn as two
    /// pedestrian markings only, a stop line with its traffic-sign regulatory element, a closed
    /// kerb around an island beside the road and a keepout area of two ways.
    const FIXTURE: &str = include_str!("../../tests/fixtures/lanelet2_small.osm");

    fn fixture() -> Imported {
        parse_lanelet2(FIXTURE, Path::new("lanelet2_small.osm"), &ImportOptions::default()).unwrap()
    }

    /// The fixture's drivable surface: four 140 m² lanelets (its obstacles lie off the road).
    const SURFACE_AREA: f64 = 560.0;

    fn near(a: GroundPoint, x: f64, y: f64) -> bool {
        (a.x - x).abs() < 1e-3 && (a.y - y).abs() < 1e-3
    }

    #[test]
    fn fixture_becomes_the_scene_it_was_drawn_from() {
        let Imported { scene, report } = fixture();
        assert_eq!(report.counts, (34, 15, 7));
        assert_eq!(scene.name.as_deref(), Some("lanelet2_small"));
        // four road lanelets, 40 m × 3.5 m each, side by side and end to end: one surface
        assert_eq!((report.road, report.surface, scene.road.len()), (4, 1, 1));
        let area: f64 = scene.road.iter().map(Polygon::area).sum();
        assert!((area - SURFACE_AREA).abs() < 1e-3, "{area}");
        assert!(scene.road[0].exterior.iter().any(|&q| near(q, 1000.0, 1000.0)), "{:?}", scene.road[0]);
        // the crosswalk lanelet (4 m × 8 m) and the marking pair (3.5 m × 8 m)
        assert_eq!(scene.crosswalks.len(), 2);
        let mut areas: Vec<f64> = scene.crosswalks.iter().map(Polygon::area).collect();
        areas.sort_by(f64::total_cmp);
        assert!((areas[0] - 28.0).abs() < 1e-3 && (areas[1] - 32.0).abs() < 1e-3, "{areas:?}");
        // the island (6 m × 3 m) and the keepout area (10 m × 5 m) joined from two ways
        let mut areas: Vec<f64> = scene.obstacles.iter().map(Polygon::area).collect();
        areas.sort_by(f64::total_cmp);
        assert_eq!(areas.len(), 2);
        assert!((areas[0] - 18.0).abs() < 1e-3 && (areas[1] - 50.0).abs() < 1e-3, "{areas:?}");
        // exits: the eastbound lane at x = 1080, the westbound lane at x = 1000, in lanelet order
        assert_eq!(report.exits, vec![(1, vec![2002]), (2, vec![2004])]);
        let line = |id: u32| match scene.exit(id).map(|e| &e.geometry) {
            Some(ExitGeometry::Line(l)) => l.clone(),
            other => panic!("{other:?}"),
        };
        let (e1, e2) = (line(1), line(2));
        assert!(e1.iter().all(|q| (q.x - 1080.0).abs() < 1e-3) && e1.len() == 2, "{e1:?}");
        assert!(e2.iter().all(|q| (q.x - 1000.0).abs() < 1e-3) && e2.len() == 2, "{e2:?}");
        assert_eq!(scene.exit(1).and_then(|e| e.name.as_deref()), Some("lanelet 2002"));
        assert!(report.notes.iter().any(|n| n.contains("regulatory")), "{:?}", report.notes);
        // the scene writes as GeoJSON and reads back
        let text = crate::formats::scene::format_scene(&scene).unwrap();
        assert_eq!(crate::formats::scene::parse_scene(&text, p()).unwrap().road.len(), 1);
        assert!(report.summary().contains("exit 2: lanelets 2004"), "{}", report.summary());
    }

    #[test]
    fn fixture_reads_from_disk_and_is_deterministic() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lanelet2_small.osm");
        let a = read_lanelet2(&path, &ImportOptions::default()).unwrap();
        assert_eq!(a.scene.road, fixture().scene.road);
        assert_eq!(a, read_lanelet2(&path, &ImportOptions::default()).unwrap());
        let e = read_lanelet2(Path::new("/nonexistent.osm"), &ImportOptions::default()).unwrap_err();
        assert!(e.message.contains("cannot read"), "{e}");
    }

    #[test]
    fn exit_margin_and_origin_are_honoured() {
        // an infinite margin makes every lanelet without successor an exit (the same two here);
        // a negative one makes none
        let all = ImportOptions { exit_margin_m: f64::INFINITY, ..Default::default() };
        let got = parse_lanelet2(FIXTURE, p(), &all).unwrap();
        assert_eq!(got.scene.exits.len(), 2);
        let none = ImportOptions { exit_margin_m: -1.0, ..Default::default() };
        let got = parse_lanelet2(FIXTURE, p(), &none).unwrap();
        assert!(got.scene.exits.is_empty());
        assert_eq!(got.report.notes.iter().filter(|n| n.contains("not an exit")).count(), 2);
        // a different origin shifts the scene (by about 1 km here) without changing its shape
        let o =
            ImportOptions { projection: Projection::Utm(GeoOrigin { lat: 0.009, lon: 0.009 }), ..Default::default() };
        let moved = parse_lanelet2(FIXTURE, p(), &o).unwrap();
        let (a, b) = (fixture().scene.road[0].exterior[0], moved.scene.road[0].exterior[0]);
        assert!((a.x - b.x - 1000.0).abs() < 5.0 && (a.y - b.y - 1000.0).abs() < 5.0, "{a:?} {b:?}");
        assert!((moved.scene.road[0].area() - SURFACE_AREA).abs() < 1e-2);
        // UtmOffset with the origin's own UTM position is the same as Utm about the origin
        let (east, north) = utm_forward(0.0, 0.0, 31);
        let o = ImportOptions {
            projection: Projection::UtmOffset { zone: 31, easting: east, northing: north },
            ..Default::default()
        };
        assert_eq!(parse_lanelet2(FIXTURE, Path::new("lanelet2_small.osm"), &o).unwrap().scene, fixture().scene);
    }

    #[test]
    fn a_lanelet_with_a_missing_way_is_named() {
        let t = FIXTURE.replace(
            "<member type=\"way\" ref=\"1006\" role=\"right\" />",
            "<member type=\"way\" ref=\"1066\" role=\"right\" />",
        );
        let e = parse_lanelet2(&t, Path::new("lanelet2_small.osm"), &ImportOptions::default()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("relation 2004 right"), "{e}");
        assert!(e.to_string().contains("way 1066 does not exist"), "{e}");
        let line = FIXTURE.lines().position(|l| l.contains("ref=\"1006\" role=\"right\"")).unwrap() + 1;
        assert_eq!(e.location.line, Some(line));
        let t = FIXTURE.replace("<member type=\"way\" ref=\"1014\" role=\"outer\" />", "");
        let e = parse_lanelet2(&t, p(), &ImportOptions::default()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("relation 3002 outer"), "{e}");
        assert!(e.message.contains("do not close"), "{e}");
    }

    /// A map in local metres (`local_x` / `local_y` tags): nodes `(id, x, y)`, ways
    /// `(id, type, nodes)`, lanelets `(id, subtype, left, right)`.
    fn local_map(
        nodes: &[(i64, f64, f64)],
        ways: &[(i64, &str, &[i64])],
        lanelets: &[(i64, &str, i64, i64)],
    ) -> String {
        let mut t = String::from("<?xml version=\"1.0\"?>\n<osm version=\"0.6\">\n");
        for (id, x, y) in nodes {
            let _ = writeln!(t, "<node id=\"{id}\" lat=\"0\" lon=\"0\"><tag k=\"local_x\" v=\"{x}\"/><tag k=\"local_y\" v=\"{y}\"/></node>");
        }
        for (id, ty, refs) in ways {
            let _ = write!(t, "<way id=\"{id}\">");
            for r in refs.iter() {
                let _ = write!(t, "<nd ref=\"{r}\"/>");
            }
            let _ = writeln!(t, "<tag k=\"type\" v=\"{ty}\"/></way>");
        }
        for (id, sub, l, r) in lanelets {
            let _ = writeln!(
                t,
                "<relation id=\"{id}\"><member type=\"way\" ref=\"{l}\" role=\"left\"/><member type=\"way\" ref=\"{r}\" role=\"right\"/><tag k=\"type\" v=\"lanelet\"/><tag k=\"subtype\" v=\"{sub}\"/></relation>"
            );
        }
        t + "</osm>\n"
    }

    #[test]
    fn two_lanes_leaving_together_are_one_exit_and_dead_ends_are_not_exits() {
        // two eastbound lanes (y 0–3 and 3–6) from x = 0 to 50; a short bay (x 20–30, y -3–0)
        // that ends inside the map; a walkway; a lone pedestrian marking
        let nodes = [
            (1, 0.0, 0.0),
            (2, 50.0, 0.0),
            (3, 0.0, 3.0),
            (4, 50.0, 3.0),
            (5, 0.0, 6.0),
            (6, 50.0, 6.0),
            (7, 20.0, -3.0),
            (8, 30.0, -3.0),
            (9, 20.0, 0.0),
            (10, 30.0, 0.0),
            (11, 0.0, 8.0),
            (12, 50.0, 8.0),
            (13, 10.0, -5.0),
            (14, 10.0, 12.0),
        ];
        let ways: [(i64, &str, &[i64]); 8] = [
            (101, "curbstone", &[1, 2]),
            (102, "line_thin", &[3, 4]),
            (103, "curbstone", &[5, 6]),
            (104, "line_thin", &[9, 10]),
            (105, "curbstone", &[7, 8]),
            (106, "road_border", &[11, 12]),
            (107, "pedestrian_marking", &[13, 14]),
            (108, "virtual", &[5, 6]),
        ];
        let lanelets =
            [(201, "road", 102, 101), (202, "road", 103, 102), (203, "road", 104, 105), (204, "walkway", 106, 108)];
        let text = local_map(&nodes, &ways, &lanelets);
        // by default every lanelet without successor is an exit, the bay too (it ends inside the
        // map's bounding box, where recorded maps often stop their roads)
        let got = parse_lanelet2(&text, p(), &ImportOptions::default()).unwrap();
        assert_eq!(got.report.exits, vec![(1, vec![201, 202]), (2, vec![203])]);
        assert!(!got.report.notes.join("\n").contains("not an exit"));
        // with a finite margin, only lanelets that point out of the map are exits
        let margin = ImportOptions { exit_margin_m: 5.0, ..Default::default() };
        let got = parse_lanelet2(&text, p(), &margin).unwrap();
        assert_eq!(got.report.exits, vec![(1, vec![201, 202])]);
        let ExitGeometry::Line(l) = &got.scene.exits[0].geometry else { panic!() };
        assert_eq!(l.len(), 3, "across both lanes: {l:?}");
        assert!(l.iter().all(|q| q.x == 50.0));
        assert_eq!((l[0].y.min(l[2].y), l[0].y.max(l[2].y), l[1].y), (0.0, 6.0, 3.0));
        assert_eq!(got.scene.exits[0].name.as_deref(), Some("lanelets 201,202"));
        let notes = got.report.notes.join("\n");
        assert!(notes.contains("lanelet 203: no successor"), "{notes}");
        assert!(notes.contains("lanelet 204: subtype walkway, left out"), "{notes}");
        assert!(notes.contains("way 107: pedestrian_marking without a partner"), "{notes}");
        // the two lanes and the bay beside them are one surface: 50 × 6 m plus 10 × 3 m
        assert_eq!((got.report.road, got.scene.road.len()), (3, 1));
        assert!((got.scene.road[0].area() - 330.0).abs() < 1e-3, "{}", got.scene.road[0].area());
        assert!(got.scene.crosswalks.is_empty());
        // a successor makes the first lanelet no exit: extend both lanes to x = 80
        let mut nodes = nodes.to_vec();
        nodes.extend([(15, 80.0, 0.0), (16, 80.0, 3.0), (17, 80.0, 6.0)]);
        let mut ways = ways.to_vec();
        ways.extend([
            (109, "curbstone", &[2, 15][..]),
            (110, "line_thin", &[4, 16][..]),
            (111, "curbstone", &[6, 17][..]),
        ]);
        let mut lanelets = lanelets.to_vec();
        lanelets.extend([(205, "road", 110, 109), (206, "road", 111, 110)]);
        let got = parse_lanelet2(&local_map(&nodes, &ways, &lanelets), p(), &margin).unwrap();
        assert_eq!(got.report.exits, vec![(1, vec![205, 206])]);
    }

    proptest! {
        #[test]
        fn arbitrary_text_never_panics(text in "\\PC{0,400}") {
            let _ = parse_lanelet2(&text, p(), &ImportOptions::default());
        }

        #[test]
        fn xmlish_text_never_panics(text in "[<>/=\" a-z0-9.\n-]{0,400}") {
            let _ = parse_lanelet2(&text, p(), &ImportOptions::default());
        }

        #[test]
        fn mutated_maps_never_panic(at in any::<prop::sample::Index>(), len in 0usize..30, junk in "[<>/=\" a-z0-9.\n-]{0,12}") {
            let cut = at.index(SMALL.len() + 1);
            let end = (cut + len).min(SMALL.len());
            let mutated = format!("{}{}{}", &SMALL[..cut], junk, &SMALL[end..]);
            let _ = parse_lanelet2(&mutated, p(), &ImportOptions::default());
        }

        #[test]
        fn any_margin_and_origin_never_panic(lat in -1.0f64..1.0, lon in -1.0f64..1.0, margin in prop_oneof![Just(f64::INFINITY), Just(f64::NAN), -10.0f64..1e3]) {
            let o = ImportOptions { projection: Projection::Utm(GeoOrigin { lat, lon }), exit_margin_m: margin };
            let _ = parse_lanelet2(SMALL, p(), &o);
        }
    }
}
