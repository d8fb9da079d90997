//! `vibe-train scene import-lanelet2` as a user meets it.

use std::path::Path;
use std::process::Command;

fn fixture() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/tests/fixtures/lanelet2_small.osm")
}

#[test]
fn import_lanelet2_writes_a_scene_the_simulator_reads() {
    let bin = env!("CARGO_BIN_EXE_vibe-train");
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene.geojson");
    let out = Command::new(bin)
        .args(["scene", "import-lanelet2", "--map"])
        .arg(fixture())
        .arg("--out")
        .arg(&scene)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("UTM zone 31"), "{text}");
    assert!(
        text.contains("1 road polygon(s) (the union of 4 road lanelets and areas), 2 crosswalks, 2 obstacles, 2 exits"),
        "{text}"
    );
    assert!(text.contains("exit 1: lanelets 2002"), "{text}");
    let s = vibe_shared::formats::scene::read_scene(&scene).unwrap();
    assert_eq!((s.road.len(), s.crosswalks.len(), s.obstacles.len(), s.exits.len()), (1, 2, 2, 2));
    // the simulator's spatial index takes it
    let grid = vibe_trainer::sim::grid::EdgeGrid::new(&s, 2.0).unwrap();
    assert!(!grid.edges().is_empty());

    // another origin moves the scene; a bad origin is one line
    let out = Command::new(bin)
        .args(["scene", "import-lanelet2", "--origin", "0.009,0.009", "--map"])
        .arg(fixture())
        .arg("--out")
        .arg(&scene)
        .output()
        .unwrap();
    assert!(out.status.success());
    let moved = vibe_shared::formats::scene::read_scene(&scene).unwrap();
    assert!(moved.bounds().unwrap().min.x < 100.0, "{:?}", moved.bounds());
    let out = Command::new(bin)
        .args(["scene", "import-lanelet2", "--origin", "north", "--map"])
        .arg(fixture())
        .arg("--out")
        .arg(&scene)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_eq!(String::from_utf8_lossy(&out.stderr).lines().count(), 1);
}

#[test]
fn a_broken_map_is_one_line_naming_file_line_and_element() {
    let bin = env!("CARGO_BIN_EXE_vibe-train");
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("broken.osm");
    let text = std::fs::read_to_string(fixture())
        .unwrap()
        .replace("ref=\"1006\" role=\"right\"", "ref=\"1066\" role=\"right\"");
    std::fs::write(&map, &text).unwrap();
    let line = text.lines().position(|l| l.contains("ref=\"1066\"")).unwrap() + 1;
    let out = Command::new(bin)
        .args(["scene", "import-lanelet2", "--map"])
        .arg(&map)
        .arg("--out")
        .arg(dir.path().join("s.geojson"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(&format!("broken.osm:{line}: field `relation 2004 right`: way 1066 does not exist")), "{err}");
    assert!(!dir.path().join("s.geojson").exists());
}
