//! The shield: a rule between a policy's network and the motion model that keeps an agent from
//! driving into what stands on its route now (a safety filter in the sense of Alshiekh et al.,
//! "Safe reinforcement learning via shielding", 2018; the braking rule of a car-following model).
//!
//! It reads only the observation the network reads — the agent's `speed` scalar and the
//! path-ahead block's `path_gap`, `path_relative_speed`, `path_gap_1s` and `path_gap_2s`
//! ([`super::ahead`]) — so it is a function of the observation and the exported ONNX graph
//! carries it (a simulator gets it without code). With `g` the gap to the first road user on the
//! route now (metres; none within range: no limit) and `v_l = max(0, speed + relative speed)`
//! that road user's speed along the route, and `g_1`, `g_2` the gaps to the first point of the
//! route another road user will cover in 1 and 2 s (the rule of priority has already left out
//! the vehicles this one gets to first), the agent may drive this step at most
//!
//! `v_max = min(sqrt(v_l² + 2 · BRAKE · max(0, g − STANDSTILL)), sqrt(2 · BRAKE · max(0, g_k − STANDSTILL)))`
//!
//! (the speed from which braking at [`BRAKE_MPS2`] stops it [`STANDSTILL_M`] behind a road user
//! that brakes as hard — Gipps' safe speed without the reaction time — and before a point that
//! is about to be taken; a gap of 1, nothing there, limits nothing), that is `v_max · dt` metres
//! forward. A longer forward displacement is scaled down whole (`forward` and `left` by the same
//! factor, so the direction, and with it the heading change, is the network's); a displacement
//! that does not go forward is left alone. Nothing else changes: the network, its observation and
//! how it learns are the paper's (GAIL's rollouts drive the shielded actions and learn from the
//! sampled ones, as from an environment that clips its actions).
//!
//! How many look-ahead gaps it uses ([`SOON_HORIZONS`] = 2) was chosen on the validation split
//! of three seeds of BC at the paper's budget, between 0, 1 and 2 (BENCHMARKS.md, the shield).

use super::obs::ObsLayout;

/// The deceleration the limit assumes, m/s² (firm braking; an IDM's comfortable one is 1.5–3).
pub const BRAKE_MPS2: f64 = 4.0;
/// The gap kept to a standing road user, metres (beyond the path test's own lateral margin).
pub const STANDSTILL_M: f64 = 1.0;
/// A forward displacement of at most this is never scaled, metres.
pub const MIN_FORWARD_M: f64 = 1e-6;
/// How many of the path-ahead block's look-ahead gaps (`path_gap_1s`, `_2s`, `_3s`) the shield
/// also stops before.
pub const SOON_HORIZONS: usize = 2;
/// Where `path_gap_1s` lies after `path_gap`.
pub const SOON_OFFSET: usize = 3;

/// Where the shield reads the observation, for one layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shield {
    /// Index of the `speed` scalar.
    pub speed: usize,
    /// Index of `path_gap` (`path_relative_speed` follows it).
    pub gap: usize,
    /// The LiDAR's range, which normalises the gap, metres.
    pub range_m: f64,
    /// Seconds per step.
    pub dt: f64,
    /// How many look-ahead gaps it stops before ([`SOON_HORIZONS`]).
    pub soon: usize,
}

impl Shield {
    /// The shield of a layout that asks for it (`shield`, which needs the path-ahead block).
    pub fn of(layout: &ObsLayout) -> Option<Self> {
        let gap = layout.path_offset()?;
        let speed = super::obs::SCALARS.iter().position(|(name, _)| *name == "speed")?;
        layout.shield.then_some(Self {
            speed: layout.lidar_len() + speed,
            gap,
            range_m: layout.lidar.range,
            dt: layout.dt,
            soon: SOON_HORIZONS,
        })
    }

    /// The most the agent may drive forward this step, metres (`None`: no limit), from its
    /// observation `obs`: the least of the limit behind the road user on the route now and, for
    /// each of the first [`SOON_HORIZONS`] look-ahead gaps, the speed from which the agent stops
    /// [`STANDSTILL_M`] before the point another road user will cover by then.
    pub fn max_forward(&self, obs: &[f32]) -> Option<f64> {
        let (speed, gap, rel) = (*obs.get(self.speed)?, *obs.get(self.gap)?, *obs.get(self.gap + 1)?);
        let room = |g: f32| (f64::from(g) * self.range_m - STANDSTILL_M).max(0.0);
        let mut most: Option<f64> = None;
        let mut limit = |v: f64| most = Some(most.map_or(v, |m: f64| m.min(v)));
        if gap < 1.0 {
            let lead = (f64::from(speed) + f64::from(rel)).max(0.0);
            limit((lead * lead + 2.0 * BRAKE_MPS2 * room(gap)).sqrt());
        }
        for k in 0..self.soon {
            if let Some(&g) = obs.get(self.gap + SOON_OFFSET + k).filter(|&&g| g < 1.0) {
                limit((2.0 * BRAKE_MPS2 * room(g)).sqrt());
            }
        }
        most.map(|v| v * self.dt)
    }

    /// The action the agent drives for the network's `action` and its observation `obs`.
    pub fn apply(&self, obs: &[f32], action: [f64; 2]) -> [f64; 2] {
        match self.max_forward(obs) {
            Some(most) if action[0] > MIN_FORWARD_M => {
                let k = (most / action[0]).min(1.0);
                [action[0] * k, action[1] * k]
            }
            _ => action,
        }
    }

    /// [`Self::apply`] over a row-major batch of observations (`len` values each) and one action
    /// per row.
    pub fn apply_rows(&self, obs: &[f32], len: usize, actions: &mut [[f64; 2]]) {
        for (row, a) in obs.chunks_exact(len).zip(actions.iter_mut()) {
            *a = self.apply(row, *a);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shield() -> Shield {
        Shield { speed: 0, gap: 1, range_m: 30.0, dt: 0.1, soon: 0 }
    }

    #[test]
    fn a_car_ahead_limits_the_forward_step_and_nothing_ahead_does_not() {
        let s = shield();
        // nothing on the route: untouched
        assert_eq!(s.apply(&[8.0, 1.0, 0.0], [0.8, 0.1]), [0.8, 0.1]);
        // a standing car 0.5 m ahead (within the standstill gap): no forward motion at all
        let a = s.apply(&[8.0, 0.5 / 30.0, -8.0], [0.8, 0.1]);
        assert_eq!(a, [0.0, 0.0]);
        // standing 9 m ahead: sqrt(2 * 4 * 8) = 8 m/s, 0.8 m per step; 1.0 asked is scaled whole
        let a = s.apply(&[8.0, 9.0 / 30.0, -8.0], [1.0, 0.5]);
        assert!((a[0] - 0.8).abs() < 1e-5 && (a[1] - 0.4).abs() < 1e-5, "{a:?}");
        // the same gap with the car ahead driving away at 10 m/s: no limit below 10 m/s
        let a = s.apply(&[8.0, 9.0 / 30.0, 2.0], [1.0, 0.0]);
        assert_eq!(a, [1.0, 0.0]);
        // backing up or standing is never limited
        assert_eq!(s.apply(&[0.0, 0.0, 0.0], [-0.2, 0.1]), [-0.2, 0.1]);
        assert_eq!(s.apply(&[0.0, 0.0, 0.0], [0.0, 0.0]), [0.0, 0.0]);
        // an observation too short for the shield's indices is left alone
        assert_eq!(s.apply(&[8.0], [1.0, 0.0]), [1.0, 0.0]);
    }

    #[test]
    fn a_point_about_to_be_taken_limits_like_a_standing_car_there() {
        let s = Shield { soon: 2, ..shield() };
        // [speed, path_gap, relative speed, vulnerable, gap in 1 s, gap in 2 s]
        let free = [8.0, 1.0, 0.0, 0.0, 1.0, 1.0];
        assert_eq!(s.apply(&free, [1.0, 0.0]), [1.0, 0.0]);
        // a point 9 m ahead taken within 2 s: as a standing car there, 0.8 m per step
        let a = s.apply(&[8.0, 1.0, 0.0, 0.0, 1.0, 9.0 / 30.0], [1.0, 0.5]);
        assert!((a[0] - 0.8).abs() < 1e-5 && (a[1] - 0.4).abs() < 1e-5, "{a:?}");
        // the nearest of the limits wins: within 1 s at 3 m (sqrt(16) = 4 m/s), the leader far
        let a = s.apply(&[8.0, 0.9, 0.0, 0.0, 3.0 / 30.0, 9.0 / 30.0], [1.0, 0.0]);
        assert!((a[0] - 0.4).abs() < 1e-5, "{a:?}");
        // the look-ahead gaps beyond `soon` are not read
        let one = Shield { soon: 1, ..shield() };
        assert_eq!(one.apply(&[8.0, 1.0, 0.0, 0.0, 1.0, 9.0 / 30.0], [1.0, 0.0]), [1.0, 0.0]);
    }

    #[test]
    fn the_shield_is_idempotent_and_rows_are_independent() {
        let s = shield();
        let obs = [5.0, 0.2, -5.0, 5.0, 1.0, 0.0];
        let mut acts = [[0.9, 0.2], [0.9, 0.2]];
        s.apply_rows(&obs, 3, &mut acts);
        assert!(acts[0][0] < 0.9 && acts[1] == [0.9, 0.2], "{acts:?}");
        let again = s.apply(&obs[..3], acts[0]);
        assert!((again[0] - acts[0][0]).abs() < 1e-12 && (again[1] - acts[0][1]).abs() < 1e-12);
    }

    #[test]
    fn a_layout_without_the_path_ahead_or_without_the_flag_has_no_shield() {
        let mut layout = ObsLayout {
            lidar: Default::default(),
            stack: 4,
            exit_ids: vec![1, 2],
            dt: 1.0 / 15.0,
            route_ahead_m: Vec::new(),
            motion: Default::default(),
            pace: false,
            pace_default_mps: None,
            path: true,
            path_priority: true,
            shield: false,
        };
        assert_eq!(Shield::of(&layout), None);
        layout.shield = true;
        let s = Shield::of(&layout).expect("shield");
        assert_eq!((s.speed, s.gap), (layout.lidar_len() + 2, layout.path_offset().unwrap()));
        // the offsets the rule (and the exported graph) reads are the fields it means
        assert_eq!(super::super::obs::SCALARS[s.speed - layout.lidar_len()].0, "speed");
        let fields = super::super::ahead::FIELDS;
        assert_eq!((fields[0].0, fields[1].0), ("path_gap", "path_relative_speed"));
        assert_eq!(fields[SOON_OFFSET].0, "path_gap_1s");
        assert_eq!(fields[SOON_OFFSET + SOON_HORIZONS - 1].0, "path_gap_2s");
        layout.path = false;
        assert_eq!(Shield::of(&layout), None);
    }
}
