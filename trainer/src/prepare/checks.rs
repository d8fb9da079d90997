//! The checks that drop a trajectory: kinematic limits per class, frame gaps, jumps, collisions
//! between agents, leaving the road.

use super::Track;
use crate::sim::collision::OrientedBox;
use crate::sim::grid::EdgeGrid;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use vibe_shared::{GroundPoint, RoadUserClass, TrajectoryPoint};

/// What a road user of one class can physically do; beyond it a trajectory is an artefact of
/// detection or tracking.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClassLimits {
    /// Highest speed, m/s.
    pub max_speed: f64,
    /// Largest magnitude of the acceleration vector (longitudinal and lateral together), m/s².
    pub max_accel: f64,
    /// Largest magnitude of the jerk vector, m/s³.
    pub max_jerk: f64,
}

impl ClassLimits {
    /// The defaults. Cars: 50 m/s (180 km/h), 10 m/s² (about 1 g: tyres on dry asphalt give
    /// no more, braking or cornering), 50 m/s³. Buses and trucks: 35 m/s, 6 m/s², 40 m/s³.
    /// Two-wheelers (bicycles and motorcycles): 40 m/s, 10 m/s², 50 m/s³. Pedestrians: 10 m/s
    /// (a sprinter's top speed; the INTERACTION dataset's `pedestrian/bicycle` class, read as
    /// pedestrians, holds cyclists too, who ride at up to about 10 m/s in town), 6 m/s², 50 m/s³. The jerk limits are far above comfort (about 2 m/s³) and above
    /// hard emergency braking onset (about 20–30 m/s³): they catch artefacts, not drivers.
    pub const fn default_for(class: RoadUserClass) -> Self {
        match class {
            RoadUserClass::Car => Self { max_speed: 50.0, max_accel: 10.0, max_jerk: 50.0 },
            RoadUserClass::Bus | RoadUserClass::Truck => Self { max_speed: 35.0, max_accel: 6.0, max_jerk: 40.0 },
            RoadUserClass::Bicycle => Self { max_speed: 40.0, max_accel: 10.0, max_jerk: 50.0 },
            RoadUserClass::Pedestrian => Self { max_speed: 10.0, max_accel: 6.0, max_jerk: 50.0 },
        }
    }
}

/// Why a trajectory was dropped, with the first frame where it showed.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum Reason {
    /// Fewer than two rows: nothing to learn from or to check.
    TooShort {
        /// Rows of the track.
        rows: usize,
    },
    /// Timestamps that do not increase with the frame id.
    BadTimestamp {
        /// The frame whose timestamp is not after the previous one's.
        frame: u32,
    },
    /// Frames missing for longer than allowed.
    FrameGap {
        /// The frame after the gap.
        frame: u32,
        /// Length of the gap, seconds.
        seconds: f64,
    },
    /// A step between consecutive rows longer than the class can move in that time.
    Jump {
        /// The frame after the step.
        frame: u32,
        /// Length of the step, metres.
        metres: f64,
    },
    /// Faster than the class can go.
    Speed {
        /// Where.
        frame: u32,
        /// Speed, m/s.
        value: f64,
    },
    /// Harder acceleration than the class can do.
    Acceleration {
        /// Where.
        frame: u32,
        /// Magnitude, m/s².
        value: f64,
    },
    /// Larger jerk than the class can do.
    Jerk {
        /// Where.
        frame: u32,
        /// Magnitude, m/s³.
        value: f64,
    },
    /// The box overlaps another agent's box.
    Collision {
        /// First frame of the overlap.
        frame: u32,
        /// The other track.
        other: u32,
    },
    /// The centre is off-road (beyond the drivable surface by more than the tolerance) for too long.
    OffRoad {
        /// First frame off the road.
        frame: u32,
        /// How long it stays off, seconds.
        seconds: f64,
    },
    /// A piece cut off at a split boundary that has fewer than two rows.
    ShortAfterCut {
        /// Its frame.
        frame: u32,
    },
    /// Rows above `--max-sigma` cut the track, and this piece (or the whole track) was left with
    /// fewer than two rows under the limit ([`super::uncertainty`]).
    Uncertain {
        /// The frame of the track's largest σ.
        frame: u32,
        /// That σ, metres.
        sigma_m: f64,
    },
    /// The simulator cannot play the track back as written ([`crate::sim::record::track_refusal`]:
    /// missing frames, a duplicate frame, a jump, a non-finite value or an empty box).
    Unplayable {
        /// Where.
        frame: u32,
        /// What the simulator refuses.
        what: String,
    },
}

impl Reason {
    /// The reason's name, as in the reports (`jump`, `collision`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            Reason::TooShort { .. } => "too_short",
            Reason::BadTimestamp { .. } => "bad_timestamp",
            Reason::FrameGap { .. } => "frame_gap",
            Reason::Jump { .. } => "jump",
            Reason::Speed { .. } => "speed",
            Reason::Acceleration { .. } => "acceleration",
            Reason::Jerk { .. } => "jerk",
            Reason::Collision { .. } => "collision",
            Reason::OffRoad { .. } => "off_road",
            Reason::ShortAfterCut { .. } => "short_after_cut",
            Reason::Uncertain { .. } => "uncertain",
            Reason::Unplayable { .. } => "unplayable",
        }
    }

    /// The frame where it showed (`None` for a too-short track).
    pub fn frame(&self) -> Option<u32> {
        match *self {
            Reason::TooShort { .. } => None,
            Reason::BadTimestamp { frame }
            | Reason::FrameGap { frame, .. }
            | Reason::Jump { frame, .. }
            | Reason::Speed { frame, .. }
            | Reason::Acceleration { frame, .. }
            | Reason::Jerk { frame, .. }
            | Reason::Collision { frame, .. }
            | Reason::OffRoad { frame, .. }
            | Reason::ShortAfterCut { frame }
            | Reason::Uncertain { frame, .. } => Some(frame),
            Reason::Unplayable { frame, .. } => Some(frame),
        }
    }

    /// One line for a person: `jump of 12.3 m at frame 40`.
    pub fn describe(&self) -> String {
        match self {
            Reason::TooShort { rows } => format!("{rows} row(s), fewer than 2"),
            Reason::BadTimestamp { frame } => format!("timestamp not after the previous row's at frame {frame}"),
            Reason::FrameGap { frame, seconds } => format!("gap of {seconds:.2} s before frame {frame}"),
            Reason::Jump { frame, metres } => format!("jump of {metres:.2} m at frame {frame}"),
            Reason::Speed { frame, value } => format!("speed {value:.1} m/s at frame {frame}"),
            Reason::Acceleration { frame, value } => format!("acceleration {value:.1} m/s² at frame {frame}"),
            Reason::Jerk { frame, value } => format!("jerk {value:.1} m/s³ at frame {frame}"),
            Reason::Collision { frame, other } => format!("overlaps track {other} at frame {frame}"),
            Reason::OffRoad { frame, seconds } => format!("off the road for {seconds:.2} s from frame {frame}"),
            Reason::ShortAfterCut { frame } => format!("a single row left at frame {frame} after the split cut"),
            Reason::Uncertain { frame, sigma_m } => {
                format!("fewer than 2 rows under --max-sigma (σ up to {sigma_m:.2} m at frame {frame})")
            }
            Reason::Unplayable { frame, what } => format!("the simulator refuses frame {frame}: {what}"),
        }
    }
}

/// Settings of the per-track kinematic checks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KinematicChecks {
    /// Limits per class.
    pub limits: BTreeMap<RoadUserClass, ClassLimits>,
    /// Longest allowed gap between consecutive rows of a track, seconds.
    pub max_gap_s: f64,
    /// A step between consecutive rows is a jump when it is longer than the class's top speed
    /// times the time between them plus this much, metres.
    pub jump_slack_m: f64,
    /// Half-width of the window over which speed, acceleration and jerk are differenced, seconds
    /// (so that position noise of a few centimetres does not read as a huge jerk).
    pub window_s: f64,
}

impl Default for KinematicChecks {
    fn default() -> Self {
        Self {
            limits: RoadUserClass::ALL.iter().map(|&c| (c, ClassLimits::default_for(c))).collect(),
            max_gap_s: 0.5,
            jump_slack_m: 1.0,
            window_s: 0.2,
        }
    }
}

fn time_s(p: &TrajectoryPoint) -> f64 {
    p.timestamp_ms as f64 / 1000.0
}

/// Centred differences of `values` (vectors at times `t`) over ±`k` rows (fewer at the ends).
fn differences(t: &[f64], values: &[(f64, f64)], k: usize) -> Vec<(f64, f64)> {
    let n = values.len();
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(k), i.saturating_add(k).min(n - 1));
            let dt = t[b] - t[a];
            if b == a || dt <= 0.0 {
                (0.0, 0.0)
            } else {
                ((values[b].0 - values[a].0) / dt, (values[b].1 - values[a].1) / dt)
            }
        })
        .collect()
}

/// The half-window (seconds) over which position noise of `sigma_m` metres (per axis, as the
/// edge's `pos_sigma_m`) reads as at most half of `max_accel` at three standard deviations: the
/// acceleration differenced over ±w from positions with independent noise σ has a per-axis
/// standard deviation of √6·σ / (2w)². (A tracker's filtered positions are correlated, so
/// this errs towards the wider window.)
pub fn noise_window_s(sigma_m: f64, max_accel: f64) -> f64 {
    if !(sigma_m.is_finite() && sigma_m > 0.0 && max_accel > 0.0) {
        return 0.0;
    }
    (3.0 * 6f64.sqrt() * sigma_m / (2.0 * max_accel)).sqrt()
}

/// The first kinematic problem of one track (rows sorted by frame), if any. With `sigma_m` (the
/// track's typical position 1-σ, from the edge's uncertainty column), speed, acceleration and
/// jerk are differenced over at least [`noise_window_s`] so that the tracker's position noise
/// far from the camera does not read as a car braking at 10 m/s²; the limits stay the same.
pub fn kinematic_problem(
    rows: &[TrajectoryPoint],
    fps: f64,
    checks: &KinematicChecks,
    sigma_m: Option<f64>,
) -> Option<Reason> {
    if rows.len() < 2 {
        return Some(Reason::TooShort { rows: rows.len() });
    }
    let class = rows[0].agent_type;
    let lim = checks.limits.get(&class).copied().unwrap_or(ClassLimits::default_for(class));
    for w in rows.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let dt = time_s(b) - time_s(a);
        if dt <= 0.0 {
            return Some(Reason::BadTimestamp { frame: b.frame_id });
        }
        if dt > checks.max_gap_s + 0.5 / fps {
            return Some(Reason::FrameGap { frame: b.frame_id, seconds: dt });
        }
        let step = (b.x - a.x).hypot(b.y - a.y);
        if step > lim.max_speed * dt + checks.jump_slack_m {
            return Some(Reason::Jump { frame: b.frame_id, metres: step });
        }
    }
    let window_s = checks.window_s.max(sigma_m.map_or(0.0, |s| noise_window_s(s, lim.max_accel)));
    let d = Derivatives::of(rows, fps, window_s);
    for (i, p) in rows.iter().enumerate() {
        let (s, a, j) = d.at(i);
        if s.is_some_and(|s| s > lim.max_speed) {
            return Some(Reason::Speed { frame: p.frame_id, value: s.unwrap_or_default() });
        }
        if a.is_some_and(|a| a > lim.max_accel) {
            return Some(Reason::Acceleration { frame: p.frame_id, value: a.unwrap_or_default() });
        }
        if j.is_some_and(|j| j > lim.max_jerk) {
            return Some(Reason::Jerk { frame: p.frame_id, value: j.unwrap_or_default() });
        }
    }
    None
}

/// Speed, acceleration and jerk of one track, differenced over ±`window_s`.
struct Derivatives {
    k: usize,
    vel: Vec<(f64, f64)>,
    acc: Vec<(f64, f64)>,
    jerk: Vec<(f64, f64)>,
}

impl Derivatives {
    fn of(rows: &[TrajectoryPoint], fps: f64, window_s: f64) -> Self {
        let k = ((window_s * fps).round() as usize).max(1);
        let t: Vec<f64> = rows.iter().map(time_s).collect();
        let pos: Vec<(f64, f64)> = rows.iter().map(|p| (p.x, p.y)).collect();
        let vel = differences(&t, &pos, k);
        let acc = differences(&t, &vel, k);
        let jerk = differences(&t, &acc, k);
        Self { k, vel, acc, jerk }
    }

    /// Speed, acceleration and jerk magnitudes at row `i`, each where its full window fits
    /// (the ends are one-sided and would read a window short).
    fn at(&self, i: usize) -> (Option<f64>, Option<f64>, Option<f64>) {
        let n = self.vel.len();
        let inner = |depth: usize| {
            let reach = depth.saturating_mul(self.k);
            i >= reach && i.saturating_add(reach) < n
        };
        let norm = |v: (f64, f64)| v.0.hypot(v.1);
        (inner(1).then(|| norm(self.vel[i])), inner(2).then(|| norm(self.acc[i])), inner(3).then(|| norm(self.jerk[i])))
    }
}

/// The largest speed, acceleration and jerk (as the checks measure them) of each class over
/// `tracks`: how close the data come to the limits.
pub fn extremes(tracks: &[Track], fps: f64, window_s: f64) -> BTreeMap<RoadUserClass, [f64; 3]> {
    let mut out: BTreeMap<RoadUserClass, [f64; 3]> = BTreeMap::new();
    for t in tracks {
        let Some(first) = t.rows.first() else { continue };
        let d = Derivatives::of(&t.rows, fps, window_s);
        let m = out.entry(first.agent_type).or_insert([0.0; 3]);
        for i in 0..t.rows.len() {
            let (s, a, j) = d.at(i);
            m[0] = m[0].max(s.unwrap_or(0.0));
            m[1] = m[1].max(a.unwrap_or(0.0));
            m[2] = m[2].max(j.unwrap_or(0.0));
        }
    }
    out
}

/// Which agents the collision check compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionScope {
    /// No collision check.
    Off,
    /// Cars, buses and trucks against each other.
    Vehicles,
    /// Every agent against every other (pedestrians in groups will touch: use with care).
    All,
}

/// Collisions among `tracks` (of one recording): for each track in an overlap, its first frame
/// and the other track. Boxes are shrunk by `shrink_m` on every side first (annotation slack).
pub fn collisions(tracks: &[Track], scope: CollisionScope, shrink_m: f64) -> BTreeMap<u32, Reason> {
    let mut out = BTreeMap::new();
    if scope == CollisionScope::Off {
        return out;
    }
    let mut by_frame: BTreeMap<u32, Vec<&TrajectoryPoint>> = BTreeMap::new();
    for t in tracks {
        for p in &t.rows {
            if scope == CollisionScope::All || p.agent_type.is_vehicle() {
                by_frame.entry(p.frame_id).or_default().push(p);
            }
        }
    }
    let margin = -shrink_m.max(0.0);
    for (frame, pts) in by_frame {
        let boxes: Vec<OrientedBox> = pts.iter().map(|p| OrientedBox::of(p)).collect();
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                if boxes[i].overlaps(&boxes[j], margin) {
                    let (a, b) = (pts[i].track_id, pts[j].track_id);
                    out.entry(a).or_insert(Reason::Collision { frame, other: b });
                    out.entry(b).or_insert(Reason::Collision { frame, other: a });
                }
            }
        }
    }
    out
}

/// The first stretch of a vehicle's track (rows sorted by frame) whose centre stays off-road (the
/// simulator's rule, [`EdgeGrid::off_road`]: beyond the drivable surface by more than
/// `tolerance_m`) for longer than `max_off_s`. Pedestrians and two-wheelers are not checked
/// (they use pavements).
pub fn off_road(rows: &[TrajectoryPoint], road: &EdgeGrid, tolerance_m: f64, max_off_s: f64) -> Option<Reason> {
    if !rows.first().is_some_and(|p| p.agent_type.is_vehicle()) {
        return None;
    }
    let mut start: Option<&TrajectoryPoint> = None;
    for p in rows {
        if !road.off_road(GroundPoint::new(p.x, p.y), tolerance_m) {
            start = None;
            continue;
        }
        let s = *start.get_or_insert(p);
        let seconds = time_s(p) - time_s(s);
        if seconds > max_off_s {
            return Some(Reason::OffRoad { frame: s.frame_id, seconds });
        }
    }
    None
}

/// Track ids of a set of reasons, for quick membership tests.
pub fn ids(dropped: &BTreeMap<u32, Reason>) -> BTreeSet<u32> {
    dropped.keys().copied().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(track: u32, frame: u32, x: f64, y: f64) -> TrajectoryPoint {
        TrajectoryPoint {
            track_id: track,
            frame_id: frame,
            timestamp_ms: i64::from(frame) * 100,
            agent_type: RoadUserClass::Car,
            x,
            y,
            vx: 0.0,
            vy: 0.0,
            psi_rad: 0.0,
            length: 4.5,
            width: 1.8,
        }
    }

    fn straight(track: u32, v: f64, n: u32) -> Vec<TrajectoryPoint> {
        (0..n).map(|f| row(track, f, v * 0.1 * f as f64, 0.0)).collect()
    }

    #[test]
    fn steady_driving_passes_and_each_fault_is_named() {
        let c = KinematicChecks::default();
        assert_eq!(kinematic_problem(&straight(1, 10.0, 50), 10.0, &c, None), None);
        let mut jump = straight(1, 10.0, 50);
        for p in &mut jump[20..] {
            p.x += 8.0;
        }
        assert_eq!(kinematic_problem(&jump, 10.0, &c, None).map(|r| (r.name(), r.frame())), Some(("jump", Some(20))));
        let mut gap = straight(1, 10.0, 50);
        gap.drain(10..20);
        assert_eq!(
            kinematic_problem(&gap, 10.0, &c, None).map(|r| (r.name(), r.frame())),
            Some(("frame_gap", Some(20)))
        );
        assert_eq!(kinematic_problem(&straight(1, 55.0, 50), 10.0, &c, None).map(|r| r.name()), Some("speed"));
        // 20 m/s² braking, a stop no car can make
        let hard: Vec<_> = (0..40u32)
            .map(|f| {
                let t = 0.1 * f as f64;
                let x = if t < 1.0 { 20.0 * t } else { 20.0 + 20.0 * (t - 1.0) - 10.0 * (t - 1.0).powi(2) };
                row(1, f, x.min(30.0), 0.0)
            })
            .collect();
        assert_eq!(kinematic_problem(&hard, 10.0, &c, None).map(|r| r.name()), Some("acceleration"));
        assert_eq!(kinematic_problem(&straight(1, 1.0, 1), 10.0, &c, None), Some(Reason::TooShort { rows: 1 }));
        let mut back = straight(1, 1.0, 5);
        back[3].timestamp_ms = back[2].timestamp_ms;
        assert_eq!(kinematic_problem(&back, 10.0, &c, None), Some(Reason::BadTimestamp { frame: 3 }));
    }

    #[test]
    fn noise_of_a_few_centimetres_is_not_jerk() {
        let mut rng = vibe_shared::rng::SplitMix64::new(3);
        let rows: Vec<_> = (0..200u32)
            .map(|f| row(1, f, 1.0 * f as f64 + 0.05 * rng.normal(), 0.05 * rng.normal()))
            .map(|mut p| {
                p.timestamp_ms = i64::from(p.frame_id) * 1000 / 15;
                p
            })
            .collect();
        assert_eq!(kinematic_problem(&rows, 15.0, &KinematicChecks::default(), None), None);
    }

    #[test]
    fn a_far_track_with_its_sigma_is_judged_over_a_window_its_noise_allows() {
        // a car at 8 m/s seen far from the camera: filtered position noise of 0.3 m (smoothed
        // over 3 rows, as a tracker's filter smooths), the edge's σ 0.6 m
        let mut rng = vibe_shared::rng::SplitMix64::new(11);
        let noise: Vec<(f64, f64)> = (0..200).map(|_| (0.5 * rng.normal(), 0.5 * rng.normal())).collect();
        let rows: Vec<_> = (0..198u32)
            .map(|f| {
                let i = f as usize;
                let n = |k: fn(&(f64, f64)) -> f64| (k(&noise[i]) + k(&noise[i + 1]) + k(&noise[i + 2])) / 3.0;
                let mut p = row(1, f, 8.0 / 15.0 * f as f64 + n(|v| v.0), n(|v| v.1));
                p.timestamp_ms = i64::from(f) * 1000 / 15;
                p
            })
            .collect();
        let c = KinematicChecks::default();
        let without = kinematic_problem(&rows, 15.0, &c, None).map(|r| r.name());
        assert!(matches!(without, Some("acceleration" | "jerk")), "noise reads as hard braking: {without:?}");
        assert_eq!(kinematic_problem(&rows, 15.0, &c, Some(0.6)), None);
        // the wider window still sees a real stop no car can make, and a jump
        let hard: Vec<_> = (0..60u32)
            .map(|f| {
                let t = f as f64 / 15.0;
                let x = if t < 1.0 { 20.0 * t } else { 20.0 + 20.0 * (t - 1.0) - 10.0 * (t - 1.0).powi(2) };
                let mut p = row(1, f, x.min(30.0), 0.0);
                p.timestamp_ms = i64::from(f) * 1000 / 15;
                p
            })
            .collect();
        assert_eq!(kinematic_problem(&hard, 15.0, &c, Some(0.6)).map(|r| r.name()), Some("acceleration"));
        let mut jump = rows.clone();
        for p in &mut jump[100..] {
            p.x += 12.0;
        }
        assert_eq!(kinematic_problem(&jump, 15.0, &c, Some(0.6)).map(|r| r.name()), Some("jump"));
        assert!((noise_window_s(0.6, 10.0) - 0.47).abs() < 0.01 && noise_window_s(0.0, 10.0) == 0.0);
    }

    #[test]
    fn collisions_name_both_tracks() {
        let tracks = vec![
            Track { key: 1, rows: straight(1, 10.0, 20) },
            Track { key: 2, rows: (0..20).map(|f| row(2, f, 0.1 * f as f64 + 10.0, 0.0)).collect() },
            Track { key: 3, rows: (0..20).map(|f| row(3, f, 1.0 * f as f64, 10.0)).collect() },
        ];
        // track 1 at 10 m/s catches track 2 (1 m/s, 10 m ahead): boxes touch at frame 7
        let got = collisions(&tracks, CollisionScope::Vehicles, 0.0);
        assert_eq!(ids(&got), BTreeSet::from([1, 2]));
        assert_eq!(got[&1], Reason::Collision { frame: 7, other: 2 });
        assert!(collisions(&tracks, CollisionScope::Off, 0.0).is_empty());
    }
}
