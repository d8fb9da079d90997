//! Training crops for `vibe-train appearance` (`vibe-edge crops`): the IOU tracker's tracklets
//! cut from the video, written as a crops folder, with a contact sheet.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use opencv::core::{Mat, Point, Rect, Scalar, CV_8UC3};
use opencv::prelude::*;

use vibe_shared::formats::crops::{CropFamily, CropRow, CropsManifest, CropsSource, CropsWriter, JsonObject};
use vibe_shared::formats::mot::{read_mot, MotKind, MotRow};
use vibe_shared::{BBox, Detection};

use super::CropCutter;
use crate::source::{FrameSource, VideoSource};
use crate::track::assign::{Assigner, CostMatrix};
use crate::track::run::{detections_by_frame, run_sequence};
use crate::track::{IouConfig, IouTracker};

/// Minimum IoU of a detection and a ground-truth box for `gt_id`.
pub const GT_MIN_IOU: f64 = 0.5;

/// Arguments of `vibe-edge crops`.
#[derive(clap::Args, Debug, Clone)]
pub struct CropsArgs {
    /// The video the detections were made on (video frame n is MOT frame n + 1).
    #[arg(long, value_name = "V")]
    pub video: PathBuf,
    /// MOTChallenge detections (`frame,-1,x,y,w,h,score[,class,...]`).
    #[arg(long, value_name = "det.txt")]
    pub detections: PathBuf,
    /// The crops directory to write (`crops.json`, `crops.csv`, `<family>.u8`, `contact_sheet.jpg`).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// MOTChallenge ground truth: each crop gets the identity matched at IoU ≥ 0.5 (Hungarian
    /// per frame; rows with conf < 1 are ignored) as `gt_id`, else -1.
    #[arg(long, value_name = "gt.txt")]
    pub gt: Option<PathBuf>,
    /// Ignore detections scoring below this.
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    pub min_score: f64,
    /// Read at most this many video frames.
    #[arg(long, value_name = "N")]
    pub max_frames: Option<u32>,
}

/// What `crops` wrote.
#[derive(Debug, Clone)]
pub struct CropsReport {
    /// The manifest written.
    pub manifest: CropsManifest,
    /// Crops per family (person, vehicle).
    pub crops: [u32; 2],
    /// Distinct tracklets.
    pub tracklets: usize,
    /// Crops with a ground-truth identity.
    pub with_gt: usize,
    /// Distinct ground-truth identities among the crops.
    pub gt_ids: usize,
    /// Set when the video ended before the last tracked frame (frames read, last tracked
    /// frame): the crops of the frames after it are missing.
    pub video_ended_early: Option<(u32, u32)>,
}

/// Cut the crops of every IOU-tracker tracklet of `args.detections` out of `args.video` into
/// `args.out`; `progress(frames_read, declared)` per frame.
pub fn make_crops(args: &CropsArgs, mut progress: impl FnMut(u64, u64)) -> anyhow::Result<CropsReport> {
    if !args.min_score.is_finite() {
        anyhow::bail!("--min-score {} is not a number", args.min_score);
    }
    let rows = read_mot(&args.detections, MotKind::Detections)?;
    let kept: Vec<MotRow> = rows.into_iter().filter(|r| r.score >= args.min_score).collect();
    let mut detections = detections_by_frame(&kept);
    if let Some(m) = args.max_frames {
        detections.retain(|d| d.frame <= m);
    }
    let iou = IouConfig::default();
    let tracks = run_sequence(&mut IouTracker::new(iou), &detections, |_, _| {});
    // the tracked detections of each frame: the IOU tracker's rows carry the detection's box
    let mut by_frame: HashMap<u32, Vec<(u32, Detection)>> = HashMap::new();
    let mut dets_of: HashMap<u32, Vec<&Detection>> = HashMap::new();
    for d in &detections {
        dets_of.entry(d.frame).or_default().push(d);
    }
    for t in &tracks {
        let found = dets_of.get(&t.frame).and_then(|ds| ds.iter().find(|d| d.bbox == t.bbox && d.class == t.class));
        if let Some(d) = found {
            by_frame.entry(t.frame).or_default().push((t.id, **d));
        }
    }
    let gt = match &args.gt {
        Some(p) => Some(read_mot(p, MotKind::Tracks)?),
        None => None,
    };
    let mut gt_of: HashMap<u32, Vec<(u32, BBox)>> = HashMap::new();
    for g in gt.iter().flatten().filter(|g| g.score >= 1.0) {
        gt_of.entry(g.frame).or_default().push((u32::try_from(g.id).unwrap_or(u32::MAX), g.bbox));
    }

    let mut source = VideoSource::open(&args.video)?;
    let fps = source.fps();
    let declared = source.declared_frames();
    let mut writer = CropsWriter::create(&args.out)?;
    let mut cutter = CropCutter::new()?;
    let mut cost = CostMatrix::with_capacity(64, 64);
    let mut assigner = Assigner::with_capacity(64);
    let mut pixels = vec![0u8; CropFamily::Person.crop_bytes().max(CropFamily::Vehicle.crop_bytes())];
    let mut frame = Mat::default();
    let mut frames_read: u32 = 0;
    let last_wanted = by_frame.keys().copied().max().unwrap_or(0);
    let mut gt_ids = Vec::new();
    loop {
        if args.max_frames.is_some_and(|m| frames_read >= m) {
            break;
        }
        let Some(info) = source.next_frame(&mut frame)? else { break };
        frames_read += 1;
        progress(u64::from(frames_read), declared);
        let mot_frame = u32::try_from(info.index + 1).unwrap_or(u32::MAX);
        let Some(tracked) = by_frame.get(&mot_frame) else { continue };
        // ground-truth identities: Hungarian on 1 − IoU, pairs below GT_MIN_IOU forbidden
        gt_ids.clear();
        gt_ids.resize(tracked.len(), None);
        if let Some(g) = gt_of.get(&mot_frame) {
            cost.fill(tracked.len(), g.len(), |r, c| {
                let iou = tracked[r].1.bbox.iou(&g[c].1);
                if iou >= GT_MIN_IOU {
                    1.0 - iou
                } else {
                    f64::INFINITY
                }
            });
            for &(r, c) in assigner.hungarian(&cost, f64::INFINITY) {
                gt_ids[r] = Some(g[c].0);
            }
        }
        for (k, (tracklet, d)) in tracked.iter().enumerate() {
            let family = CropFamily::of(d.class);
            let out = &mut pixels[..family.crop_bytes()];
            cutter.cut(&frame, &d.bbox, family, out)?;
            let row = CropRow {
                family,
                index: 0,
                tracklet: *tracklet,
                frame: mot_frame,
                class: d.class,
                bbox: d.bbox,
                score: d.score,
                gt_id: gt_ids[k],
            };
            writer.push(row, out)?;
        }
    }
    let video_ended_early = (frames_read < last_wanted && args.max_frames.is_none_or(|m| frames_read < m))
        .then_some((frames_read, last_wanted));
    let counts = writer.counts();
    let rows: Vec<CropRow> = writer.rows().to_vec();
    if rows.is_empty() {
        anyhow::bail!(
            "no tracklet of {} falls in the {frames_read} frames read from {}; nothing written",
            args.detections.display(),
            args.video.display()
        );
    }
    let mut config = JsonObject::new();
    config.insert("sigma_l".into(), iou.sigma_l.into());
    config.insert("sigma_h".into(), iou.sigma_h.into());
    config.insert("sigma_iou".into(), iou.sigma_iou.into());
    config.insert("t_min".into(), iou.t_min.into());
    config.insert("min_score".into(), args.min_score.into());
    let crops_source = CropsSource {
        video: args.video.display().to_string(),
        detections: args.detections.display().to_string(),
        gt: args.gt.as_ref().map(|p| p.display().to_string()),
        fps: if fps.is_finite() && fps > 0.0 { fps } else { 15.0 },
        iou_tracker: config,
    };
    let manifest = writer.finish(crops_source, frames_read)?;
    contact_sheet(&args.out, &rows)?;
    let mut tracklets: Vec<u32> = rows.iter().map(|r| r.tracklet).collect();
    tracklets.sort_unstable();
    tracklets.dedup();
    let mut ids: Vec<u32> = rows.iter().filter_map(|r| r.gt_id).collect();
    ids.sort_unstable();
    ids.dedup();
    Ok(CropsReport {
        manifest,
        crops: counts,
        tracklets: tracklets.len(),
        with_gt: rows.iter().filter(|r| r.gt_id.is_some()).count(),
        gt_ids: ids.len(),
        video_ended_early,
    })
}

/// Tracklets and crops per tracklet on the contact sheet.
const SHEET_TRACKLETS: usize = 24;
const SHEET_PER_TRACKLET: usize = 8;

/// `DIR/contact_sheet.jpg`: one row per tracklet (the longest first, at most 24), eight crops
/// spread over its length, in 128 × 128 cells, with the tracklet id (and gt id) written on the
/// first cell. Reads the crops back from the directory's pixel files.
pub fn contact_sheet(dir: &Path, rows: &[CropRow]) -> anyhow::Result<()> {
    let mut by_tracklet: HashMap<u32, Vec<&CropRow>> = HashMap::new();
    for r in rows {
        by_tracklet.entry(r.tracklet).or_default().push(r);
    }
    let mut list: Vec<(u32, Vec<&CropRow>)> = by_tracklet.into_iter().collect();
    list.sort_by_key(|(id, rs)| (std::cmp::Reverse(rs.len()), *id));
    list.truncate(SHEET_TRACKLETS);
    let files: Vec<(CropFamily, Vec<u8>)> = CropFamily::ALL
        .into_iter()
        .filter_map(|f| std::fs::read(dir.join(f.default_file())).ok().map(|b| (f, b)))
        .collect();
    let cell = 128;
    let (cols, nrows) = (SHEET_PER_TRACKLET as i32, list.len().max(1) as i32);
    let mut sheet = Mat::new_rows_cols_with_default(nrows * cell, cols * cell, CV_8UC3, Scalar::all(40.0))?;
    for (ri, (id, rs)) in list.iter().enumerate() {
        let n = rs.len();
        for k in 0..SHEET_PER_TRACKLET.min(n) {
            let r = rs[k * n / SHEET_PER_TRACKLET.min(n)];
            let Some((_, bytes)) = files.iter().find(|(f, _)| *f == r.family) else { continue };
            let size = r.family.crop_bytes();
            let Some(px) = bytes.get(r.index as usize * size..(r.index as usize + 1) * size) else { continue };
            let (h, w) = (r.family.height() as i32, r.family.width() as i32);
            let img = Mat::new_rows_cols_with_data(h, w * 3, px)?;
            let img = img.reshape(3, h)?;
            let (x0, y0) = (k as i32 * cell + (cell - w) / 2, ri as i32 * cell + (cell - h) / 2);
            let mut roi = sheet.roi_mut(Rect::new(x0, y0, w, h))?;
            img.copy_to(&mut roi)?;
        }
        let label = match rs.iter().find_map(|r| r.gt_id) {
            Some(g) => format!("t{id} gt{g} n{n}"),
            None => format!("t{id} n{n}"),
        };
        opencv::imgproc::put_text(
            &mut sheet,
            &label,
            Point::new(2, ri as i32 * cell + 12),
            opencv::imgproc::FONT_HERSHEY_SIMPLEX,
            0.4,
            Scalar::new(0.0, 255.0, 255.0, 0.0),
            1,
            opencv::imgproc::LINE_AA,
            false,
        )?;
    }
    let path = dir.join("contact_sheet.jpg");
    let params = opencv::core::Vector::<i32>::new();
    if !opencv::imgcodecs::imwrite(&path, &sheet, &params)? {
        anyhow::bail!("could not write {}", path.display());
    }
    Ok(())
}
