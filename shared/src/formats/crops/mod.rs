//! Crops directory: image crops of tracked detections, cut by the edge (`vibe-edge crops`) and
//! read by the trainer (`vibe-train appearance`) to learn a per-scene appearance model.
//!
//! A directory holds three kinds of files:
//! - `crops.json`, the [`CropsManifest`]: `{"format":"vibe-crops","version":1,"video":…,
//!   "detections":…,"gt":… or null,"frames":N,"fps":F,"iou_tracker":{…},"families":[{"name":
//!   "person","height":128,"width":64,"count":N,"file":"person.u8"},…]}`; a family without crops
//!   is left out.
//! - `crops.csv`, one [`CropRow`] per crop under the header
//!   `family,index,tracklet,frame,class,x,y,w,h,score,gt_id`. `index` is the crop's position in
//!   its family's pixel file: the rows of one family come in increasing index order with no gaps
//!   (0, 1, 2, …). `tracklet` (≥ 0) is the IOU tracker's id, unique across families; `frame` is
//!   1-based (MOTChallenge); `class` is a [`RoadUserClass::code`] or -1; the box is the detection
//!   in pixels; `gt_id` is the matched ground-truth identity or -1.
//! - `<family>.u8`, `count × H × W × 3` bytes: crop `k` is the BGR, row-major HWC image at byte
//!   offset `k·H·W·3`.
//!
//! The reader rejects, naming the file, the line and the field: a manifest that is not this JSON
//! (unknown keys included), another format name or version, a family other than `person` and
//! `vehicle`, a crop size other than the family's ([`CropFamily::height`] × [`CropFamily::width`]),
//! a family listed twice or with no crops, a file name with a path in it; a CSV header other than
//! [`COLUMNS`], a row with another number of fields, a non-numeric, NaN or infinite number, a box
//! with `w` or `h` ≤ 0, a frame below 1 or beyond the manifest's `frames`, an unknown class code,
//! an index out of order, a tracklet in two families or twice in one frame, a row of a family the
//! manifest does not list, a family whose row count differs from its `count`; a pixel file whose
//! size is not `count·H·W·3`.

use super::csv_text::{check_header, parse_size, parse_u32, push_display, read_text, CsvInput, FirstSeen};
use crate::error::{parse_finite, parse_int, FormatError, Result};
use crate::{BBox, RoadUserClass};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The `format` value of a manifest.
pub const FORMAT: &str = "vibe-crops";
/// The `version` this code reads and writes.
pub const VERSION: u32 = 1;
/// The manifest's file name inside a crops directory.
pub const MANIFEST_FILE: &str = "crops.json";
/// The rows' file name inside a crops directory.
pub const ROWS_FILE: &str = "crops.csv";
/// The header of `crops.csv`.
pub const COLUMNS: [&str; 11] = ["family", "index", "tracklet", "frame", "class", "x", "y", "w", "h", "score", "gt_id"];
/// A JSON object (the manifest's `iou_tracker`), nameable without depending on serde_json.
pub type JsonObject = serde_json::Map<String, serde_json::Value>;
/// The grey that fills the parts of a crop outside the image (B, G, R).
pub const FILL_BGR: [u8; 3] = [114, 114, 114];

/// The class families, one appearance model each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CropFamily {
    /// Pedestrians, two-wheelers and detections without a class: crops 128 × 64 (H × W).
    Person,
    /// Cars, buses and trucks: crops 64 × 128 (H × W).
    Vehicle,
}

impl CropFamily {
    /// Both families, in file order.
    pub const ALL: [CropFamily; 2] = [Self::Person, Self::Vehicle];

    /// Crop height in pixels.
    pub const fn height(self) -> usize {
        match self {
            Self::Person => 128,
            Self::Vehicle => 64,
        }
    }

    /// Crop width in pixels.
    pub const fn width(self) -> usize {
        match self {
            Self::Person => 64,
            Self::Vehicle => 128,
        }
    }

    /// Bytes of one crop: `height · width · 3`.
    pub const fn crop_bytes(self) -> usize {
        self.height() * self.width() * 3
    }

    /// The aspect ratio W / H a box is widened or heightened to before it is cut.
    pub fn aspect(self) -> f64 {
        self.width() as f64 / self.height() as f64
    }

    /// The name written in files (`person`, `vehicle`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Person => "person",
            Self::Vehicle => "vehicle",
        }
    }

    /// The family of a name written by [`name`](Self::name).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.name() == name)
    }

    /// The family of a detection's class: vehicles for cars, buses and trucks, persons for
    /// pedestrians, two-wheelers and detections without a class.
    pub const fn of(class: Option<RoadUserClass>) -> Self {
        match class {
            Some(c) if c.is_vehicle() => Self::Vehicle,
            _ => Self::Person,
        }
    }

    /// The default pixel file name, `<name>.u8`.
    pub fn default_file(self) -> String {
        format!("{}.u8", self.name())
    }
}

impl std::fmt::Display for CropFamily {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One entry of the manifest's `families`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CropFamilyEntry {
    /// `person` or `vehicle` (checked against [`CropFamily::from_name`]).
    pub name: String,
    /// Crop height, the family's [`CropFamily::height`].
    pub height: usize,
    /// Crop width, the family's [`CropFamily::width`].
    pub width: usize,
    /// Number of crops (> 0).
    pub count: usize,
    /// The pixel file, a plain name inside the directory.
    pub file: String,
}

impl CropFamilyEntry {
    /// The family (valid once the manifest has been read).
    pub fn family(&self) -> Option<CropFamily> {
        CropFamily::from_name(&self.name)
    }

    /// The size the pixel file must have: `count · height · width · 3`.
    pub fn expected_bytes(&self) -> Option<u64> {
        let n = self.count.checked_mul(self.height)?.checked_mul(self.width)?.checked_mul(3)?;
        u64::try_from(n).ok()
    }
}

/// `crops.json`: where the crops came from and what files hold them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CropsManifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// The video the crops were cut from.
    pub video: String,
    /// The detections file (MOTChallenge text).
    pub detections: String,
    /// The ground-truth file used for `gt_id`, if any.
    pub gt: Option<String>,
    /// Number of video frames read (every row's frame is ≤ this).
    pub frames: u32,
    /// The video's frame rate (finite, > 0).
    pub fps: f64,
    /// The IOU tracker's configuration that made the tracklets (a JSON object, kept as written).
    pub iou_tracker: JsonObject,
    /// The families with at least one crop.
    pub families: Vec<CropFamilyEntry>,
}

impl CropsManifest {
    /// The entry of `family`, if it has crops.
    pub fn family(&self, family: CropFamily) -> Option<&CropFamilyEntry> {
        self.families.iter().find(|e| e.family() == Some(family))
    }
}

/// One row of `crops.csv`: one crop of one tracked detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropRow {
    /// The crop's family (which pixel file it is in).
    pub family: CropFamily,
    /// Position in the family's pixel file, 0-based.
    pub index: u32,
    /// The IOU tracker's id of the tracklet (≥ 0, unique across families).
    pub tracklet: u32,
    /// 1-based frame (MOTChallenge).
    pub frame: u32,
    /// The detection's class; `None` (written -1) when the detections carry none.
    pub class: Option<RoadUserClass>,
    /// The detection box in pixels (`w`, `h` > 0).
    pub bbox: BBox,
    /// The detection's score.
    pub score: f64,
    /// The ground-truth identity matched to the detection; `None` (written -1) when unmatched or
    /// without ground truth.
    pub gt_id: Option<u32>,
}

/// A whole crops directory in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct CropSet {
    /// `crops.json`.
    pub manifest: CropsManifest,
    /// `crops.csv`, in file order.
    pub rows: Vec<CropRow>,
    /// The pixel bytes of each family in the manifest, in manifest order.
    pub pixels: Vec<(CropFamily, Vec<u8>)>,
}

impl CropSet {
    /// The pixel bytes of `family` (empty when it has no crops).
    pub fn family_pixels(&self, family: CropFamily) -> &[u8] {
        self.pixels.iter().find(|(f, _)| *f == family).map_or(&[], |(_, p)| p.as_slice())
    }

    /// Crop `index` of `family`: `height · width · 3` BGR bytes, HWC.
    pub fn crop(&self, family: CropFamily, index: usize) -> Option<&[u8]> {
        let n = family.crop_bytes();
        self.family_pixels(family).get(index.checked_mul(n)?..index.checked_add(1)?.checked_mul(n)?)
    }

    /// The rows of `family`, in index order.
    pub fn family_rows(&self, family: CropFamily) -> impl Iterator<Item = &CropRow> + '_ {
        self.rows.iter().filter(move |r| r.family == family)
    }
}

/// Read and validate a crops directory, pixels included.
pub fn read_crops(dir: &Path) -> Result<CropSet> {
    let manifest_path = dir.join(MANIFEST_FILE);
    let rows_path = dir.join(ROWS_FILE);
    let manifest = read_text(&manifest_path)?;
    let rows = read_text(&rows_path)?;
    parse_crops(dir, &manifest, &rows, |file| {
        let path = dir.join(file);
        std::fs::read(&path).map_err(|e| FormatError::io(&path, &e))
    })
}

/// Read and validate a crops directory without loading the pixels: the manifest and the rows,
/// with each pixel file's size checked on disk.
pub fn read_crops_index(dir: &Path) -> Result<(CropsManifest, Vec<CropRow>)> {
    let manifest_path = dir.join(MANIFEST_FILE);
    let rows_path = dir.join(ROWS_FILE);
    let manifest = parse_manifest(&read_text(&manifest_path)?, &manifest_path)?;
    let (rows, lines) = parse_rows_at(&read_text(&rows_path)?, &rows_path)?;
    check_rows(&manifest, &rows, &lines, &rows_path)?;
    for entry in &manifest.families {
        let path = dir.join(&entry.file);
        let len = std::fs::metadata(&path).map_err(|e| FormatError::io(&path, &e))?.len();
        check_pixel_size(&path, entry, len)?;
    }
    Ok((manifest, rows))
}

/// Parse and validate a crops directory from its texts; `pixels(file)` returns the bytes of a
/// pixel file named in the manifest. `dir` names the files in errors. (The reader for tests and
/// fuzzing; [`read_crops`] calls it with the files on disk.)
pub fn parse_crops(
    dir: &Path,
    manifest_text: &str,
    rows_text: &str,
    mut pixels: impl FnMut(&str) -> Result<Vec<u8>>,
) -> Result<CropSet> {
    let manifest_path = dir.join(MANIFEST_FILE);
    let rows_path = dir.join(ROWS_FILE);
    let manifest = parse_manifest(manifest_text, &manifest_path)?;
    let (rows, lines) = parse_rows_at(rows_text, &rows_path)?;
    check_rows(&manifest, &rows, &lines, &rows_path)?;
    let mut loaded = Vec::with_capacity(manifest.families.len());
    for entry in &manifest.families {
        let path = dir.join(&entry.file);
        let bytes = pixels(&entry.file)?;
        check_pixel_size(&path, entry, bytes.len() as u64)?;
        // validated by parse_manifest
        let family = entry.family().ok_or_else(|| FormatError::key(&manifest_path, "families.name", "unknown"))?;
        loaded.push((family, bytes));
    }
    Ok(CropSet { manifest, rows, pixels: loaded })
}

fn check_pixel_size(path: &Path, entry: &CropFamilyEntry, len: u64) -> Result<()> {
    match entry.expected_bytes() {
        Some(n) if n == len => Ok(()),
        Some(n) => Err(FormatError::key(
            path,
            "count",
            format!(
                "file has {len} bytes but count {} × {} × {} × 3 = {n} (truncated or not this family's file)",
                entry.count, entry.height, entry.width
            ),
        )),
        None => Err(FormatError::key(path, "count", format!("count {} too large", entry.count))),
    }
}

/// Parse and validate `crops.json` text; `source` names it in errors.
pub fn parse_manifest(text: &str, source: &Path) -> Result<CropsManifest> {
    let m: CropsManifest = serde_json::from_str(text).map_err(|e| {
        if e.line() == 0 {
            FormatError::file(source, e.to_string())
        } else {
            FormatError::line(source, e.line(), e.to_string())
        }
    })?;
    if m.format != FORMAT {
        return Err(FormatError::key(source, "format", format!("expected {FORMAT:?}, found {:?}", m.format)));
    }
    if m.version != VERSION {
        return Err(FormatError::key(
            source,
            "version",
            format!("version {} not supported (reads {VERSION})", m.version),
        ));
    }
    if !(m.fps.is_finite() && m.fps > 0.0) {
        return Err(FormatError::key(source, "fps", format!("must be finite and > 0, found {}", m.fps)));
    }
    let mut seen = FirstSeen::new();
    let mut files = FirstSeen::new();
    for (i, e) in m.families.iter().enumerate() {
        let key = |k: &str| format!("families[{i}].{k}");
        let Some(family) = e.family() else {
            return Err(FormatError::key(
                source,
                key("name"),
                format!("unknown family {:?} (expected person or vehicle)", e.name),
            ));
        };
        if let Err(first) = seen.insert(family, i) {
            return Err(FormatError::key(source, key("name"), format!("family {family} also in families[{first}]")));
        }
        if e.height != family.height() || e.width != family.width() {
            return Err(FormatError::key(
                source,
                key("height"),
                format!(
                    "crop size {}×{} but {family} crops are {}×{} (H×W)",
                    e.height,
                    e.width,
                    family.height(),
                    family.width()
                ),
            ));
        }
        if e.count == 0 {
            return Err(FormatError::key(source, key("count"), "a family without crops must be left out"));
        }
        let plain = !e.file.is_empty()
            && e.file != "."
            && e.file != ".."
            && !e.file.contains(['/', '\\', '\0'])
            && e.file != MANIFEST_FILE
            && e.file != ROWS_FILE;
        if !plain {
            return Err(FormatError::key(
                source,
                key("file"),
                format!("{:?} is not a plain file name inside the directory", e.file),
            ));
        }
        if let Err(first) = files.insert(e.file.as_str(), i) {
            return Err(FormatError::key(source, key("file"), format!("file {:?} also in families[{first}]", e.file)));
        }
    }
    Ok(m)
}

/// Parse `crops.csv` text, checking each row on its own (cross-row checks against the manifest
/// are [`parse_crops`]'s); `source` names it in errors.
pub fn parse_rows(text: &str, source: &Path) -> Result<Vec<CropRow>> {
    parse_rows_at(text, source).map(|(rows, _)| rows)
}

/// The rows and the line each is on.
fn parse_rows_at(text: &str, source: &Path) -> Result<(Vec<CropRow>, Vec<usize>)> {
    let mut input = CsvInput::new(text, source);
    let header = input.header()?;
    check_header(source, &header, &COLUMNS)?;
    if let Some(extra) = header.names.get(COLUMNS.len()) {
        return Err(FormatError::field(
            source,
            header.line,
            extra.clone(),
            format!("unexpected column `{extra}` (the header must be `{}`)", COLUMNS.join(",")),
        ));
    }
    let mut rows = Vec::new();
    let mut lines = Vec::new();
    input.for_each_record(COLUMNS.len(), |line, record| {
        let field = |i: usize| record.get(i).unwrap_or_default();
        let name = field(0);
        let family = CropFamily::from_name(name).ok_or_else(|| {
            FormatError::field(
                source,
                line,
                COLUMNS[0],
                format!("unknown family {name:?} (expected person or vehicle)"),
            )
        })?;
        let index = parse_u32(source, line, COLUMNS[1], field(1))?;
        let tracklet = parse_u32(source, line, COLUMNS[2], field(2))?;
        let frame = parse_u32(source, line, COLUMNS[3], field(3))?;
        if frame < 1 {
            return Err(FormatError::field(source, line, COLUMNS[3], "frame must be ≥ 1 (1-based, MOTChallenge)"));
        }
        let code = parse_int(source, line, COLUMNS[4], field(4))?;
        let class = match code {
            -1 => None,
            c => Some(RoadUserClass::from_code(c).ok_or_else(|| {
                FormatError::field(source, line, COLUMNS[4], format!("unknown class code {c} (0..=4 or -1)"))
            })?),
        };
        let bbox = BBox::new(
            parse_finite(source, line, COLUMNS[5], field(5))?,
            parse_finite(source, line, COLUMNS[6], field(6))?,
            parse_size(source, line, COLUMNS[7], field(7), false)?,
            parse_size(source, line, COLUMNS[8], field(8), false)?,
        );
        let score = parse_finite(source, line, COLUMNS[9], field(9))?;
        let gt = parse_int(source, line, COLUMNS[10], field(10))?;
        let gt_id = match gt {
            -1 => None,
            g => Some(u32::try_from(g).map_err(|_| {
                FormatError::field(
                    source,
                    line,
                    COLUMNS[10],
                    format!("gt_id {g} is neither -1 nor in 0..={}", u32::MAX),
                )
            })?),
        };
        rows.push(CropRow { family, index, tracklet, frame, class, bbox, score, gt_id });
        lines.push(line);
        Ok(())
    })?;
    Ok((rows, lines))
}

/// The checks across rows and against the manifest; `lines[i]` is the line of `rows[i]` in
/// `source` (`crops.csv`).
fn check_rows(manifest: &CropsManifest, rows: &[CropRow], lines: &[usize], source: &Path) -> Result<()> {
    let mut next = [0u32; 2];
    let mut tracklet_family: HashMap<u32, CropFamily> = HashMap::new();
    let mut tracklet_frame = FirstSeen::new();
    for (r, &line) in rows.iter().zip(lines) {
        let Some(entry) = manifest.family(r.family) else {
            return Err(FormatError::field(
                source,
                line,
                COLUMNS[0],
                format!("family {} is not listed in {MANIFEST_FILE}", r.family),
            ));
        };
        let slot = &mut next[r.family as usize];
        if r.index != *slot {
            return Err(FormatError::field(
                source,
                line,
                COLUMNS[1],
                format!("index {} out of order: the next {} crop is {}", r.index, r.family, *slot),
            ));
        }
        *slot += 1;
        if *slot as usize > entry.count {
            return Err(FormatError::field(
                source,
                line,
                COLUMNS[1],
                format!("more {} rows than its count {} in {MANIFEST_FILE}", r.family, entry.count),
            ));
        }
        if r.frame > manifest.frames {
            return Err(FormatError::field(
                source,
                line,
                COLUMNS[3],
                format!("frame {} beyond the {} frames of {MANIFEST_FILE}", r.frame, manifest.frames),
            ));
        }
        match tracklet_family.entry(r.tracklet) {
            std::collections::hash_map::Entry::Occupied(e) if *e.get() != r.family => {
                return Err(FormatError::field(
                    source,
                    line,
                    COLUMNS[2],
                    format!("tracklet {} is in both families ({} and {})", r.tracklet, e.get(), r.family),
                ));
            }
            std::collections::hash_map::Entry::Occupied(_) => {}
            std::collections::hash_map::Entry::Vacant(e) => {
                e.insert(r.family);
            }
        }
        if let Err(first) = tracklet_frame.insert((r.tracklet, r.frame), line) {
            return Err(FormatError::field(
                source,
                line,
                COLUMNS[2],
                format!("tracklet {} twice in frame {} (also line {first})", r.tracklet, r.frame),
            ));
        }
    }
    for entry in &manifest.families {
        let Some(family) = entry.family() else { continue };
        let found = next[family as usize] as usize;
        if found != entry.count {
            return Err(FormatError::key(
                source,
                COLUMNS[0],
                format!("{family} has {found} rows but count {} in {MANIFEST_FILE}", entry.count),
            ));
        }
    }
    Ok(())
}

/// The CSV text of rows, numbers in the shortest text that reads back to the same value.
pub fn format_rows(rows: &[CropRow]) -> String {
    let mut out = COLUMNS.join(",");
    out.push('\n');
    for r in rows {
        push_row(&mut out, r);
    }
    out
}

fn push_row(out: &mut String, r: &CropRow) {
    let class = r.class.map_or(-1, |c| i64::from(c.code()));
    let gt = r.gt_id.map_or(-1, i64::from);
    let b = &r.bbox;
    push_display(
        out,
        format_args!(
            "{},{},{},{},{class},{},{},{},{},{},{gt}\n",
            r.family, r.index, r.tracklet, r.frame, b.x, b.y, b.w, b.h, r.score
        ),
    );
}

/// The JSON text of a manifest.
pub fn format_manifest(manifest: &CropsManifest) -> String {
    // Serialising plain structs with string keys cannot fail.
    let mut s = serde_json::to_string_pretty(manifest).unwrap_or_default();
    s.push('\n');
    s
}

/// Validate and write a whole crops set to `dir` (created if missing). Nothing is written when the
/// set would not read back.
pub fn write_crops(dir: &Path, set: &CropSet) -> Result<()> {
    let manifest_text = format_manifest(&set.manifest);
    let rows_text = format_rows(&set.rows);
    parse_crops(dir, &manifest_text, &rows_text, |file| {
        let entry = set.manifest.families.iter().find(|e| e.file == file);
        let family = entry.and_then(CropFamilyEntry::family);
        Ok(family.map(|f| set.family_pixels(f).to_vec()).unwrap_or_default())
    })?;
    std::fs::create_dir_all(dir).map_err(|e| FormatError::file(dir, format!("cannot create: {e}")))?;
    for (family, bytes) in &set.pixels {
        if let Some(entry) = set.manifest.family(*family) {
            let path = dir.join(&entry.file);
            std::fs::write(&path, bytes).map_err(|e| FormatError::file(&path, format!("cannot write: {e}")))?;
        }
    }
    let rows_path = dir.join(ROWS_FILE);
    std::fs::write(&rows_path, rows_text).map_err(|e| FormatError::file(&rows_path, format!("cannot write: {e}")))?;
    let path = dir.join(MANIFEST_FILE);
    std::fs::write(&path, manifest_text).map_err(|e| FormatError::file(&path, format!("cannot write: {e}")))
}

/// Everything of a manifest but the families, which [`CropsWriter::finish`] fills in.
#[derive(Debug, Clone, PartialEq)]
pub struct CropsSource {
    /// The video the crops are cut from.
    pub video: String,
    /// The detections file.
    pub detections: String,
    /// The ground-truth file, if any.
    pub gt: Option<String>,
    /// The video's frame rate.
    pub fps: f64,
    /// The IOU tracker's configuration.
    pub iou_tracker: JsonObject,
}

/// Writes a crops directory one crop at a time, so that a long video's crops need not fit in
/// memory: pixels go straight to `<family>.u8`, rows and manifest are written by
/// [`finish`](Self::finish), which reads the directory's index back to validate it.
pub struct CropsWriter {
    dir: PathBuf,
    files: [Option<BufWriter<File>>; 2],
    rows: Vec<CropRow>,
    counts: [u32; 2],
}

impl CropsWriter {
    /// Start writing into `dir` (created if missing; existing crops files are replaced).
    pub fn create(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| FormatError::file(dir, format!("cannot create: {e}")))?;
        for family in CropFamily::ALL {
            let path = dir.join(family.default_file());
            if path.exists() {
                std::fs::remove_file(&path).map_err(|e| FormatError::file(&path, format!("cannot remove: {e}")))?;
            }
        }
        Ok(Self { dir: dir.to_path_buf(), files: [None, None], rows: Vec::new(), counts: [0; 2] })
    }

    /// Append one crop: `row.index` is set to its position in the family's file; `pixels` must be
    /// `row.family.crop_bytes()` long. Returns the index.
    pub fn push(&mut self, mut row: CropRow, pixels: &[u8]) -> Result<u32> {
        let family = row.family;
        let path = self.dir.join(family.default_file());
        if pixels.len() != family.crop_bytes() {
            return Err(FormatError::file(
                &path,
                format!("a {family} crop is {} bytes, given {}", family.crop_bytes(), pixels.len()),
            ));
        }
        let slot = &mut self.files[family as usize];
        if slot.is_none() {
            let f = File::create(&path).map_err(|e| FormatError::file(&path, format!("cannot create: {e}")))?;
            *slot = Some(BufWriter::with_capacity(1 << 20, f));
        }
        if let Some(w) = slot.as_mut() {
            w.write_all(pixels).map_err(|e| FormatError::file(&path, format!("cannot write: {e}")))?;
        }
        row.index = self.counts[family as usize];
        self.counts[family as usize] += 1;
        self.rows.push(row);
        Ok(row.index)
    }

    /// The crops pushed so far, per family (person, vehicle).
    pub fn counts(&self) -> [u32; 2] {
        self.counts
    }

    /// The rows pushed so far.
    pub fn rows(&self) -> &[CropRow] {
        &self.rows
    }

    /// Flush the pixel files, write `crops.csv` and `crops.json` for `frames` frames read, and
    /// validate the directory by reading its index back.
    pub fn finish(mut self, source: CropsSource, frames: u32) -> Result<CropsManifest> {
        let mut families = Vec::new();
        for family in CropFamily::ALL {
            let path = self.dir.join(family.default_file());
            if let Some(mut w) = self.files[family as usize].take() {
                w.flush().map_err(|e| FormatError::file(&path, format!("cannot write: {e}")))?;
            }
            let count = self.counts[family as usize] as usize;
            if count > 0 {
                families.push(CropFamilyEntry {
                    name: family.name().into(),
                    height: family.height(),
                    width: family.width(),
                    count,
                    file: family.default_file(),
                });
            }
        }
        let manifest = CropsManifest {
            format: FORMAT.into(),
            version: VERSION,
            video: source.video,
            detections: source.detections,
            gt: source.gt,
            frames,
            fps: source.fps,
            iou_tracker: source.iou_tracker,
            families,
        };
        let rows_path = self.dir.join(ROWS_FILE);
        std::fs::write(&rows_path, format_rows(&self.rows))
            .map_err(|e| FormatError::file(&rows_path, format!("cannot write: {e}")))?;
        let path = self.dir.join(MANIFEST_FILE);
        std::fs::write(&path, format_manifest(&manifest))
            .map_err(|e| FormatError::file(&path, format!("cannot write: {e}")))?;
        read_crops_index(&self.dir)?;
        Ok(manifest)
    }
}

#[cfg(test)]
mod tests;
