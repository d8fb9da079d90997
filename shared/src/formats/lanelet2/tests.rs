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
const FIXTURE: &str = include_str!("../../../tests/fixtures/lanelet2_small.osm");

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
    let o = ImportOptions { projection: Projection::Utm(GeoOrigin { lat: 0.009, lon: 0.009 }), ..Default::default() };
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
fn local_map(nodes: &[(i64, f64, f64)], ways: &[(i64, &str, &[i64])], lanelets: &[(i64, &str, i64, i64)]) -> String {
    let mut t = String::from("<?xml version=\"1.0\"?>\n<osm version=\"0.6\">\n");
    for (id, x, y) in nodes {
        let _ = writeln!(
            t,
            "<node id=\"{id}\" lat=\"0\" lon=\"0\"><tag k=\"local_x\" v=\"{x}\"/><tag k=\"local_y\" v=\"{y}\"/></node>"
        );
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
    ways.extend([(109, "curbstone", &[2, 15][..]), (110, "line_thin", &[4, 16][..]), (111, "curbstone", &[6, 17][..])]);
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
