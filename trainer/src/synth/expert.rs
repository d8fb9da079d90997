//! The rule-based expert of the built-in roundabout: cars arrive on each arm (Poisson), follow
//! the lane centre lines with IDM car-following, yield to circulating traffic by gap acceptance,
//! leave at a sampled exit, and stop for pedestrians on the crosswalks; every driver has their
//! own desired speed, headway, gap acceptance and comfort. Deterministic per seed.
//!
//! For the demo and the tests, not a substitute for real data.

use super::builtin::{
    self, ring_length, Route, Segment, ARMS, CROSSWALK_AT, CROSSWALK_WIDTH, LANE_WIDTH, SIDEWALK_OFFSET,
};
use vibe_shared::rng::SplitMix64;
use vibe_shared::{RoadUserClass, TrajectoryPoint};

/// Frames per second of the expert's output (the paper's video rate).
pub const FRAME_RATE: f64 = 15.0;
/// How far ahead a driver looks for a leader, metres.
pub const LOOKAHEAD_M: f64 = 80.0;
/// Hardest braking the model allows, m/s².
pub const MAX_BRAKE: f64 = 9.0;
/// Metres before the merge point over which a committed entering car counts as on the ring.
pub const MERGE_OVERLAP_M: f64 = 15.0;
/// Metres after the diverge point over which a leaving car still counts as on the ring.
pub const EXIT_OVERLAP_M: f64 = 10.0;
/// The least speed an entering driver assumes of a circulating car when judging a gap, m/s
/// (a slow car may speed up).
pub const ASSUMED_RING_SPEED: f64 = 3.0;
/// Where a car stops before a crosswalk, metres before its edge.
pub const CROSSWALK_STOP_M: f64 = 0.5;
/// A pedestrian steps onto the crosswalk only when every approaching car can stop before it
/// braking at most this hard, m/s².
pub const PEDESTRIAN_YIELD_BRAKE: f64 = 3.0;
/// Longest traffic one run may simulate, seconds (a day).
pub const MAX_DURATION_S: f64 = 86_400.0;

/// What traffic to simulate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpertConfig {
    /// Seed of every random draw (arrivals, drivers, exits, pedestrians).
    pub seed: u64,
    /// Simulated time, seconds.
    pub duration_s: f64,
    /// Mean car arrivals per hour on each arm.
    pub cars_per_hour: f64,
    /// Mean pedestrian arrivals per hour at each crosswalk (both kerbs together).
    pub pedestrians_per_hour: f64,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self { seed: 1, duration_s: 600.0, cars_per_hour: 240.0, pedestrians_per_hour: 60.0 }
    }
}

/// Why an expert run could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExpertError {
    /// A setting is out of range.
    #[error("{name} = {value}: {why}")]
    BadSetting {
        /// The setting's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
}

/// One driver's character (IDM parameters plus gap acceptance and curve comfort).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Driver {
    /// Desired speed on the straight, m/s.
    pub desired_speed: f64,
    /// Desired time headway, s.
    pub headway_s: f64,
    /// Standstill gap, m.
    pub min_gap_m: f64,
    /// Maximum acceleration, m/s².
    pub accel: f64,
    /// Comfortable deceleration, m/s².
    pub decel: f64,
    /// Critical gap for entering the ring, s.
    pub critical_gap_s: f64,
    /// Lateral acceleration accepted in curves, m/s².
    pub lateral_accel: f64,
}

impl Driver {
    /// A driver drawn from the expert's population.
    pub fn sample(rng: &mut SplitMix64) -> Self {
        Self {
            desired_speed: (12.5 + 1.5 * rng.normal()).clamp(9.0, 16.5),
            headway_s: rng.range(1.0, 2.0),
            min_gap_m: rng.range(1.5, 3.0),
            accel: rng.range(1.2, 2.2),
            decel: rng.range(1.5, 2.5),
            critical_gap_s: rng.range(2.2, 4.0),
            lateral_accel: rng.range(2.2, 3.5),
        }
    }

    /// IDM acceleration at speed `v` with desired speed `v0`, behind an obstacle `gap` metres
    /// ahead moving at `v_lead` (`None`: free road).
    pub fn idm(&self, v: f64, v0: f64, obstacle: Option<(f64, f64)>) -> f64 {
        let free = self.accel * (1.0 - (v / v0.max(0.1)).powi(4));
        match obstacle {
            None => free,
            Some((gap, v_lead)) => {
                let dv = v - v_lead;
                let s_star =
                    self.min_gap_m + (v * self.headway_s + v * dv / (2.0 * (self.accel * self.decel).sqrt())).max(0.0);
                free - self.accel * (s_star / gap.max(0.1)).powi(2)
            }
        }
    }
}

/// A route with what the expert precomputes for it.
struct Lane {
    route: Route,
    /// Curvature every metre of arc length.
    curvature: Vec<f64>,
    /// Per crosswalk crossed: (arm, entry s, exit s, lane offset across the arm).
    crosswalks: Vec<(usize, f64, f64, f64)>,
}

#[derive(Debug, Clone)]
struct Car {
    id: u32,
    lane: usize,
    s: f64,
    v: f64,
    driver: Driver,
    committed: bool,
}

#[derive(Debug, Clone)]
struct Pedestrian {
    id: u32,
    arm: usize,
    /// Position along the arm (inside the crosswalk), metres.
    along: f64,
    /// Position across the arm, metres (left of the axis positive).
    offset: f64,
    /// +1 walking to the left kerb, −1 to the right.
    dir: f64,
    speed: f64,
    crossing: bool,
}

/// Where a car is on the road network: (segment, segment coordinate, car index).
type Occupancy = (Segment, f64, usize);

/// The expert's traffic simulation of the built-in roundabout.
pub struct Expert {
    cfg: ExpertConfig,
    lanes: Vec<Lane>,
    rng: SplitMix64,
    cars: Vec<Car>,
    peds: Vec<Pedestrian>,
    next_car: [f64; ARMS],
    waiting_cars: [usize; ARMS],
    next_ped: [f64; ARMS],
    next_id: u32,
    frame: u32,
    occupancy: Vec<Occupancy>,
}

fn exponential(rng: &mut SplitMix64, per_hour: f64) -> f64 {
    if per_hour <= 0.0 {
        return f64::INFINITY;
    }
    -(1.0 - rng.uniform()).ln() * 3600.0 / per_hour
}

fn check(name: &'static str, value: f64, max: f64, why: &'static str) -> Result<(), ExpertError> {
    if !value.is_finite() || value < 0.0 || value > max {
        return Err(ExpertError::BadSetting { name, value, why });
    }
    Ok(())
}

impl Expert {
    /// A run of `cfg` (checked: finite, non-negative, at most a day and 3600 arrivals an hour).
    pub fn new(cfg: ExpertConfig) -> Result<Self, ExpertError> {
        check("duration_s", cfg.duration_s, MAX_DURATION_S, "must be between 0 and 86400 s (a day)")?;
        check("cars_per_hour", cfg.cars_per_hour, 3600.0, "must be between 0 and 3600 per arm")?;
        check("pedestrians_per_hour", cfg.pedestrians_per_hour, 3600.0, "must be between 0 and 3600 per crosswalk")?;
        let scene = builtin::scene();
        let lanes = builtin::routes(&scene)
            .into_iter()
            .map(|route| {
                let n = route.path.length().ceil() as usize + 1;
                let curvature = (0..n).map(|i| route.path.curvature(i as f64, 3.0)).collect();
                let crosswalks = route
                    .crosswalks
                    .iter()
                    .map(|&(arm, a, b)| {
                        let on_entry = arm == route.entry && a < route.pieces[1].route_from;
                        (arm, a, b, if on_entry { 0.5 * LANE_WIDTH } else { -0.5 * LANE_WIDTH })
                    })
                    .collect();
                Lane { route, curvature, crosswalks }
            })
            .collect();
        let mut rng = SplitMix64::new(cfg.seed);
        let next_car = std::array::from_fn(|_| exponential(&mut rng, cfg.cars_per_hour));
        let next_ped = std::array::from_fn(|_| exponential(&mut rng, cfg.pedestrians_per_hour));
        Ok(Self {
            cfg,
            lanes,
            rng,
            cars: Vec::new(),
            peds: Vec::new(),
            next_car,
            waiting_cars: [0; ARMS],
            next_ped,
            next_id: 1,
            frame: 0,
            occupancy: Vec::new(),
        })
    }

    /// Simulated time now, seconds.
    pub fn time(&self) -> f64 {
        self.frame as f64 / FRAME_RATE
    }

    /// Number of agents (cars and pedestrians) in the scene now.
    pub fn agents(&self) -> usize {
        self.cars.len() + self.peds.len()
    }

    /// Runs the whole configured duration and returns every agent's state at every frame,
    /// sorted by (track id, frame).
    pub fn run(mut self) -> Vec<TrajectoryPoint> {
        let frames = (self.cfg.duration_s * FRAME_RATE).round() as u64;
        let mut out = Vec::new();
        for _ in 0..frames {
            self.step();
            self.record(&mut out);
        }
        out.sort_by_key(|p| (p.track_id, p.frame_id));
        out
    }

    /// Appends the agents' states at the current frame.
    pub fn record(&self, out: &mut Vec<TrajectoryPoint>) {
        let frame_id = self.frame;
        let timestamp_ms = (frame_id as f64 * 1000.0 / FRAME_RATE).round() as i64;
        let (cl, cw) = RoadUserClass::Car.footprint_m();
        for c in &self.cars {
            let pose = self.lanes[c.lane].route.path.pose(c.s);
            out.push(TrajectoryPoint {
                track_id: c.id,
                frame_id,
                timestamp_ms,
                agent_type: RoadUserClass::Car,
                x: snap(pose.at.x, 1e3),
                y: snap(pose.at.y, 1e3),
                vx: snap(c.v * pose.heading.cos(), 1e3),
                vy: snap(c.v * pose.heading.sin(), 1e3),
                psi_rad: snap(pose.heading, 1e4),
                length: cl,
                width: cw,
            });
        }
        let (pl, pw) = RoadUserClass::Pedestrian.footprint_m();
        for p in &self.peds {
            let at = builtin::arm_point(p.arm, p.along, p.offset);
            // walking across the arm: the arm's left normal times the direction
            let heading = builtin::arm_angle(p.arm) + p.dir * std::f64::consts::FRAC_PI_2;
            let v = if p.crossing { p.speed } else { 0.0 };
            out.push(TrajectoryPoint {
                track_id: p.id,
                frame_id,
                timestamp_ms,
                agent_type: RoadUserClass::Pedestrian,
                x: snap(at.x, 1e3),
                y: snap(at.y, 1e3),
                vx: snap(v * heading.cos(), 1e3),
                vy: snap(v * heading.sin(), 1e3),
                psi_rad: snap(crate::sim::path::wrap_angle(heading), 1e4),
                length: pl,
                width: pw,
            });
        }
    }

    /// Advances one frame (1/15 s): arrivals, decisions, accelerations, motion, departures.
    pub fn step(&mut self) {
        let dt = 1.0 / FRAME_RATE;
        self.frame += 1;
        let t = self.time();
        self.arrivals(t);
        self.update_occupancy();
        let accel: Vec<f64> = (0..self.cars.len()).map(|i| self.acceleration(i)).collect();
        for (c, a) in self.cars.iter_mut().zip(accel) {
            let v1 = (c.v + a * dt).max(0.0);
            c.s += 0.5 * (c.v + v1) * dt;
            c.v = v1;
        }
        let lanes = &self.lanes;
        self.cars.retain(|c| c.s < lanes[c.lane].route.path.length());
        self.update_occupancy();
        self.walk(dt);
        self.commit();
    }

    fn arrivals(&mut self, t: f64) {
        for arm in 0..ARMS {
            while self.next_car[arm] <= t {
                self.waiting_cars[arm] += 1;
                self.next_car[arm] += exponential(&mut self.rng, self.cfg.cars_per_hour);
            }
            if self.waiting_cars[arm] > 0 && self.spawn_car(arm) {
                self.waiting_cars[arm] -= 1;
            }
            while self.next_ped[arm] <= t {
                self.next_ped[arm] += exponential(&mut self.rng, self.cfg.pedestrians_per_hour);
                let dir = if self.rng.uniform() < 0.5 { 1.0 } else { -1.0 };
                let half = 0.5 * CROSSWALK_WIDTH - 0.4;
                let ped = Pedestrian {
                    id: self.next_id,
                    arm,
                    along: CROSSWALK_AT + self.rng.range(-half, half),
                    offset: -dir * SIDEWALK_OFFSET,
                    dir,
                    speed: self.rng.range(1.1, 1.6),
                    crossing: false,
                };
                self.next_id += 1;
                self.peds.push(ped);
            }
        }
    }

    /// Puts a car on arm `arm`'s entry if its start is clear; whether it did.
    fn spawn_car(&mut self, arm: usize) -> bool {
        let (len, _) = RoadUserClass::Car.footprint_m();
        let nearest = self
            .cars
            .iter()
            .filter(|c| self.lanes[c.lane].route.entry == arm && c.s < self.lanes[c.lane].route.pieces[1].route_from)
            .min_by(|a, b| a.s.total_cmp(&b.s));
        let driver = Driver::sample(&mut self.rng);
        let v = match nearest {
            None => driver.desired_speed,
            Some(c) => {
                let gap = c.s - len;
                let v = driver.desired_speed.min(c.v + 1.0);
                if gap < driver.min_gap_m + v * driver.headway_s + 2.0 {
                    return false;
                }
                v
            }
        };
        // exits: the first (right turn) 30 %, straight on 45 %, left 25 %
        let u = self.rng.uniform();
        let k = if u < 0.3 {
            1
        } else if u < 0.75 {
            2
        } else {
            3
        };
        let exit = (arm + k) % ARMS;
        let Some(lane) = self.lanes.iter().position(|l| l.route.entry == arm && l.route.exit == exit) else {
            return false;
        };
        self.cars.push(Car { id: self.next_id, lane, s: 0.0, v, driver, committed: false });
        self.next_id += 1;
        true
    }

    /// Where every car is on the network, with the extra places a car merging into or leaving the
    /// ring occupies there.
    fn update_occupancy(&mut self) {
        self.occupancy.clear();
        let c_len = ring_length();
        for (i, c) in self.cars.iter().enumerate() {
            let r = &self.lanes[c.lane].route;
            let [entry, ring, exit] = r.pieces;
            if c.s < ring.route_from {
                self.occupancy.push((entry.segment, c.s, i));
                let to_merge = ring.route_from - c.s;
                if c.committed && to_merge < MERGE_OVERLAP_M {
                    self.occupancy.push((Segment::Ring, self.ring_position(c), i));
                }
            } else if c.s < exit.route_from {
                self.occupancy.push((Segment::Ring, (ring.from + c.s - ring.route_from).rem_euclid(c_len), i));
            } else {
                let on_exit = c.s - exit.route_from;
                self.occupancy.push((exit.segment, on_exit, i));
                if on_exit < EXIT_OVERLAP_M {
                    self.occupancy.push((Segment::Ring, self.ring_position(c), i));
                }
            }
        }
    }

    /// The ring coordinate of the point of the ring beside a car (the angle of its position).
    fn ring_position(&self, c: &Car) -> f64 {
        let at = self.lanes[c.lane].route.path.pose(c.s).at;
        builtin::ring_coord(at.y.atan2(at.x))
    }

    /// The nearest car ahead of car `i` along its route: (bumper-to-bumper gap, its speed).
    fn leader(&self, i: usize) -> Option<(f64, f64)> {
        let c = &self.cars[i];
        let r = &self.lanes[c.lane].route;
        let c_len = ring_length();
        let (car_len, _) = RoadUserClass::Car.footprint_m();
        let mut best: Option<(f64, f64)> = None;
        for p in &r.pieces {
            let end = p.route_from + p.len;
            if end <= c.s {
                continue;
            }
            let start = c.s.max(p.route_from);
            let ahead = start - c.s;
            if ahead > LOOKAHEAD_M {
                break;
            }
            let lo = p.from + (start - p.route_from);
            let span = end - start;
            // where the lane still runs beside the ring (the last metres of an entry, the first of
            // an exit), cars on the ring there are in the way too: (ring coordinate at `start`,
            // metres of overlap ahead)
            let beside_ring = match p.segment {
                Segment::Entry(_) if c.committed && end - start < MERGE_OVERLAP_M => {
                    let lo = self.ring_position(c);
                    Some((lo, (r.pieces[1].from - lo).rem_euclid(c_len) + 0.5))
                }
                Segment::Exit(_) if start - p.route_from < EXIT_OVERLAP_M => {
                    let off = start - p.route_from;
                    let lo = if off > 0.0 { self.ring_position(c) } else { r.pieces[1].from + r.pieces[1].len };
                    Some((lo.rem_euclid(c_len), EXIT_OVERLAP_M - off))
                }
                _ => None,
            };
            for &(seg, q, j) in &self.occupancy {
                if j == i {
                    continue;
                }
                let rel = if seg == p.segment {
                    let rel = if seg == Segment::Ring { (q - lo).rem_euclid(c_len) } else { q - lo };
                    if rel > 0.0 && rel <= span {
                        rel
                    } else {
                        continue;
                    }
                } else if let (Segment::Ring, Some((ring_lo, overlap))) = (seg, beside_ring) {
                    let rel = (q - ring_lo).rem_euclid(c_len);
                    if rel > 0.0 && rel <= overlap {
                        rel
                    } else {
                        continue;
                    }
                } else {
                    continue;
                };
                let d = ahead + rel;
                if best.is_none_or(|(b, _)| d < b) {
                    best = Some((d, self.cars[j].v));
                }
            }
            if best.is_some() {
                break;
            }
        }
        best.map(|(d, v)| (d - car_len, v))
    }

    /// Whether car `i` may enter the ring now: every circulating car that will pass its merge
    /// point is far enough (in space and in time) upstream.
    fn gap_accepted(&self, i: usize) -> bool {
        let c = &self.cars[i];
        let r = &self.lanes[c.lane].route;
        let c_len = ring_length();
        let (car_len, _) = RoadUserClass::Car.footprint_m();
        let merge = r.pieces[1].from;
        let front = c.s + 0.5 * car_len;
        let t_me = (r.yield_s - front).max(0.0) / c.v.max(1.0);
        for &(seg, q, j) in &self.occupancy {
            if j == i || seg != Segment::Ring {
                continue;
            }
            let o = &self.cars[j];
            let or = &self.lanes[o.lane].route;
            // how far the other car still drives on the ring, from q
            let ring_end = or.pieces[1].from + or.pieces[1].len;
            let left_on_ring = if o.s < or.pieces[1].route_from {
                ring_end - (or.pieces[1].from - (or.pieces[1].route_from - o.s))
            } else {
                or.pieces[2].route_from - o.s
            };
            let upstream = (merge - q).rem_euclid(c_len);
            let downstream = (q - merge).rem_euclid(c_len);
            if downstream < car_len + 1.0 {
                return false;
            }
            if upstream <= left_on_ring
                && (upstream < car_len + 4.0 || upstream / o.v.max(ASSUMED_RING_SPEED) < c.driver.critical_gap_s + t_me)
            {
                return false;
            }
        }
        true
    }

    /// Whether a pedestrian is on (or stepping onto) the lane at `offset` of crosswalk `arm`.
    fn crossing_lane(&self, arm: usize, offset: f64) -> bool {
        self.peds.iter().any(|p| p.arm == arm && p.crossing && (p.offset - offset) * p.dir <= 0.5 * LANE_WIDTH + 0.8)
    }

    fn acceleration(&self, i: usize) -> f64 {
        let c = &self.cars[i];
        let lane = &self.lanes[c.lane];
        let r = &lane.route;
        let d = &c.driver;
        let (car_len, _) = RoadUserClass::Car.footprint_m();
        let front = c.s + 0.5 * car_len;
        // desired speed: the driver's, lowered ahead of curves so that they arrive at a speed
        // whose lateral acceleration they accept
        let mut v0 = d.desired_speed;
        for k in 0..40 {
            let idx = (c.s as usize + k).min(lane.curvature.len() - 1);
            let kappa = lane.curvature[idx].max(1e-4);
            let dist = (idx as f64 - c.s).max(0.0);
            v0 = v0.min((d.lateral_accel / kappa + 2.0 * d.decel * dist).sqrt());
        }
        if !c.committed {
            // approach the yield line at about the circulating speed, ready to stop
            let to_line = (r.yield_s - front).max(0.0);
            v0 = v0.min((d.lateral_accel * builtin::RING_RADIUS + 2.0 * d.decel * to_line).sqrt());
        }
        let mut obstacles: Vec<(f64, f64)> = Vec::with_capacity(3);
        let leader = self.leader(i);
        if let Some(l) = leader {
            obstacles.push(l);
        }
        let can_stop_at = |stop_at: f64, brake: f64| {
            let gap = stop_at - front;
            gap > 0.0 && c.v * c.v / (2.0 * gap) <= brake
        };
        if !c.committed && front < r.yield_s + 0.5 {
            // the committed flag is set in `commit`, after every car's acceleration is known;
            // for the ring a driver brakes as hard as needed
            if !self.gap_accepted(i) && can_stop_at(r.yield_s + 0.3, 0.8 * MAX_BRAKE) {
                obstacles.push((r.yield_s + 0.3 - front, 0.0));
            }
        }
        for &(arm, s_in, s_out, offset) in &lane.crosswalks {
            let stop_at = s_in - CROSSWALK_STOP_M;
            if front >= stop_at + 0.3 || !(can_stop_at(stop_at, 0.8 * MAX_BRAKE) || c.v < 0.5) {
                continue;
            }
            // keep the crosswalk clear: do not drive onto it without room behind the leader
            let no_room = leader.is_some_and(|(gap, _)| front + gap < s_out + car_len + 1.5);
            if no_room || self.crossing_lane(arm, offset) {
                obstacles.push(((stop_at - front).max(0.1), 0.0));
            }
        }
        let a = if obstacles.is_empty() {
            d.idm(c.v, v0, None)
        } else {
            obstacles.iter().map(|&o| d.idm(c.v, v0, Some(o))).fold(f64::INFINITY, f64::min)
        };
        a.clamp(-MAX_BRAKE, d.accel)
    }

    fn walk(&mut self, dt: f64) {
        let (car_len, _) = RoadUserClass::Car.footprint_m();
        // which cars are too close to a crosswalk to stop for a pedestrian stepping on now
        let mut blocked = [false; ARMS];
        for c in &self.cars {
            let lane = &self.lanes[c.lane];
            let (front, rear) = (c.s + 0.5 * car_len, c.s - 0.5 * car_len);
            for &(arm, s_in, s_out, _) in &lane.crosswalks {
                let to_line = s_in - CROSSWALK_STOP_M - front;
                let on = rear < s_out + 0.5 && to_line < 0.0;
                let cannot_stop = to_line >= 0.0 && c.v * c.v / (2.0 * to_line.max(0.1)) > PEDESTRIAN_YIELD_BRAKE;
                if on || cannot_stop {
                    blocked[arm] = true;
                }
            }
        }
        for p in &mut self.peds {
            if !p.crossing && !blocked[p.arm] {
                p.crossing = true;
            }
            if p.crossing {
                p.offset += p.dir * p.speed * dt;
            }
        }
        self.peds.retain(|p| p.offset * p.dir < SIDEWALK_OFFSET);
    }

    /// Marks as committed the cars at their yield line with the ring clear (or that could no
    /// longer stop before it); needs the occupancy of the current positions.
    fn commit(&mut self) {
        let (car_len, _) = RoadUserClass::Car.footprint_m();
        // commit the cars that reached their yield line with the ring clear (or could no
        // longer stop before it)
        let commits: Vec<usize> = (0..self.cars.len())
            .filter(|&i| {
                let c = &self.cars[i];
                let r = &self.lanes[c.lane].route;
                let front = c.s + 0.5 * car_len;
                if c.committed || front < r.yield_s - 1.0 {
                    return false;
                }
                self.gap_accepted(i) || front > r.yield_s + 0.2
            })
            .collect();
        for i in commits {
            self.cars[i].committed = true;
        }
    }
}

/// Rounds to `1 / scale` (the files carry millimetres, not floating-point noise; dividing by
/// the integer scale gives the double nearest to the decimal).
fn snap(v: f64, scale: f64) -> f64 {
    (v * scale).round() / scale
}

/// Every agent state of `cfg`'s traffic, sorted by (track id, frame).
pub fn simulate(cfg: ExpertConfig) -> Result<Vec<TrajectoryPoint>, ExpertError> {
    Ok(Expert::new(cfg)?.run())
}
