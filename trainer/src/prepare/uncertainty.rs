//! The edge's uncertainty columns ([`UNCERTAINTY_COLUMNS`]: `pos_sigma_m`, the ground position's
//! 1-σ in metres, empty where the tracker does not know it; `observed`, 1 for a row matched to a
//! detection and 0 for one filled in by interpolation) through `prepare`: read from the inputs
//! that have them, written beside every kept row, and the rows above `--max-sigma` cut out.
//!
//! Cutting: a track's rows whose σ is above the limit are removed, which leaves the track in
//! runs of consecutive kept rows. The first run keeps the track's id; each later run becomes a
//! track of its own with a fresh id (past every id of its file), since a gap in the middle of
//! one id is what the simulator refuses. A run of a single row is dropped and reported
//! (`uncertain`), as is a track with no row under the limit. Rows with no σ are kept.

use super::checks::Reason;
use super::Track;
use anyhow::{bail, Result};
use std::collections::HashMap;
use std::path::Path;
use vibe_shared::formats::trajectory::{SigmaField, TrajectoryTable, UNCERTAINTY_COLUMNS};

/// One row's uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowUncertainty {
    /// The position's 1-σ, metres (`None`: unknown).
    pub sigma_m: Option<f64>,
    /// Matched to a detection (`false`: filled in).
    pub observed: bool,
}

/// The uncertainty of every row of one recording, by (track id, frame).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Uncertainty {
    rows: HashMap<(u32, u32), RowUncertainty>,
}

impl Uncertainty {
    /// The columns of `table` read from `path` (`None` when it lacks either column). A bad value
    /// is an error naming the file, the row's track and frame, and the column.
    pub fn of_table(table: &TrajectoryTable, path: &Path) -> Result<Option<Self>> {
        let at = |name: &str| table.extra_columns.iter().position(|c| c == name);
        let (Some(si), Some(oi)) = (at(UNCERTAINTY_COLUMNS[0]), at(UNCERTAINTY_COLUMNS[1])) else {
            return Ok(None);
        };
        let mut rows = HashMap::with_capacity(table.rows.len());
        for r in &table.rows {
            let p = &r.point;
            let field = |i: usize| r.extra.get(i).map_or("", |s| s.trim());
            let here = |col: &str, v: &str, want: &str| {
                anyhow::anyhow!(
                    "{}: track {} frame {}: field `{col}`: {v:?} is not {want}",
                    path.display(),
                    p.track_id,
                    p.frame_id
                )
            };
            let s = field(si);
            let sigma_m = if s.is_empty() {
                None
            } else {
                match s.parse::<f64>() {
                    Ok(v) if v.is_finite() && v >= 0.0 => Some(v),
                    _ => return Err(here(UNCERTAINTY_COLUMNS[0], s, "a finite number of metres ≥ 0, or empty")),
                }
            };
            let observed = match field(oi) {
                "1" | "true" => true,
                "0" | "false" => false,
                o => return Err(here(UNCERTAINTY_COLUMNS[1], o, "1 or 0")),
            };
            rows.insert((p.track_id, p.frame_id), RowUncertainty { sigma_m, observed });
        }
        Ok(Some(Self { rows }))
    }

    /// The uncertainty of track `id`'s row at `frame`.
    pub fn get(&self, id: u32, frame: u32) -> Option<RowUncertainty> {
        self.rows.get(&(id, frame)).copied()
    }

    /// The median position 1-σ over `rows` (one track's), where recorded.
    pub fn median_sigma(&self, rows: &[vibe_shared::TrajectoryPoint]) -> Option<f64> {
        let mut s: Vec<f64> = rows.iter().filter_map(|p| self.get(p.track_id, p.frame_id)?.sigma_m).collect();
        s.sort_by(f64::total_cmp);
        s.get(s.len() / 2).copied()
    }

    /// The two column values of a row, as written: σ to the millimetre (empty when unknown or
    /// not recorded) and `observed` (1 when not recorded: the row came without the columns).
    pub fn columns(&self, id: u32, frame: u32) -> [String; 2] {
        match self.get(id, frame) {
            Some(u) => [SigmaField(u.sigma_m).to_string(), u8::from(u.observed).to_string()],
            None => [String::new(), "1".into()],
        }
    }

    /// Cuts the rows above `max_sigma_m` out of `tracks` (see the module's notes); returns the
    /// pieces dropped with their reason and the number of rows cut.
    pub fn cut(&mut self, tracks: &mut Vec<Track>, max_sigma_m: f64) -> Result<(Vec<(Track, Reason)>, usize)> {
        if !(max_sigma_m.is_finite() && max_sigma_m > 0.0) {
            bail!("max_sigma_m = {max_sigma_m}: must be a positive number of metres");
        }
        let mut next = tracks.iter().map(|t| t.key).max().unwrap_or(0);
        let mut out = Vec::with_capacity(tracks.len());
        let mut dropped = Vec::new();
        let mut cut_rows = 0usize;
        for t in tracks.drain(..) {
            let above = |p: &vibe_shared::TrajectoryPoint| {
                self.get(t.key, p.frame_id).and_then(|u| u.sigma_m).filter(|&s| s > max_sigma_m)
            };
            // one pass: the runs of rows under the limit, and the largest σ above it
            let mut runs: Vec<Vec<vibe_shared::TrajectoryPoint>> = Vec::new();
            let mut run = Vec::new();
            let mut worst: Option<(u32, f64)> = None;
            for p in &t.rows {
                match above(p) {
                    Some(s) => {
                        worst = worst.filter(|w| w.1 >= s).or(Some((p.frame_id, s)));
                        if !run.is_empty() {
                            runs.push(std::mem::take(&mut run));
                        }
                    }
                    None => run.push(*p),
                }
            }
            let Some((frame, sigma_m)) = worst else {
                out.push(t);
                continue;
            };
            if !run.is_empty() {
                runs.push(run);
            }
            cut_rows += t.rows.len() - runs.iter().map(Vec::len).sum::<usize>();
            let mut first = true;
            for rows in runs {
                if rows.len() < 2 {
                    dropped.push((Track { key: t.key, rows }, Reason::Uncertain { frame, sigma_m }));
                    continue;
                }
                let key = if first {
                    t.key
                } else {
                    next = next.checked_add(1).ok_or_else(|| anyhow::anyhow!("track ids run out above {next}"))?;
                    for p in &rows {
                        if let Some(u) = self.get(t.key, p.frame_id) {
                            self.rows.insert((next, p.frame_id), u);
                        }
                    }
                    next
                };
                first = false;
                let rows = rows.into_iter().map(|p| vibe_shared::TrajectoryPoint { track_id: key, ..p }).collect();
                out.push(Track { key, rows });
            }
            if first {
                // nothing of it under the limit
                dropped.push((Track { key: t.key, rows: t.rows.clone() }, Reason::Uncertain { frame, sigma_m }));
            }
        }
        out.sort_by_key(|t| t.key);
        *tracks = out;
        Ok((dropped, cut_rows))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibe_shared::formats::trajectory::parse_trajectories;

    fn table(sigmas: &[&str]) -> String {
        let mut s = String::from(
            "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width,pos_sigma_m,observed\n",
        );
        for (f, sg) in sigmas.iter().enumerate() {
            s += &format!("7,{},{},car,{},0,15,0,0,4.5,1.8,{sg},{}\n", f + 1, f * 67, f, u8::from(f != 2));
        }
        s
    }

    #[test]
    fn columns_are_read_and_bad_values_named() {
        let p = Path::new("t.csv");
        let t = parse_trajectories(&table(&["0.2", "", "0.3"]), p).unwrap();
        let u = Uncertainty::of_table(&t, p).unwrap().unwrap();
        assert_eq!(u.get(7, 1), Some(RowUncertainty { sigma_m: Some(0.2), observed: true }));
        assert_eq!(u.get(7, 2), Some(RowUncertainty { sigma_m: None, observed: true }));
        assert_eq!(u.get(7, 3).map(|r| r.observed), Some(false));
        assert_eq!(u.columns(7, 3), ["0.300".to_string(), "0".into()]);
        for bad in ["-1", "nan", "x"] {
            let t = parse_trajectories(&table(&["0.2", bad]), p).unwrap();
            let e = Uncertainty::of_table(&t, p).unwrap_err().to_string();
            assert!(e.contains("t.csv: track 7 frame 2: field `pos_sigma_m`"), "{e}");
        }
        let plain =
            "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n7,1,0,car,0,0,0,0,0,4,2\n";
        assert_eq!(Uncertainty::of_table(&parse_trajectories(plain, p).unwrap(), p).unwrap(), None);
    }

    #[test]
    fn rows_above_the_limit_split_the_track_and_single_rows_are_dropped() {
        let p = Path::new("t.csv");
        // rows 1-3 ok, 4 above, 5 ok alone, 6 above, 7-9 ok
        let t = parse_trajectories(&table(&["0.1", "0.1", "", "0.9", "0.1", "0.8", "0.1", "0.2", "0.1"]), p).unwrap();
        let mut u = Uncertainty::of_table(&t, p).unwrap().unwrap();
        let mut tracks = super::super::tracks_of(t.rows.iter().map(|r| r.point));
        let (dropped, cut) = u.cut(&mut tracks, 0.5).unwrap();
        assert_eq!(cut, 2);
        assert_eq!(tracks.len(), 2);
        assert_eq!((tracks[0].key, tracks[0].rows.len()), (7, 3));
        assert_eq!((tracks[1].key, tracks[1].rows.iter().map(|p| p.frame_id).collect::<Vec<_>>()), (8, vec![7, 8, 9]));
        assert!(tracks[1].rows.iter().all(|p| p.track_id == 8));
        assert_eq!(u.columns(8, 8), ["0.200".to_string(), "1".into()]);
        assert_eq!(dropped.len(), 1);
        assert_eq!(dropped[0].1, Reason::Uncertain { frame: 4, sigma_m: 0.9 });
        assert_eq!(dropped[0].0.rows.len(), 1);
        // nothing under the limit: the whole track is reported
        let t = parse_trajectories(&table(&["0.9", "0.8"]), p).unwrap();
        let mut u = Uncertainty::of_table(&t, p).unwrap().unwrap();
        let mut tracks = super::super::tracks_of(t.rows.iter().map(|r| r.point));
        let (dropped, cut) = u.cut(&mut tracks, 0.5).unwrap();
        assert!(tracks.is_empty());
        assert_eq!((cut, dropped.len()), (2, 1));
        assert!(u.cut(&mut tracks, f64::NAN).is_err());
    }
}
