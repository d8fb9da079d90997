//! The virtual camera: ground-truth agents (trajectory points in metres) seen through a calibrated
//! camera as a detector would report them — MOTChallenge detections with realistic, seeded faults
//! — together with the matching image-space ground truth, so that the edge tracker can be judged
//! end to end, in metres, against the trajectories that made the detections.
//! The rules (the box of an agent, the faults, the seeding) are `docs/virtual-camera.md`,
//! included below.
#![doc = include_str!("../../../../docs/virtual-camera.md")]

use anyhow::{bail, Context as _, Result};
use nalgebra::{Vector2, Vector3};
use std::collections::BTreeMap;
use std::path::PathBuf;
use vibe_calib::camera::monotonic_radius;
use vibe_calib::Camera;
use vibe_shared::formats::camera::read_camera;
use vibe_shared::formats::mot::{write_mot, MotRow, NONE};
use vibe_shared::formats::trajectory::{read_trajectories, write_trajectories, TrajectoryTable};
use vibe_shared::rng::SplitMix64;
use vibe_shared::{BBox, GroundPoint, ImagePoint, RoadUserClass, TrajectoryPoint};

/// Default [`Faults::jitter`]: 3 % of the box size per edge (a good detector's localisation
/// noise on clear views).
pub const DEFAULT_JITTER: f64 = 0.03;
/// Default [`Faults::occlusion`]: an agent more than 60 % covered by nearer agents is missed.
pub const DEFAULT_OCCLUSION: f64 = 0.6;
/// Default [`Faults::miss_rate`]: 3 % of the visible, unoccluded agents are missed at random.
pub const DEFAULT_MISS_RATE: f64 = 0.03;
/// Default [`Faults::false_positives`]: 0.1 false detections per frame on average.
pub const DEFAULT_FALSE_POSITIVES: f64 = 0.1;
/// Default [`Faults::confusion`]: 2 % of the detections of a confusable class get its neighbour.
pub const DEFAULT_CONFUSION: f64 = 0.02;
/// False positives stand at most this far (metres, on the ground) from the camera's foot point.
pub const FP_MAX_RANGE_M: f64 = 80.0;
/// Most false positives one frame may have (the Poisson draw is capped here).
pub const MAX_FALSE_POSITIVES: usize = 100;
/// Most frames one sequence may span (a day at 1000 Hz), so that a stray frame number cannot make
/// the run loop for hours over empty frames.
pub const MAX_FRAME_SPAN: u32 = 86_400_000;
/// Largest normalised radius searched for the lens model's monotonic range.
const LENS_SEARCH_LIMIT: f64 = 4.0;

/// What goes wrong between the world and the detector's output. Every rate is a probability per
/// agent and frame unless said otherwise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Faults {
    /// Standard deviation of each box edge's displacement, as a fraction of the box width (left
    /// and right edges) or height (top and bottom edges); default [`DEFAULT_JITTER`].
    pub jitter: f64,
    /// An agent whose box is covered by nearer agents' boxes more than this fraction of its area
    /// is missed; 1 turns occlusion misses off; default [`DEFAULT_OCCLUSION`].
    pub occlusion: f64,
    /// Probability of missing an agent that is seen and not occluded; default
    /// [`DEFAULT_MISS_RATE`].
    pub miss_rate: f64,
    /// Mean number of false detections per frame (Poisson); default [`DEFAULT_FALSE_POSITIVES`].
    pub false_positives: f64,
    /// Probability that a detection of a car, truck, bus, pedestrian or bicycle gets the class it
    /// is most often confused with (car ↔ truck, bus → truck, pedestrian ↔ bicycle); default
    /// [`DEFAULT_CONFUSION`].
    pub confusion: f64,
}

impl Faults {
    /// No fault at all: every seen agent is detected with its exact box and class.
    pub const NONE: Self = Self { jitter: 0.0, occlusion: 1.0, miss_rate: 0.0, false_positives: 0.0, confusion: 0.0 };

    /// Checks every setting's range; the error names the setting.
    pub fn validate(&self) -> Result<()> {
        let unit = |name: &str, v: f64| -> Result<()> {
            if !(0.0..=1.0).contains(&v) {
                bail!("{name} = {v}: must be in [0, 1]");
            }
            Ok(())
        };
        unit("jitter", self.jitter)?;
        unit("occlusion", self.occlusion)?;
        unit("miss rate", self.miss_rate)?;
        unit("confusion", self.confusion)?;
        if !(0.0..=MAX_FALSE_POSITIVES as f64).contains(&self.false_positives) {
            bail!("false positives per frame = {}: must be in [0, {MAX_FALSE_POSITIVES}]", self.false_positives);
        }
        Ok(())
    }
}

impl Default for Faults {
    fn default() -> Self {
        Self {
            jitter: DEFAULT_JITTER,
            occlusion: DEFAULT_OCCLUSION,
            miss_rate: DEFAULT_MISS_RATE,
            false_positives: DEFAULT_FALSE_POSITIVES,
            confusion: DEFAULT_CONFUSION,
        }
    }
}

/// The virtual camera's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VcamConfig {
    /// Seed of every fault (default 1).
    pub seed: u64,
    /// The faults (default [`Faults::default`]).
    pub faults: Faults,
    /// Least fraction of an agent's unclipped box that must lie inside the image for it to be
    /// seen at all (default 0.3: a detector does not report a sliver at the border).
    pub min_visible: f64,
    /// Least width and height of a seen box, pixels (default 4).
    pub min_box_px: f64,
}

impl Default for VcamConfig {
    fn default() -> Self {
        Self { seed: 1, faults: Faults::default(), min_visible: 0.3, min_box_px: 4.0 }
    }
}

impl VcamConfig {
    /// Checks every setting's range; the error names the setting.
    pub fn validate(&self) -> Result<()> {
        self.faults.validate()?;
        if !(self.min_visible > 0.0 && self.min_visible <= 1.0) {
            bail!("min visible = {}: must be in (0, 1]", self.min_visible);
        }
        if !(self.min_box_px.is_finite() && self.min_box_px >= 0.0) {
            bail!("min box = {} px: must be a number ≥ 0", self.min_box_px);
        }
        Ok(())
    }
}

/// Why an agent's box has no image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unseen {
    /// A corner is behind the camera.
    Behind,
    /// Too little of the box is inside the image, it is too small, or a corner is outside the
    /// field of view where the lens model folds over.
    OutOfImage,
}

/// An agent the camera sees in one frame: one row of the image-space ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// The agent's track id.
    pub track_id: u32,
    /// Its true class.
    pub class: RoadUserClass,
    /// Its true ground position (footprint centre), metres.
    pub ground: GroundPoint,
    /// Its true image box (the 3-D box's projection, clipped to the image).
    pub bbox: BBox,
    /// The fraction of `bbox` covered by the boxes of nearer agents, in [0, 1].
    pub covered: f64,
    /// Its ground distance from the camera's foot point, metres.
    pub range_m: f64,
    /// What the detector did with it.
    pub fate: Fate,
}

/// What became of a seen agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    /// Detected (possibly with a jittered box and a confused class).
    Detected,
    /// Missed: covered more than the occlusion threshold by nearer agents.
    Occluded,
    /// Missed at random.
    Missed,
}

/// One detection the virtual camera reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VirtualDetection {
    /// The MOTChallenge row: id -1, box, score, class code in column 8.
    pub row: MotRow,
    /// The agent it comes from, `None` for a false positive.
    pub source: Option<u32>,
}

/// One frame through the virtual camera.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameView {
    /// The 1-based MOTChallenge frame.
    pub frame: u32,
    /// Every agent seen, ordered by track id.
    pub truth: Vec<Sighting>,
    /// The detections, ordered left to right.
    pub detections: Vec<VirtualDetection>,
}

/// Counts over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VcamStats {
    /// Frames produced.
    pub frames: usize,
    /// Agent states in the input.
    pub states: usize,
    /// States not seen: behind the camera.
    pub behind: usize,
    /// States not seen: outside the image or the lens model's field of view (or too small).
    pub out_of_image: usize,
    /// States seen (ground-truth rows).
    pub seen: usize,
    /// Seen states missed by occlusion.
    pub occluded: usize,
    /// Seen states missed at random.
    pub missed: usize,
    /// True detections.
    pub detected: usize,
    /// True detections with a confused class.
    pub confused: usize,
    /// False positives.
    pub false_positives: usize,
}

impl VcamStats {
    fn add(&mut self, view: &FrameView, unseen: &[Unseen], states: usize) {
        self.frames += 1;
        self.states += states;
        self.behind += unseen.iter().filter(|u| **u == Unseen::Behind).count();
        self.out_of_image += unseen.iter().filter(|u| **u == Unseen::OutOfImage).count();
        self.seen += view.truth.len();
        self.occluded += view.truth.iter().filter(|s| s.fate == Fate::Occluded).count();
        self.missed += view.truth.iter().filter(|s| s.fate == Fate::Missed).count();
        self.false_positives += view.detections.iter().filter(|d| d.source.is_none()).count();
        for d in view.detections.iter() {
            if let Some(id) = d.source {
                self.detected += 1;
                let truth = view.truth.iter().find(|s| s.track_id == id).map(|s| s.class);
                if truth != d.row.class() {
                    self.confused += 1;
                }
            }
        }
    }
}

/// A whole sequence through the virtual camera.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VcamOutput {
    /// Every frame from 1 (or the first frame of the input) to the last, in order.
    pub frames: Vec<FrameView>,
    /// Counts over the run.
    pub stats: VcamStats,
    /// Added to the input's `frame_id` to make the MOTChallenge frame (1 when the input starts at
    /// frame 0, else 0).
    pub frame_offset: u32,
}

impl VcamOutput {
    /// The detections as MOTChallenge rows (`frame,-1,x,y,w,h,score,class,-1,-1`), by frame.
    pub fn detection_rows(&self) -> Vec<MotRow> {
        self.frames.iter().flat_map(|f| f.detections.iter().map(|d| d.row)).collect()
    }

    /// The rows of `points` (the input of [`run`]) that the camera saw, with their frames
    /// shifted by [`frame_offset`](Self::frame_offset) as in the detections, ordered by track then
    /// frame: the ground truth in metres.
    pub fn seen_points(&self, points: &[TrajectoryPoint]) -> Vec<TrajectoryPoint> {
        let seen: std::collections::HashSet<(u32, u32)> =
            self.frames.iter().flat_map(|f| f.truth.iter().map(move |s| (s.track_id, f.frame))).collect();
        let mut out: Vec<TrajectoryPoint> = points
            .iter()
            .filter_map(|p| {
                let frame = p.frame_id.checked_add(self.frame_offset)?;
                seen.contains(&(p.track_id, frame)).then_some(TrajectoryPoint { frame_id: frame, ..*p })
            })
            .collect();
        out.sort_by_key(|p| (p.track_id, p.frame_id));
        out
    }

    /// The image-space ground truth as MOTChallenge gt rows
    /// (`frame,id,x,y,w,h,1,class,visibility,-1`, visibility = 1 − covered), by frame then id.
    pub fn gt_rows(&self) -> Vec<MotRow> {
        self.frames
            .iter()
            .flat_map(|f| {
                f.truth.iter().map(|s| MotRow {
                    frame: f.frame,
                    id: i64::from(s.track_id),
                    bbox: s.bbox,
                    score: 1.0,
                    extra: [f64::from(s.class.code()), 1.0 - s.covered, NONE],
                })
            })
            .collect()
    }
}

/// The eight corners (world metres) of an agent's 3-D box: its footprint (`length` along
/// `psi_rad`, `width` across, the class footprint where the point's is not positive) from the
/// ground to the class height.
pub fn box_corners(p: &TrajectoryPoint) -> [Vector3<f64>; 8] {
    let (dl, dw) = p.agent_type.footprint_m();
    let length = if p.length > 0.0 && p.length.is_finite() { p.length } else { dl };
    let width = if p.width > 0.0 && p.width.is_finite() { p.width } else { dw };
    let (s, c) = p.psi_rad.sin_cos();
    let (hl, hw) = (0.5 * length, 0.5 * width);
    let height = p.agent_type.height_m();
    let mut out = [Vector3::zeros(); 8];
    let mut k = 0;
    for z in [0.0, height] {
        for (a, b) in [(hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)] {
            out[k] = Vector3::new(p.x + a * c - b * s, p.y + a * s + b * c, z);
            k += 1;
        }
    }
    out
}

/// The image box of an agent's 3-D box, unclipped: the bounding box of its eight projected
/// corners; [`Unseen::Behind`] when a corner is behind the camera, [`Unseen::OutOfImage`] when one
/// lies beyond `max_radius` (normalised, undistorted: outside the field of view where the lens
/// model is monotonic, whose projection would fold back).
pub fn project_box(camera: &Camera, p: &TrajectoryPoint, max_radius: f64) -> Result<BBox, Unseen> {
    let (mut x1, mut y1, mut x2, mut y2) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for corner in box_corners(p) {
        let c = camera.to_camera(&corner);
        if c.z.is_nan() || c.z <= 1e-6 {
            return Err(Unseen::Behind);
        }
        if Vector2::new(c.x / c.z, c.y / c.z).norm() > max_radius {
            return Err(Unseen::OutOfImage);
        }
        let q = camera.project(&corner).map_err(|_| Unseen::Behind)?;
        x1 = x1.min(q.u);
        y1 = y1.min(q.v);
        x2 = x2.max(q.u);
        y2 = y2.max(q.v);
    }
    Ok(BBox::from_corners(x1, y1, x2, y2))
}

/// `b` clipped to the image `[0, width] × [0, height]`; `None` when nothing is left.
pub fn clip(b: &BBox, width: f64, height: f64) -> Option<BBox> {
    let x1 = b.x.max(0.0);
    let y1 = b.y.max(0.0);
    let x2 = (b.x + b.w).min(width);
    let y2 = (b.y + b.h).min(height);
    (x2 > x1 && y2 > y1).then(|| BBox::from_corners(x1, y1, x2, y2))
}

/// The fraction of `target`'s area covered by the union of `covers` (exact, by coordinate
/// compression), in [0, 1]; 0 for a box without area.
pub fn covered_fraction(target: &BBox, covers: &[BBox]) -> f64 {
    let area = target.area();
    if area <= 0.0 {
        return 0.0;
    }
    let (tx2, ty2) = (target.x + target.w, target.y + target.h);
    let parts: Vec<[f64; 4]> = covers
        .iter()
        .filter_map(|c| {
            let x1 = c.x.max(target.x);
            let y1 = c.y.max(target.y);
            let x2 = (c.x + c.w).min(tx2);
            let y2 = (c.y + c.h).min(ty2);
            (x2 > x1 && y2 > y1).then_some([x1, y1, x2, y2])
        })
        .collect();
    if parts.is_empty() {
        return 0.0;
    }
    let mut xs: Vec<f64> = parts.iter().flat_map(|p| [p[0], p[2]]).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let mut union = 0.0;
    let mut spans: Vec<(f64, f64)> = Vec::with_capacity(parts.len());
    for w in xs.windows(2) {
        let (a, b) = (w[0], w[1]);
        spans.clear();
        spans.extend(parts.iter().filter(|p| p[0] <= a && p[2] >= b).map(|p| (p[1], p[3])));
        spans.sort_by(|p, q| p.0.total_cmp(&q.0));
        let mut covered = 0.0;
        let mut current: Option<(f64, f64)> = None;
        for &(lo, hi) in spans.iter() {
            current = match current {
                Some((clo, chi)) if lo <= chi => Some((clo, chi.max(hi))),
                Some((clo, chi)) => {
                    covered += chi - clo;
                    Some((lo, hi))
                }
                None => Some((lo, hi)),
            };
        }
        if let Some((clo, chi)) = current {
            covered += chi - clo;
        }
        union += covered * (b - a);
    }
    (union / area).clamp(0.0, 1.0)
}

/// The class a detector most often mistakes `c` for.
pub fn confused_with(c: RoadUserClass) -> RoadUserClass {
    match c {
        RoadUserClass::Car => RoadUserClass::Truck,
        RoadUserClass::Truck => RoadUserClass::Car,
        RoadUserClass::Bus => RoadUserClass::Truck,
        RoadUserClass::Pedestrian => RoadUserClass::Bicycle,
        RoadUserClass::Bicycle => RoadUserClass::Pedestrian,
    }
}

/// A Poisson draw with mean `lambda` (Knuth's product of uniforms), capped at
/// [`MAX_FALSE_POSITIVES`].
fn poisson(rng: &mut SplitMix64, lambda: f64) -> usize {
    if lambda <= 0.0 {
        return 0;
    }
    let limit = (-lambda).exp();
    let mut k = 0;
    let mut p = rng.uniform();
    while p > limit && k < MAX_FALSE_POSITIVES {
        k += 1;
        p *= rng.uniform();
    }
    k
}

/// Seeds of the fault streams, one per fault.
const STREAMS: [u64; 5] =
    [0x6a09_e667_f3bc_c908, 0xbb67_ae85_84ca_a73b, 0x3c6e_f372_fe94_f82b, 0xa54f_f53a_5f1d_36f1, 0x510e_527f_ade6_82d1];

/// The virtual camera: a camera, its settings and the state of its random streams. Feed it
/// frames in order with [`VirtualCamera::frame`], or a whole sequence with [`run`].
#[derive(Debug, Clone)]
pub struct VirtualCamera {
    camera: Camera,
    config: VcamConfig,
    max_radius: f64,
    foot: Vector2<f64>,
    jitter: SplitMix64,
    miss: SplitMix64,
    confusion: SplitMix64,
    score: SplitMix64,
    false_positives: SplitMix64,
}

impl VirtualCamera {
    /// A virtual camera seeing through `camera` with `config` (checked).
    pub fn new(camera: Camera, config: VcamConfig) -> Result<Self> {
        config.validate()?;
        let stream = |k: usize| SplitMix64::new(config.seed ^ STREAMS[k]);
        let c = camera.centre();
        if !c.iter().all(|v| v.is_finite()) {
            bail!("camera centre is not finite");
        }
        Ok(Self {
            camera,
            config,
            max_radius: monotonic_radius(&camera.distortion, LENS_SEARCH_LIMIT),
            foot: Vector2::new(c.x, c.y),
            jitter: stream(0),
            miss: stream(1),
            confusion: stream(2),
            score: stream(3),
            false_positives: stream(4),
        })
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Where an agent is seen (the clipped true box), or why it is not.
    pub fn sight(&self, p: &TrajectoryPoint) -> Result<BBox, Unseen> {
        let full = project_box(&self.camera, p, self.max_radius)?;
        let (w, h) = (f64::from(self.camera.image.width), f64::from(self.camera.image.height));
        let clipped = clip(&full, w, h).ok_or(Unseen::OutOfImage)?;
        let min = self.config.min_box_px;
        if clipped.area() < self.config.min_visible * full.area() || clipped.w < min || clipped.h < min {
            return Err(Unseen::OutOfImage);
        }
        Ok(clipped)
    }

    /// One frame: the agents present in it (any order; one state per track) → what is seen and
    /// what is detected, and why each agent that is not seen is not (in track-id order).
    pub fn frame(&mut self, frame: u32, agents: &[TrajectoryPoint]) -> (FrameView, Vec<Unseen>) {
        let mut order: Vec<usize> = (0..agents.len()).collect();
        order.sort_by_key(|&i| agents[i].track_id);
        let mut unseen = Vec::new();
        // every agent whose box projects (partly) into the image occludes those behind it
        let mut seen: Vec<(usize, BBox, f64)> = Vec::with_capacity(agents.len());
        let mut occluders: Vec<(f64, u32, BBox)> = Vec::with_capacity(agents.len());
        let (w, h) = (f64::from(self.camera.image.width), f64::from(self.camera.image.height));
        for &i in &order {
            let p = &agents[i];
            let range = (Vector2::new(p.x, p.y) - self.foot).norm();
            if let Some(b) = project_box(&self.camera, p, self.max_radius).ok().and_then(|b| clip(&b, w, h)) {
                occluders.push((range, p.track_id, b));
            }
            match self.sight(p) {
                Ok(b) => seen.push((i, b, range)),
                Err(u) => unseen.push(u),
            }
        }
        let mut view = FrameView { frame, truth: Vec::with_capacity(seen.len()), detections: Vec::new() };
        let f = self.config.faults;
        let mut nearer: Vec<BBox> = Vec::new();
        for &(i, bbox, range) in &seen {
            let p = &agents[i];
            nearer.clear();
            nearer.extend(
                occluders
                    .iter()
                    .filter(|(r, id, _)| (*r, *id) < (range, p.track_id) && *id != p.track_id)
                    .map(|(_, _, b)| *b),
            );
            let covered = covered_fraction(&bbox, &nearer);
            // every agent draws the same numbers whatever its fate
            let n = [self.jitter.normal(), self.jitter.normal(), self.jitter.normal(), self.jitter.normal()];
            let miss = self.miss.uniform();
            let confuse = self.confusion.uniform();
            let score_noise = self.score.uniform();
            let fate = if covered > f.occlusion {
                Fate::Occluded
            } else if miss < f.miss_rate {
                Fate::Missed
            } else {
                Fate::Detected
            };
            let class = p.agent_type;
            view.truth.push(Sighting {
                track_id: p.track_id,
                class,
                ground: GroundPoint::new(p.x, p.y),
                bbox,
                covered,
                range_m: range,
                fate,
            });
            if fate != Fate::Detected {
                continue;
            }
            let full = project_box(&self.camera, p, self.max_radius).unwrap_or(bbox);
            let jittered = if f.jitter > 0.0 {
                let x1 = full.x + f.jitter * full.w * n[0];
                let x2 = full.x + full.w + f.jitter * full.w * n[1];
                let y1 = full.y + f.jitter * full.h * n[2];
                let y2 = full.y + full.h + f.jitter * full.h * n[3];
                let (x1, x2) = (x1.min(x2), x1.max(x2).max(x1.min(x2) + 1.0));
                let (y1, y2) = (y1.min(y2), y1.max(y2).max(y1.min(y2) + 1.0));
                clip(&BBox::from_corners(x1, y1, x2, y2), w, h).unwrap_or(bbox)
            } else {
                bbox
            };
            let class = if confuse < f.confusion { confused_with(class) } else { class };
            let score = (0.92 - 0.3 * covered - 0.1 * score_noise).clamp(0.05, 0.99);
            view.detections.push(VirtualDetection {
                row: MotRow { frame, id: -1, bbox: jittered, score, extra: [f64::from(class.code()), NONE, NONE] },
                source: Some(p.track_id),
            });
        }
        let n_fp = poisson(&mut self.false_positives, f.false_positives);
        for _ in 0..n_fp {
            if let Some(b) = self.false_positive() {
                view.detections.push(b);
            }
        }
        for d in view.detections.iter_mut() {
            d.row.frame = frame; // false positives are made without their frame
        }
        view.detections.sort_by(|a, b| a.row.bbox.x.total_cmp(&b.row.bbox.x));
        (view, unseen)
    }

    /// One false positive: a plausible road user's box where a random pixel meets the ground
    /// (up to eight tries; `None` when every try lands above the horizon or too far).
    fn false_positive(&mut self) -> Option<VirtualDetection> {
        let (w, h) = (f64::from(self.camera.image.width), f64::from(self.camera.image.height));
        let pick = self.false_positives.uniform();
        let class = match pick {
            x if x < 0.4 => RoadUserClass::Pedestrian,
            x if x < 0.8 => RoadUserClass::Car,
            x if x < 0.9 => RoadUserClass::Bicycle,
            _ => RoadUserClass::Truck,
        };
        let heading = self.false_positives.range(-std::f64::consts::PI, std::f64::consts::PI);
        let score = self.false_positives.range(0.3, 0.7);
        for _ in 0..8 {
            let u = self.false_positives.range(0.0, w);
            let px = ImagePoint::new(u, self.false_positives.range(0.3 * h, h));
            let Ok(g) = self.camera.pixel_to_ground(px, 0.0) else { continue };
            if (Vector2::new(g.x, g.y) - self.foot).norm() > FP_MAX_RANGE_M {
                continue;
            }
            let (length, width) = class.footprint_m();
            let p = TrajectoryPoint {
                track_id: 0,
                frame_id: 0,
                timestamp_ms: 0,
                agent_type: class,
                x: g.x,
                y: g.y,
                vx: 0.0,
                vy: 0.0,
                psi_rad: heading,
                length,
                width,
            };
            if let Ok(b) = self.sight(&p) {
                return Some(VirtualDetection {
                    row: MotRow { frame: 1, id: -1, bbox: b, score, extra: [f64::from(class.code()), NONE, NONE] },
                    source: None,
                });
            }
        }
        None
    }
}

/// Runs a whole sequence: `points` (any order, one state per track and frame) through `camera`,
/// every frame from the first to the last (frames without agents still get false positives).
/// Fails on a repeated (track, frame), a span of more than [`MAX_FRAME_SPAN`] frames or a bad
/// setting.
pub fn run(camera: &Camera, points: &[TrajectoryPoint], config: &VcamConfig) -> Result<VcamOutput> {
    let mut vcam = VirtualCamera::new(*camera, *config)?;
    let mut by_frame: BTreeMap<u32, Vec<TrajectoryPoint>> = BTreeMap::new();
    for p in points {
        by_frame.entry(p.frame_id).or_default().push(*p);
    }
    for (frame, agents) in by_frame.iter_mut() {
        agents.sort_by_key(|p| p.track_id);
        if let Some(w) = agents.windows(2).find(|w| w[0].track_id == w[1].track_id) {
            bail!("track {} has two states in frame {frame}", w[0].track_id);
        }
    }
    let (Some(&first), Some(&last)) = (by_frame.keys().next(), by_frame.keys().next_back()) else {
        bail!("no trajectory points");
    };
    if last - first > MAX_FRAME_SPAN {
        bail!("frames {first} to {last}: more than {MAX_FRAME_SPAN} frames in one sequence");
    }
    let frame_offset = u32::from(first == 0);
    let Some(last_out) = last.checked_add(frame_offset) else { bail!("frame {last} is too large") };
    let mut out = VcamOutput { frame_offset, ..VcamOutput::default() };
    let empty = Vec::new();
    for frame in (first + frame_offset)..=last_out {
        let agents = by_frame.get(&(frame - frame_offset)).unwrap_or(&empty);
        let (view, unseen) = vcam.frame(frame, agents);
        out.stats.add(&view, &unseen, agents.len());
        out.frames.push(view);
    }
    Ok(out)
}

/// Arguments of `vibe-train vcam`.
#[derive(clap::Args, Debug, Clone)]
pub struct VcamArgs {
    /// Ground-truth trajectory CSV (INTERACTION columns; e.g. `vibe-train scene builtin`'s
    /// trajectories.csv).
    #[arg(long, value_name = "T.csv")]
    pub traffic: PathBuf,
    /// The camera that films them (camera TOML; e.g. the built-in scene's camera.toml).
    #[arg(long, value_name = "C.toml")]
    pub camera: PathBuf,
    /// Where to write the detections (MOTChallenge: `frame,-1,x,y,w,h,score,class,-1,-1`).
    #[arg(long, value_name = "det.txt")]
    pub out: PathBuf,
    /// Where to write the image-space ground truth (MOTChallenge gt:
    /// `frame,id,x,y,w,h,1,class,visibility,-1`, true track ids).
    #[arg(long, value_name = "gt.txt")]
    pub gt: Option<PathBuf>,
    /// Where to write the ground truth in metres: the input rows of the agents the camera saw
    /// (trajectory CSV, frames as in the detections), for `vibe-train score --ground`.
    #[arg(long, value_name = "seen.csv")]
    pub seen: Option<PathBuf>,
    /// Seed of every fault.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Box jitter: standard deviation of each edge as a fraction of the box size.
    #[arg(long, default_value_t = DEFAULT_JITTER)]
    pub jitter: f64,
    /// Miss an agent covered by nearer agents' boxes more than this fraction (1: never).
    #[arg(long, default_value_t = DEFAULT_OCCLUSION)]
    pub occlusion: f64,
    /// Probability of a random miss per agent and frame.
    #[arg(long, default_value_t = DEFAULT_MISS_RATE)]
    pub miss_rate: f64,
    /// Mean false positives per frame (Poisson).
    #[arg(long, default_value_t = DEFAULT_FALSE_POSITIVES)]
    pub false_positives: f64,
    /// Probability of a class confusion per detection (car↔truck, bus→truck, pedestrian↔bicycle).
    #[arg(long, default_value_t = DEFAULT_CONFUSION)]
    pub confusion: f64,
    /// Turn every fault off (exact boxes of every seen agent; overrides the fault flags).
    #[arg(long)]
    pub no_faults: bool,
}

impl VcamArgs {
    /// The configuration these arguments describe.
    pub fn config(&self) -> VcamConfig {
        let faults = if self.no_faults {
            Faults::NONE
        } else {
            Faults {
                jitter: self.jitter,
                occlusion: self.occlusion,
                miss_rate: self.miss_rate,
                false_positives: self.false_positives,
                confusion: self.confusion,
            }
        };
        VcamConfig { seed: self.seed, faults, ..VcamConfig::default() }
    }
}

/// Reads the inputs, runs the virtual camera and writes the detections (and the ground truth).
pub fn run_files(args: &VcamArgs) -> Result<VcamOutput> {
    let config = args.config();
    config.validate().context("virtual camera settings")?;
    let table = read_trajectories(&args.traffic)?;
    let points: Vec<TrajectoryPoint> = table.points().copied().collect();
    let camera = Camera::from_file(&read_camera(&args.camera)?);
    let out = run(&camera, &points, &config).with_context(|| args.traffic.display().to_string())?;
    let rows = out.detection_rows();
    if rows.is_empty() {
        bail!("{}: the camera detects nothing in this traffic (nothing written)", args.out.display());
    }
    write_mot(&args.out, &rows)?;
    if let Some(gt) = &args.gt {
        write_mot(gt, &out.gt_rows())?;
    }
    if let Some(path) = &args.seen {
        write_trajectories(path, &TrajectoryTable::from_points(out.seen_points(&points)))?;
    }
    Ok(out)
}

/// `vibe-train vcam`: run, write, print what was written and the fault counts.
pub fn run_cli(args: &VcamArgs) -> Result<()> {
    let started = std::time::Instant::now();
    let out = run_files(args)?;
    vibe_shared::outln!("wrote {}", args.out.display())?;
    for p in args.gt.iter().chain(&args.seen) {
        vibe_shared::outln!("wrote {}", p.display())?;
    }
    vibe_shared::out!("{}", summary(&out.stats))?;
    vibe_shared::outln!("({:.2} s)", started.elapsed().as_secs_f64())?;
    Ok(())
}

/// The counts of a run as a few lines of text.
pub fn summary(s: &VcamStats) -> String {
    let pct = |a: usize, b: usize| if b == 0 { 0.0 } else { 100.0 * a as f64 / b as f64 };
    format!(
        "{} frames, {} agent states: {} seen, {} behind the camera, {} outside the image\n\
         seen: {} detected ({:.1} %), {} occluded ({:.1} %), {} missed at random ({:.1} %)\n\
         detections: {} true ({} with a confused class), {} false positives\n",
        s.frames,
        s.states,
        s.seen,
        s.behind,
        s.out_of_image,
        s.detected,
        pct(s.detected, s.seen),
        s.occluded,
        pct(s.occluded, s.seen),
        s.missed,
        pct(s.missed, s.seen),
        s.detected + s.false_positives,
        s.confused,
        s.false_positives,
    )
}

#[cfg(test)]
mod tests;
