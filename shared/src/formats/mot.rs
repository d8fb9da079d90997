//! MOTChallenge text: detections, tracker output and ground truth, as TrackEval and
//! py-motmetrics read them.
//!
//! One row per line, no header: `frame,id,x,y,w,h,score[,c8,c9,c10]`, the box in pixels (top-left
//! corner and size). Columns 8–10 mean different things in different files: MOT15 detections
//! write `-1,-1,-1`, the MOT15 ground truth of PETS09-S2L1 and TUD-Stadtmitte has the person's
//! ground-plane position in metres in columns 8–9, and vibe's own files put the
//! [`RoadUserClass::code`] (or -1) in column 8. They are kept as written.
//!
//! The reader accepts 7 to 10 comma-separated columns, whitespace around fields, integers written
//! as `1.000`, blank lines and `#` comment lines. It rejects, naming the line and the field:
//! another number of columns, a frame below 1, an id below -1 (below 0 in tracks), a non-numeric,
//! NaN or infinite number, a box with `w` or `h` zero or negative, and in tracks (and ground
//! truth) a second row for the same `(id, frame)`. A file without rows is an error for
//! [`read_mot`] and valid for [`read_mot_or_empty`] (what a tracker writes for a quiet street, and
//! what [`write_mot`] writes for no rows).

use super::csv_text::{parse_size, parse_u32, push_display, read_text, write_text, FirstSeen};
use crate::error::{parse_finite, parse_int, FormatError, Result};
use crate::{BBox, Detection, RoadUserClass, Track};
use std::path::Path;

/// The names of the ten columns, as errors call them.
pub const COLUMNS: [&str; 10] = ["frame", "id", "x", "y", "w", "h", "score", "c8", "c9", "c10"];

/// The value of an absent column 8–10, and the id of a detection (no identity).
pub const NONE: f64 = -1.0;

/// What a MOTChallenge file holds, which decides how ids are checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MotKind {
    /// Detector output: ids may be -1 (no identity) and may repeat within a frame.
    Detections,
    /// Tracker output or ground truth: every id is ≥ 0 and appears at most once per frame.
    Tracks,
}

/// One row of a MOTChallenge file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotRow {
    /// 1-based frame number.
    pub frame: u32,
    /// Track id; -1 for a detection without identity.
    pub id: i64,
    /// The box in pixels (top-left corner, size; `w`, `h` > 0).
    pub bbox: BBox,
    /// Detector confidence, or the ground truth's "consider" flag (0 = ignore).
    pub score: f64,
    /// Columns 8–10 as written, [`NONE`] where absent.
    pub extra: [f64; 3],
}

impl MotRow {
    /// The class in column 8, read as a [`RoadUserClass::code`] (vibe's own files). Other files
    /// use column 8 for other things (MOT15: -1 or ground metres; MOT16+: their own class ids),
    /// so this is only meaningful for files vibe wrote; `None` when it is not one of our codes.
    pub fn class(&self) -> Option<RoadUserClass> {
        let c = self.extra[0];
        if c.fract() == 0.0 && c.abs() <= 255.0 {
            RoadUserClass::from_code(c as i64)
        } else {
            None
        }
    }

    /// The row for a detection: id -1, the class code (or -1) in column 8. The detection's ground
    /// point is not written (the format is image space).
    pub fn from_detection(d: &Detection) -> Self {
        Self { frame: d.frame, id: -1, bbox: d.bbox, score: d.score, extra: class_columns(d.class) }
    }

    /// The detection of this row: its frame, box, score and [`class`](Self::class); no ground
    /// point.
    pub fn to_detection(&self) -> Detection {
        Detection { frame: self.frame, bbox: self.bbox, score: self.score, class: self.class(), ground: None }
    }

    /// The row for a track (tracker output): its id, box, score 1 (tracks carry no confidence),
    /// the class code (or -1) in column 8.
    pub fn from_track(t: &Track) -> Self {
        Self { frame: t.frame, id: i64::from(t.id), bbox: t.bbox, score: 1.0, extra: class_columns(t.class) }
    }
}

fn class_columns(class: Option<RoadUserClass>) -> [f64; 3] {
    [class.map_or(NONE, |c| f64::from(c.code())), NONE, NONE]
}

/// Read and validate a MOTChallenge file; a file without rows is an error.
pub fn read_mot(path: &Path, kind: MotKind) -> Result<Vec<MotRow>> {
    parse_mot(&read_text(path)?, path, kind)
}

/// Read and validate a MOTChallenge file that may hold no rows (a quiet street's detections or
/// tracks).
pub fn read_mot_or_empty(path: &Path, kind: MotKind) -> Result<Vec<MotRow>> {
    parse_mot_rows(&read_text(path)?, path, kind)
}

/// Parse and validate MOTChallenge text; `source` is the name used in errors. No rows is an error.
pub fn parse_mot(text: &str, source: &Path, kind: MotKind) -> Result<Vec<MotRow>> {
    let rows = parse_mot_rows(text, source, kind)?;
    if rows.is_empty() {
        return Err(FormatError::file(source, "empty file (no rows)"));
    }
    Ok(rows)
}

/// As [`parse_mot`], but text without rows is valid (no rows).
pub fn parse_mot_rows(text: &str, source: &Path, kind: MotKind) -> Result<Vec<MotRow>> {
    let text = super::text::strip_bom(text);
    let mut rows = Vec::new();
    let mut seen = FirstSeen::new();
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let content = raw.trim();
        if content.is_empty() || content.starts_with('#') {
            continue;
        }
        let row = parse_line(source, line, content, kind)?;
        if kind == MotKind::Tracks {
            if let Err(first) = seen.insert((row.id, row.frame), line) {
                return Err(FormatError::line(
                    source,
                    line,
                    format!("duplicate (id, frame) = ({}, {}): also on line {first}", row.id, row.frame),
                ));
            }
        }
        rows.push(row);
    }
    Ok(rows)
}

fn parse_line(source: &Path, line: usize, content: &str, kind: MotKind) -> Result<MotRow> {
    let mut fields = [""; 10];
    let mut count = 0usize;
    for field in content.split(',') {
        if let Some(slot) = fields.get_mut(count) {
            *slot = field;
        }
        count += 1;
    }
    if !(7..=10).contains(&count) {
        return Err(FormatError::line(source, line, format!("wrong column count: {count} (expected 7 to 10)")));
    }
    let [frame, id, x, y, w, h, score, c8, c9, c10] = fields;

    let frame = parse_u32(source, line, COLUMNS[0], frame)?;
    if frame < 1 {
        return Err(FormatError::field(
            source,
            line,
            COLUMNS[0],
            "frame must be ≥ 1 (MOTChallenge frames are 1-based)",
        ));
    }
    let id = parse_int(source, line, COLUMNS[1], id)?;
    let min_id = match kind {
        MotKind::Detections => -1,
        MotKind::Tracks => 0,
    };
    if id < min_id {
        return Err(FormatError::field(source, line, COLUMNS[1], format!("id {id} below {min_id}")));
    }
    let finite = |name: &str, text: &str| parse_finite(source, line, name, text);
    let bbox = BBox::new(
        finite(COLUMNS[2], x)?,
        finite(COLUMNS[3], y)?,
        parse_size(source, line, COLUMNS[4], w, false)?,
        parse_size(source, line, COLUMNS[5], h, false)?,
    );
    let score = finite(COLUMNS[6], score)?;
    let mut extra = [NONE; 3];
    for ((slot, name), text) in extra.iter_mut().zip(&COLUMNS[7..]).zip([c8, c9, c10]).take(count - 7) {
        *slot = finite(name, text)?;
    }
    Ok(MotRow { frame, id, bbox, score, extra })
}

/// Validate and write a MOTChallenge file (always ten columns). Nothing is written when the rows
/// would not read back as detections (frame 0, a size ≤ 0, a non-finite number, an id below -1);
/// the error names the line the bad row would have had. No rows write an empty file, which
/// [`read_mot_or_empty`] reads back. Written safely ([`crate::output`]).
pub fn write_mot(path: &Path, rows: &[MotRow]) -> Result<()> {
    let text = format_mot(rows);
    parse_mot_rows(&text, path, MotKind::Detections)?;
    write_text(path, &text)
}

/// The MOTChallenge text of rows: ten columns, numbers in the shortest text that reads back to
/// the same value.
pub fn format_mot(rows: &[MotRow]) -> String {
    let mut out = String::with_capacity(48 * rows.len());
    for r in rows {
        let b = &r.bbox;
        let [c8, c9, c10] = r.extra;
        push_display(
            &mut out,
            format_args!("{},{},{},{},{},{},{},{c8},{c9},{c10}\n", r.frame, r.id, b.x, b.y, b.w, b.h, r.score),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::csv_text::test_support::{finite, mutated, positive};
    use super::*;
    use crate::testdata::require;
    use proptest::prelude::*;

    fn parse(text: &str, kind: MotKind) -> Result<Vec<MotRow>> {
        parse_mot(text, Path::new("det.txt"), kind)
    }

    fn err(text: &str, kind: MotKind) -> FormatError {
        match parse(text, kind) {
            Ok(rows) => panic!("expected an error, read {rows:?}"),
            Err(e) => e,
        }
    }

    fn assert_at(e: &FormatError, line: Option<usize>, field: Option<&str>) {
        assert_eq!(e.location.file, Path::new("det.txt"), "{e}");
        assert_eq!(e.location.line, line, "{e}");
        assert_eq!(e.location.field.as_deref(), field, "{e}");
    }

    const GOOD: &str = "1,-1,10,20,30,40,0.9,-1,-1,-1";

    #[test]
    fn reads_seven_to_ten_columns() {
        let text = "# a comment\n\n1,1,10,20,30,40,0.9\n 2.000 , 3 , 1.5 ,2,3,4,1,2\r\n3,4,1,2,3,4,1,2,3\n4,5,1,2,3,4,1,2,3,4\n";
        let rows = parse(text, MotKind::Tracks).unwrap();
        assert_eq!(rows.len(), 4);
        assert_eq!(
            rows[0],
            MotRow { frame: 1, id: 1, bbox: BBox::new(10.0, 20.0, 30.0, 40.0), score: 0.9, extra: [-1.0; 3] }
        );
        assert_eq!((rows[1].frame, rows[1].id, rows[1].bbox.x, rows[1].extra), (2, 3, 1.5, [2.0, -1.0, -1.0]));
        assert_eq!(rows[2].extra, [2.0, 3.0, -1.0]);
        assert_eq!(rows[3].extra, [2.0, 3.0, 4.0]);
    }

    #[test]
    fn wrong_column_count() {
        for (text, count) in [("1,1,10,20,30,40", "6"), ("1,1,10,20,30,40,1,1,1,1,1", "11"), ("1", "1")] {
            let e = err(&format!("{GOOD}\n\n{text}\n"), MotKind::Detections);
            assert_at(&e, Some(3), None);
            assert!(e.message.contains(&format!("wrong column count: {count}")), "{e}");
        }
    }

    #[test]
    fn bad_numbers_name_the_field() {
        for (text, field) in [
            ("0,1,10,20,30,40,1", "frame"),
            ("-3,1,10,20,30,40,1", "frame"),
            ("1.5,1,10,20,30,40,1", "frame"),
            ("1,x,10,20,30,40,1", "id"),
            ("1,-2,10,20,30,40,1", "id"),
            ("1,1,abc,20,30,40,1", "x"),
            ("1,1,10,NaN,30,40,1", "y"),
            ("1,1,10,20,inf,40,1", "w"),
            ("1,1,10,20,30,-inf,1", "h"),
            ("1,1,10,20,30,40,", "score"),
            ("1,1,10,20,30,40,1,nan", "c8"),
            ("1,1,10,20,30,40,1,-1,1e999", "c9"),
            ("1,1,10,20,30,40,1,-1,-1,z", "c10"),
        ] {
            let e = err(&format!("{GOOD}\n{text}\n"), MotKind::Detections);
            assert_at(&e, Some(2), Some(field));
        }
        // a track must have an identity
        let e = err("1,-1,10,20,30,40,1\n", MotKind::Tracks);
        assert_at(&e, Some(1), Some("id"));
    }

    #[test]
    fn negative_and_zero_size() {
        let e = err("1,1,10,20,-3,40,1\n", MotKind::Detections);
        assert_at(&e, Some(1), Some("w"));
        assert!(e.message.contains("negative size -3"), "{e}");
        assert_eq!(e.to_string(), "det.txt:1: field `w`: negative size -3");
        let e = err("1,1,10,20,3,0,1\n", MotKind::Detections);
        assert_at(&e, Some(1), Some("h"));
        assert!(e.message.contains("zero size"), "{e}");
    }

    #[test]
    fn duplicate_id_and_frame_in_tracks_names_both_lines() {
        let text = "1,1,10,20,30,40,1\n1,2,10,20,30,40,1\n2,1,10,20,30,40,1\n\n1,1,0,0,5,5,1\n";
        let e = err(text, MotKind::Tracks);
        assert_at(&e, Some(5), None);
        assert!(e.message.contains("line 1"), "{e}");
        // detections may repeat
        assert_eq!(parse(&format!("{GOOD}\n{GOOD}\n"), MotKind::Detections).unwrap().len(), 2);
    }

    #[test]
    fn empty_file() {
        for text in ["", "\n \n", "# only a comment\n"] {
            let e = err(text, MotKind::Detections);
            assert_at(&e, None, None);
            assert!(e.message.contains("empty"), "{e}");
        }
    }

    #[test]
    fn class_and_conversions() {
        let d = Detection {
            frame: 7,
            bbox: BBox::new(1.0, 2.0, 3.0, 4.0),
            score: 0.5,
            class: Some(RoadUserClass::Truck),
            ground: None,
        };
        let row = MotRow::from_detection(&d);
        assert_eq!((row.id, row.extra), (-1, [2.0, -1.0, -1.0]));
        assert_eq!(row.class(), Some(RoadUserClass::Truck));
        assert_eq!(row.to_detection(), d);
        let none = MotRow { extra: [-1.0; 3], ..row };
        assert_eq!(none.class(), None);
        assert_eq!(MotRow { extra: [2.5, 0.0, 0.0], ..row }.class(), None);
        assert_eq!(MotRow { extra: [1e300, 0.0, 0.0], ..row }.class(), None);

        let t = Track::in_image(9, 3, Some(RoadUserClass::Pedestrian), d.bbox);
        let row = MotRow::from_track(&t);
        assert_eq!((row.frame, row.id, row.score, row.class()), (3, 9, 1.0, Some(RoadUserClass::Pedestrian)));
        let text = format_mot(&[row]);
        assert_eq!(text, "3,9,1,2,3,4,1,3,-1,-1\n");
        assert_eq!(parse(&text, MotKind::Tracks).unwrap(), [row]);
    }

    #[test]
    fn writer_refuses_what_the_reader_would_reject() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("det.txt");
        let good = parse(GOOD, MotKind::Detections).unwrap()[0];
        let bad = MotRow { bbox: BBox::new(0.0, 0.0, 0.0, 1.0), ..good };
        let e = write_mot(&path, &[good, bad]).unwrap_err();
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(2), Some("w")));
        assert!(!path.exists());
        // no rows: an empty file, which only the lenient reader takes
        write_mot(&path, &[]).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"");
        assert!(read_mot(&path, MotKind::Detections).unwrap_err().message.contains("empty"));
        assert_eq!(read_mot_or_empty(&path, MotKind::Detections).unwrap(), []);
        write_mot(&path, &[good, good]).unwrap();
        assert_eq!(read_mot(&path, MotKind::Detections).unwrap(), [good, good]);
    }

    #[test]
    fn reads_the_mot15_and_motmetrics_files() {
        let test = "reads_the_mot15_and_motmetrics_files";
        let Some(data) = require("data/mot15/train", test) else { return };
        let mut n = 0;
        for seq in ["TUD-Campus", "TUD-Stadtmitte", "KITTI-17", "PETS09-S2L1"] {
            let det = read_mot(&data.join(seq).join("det/det.txt"), MotKind::Detections).unwrap();
            assert!(det.iter().all(|r| r.id == -1 && r.extra == [-1.0; 3]), "{seq}");
            let gt = read_mot(&data.join(seq).join("gt/gt.txt"), MotKind::Tracks).unwrap();
            // detections are not tracks: they repeat id -1 in a frame
            assert!(read_mot(&data.join(seq).join("det/det.txt"), MotKind::Tracks).is_err());
            n += det.len() + gt.len();
        }
        assert!(n > 10_000);
        let pets = read_mot(&data.join("PETS09-S2L1/gt/gt.txt"), MotKind::Tracks).unwrap();
        assert_eq!(pets.len(), 4650);
        assert_eq!(
            pets[0],
            MotRow {
                frame: 1,
                id: 9,
                bbox: BBox::new(499.0, 158.0, 31.03, 75.17),
                score: 1.0,
                extra: [-4.1554, -7.3591, 0.0]
            }
        );
        assert_eq!(parse(&format_mot(&pets), MotKind::Tracks).unwrap(), pets);

        let Some(tud) = require("data/motmetrics-tud", test) else { return };
        for seq in ["TUD-Campus", "TUD-Stadtmitte"] {
            read_mot(&tud.join(seq).join("gt.txt"), MotKind::Tracks).unwrap();
            read_mot(&tud.join(seq).join("test.txt"), MotKind::Tracks).unwrap();
        }
    }

    // ---- property tests ----

    fn row(frame: u32, id: i64) -> impl Strategy<Value = MotRow> {
        (finite(), finite(), positive(), positive(), finite(), [finite(), finite(), finite()])
            .prop_map(move |(x, y, w, h, score, extra)| MotRow { frame, id, bbox: BBox::new(x, y, w, h), score, extra })
    }

    /// Rows with unique (id, frame) keys, ids ≥ 0.
    fn track_rows() -> impl Strategy<Value = Vec<MotRow>> {
        prop::collection::hash_set((1..=u32::MAX, 0..i64::MAX), 1..40)
            .prop_flat_map(|keys| keys.into_iter().map(|(frame, id)| row(frame, id)).collect::<Vec<_>>())
    }

    /// Detections: ids -1 or any, keys may repeat.
    fn detection_rows() -> impl Strategy<Value = Vec<MotRow>> {
        prop::collection::vec((1..=u32::MAX, prop_oneof![Just(-1i64), -1..i64::MAX]), 1..40)
            .prop_flat_map(|keys| keys.into_iter().map(|(frame, id)| row(frame, id)).collect::<Vec<_>>())
    }

    proptest! {
        #[test]
        fn tracks_write_then_read_is_the_identity(rows in track_rows()) {
            prop_assert_eq!(parse(&format_mot(&rows), MotKind::Tracks).unwrap(), rows);
        }

        #[test]
        fn detections_write_then_read_is_the_identity(rows in detection_rows()) {
            prop_assert_eq!(parse(&format_mot(&rows), MotKind::Detections).unwrap(), rows);
        }

        #[test]
        fn arbitrary_text_never_panics(s in any::<String>(), t in "[0-9eE.,+\\-naif# \n\r]{0,80}") {
            for text in [&s, &t] {
                let _ = parse(text, MotKind::Detections);
                let _ = parse(text, MotKind::Tracks);
            }
        }

        #[test]
        fn mutated_files_never_panic(s in track_rows().prop_flat_map(|rows| mutated(format_mot(&rows)))) {
            let _ = parse(&s, MotKind::Detections);
            let _ = parse(&s, MotKind::Tracks);
        }
    }
}
