//! What stands in the agent's path (observation layout version 4): the nearest road user whose
//! box is on the agent's route ahead now, and for each of [`HORIZONS_S`] the nearest point of the
//! route that another road user's box will cover by then at its present velocity (a pedestrian
//! stepping onto the crosswalk, a car circulating towards the entry: the gap a driver accepts or
//! not).
//!
//! The path is the agent's route to its goal, sampled at [`SAMPLES`] points from its progress out
//! to the LiDAR's range (every metre for the default 30 m; the same route as the waypoints of
//! [`super::obs`]); a box is
//! *on* the path at a sample when it comes within the agent's half width plus [`MARGIN_M`] of it.
//! The pseudo-LiDAR sees the same road users, but through 64 beams 5.6° apart a pedestrian
//! beyond 6 m falls between them, and which beam holds the car ahead changes as the road bends;
//! these few numbers say it directly, in the terms a car-following model uses (gap and closing
//! speed).

use super::collision::OrientedBox;
use vibe_shared::GroundPoint;

/// The fields, in order, with their meaning (the sidecar lists them).
pub const FIELDS: [(&str, &str); 6] = [
    (
        "path_gap",
        "metres along the route from the agent's front to the first road user whose box is on the route now, / range_m; 1 = none within range",
    ),
    (
        "path_relative_speed",
        "that road user's velocity minus the agent's, along the route's direction where it stands, m/s (negative = closing in); 0 = none",
    ),
    ("path_vulnerable", "1 when that road user is a pedestrian or a cyclist, else 0"),
    (
        "path_gap_1s",
        "metres along the route from the agent's front to the first point that any other road user's box will cover in 1 s at its present velocity, / range_m; 1 = none",
    ),
    ("path_gap_2s", "the same in 2 s"),
    ("path_gap_3s", "the same in 3 s"),
];

/// Values of the block.
pub const LEN: usize = FIELDS.len();
/// Samples of the path, from the agent's progress (0 m) out to the LiDAR's range.
pub const SAMPLES: usize = 31;
/// A box is on the path when it comes within the agent's half width plus this, metres.
pub const MARGIN_M: f64 = 0.5;
/// The look-ahead times of the `path_gap_Ns` fields, seconds.
pub const HORIZONS_S: [f64; 3] = [1.0, 2.0, 3.0];
/// Below this speed the agent's arrival time at a point of its route is taken at this speed, m/s.
pub const PRIORITY_MIN_SPEED: f64 = 0.1;
/// With priority: the times at which another vehicle's moved box is tested against the route,
/// to find when it first comes onto it (every 0.25 s out to the last horizon).
pub const PRIORITY_STEP_S: f64 = 0.25;
/// With priority: the agent goes first only when it reaches the point where another vehicle
/// first comes onto its route at least this much sooner than that vehicle does, seconds.
pub const PRIORITY_MARGIN_S: f64 = 0.5;

/// Another road user as the path test sees it.
#[derive(Debug, Clone, Copy)]
pub struct Other {
    /// Its footprint now.
    pub footprint: OrientedBox,
    /// Its velocity, m/s.
    pub vx: f64,
    /// Its velocity, m/s.
    pub vy: f64,
    /// A pedestrian or cyclist.
    pub vulnerable: bool,
}

/// The agent whose path is tested.
#[derive(Debug, Clone, Copy)]
pub struct Me {
    /// Half its length (the front is this far ahead of its centre), metres.
    pub half_length: f64,
    /// Half its width, metres.
    pub half_width: f64,
    /// Its velocity, m/s.
    pub vx: f64,
    /// Its velocity, m/s.
    pub vy: f64,
}

/// A box prepared for the path test (its frame computed once).
struct Probe {
    centre: GroundPoint,
    sn: f64,
    cs: f64,
    half_length: f64,
    half_width: f64,
    /// Distance from the centre within which a sample can be on the box's corridor, and its
    /// square.
    near: f64,
    near2: f64,
}

impl Probe {
    fn new(b: &OrientedBox, reach: f64) -> Self {
        let (sn, cs) = b.heading.sin_cos();
        let near = b.radius() + reach;
        Self {
            centre: b.centre,
            sn,
            cs,
            half_length: 0.5 * b.length,
            half_width: 0.5 * b.width,
            near,
            near2: near * near,
        }
    }

    /// The same box moved by (`dx`, `dy`).
    fn moved(&self, dx: f64, dy: f64) -> Self {
        Self { centre: GroundPoint::new(self.centre.x + dx, self.centre.y + dy), ..*self }
    }

    /// The point of the box nearest to `p` (`p` itself inside), if `p` is near enough to matter.
    fn closest(&self, p: GroundPoint) -> Option<GroundPoint> {
        let (dx, dy) = (p.x - self.centre.x, p.y - self.centre.y);
        if dx * dx + dy * dy > self.near2 {
            return None;
        }
        let (sn, cs) = (self.sn, self.cs);
        let u = (cs * dx + sn * dy).clamp(-self.half_length, self.half_length);
        let v = (-sn * dx + cs * dy).clamp(-self.half_width, self.half_width);
        Some(GroundPoint::new(self.centre.x + cs * u - sn * v, self.centre.y + sn * u + cs * v))
    }
}

/// The path's bounding box.
struct Bounds {
    min: GroundPoint,
    max: GroundPoint,
}

impl Bounds {
    fn of(path: &[GroundPoint]) -> Self {
        let mut b = Self {
            min: GroundPoint::new(f64::INFINITY, f64::INFINITY),
            max: GroundPoint::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
        };
        for p in path {
            b.min = GroundPoint::new(b.min.x.min(p.x), b.min.y.min(p.y));
            b.max = GroundPoint::new(b.max.x.max(p.x), b.max.y.max(p.y));
        }
        b
    }

    /// Whether a sample can lie within `r` of `centre`.
    fn near(&self, centre: GroundPoint, r: f64) -> bool {
        let dx = (self.min.x - centre.x).max(centre.x - self.max.x).max(0.0);
        let dy = (self.min.y - centre.y).max(centre.y - self.max.y).max(0.0);
        dx * dx + dy * dy <= r * r
    }
}

/// The unit direction of `path` at sample `i` (from its neighbours; `None` for a path that
/// does not move).
fn tangent(path: &[GroundPoint], i: usize) -> Option<(f64, f64)> {
    let a = path[i.saturating_sub(1)];
    let b = path[(i + 1).min(path.len() - 1)];
    let (tx, ty) = (b.x - a.x, b.y - a.y);
    let n = tx.hypot(ty);
    (n > 1e-9).then(|| (tx / n, ty / n))
}

/// Where box `b` first comes onto `path` (`reach` = the corridor's half width) nearer than
/// `before` metres along it: the sample index and the distance along the path to the box's
/// nearest point, metres. Samples at or beyond `before` are not looked at.
fn first_on(
    path: &[GroundPoint],
    bounds: &Bounds,
    step: f64,
    b: &Probe,
    reach: f64,
    before: f64,
) -> Option<(usize, f64)> {
    if !bounds.near(b.centre, b.near) {
        return None;
    }
    let n = if before.is_finite() { ((before / step).ceil().max(0.0) as usize).min(path.len()) } else { path.len() };
    let reach2 = reach * reach;
    path[..n].iter().enumerate().find_map(|(i, &p)| {
        let q = b.closest(p)?;
        let (ex, ey) = (q.x - p.x, q.y - p.y);
        (ex * ex + ey * ey <= reach2).then(|| {
            let ahead = tangent(path, i).map_or(0.0, |(tx, ty)| (ex * tx + ey * ty).max(0.0));
            (i, i as f64 * step + ahead)
        })
    })
}

/// Whether vehicle `o` (its `probe` now, not on the path) comes onto the path later than the
/// agent gets to that point (`mine_first(gap, τ)`).
fn yields_to_me(
    path: &[GroundPoint],
    bounds: &Bounds,
    step: f64,
    probe: &Probe,
    reach: f64,
    o: &Other,
    mine_first: &impl Fn(f64, f64) -> bool,
) -> bool {
    let last = HORIZONS_S[HORIZONS_S.len() - 1];
    let steps = (last / PRIORITY_STEP_S).round() as usize;
    (1..=steps).map(|k| k as f64 * PRIORITY_STEP_S).find_map(|tau| {
        first_on(path, bounds, step, &probe.moved(o.vx * tau, o.vy * tau), reach, f64::INFINITY)
            .map(|(_, along)| mine_first(along, tau))
    }) == Some(true)
}

/// The block's values for an agent `me` whose route ahead is `path` (`path[i]` is
/// `i × range / (len − 1)` metres ahead of its progress; `range` the LiDAR's, which also
/// normalises the gaps), among `others` (every other road user present; those farther than the
/// path reaches are skipped cheaply). Allocates nothing.
///
/// With `priority` (layout version 5) the `path_gap_Ns` leave out a vehicle that is not on the
/// route now when the agent gets first to where it will come onto the route: its box, moved by
/// its velocity every [`PRIORITY_STEP_S`], first touches the route at time `τ` and gap `g`; the
/// agent, at its present speed, brings its front there in `g / speed`; when that is sooner than
/// `τ` by [`PRIORITY_MARGIN_S`] the point is the agent's and the vehicle no gap. Two vehicles
/// converging on one point then see it alike (the later one the conflict, the earlier one none;
/// near ties both), where the plain rule shows both the conflict and leaves who goes first to
/// chance. Pedestrians and cyclists always count (a replayed one never yields).
pub fn features(
    me: &Me,
    path: &[GroundPoint],
    others: impl IntoIterator<Item = Other>,
    range: f64,
    priority: bool,
) -> [f32; LEN] {
    let mut out = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
    if path.len() < 2 || !(range.is_finite() && range > 0.0) {
        return out;
    }
    let step = range / (path.len() - 1) as f64;
    let reach = me.half_width + MARGIN_M;
    let gap = |along: f64| ((along - me.half_length).max(0.0) / range).min(1.0) as f32;
    let bounds = Bounds::of(path);
    let speed = me.vx.hypot(me.vy).max(PRIORITY_MIN_SPEED);
    let mine_first = |along: f64, t: f64| (along - me.half_length).max(0.0) / speed + PRIORITY_MARGIN_S < t;
    let mut now: Option<(usize, f64, Other)> = None;
    let mut soon: [Option<f64>; HORIZONS_S.len()] = [None; HORIZONS_S.len()];
    for o in others {
        let fp = &o.footprint;
        let moves = HORIZONS_S.iter().map(|t| t * o.vx.hypot(o.vy)).fold(0.0, f64::max);
        if !bounds.near(fp.centre, fp.radius() + reach + moves) {
            continue;
        }
        let probe = Probe::new(fp, reach);
        let best = now.map_or(f64::INFINITY, |(_, a, _)| a);
        // the rule of priority needs to know whether the box is on the route at all, not only
        // nearer than the best so far
        let on_now = first_on(path, &bounds, step, &probe, reach, if priority { f64::INFINITY } else { best });
        if let Some((i, along)) = on_now {
            if along < best {
                now = Some((i, along, o));
            }
        }
        if priority
            && !o.vulnerable
            && on_now.is_none()
            && yields_to_me(path, &bounds, step, &probe, reach, &o, &mine_first)
        {
            continue;
        }
        for (&t, best) in HORIZONS_S.iter().zip(soon.iter_mut()) {
            let later = probe.moved(o.vx * t, o.vy * t);
            if let Some((_, along)) = first_on(path, &bounds, step, &later, reach, best.unwrap_or(f64::INFINITY)) {
                *best = Some(best.map_or(along, |a: f64| a.min(along)));
            }
        }
    }
    if let Some((i, along, o)) = now {
        let rel = tangent(path, i).map_or(0.0, |(tx, ty)| (o.vx - me.vx) * tx + (o.vy - me.vy) * ty);
        out[0] = gap(along);
        out[1] = rel as f32;
        out[2] = if o.vulnerable { 1.0 } else { 0.0 };
    }
    for (o, s) in out[3..].iter_mut().zip(soon) {
        if let Some(along) = s {
            *o = gap(along);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(n: usize) -> Vec<GroundPoint> {
        (0..n).map(|i| GroundPoint::new(i as f64, 0.0)).collect()
    }

    fn car(x: f64, y: f64, heading: f64, vx: f64, vy: f64) -> Other {
        Other {
            footprint: OrientedBox { centre: GroundPoint::new(x, y), heading, length: 4.5, width: 1.8 },
            vx,
            vy,
            vulnerable: false,
        }
    }

    const ME: Me = Me { half_length: 2.25, half_width: 0.9, vx: 8.0, vy: 0.0 };

    #[test]
    fn the_car_ahead_gives_its_gap_and_closing_speed_the_one_beside_nothing() {
        let path = straight(31);
        // a car 12 m ahead (its rear 9.75 m ahead of our centre: a gap of 7.5 m), 3 m/s: closing at 5 m/s
        let f = features(&ME, &path, [car(12.0, 0.3, 0.0, 3.0, 0.0)], 30.0, false);
        assert!((f[0] as f64 - (9.75 - 2.25) / 30.0).abs() < 1e-6, "{f:?}");
        assert!((f[1] + 5.0).abs() < 1e-6, "{f:?}");
        assert_eq!(f[2], 0.0);
        // in the next lane, 3.5 m across, going our way: not on the path now nor soon
        let f = features(&ME, &path, [car(12.0, 3.5, 0.0, 8.0, 0.0)], 30.0, false);
        assert_eq!(f, [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        // nothing at all, or no path
        assert_eq!(features(&ME, &path, [], 30.0, false), [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        assert_eq!(features(&ME, &[], [car(5.0, 0.0, 0.0, 0.0, 0.0)], 30.0, false), [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        // the nearer of two
        let f = features(&ME, &path, [car(20.0, 0.0, 0.0, 0.0, 0.0), car(8.0, 0.0, 0.0, 8.0, 0.0)], 30.0, false);
        assert!((f[0] as f64 - (5.75 - 2.25) / 30.0).abs() < 1e-6 && f[1].abs() < 1e-6, "{f:?}");
    }

    #[test]
    fn a_pedestrian_walking_towards_the_path_is_soon_on_it() {
        let path = straight(31);
        let ped = Other {
            footprint: OrientedBox {
                centre: GroundPoint::new(15.0, 3.0),
                heading: -std::f64::consts::FRAC_PI_2,
                length: 0.6,
                width: 0.6,
            },
            vx: 0.0,
            vy: -1.4,
            vulnerable: true,
        };
        let f = features(&ME, &path, [ped], 30.0, false);
        // not on it now (3 m across); in 1 s it is 1.6 m across, beside the corridor (1.4 m)
        // but for its near side (1.3 m across, at 15 m); in 2 s 0.2 m across, its near side
        // 14.7 m ahead; in 3 s 1.2 m beyond the centre line, on it at 14.7 m still
        assert_eq!((f[0], f[1], f[2]), (1.0, 0.0, 0.0), "{f:?}");
        assert!((f[3] as f64 - (15.0 - 2.25) / 30.0).abs() < 1e-6, "{f:?}");
        assert!((f[4] as f64 - (14.7 - 2.25) / 30.0).abs() < 1e-6, "{f:?}");
        assert!((f[5] as f64 - (14.7 - 2.25) / 30.0).abs() < 1e-6, "{f:?}");
        // walking away: never on it
        let away = Other { vy: 1.4, ..ped };
        assert_eq!(features(&ME, &path, [away], 30.0, false), [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        // standing on the crosswalk: on it now, flagged vulnerable
        let standing = Other {
            footprint: OrientedBox { centre: GroundPoint::new(15.0, 0.5), ..ped.footprint },
            vx: 0.0,
            vy: 0.0,
            ..ped
        };
        let f = features(&ME, &path, [standing], 30.0, false);
        assert!(f[0] < 1.0 && f[2] == 1.0 && (f[1] + 8.0).abs() < 1e-6, "{f:?}");
    }

    #[test]
    fn the_path_follows_the_route_round_a_bend() {
        // a quarter circle of radius 12 m to the left; a car standing on it 10 m of arc ahead
        let path: Vec<GroundPoint> = (0..31)
            .map(|i| (i as f64 / 12.0).min(1.57))
            .map(|a| GroundPoint::new(12.0 * a.sin(), 12.0 - 12.0 * a.cos()))
            .collect();
        let a: f64 = 10.0 / 12.0;
        let on_bend = car(12.0 * a.sin(), 12.0 - 12.0 * a.cos(), a, 0.0, 0.0);
        let f = features(&ME, &path, [on_bend], 30.0, false);
        assert!(f[0] < (10.0 - 2.25) as f32 / 30.0 + 1e-3 && f[0] > 0.1, "{f:?}");
        // the same car straight ahead where the road does not go: not on the path
        let f = features(&ME, &path, [car(10.0, 0.0, 0.0, 0.0, 0.0)], 30.0, false);
        assert_eq!(f[0], 1.0, "{f:?}");
    }

    #[test]
    fn with_priority_the_car_that_gets_there_first_sees_no_conflict_and_the_other_does() {
        let path = straight(31);
        // B drives north at 5 m/s towards our route, 14 m south of it, 15 m ahead of us (8 m/s):
        // we are past its crossing point (front there in 1.5 s) long before it comes (2.1 s)
        let b = car(15.0, -14.0, std::f64::consts::FRAC_PI_2, 0.0, 5.0);
        let plain = features(&ME, &path, [b], 30.0, false);
        assert!(plain[3] == 1.0 && plain[4] == 1.0 && plain[5] < 1.0, "in 3 s B's box is on the route: {plain:?}");
        assert_eq!(features(&ME, &path, [b], 30.0, true), [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
        // B's own view (its route north from where it is): we come first, so B sees us
        let b_route: Vec<GroundPoint> = (0..31).map(|i| GroundPoint::new(15.0, -14.0 + i as f64)).collect();
        let me_b = Me { half_length: 2.25, half_width: 0.9, vx: 0.0, vy: 5.0 };
        let us = car(0.0, 0.0, 0.0, 8.0, 0.0);
        let seen = features(&me_b, &b_route, [us], 30.0, true);
        assert!(seen[4] < 1.0 && seen == features(&me_b, &b_route, [us], 30.0, false), "{seen:?}");
        // a near tie (B 2 m nearer: on the route at 1.75 s, we need 1.5 + the margin) counts
        let near = car(15.0, -12.0, std::f64::consts::FRAC_PI_2, 0.0, 5.0);
        assert_eq!(features(&ME, &path, [near], 30.0, true), features(&ME, &path, [near], 30.0, false));
        // the car ahead on the route, and a pedestrian, count as without priority
        let ahead = car(12.0, 0.3, 0.0, 3.0, 0.0);
        assert_eq!(features(&ME, &path, [ahead], 30.0, true), features(&ME, &path, [ahead], 30.0, false));
        let ped = Other { vulnerable: true, ..b };
        assert_eq!(features(&ME, &path, [ped], 30.0, true), features(&ME, &path, [ped], 30.0, false));
    }
}
