//! Motion rules every stage that writes or reads a track's rows must agree on: the edge's
//! exporter, its offline `track` command and the trainer's `prepare` derive a row's heading here,
//! so the same row gets the same heading everywhere.

/// Slowest speed (m/s) at which a track's velocity gives its heading; slower, the heading of
/// the last faster row is held (a standing agent's velocity direction is noise).
pub const MIN_HEADING_SPEED: f64 = 0.5;

/// The heading (rad) of one track along its rows, in order: the velocity's direction while the
/// track moves faster than [`MIN_HEADING_SPEED`], held while it is slower; before it first
/// moves, `initial` (offline, the first moving heading; online, none is known yet: 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingHold {
    last: Option<f64>,
}

impl HeadingHold {
    /// A track whose rows start now, with the heading to use until it first moves.
    pub fn new(initial: Option<f64>) -> Self {
        Self { last: initial }
    }

    /// The heading of a velocity's direction, if the velocity is fast enough to have one.
    pub fn moving(vx: f64, vy: f64) -> Option<f64> {
        (vx.is_finite() && vy.is_finite() && vx.hypot(vy) > MIN_HEADING_SPEED).then(|| vy.atan2(vx))
    }

    /// The heading of the next row, whose velocity is (`vx`, `vy`) m/s.
    pub fn update(&mut self, vx: f64, vy: f64) -> f64 {
        if let Some(h) = Self::moving(vx, vy) {
            self.last = Some(h);
        }
        self.last.unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_heading_follows_the_velocity_and_is_held_while_standing() {
        let mut h = HeadingHold::new(None);
        assert_eq!(h.update(0.0, 0.0), 0.0, "online, nothing known before the track moves");
        assert!((h.update(0.0, 2.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((h.update(0.3, 0.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "held below 0.5 m/s");
        assert!((h.update(f64::NAN, 3.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "NaN has no heading");
        assert_eq!(h.update(-1.0, 0.0), std::f64::consts::PI);
        // offline, the first moving heading is known before the track moves
        assert_eq!(HeadingHold::new(Some(1.5)).update(0.0, 0.0), 1.5);
        assert_eq!(HeadingHold::moving(0.5, 0.0), None, "exactly the threshold is standing");
        assert!(HeadingHold::moving(0.51, 0.0).is_some());
    }
}
