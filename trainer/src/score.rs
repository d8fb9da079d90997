//! `vibe-train score`: a tracker's output against ground truth, in the metrics of
//! [`vibe_shared::mot_metrics`] (CLEAR-MOT, IDF1, HOTA), one row per sequence plus an overall row.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use vibe_shared::formats::mot::{read_mot, read_mot_or_empty, MotKind};
use vibe_shared::formats::trajectory::{read_trajectories, read_trajectories_or_empty};
use vibe_shared::mot_metrics::{self, Counts, GroundMatcher, IouMatcher, Metrics, Observation};
use vibe_shared::GroundPoint;

/// What `vibe-train score` reads and how it matches.
#[derive(clap::Args, Debug, Clone)]
pub struct ScoreArgs {
    /// Ground truth: MOTChallenge text (`frame,id,x,y,w,h,conf,…`), or with --ground a
    /// trajectory CSV or MOTChallenge text with metres in columns 8–9. Repeat for several
    /// sequences, in the same order as --tracks.
    #[arg(long = "gt", value_name = "FILE", required = true)]
    pub gt: Vec<PathBuf>,

    /// The tracker's output for the same sequence, in the same format as its --gt.
    #[arg(long = "tracks", value_name = "FILE", required = true)]
    pub tracks: Vec<PathBuf>,

    /// Drop ground-truth rows whose confidence (column 7) is below this; MOTChallenge ground
    /// truth (MOT15) needs 1. Default: keep every row.
    #[arg(long, value_name = "CONF")]
    pub min_conf: Option<f64>,

    /// A match needs at least this IoU (MOTChallenge: 0.5).
    #[arg(long, value_name = "IOU", default_value_t = 0.5, conflicts_with = "ground")]
    pub iou: f64,

    /// Match ground-plane positions in metres instead of image boxes.
    #[arg(long)]
    pub ground: bool,

    /// With --ground: a match needs the positions at most this many metres apart.
    #[arg(long, value_name = "METRES", default_value_t = 1.0, requires = "ground")]
    pub max_dist: f64,

    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Scores every `--gt`/`--tracks` pair and prints the table (or JSON).
pub fn run(args: &ScoreArgs) -> Result<()> {
    vibe_shared::out!("{}", render(args)?)?;
    Ok(())
}

/// What [`run`] prints.
pub fn render(args: &ScoreArgs) -> Result<String> {
    if args.gt.len() != args.tracks.len() {
        bail!("{} --gt files but {} --tracks files: give one --tracks per --gt", args.gt.len(), args.tracks.len());
    }
    let mut counts = Vec::with_capacity(args.gt.len());
    for (gt, tracks) in args.gt.iter().zip(&args.tracks) {
        let c = score_pair(args, gt, tracks)
            .with_context(|| format!("scoring {} against {}", tracks.display(), gt.display()))?;
        counts.push((sequence_name(gt), c));
    }
    let rows: Vec<(String, Metrics)> = counts.iter().map(|(name, c)| (name.clone(), Metrics::from_counts(c))).collect();
    let overall = Metrics::from_counts(&Counts::merge(counts.iter().map(|(_, c)| c)));
    if args.json {
        return Ok(mot_metrics::render_json(&rows, &overall)? + "\n");
    }
    let mut table = rows;
    if table.len() > 1 {
        table.push(("OVERALL".to_owned(), overall));
    }
    Ok(format!("{}\n{}", settings(args), mot_metrics::render_table(&table)))
}

/// One line saying how the table was computed.
fn settings(args: &ScoreArgs) -> String {
    let matching = if args.ground {
        format!("ground plane, match within {} m, MOTP in metres", args.max_dist)
    } else {
        format!("image boxes, match at IoU ≥ {}, MOTP = mean 1 − IoU", args.iou)
    };
    let filter = args
        .min_conf
        .map_or("every ground-truth row kept".to_owned(), |c| format!("ground-truth rows with conf < {c} dropped"));
    format!("# {matching}; {filter}")
}

fn score_pair(args: &ScoreArgs, gt: &Path, tracks: &Path) -> Result<Counts> {
    if args.ground {
        let matcher = GroundMatcher::new(args.max_dist)?;
        Ok(mot_metrics::evaluate(
            &matcher,
            &ground_points(gt, args.min_conf, false)?,
            &ground_points(tracks, None, true)?,
        )?)
    } else {
        let matcher = IouMatcher::new(args.iou)?;
        Ok(mot_metrics::evaluate(&matcher, &boxes(gt, args.min_conf, false)?, &boxes(tracks, None, true)?)?)
    }
}

fn is_csv(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"))
}

/// MOTChallenge rows of `path`; a tracker's output may be empty (a quiet street: every ground
/// truth object is then missed), the ground truth may not.
fn mot_rows(path: &Path, may_be_empty: bool) -> Result<Vec<vibe_shared::formats::mot::MotRow>> {
    Ok(if may_be_empty { read_mot_or_empty(path, MotKind::Tracks)? } else { read_mot(path, MotKind::Tracks)? })
}

fn boxes(path: &Path, min_conf: Option<f64>, may_be_empty: bool) -> Result<Vec<Observation<vibe_shared::BBox>>> {
    if is_csv(path) {
        bail!("{}: a trajectory CSV holds ground positions, not boxes: score it with --ground", path.display());
    }
    Ok(mot_metrics::boxes(&mot_rows(path, may_be_empty)?, min_conf))
}

fn ground_points(path: &Path, min_conf: Option<f64>, may_be_empty: bool) -> Result<Vec<Observation<GroundPoint>>> {
    if is_csv(path) {
        // trajectories carry no confidence: every row counts
        let table = if may_be_empty { read_trajectories_or_empty(path)? } else { read_trajectories(path)? };
        Ok(mot_metrics::trajectory_points(&table))
    } else {
        Ok(mot_metrics::ground_points(&mot_rows(path, may_be_empty)?, min_conf))
    }
}

/// The sequence a ground-truth file belongs to: MOTChallenge keeps it as `<seq>/gt/gt.txt` (or
/// `<seq>/gt.txt`), so a file named `gt` is named after its folder; any other file after itself.
fn sequence_name(gt: &Path) -> String {
    let name = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned());
    let stem = gt.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    if stem != "gt" {
        return stem;
    }
    let mut dir = gt.parent();
    while let Some(d) = dir.filter(|d| name(d).as_deref() == Some("gt")) {
        dir = d.parent();
    }
    dir.and_then(name).unwrap_or(stem)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: ScoreArgs,
    }

    fn parse(argv: &[&str]) -> ScoreArgs {
        Cli::try_parse_from(std::iter::once("score").chain(argv.iter().copied())).unwrap().args
    }

    const GT: &str = "1,1,10,10,20,40,1,-1,-1,-1\n2,1,12,10,20,40,1,-1,-1,-1\n2,2,100,10,20,40,0,-1,-1,-1\n";
    const TRACKS: &str = "1,5,10,10,20,40,1,-1,-1,-1\n2,5,12,11,20,40,1,-1,-1,-1\n";

    #[test]
    fn scores_files_as_a_table_and_as_json() {
        let dir = tempfile::tempdir().unwrap();
        let seq = dir.path().join("seq-a").join("gt");
        std::fs::create_dir_all(&seq).unwrap();
        let (gt, tracks) = (seq.join("gt.txt"), dir.path().join("tracks.txt"));
        std::fs::write(&gt, GT).unwrap();
        std::fs::write(&tracks, TRACKS).unwrap();
        let (g, t) = (gt.to_str().unwrap(), tracks.to_str().unwrap());

        // the conf-0 row of object 2 is dropped: a perfect score
        let args = parse(&["--gt", g, "--tracks", t, "--min-conf", "1"]);
        run(&args).unwrap();
        let text = render(&args).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert!(lines[0].contains("IoU ≥ 0.5") && lines[0].contains("conf < 1 dropped"), "{text}");
        assert!(lines[2].starts_with("seq-a ") && lines[2].contains("100.0%"), "{text}");

        // kept, it is a miss; two pairs add an OVERALL row
        let args = parse(&["--gt", g, "--tracks", t, "--gt", g, "--tracks", t]);
        let text = render(&args).unwrap();
        assert_eq!(text.lines().count(), 5, "{text}");
        assert!(text.lines().last().unwrap().starts_with("OVERALL"), "{text}");

        let json = render(&ScoreArgs { json: true, ..args }).unwrap();
        assert!(
            json.contains("\"name\": \"seq-a\"") && json.contains("\"num_misses\": 2") && json.contains("\"overall\""),
            "{json}"
        );
    }

    #[test]
    fn a_quiet_tracker_output_scores_every_object_missed_but_an_empty_gt_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (gt, tracks) = (dir.path().join("gt.txt"), dir.path().join("tracks.txt"));
        std::fs::write(&gt, GT).unwrap();
        std::fs::write(&tracks, "").unwrap();
        let (g, t) = (gt.to_str().unwrap(), tracks.to_str().unwrap());
        let json = render(&parse(&["--gt", g, "--tracks", t, "--json"])).unwrap();
        assert!(json.contains("\"num_misses\": 3") && json.contains("\"num_false_positives\": 0"), "{json}");
        let e = render(&parse(&["--gt", t, "--tracks", g])).unwrap_err();
        assert!(format!("{e:#}").contains("empty file"), "{e:#}");
    }

    #[test]
    fn ground_plane_from_mot_columns_and_trajectories() {
        let dir = tempfile::tempdir().unwrap();
        let gt = dir.path().join("gt.txt");
        std::fs::write(&gt, "1,1,10,10,20,40,1,0,0,-1\n2,1,10,10,20,40,1,0,0,-1\n").unwrap();
        let tracks = dir.path().join("tracks.csv");
        std::fs::write(
            &tracks,
            "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n\
             4,1,0,pedestrian,0.3,0.4,0,0,0,0.5,0.5\n4,2,100,pedestrian,3,0,0,0,0,0.5,0.5\n",
        )
        .unwrap();
        let (g, t) = (gt.to_str().unwrap(), tracks.to_str().unwrap());
        let json = render(&parse(&["--gt", g, "--tracks", t, "--ground", "--json"])).unwrap();
        assert!(json.contains("\"num_matches\": 1") && json.contains("\"motp\": 0.5"), "{json}");
        let json = render(&parse(&["--gt", g, "--tracks", t, "--ground", "--max-dist", "4", "--json"])).unwrap();
        assert!(json.contains("\"num_matches\": 2"), "{json}");
        // the thresholds belong to their modes
        let wrong =
            |argv: &[&str]| Cli::try_parse_from(["score", "--gt", g, "--tracks", t].iter().chain(argv)).is_err();
        assert!(wrong(&["--max-dist", "2"]) && wrong(&["--ground", "--iou", "0.3"]));
        // a trajectory file has no boxes
        let e = render(&parse(&["--gt", g, "--tracks", t])).unwrap_err();
        assert!(format!("{e:#}").contains("--ground"), "{e:#}");
    }

    #[test]
    fn bad_input_is_an_error_line() {
        let dir = tempfile::tempdir().unwrap();
        let gt = dir.path().join("gt.txt");
        std::fs::write(&gt, GT).unwrap();
        let bad = dir.path().join("bad.txt");
        std::fs::write(&bad, "1,5,10,10,20,40,1\n2,5,12,x,20,40,1\n").unwrap();
        let (g, b) = (gt.to_str().unwrap(), bad.to_str().unwrap());
        let e = format!("{:#}", render(&parse(&["--gt", g, "--tracks", b])).unwrap_err());
        assert!(e.contains("bad.txt:2") && e.contains("`y`"), "{e}");
        let e = render(&parse(&["--gt", g, "--tracks", b, "--gt", g])).unwrap_err();
        assert!(e.to_string().contains("2 --gt files but 1 --tracks"), "{e}");
        let e = format!("{:#}", render(&parse(&["--gt", g, "--tracks", g, "--iou", "0"])).unwrap_err());
        assert!(e.contains("IoU threshold 0"), "{e}");
        assert!(render(&parse(&["--gt", "/nonexistent/gt.txt", "--tracks", g])).is_err());
    }

    #[test]
    fn sequence_names() {
        assert_eq!(sequence_name(Path::new("data/TUD-Campus/gt/gt.txt")), "TUD-Campus");
        assert_eq!(sequence_name(Path::new("motmetrics-tud/TUD-Campus/gt.txt")), "TUD-Campus");
        assert_eq!(sequence_name(Path::new("runs/pets.txt")), "pets");
        assert_eq!(sequence_name(Path::new("gt.txt")), "gt");
    }
}
