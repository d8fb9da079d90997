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

/// The velocities (m/s) of one track's positions `xy` (rows in time order) by centred
/// differences over ±`half` rows (at least one): the window shrinks at the ends, and the first
/// and last rows take a one-sided difference over up to `half` rows. `span_s(a, b)` is the time
/// from row `a` to row `b` in seconds; a non-positive span gives a zero velocity. Fewer than
/// two rows have no velocity: empty.
pub fn centred_velocities(xy: &[(f64, f64)], half: usize, span_s: impl Fn(usize, usize) -> f64) -> Vec<(f64, f64)> {
    let n = xy.len();
    if n < 2 {
        return Vec::new();
    }
    let half = half.max(1);
    (0..n)
        .map(|i| {
            let m = half.min(i).min(n - 1 - i);
            let (a, b) = match (m, i) {
                (0, 0) => (0, half.min(n - 1)),
                (0, _) => (i - half.min(i), i),
                _ => (i - m, i + m),
            };
            let dt = span_s(a, b);
            if dt > 0.0 {
                ((xy[b].0 - xy[a].0) / dt, (xy[b].1 - xy[a].1) / dt)
            } else {
                (0.0, 0.0)
            }
        })
        .collect()
}

/// The headings of one track's rows from their velocities `v`, by [`HeadingHold`] from the
/// track's first moving heading (offline, it is known before the track moves); `standing` for a
/// track that never moves.
pub fn held_headings(v: &[(f64, f64)], standing: f64) -> Vec<f64> {
    let first = v.iter().find_map(|q| HeadingHold::moving(q.0, q.1)).unwrap_or(standing);
    let mut heading = HeadingHold::new(Some(first));
    v.iter().map(|q| heading.update(q.0, q.1)).collect()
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

    #[test]
    fn centred_velocities_shrink_at_the_ends_and_headings_hold_from_the_first_move() {
        // x = t² at 1 s steps: centred differences are exact for a quadratic (2t)
        let xy: Vec<(f64, f64)> = (0..6).map(|t| ((t * t) as f64, 0.0)).collect();
        let v = centred_velocities(&xy, 2, |a, b| (b - a) as f64);
        assert_eq!(v.iter().map(|q| q.0).collect::<Vec<_>>(), [2.0, 2.0, 4.0, 6.0, 8.0, 8.0]);
        let v1 = centred_velocities(&xy, 1, |a, b| (b - a) as f64);
        assert_eq!(v1.iter().map(|q| q.0).collect::<Vec<_>>(), [1.0, 2.0, 4.0, 6.0, 8.0, 9.0]);
        assert_eq!(centred_velocities(&xy, 1, |_, _| 0.0)[3], (0.0, 0.0), "no time: no velocity");
        assert!(centred_velocities(&xy[..1], 3, |_, _| 1.0).is_empty());
        let h = held_headings(&[(0.0, 0.0), (0.0, 2.0), (0.1, 0.0)], 1.0);
        assert_eq!(h, [std::f64::consts::FRAC_PI_2; 3], "held before and after the move");
        assert_eq!(held_headings(&[(0.0, 0.0); 2], 1.0), [1.0, 1.0]);
    }
}
