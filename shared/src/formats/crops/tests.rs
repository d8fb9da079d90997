use super::super::csv_text::test_support::{finite, mutated, positive};
use super::*;
use proptest::prelude::*;

fn dir() -> &'static Path {
    Path::new("crops")
}

fn manifest(families: Vec<CropFamilyEntry>, frames: u32) -> CropsManifest {
    let mut iou = serde_json::Map::new();
    iou.insert("sigma_iou".into(), serde_json::json!(0.5));
    CropsManifest {
        format: FORMAT.into(),
        version: VERSION,
        video: "v.mp4".into(),
        detections: "det.txt".into(),
        gt: None,
        frames,
        fps: 25.0,
        iou_tracker: iou,
        families,
    }
}

fn entry(family: CropFamily, count: usize) -> CropFamilyEntry {
    CropFamilyEntry {
        name: family.name().into(),
        height: family.height(),
        width: family.width(),
        count,
        file: family.default_file(),
    }
}

fn row(family: CropFamily, index: u32, tracklet: u32, frame: u32) -> CropRow {
    CropRow {
        family,
        index,
        tracklet,
        frame,
        class: None,
        bbox: BBox::new(1.0, 2.0, 30.0, 60.0),
        score: 0.9,
        gt_id: Some(3),
    }
}

/// A valid set: two person crops of tracklet 1, one vehicle crop of tracklet 2.
fn small() -> CropSet {
    let mut rows = vec![row(CropFamily::Person, 0, 1, 1), row(CropFamily::Vehicle, 0, 2, 1)];
    rows[1].class = Some(RoadUserClass::Car);
    rows[1].gt_id = None;
    rows.push(row(CropFamily::Person, 1, 1, 2));
    let p: Vec<u8> = (0..2 * CropFamily::Person.crop_bytes()).map(|i| (i % 251) as u8).collect();
    let v: Vec<u8> = (0..CropFamily::Vehicle.crop_bytes()).map(|i| (i % 7) as u8).collect();
    CropSet {
        manifest: manifest(vec![entry(CropFamily::Person, 2), entry(CropFamily::Vehicle, 1)], 2),
        rows,
        pixels: vec![(CropFamily::Person, p), (CropFamily::Vehicle, v)],
    }
}

fn parse_set(set: &CropSet, rows_text: &str, manifest_text: &str) -> Result<CropSet> {
    parse_crops(dir(), manifest_text, rows_text, |file| {
        let f = set.manifest.families.iter().find(|e| e.file == file).and_then(CropFamilyEntry::family);
        Ok(f.map(|f| set.family_pixels(f).to_vec()).unwrap_or_default())
    })
}

fn check(set: &CropSet) -> Result<CropSet> {
    parse_set(set, &format_rows(&set.rows), &format_manifest(&set.manifest))
}

fn assert_at(e: &FormatError, file: &str, line: Option<usize>, field: Option<&str>) {
    assert_eq!(e.location.file, dir().join(file), "{e}");
    assert_eq!(e.location.line, line, "{e}");
    assert_eq!(e.location.field.as_deref(), field, "{e}");
}

#[test]
fn families_follow_the_contract() {
    assert_eq!((CropFamily::Person.height(), CropFamily::Person.width()), (128, 64));
    assert_eq!((CropFamily::Vehicle.height(), CropFamily::Vehicle.width()), (64, 128));
    assert_eq!(CropFamily::of(None), CropFamily::Person);
    for c in RoadUserClass::ALL {
        let want = if matches!(c, RoadUserClass::Car | RoadUserClass::Bus | RoadUserClass::Truck) {
            CropFamily::Vehicle
        } else {
            CropFamily::Person
        };
        assert_eq!(CropFamily::of(Some(c)), want, "{c}");
    }
    for f in CropFamily::ALL {
        assert_eq!(CropFamily::from_name(f.name()), Some(f));
    }
    assert_eq!(CropFamily::from_name("Person"), None);
}

#[test]
fn a_valid_set_reads_back() {
    let set = small();
    assert_eq!(check(&set).unwrap(), set);
    assert_eq!(set.crop(CropFamily::Person, 1).unwrap()[0], (CropFamily::Person.crop_bytes() % 251) as u8);
    assert!(set.crop(CropFamily::Person, 2).is_none());
    assert_eq!(set.family_rows(CropFamily::Person).count(), 2);
}

#[test]
fn write_and_read_a_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let set = small();
    write_crops(tmp.path(), &set).unwrap();
    assert_eq!(read_crops(tmp.path()).unwrap(), set);
    let (m, rows) = read_crops_index(tmp.path()).unwrap();
    assert_eq!((m, rows), (set.manifest.clone(), set.rows.clone()));
    // a truncated pixel file is an error naming it and `count`
    let p = tmp.path().join("vehicle.u8");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[1..]).unwrap();
    let e = read_crops(tmp.path()).unwrap_err();
    assert_eq!((e.location.file.clone(), e.location.field.as_deref()), (p.clone(), Some("count")), "{e}");
    assert!(read_crops_index(tmp.path()).is_err());
    std::fs::remove_file(&p).unwrap();
    assert_eq!(read_crops(tmp.path()).unwrap_err().location.file, p);
}

#[test]
fn the_streaming_writer_matches_write_crops() {
    let tmp = tempfile::tempdir().unwrap();
    let set = small();
    let mut w = CropsWriter::create(tmp.path()).unwrap();
    let mut offsets = [0usize; 2];
    for r in &set.rows {
        let n = r.family.crop_bytes();
        let at = offsets[r.family as usize];
        let px = &set.family_pixels(r.family)[at..at + n];
        offsets[r.family as usize] += n;
        w.push(CropRow { index: 99, ..*r }, px).unwrap();
    }
    assert!(w.push(set.rows[0], &[0u8; 5]).is_err());
    let m = set.manifest.clone();
    let source = CropsSource {
        video: m.video.clone(),
        detections: m.detections.clone(),
        gt: m.gt.clone(),
        fps: m.fps,
        iou_tracker: m.iou_tracker.clone(),
    };
    assert_eq!(w.finish(source, m.frames).unwrap(), m);
    assert_eq!(read_crops(tmp.path()).unwrap(), set);
}

#[test]
fn manifest_errors_name_the_key() {
    let set = small();
    let rows = format_rows(&set.rows);
    let bad = |edit: &dyn Fn(&mut CropsManifest)| {
        let mut m = set.manifest.clone();
        edit(&mut m);
        parse_set(&set, &rows, &format_manifest(&m)).unwrap_err()
    };
    let m = MANIFEST_FILE;
    assert_at(&bad(&|m| m.format = "x".into()), m, None, Some("format"));
    assert_at(&bad(&|m| m.version = 2), m, None, Some("version"));
    assert_at(&bad(&|m| m.fps = 0.0), m, None, Some("fps"));
    assert_at(&bad(&|m| m.families[1].name = "truck".into()), m, None, Some("families[1].name"));
    assert_at(&bad(&|m| m.families[1].name = "person".into()), m, None, Some("families[1].name"));
    assert_at(&bad(&|m| m.families[0].width = 128), m, None, Some("families[0].height"));
    assert_at(&bad(&|m| m.families[0].file = "../x.u8".into()), m, None, Some("families[0].file"));
    assert_at(&bad(&|m| m.families[1].file = "person.u8".into()), m, None, Some("families[1].file"));
    assert_at(&bad(&|m| m.families[1].count = 0), m, None, Some("families[1].count"));
    // count disagreeing with the rows, and with the pixel file
    assert_at(&bad(&|m| m.families[0].count = 3), ROWS_FILE, None, Some("family"));
    assert_at(&bad(&|m| m.families[0].count = 1), ROWS_FILE, Some(4), Some("index"));
    // a family with rows but not listed
    assert_at(&bad(&|m| m.families.truncate(1)), ROWS_FILE, Some(3), Some("family"));
    // frames
    assert_at(&bad(&|m| m.frames = 1), ROWS_FILE, Some(4), Some("frame"));
    // JSON errors carry the line; unknown keys are rejected
    let text = format_manifest(&set.manifest).replacen("\"fps\"", "\"fsp\"", 1);
    let e = parse_set(&set, &rows, &text).unwrap_err();
    assert!(e.location.line.is_some() && e.message.contains("fsp"), "{e}");
    let e = parse_set(&set, &rows, "").unwrap_err();
    assert_eq!(e.location.file, dir().join(m));
}

#[test]
fn row_errors_name_the_line_and_field() {
    let set = small();
    let mt = format_manifest(&set.manifest);
    let text = format_rows(&set.rows);
    let lines: Vec<&str> = text.lines().collect();
    let with_row3 = |r: &str| format!("{}\n{}\n{}\n{r}\n", lines[0], lines[1], lines[2]);
    let err = |t: String| parse_set(&set, &t, &mt).unwrap_err();
    for (r, field) in [
        ("bus,1,1,2,-1,1,2,30,60,0.9,3", "family"),
        ("person,x,1,2,-1,1,2,30,60,0.9,3", "index"),
        ("person,1,-1,2,-1,1,2,30,60,0.9,3", "tracklet"),
        ("person,1,1,0,-1,1,2,30,60,0.9,3", "frame"),
        ("person,1,1,2,7,1,2,30,60,0.9,3", "class"),
        ("person,1,1,2,-1,NaN,2,30,60,0.9,3", "x"),
        ("person,1,1,2,-1,1,inf,30,60,0.9,3", "y"),
        ("person,1,1,2,-1,1,2,0,60,0.9,3", "w"),
        ("person,1,1,2,-1,1,2,30,-1,0.9,3", "h"),
        ("person,1,1,2,-1,1,2,30,60,,3", "score"),
        ("person,1,1,2,-1,1,2,30,60,0.9,-2", "gt_id"),
        ("person,2,1,2,-1,1,2,30,60,0.9,3", "index"),
        ("person,1,2,2,-1,1,2,30,60,0.9,3", "tracklet"),
        ("person,1,1,1,-1,1,2,30,60,0.9,3", "tracklet"),
    ] {
        assert_at(&err(with_row3(r)), ROWS_FILE, Some(4), Some(field));
    }
    assert_at(&err(with_row3("person,1,1,2,-1,1,2,30,60,0.9")), ROWS_FILE, Some(4), None);
    let bad_header = text.replacen("gt_id", "gt", 1);
    assert_at(&err(bad_header), ROWS_FILE, Some(1), Some("gt_id"));
    let extra = text.replacen("gt_id", "gt_id,z", 1);
    assert_at(&err(extra), ROWS_FILE, Some(1), Some("z"));
    assert_at(&err(String::new()), ROWS_FILE, None, None);
}

// ---- property tests ----

fn rows() -> impl Strategy<Value = Vec<CropRow>> {
    let one = (
        any::<bool>(),
        0u32..6,
        1u32..50,
        prop::option::of(prop::sample::select(RoadUserClass::ALL.to_vec())),
        (finite(), finite(), positive(), positive(), finite()),
        prop::option::of(0u32..1000),
    );
    prop::collection::vec(one, 1..30).prop_map(|raw| {
        let mut next = [0u32; 2];
        let mut seen = std::collections::HashSet::new();
        let mut out = Vec::new();
        for (vehicle, t, frame, class, (x, y, w, h, score), gt_id) in raw {
            let family = if vehicle { CropFamily::Vehicle } else { CropFamily::Person };
            // tracklets of one family: even ids for persons, odd for vehicles
            let tracklet = 2 * t + u32::from(vehicle);
            if !seen.insert((tracklet, frame)) {
                continue;
            }
            let index = next[family as usize];
            next[family as usize] += 1;
            out.push(CropRow { family, index, tracklet, frame, class, bbox: BBox::new(x, y, w, h), score, gt_id });
        }
        out
    })
}

fn set_of(rows: Vec<CropRow>, seed: u8) -> CropSet {
    let mut families = Vec::new();
    let mut pixels = Vec::new();
    for f in CropFamily::ALL {
        let n = rows.iter().filter(|r| r.family == f).count();
        if n > 0 {
            families.push(entry(f, n));
            pixels.push((f, (0..n * f.crop_bytes()).map(|i| (i as u8).wrapping_mul(seed)).collect()));
        }
    }
    CropSet { manifest: manifest(families, 50), rows, pixels }
}

proptest! {
    #[test]
    fn write_then_read_is_the_identity(r in rows(), seed in any::<u8>()) {
        let set = set_of(r, seed);
        prop_assert_eq!(check(&set).unwrap(), set);
    }

    #[test]
    fn arbitrary_text_never_panics(s in any::<String>(), t in any::<String>()) {
        let set = small();
        let mt = format_manifest(&set.manifest);
        let rt = format_rows(&set.rows);
        let _ = parse_set(&set, &s, &mt);
        let _ = parse_set(&set, &format!("{}\n{s}", COLUMNS.join(",")), &mt);
        let _ = parse_set(&set, &rt, &s);
        let _ = parse_crops(dir(), &s, &t, |f| Ok(f.as_bytes().to_vec()));
    }

    #[test]
    fn mutated_files_never_panic(
        r in rows().prop_flat_map(|r| mutated(format_rows(&r))),
        m in mutated(format_manifest(&small().manifest)),
    ) {
        let set = small();
        let _ = parse_set(&set, &r, &format_manifest(&set.manifest));
        let _ = parse_set(&set, &format_rows(&set.rows), &m);
    }
}
