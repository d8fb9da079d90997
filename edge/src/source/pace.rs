//! Choosing which frames to process at a target rate, from their timestamps.
//!
//! Policy: a frame is kept when its timestamp reaches the next due time; the due time then moves
//! one period on. A source faster than the rate has its surplus frames skipped (and counted),
//! evenly; a source at or below the rate has every frame kept. After a gap longer than a period
//! (a stall, a seek) the schedule restarts from the frame after the gap instead of keeping a
//! burst of frames to catch up.

/// The processing rate of the edge pipeline by default (the tracker's 15 Hz).
pub const DEFAULT_RATE_HZ: f64 = 15.0;

/// Timestamp slack in milliseconds, so a 30 fps source at 15 Hz keeps exactly every other frame
/// despite rounded timestamps.
pub const DUE_SLACK_MS: f64 = 0.5;

/// Decides frame by frame whether a frame is due at the target rate.
#[derive(Debug, Clone, PartialEq)]
pub struct RatePacer {
    period_ms: f64,
    next_due_ms: Option<f64>,
    kept: u64,
    skipped: u64,
}

impl RatePacer {
    /// A pacer for `rate_hz` frames per second; `None` unless the rate is finite and positive.
    pub fn new(rate_hz: f64) -> Option<Self> {
        (rate_hz.is_finite() && rate_hz > 0.0).then(|| Self {
            period_ms: 1000.0 / rate_hz,
            next_due_ms: None,
            kept: 0,
            skipped: 0,
        })
    }

    /// Whether the frame with this timestamp is to be processed (counts it either way).
    pub fn admit(&mut self, timestamp_ms: f64) -> bool {
        let due = match self.next_due_ms {
            None => timestamp_ms,
            Some(d) if timestamp_ms >= d + self.period_ms => timestamp_ms, // a gap: restart
            Some(d) => d,
        };
        if timestamp_ms + DUE_SLACK_MS >= due {
            self.kept += 1;
            self.next_due_ms = Some(due + self.period_ms);
            true
        } else {
            self.skipped += 1;
            false
        }
    }

    /// Frames kept so far.
    pub fn kept(&self) -> u64 {
        self.kept
    }

    /// Frames skipped so far (the source was faster than the rate).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kept(rate: f64, fps: f64, frames: u32) -> Vec<u32> {
        let mut p = RatePacer::new(rate).unwrap();
        (0..frames).filter(|&i| p.admit(f64::from(i) * 1000.0 / fps)).collect()
    }

    #[test]
    fn a_faster_source_is_thinned_evenly_to_the_rate() {
        assert_eq!(kept(15.0, 30.0, 10), vec![0, 2, 4, 6, 8]);
        let k = kept(15.0, 25.0, 250); // 10 s
        assert_eq!(k.len(), 150);
        // Gaps of 1 or 2 source frames (40 or 80 ms), never more.
        assert!(k.windows(2).all(|w| (1..=2).contains(&(w[1] - w[0]))));
        let mut p = RatePacer::new(15.0).unwrap();
        (0..25).for_each(|i| {
            p.admit(f64::from(i) * 40.0);
        });
        assert_eq!((p.kept(), p.skipped()), (15, 10));
    }

    #[test]
    fn a_slower_source_keeps_every_frame() {
        assert_eq!(kept(15.0, 12.5, 20).len(), 20);
        assert_eq!(kept(15.0, 15.0, 30).len(), 30);
    }

    #[test]
    fn a_gap_restarts_the_schedule_without_a_burst() {
        let mut p = RatePacer::new(10.0).unwrap();
        assert!(p.admit(0.0));
        assert!(p.admit(100.0));
        // 1 s of nothing, then frames every 20 ms: one kept, then one per 100 ms again.
        let after: Vec<bool> = (0..11).map(|i| p.admit(1100.0 + f64::from(i) * 20.0)).collect();
        assert_eq!(after.iter().filter(|&&k| k).count(), 3, "{after:?}");
        assert!(after[0] && after[5] && after[10]);
    }

    #[test]
    fn invalid_rates_are_refused() {
        assert!(RatePacer::new(0.0).is_none());
        assert!(RatePacer::new(-1.0).is_none());
        assert!(RatePacer::new(f64::NAN).is_none());
    }
}
