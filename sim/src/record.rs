//! Recorded trajectories indexed for playback: every track as a contiguous run of states, and
//! for every frame the tracks present in it.
//!
//! A [`Recording`] is built once from trajectory points (any INTERACTION-format source) and then
//! shared, read-only, by every simulated environment. Building it checks what the simulator
//! relies on and reports the first inconsistency with the track id and frame:
//! - the frame interval is the same everywhere (taken from the timestamps);
//! - a track has at most one row per frame and no missing frames between its first and last;
//! - values are finite and boxes have a positive size;
//! - no track jumps (moves faster than [`RecordingLimits::max_speed`] between two frames).
//!
//! The per-track part is one function, [`track_refusal`]: `prepare` drops exactly the tracks it
//! refuses, so every file `prepare` writes builds. Where a vehicle is, is a fact of the data and
//! never a refusal: with a scene, the vehicles that start off-road (beyond the tolerance) are
//! counted in [`Recording::starts_off_road`] and simulated from there.
//!
//! **Velocities and headings come from the positions**, whatever the source's vx, vy and psi_rad
//! columns hold ([`states_from_positions`]): a driven agent's velocity in the simulator is its
//! displacement over the last step and its heading that displacement's direction, so a replayed
//! state (what the learner is shown) must mean the same. A tracker's columns do not: its Kalman
//! velocity starts every track at 0 m/s and lags behind (0.9 m/s one frame after a car entered
//! at 3.5 m/s, 1 m/s below the displacements mid-track, on the demo's data), so every driven car
//! entered the simulator "standing", with headings 19–32° off its direction of motion.

use super::grid::EdgeGrid;
use std::collections::BTreeMap;
use vibe_shared::motion::{centred_velocities, held_headings};
use vibe_shared::{GroundPoint, RoadUserClass, TrajectoryPoint};

/// The kinematic state of one agent at one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Centre, metres.
    pub x: f64,
    /// Centre, metres.
    pub y: f64,
    /// Velocity, m/s.
    pub vx: f64,
    /// Velocity, m/s.
    pub vy: f64,
    /// Heading, radians from +x.
    pub psi: f64,
}

impl State {
    /// The state of a trajectory point.
    pub fn of(p: &TrajectoryPoint) -> Self {
        Self { x: p.x, y: p.y, vx: p.vx, vy: p.vy, psi: p.psi_rad }
    }

    /// The centre as a ground point.
    pub fn position(&self) -> GroundPoint {
        GroundPoint::new(self.x, self.y)
    }

    /// Speed, m/s.
    pub fn speed(&self) -> f64 {
        self.vx.hypot(self.vy)
    }
}

/// One recorded track: who it is and its states over a contiguous range of frames.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackRecord {
    /// The track id of the file.
    pub id: u32,
    /// Its class.
    pub class: RoadUserClass,
    /// Box length, metres (the first row's; boxes do not change size in the simulator).
    pub length: f64,
    /// Box width, metres.
    pub width: f64,
    /// The frame (file numbering) of `states[0]`.
    pub first_frame: u32,
    /// One state per frame from `first_frame` on.
    pub states: Vec<State>,
}

impl TrackRecord {
    /// The last frame the track is present in.
    pub fn last_frame(&self) -> u32 {
        self.first_frame + self.states.len() as u32 - 1
    }

    /// Its state at `frame`, if the track is present then.
    pub fn at(&self, frame: u32) -> Option<&State> {
        frame.checked_sub(self.first_frame).and_then(|i| self.states.get(i as usize))
    }

    /// Its pace from `frame` on, m/s: the length of its recorded path from `frame` to its last
    /// state over the time between them, the path sampled once a second (so that a tracker's
    /// frame-to-frame jitter does not lengthen it) and at its last state. Under one second of
    /// recording left, the speed at `frame`; 0 when `frame` is not in the track.
    pub fn pace(&self, frame: u32, dt: f64) -> f64 {
        let Some(i) = frame.checked_sub(self.first_frame).map(|i| i as usize).filter(|&i| i < self.states.len()) else {
            return 0.0;
        };
        let rest = &self.states[i..];
        let every = ((1.0 / dt).round() as usize).max(1);
        if rest.len() <= every {
            return rest[0].speed();
        }
        let last = rest.len() - 1;
        let mut length = 0.0;
        let mut prev = rest[0].position();
        for j in (every..last).step_by(every).chain(std::iter::once(last)) {
            let p = rest[j].position();
            length += p.distance(prev);
            prev = p;
        }
        length / (last as f64 * dt)
    }
}

/// Plausibility limits checked while building a recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordingLimits {
    /// Largest speed implied by two consecutive positions, m/s (a jump beyond it is an error).
    pub max_speed: f64,
}

impl Default for RecordingLimits {
    fn default() -> Self {
        // 60 m/s (216 km/h) is beyond any urban road user; a tracker's identity swap is not
        Self { max_speed: 60.0 }
    }
}

/// Why a recording could not be built: names the track and frame where it can.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecordingError {
    /// No rows.
    #[error("the recording has no rows")]
    Empty,
    /// Timestamps that do not give one positive frame interval.
    #[error("track {track} frame {frame}: {what}")]
    Timing {
        /// Track id.
        track: u32,
        /// Frame.
        frame: u32,
        /// What is wrong.
        what: String,
    },
    /// A track with a hole, a duplicate row, a non-finite value or a jump.
    #[error("track {track} frame {frame}: {what}")]
    Track {
        /// Track id.
        track: u32,
        /// Frame.
        frame: u32,
        /// What is wrong.
        what: String,
    },
}

/// Recorded trajectories indexed by frame, the simulator's playback source.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Seconds between frames.
    pub dt: f64,
    /// The first frame with any track.
    pub first_frame: u32,
    /// The timestamp of `first_frame`, milliseconds.
    pub first_timestamp_ms: i64,
    /// Every track, sorted by id.
    pub tracks: Vec<TrackRecord>,
    /// For each frame from `first_frame`, the indices into `tracks` present in it (ascending).
    active: Vec<Vec<u32>>,
    /// Ids of the vehicles whose first state is off-road (checked only with a scene).
    pub starts_off_road: Vec<u32>,
}

impl Recording {
    /// Index trajectory points (in any order) with the default limits and no scene check.
    pub fn new(points: &[TrajectoryPoint]) -> Result<Self, RecordingError> {
        Self::with_checks(points, RecordingLimits::default(), None)
    }

    /// Index trajectory points, checking the limits and, with a scene grid and an off-road
    /// tolerance (metres), counting the vehicles that start off-road.
    pub fn with_checks(
        points: &[TrajectoryPoint],
        limits: RecordingLimits,
        scene: Option<(&EdgeGrid, f64)>,
    ) -> Result<Self, RecordingError> {
        if points.is_empty() {
            return Err(RecordingError::Empty);
        }
        let mut by_track: BTreeMap<u32, Vec<&TrajectoryPoint>> = BTreeMap::new();
        for p in points {
            by_track.entry(p.track_id).or_default().push(p);
        }
        for rows in by_track.values_mut() {
            rows.sort_by_key(|p| p.frame_id);
        }
        let dt = frame_interval(&by_track)?;
        let first = points.iter().min_by_key(|p| p.frame_id).expect("non-empty");
        let (first_frame, first_timestamp_ms) = (first.frame_id, first.timestamp_ms);
        let mut tracks = Vec::with_capacity(by_track.len());
        let mut starts_off_road = Vec::new();
        for (&id, rows) in &by_track {
            if let Some((frame, what)) = refusal(rows, dt, &limits) {
                return Err(RecordingError::Track { track: id, frame, what });
            }
            let head = rows[0];
            if let (Some((grid, tolerance)), true) = (scene, head.agent_type.is_vehicle()) {
                if grid.off_road(GroundPoint::new(head.x, head.y), tolerance) {
                    starts_off_road.push(id);
                }
            }
            let states = states_from_positions(rows, dt);
            tracks.push(TrackRecord {
                id,
                class: head.agent_type,
                length: head.length,
                width: head.width,
                first_frame: head.frame_id,
                states,
            });
        }
        let last_frame = tracks.iter().map(TrackRecord::last_frame).max().expect("non-empty");
        let mut active = vec![Vec::new(); (last_frame - first_frame + 1) as usize];
        for (i, t) in tracks.iter().enumerate() {
            for f in t.first_frame..=t.last_frame() {
                active[(f - first_frame) as usize].push(i as u32);
            }
        }
        Ok(Self { dt, first_frame, first_timestamp_ms, tracks, active, starts_off_road })
    }

    /// The last frame with any track.
    pub fn last_frame(&self) -> u32 {
        self.first_frame + self.active.len() as u32 - 1
    }

    /// Number of frames from the first to the last.
    pub fn frames(&self) -> usize {
        self.active.len()
    }

    /// Indices into [`tracks`](Self::tracks) of the tracks present at `frame` (empty outside the
    /// recording).
    pub fn active(&self, frame: u32) -> &[u32] {
        frame.checked_sub(self.first_frame).and_then(|i| self.active.get(i as usize)).map_or(&[], Vec::as_slice)
    }

    /// The index of the track with this id.
    pub fn track_index(&self, id: u32) -> Option<usize> {
        self.tracks.binary_search_by_key(&id, |t| t.id).ok()
    }

    /// The timestamp of `frame`, milliseconds.
    pub fn timestamp_ms(&self, frame: u32) -> i64 {
        self.first_timestamp_ms + ((frame as f64 - self.first_frame as f64) * self.dt * 1000.0).round() as i64
    }

    /// The trajectory point of track index `track` at `frame` with the given state.
    pub fn point(&self, track: usize, frame: u32, s: &State) -> TrajectoryPoint {
        let t = &self.tracks[track];
        TrajectoryPoint {
            track_id: t.id,
            frame_id: frame,
            timestamp_ms: self.timestamp_ms(frame),
            agent_type: t.class,
            x: s.x,
            y: s.y,
            vx: s.vx,
            vy: s.vy,
            psi_rad: s.psi,
            length: t.length,
            width: t.width,
        }
    }
}

/// Half-width of the centred difference that gives a recorded state's velocity, seconds.
pub const VELOCITY_HALF_WINDOW_S: f64 = 0.2;

/// The states of one track (rows sorted by frame, contiguous, `dt` seconds apart): positions as
/// recorded; velocity the centred difference of the positions over ±[`VELOCITY_HALF_WINDOW_S`]
/// (at least one frame; the window shrinks at the ends, one-sided at the first and last row);
/// heading the velocity's direction, held while slower than
/// [`vibe_shared::motion::MIN_HEADING_SPEED`] ([`held_headings`], from the first moving heading;
/// the recorded heading for a track that never moves). A single row keeps its recorded state.
pub fn states_from_positions(rows: &[&TrajectoryPoint], dt: f64) -> Vec<State> {
    let xy: Vec<(f64, f64)> = rows.iter().map(|p| (p.x, p.y)).collect();
    let half = (VELOCITY_HALF_WINDOW_S / dt).round() as usize;
    let v = centred_velocities(&xy, half, |a, b| (b - a) as f64 * dt);
    let Some(first) = rows.first().filter(|_| !v.is_empty()) else {
        return rows.iter().map(|p| State::of(p)).collect();
    };
    let headings = held_headings(&v, first.psi_rad);
    rows.iter().zip(v).zip(headings).map(|((p, (vx, vy)), psi)| State { x: p.x, y: p.y, vx, vy, psi }).collect()
}

/// Why the simulator cannot play back one track (its rows sorted by frame, `dt` seconds
/// between frames): the frame and what is wrong, at its first problem. `None`: it plays back.
/// Checked: a positive box, finite values, one row per frame, no missing frame, no jump faster
/// than `limits.max_speed`.
pub fn track_refusal(rows: &[TrajectoryPoint], dt: f64, limits: &RecordingLimits) -> Option<(u32, String)> {
    let refs: Vec<&TrajectoryPoint> = rows.iter().collect();
    refusal(&refs, dt, limits)
}

fn refusal(rows: &[&TrajectoryPoint], dt: f64, limits: &RecordingLimits) -> Option<(u32, String)> {
    let head = rows.first()?;
    if !(head.length.is_finite() && head.width.is_finite() && head.length > 0.0 && head.width > 0.0) {
        return Some((head.frame_id, format!("box {} × {} m is not a positive size", head.length, head.width)));
    }
    for (i, p) in rows.iter().enumerate() {
        let values = [p.x, p.y, p.vx, p.vy, p.psi_rad];
        if let Some(k) = values.iter().position(|v| !v.is_finite()) {
            let name = ["x", "y", "vx", "vy", "psi_rad"][k];
            return Some((p.frame_id, format!("{name} is not finite")));
        }
        if i == 0 {
            continue;
        }
        let prev = rows[i - 1];
        if p.frame_id == prev.frame_id {
            return Some((p.frame_id, "two rows for one frame".into()));
        }
        if p.frame_id != prev.frame_id + 1 {
            return Some((
                prev.frame_id + 1,
                format!("missing frames {}..{} (tracks must be contiguous)", prev.frame_id + 1, p.frame_id - 1),
            ));
        }
        let speed = (p.x - prev.x).hypot(p.y - prev.y) / dt;
        if speed > limits.max_speed {
            return Some((
                p.frame_id,
                format!("jumps {:.2} m in one frame ({speed:.1} m/s > {} m/s)", speed * dt, limits.max_speed),
            ));
        }
    }
    None
}

/// The frame interval in seconds: the median over tracks of timestamp step per frame step,
/// checked to agree within 1 ms per frame everywhere.
fn frame_interval(by_track: &BTreeMap<u32, Vec<&TrajectoryPoint>>) -> Result<f64, RecordingError> {
    let mut steps = Vec::new();
    for rows in by_track.values() {
        for w in rows.windows(2) {
            let df = w[1].frame_id as i64 - w[0].frame_id as i64;
            if df > 0 {
                steps.push(((w[1].timestamp_ms - w[0].timestamp_ms) as f64 / df as f64, w[1]));
            }
        }
    }
    if steps.is_empty() {
        // every track a single row: nothing to learn a rate from
        let p = by_track.values().next().and_then(|r| r.first()).expect("non-empty");
        return Err(RecordingError::Timing {
            track: p.track_id,
            frame: p.frame_id,
            what: "no track has two frames, so the frame interval is unknown".into(),
        });
    }
    // the rate over each whole track (millisecond timestamps round every step; a long span
    // does not), the median over tracks
    let mut sorted: Vec<f64> = by_track
        .values()
        .filter_map(|rows| {
            let (a, b) = (rows.first()?, rows.last()?);
            (b.frame_id > a.frame_id)
                .then(|| (b.timestamp_ms - a.timestamp_ms) as f64 / (b.frame_id - a.frame_id) as f64)
        })
        .collect();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    if median <= 0.0 {
        let p = steps[0].1;
        return Err(RecordingError::Timing {
            track: p.track_id,
            frame: p.frame_id,
            what: format!("timestamps do not increase with frames ({median} ms per frame)"),
        });
    }
    if let Some((ms, p)) = steps.iter().find(|(ms, _)| (ms - median).abs() > 1.0) {
        return Err(RecordingError::Timing {
            track: p.track_id,
            frame: p.frame_id,
            what: format!("{ms:.1} ms per frame here, {median:.1} ms elsewhere (one frame rate is needed)"),
        });
    }
    Ok(median / 1000.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(id: u32, frame: u32, x: f64) -> TrajectoryPoint {
        TrajectoryPoint {
            track_id: id,
            frame_id: frame,
            timestamp_ms: frame as i64 * 100,
            agent_type: RoadUserClass::Car,
            x,
            y: 0.0,
            vx: 1.0,
            vy: 0.0,
            psi_rad: 0.0,
            length: 4.0,
            width: 1.8,
        }
    }

    #[test]
    fn indexes_tracks_and_frames() {
        let pts = vec![pt(2, 5, 0.0), pt(1, 3, 0.0), pt(1, 4, 0.1), pt(2, 6, 0.1), pt(1, 5, 0.2)];
        let r = Recording::new(&pts).unwrap();
        assert!((r.dt - 0.1).abs() < 1e-12);
        assert_eq!((r.first_frame, r.last_frame()), (3, 6));
        assert_eq!(r.active(3), &[0]);
        assert_eq!(r.active(5), &[0, 1]);
        assert_eq!(r.active(6), &[1]);
        assert!(r.active(7).is_empty() && r.active(0).is_empty());
        assert_eq!(r.tracks[0].at(4).unwrap().x, 0.1);
        assert_eq!(r.timestamp_ms(6), 600);
    }

    #[test]
    fn reports_holes_jumps_and_duplicates_with_track_and_frame() {
        let hole = Recording::new(&[pt(7, 1, 0.0), pt(7, 2, 0.1), pt(7, 5, 0.2)]).unwrap_err();
        assert_eq!(hole.to_string(), "track 7 frame 3: missing frames 3..4 (tracks must be contiguous)");
        let jump = Recording::new(&[pt(7, 1, 0.0), pt(7, 2, 0.1), pt(7, 3, 30.0)]).unwrap_err();
        assert!(jump.to_string().starts_with("track 7 frame 3: jumps 29.90 m"), "{jump}");
        let dup = Recording::new(&[pt(7, 1, 0.0), pt(7, 1, 0.1), pt(7, 2, 0.2)]).unwrap_err();
        assert_eq!(dup.to_string(), "track 7 frame 1: two rows for one frame");
        let mut nan = pt(7, 2, 0.1);
        nan.vy = f64::NAN;
        let nan = Recording::new(&[pt(7, 1, 0.0), nan]).unwrap_err();
        assert_eq!(nan.to_string(), "track 7 frame 2: vy is not finite");
        let mut odd = pt(8, 3, 0.0);
        odd.timestamp_ms = 250;
        let rate = Recording::new(&[pt(7, 1, 0.0), pt(7, 2, 0.1), pt(8, 2, 5.0), odd]).unwrap_err();
        assert!(rate.to_string().starts_with("track 8 frame 3: 50.0 ms per frame here"), "{rate}");
    }

    #[test]
    fn velocities_and_headings_come_from_the_positions() {
        // a tracker's columns: every row "standing" and heading east, while the car drives north
        // at 2 m/s (0.2 m per 0.1 s frame)
        let rows: Vec<TrajectoryPoint> =
            (0..12).map(|f| TrajectoryPoint { vx: 0.0, y: 0.2 * f as f64, x: 3.0, ..pt(4, f, 3.0) }).collect();
        let r = Recording::new(&rows).unwrap();
        let states = &r.tracks[0].states;
        for s in states {
            assert!((s.vy - 2.0).abs() < 1e-9 && s.vx.abs() < 1e-9, "{s:?}");
            assert!((s.psi - std::f64::consts::FRAC_PI_2).abs() < 1e-9, "{s:?}");
            assert_eq!(s.x, 3.0);
        }
        // a standing track keeps its recorded heading; a single row keeps its recorded state
        let still: Vec<TrajectoryPoint> = (0..5).map(|f| TrajectoryPoint { psi_rad: 1.0, ..pt(5, f, 1.0) }).collect();
        let r = Recording::new(&still).unwrap();
        assert!(r.tracks[0].states.iter().all(|s| s.psi == 1.0 && s.speed() == 0.0));
        let r = Recording::new(&[pt(6, 0, 1.0), pt(9, 0, 2.0), pt(9, 1, 2.1)]).unwrap();
        assert_eq!(r.tracks[0].states[0].vx, 1.0);
        // accelerating from rest: the first rows are standing (heading held at the first moving
        // one), later ones move; the window is ±0.2 s = 2 frames at 10 Hz
        let acc: Vec<TrajectoryPoint> =
            (0..20).map(|f| pt(7, f, if f < 5 { 0.0 } else { 0.05 * ((f - 5) * (f - 5)) as f64 })).collect();
        let r = Recording::new(&acc).unwrap();
        let v: Vec<f64> = r.tracks[0].states.iter().map(State::speed).collect();
        assert_eq!(v[0], 0.0);
        assert!((v[10] - (0.05 * (49.0 - 9.0)) / 0.4).abs() < 1e-9, "{v:?}");
        assert!(r.tracks[0].states.iter().all(|s| s.psi == 0.0));
    }
}
