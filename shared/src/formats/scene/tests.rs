use super::*;
use proptest::prelude::*;

fn p() -> &'static Path {
    Path::new("scene.geojson")
}

fn sq(x: f64, y: f64, s: f64) -> Vec<GroundPoint> {
    vec![GroundPoint::new(x, y), GroundPoint::new(x + s, y), GroundPoint::new(x + s, y + s), GroundPoint::new(x, y + s)]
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
    (-1e4f64..1e4, -1e4f64..1e4, 0.1f64..100.0, 3usize..9, 0.0f64..6.3, prop::collection::vec(0.5f64..1.0, 9)).prop_map(
        |(cx, cy, r, n, phase, scale)| {
            (0..n)
                .map(|k| {
                    let a = phase + std::f64::consts::TAU * k as f64 / n as f64;
                    GroundPoint::new(cx + r * scale[k] * a.cos(), cy + r * scale[k] * a.sin())
                })
                .collect()
        },
    )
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
