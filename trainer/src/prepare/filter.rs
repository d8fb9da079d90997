//! Smoothing and resampling of kept trajectories; both recompute vx, vy and psi_rad from the new
//! positions.

use serde::Serialize;
use vibe_shared::motion::{centred_velocities, held_headings};
use vibe_shared::TrajectoryPoint;

/// How positions are smoothed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Smoothing {
    /// Positions as recorded (vx, vy, psi_rad too).
    None,
    /// Centred moving average over `window` rows (odd; shrinks symmetrically at the ends).
    MovingAverage {
        /// Rows in the window (odd, ≥ 3).
        window: usize,
    },
    /// Savitzky–Golay: a centred least-squares quadratic over `window` rows (odd; the window
    /// shrinks symmetrically at the ends, where three points are kept as they are).
    SavitzkyGolay {
        /// Rows in the window (odd, ≥ 5).
        window: usize,
    },
}

impl Smoothing {
    /// Parse `none`, `ma:N` or `sg:N` (N rows, odd).
    pub fn parse(text: &str) -> Result<Self, String> {
        let t = text.trim();
        if t == "none" {
            return Ok(Smoothing::None);
        }
        let (kind, n) = t.split_once(':').ok_or_else(|| format!("expected none, ma:N or sg:N, got {t:?}"))?;
        let window: usize = n.trim().parse().map_err(|_| format!("window: not a whole number: {n:?}"))?;
        if window % 2 == 0 || !(3..=1001).contains(&window) {
            return Err(format!("window {window}: must be odd and between 3 and 1001"));
        }
        match kind.trim() {
            "ma" => Ok(Smoothing::MovingAverage { window }),
            "sg" if window >= 5 => Ok(Smoothing::SavitzkyGolay { window }),
            "sg" => Err("sg needs a window of at least 5 (3 points fit a quadratic exactly)".into()),
            k => Err(format!("unknown smoothing {k:?}: expected none, ma or sg")),
        }
    }
}

/// Weights of the centred Savitzky–Golay quadratic smoother of half-width `m` (2m + 1 rows).
fn savitzky_golay_weights(m: usize) -> Vec<f64> {
    let mf = m as f64;
    let norm = (2.0 * mf + 1.0) * (4.0 * mf * mf + 4.0 * mf - 3.0);
    (0..=2 * m)
        .map(|i| {
            let j = i as f64 - mf;
            (3.0 * (3.0 * mf * mf + 3.0 * mf - 1.0) - 15.0 * j * j) / norm
        })
        .collect()
}

/// Smooth one track's positions (rows sorted by frame, evenly spaced in time or nearly so) and
/// recompute its velocities and headings.
pub fn smooth(rows: &mut [TrajectoryPoint], how: Smoothing) {
    let half = match how {
        Smoothing::None => return,
        Smoothing::MovingAverage { window } | Smoothing::SavitzkyGolay { window } => window / 2,
    };
    let n = rows.len();
    let xy: Vec<(f64, f64)> = rows.iter().map(|p| (p.x, p.y)).collect();
    for (i, row) in rows.iter_mut().enumerate() {
        let m = half.min(i).min(n - 1 - i);
        let (x, y) = match how {
            Smoothing::SavitzkyGolay { .. } if m >= 2 => {
                let w = savitzky_golay_weights(m);
                w.iter().enumerate().fold((0.0, 0.0), |acc, (k, wk)| {
                    let q = xy[i + k - m];
                    (acc.0 + wk * q.0, acc.1 + wk * q.1)
                })
            }
            Smoothing::SavitzkyGolay { .. } => xy[i],
            _ => {
                let s = xy[i - m..=i + m].iter().fold((0.0, 0.0), |a, q| (a.0 + q.0, a.1 + q.1));
                let c = (2 * m + 1) as f64;
                (s.0 / c, s.1 / c)
            }
        };
        row.x = x;
        row.y = y;
    }
    recompute_motion(rows);
}

/// vx, vy from central differences of the positions over the timestamps (one-sided at the ends),
/// psi_rad from the velocity while moving, held while standing ([`held_headings`]; the rule is the
/// edge exporter's, so a row gets the same heading on both sides).
pub fn recompute_motion(rows: &mut [TrajectoryPoint]) {
    let xy: Vec<(f64, f64)> = rows.iter().map(|p| (p.x, p.y)).collect();
    let v = centred_velocities(&xy, 1, |a, b| (rows[b].timestamp_ms as f64 - rows[a].timestamp_ms as f64) / 1000.0);
    let Some(first) = rows.first() else { return };
    let headings = held_headings(&v, first.psi_rad);
    for ((row, q), psi) in rows.iter_mut().zip(v).zip(headings) {
        row.vx = q.0;
        row.vy = q.1;
        row.psi_rad = psi;
    }
}

/// Resample one track (rows sorted by frame) to `fps` by linear interpolation of the positions
/// at the instants k / fps (k whole) inside its time span; the new frame id is k and the
/// timestamp is k / fps in milliseconds, rounded. Velocities and headings are recomputed.
pub fn resample(rows: &[TrajectoryPoint], fps: f64) -> Vec<TrajectoryPoint> {
    let (Some(first), Some(last)) = (rows.first(), rows.last()) else { return Vec::new() };
    let dt_ms = 1000.0 / fps;
    let k0 = (first.timestamp_ms as f64 / dt_ms).ceil() as i64;
    let k1 = (last.timestamp_ms as f64 / dt_ms).floor() as i64;
    let mut out = Vec::new();
    let mut j = 0;
    for k in k0.max(0)..=k1 {
        let t = k as f64 * dt_ms;
        while j + 1 < rows.len() && (rows[j + 1].timestamp_ms as f64) < t {
            j += 1;
        }
        let a = &rows[j];
        let b = rows.get(j + 1).unwrap_or(a);
        let span = b.timestamp_ms as f64 - a.timestamp_ms as f64;
        let u = if span > 0.0 { ((t - a.timestamp_ms as f64) / span).clamp(0.0, 1.0) } else { 0.0 };
        let Ok(frame_id) = u32::try_from(k) else { break };
        out.push(TrajectoryPoint {
            frame_id,
            timestamp_ms: t.round() as i64,
            x: a.x + u * (b.x - a.x),
            y: a.y + u * (b.y - a.y),
            ..*a
        });
    }
    recompute_motion(&mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibe_shared::RoadUserClass;

    fn track(f: impl Fn(f64) -> (f64, f64), n: u32, fps: f64) -> Vec<TrajectoryPoint> {
        (0..n)
            .map(|i| {
                let t = i as f64 / fps;
                let (x, y) = f(t);
                TrajectoryPoint {
                    track_id: 1,
                    frame_id: i,
                    timestamp_ms: (t * 1000.0).round() as i64,
                    agent_type: RoadUserClass::Car,
                    x,
                    y,
                    vx: 0.0,
                    vy: 0.0,
                    psi_rad: 0.0,
                    length: 4.5,
                    width: 1.8,
                }
            })
            .collect()
    }

    #[test]
    fn smoothers_keep_lines_and_sg_keeps_parabolas() {
        let line = track(|t| (10.0 * t, 2.0), 30, 10.0);
        for how in [Smoothing::MovingAverage { window: 5 }, Smoothing::SavitzkyGolay { window: 7 }] {
            let mut r = line.clone();
            smooth(&mut r, how);
            for (a, b) in r.iter().zip(&line) {
                assert!((a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9, "{how:?}");
            }
            assert!((r[10].vx - 10.0).abs() < 1e-6 && r[10].vy.abs() < 1e-9 && r[10].psi_rad.abs() < 1e-9);
        }
        let parabola = track(|t| (t * t, 0.0), 30, 10.0);
        let mut r = parabola.clone();
        smooth(&mut r, Smoothing::SavitzkyGolay { window: 9 });
        assert!(r.iter().zip(&parabola).all(|(a, b)| (a.x - b.x).abs() < 1e-9));
        let mut r = parabola.clone();
        smooth(&mut r, Smoothing::MovingAverage { window: 9 });
        assert!((r[15].x - parabola[15].x).abs() > 1e-3, "a moving average bends a parabola");
        let w = savitzky_golay_weights(3);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn smoothing_reduces_noise() {
        let mut rng = vibe_shared::rng::SplitMix64::new(9);
        let clean = track(|t| (8.0 * t, 0.0), 200, 15.0);
        let mut noisy = clean.clone();
        for p in &mut noisy {
            p.x += 0.1 * rng.normal();
        }
        let err = |r: &[TrajectoryPoint]| r.iter().zip(&clean).map(|(a, b)| (a.x - b.x).powi(2)).sum::<f64>();
        let before = err(&noisy);
        smooth(&mut noisy, Smoothing::SavitzkyGolay { window: 9 });
        assert!(err(&noisy) < 0.5 * before, "{} vs {before}", err(&noisy));
    }

    #[test]
    fn resampling_15_to_10_hz() {
        let r = track(|t| (3.0 * t, 1.0), 46, 15.0); // 0 .. 3 s
        let out = resample(&r, 10.0);
        assert_eq!(out.len(), 31);
        assert_eq!((out[0].frame_id, out[30].frame_id, out[30].timestamp_ms), (0, 30, 3000));
        for p in &out {
            assert!((p.x - 3.0 * p.timestamp_ms as f64 / 1000.0).abs() < 0.01, "{p:?}");
            assert!((p.vx - 3.0).abs() < 0.05, "{p:?}");
        }
        assert!(resample(&[], 10.0).is_empty());
    }

    #[test]
    fn smoothing_parses() {
        assert_eq!(Smoothing::parse("none"), Ok(Smoothing::None));
        assert_eq!(Smoothing::parse("ma:5"), Ok(Smoothing::MovingAverage { window: 5 }));
        assert_eq!(Smoothing::parse("sg:9"), Ok(Smoothing::SavitzkyGolay { window: 9 }));
        assert!(Smoothing::parse("sg:3").is_err());
        assert!(Smoothing::parse("ma:4").is_err());
        assert!(Smoothing::parse("gauss:5").is_err());
        assert!(Smoothing::parse("5").is_err());
    }
}
