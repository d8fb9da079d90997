//! The static scene: a GeoJSON `FeatureCollection` in local metres (the ground frame of the
//! camera file: x and y on the ground, z up), so QGIS and other map tools can edit it.
//!
//! Every feature has `properties.kind`, one of:
//!
//! | kind | geometry | extra properties |
//! |---|---|---|
//! | `road` | `Polygon` or `MultiPolygon` | `name` (optional, not kept) |
//! | `crosswalk` | `Polygon` or `MultiPolygon` | `name` (optional, not kept) |
//! | `obstacle` | `Polygon` or `MultiPolygon` | `name` (optional, not kept) |
//! | `exit` | `LineString` (the line cars cross to leave) or `Polygon` | `id` (integer, unique), `name` (optional) |
//!
//! Rings: GeoJSON writes them closed (the last position repeats the first). In memory a
//! [`Polygon`]'s rings are **open**: the reader drops the closing position (and also accepts a
//! ring written without it); the writer closes every ring again. A ring needs at least three
//! corners (four positions closed) and a non-zero area; orientation is not enforced. Positions are
//! `[x, y]`, or `[x, y, z]` with `z` ignored. A `MultiPolygon` is read as several polygons.
//! Members that GeoJSON tools add (`crs`, `bbox`, feature `id`, other properties) are ignored.
//! A scene must have at least one road polygon, and exit ids must be unique.
//!
//! The writer pretty-prints one position per line (small diffs when a corner moves) and writes
//! each coordinate with the shortest digits that identify it. Reading them back is exact for
//! short decimals; for full 17-digit values serde_json's default (fast) float parser can be off
//! in the last bit unless its `float_roundtrip` feature is enabled.
//!
//! Errors name the file, the line and the JSON path of the offending value, e.g.
//! ``scene.geojson:14: field `features[3].properties.kind`: unknown kind "lane"``.

use crate::error::{FormatError, Location, Result};
use crate::formats::config::MEMORY;
use crate::formats::text::{line_at, read_text, strip_bom, write_text};
use crate::GroundPoint;
use serde_json::{Map, Value};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

mod read;
mod write;

pub use read::*;
pub use write::*;

/// The `properties.kind` values a scene feature may have.
pub const KINDS: [&str; 4] = ["road", "crosswalk", "exit", "obstacle"];

/// The static map of one intersection, in local metres.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    /// The collection's `name` member, if any.
    pub name: Option<String>,
    /// Drivable surface.
    pub road: Vec<Polygon>,
    /// Pedestrian crossings.
    pub crosswalks: Vec<Polygon>,
    /// Where agents leave the scene (the goals of the policies), with their ids.
    pub exits: Vec<Exit>,
    /// Static things agents collide with (kerbs, islands, buildings, poles).
    pub obstacles: Vec<Polygon>,
}

/// A polygon with holes; rings are open (the first corner is not repeated at the end).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Polygon {
    /// Outer boundary, at least three corners.
    pub exterior: Vec<GroundPoint>,
    /// Holes, each at least three corners.
    pub holes: Vec<Vec<GroundPoint>>,
}

/// One exit of the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Exit {
    /// The exit's id (unique in the scene; the one-hot goal index of policies is built from it).
    pub id: u32,
    /// Human-readable name, if any.
    pub name: Option<String>,
    /// Where the exit is.
    pub geometry: ExitGeometry,
}

/// The shape of an exit.
#[derive(Debug, Clone, PartialEq)]
pub enum ExitGeometry {
    /// A polyline (at least two positions) that an agent crosses to leave.
    Line(Vec<GroundPoint>),
    /// An area an agent enters to leave.
    Area(Polygon),
}

/// An axis-aligned bounding box in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Smallest x and y.
    pub min: GroundPoint,
    /// Largest x and y.
    pub max: GroundPoint,
}

impl Bounds {
    /// Extent along x, metres.
    pub fn width(&self) -> f64 {
        self.max.x - self.min.x
    }

    /// Extent along y, metres.
    pub fn height(&self) -> f64 {
        self.max.y - self.min.y
    }

    /// Whether `p` lies inside or on the box.
    pub fn contains(&self, p: GroundPoint) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    fn include(bounds: &mut Option<Bounds>, p: GroundPoint) {
        match bounds {
            None => *bounds = Some(Bounds { min: p, max: p }),
            Some(b) => {
                b.min.x = b.min.x.min(p.x);
                b.min.y = b.min.y.min(p.y);
                b.max.x = b.max.x.max(p.x);
                b.max.y = b.max.y.max(p.y);
            }
        }
    }
}

impl Polygon {
    /// A polygon without holes.
    pub fn new(exterior: Vec<GroundPoint>) -> Self {
        Self { exterior, holes: Vec::new() }
    }

    /// Area in square metres: the exterior's minus the holes'.
    pub fn area(&self) -> f64 {
        ring_area(&self.exterior).abs() - self.holes.iter().map(|h| ring_area(h).abs()).sum::<f64>()
    }

    /// Whether `p` lies inside the exterior and outside every hole (even–odd rule; points on
    /// an edge may go either way).
    pub fn contains(&self, p: GroundPoint) -> bool {
        ring_contains(&self.exterior, p) && !self.holes.iter().any(|h| ring_contains(h, p))
    }

    fn points(&self) -> impl Iterator<Item = GroundPoint> + '_ {
        self.exterior.iter().chain(self.holes.iter().flatten()).copied()
    }
}

impl Exit {
    fn points(&self) -> Box<dyn Iterator<Item = GroundPoint> + '_> {
        match &self.geometry {
            ExitGeometry::Line(l) => Box::new(l.iter().copied()),
            ExitGeometry::Area(p) => Box::new(p.points()),
        }
    }
}

impl Scene {
    /// The bounding box of every road, crosswalk, exit and obstacle; `None` for an empty scene.
    pub fn bounds(&self) -> Option<Bounds> {
        let mut b = None;
        let polys = self.road.iter().chain(&self.crosswalks).chain(&self.obstacles);
        for p in polys.flat_map(Polygon::points).chain(self.exits.iter().flat_map(Exit::points)) {
            Bounds::include(&mut b, p);
        }
        b
    }

    /// The exit with this id.
    pub fn exit(&self, id: u32) -> Option<&Exit> {
        self.exits.iter().find(|e| e.id == id)
    }

    /// Check the scene as the writer needs it (the reader checks the same on the file); errors
    /// name the in-memory path, e.g. `road[0].holes[1]`.
    pub fn validate(&self, source: &Path) -> Result<()> {
        let key = |k: String, m: String| FormatError::key(source, k, m);
        if self.road.is_empty() {
            return Err(key("road".into(), "the scene has no road polygon".into()));
        }
        let groups = [("road", &self.road), ("crosswalks", &self.crosswalks), ("obstacles", &self.obstacles)];
        for (name, polys) in groups {
            for (i, p) in polys.iter().enumerate() {
                check_polygon(p, &format!("{name}[{i}]")).map_err(|(k, m)| key(k, m))?;
            }
        }
        let mut seen = HashMap::new();
        for (i, e) in self.exits.iter().enumerate() {
            if let Some(first) = seen.insert(e.id, i) {
                return Err(key(
                    format!("exits[{i}].id"),
                    format!("exit id {} is already used by exits[{first}]", e.id),
                ));
            }
            let at = format!("exits[{i}].geometry");
            match &e.geometry {
                ExitGeometry::Line(l) => check_line(l, &at),
                ExitGeometry::Area(p) => check_polygon(p, &at),
            }
            .map_err(|(k, m)| key(k, m))?;
        }
        Ok(())
    }
}

impl Scene {
    /// The drivable surface as the simulator sees it: the union of the road polygons (lanelet maps
    /// overlap them where lanes merge or run side by side) minus the union of the obstacles, as
    /// polygons that do not overlap, with holes. Its boundary is the only road edge: the edges
    /// between overlapping road polygons are inside it and bound nothing. Any scene file may be
    /// drawn with overlapping polygons; the reader keeps them as drawn and this makes one surface.
    pub fn drivable_surface(&self) -> Vec<Polygon> {
        difference(&self.road, &self.obstacles)
    }
}

/// The union of polygons (a point is in it when it is inside some polygon's exterior and
/// outside that polygon's holes), as polygons that do not overlap, exteriors counter-clockwise
/// and holes clockwise. Coordinates are snapped to the library's integer grid (about 1e-9 of
/// the polygons' extent).
pub fn union(polys: &[Polygon]) -> Vec<Polygon> {
    difference(polys, &[])
}

/// The part of the union of `a` outside the union of `b` (see [`union`]).
pub fn difference(a: &[Polygon], b: &[Polygon]) -> Vec<Polygon> {
    use i_overlay::core::fill_rule::FillRule;
    use i_overlay::core::overlay_rule::OverlayRule;
    use i_overlay::float::overlay::FloatOverlay;
    let subj = contours(a);
    if subj.is_empty() {
        return Vec::new();
    }
    let clip = contours(b);
    // every polygon's rings are oriented (exterior counter-clockwise, holes clockwise), so a
    // point's winding number is how many polygons cover it: positive means in the union (a hole
    // drawn outside its exterior winds negative and covers nothing)
    let shapes = if clip.is_empty() {
        FloatOverlay::with_subj(&subj).overlay(OverlayRule::Subject, FillRule::Positive)
    } else {
        FloatOverlay::with_subj_and_clip(&subj, &clip).overlay(OverlayRule::Difference, FillRule::Positive)
    };
    let ring = |c: &Vec<[f64; 2]>| -> Option<Vec<GroundPoint>> {
        let r: Vec<GroundPoint> = c.iter().map(|q| GroundPoint::new(q[0], q[1])).collect();
        (r.len() >= 3 && ring_area(&r) != 0.0).then_some(r)
    };
    shapes
        .iter()
        .filter_map(|shape| {
            let exterior = ring(shape.first()?)?;
            Some(Polygon { exterior, holes: shape.iter().skip(1).filter_map(ring).collect() })
        })
        .collect()
}

/// The rings of `polys` for the overlay: exteriors counter-clockwise, holes clockwise, finite
/// rings of at least three corners only.
fn contours(polys: &[Polygon]) -> Vec<Vec<[f64; 2]>> {
    let oriented = |r: &[GroundPoint], ccw: bool| -> Option<Vec<[f64; 2]>> {
        let a = ring_area(r);
        if r.len() < 3 || !a.is_finite() || a == 0.0 {
            return None;
        }
        let mut out: Vec<[f64; 2]> = r.iter().map(|p| [p.x, p.y]).collect();
        if (a > 0.0) != ccw {
            out.reverse();
        }
        Some(out)
    };
    let mut out = Vec::new();
    for p in polys {
        let Some(ext) = oriented(&p.exterior, true) else { continue };
        out.push(ext);
        out.extend(p.holes.iter().filter_map(|h| oriented(h, false)));
    }
    out
}

/// Twice-signed shoelace area / 2 of an open ring (positive counter-clockwise).
fn ring_area(ring: &[GroundPoint]) -> f64 {
    let n = ring.len();
    if n < 3 {
        return 0.0;
    }
    let mut s = 0.0;
    for i in 0..n {
        let a = ring[i];
        let b = ring[(i + 1) % n];
        s += a.x * b.y - b.x * a.y;
    }
    0.5 * s
}

fn ring_contains(ring: &[GroundPoint], p: GroundPoint) -> bool {
    let n = ring.len();
    let mut inside = false;
    for i in 0..n {
        let a = ring[i];
        let b = ring[(i + n - 1) % n];
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
    }
    inside
}

/// Checks on an open ring: enough corners, finite, non-zero area. Errors carry the path suffix.
fn check_ring(ring: &[GroundPoint], at: &str) -> std::result::Result<(), (String, String)> {
    for (j, p) in ring.iter().enumerate() {
        if !p.x.is_finite() || !p.y.is_finite() {
            return Err((format!("{at}[{j}]"), format!("not finite: [{}, {}]", p.x, p.y)));
        }
    }
    let closed = ring.len() >= 2 && ring.first() == ring.last();
    let corners = if closed { ring.len() - 1 } else { ring.len() };
    if corners < 3 {
        return Err((
            at.to_string(),
            format!(
                "ring has {} positions closed; a ring needs at least 4 (3 corners and the first repeated)",
                corners + 1
            ),
        ));
    }
    let area = ring_area(ring);
    if !area.is_finite() {
        return Err((at.to_string(), "ring area overflows (coordinates too large for metres)".into()));
    }
    if area == 0.0 {
        return Err((at.to_string(), "ring has zero area (its corners are collinear)".into()));
    }
    Ok(())
}

fn check_polygon(p: &Polygon, at: &str) -> std::result::Result<(), (String, String)> {
    check_ring(&p.exterior, &format!("{at}.exterior"))?;
    for (h, hole) in p.holes.iter().enumerate() {
        check_ring(hole, &format!("{at}.holes[{h}]"))?;
    }
    Ok(())
}

fn check_line(l: &[GroundPoint], at: &str) -> std::result::Result<(), (String, String)> {
    for (j, p) in l.iter().enumerate() {
        if !p.x.is_finite() || !p.y.is_finite() {
            return Err((format!("{at}[{j}]"), format!("not finite: [{}, {}]", p.x, p.y)));
        }
    }
    if l.len() < 2 || l.iter().all(|p| Some(p) == l.first()) {
        return Err((at.to_string(), "an exit line needs at least two distinct positions".into()));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
