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
use crate::formats::config::{line_at, read_text, strip_bom, write_text_atomic, MEMORY};
use crate::GroundPoint;
use serde_json::{Map, Value};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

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

// ---------------------------------------------------------------------------------------------
// Reading

/// One step of a JSON path.
#[derive(Debug, Clone)]
enum Seg {
    Key(&'static str),
    Index(usize),
}

/// A JSON path such as `features[3].geometry.coordinates[0]`.
#[derive(Debug, Clone, Default)]
struct JPath(Vec<Seg>);

impl JPath {
    fn key(&self, k: &'static str) -> JPath {
        let mut p = self.clone();
        p.0.push(Seg::Key(k));
        p
    }

    fn index(&self, i: usize) -> JPath {
        let mut p = self.clone();
        p.0.push(Seg::Index(i));
        p
    }

    fn render(&self) -> String {
        let mut s = String::new();
        for seg in &self.0 {
            match seg {
                Seg::Key(k) => {
                    if !s.is_empty() {
                        s.push('.');
                    }
                    s.push_str(k);
                }
                Seg::Index(i) => {
                    s.push('[');
                    s.push_str(&i.to_string());
                    s.push(']');
                }
            }
        }
        s
    }
}

/// Finds the line of a JSON path in text that is already known to be valid JSON.
struct Scanner<'a> {
    b: &'a [u8],
    i: usize,
}

impl Scanner<'_> {
    fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    fn ws(&mut self) {
        while matches!(self.peek(), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            self.i += 1;
        }
    }

    /// At a `"`: skip the string, returning the raw bytes between the quotes.
    fn string(&mut self) -> Option<&[u8]> {
        if self.peek()? != b'"' {
            return None;
        }
        let start = self.i + 1;
        self.i += 1;
        loop {
            match self.peek()? {
                b'\\' => self.i += 2,
                b'"' => {
                    let s = self.b.get(start..self.i)?;
                    self.i += 1;
                    return Some(s);
                }
                _ => self.i += 1,
            }
        }
    }

    /// Skip one value of any kind (iteratively, so nesting depth costs no stack).
    fn skip_value(&mut self) -> Option<()> {
        let mut depth = 0usize;
        loop {
            self.ws();
            match self.peek()? {
                b'"' => {
                    self.string()?;
                }
                b'[' | b'{' => {
                    depth += 1;
                    self.i += 1;
                    continue;
                }
                b']' | b'}' => {
                    depth = depth.checked_sub(1)?;
                    self.i += 1;
                }
                b',' | b':' if depth > 0 => {
                    self.i += 1;
                    continue;
                }
                _ => {
                    while !matches!(self.peek(), None | Some(b',' | b']' | b'}' | b' ' | b'\t' | b'\n' | b'\r')) {
                        self.i += 1;
                    }
                }
            }
            if depth == 0 {
                return Some(());
            }
        }
    }

    /// Move to the start of the member/element `seg` of the container at the cursor.
    fn enter(&mut self, seg: &Seg) -> Option<()> {
        self.ws();
        match seg {
            Seg::Key(k) => {
                if self.peek()? != b'{' {
                    return None;
                }
                self.i += 1;
                loop {
                    self.ws();
                    let name = self.string()?;
                    let hit = name == k.as_bytes();
                    self.ws();
                    if self.peek()? != b':' {
                        return None;
                    }
                    self.i += 1;
                    self.ws();
                    if hit {
                        return Some(());
                    }
                    self.skip_value()?;
                    self.ws();
                    if self.peek()? != b',' {
                        return None;
                    }
                    self.i += 1;
                }
            }
            Seg::Index(n) => {
                if self.peek()? != b'[' {
                    return None;
                }
                self.i += 1;
                for _ in 0..*n {
                    self.skip_value()?;
                    self.ws();
                    if self.peek()? != b',' {
                        return None;
                    }
                    self.i += 1;
                }
                self.ws();
                if self.peek()? == b']' {
                    return None;
                }
                Some(())
            }
        }
    }
}

/// The 1-based line where the value at `path` starts, or where its deepest present part starts.
fn locate(text: &str, path: &JPath) -> Option<usize> {
    let mut s = Scanner { b: text.as_bytes(), i: 0 };
    let mut best = None;
    for seg in &path.0 {
        if s.enter(seg).is_none() {
            break;
        }
        best = Some(line_at(text, s.i));
    }
    best
}

struct Reader<'a> {
    text: &'a str,
    source: &'a Path,
}

impl Reader<'_> {
    fn err(&self, path: &JPath, message: impl Into<String>) -> FormatError {
        let field = path.render();
        FormatError {
            location: Location {
                file: self.source.to_path_buf(),
                line: locate(self.text, path).or(Some(1)),
                field: if field.is_empty() { None } else { Some(field) },
            },
            message: message.into(),
        }
    }

    fn object<'v>(&self, v: &'v Value, path: &JPath, what: &str) -> Result<&'v Map<String, Value>> {
        v.as_object().ok_or_else(|| self.err(path, format!("{what} must be a JSON object, got {}", type_name(v))))
    }

    fn member<'v>(&self, obj: &'v Map<String, Value>, path: &JPath, key: &'static str) -> Result<&'v Value> {
        match obj.get(key) {
            Some(v) => Ok(v),
            None => Err(self.err(&path.key(key), format!("missing member `{key}`"))),
        }
    }

    fn optional_string(&self, obj: &Map<String, Value>, path: &JPath, key: &'static str) -> Result<Option<String>> {
        match obj.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.clone())),
            Some(v) => Err(self.err(&path.key(key), format!("must be a string, got {}", type_name(v)))),
        }
    }

    fn array<'v>(&self, v: &'v Value, path: &JPath, what: &str) -> Result<&'v Vec<Value>> {
        v.as_array().ok_or_else(|| self.err(path, format!("{what} must be an array, got {}", type_name(v))))
    }

    fn position(&self, v: &Value, path: &JPath) -> Result<GroundPoint> {
        let a = self.array(v, path, "a position")?;
        if a.len() != 2 && a.len() != 3 {
            return Err(self.err(path, format!("a position must be [x, y] (or [x, y, z]), got {} numbers", a.len())));
        }
        let mut xy = [0.0; 2];
        for (k, slot) in xy.iter_mut().enumerate() {
            let p = path.index(k);
            let x = a.get(k).and_then(Value::as_f64).ok_or_else(|| self.err(&p, "not a number"))?;
            if !x.is_finite() {
                return Err(self.err(&p, format!("not finite: {x}")));
            }
            *slot = x;
        }
        if let Some(z) = a.get(2) {
            if !z.is_number() {
                return Err(self.err(&path.index(2), "not a number"));
            }
        }
        Ok(GroundPoint::new(xy[0], xy[1]))
    }

    fn positions(&self, v: &Value, path: &JPath) -> Result<Vec<GroundPoint>> {
        let a = self.array(v, path, "coordinates")?;
        a.iter().enumerate().map(|(j, p)| self.position(p, &path.index(j))).collect()
    }

    /// A ring, normalised to open form and checked.
    fn ring(&self, v: &Value, path: &JPath) -> Result<Vec<GroundPoint>> {
        let mut ring = self.positions(v, path)?;
        check_ring(&ring, "").map_err(|(_, m)| self.err(path, m))?;
        if ring.len() >= 2 && ring.first() == ring.last() {
            ring.pop();
        }
        Ok(ring)
    }

    /// Polygon coordinates: an array of rings, exterior first.
    fn polygon(&self, v: &Value, path: &JPath) -> Result<Polygon> {
        let rings = self.array(v, path, "polygon coordinates")?;
        if rings.is_empty() {
            return Err(self.err(path, "a polygon needs an exterior ring"));
        }
        let mut out = Polygon::default();
        for (r, ring) in rings.iter().enumerate() {
            let ring = self.ring(ring, &path.index(r))?;
            if r == 0 {
                out.exterior = ring;
            } else {
                out.holes.push(ring);
            }
        }
        Ok(out)
    }

    /// The geometry type and coordinates of a feature.
    fn geometry<'v>(&self, feature: &'v Map<String, Value>, path: &JPath) -> Result<(&'v str, &'v Value, JPath)> {
        let gpath = path.key("geometry");
        let g = match feature.get("geometry") {
            None | Some(Value::Null) => return Err(self.err(&gpath, "the feature has no geometry")),
            Some(g) => self.object(g, &gpath, "a geometry")?,
        };
        let tpath = gpath.key("type");
        let kind = match self.member(g, &gpath, "type")? {
            Value::String(s) => s.as_str(),
            v => return Err(self.err(&tpath, format!("must be a string, got {}", type_name(v)))),
        };
        let cpath = gpath.key("coordinates");
        let coords = self.member(g, &gpath, "coordinates").map_err(|e| {
            if kind == "GeometryCollection" {
                self.err(&tpath, "a GeometryCollection is not supported; use MultiPolygon or separate features")
            } else {
                e
            }
        })?;
        Ok((kind, coords, cpath))
    }

    /// The polygons of a road, crosswalk or obstacle feature.
    fn areas(&self, feature: &Map<String, Value>, path: &JPath, kind: &str) -> Result<Vec<Polygon>> {
        let (gtype, coords, cpath) = self.geometry(feature, path)?;
        match gtype {
            "Polygon" => Ok(vec![self.polygon(coords, &cpath)?]),
            "MultiPolygon" => {
                let polys = self.array(coords, &cpath, "MultiPolygon coordinates")?;
                polys.iter().enumerate().map(|(k, p)| self.polygon(p, &cpath.index(k))).collect()
            }
            other => Err(self.err(
                &path.key("geometry").key("type"),
                format!("a {kind} must be a Polygon or MultiPolygon, got {other:?}"),
            )),
        }
    }

    fn exit(&self, feature: &Map<String, Value>, props: &Map<String, Value>, path: &JPath) -> Result<Exit> {
        let ppath = path.key("properties");
        let idpath = ppath.key("id");
        let id = match props.get("id") {
            None | Some(Value::Null) => return Err(self.err(&idpath, "an exit needs an integer `id`")),
            Some(v) => v.as_u64().and_then(|i| u32::try_from(i).ok()).ok_or_else(|| {
                self.err(&idpath, format!("an exit id must be an integer in 0..=4294967295, got {v}"))
            })?,
        };
        let name = self.optional_string(props, &ppath, "name")?;
        let (gtype, coords, cpath) = self.geometry(feature, path)?;
        let geometry = match gtype {
            "LineString" => {
                let line = self.positions(coords, &cpath)?;
                check_line(&line, "").map_err(|(_, m)| self.err(&cpath, m))?;
                ExitGeometry::Line(line)
            }
            "Polygon" => ExitGeometry::Area(self.polygon(coords, &cpath)?),
            other => {
                return Err(self.err(
                    &path.key("geometry").key("type"),
                    format!("an exit must be a LineString or Polygon, got {other:?}"),
                ))
            }
        };
        Ok(Exit { id, name, geometry })
    }

    fn scene(&self, root: &Value) -> Result<Scene> {
        let top = JPath::default();
        let obj = self.object(root, &top, "a GeoJSON file")?;
        match self.member(obj, &top, "type")? {
            Value::String(s) if s == "FeatureCollection" => {}
            v => return Err(self.err(&top.key("type"), format!("expected \"FeatureCollection\", got {v}"))),
        }
        let mut scene = Scene { name: self.optional_string(obj, &top, "name")?, ..Scene::default() };
        let fpath = top.key("features");
        let features = self.array(self.member(obj, &top, "features")?, &fpath, "`features`")?;
        let mut ids: HashMap<u32, usize> = HashMap::new();
        for (i, f) in features.iter().enumerate() {
            let path = fpath.index(i);
            let feature = self.object(f, &path, "a feature")?;
            match self.member(feature, &path, "type")? {
                Value::String(s) if s == "Feature" => {}
                v => return Err(self.err(&path.key("type"), format!("expected \"Feature\", got {v}"))),
            }
            let ppath = path.key("properties");
            let props = match feature.get("properties") {
                None | Some(Value::Null) => {
                    return Err(self.err(&ppath.key("kind"), "the feature has no `properties.kind`"))
                }
                Some(p) => self.object(p, &ppath, "`properties`")?,
            };
            let kpath = ppath.key("kind");
            let kind = match self.member(props, &ppath, "kind")? {
                Value::String(s) => s.as_str(),
                v => return Err(self.err(&kpath, format!("must be a string, got {}", type_name(v)))),
            };
            match kind {
                "road" | "crosswalk" | "obstacle" => {
                    self.optional_string(props, &ppath, "name")?;
                    let polys = self.areas(feature, &path, kind)?;
                    let dest = match kind {
                        "road" => &mut scene.road,
                        "crosswalk" => &mut scene.crosswalks,
                        _ => &mut scene.obstacles,
                    };
                    dest.extend(polys);
                }
                "exit" => {
                    let exit = self.exit(feature, props, &path)?;
                    if let Some(first) = ids.insert(exit.id, i) {
                        return Err(self.err(
                            &ppath.key("id"),
                            format!("exit id {} is already used by features[{first}]", exit.id),
                        ));
                    }
                    scene.exits.push(exit);
                }
                other => {
                    return Err(self.err(
                        &kpath,
                        format!("unknown kind {other:?} (expected one of road, crosswalk, exit, obstacle)"),
                    ))
                }
            }
        }
        if scene.road.is_empty() {
            return Err(self.err(&fpath, "the scene has no road feature (properties.kind = \"road\")"));
        }
        Ok(scene)
    }
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Parse scene GeoJSON text; errors name `source`, the line and the JSON path of the value.
pub fn parse_scene(text: &str, source: &Path) -> Result<Scene> {
    let text = strip_bom(text);
    let root: Value = serde_json::from_str(text).map_err(|e| {
        let msg = e.to_string();
        let msg = match msg.rfind(" at line ") {
            Some(k) => msg.get(..k).unwrap_or(&msg).to_string(),
            None => msg,
        };
        let message = format!("invalid JSON: {msg} (column {})", e.column());
        if e.line() == 0 {
            FormatError::file(source, message)
        } else {
            FormatError::line(source, e.line(), message)
        }
    })?;
    Reader { text, source }.scene(&root)
}

/// Read and validate a scene file.
pub fn read_scene(path: &Path) -> Result<Scene> {
    let text = read_text(path)?;
    parse_scene(&text, path)
}

// ---------------------------------------------------------------------------------------------
// Writing

/// A JSON string literal.
fn json_str(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into())
}

/// A JSON number (the writer validates first, so it is finite; shortest round-trip digits).
fn json_num(v: f64) -> String {
    serde_json::to_string(&v).unwrap_or_else(|_| "null".into())
}

/// Positions one per line at `indent`, closing the ring when `close` and it is not closed.
fn write_positions(out: &mut String, points: &[GroundPoint], close: bool, indent: &str) {
    let mut all: Vec<GroundPoint> = points.to_vec();
    if close {
        if let (Some(&first), Some(last)) = (points.first(), points.last()) {
            if first != *last {
                all.push(first);
            }
        }
    }
    out.push_str("[\n");
    for (k, p) in all.iter().enumerate() {
        let sep = if k + 1 < all.len() { "," } else { "" };
        let _ = writeln!(out, "{indent}  [{}, {}]{sep}", json_num(p.x), json_num(p.y));
    }
    out.push_str(indent);
    out.push(']');
}

fn write_polygon(out: &mut String, p: &Polygon, indent: &str) {
    out.push_str("[\n");
    let inner = format!("{indent}  ");
    let rings: Vec<&Vec<GroundPoint>> = std::iter::once(&p.exterior).chain(&p.holes).collect();
    for (r, ring) in rings.iter().enumerate() {
        out.push_str(&inner);
        write_positions(out, ring, true, &inner);
        out.push_str(if r + 1 < rings.len() { ",\n" } else { "\n" });
    }
    out.push_str(indent);
    out.push(']');
}

/// One feature, without a trailing comma or newline.
fn write_feature(out: &mut String, props: &str, geometry: &str, coordinates: &dyn Fn(&mut String, &str)) {
    let _ = write!(
        out,
        "    {{\n      \"type\": \"Feature\",\n      \"properties\": {props},\n      \"geometry\": {{\n        \"type\": \"{geometry}\",\n        \"coordinates\": "
    );
    coordinates(out, "        ");
    out.push_str("\n      }\n    }");
}

fn render(scene: &Scene) -> String {
    let mut out = String::from("{\n  \"type\": \"FeatureCollection\",\n");
    if let Some(name) = &scene.name {
        let _ = writeln!(out, "  \"name\": {},", json_str(name));
    }
    out.push_str("  \"features\": [");
    let mut first = true;
    let mut sep = |out: &mut String| {
        out.push_str(if first { "\n" } else { ",\n" });
        first = false;
    };
    let groups = [("road", &scene.road), ("crosswalk", &scene.crosswalks), ("obstacle", &scene.obstacles)];
    for (kind, polys) in groups {
        for p in polys {
            sep(&mut out);
            write_feature(&mut out, &format!("{{ \"kind\": \"{kind}\" }}"), "Polygon", &|o, i| write_polygon(o, p, i));
        }
    }
    for e in &scene.exits {
        sep(&mut out);
        let mut props = format!("{{ \"kind\": \"exit\", \"id\": {}", e.id);
        if let Some(name) = &e.name {
            let _ = write!(props, ", \"name\": {}", json_str(name));
        }
        props.push_str(" }");
        match &e.geometry {
            ExitGeometry::Line(l) => {
                write_feature(&mut out, &props, "LineString", &|o, i| write_positions(o, l, false, i))
            }
            ExitGeometry::Area(p) => write_feature(&mut out, &props, "Polygon", &|o, i| write_polygon(o, p, i)),
        }
    }
    out.push_str(if first { "]\n}\n" } else { "\n  ]\n}\n" });
    out
}

/// Validate and render a scene as pretty-printed GeoJSON with closed rings (errors are reported
/// against [`MEMORY`]).
pub fn format_scene(scene: &Scene) -> Result<String> {
    scene.validate(Path::new(MEMORY))?;
    Ok(render(scene))
}

/// Validate and write a scene file (through a temporary file renamed into place).
pub fn write_scene(path: &Path, scene: &Scene) -> Result<()> {
    scene.validate(path)?;
    write_text_atomic(path, &render(scene))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn p() -> &'static Path {
        Path::new("scene.geojson")
    }

    fn sq(x: f64, y: f64, s: f64) -> Vec<GroundPoint> {
        vec![
            GroundPoint::new(x, y),
            GroundPoint::new(x + s, y),
            GroundPoint::new(x + s, y + s),
            GroundPoint::new(x, y + s),
        ]
    }

    fn example() -> Scene {
        Scene {
            name: Some("test crossing".into()),
            road: vec![
                Polygon { exterior: sq(-20.0, -20.0, 40.0), holes: vec![sq(-2.0, -2.0, 4.0)] },
                Polygon::new(sq(20.0, -5.0, 10.0)),
            ],
            crosswalks: vec![Polygon::new(sq(-20.0, 10.0, 3.0))],
            exits: vec![
                Exit {
                    id: 0,
                    name: Some("north".into()),
                    geometry: ExitGeometry::Line(vec![GroundPoint::new(-5.0, 20.0), GroundPoint::new(5.0, 20.0)]),
                },
                Exit { id: 7, name: None, geometry: ExitGeometry::Area(Polygon::new(sq(30.0, -5.0, 1.0))) },
            ],
            obstacles: vec![Polygon::new(vec![
                GroundPoint::new(0.0, 0.0),
                GroundPoint::new(1.0, 0.0),
                GroundPoint::new(0.0, 1.0),
            ])],
        }
    }

    /// A hand-written file, one member per line, to check line numbers.
    const FILE: &str = r#"{
  "type": "FeatureCollection",
  "name": "hand made",
  "crs": { "type": "name", "properties": { "name": "local" } },
  "features": [
    { "type": "Feature", "properties": { "kind": "road", "fid": 1 },
      "geometry": { "type": "Polygon", "coordinates": [
        [[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]
      ] } },
    { "type": "Feature", "properties": { "kind": "exit", "id": 3, "name": "east" },
      "geometry": { "type": "LineString", "coordinates": [[10, 0], [10, 10]] } },
    { "type": "Feature", "properties": { "kind": "obstacle", "name": null },
      "geometry": { "type": "MultiPolygon", "coordinates": [
        [[[1, 1], [2, 1], [2, 2, 0.5], [1, 1]]],
        [[[5, 5], [6, 5], [6, 6]]]
      ] } }
  ]
}
"#;

    fn assert_err(text: &str, line: usize, field: &str, needle: &str) {
        let e = parse_scene(text, p()).unwrap_err();
        assert_eq!(e.location.file, p(), "{e}");
        assert_eq!(e.location.field.as_deref(), Some(field), "{e}");
        assert_eq!(e.location.line, Some(line), "{e}");
        assert!(e.message.contains(needle), "{e}");
    }

    #[test]
    fn hand_made_file_reads() {
        let s = parse_scene(FILE, p()).unwrap();
        assert_eq!(s.name.as_deref(), Some("hand made"));
        assert_eq!(s.road.len(), 1);
        assert_eq!(s.road[0].exterior.len(), 4, "closing position dropped");
        assert_eq!(s.road[0].area(), 100.0);
        assert_eq!(s.exits.len(), 1);
        assert_eq!(s.exits[0].id, 3);
        assert_eq!(s.exit(3).and_then(|e| e.name.as_deref()), Some("east"));
        assert_eq!(s.obstacles.len(), 2);
        assert_eq!(s.obstacles[0].exterior.len(), 3);
        assert_eq!(s.obstacles[1].exterior.len(), 3, "an unclosed ring is accepted");
        let b = s.bounds().unwrap();
        assert_eq!((b.min, b.max), (GroundPoint::new(0.0, 0.0), GroundPoint::new(10.0, 10.0)));
        assert_eq!((b.width(), b.height()), (10.0, 10.0));
        assert!(b.contains(GroundPoint::new(5.0, 5.0)));
        // writing and reading back gives the same scene
        let again = parse_scene(&format_scene(&s).unwrap(), p()).unwrap();
        assert_eq!(again, s);
    }

    #[test]
    fn polygon_helpers() {
        let poly = &example().road[0];
        assert_eq!(poly.area(), 1600.0 - 16.0);
        assert!(poly.contains(GroundPoint::new(10.0, 10.0)));
        assert!(!poly.contains(GroundPoint::new(0.0, 0.5)), "in the hole");
        assert!(!poly.contains(GroundPoint::new(30.0, 0.0)));
        assert_eq!(Scene::default().bounds(), None);
        let b = example().bounds().unwrap();
        assert_eq!((b.min, b.max), (GroundPoint::new(-20.0, -20.0), GroundPoint::new(31.0, 20.0)));
    }

    #[test]
    fn written_file_is_geojson_with_closed_rings() {
        let text = format_scene(&example()).unwrap();
        let v: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["type"], "FeatureCollection");
        let ring = v["features"][0]["geometry"]["coordinates"][0].as_array().unwrap();
        assert_eq!(ring.len(), 5);
        assert_eq!(ring.first(), ring.last());
        assert!(text.starts_with("{\n  \"type\": \"FeatureCollection\""));
        assert!(text.contains('\n'), "pretty-printed");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.geojson");
        write_scene(&path, &example()).unwrap();
        assert_eq!(read_scene(&path).unwrap(), example());
        let e = read_scene(&dir.path().join("absent.geojson")).unwrap_err();
        assert!(e.message.contains("cannot read"));
    }

    #[test]
    fn closed_rings_in_memory_are_not_doubled() {
        let mut s = example();
        let mut ring = sq(0.0, 0.0, 1.0);
        ring.push(ring[0]);
        s.crosswalks = vec![Polygon::new(ring)];
        let back = parse_scene(&format_scene(&s).unwrap(), p()).unwrap();
        assert_eq!(back.crosswalks[0].exterior, sq(0.0, 0.0, 1.0));
    }

    #[test]
    fn syntax_errors_have_lines() {
        let e = parse_scene("{\n  \"type\": \"FeatureCollection\",\n  \"features\": [\n}\n", p()).unwrap_err();
        assert_eq!(e.location.line, Some(4), "{e}");
        assert!(e.message.starts_with("invalid JSON"), "{e}");
        let e = parse_scene("", p()).unwrap_err();
        assert_eq!(e.location.line, Some(1), "{e}");
        let e = parse_scene(&FILE.replace("[10, 0], [10, 10]]", "[1e400, 0], [10, 10]]"), p()).unwrap_err();
        assert_eq!(e.location.line, Some(11), "{e}");
    }

    #[test]
    fn top_level_is_checked() {
        let e = parse_scene("[1, 2]", p()).unwrap_err();
        assert_eq!(e.location.field, None);
        assert!(e.message.contains("object"));
        assert_err(&FILE.replace("\"FeatureCollection\"", "\"Feature\""), 2, "type", "FeatureCollection");
        assert_err("{\"type\": \"FeatureCollection\"}", 1, "features", "missing");
        assert_err(&FILE.replace("\"name\": \"hand made\"", "\"name\": 5"), 3, "name", "string");
    }

    #[test]
    fn unknown_kind_is_named() {
        assert_err(
            &FILE.replace("\"kind\": \"exit\"", "\"kind\": \"lane\""),
            10,
            "features[1].properties.kind",
            "\"lane\"",
        );
        assert_err(&FILE.replace("\"kind\": \"road\", ", ""), 6, "features[0].properties.kind", "missing");
        assert_err(&FILE.replace("\"kind\": \"road\"", "\"kind\": 1"), 6, "features[0].properties.kind", "string");
        assert_err(&FILE.replace("{ \"kind\": \"road\", \"fid\": 1 }", "null"), 6, "features[0].properties.kind", "no");
    }

    #[test]
    fn short_and_degenerate_rings_are_rejected() {
        let t = FILE.replace("[[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]", "[[0, 0], [10, 0], [0, 0]]");
        assert_err(&t, 8, "features[0].geometry.coordinates[0]", "at least 4");
        let t = FILE.replace("[[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]", "[[0, 0], [10, 0], [20, 0], [0, 0]]");
        assert_err(&t, 8, "features[0].geometry.coordinates[0]", "zero area");
        let t = FILE.replace("\"coordinates\": [\n        [[0, 0]", "\"coordinates\": [\n        [[0, \"a\"]");
        assert_err(&t, 8, "features[0].geometry.coordinates[0][0][1]", "not a number");
        let t = FILE.replace("[2, 2, 0.5]", "[2]");
        assert_err(&t, 14, "features[2].geometry.coordinates[0][0][2]", "[x, y]");
        let t = FILE.replace("[2, 2, 0.5]", "[2, 2, 0.5, 1]");
        assert_err(&t, 14, "features[2].geometry.coordinates[0][0][2]", "[x, y]");
        let t = FILE.replace("[[10, 0], [10, 10]]", "[[10, 0]]");
        assert_err(&t, 11, "features[1].geometry.coordinates", "two distinct");
        let t = FILE.replace(
            "\"coordinates\": [\n        [[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]\n      ]",
            "\"coordinates\": []",
        );
        assert_err(&t, 7, "features[0].geometry.coordinates", "exterior");
    }

    #[test]
    fn geometry_types_are_checked() {
        let t = FILE.replace("\"type\": \"LineString\"", "\"type\": \"Point\"");
        assert_err(&t, 11, "features[1].geometry.type", "LineString or Polygon");
        let t = FILE.replace("\"type\": \"MultiPolygon\"", "\"type\": \"LineString\"");
        assert_err(&t, 13, "features[2].geometry.type", "Polygon or MultiPolygon");
        let t = FILE.replace(
            "\"geometry\": { \"type\": \"LineString\", \"coordinates\": [[10, 0], [10, 10]] }",
            "\"geometry\": null",
        );
        assert_err(&t, 11, "features[1].geometry", "no geometry");
        let t = FILE.replace(
            "{ \"type\": \"LineString\", \"coordinates\": [[10, 0], [10, 10]] }",
            "{ \"type\": \"GeometryCollection\", \"geometries\": [] }",
        );
        assert_err(&t, 11, "features[1].geometry.type", "GeometryCollection");
        let t = FILE.replace(
            "{ \"type\": \"Feature\", \"properties\": { \"kind\": \"exit\"",
            "{ \"type\": \"Thing\", \"properties\": { \"kind\": \"exit\"",
        );
        assert_err(&t, 10, "features[1].type", "Feature");
    }

    #[test]
    fn exit_ids_are_checked() {
        let dup = FILE.replace(
            "\"coordinates\": [[10, 0], [10, 10]] } },",
            "\"coordinates\": [[10, 0], [10, 10]] } },\n    { \"type\": \"Feature\", \"properties\": { \"kind\": \"exit\", \"id\": 3 },\n      \"geometry\": { \"type\": \"LineString\", \"coordinates\": [[0, 0], [0, 10]] } },",
        );
        assert_err(&dup, 12, "features[2].properties.id", "already used by features[1]");
        assert_err(&FILE.replace("\"id\": 3, ", ""), 10, "features[1].properties.id", "integer");
        assert_err(&FILE.replace("\"id\": 3", "\"id\": -3"), 10, "features[1].properties.id", "integer");
        assert_err(&FILE.replace("\"id\": 3", "\"id\": 2.5"), 10, "features[1].properties.id", "integer");
        assert_err(&FILE.replace("\"id\": 3", "\"id\": 4294967296"), 10, "features[1].properties.id", "integer");
        assert_err(&FILE.replace("\"id\": 3", "\"id\": \"3\""), 10, "features[1].properties.id", "integer");
        assert_err(&FILE.replace("\"name\": \"east\"", "\"name\": [1]"), 10, "features[1].properties.name", "string");
    }

    #[test]
    fn a_scene_needs_a_road() {
        let t = FILE.replace("\"kind\": \"road\"", "\"kind\": \"crosswalk\"");
        assert_err(&t, 5, "features", "no road");
        let e = format_scene(&Scene::default()).unwrap_err();
        assert_eq!(e.location.field.as_deref(), Some("road"));
    }

    #[test]
    fn writer_validates() {
        let mut s = example();
        s.exits[1].id = 0;
        assert_eq!(format_scene(&s).unwrap_err().location.field.as_deref(), Some("exits[1].id"));
        let mut s = example();
        s.road[0].holes[0][2].x = f64::NAN;
        assert_eq!(format_scene(&s).unwrap_err().location.field.as_deref(), Some("road[0].holes[0][2]"));
        let mut s = example();
        s.obstacles[0].exterior.pop();
        assert_eq!(format_scene(&s).unwrap_err().location.field.as_deref(), Some("obstacles[0].exterior"));
        let mut s = example();
        s.exits[0].geometry = ExitGeometry::Line(vec![GroundPoint::new(1.0, 1.0); 3]);
        assert_eq!(format_scene(&s).unwrap_err().location.field.as_deref(), Some("exits[0].geometry"));
        let e = write_scene(Path::new("/nonexistent/dir/s.geojson"), &example()).unwrap_err();
        assert!(e.message.contains("cannot write"));
    }

    #[test]
    fn locator_follows_paths() {
        let path = JPath::default().key("features").index(2).key("geometry").key("coordinates").index(1);
        assert_eq!(locate(FILE, &path), Some(15));
        let path = JPath::default().key("features").index(9);
        assert_eq!(locate(FILE, &path), Some(5));
        assert_eq!(locate("{\"a\\\"b\": [\"x]\", {\"c\": 1}], \"d\":\n 2}", &JPath::default().key("d")), Some(2));
        assert_eq!(locate("", &JPath::default().key("d")), None);
    }

    fn ring() -> impl Strategy<Value = Vec<GroundPoint>> {
        (-1e4f64..1e4, -1e4f64..1e4, 0.1f64..100.0, 3usize..9, 0.0f64..6.3, prop::collection::vec(0.5f64..1.0, 9))
            .prop_map(|(cx, cy, r, n, phase, scale)| {
                (0..n)
                    .map(|k| {
                        let a = phase + std::f64::consts::TAU * k as f64 / n as f64;
                        GroundPoint::new(cx + r * scale[k] * a.cos(), cy + r * scale[k] * a.sin())
                    })
                    .collect()
            })
    }

    fn polygon() -> impl Strategy<Value = Polygon> {
        (ring(), prop::collection::vec(ring(), 0..3)).prop_map(|(exterior, holes)| Polygon { exterior, holes })
    }

    fn scene() -> impl Strategy<Value = Scene> {
        let exit = (
            prop::option::of("\\PC{0,12}"),
            prop_oneof![
                (ring().prop_map(|mut r| {
                    r.truncate(2 + r.len() % 2);
                    r
                }))
                .prop_map(ExitGeometry::Line),
                polygon().prop_map(ExitGeometry::Area),
            ],
        );
        (
            prop::option::of("\\PC{0,16}"),
            prop::collection::vec(polygon(), 1..3),
            prop::collection::vec(polygon(), 0..3),
            prop::collection::vec(exit, 0..4),
            prop::collection::vec(polygon(), 0..3),
        )
            .prop_map(|(name, road, crosswalks, exits, obstacles)| Scene {
                name,
                road,
                crosswalks,
                exits: exits
                    .into_iter()
                    .enumerate()
                    .map(|(i, (name, geometry))| Exit { id: 3 * i as u32 + 1, name, geometry })
                    .collect(),
                obstacles,
            })
    }

    /// Equal up to the last bits of the coordinates (serde_json's default float parsing is not
    /// always correctly rounded; see the module notes).
    fn close(a: &[GroundPoint], b: &[GroundPoint]) -> bool {
        let eq = |x: f64, y: f64| x == y || (x - y).abs() <= 4.0 * f64::EPSILON * x.abs().max(y.abs());
        a.len() == b.len() && a.iter().zip(b).all(|(p, q)| eq(p.x, q.x) && eq(p.y, q.y))
    }

    fn close_poly(a: &Polygon, b: &Polygon) -> bool {
        close(&a.exterior, &b.exterior)
            && a.holes.len() == b.holes.len()
            && a.holes.iter().zip(&b.holes).all(|(x, y)| close(x, y))
    }

    fn close_polys(a: &[Polygon], b: &[Polygon]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| close_poly(x, y))
    }

    fn close_scene(a: &Scene, b: &Scene) -> bool {
        a.name == b.name
            && close_polys(&a.road, &b.road)
            && close_polys(&a.crosswalks, &b.crosswalks)
            && close_polys(&a.obstacles, &b.obstacles)
            && a.exits.len() == b.exits.len()
            && a.exits.iter().zip(&b.exits).all(|(x, y)| {
                x.id == y.id
                    && x.name == y.name
                    && match (&x.geometry, &y.geometry) {
                        (ExitGeometry::Line(l), ExitGeometry::Line(m)) => close(l, m),
                        (ExitGeometry::Area(l), ExitGeometry::Area(m)) => close_poly(l, m),
                        _ => false,
                    }
            })
    }

    proptest! {
        #[test]
        fn write_then_read_is_identity(s in scene()) {
            let text = format_scene(&s).unwrap();
            let back = parse_scene(&text, p()).unwrap();
            prop_assert!(close_scene(&back, &s), "{:?}\n!=\n{:?}", back, s);
        }

        #[test]
        fn write_then_read_is_exact_for_short_decimals(s in scene()) {
            // quarter-metre grid values are exactly representable and parse exactly
            // (snapping may make the last corner equal the first: the reader drops it as a
            // closing position, which is the documented normalisation)
            let snap = |r: &mut Vec<GroundPoint>| {
                for q in r.iter_mut() { q.x = (q.x * 4.0).round() / 4.0; q.y = (q.y * 4.0).round() / 4.0; }
                while r.len() > 3 && r.first() == r.last() { r.pop(); }
            };
            let mut s = s;
            for poly in s.road.iter_mut().chain(&mut s.crosswalks).chain(&mut s.obstacles) {
                snap(&mut poly.exterior);
                poly.holes.iter_mut().for_each(snap);
            }
            for e in &mut s.exits {
                match &mut e.geometry { ExitGeometry::Line(l) => snap(l), ExitGeometry::Area(a) => { snap(&mut a.exterior); a.holes.iter_mut().for_each(snap); } }
            }
            if let Ok(text) = format_scene(&s) {
                prop_assert_eq!(parse_scene(&text, p()).unwrap(), s);
            }
        }

        #[test]
        fn arbitrary_text_never_panics(text in "\\PC{0,300}") {
            let _ = parse_scene(&text, p());
        }

        #[test]
        fn jsonish_text_never_panics(text in "[\\[\\]{}\":, 0-9a-zA-Z.\n-]{0,300}") {
            let _ = parse_scene(&text, p());
        }

        #[test]
        fn mutated_files_never_panic(at in any::<prop::sample::Index>(), len in 0usize..20, junk in "[\\[\\]{}\":, 0-9a-z.\n-]{0,8}") {
            let text = FILE;
            let cut = at.index(text.len() + 1);
            let end = (cut + len).min(text.len());
            let mutated = format!("{}{}{}", &text[..cut], junk, &text[end..]);
            let _ = parse_scene(&mutated, p());
        }
    }
}
