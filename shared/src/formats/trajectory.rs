//! Trajectory CSV in the INTERACTION dataset's columns: the edge's export and the trainer's input.
//!
//! The header must begin with exactly
//! `track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width` (metres, metres
//! per second, radians, on the ground plane); further columns may follow and are kept as text.
//! Whitespace around fields is ignored; blank lines are skipped.
//!
//! The reader rejects, naming the line and the column: a missing, misnamed or misordered header
//! column; a row with a different number of fields than the header; a non-numeric, NaN or
//! infinite number; a negative `length` or `width`; an unknown `agent_type` (our names and the
//! INTERACTION dataset's are accepted, see [`RoadUserClass::from_str`]); a second row for the
//! same `(track_id, frame_id)`. An empty file (no header) and a file with a header but **no rows**
//! are errors too: a trajectory file without trajectories is always a mistake upstream.

use super::csv_text::{
    check_header, parse_size, parse_u32, push_csv_field, push_csv_record, push_display, read_text, write_text,
    CsvInput, FirstSeen,
};
use crate::error::{parse_finite, parse_int, FormatError, Result};
use crate::{RoadUserClass, TrajectoryPoint};
use std::fmt::Display;
use std::path::Path;
use std::str::FromStr;

/// The columns every trajectory file begins with, in order.
pub const COLUMNS: [&str; 11] =
    ["track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy", "psi_rad", "length", "width"];

/// The columns the edge writes after [`COLUMNS`]: the ground position's 1-σ in metres (from the
/// tracker's Kalman covariance; empty when the tracker does not know it) and `observed` (1: a
/// detection was matched in that frame; 0: the row was filled in by interpolation).
pub const UNCERTAINTY_COLUMNS: [&str; 2] = ["pos_sigma_m", "observed"];

/// The `pos_sigma_m` field as it is written: metres to the millimetre, empty when unknown or not
/// finite (a `Display`, so that the exporter writes it without allocating).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SigmaField(pub Option<f64>);

impl Display for SigmaField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0.filter(|s| s.is_finite()) {
            Some(s) => write!(f, "{s:.3}"),
            None => Ok(()),
        }
    }
}

/// A trajectory file: its rows, and the names of any columns after the standard ones.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrajectoryTable {
    /// Names of the columns after `width`, in file order (empty for a plain INTERACTION file).
    pub extra_columns: Vec<String>,
    /// The rows, in file order.
    pub rows: Vec<TrajectoryRow>,
}

/// One row of a trajectory file: the standard columns and the text of the extra ones.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryRow {
    /// The standard columns.
    pub point: TrajectoryPoint,
    /// The values of [`TrajectoryTable::extra_columns`], one per extra column, as written
    /// (trimmed of surrounding whitespace).
    pub extra: Vec<String>,
}

impl TrajectoryTable {
    /// A table of the standard columns only, one row per point.
    pub fn from_points(points: Vec<TrajectoryPoint>) -> Self {
        let rows = points.into_iter().map(|point| TrajectoryRow { point, extra: Vec::new() }).collect();
        Self { extra_columns: Vec::new(), rows }
    }

    /// The points of the rows, in file order.
    pub fn points(&self) -> impl Iterator<Item = &TrajectoryPoint> + '_ {
        self.rows.iter().map(|r| &r.point)
    }
}

/// Read and validate a trajectory file; a header without rows is an error.
pub fn read_trajectories(path: &Path) -> Result<TrajectoryTable> {
    parse_trajectories(&read_text(path)?, path)
}

/// Read and validate a trajectory file that may hold a header and no rows (what the tracker
/// writes for a quiet street).
pub fn read_trajectories_or_empty(path: &Path) -> Result<TrajectoryTable> {
    parse_trajectory_rows(&read_text(path)?, path)
}

/// Parse and validate trajectory CSV text; `source` is the name used in errors. A header without
/// rows is an error.
pub fn parse_trajectories(text: &str, source: &Path) -> Result<TrajectoryTable> {
    let table = parse_trajectory_rows(text, source)?;
    if table.rows.is_empty() {
        return Err(FormatError::file(source, "no rows (a header alone is not a trajectory file)"));
    }
    Ok(table)
}

/// As [`parse_trajectories`], but a header without rows is valid (no rows).
pub fn parse_trajectory_rows(text: &str, source: &Path) -> Result<TrajectoryTable> {
    let mut input = CsvInput::new(text, source);
    let header = input.header()?;
    check_header(source, &header, &COLUMNS)?;
    let extra_columns: Vec<String> = header.names.iter().skip(COLUMNS.len()).cloned().collect();

    let mut rows = Vec::new();
    let mut seen = FirstSeen::new();
    input.for_each_record(header.names.len(), |line, record| {
        let row = parse_row(source, line, record)?;
        let key = (row.point.track_id, row.point.frame_id);
        if let Err(first) = seen.insert(key, line) {
            return Err(FormatError::line(
                source,
                line,
                format!("duplicate (track_id, frame_id) = ({}, {}): also on line {first}", key.0, key.1),
            ));
        }
        rows.push(row);
        Ok(())
    })?;
    Ok(TrajectoryTable { extra_columns, rows })
}

/// Validate and write a trajectory file. Nothing is written when the table would not read back
/// (a non-finite number, a negative size, a duplicate key, a row whose `extra` does not match
/// `extra_columns`); the error names the line the bad row would have had. No rows write the header
/// alone, which [`read_trajectories_or_empty`] reads back. Written safely ([`crate::output`]).
pub fn write_trajectories(path: &Path, table: &TrajectoryTable) -> Result<()> {
    let text = format_trajectories(table);
    parse_trajectory_rows(&text, path)?;
    write_text(path, &text)
}

/// The CSV text of a table: header, then one line per row; `agent_type` as
/// [`RoadUserClass::name`], numbers in the shortest text that reads back to the same value.
pub fn format_trajectories(table: &TrajectoryTable) -> String {
    let mut out = String::with_capacity(64 * (table.rows.len() + 1));
    let header = COLUMNS.iter().copied().chain(table.extra_columns.iter().map(String::as_str));
    push_csv_record(&mut out, header);
    for row in &table.rows {
        let p = &row.point;
        push_display(
            &mut out,
            format_args!("{},{},{},{}", p.track_id, p.frame_id, p.timestamp_ms, p.agent_type.name()),
        );
        for v in [p.x, p.y, p.vx, p.vy, p.psi_rad, p.length, p.width] {
            push_display(&mut out, format_args!(",{v}"));
        }
        for field in &row.extra {
            out.push(',');
            push_csv_field(&mut out, field);
        }
        out.push('\n');
    }
    out
}

fn parse_row(source: &Path, line: usize, record: &csv::StringRecord) -> Result<TrajectoryRow> {
    // The caller checked the field count, so `get` always finds the standard columns.
    let field = |i: usize| record.get(i).unwrap_or_default();
    let finite = |i: usize| parse_finite(source, line, COLUMNS[i], field(i));
    let size = |i: usize| parse_size(source, line, COLUMNS[i], field(i), true);
    // Checked in column order, so the first bad field is the one reported.
    let track_id = parse_u32(source, line, COLUMNS[0], field(0))?;
    let frame_id = parse_u32(source, line, COLUMNS[1], field(1))?;
    let timestamp_ms = parse_int(source, line, COLUMNS[2], field(2))?;
    let agent_type =
        RoadUserClass::from_str(field(3)).map_err(|e| FormatError::field(source, line, COLUMNS[3], e.to_string()))?;
    let point = TrajectoryPoint {
        track_id,
        frame_id,
        timestamp_ms,
        agent_type,
        x: finite(4)?,
        y: finite(5)?,
        vx: finite(6)?,
        vy: finite(7)?,
        psi_rad: finite(8)?,
        length: size(9)?,
        width: size(10)?,
    };
    let extra = record.iter().skip(COLUMNS.len()).map(str::to_string).collect();
    Ok(TrajectoryRow { point, extra })
}

#[cfg(test)]
mod tests {
    use super::super::csv_text::test_support::{finite, mutated, non_negative};
    use super::*;
    use crate::testdata::require;
    use proptest::prelude::*;

    const HEADER: &str = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width";

    fn parse(text: &str) -> Result<TrajectoryTable> {
        parse_trajectories(text, Path::new("t.csv"))
    }

    fn err(text: &str) -> FormatError {
        match parse(text) {
            Ok(t) => panic!("expected an error, read {t:?}"),
            Err(e) => e,
        }
    }

    fn assert_at(e: &FormatError, line: Option<usize>, field: Option<&str>) {
        assert_eq!(e.location.file, Path::new("t.csv"), "{e}");
        assert_eq!(e.location.line, line, "{e}");
        assert_eq!(e.location.field.as_deref(), field, "{e}");
    }

    fn with_rows(rows: &[&str]) -> String {
        let mut s = format!("{HEADER}\n");
        for r in rows {
            s.push_str(r);
            s.push('\n');
        }
        s
    }

    const ROW: &str = "1,1,100,car,1,2.5,10,0,0,4,1.8";

    #[test]
    fn reads_a_minimal_file() {
        let t = parse(&with_rows(&[ROW, " 1 , 2 ,200, Car ,2,2.5,10,0,0,4,1.8"])).unwrap();
        assert!(t.extra_columns.is_empty());
        assert_eq!(t.rows.len(), 2);
        let p = t.rows[1].point;
        assert_eq!((p.track_id, p.frame_id, p.timestamp_ms, p.agent_type), (1, 2, 200, RoadUserClass::Car));
        assert_eq!((p.x, p.y, p.vx, p.length, p.width), (2.0, 2.5, 10.0, 4.0, 1.8));
    }

    #[test]
    fn from_points_writes_a_plain_file() {
        let p = parse(&with_rows(&[ROW])).unwrap().rows[0].point;
        let t = TrajectoryTable::from_points(vec![p, TrajectoryPoint { frame_id: 2, ..p }]);
        assert!(t.extra_columns.is_empty() && t.rows.iter().all(|r| r.extra.is_empty()));
        assert_eq!(format_trajectories(&t), with_rows(&[ROW, "1,2,100,car,1,2.5,10,0,0,4,1.8"]));
        assert_eq!(t.points().copied().collect::<Vec<_>>(), [p, TrajectoryPoint { frame_id: 2, ..p }]);
    }

    #[test]
    fn keeps_extra_columns() {
        let text = format!("{HEADER},lane,note\n{ROW},3,\"a, b\"\n");
        let t = parse(&text).unwrap();
        assert_eq!(t.extra_columns, ["lane", "note"]);
        assert_eq!(t.rows[0].extra, ["3", "a, b"]);
        assert_eq!(parse(&format_trajectories(&t)).unwrap(), t);
    }

    #[test]
    fn reads_interaction_names() {
        let t = parse(&with_rows(&["1,1,100,pedestrian/bicycle,1,2,0,0,0,0,0", "2,1,100,truck_bus,1,2,0,0,0,12,2.5"]))
            .unwrap();
        assert_eq!(t.rows[0].point.agent_type, RoadUserClass::Pedestrian);
        assert_eq!(t.rows[1].point.agent_type, RoadUserClass::Truck);
    }

    #[test]
    fn header_errors_name_the_column() {
        let e = err(&format!("{}\n{ROW}\n", HEADER.replace("vx", "v_x")));
        assert_at(&e, Some(1), Some("vx"));
        let e = err(&format!("{}\n{ROW}\n", HEADER.replace("x,y", "y,x")));
        assert_at(&e, Some(1), Some("x"));
        assert!(e.message.contains("column 6"), "{e}");
        let e = err(&format!("{}\n{ROW}\n", HEADER.replace(",width", "")));
        assert_at(&e, Some(1), Some("width"));
        let e = err(&format!("{HEADER},x\n{ROW},1\n"));
        assert_at(&e, Some(1), Some("x"));
        let e = err(&format!("{HEADER},\n{ROW},1\n"));
        assert_at(&e, Some(1), Some("column 12"));
        let e = err(&format!("\n\n{}\n{ROW}\n", HEADER.replace("track_id", "id")));
        assert_at(&e, Some(3), Some("track_id"));
    }

    #[test]
    fn wrong_field_count() {
        let e = err(&with_rows(&[ROW, "1,2,200,car,2,2.5,10,0,0,4"]));
        assert_at(&e, Some(3), None);
        assert!(e.message.contains("wrong field count: 10"), "{e}");
        let e = err(&with_rows(&[&format!("{ROW},7")]));
        assert_at(&e, Some(2), None);
        // line numbers stay true across blank lines, CRLF and quoted line breaks
        let e = err(&format!("\r\n{HEADER},note\r\n\r\n{ROW},\"a\nb\"\r\n\n\n2,1,100,car,1,2\r\n"));
        assert_at(&e, Some(8), None);
    }

    #[test]
    fn bad_numbers_name_the_field() {
        for (row, field) in [
            ("1,1,100,car,abc,2.5,10,0,0,4,1.8", "x"),
            ("1,1,100,car,1,NaN,10,0,0,4,1.8", "y"),
            ("1,1,100,car,1,2.5,inf,0,0,4,1.8", "vx"),
            ("1,1,100,car,1,2.5,10,-inf,0,4,1.8", "vy"),
            ("1,1,100,car,1,2.5,10,0,nan,4,1.8", "psi_rad"),
            ("x1,1,100,car,1,2.5,10,0,0,4,1.8", "track_id"),
            ("-1,1,100,car,1,2.5,10,0,0,4,1.8", "track_id"),
            ("1,1.5,100,car,1,2.5,10,0,0,4,1.8", "frame_id"),
            ("1,1,1e400,car,1,2.5,10,0,0,4,1.8", "timestamp_ms"),
            ("1,1,100,car,1,2.5,10,0,0,4,", "width"),
        ] {
            let e = err(&with_rows(&[ROW.replace(",1,100,", ",9,900,").as_str(), row]));
            assert_at(&e, Some(3), Some(field));
        }
    }

    #[test]
    fn negative_size() {
        let e = err(&with_rows(&["1,1,100,car,1,2.5,10,0,0,-4,1.8"]));
        assert_at(&e, Some(2), Some("length"));
        assert!(e.message.contains("negative size"), "{e}");
        let e = err(&with_rows(&["1,1,100,car,1,2.5,10,0,0,4,-0.1"]));
        assert_at(&e, Some(2), Some("width"));
    }

    #[test]
    fn unknown_agent_type() {
        let e = err(&with_rows(&[ROW, "2,1,100,tram,1,2.5,10,0,0,4,1.8"]));
        assert_at(&e, Some(3), Some("agent_type"));
        assert!(e.message.contains("tram"), "{e}");
    }

    #[test]
    fn duplicate_track_and_frame_names_both_lines() {
        let e = err(&with_rows(&[ROW, "2,1,100,car,1,2.5,10,0,0,4,1.8", "1,1,100,car,5,5,0,0,0,4,1.8"]));
        assert_at(&e, Some(4), None);
        assert!(e.message.contains("line 2"), "{e}");
    }

    #[test]
    fn empty_and_header_only_files() {
        for text in ["", "\n\n", "   \n"] {
            let e = err(text);
            assert_at(&e, None, None);
            assert!(e.message.contains("empty file"), "{e}");
        }
        let e = err(&format!("{HEADER}\n\n"));
        assert_at(&e, None, None);
        assert!(e.message.contains("no rows"), "{e}");
    }

    #[test]
    fn writer_refuses_what_the_reader_would_reject() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.csv");
        let mut t = parse(&with_rows(&[ROW])).unwrap();
        t.rows[0].point.x = f64::NAN;
        let e = write_trajectories(&path, &t).unwrap_err();
        assert_eq!((e.location.line, e.location.field.as_deref()), (Some(2), Some("x")));
        assert!(!path.exists());
        t.rows[0].point.x = 1.0;
        t.rows[0].extra.push("orphan".into());
        assert!(write_trajectories(&path, &t).is_err());
        t.rows[0].extra.clear();
        write_trajectories(&path, &t).unwrap();
        assert_eq!(read_trajectories(&path).unwrap(), t);
        // no rows: the header alone, which only the lenient reader takes
        write_trajectories(&path, &TrajectoryTable::default()).unwrap();
        assert!(read_trajectories(&path).unwrap_err().message.contains("no rows"));
        assert_eq!(read_trajectories_or_empty(&path).unwrap(), TrajectoryTable::default());
    }

    #[test]
    fn reads_the_interaction_fixture() {
        let Some(path) = require("data/interaction-format/vehicle_tracks_000.csv", "reads_the_interaction_fixture")
        else {
            return;
        };
        let t = read_trajectories(&path).unwrap();
        assert_eq!(t.rows.len(), 170);
        assert!(t.extra_columns.is_empty());
        assert!(t.points().all(|p| p.agent_type == RoadUserClass::Car));
        let first = t.rows[0].point;
        assert_eq!((first.track_id, first.frame_id, first.timestamp_ms), (1, 1, 100));
        assert_eq!((first.x, first.y, first.length, first.width), (1.0, 2.5, 4.0, 1.8));
        // and it survives our writer
        assert_eq!(parse(&format_trajectories(&t)).unwrap(), t);
    }

    #[test]
    fn missing_file_is_an_error_naming_it() {
        let e = read_trajectories(Path::new("/nonexistent/t.csv")).unwrap_err();
        assert_eq!(e.location.file, Path::new("/nonexistent/t.csv"));
        assert_eq!(e.location.line, None);
    }

    // ---- property tests ----

    fn class() -> impl Strategy<Value = RoadUserClass> {
        prop::sample::select(RoadUserClass::ALL.to_vec())
    }

    fn point((track_id, frame_id): (u32, u32)) -> impl Strategy<Value = TrajectoryPoint> {
        (any::<i64>(), class(), [finite(), finite(), finite(), finite(), finite()], non_negative(), non_negative())
            .prop_map(move |(timestamp_ms, agent_type, [x, y, vx, vy, psi_rad], length, width)| TrajectoryPoint {
                track_id,
                frame_id,
                timestamp_ms,
                agent_type,
                x,
                y,
                vx,
                vy,
                psi_rad,
                length,
                width,
            })
    }

    /// Text without surrounding whitespace (the reader trims); may hold commas, quotes, breaks.
    fn cell() -> impl Strategy<Value = String> {
        "([a-zA-Z0-9_.,\"-]([a-zA-Z0-9 _.,\"\n-]{0,8}[a-zA-Z0-9_.,\"-])?)?"
    }

    fn table() -> impl Strategy<Value = TrajectoryTable> {
        let keys = prop::collection::hash_set((any::<u32>(), any::<u32>()), 1..30);
        let extra_names = prop::collection::hash_set("[a-z][a-z0-9_]{0,6}", 0..3)
            .prop_filter("not a standard column", |s| s.iter().all(|n| !COLUMNS.contains(&n.as_str())));
        (keys, extra_names).prop_flat_map(|(keys, names)| {
            let names: Vec<String> = names.into_iter().collect();
            let n = names.len();
            let rows: Vec<_> = keys
                .into_iter()
                .map(|k| {
                    (point(k), prop::collection::vec(cell(), n))
                        .prop_map(|(point, extra)| TrajectoryRow { point, extra })
                })
                .collect();
            (Just(names), rows).prop_map(|(extra_columns, rows)| TrajectoryTable { extra_columns, rows })
        })
    }

    proptest! {
        #[test]
        fn write_then_read_is_the_identity(t in table()) {
            let text = format_trajectories(&t);
            prop_assert_eq!(parse(&text).unwrap(), t);
        }

        #[test]
        fn arbitrary_text_never_panics(s in any::<String>()) {
            let _ = parse(&s);
            let _ = parse(&format!("{HEADER}\n{s}"));
        }

        #[test]
        fn mutated_files_never_panic(s in table().prop_flat_map(|t| mutated(format_trajectories(&t)))) {
            let _ = parse(&s);
        }
    }
}
