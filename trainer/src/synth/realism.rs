//! The expert's realism sanity check: speed and time-gap distributions of a trajectory set, as a
//! small Markdown table (and a PNG of the two histograms).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use vibe_shared::{GroundPoint, RoadUserClass, TrajectoryPoint};

/// Quantiles reported for each distribution.
pub const QUANTILES: [f64; 5] = [0.05, 0.25, 0.5, 0.75, 0.95];

/// A distribution summarised: sample count, mean and [`QUANTILES`].
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Number of samples.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Values at [`QUANTILES`].
    pub quantiles: [f64; 5],
}

/// The summary of `values` (`None` when empty).
pub fn summarise(values: &[f64]) -> Option<Summary> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    Some(Summary { n: v.len(), mean: v.iter().sum::<f64>() / v.len() as f64, quantiles: QUANTILES.map(q) })
}

/// Speeds (m/s) of every row of class `class`.
pub fn speeds(points: &[TrajectoryPoint], class: RoadUserClass) -> Vec<f64> {
    points.iter().filter(|p| p.agent_type == class).map(|p| p.vx.hypot(p.vy)).collect()
}

/// Longitudinal accelerations (m/s²) of class `class`: the change of speed between consecutive
/// frames of a track over the time between them.
pub fn accelerations(points: &[TrajectoryPoint], class: RoadUserClass) -> Vec<f64> {
    let mut rows: Vec<&TrajectoryPoint> = points.iter().filter(|p| p.agent_type == class).collect();
    rows.sort_by_key(|p| (p.track_id, p.frame_id));
    rows.windows(2)
        .filter(|w| w[0].track_id == w[1].track_id && w[1].timestamp_ms > w[0].timestamp_ms)
        .map(|w| {
            let dt = (w[1].timestamp_ms - w[0].timestamp_ms) as f64 / 1000.0;
            (w[1].vx.hypot(w[1].vy) - w[0].vx.hypot(w[0].vy)) / dt
        })
        .collect()
}

/// Seconds between consecutive vehicles crossing the line from `a` to `b` (in either direction):
/// the time gaps of the traffic stream there.
pub fn time_gaps(points: &[TrajectoryPoint], a: GroundPoint, b: GroundPoint) -> Vec<f64> {
    let mut tracks: BTreeMap<u32, Vec<&TrajectoryPoint>> = BTreeMap::new();
    for p in points.iter().filter(|p| p.agent_type.is_vehicle()) {
        tracks.entry(p.track_id).or_default().push(p);
    }
    let side = |x: f64, y: f64| (b.x - a.x) * (y - a.y) - (b.y - a.y) * (x - a.x);
    let mut crossings = Vec::new();
    for t in tracks.values_mut() {
        t.sort_by_key(|p| p.frame_id);
        for w in t.windows(2) {
            let (s0, s1) = (side(w[0].x, w[0].y), side(w[1].x, w[1].y));
            if (s0 < 0.0) != (s1 < 0.0) {
                // on the segment, not just on its line
                let f = s0 / (s0 - s1);
                let (x, y) = (w[0].x + f * (w[1].x - w[0].x), w[0].y + f * (w[1].y - w[0].y));
                let u =
                    ((x - a.x) * (b.x - a.x) + (y - a.y) * (b.y - a.y)) / ((b.x - a.x).powi(2) + (b.y - a.y).powi(2));
                if (0.0..=1.0).contains(&u) {
                    let t0 = w[0].timestamp_ms as f64;
                    crossings.push((t0 + f * (w[1].timestamp_ms as f64 - t0)) / 1000.0);
                    break;
                }
            }
        }
    }
    crossings.sort_by(f64::total_cmp);
    crossings.windows(2).map(|w| w[1] - w[0]).collect()
}

/// A Markdown table of named distributions (unit in the name), one row each.
pub fn table(rows: &[(&str, Option<Summary>)]) -> String {
    let mut out =
        String::from("| distribution | n | mean | p5 | p25 | p50 | p75 | p95 |\n|---|---|---|---|---|---|---|---|\n");
    for (name, s) in rows {
        match s {
            None => {
                let _ = writeln!(out, "| {name} | 0 | – | – | – | – | – | – |");
            }
            Some(s) => {
                let q = s.quantiles;
                let _ = writeln!(
                    out,
                    "| {name} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
                    s.n, s.mean, q[0], q[1], q[2], q[3], q[4]
                );
            }
        }
    }
    out
}

/// Counts of `values` in `bins` equal bins over `[lo, hi)` (values outside are left out).
pub fn histogram(values: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<usize> {
    let mut h = vec![0; bins];
    if bins == 0 || hi <= lo {
        return h;
    }
    for &v in values {
        if v >= lo && v < hi {
            let k = (((v - lo) / (hi - lo)) * bins as f64) as usize;
            h[k.min(bins - 1)] += 1;
        }
    }
    h
}

/// One panel of [`draw_histograms`]: title, samples, and the range and bin count shown.
#[derive(Debug, Clone, Copy)]
pub struct Panel<'a> {
    /// Title (with the unit).
    pub title: &'a str,
    /// The samples.
    pub values: &'a [f64],
    /// Smallest value shown.
    pub lo: f64,
    /// Largest value shown.
    pub hi: f64,
    /// Number of bins.
    pub bins: usize,
}

/// Draws the panels side by side as histograms (fraction of samples per bin) into a PNG of
/// 450 × 360 pixels per panel; text needs the system font (see `calibrate::map`).
pub fn draw_histograms(path: &std::path::Path, panels: &[Panel<'_>]) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("{}: {e}", path.display());
    let text = crate::calibrate::map::font_available();
    let width = 450 * panels.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, 360)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    for (area, p) in root.split_evenly((1, panels.len().max(1))).iter().zip(panels) {
        let h = histogram(p.values, p.lo, p.hi, p.bins);
        let total = p.values.len().max(1) as f64;
        let top = h.iter().map(|&c| c as f64 / total).fold(0.0, f64::max).max(1e-3) * 1.1;
        let mut b = ChartBuilder::on(area);
        b.margin(12);
        if text {
            b.caption(format!("{} (n = {})", p.title, p.values.len()), ("sans-serif", 16))
                .x_label_area_size(30)
                .y_label_area_size(45);
        }
        let mut chart = b.build_cartesian_2d(p.lo..p.hi, 0.0..top).map_err(|e| err(&e))?;
        if text {
            chart.configure_mesh().y_desc("fraction").draw().map_err(|e| err(&e))?;
        }
        let w = (p.hi - p.lo) / p.bins.max(1) as f64;
        chart
            .draw_series(h.iter().enumerate().map(|(k, &c)| {
                let x = p.lo + k as f64 * w;
                Rectangle::new([(x, 0.0), (x + 0.9 * w, c as f64 / total)], BLUE.mix(0.6).filled())
            }))
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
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
            vx: 3.0,
            vy: 4.0,
            psi_rad: 0.0,
            length: 4.5,
            width: 1.8,
        }
    }

    #[test]
    fn summaries_gaps_and_histograms() {
        let s = summarise(&[3.0, 1.0, 2.0, f64::NAN]).unwrap();
        assert_eq!((s.n, s.mean, s.quantiles[2]), (3, 2.0, 2.0));
        assert!(summarise(&[]).is_none());
        // car 1 crosses x = 0 between frames 1 and 2 (at 0.15 s), car 2 between 11 and 12
        let pts = vec![pt(1, 1, -1.0), pt(1, 2, 1.0), pt(2, 11, -1.0), pt(2, 12, 1.0), pt(3, 1, 5.0), pt(3, 2, 6.0)];
        let g = time_gaps(&pts, GroundPoint::new(0.0, -1.0), GroundPoint::new(0.0, 1.0));
        assert_eq!(g.len(), 1);
        assert!((g[0] - 1.0).abs() < 1e-9);
        assert_eq!(speeds(&pts, RoadUserClass::Car)[0], 5.0);
        assert_eq!(accelerations(&pts, RoadUserClass::Car), vec![0.0; 3]);
        assert_eq!(histogram(&[0.0, 0.5, 1.0, 9.9, 10.0], 0.0, 10.0, 10), vec![2, 1, 0, 0, 0, 0, 0, 0, 0, 1]);
        assert!(table(&[("speed (m/s)", Some(s)), ("gap (s)", None)]).contains("| gap (s) | 0 |"));
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("h.png");
        let v = [1.0, 2.0, 2.5];
        draw_histograms(&png, &[Panel { title: "x", values: &v, lo: 0.0, hi: 3.0, bins: 3 }]).unwrap();
        assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    }
}
