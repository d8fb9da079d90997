//! The pseudo-LiDAR: beams over 2π around an agent, with the distance to the nearest scene edge
//! of each static layer and to the nearest other agent (and that agent's velocity along the beam).
//!
//! Beam `j` points at `heading + 2π j / beams` (beam 0 straight ahead, counter-clockwise). Every
//! channel holds, per beam:
//!
//! | channel | meaning | value |
//! |---|---|---|
//! | 0 `road_edge` | nearest edge of the drivable surface (road boundary or obstacle) | distance / range, 1 = nothing in range |
//! | 1 `crosswalk` | nearest crosswalk edge | distance / range, 1 = nothing in range |
//! | 2 `agent` | nearest other agent's box | distance / range, 1 = nothing in range |
//! | 3 `agent_closing_speed` | that agent's velocity relative to ours, along the beam (m/s, negative = closing in); 0 when no agent | m/s |
//!
//! The scan is exact: it is the same ray–segment intersection as a brute-force cast (tests check
//! it to 1e-9 m against [`EdgeGrid::cast_brute_force`]), made fast by visiting each nearby edge once
//! and only testing the beams that the edge's angular extent covers. The edges near each cell of a
//! grid are listed once when the scene is indexed, so a scan never looks at far edges.

use super::grid::{EdgeGrid, EdgeKind};
use std::f64::consts::TAU;
use vibe_shared::formats::scene::Scene;
use vibe_shared::GroundPoint;

/// Number of channels per beam.
pub const CHANNELS: usize = 4;
/// The channels' names, in order (the observation sidecar lists them).
pub const CHANNEL_NAMES: [&str; CHANNELS] = ["road_edge", "crosswalk", "agent", "agent_closing_speed"];

/// The beam pattern.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LidarConfig {
    /// Beams over 2π (64 in the paper).
    pub beams: usize,
    /// Range in metres; distances are divided by it.
    pub range: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self { beams: 64, range: 30.0 }
    }
}

/// An agent as the LiDAR sees it: its box corners (counter-clockwise) and velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentShape {
    /// Centre, metres.
    pub centre: GroundPoint,
    /// Radius of the circle that holds the box.
    pub radius: f64,
    /// Corners.
    pub corners: [GroundPoint; 4],
    /// Velocity, m/s.
    pub vx: f64,
    /// Velocity, m/s.
    pub vy: f64,
}

#[derive(Debug, Clone, Copy)]
struct Segment {
    a: GroundPoint,
    b: GroundPoint,
    channel: u8,
}

/// The scene indexed for scans: static segments and, per cell, the ones within range of it.
#[derive(Debug, Clone)]
pub struct Lidar {
    cfg: LidarConfig,
    segments: Vec<Segment>,
    near: Vec<Vec<u32>>,
    origin: GroundPoint,
    cell: f64,
    cols: usize,
    rows: usize,
    /// Beam directions in the agent's frame (cos, sin).
    beam_dirs: Vec<(f64, f64)>,
    /// `first_beam[b]`: the first beam whose pseudo-angle is at least `b / BINS_PER_UNIT`.
    first_beam: Vec<u16>,
}

/// Pseudo-angle bins per quadrant (the beam lookup's resolution).
const BINS_PER_UNIT: f64 = 1024.0;

/// A monotonic stand-in for the angle of `(x, y)` in [0, 2π): in [0, 4), no trigonometry.
#[inline]
fn pseudo_angle(x: f64, y: f64) -> f64 {
    let sum = x.abs() + y.abs();
    if sum == 0.0 {
        return 0.0;
    }
    let r = y / sum;
    if x >= 0.0 {
        if y >= 0.0 {
            r
        } else {
            4.0 + r
        }
    } else {
        2.0 - r
    }
}

/// Working memory for one scan (allocated once per scanning thread or agent).
#[derive(Debug, Clone)]
pub struct ScanBuffer {
    dist: Vec<f64>,
    closing: Vec<f64>,
}

impl ScanBuffer {
    /// Buffers for `cfg`'s beam count.
    pub fn new(cfg: &LidarConfig) -> Self {
        Self { dist: vec![0.0; CHANNELS * cfg.beams], closing: vec![0.0; cfg.beams] }
    }
}

/// The point of segment `a b` nearest to `p`.
pub(crate) fn nearest_on_segment(p: GroundPoint, a: GroundPoint, b: GroundPoint) -> GroundPoint {
    let (ex, ey) = (b.x - a.x, b.y - a.y);
    let len2 = ex * ex + ey * ey;
    let t = if len2 > 0.0 { (((p.x - a.x) * ex + (p.y - a.y) * ey) / len2).clamp(0.0, 1.0) } else { 0.0 };
    GroundPoint::new(a.x + t * ex, a.y + t * ey)
}

/// Distance from `p` to segment `a b`.
fn point_segment_distance(p: GroundPoint, a: GroundPoint, b: GroundPoint) -> f64 {
    nearest_on_segment(p, a, b).distance(p)
}

impl Lidar {
    /// Index `scene` (road and obstacle edges feed channel 0, crosswalk edges channel 1) for
    /// scans with `cfg`. `None` for a scene without finite bounds or a config without beams or
    /// with a non-positive range.
    pub fn new(scene: &Scene, cfg: LidarConfig) -> Option<Self> {
        if cfg.beams == 0 || !(cfg.range.is_finite() && cfg.range > 0.0) {
            return None;
        }
        let grid = EdgeGrid::new(scene, 1.0)?;
        let mut segments: Vec<Segment> = Vec::with_capacity(grid.edges().len());
        let mut seen = std::collections::HashSet::with_capacity(grid.edges().len());
        for e in grid.edges() {
            let channel = if e.kind == EdgeKind::Crosswalk { 1 } else { 0 };
            // an edge shared by two layers of one channel (an island that is both a hole in the
            // road and an obstacle) is scanned once
            let (a, b) = ((e.a.x.to_bits(), e.a.y.to_bits()), (e.b.x.to_bits(), e.b.y.to_bits()));
            if seen.insert((channel, a.min(b), a.max(b))) {
                segments.push(Segment { a: e.a, b: e.b, channel });
            }
        }
        let b = scene.bounds()?;
        // cells cover the bounds grown by the range: beyond that no edge is within range
        let span = (b.width().max(b.height()) + 2.0 * cfg.range).max(1.0);
        let cell = (span / 256.0).max(2.0);
        let origin = GroundPoint::new(b.min.x - cfg.range, b.min.y - cfg.range);
        let cols = ((b.width() + 2.0 * cfg.range) / cell).ceil() as usize + 1;
        let rows = ((b.height() + 2.0 * cfg.range) / cell).ceil() as usize + 1;
        let reach = cfg.range + cell * std::f64::consts::FRAC_1_SQRT_2 + 1e-9;
        let mut near = Vec::with_capacity(cols * rows);
        for r in 0..rows {
            for c in 0..cols {
                let centre = GroundPoint::new(origin.x + (c as f64 + 0.5) * cell, origin.y + (r as f64 + 0.5) * cell);
                near.push(
                    segments
                        .iter()
                        .enumerate()
                        .filter(|(_, s)| point_segment_distance(centre, s.a, s.b) <= reach)
                        .map(|(i, _)| i as u32)
                        .collect(),
                );
            }
        }
        let beam_dirs: Vec<(f64, f64)> = (0..cfg.beams)
            .map(|j| {
                let a = TAU * j as f64 / cfg.beams as f64;
                (a.cos(), a.sin())
            })
            .collect();
        let beam_pa: Vec<f64> = beam_dirs.iter().map(|&(c, s)| pseudo_angle(c, s)).collect();
        let bins = (4.0 * BINS_PER_UNIT) as usize + 2;
        let first_beam = (0..bins)
            .map(|b| {
                let at = b as f64 / BINS_PER_UNIT;
                beam_pa.iter().position(|&p| p >= at).unwrap_or(cfg.beams) as u16
            })
            .collect();
        Some(Self { cfg, segments, near, origin, cell, cols, rows, beam_dirs, first_beam })
    }

    /// The beam pattern.
    pub fn config(&self) -> &LidarConfig {
        &self.cfg
    }

    /// Values per scan (`CHANNELS × beams`).
    pub fn scan_len(&self) -> usize {
        CHANNELS * self.cfg.beams
    }

    fn near(&self, p: GroundPoint) -> &[u32] {
        let c = ((p.x - self.origin.x) / self.cell).floor();
        let r = ((p.y - self.origin.y) / self.cell).floor();
        if !(c >= 0.0 && r >= 0.0 && (c as usize) < self.cols && (r as usize) < self.rows) {
            return &[];
        }
        &self.near[r as usize * self.cols + c as usize]
    }

    /// Sweeps segment `a b` (in the agent's frame) over the beams it can cover, keeping the
    /// nearest hit per beam in `dist`; returns nothing, calls `hit(beam)` for each beam it
    /// improved.
    #[inline]
    fn sweep(&self, a: (f64, f64), b: (f64, f64), dist: &mut [f64], mut hit: impl FnMut(usize)) {
        let beams = self.cfg.beams;
        let cross = a.0 * b.1 - a.1 * b.0;
        // the arc from the start corner counter-clockwise to the end corner (less than π)
        let (from, to) = if cross >= 0.0 { (a, b) } else { (b, a) };
        let (pa0, pa1) = (pseudo_angle(from.0, from.1), pseudo_angle(to.0, to.1));
        // beams whose pseudo-angle is in [pa0, pa1], found through the bin table with a beam of
        // slack either side (the exact test below decides)
        let lo = self.first_beam[(pa0 * BINS_PER_UNIT) as usize] as isize - 1;
        let hi_bin = ((pa1 * BINS_PER_UNIT) as usize + 1).min(self.first_beam.len() - 1);
        let mut hi = self.first_beam[hi_bin] as isize;
        if pa1 < pa0 {
            hi += beams as isize;
        }
        let (j0, j1) = (lo, hi);
        let (ex, ey) = (b.0 - a.0, b.1 - a.1);
        for j in j0..=j1 {
            let k = j.rem_euclid(beams as isize) as usize;
            let (dx, dy) = self.beam_dirs[k];
            let denom = dx * ey - dy * ex;
            if denom.abs() < 1e-15 {
                continue;
            }
            let t = (a.0 * ey - a.1 * ex) / denom;
            let u = (a.0 * dy - a.1 * dx) / denom;
            if t >= 0.0 && (0.0..=1.0).contains(&u) && t < dist[k] {
                dist[k] = t;
                hit(k);
            }
        }
    }

    /// Scan from `pose` (centre and heading) against the scene and `agents` (skipping index
    /// `me`), writing `CHANNELS × beams` values, channel-major, into `out`. `vx, vy` is the
    /// scanning agent's own velocity (for the closing-speed channel).
    #[allow(clippy::too_many_arguments)]
    pub fn scan(
        &self,
        centre: GroundPoint,
        heading: f64,
        vx: f64,
        vy: f64,
        agents: &[AgentShape],
        me: Option<usize>,
        buf: &mut ScanBuffer,
        out: &mut [f32],
    ) {
        let beams = self.cfg.beams;
        let range = self.cfg.range;
        debug_assert_eq!(out.len(), CHANNELS * beams);
        buf.dist.iter_mut().for_each(|d| *d = f64::INFINITY);
        buf.closing.iter_mut().for_each(|v| *v = 0.0);
        let (s, c) = heading.sin_cos();
        let local = |p: GroundPoint| {
            let (dx, dy) = (p.x - centre.x, p.y - centre.y);
            (c * dx + s * dy, -s * dx + c * dy)
        };
        let (road, rest) = buf.dist.split_at_mut(beams);
        let (walk, rest) = rest.split_at_mut(beams);
        let (agent, _) = rest.split_at_mut(beams);
        for &i in self.near(centre) {
            let seg = self.segments[i as usize];
            let target = if seg.channel == 0 { &mut *road } else { &mut *walk };
            self.sweep(local(seg.a), local(seg.b), target, |_| {});
        }
        for (idx, other) in agents.iter().enumerate() {
            let (ox, oy) = (other.centre.x - centre.x, other.centre.y - centre.y);
            let reach = range + other.radius;
            if Some(idx) == me || ox * ox + oy * oy > reach * reach {
                continue;
            }
            // relative velocity in our frame
            let (rvx, rvy) = (other.vx - vx, other.vy - vy);
            let rel = (c * rvx + s * rvy, -s * rvx + c * rvy);
            let closing = &mut buf.closing;
            let dirs = &self.beam_dirs;
            let cs = other.corners.map(local);
            // a ray from outside a convex box meets an edge facing it first: skip the edges that
            // face away (corners are counter-clockwise), unless we are inside the box
            let facing = |k: usize| {
                let (a, b) = (cs[k], cs[(k + 1) % 4]);
                a.1 * (b.0 - a.0) - a.0 * (b.1 - a.1) > 0.0
            };
            let inside = !(0..4).any(facing);
            for k in 0..4 {
                if inside || facing(k) {
                    self.sweep(cs[k], cs[(k + 1) % 4], agent, |beam| {
                        closing[beam] = rel.0 * dirs[beam].0 + rel.1 * dirs[beam].1
                    });
                }
            }
        }
        for ch in 0..3 {
            for j in 0..beams {
                let d = buf.dist[ch * beams + j];
                out[ch * beams + j] = if d < range { (d / range) as f32 } else { 1.0 };
            }
        }
        for j in 0..beams {
            out[3 * beams + j] = if buf.dist[2 * beams + j] < range { buf.closing[j] as f32 } else { 0.0 };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collision::OrientedBox;
    use vibe_shared::rng::SplitMix64;

    /// The trainer's built-in roundabout, as `vibe-train scene builtin` writes it (the trainer's
    /// tests check that this copy equals the scene it builds).
    fn roundabout() -> Scene {
        let text = include_str!("../tests/fixtures/roundabout.geojson");
        vibe_shared::formats::scene::parse_scene(text, std::path::Path::new("roundabout.geojson")).expect("fixture")
    }

    fn shape(b: &OrientedBox, vx: f64, vy: f64) -> AgentShape {
        AgentShape { centre: b.centre, radius: b.radius(), corners: b.corners(), vx, vy }
    }

    #[test]
    fn static_channels_match_brute_force_casts() {
        let scene = roundabout();
        let cfg = LidarConfig::default();
        let lidar = Lidar::new(&scene, cfg).unwrap();
        let grid = EdgeGrid::new(&scene, 1.0).unwrap();
        let mut rng = SplitMix64::new(7);
        let mut buf = ScanBuffer::new(&cfg);
        let mut out = vec![0.0f32; lidar.scan_len()];
        let mut hits = 0;
        for _ in 0..300 {
            let p = GroundPoint::new(rng.range(-70.0, 70.0), rng.range(-70.0, 70.0));
            let heading = rng.range(-4.0, 4.0);
            lidar.scan(p, heading, 0.0, 0.0, &[], None, &mut buf, &mut out);
            for j in 0..cfg.beams {
                let angle = heading + TAU * j as f64 / cfg.beams as f64;
                let road = [EdgeKind::Road, EdgeKind::Obstacle]
                    .iter()
                    .filter_map(|&k| grid.cast_brute_force(p, angle, cfg.range, k))
                    .fold(f64::INFINITY, f64::min);
                let walk = grid.cast_brute_force(p, angle, cfg.range, EdgeKind::Crosswalk).unwrap_or(f64::INFINITY);
                for (ch, want) in [(0, road), (1, walk)] {
                    let got = buf.dist[ch * cfg.beams + j];
                    if want.is_finite() && want < cfg.range {
                        hits += 1;
                        assert!((got - want).abs() < 1e-9, "beam {j} ch {ch} at {p:?}: {got} vs {want}");
                        assert!((out[ch * cfg.beams + j] as f64 - want / cfg.range).abs() < 1e-6);
                    } else {
                        assert!(got >= cfg.range, "beam {j} ch {ch} at {p:?}: phantom hit {got}");
                        assert_eq!(out[ch * cfg.beams + j], 1.0);
                    }
                }
            }
        }
        assert!(hits > 5000, "too few hits to mean anything: {hits}");
    }

    /// Ray against a box by brute force over its four edges.
    fn ray_box(o: GroundPoint, angle: f64, b: &OrientedBox) -> f64 {
        let d = (angle.cos(), angle.sin());
        let cs = b.corners();
        let mut best = f64::INFINITY;
        for k in 0..4 {
            let (a, e) = (cs[k], cs[(k + 1) % 4]);
            let ev = (e.x - a.x, e.y - a.y);
            let denom = d.0 * ev.1 - d.1 * ev.0;
            if denom.abs() < 1e-15 {
                continue;
            }
            let w = (a.x - o.x, a.y - o.y);
            let t = (w.0 * ev.1 - w.1 * ev.0) / denom;
            let u = (w.0 * d.1 - w.1 * d.0) / denom;
            if t >= 0.0 && (0.0..=1.0).contains(&u) {
                best = best.min(t);
            }
        }
        best
    }

    #[test]
    fn agent_channels_match_brute_force_and_skip_self() {
        let scene = roundabout();
        let cfg = LidarConfig::default();
        let lidar = Lidar::new(&scene, cfg).unwrap();
        let mut rng = SplitMix64::new(11);
        let mut buf = ScanBuffer::new(&cfg);
        let mut out = vec![0.0f32; lidar.scan_len()];
        let mut hits = 0;
        for _ in 0..200 {
            let boxes: Vec<(OrientedBox, f64, f64)> = (0..12)
                .map(|_| {
                    let b = OrientedBox {
                        centre: GroundPoint::new(rng.range(-30.0, 30.0), rng.range(-30.0, 30.0)),
                        heading: rng.range(-3.2, 3.2),
                        length: rng.range(0.5, 12.0),
                        width: rng.range(0.5, 2.6),
                    };
                    (b, rng.range(-10.0, 10.0), rng.range(-10.0, 10.0))
                })
                .collect();
            let shapes: Vec<AgentShape> = boxes.iter().map(|(b, vx, vy)| shape(b, *vx, *vy)).collect();
            let me = 0;
            let (ego, evx, evy) = boxes[me];
            lidar.scan(ego.centre, ego.heading, evx, evy, &shapes, Some(me), &mut buf, &mut out);
            for j in 0..cfg.beams {
                let angle = ego.heading + TAU * j as f64 / cfg.beams as f64;
                let (mut want, mut who) = (f64::INFINITY, None);
                for (i, (b, _, _)) in boxes.iter().enumerate().skip(1) {
                    let t = ray_box(ego.centre, angle, b);
                    if t < want {
                        (want, who) = (t, Some(i));
                    }
                }
                let got = buf.dist[2 * cfg.beams + j];
                if want < cfg.range {
                    hits += 1;
                    assert!((got - want).abs() < 1e-9, "beam {j}: {got} vs {want}");
                    let (_, vx, vy) = boxes[who.unwrap()];
                    let closing = (vx - evx) * angle.cos() + (vy - evy) * angle.sin();
                    assert!((out[3 * cfg.beams + j] as f64 - closing).abs() < 1e-4, "beam {j} closing speed");
                } else {
                    assert_eq!(out[2 * cfg.beams + j], 1.0);
                    assert_eq!(out[3 * cfg.beams + j], 0.0);
                }
            }
        }
        assert!(hits > 2000, "too few hits: {hits}");
    }
}
