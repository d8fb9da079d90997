//! What scoring a sequence produces: additive [`Counts`] (so sequences combine by summing, as
//! motmetrics' overall row and TrackEval's combined sequences do) and the [`Metrics`] derived
//! from them.

use super::hota::ALPHAS;
use serde::{Deserialize, Serialize};

/// HOTA's additive quantities, one per α.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct HotaCounts {
    /// True positives.
    pub tp: [u64; ALPHAS],
    /// False negatives.
    #[serde(rename = "fn")]
    pub fn_: [u64; ALPHAS],
    /// False positives.
    pub fp: [u64; ALPHAS],
    /// Σ similarity of the true positives (LocA × TP).
    pub loc_sum: [f64; ALPHAS],
    /// Σ over true positives of their pair's association IoU (AssA × TP).
    pub ass_sum: [f64; ALPHAS],
    /// Σ over true positives of their pair's association recall (AssRe × TP).
    pub ass_re_sum: [f64; ALPHAS],
    /// Σ over true positives of their pair's association precision (AssPr × TP).
    pub ass_pr_sum: [f64; ALPHAS],
}

/// Everything counted while scoring, in py-motmetrics' names; all of it adds up over sequences.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    /// Frames in which the ground truth or the tracker has a row.
    pub num_frames: usize,
    /// Ground-truth boxes (object appearances) over all frames.
    pub num_objects: usize,
    /// Hypothesis boxes over all frames.
    pub num_predictions: usize,
    /// Distinct ground-truth ids.
    pub num_unique_objects: usize,
    /// Distinct tracker ids (NT).
    pub num_unique_tracks: usize,
    /// Matches that are not switches.
    pub num_matches: usize,
    /// Matches whose hypothesis differs from the object's previous one (ID switches).
    pub num_switches: usize,
    /// Matches whose object differs from the hypothesis's previous one.
    pub num_transfer: usize,
    /// Switches to a hypothesis never matched before.
    pub num_ascend: usize,
    /// Transfers to an object never matched before.
    pub num_migrate: usize,
    /// Hypotheses matched to no object (FP).
    pub num_false_positives: usize,
    /// Objects matched to no hypothesis (FN).
    pub num_misses: usize,
    /// Times an object was tracked again after being lost.
    pub num_fragmentations: usize,
    /// Objects tracked in at least 80 % of their frames.
    pub mostly_tracked: usize,
    /// Objects tracked in 20 % to 80 % of their frames.
    pub partially_tracked: usize,
    /// Objects tracked in less than 20 % of their frames.
    pub mostly_lost: usize,
    /// Σ distance over matches and switches (1 − IoU, or metres).
    pub total_distance: f64,
    /// Identity true positives after the global id matching.
    pub idtp: usize,
    /// HOTA's counts.
    pub hota: HotaCounts,
}

impl Counts {
    /// Adds another sequence's counts to these.
    pub fn add(&mut self, other: &Counts) {
        let sum = |a: &mut usize, b: usize| *a += b;
        sum(&mut self.num_frames, other.num_frames);
        sum(&mut self.num_objects, other.num_objects);
        sum(&mut self.num_predictions, other.num_predictions);
        sum(&mut self.num_unique_objects, other.num_unique_objects);
        sum(&mut self.num_unique_tracks, other.num_unique_tracks);
        sum(&mut self.num_matches, other.num_matches);
        sum(&mut self.num_switches, other.num_switches);
        sum(&mut self.num_transfer, other.num_transfer);
        sum(&mut self.num_ascend, other.num_ascend);
        sum(&mut self.num_migrate, other.num_migrate);
        sum(&mut self.num_false_positives, other.num_false_positives);
        sum(&mut self.num_misses, other.num_misses);
        sum(&mut self.num_fragmentations, other.num_fragmentations);
        sum(&mut self.mostly_tracked, other.mostly_tracked);
        sum(&mut self.partially_tracked, other.partially_tracked);
        sum(&mut self.mostly_lost, other.mostly_lost);
        sum(&mut self.idtp, other.idtp);
        self.total_distance += other.total_distance;
        let (h, o) = (&mut self.hota, &other.hota);
        for a in 0..ALPHAS {
            h.tp[a] += o.tp[a];
            h.fn_[a] += o.fn_[a];
            h.fp[a] += o.fp[a];
            h.loc_sum[a] += o.loc_sum[a];
            h.ass_sum[a] += o.ass_sum[a];
            h.ass_re_sum[a] += o.ass_re_sum[a];
            h.ass_pr_sum[a] += o.ass_pr_sum[a];
        }
    }

    /// The counts of several sequences together (the "OVERALL" row).
    pub fn merge<'a>(all: impl IntoIterator<Item = &'a Counts>) -> Counts {
        all.into_iter().fold(Counts::default(), |mut total, c| {
            total.add(c);
            total
        })
    }
}

/// The metrics of a sequence (or of several merged), in py-motmetrics' names where it has them.
/// Rates are fractions (0.62, not 62 %); a rate with a zero denominator is NaN or infinite, as in
/// motmetrics (`null` in JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Identity F1: 2 IDTP / (objects + hypotheses).
    pub idf1: f64,
    /// Identity precision: IDTP / (IDTP + IDFP).
    pub idp: f64,
    /// Identity recall: IDTP / (IDTP + IDFN).
    pub idr: f64,
    /// Detections / objects.
    pub recall: f64,
    /// Detections / (detections + false positives).
    pub precision: f64,
    /// Distinct ground-truth ids (GT).
    pub num_unique_objects: usize,
    /// MT.
    pub mostly_tracked: usize,
    /// PT.
    pub partially_tracked: usize,
    /// ML.
    pub mostly_lost: usize,
    /// FP.
    pub num_false_positives: usize,
    /// FN.
    pub num_misses: usize,
    /// ID switches.
    pub num_switches: usize,
    /// Fragmentations (FM).
    pub num_fragmentations: usize,
    /// 1 − (FN + ID switches + FP) / objects.
    pub mota: f64,
    /// Mean distance of the detections (1 − IoU in image space, metres on the ground).
    pub motp: f64,
    /// Transfers (IDt).
    pub num_transfer: usize,
    /// Ascends (IDa).
    pub num_ascend: usize,
    /// Migrates (IDm).
    pub num_migrate: usize,
    /// Distinct tracker ids (NT).
    pub num_unique_tracks: usize,
    /// HOTA: the mean over α of √(DetA_α · AssA_α).
    pub hota: f64,
    /// Detection accuracy, mean over α.
    pub deta: f64,
    /// Association accuracy, mean over α.
    pub assa: f64,
    /// Detection recall, mean over α.
    pub detre: f64,
    /// Detection precision, mean over α.
    pub detpr: f64,
    /// Association recall, mean over α.
    pub assre: f64,
    /// Association precision, mean over α.
    pub asspr: f64,
    /// Localisation accuracy (mean similarity of the true positives), mean over α.
    pub loca: f64,
    /// Frames scored.
    pub num_frames: usize,
    /// Ground-truth boxes.
    pub num_objects: usize,
    /// Hypothesis boxes.
    pub num_predictions: usize,
    /// Matches that are not switches.
    pub num_matches: usize,
    /// Matches plus switches.
    pub num_detections: usize,
    /// Identity true positives.
    pub idtp: usize,
    /// Identity false positives.
    pub idfp: usize,
    /// Identity false negatives.
    pub idfn: usize,
}

impl Metrics {
    /// The metrics of these counts (motmetrics' formulas; TrackEval's for HOTA).
    pub fn from_counts(c: &Counts) -> Self {
        let ratio = |a: usize, b: usize| a as f64 / b as f64;
        let num_detections = c.num_matches + c.num_switches;
        let idfn = c.num_objects.saturating_sub(c.idtp);
        let idfp = c.num_predictions.saturating_sub(c.idtp);
        let h = &c.hota;
        let at_least_one = |x: u64| (x as f64).max(1.0);
        let mean = |f: &dyn Fn(usize) -> f64| (0..ALPHAS).map(f).sum::<f64>() / ALPHAS as f64;
        let deta = |a: usize| h.tp[a] as f64 / at_least_one(h.tp[a] + h.fn_[a] + h.fp[a]);
        let assa = |a: usize| h.ass_sum[a] / at_least_one(h.tp[a]);
        Self {
            idf1: ratio(2 * c.idtp, c.num_objects + c.num_predictions),
            idp: ratio(c.idtp, c.idtp + idfp),
            idr: ratio(c.idtp, c.idtp + idfn),
            recall: ratio(num_detections, c.num_objects),
            precision: ratio(num_detections, c.num_false_positives + num_detections),
            num_unique_objects: c.num_unique_objects,
            mostly_tracked: c.mostly_tracked,
            partially_tracked: c.partially_tracked,
            mostly_lost: c.mostly_lost,
            num_false_positives: c.num_false_positives,
            num_misses: c.num_misses,
            num_switches: c.num_switches,
            num_fragmentations: c.num_fragmentations,
            mota: 1.0 - ratio(c.num_misses + c.num_switches + c.num_false_positives, c.num_objects),
            motp: c.total_distance / num_detections as f64,
            num_transfer: c.num_transfer,
            num_ascend: c.num_ascend,
            num_migrate: c.num_migrate,
            num_unique_tracks: c.num_unique_tracks,
            hota: mean(&|a| (deta(a) * assa(a)).sqrt()),
            deta: mean(&deta),
            assa: mean(&assa),
            detre: mean(&|a| h.tp[a] as f64 / at_least_one(h.tp[a] + h.fn_[a])),
            detpr: mean(&|a| h.tp[a] as f64 / at_least_one(h.tp[a] + h.fp[a])),
            assre: mean(&|a| h.ass_re_sum[a] / at_least_one(h.tp[a])),
            asspr: mean(&|a| h.ass_pr_sum[a] / at_least_one(h.tp[a])),
            loca: mean(&|a| h.loc_sum[a].max(1e-10) / (h.tp[a] as f64).max(1e-10)),
            num_frames: c.num_frames,
            num_objects: c.num_objects,
            num_predictions: c.num_predictions,
            num_matches: c.num_matches,
            num_detections,
            idtp: c.idtp,
            idfp,
            idfn,
        }
    }
}

/// How one column of the table shows a metric.
enum Cell {
    Percent(fn(&Metrics) -> f64),
    Decimal(fn(&Metrics) -> f64),
    Count(fn(&Metrics) -> usize),
}

/// The table's columns, MOTChallenge's abbreviations (as motmetrics renders them) then NT and HOTA.
const COLUMNS: [(&str, Cell); 22] = [
    ("IDF1", Cell::Percent(|m| m.idf1)),
    ("IDP", Cell::Percent(|m| m.idp)),
    ("IDR", Cell::Percent(|m| m.idr)),
    ("Rcll", Cell::Percent(|m| m.recall)),
    ("Prcn", Cell::Percent(|m| m.precision)),
    ("GT", Cell::Count(|m| m.num_unique_objects)),
    ("MT", Cell::Count(|m| m.mostly_tracked)),
    ("PT", Cell::Count(|m| m.partially_tracked)),
    ("ML", Cell::Count(|m| m.mostly_lost)),
    ("FP", Cell::Count(|m| m.num_false_positives)),
    ("FN", Cell::Count(|m| m.num_misses)),
    ("IDs", Cell::Count(|m| m.num_switches)),
    ("FM", Cell::Count(|m| m.num_fragmentations)),
    ("MOTA", Cell::Percent(|m| m.mota)),
    ("MOTP", Cell::Decimal(|m| m.motp)),
    ("IDt", Cell::Count(|m| m.num_transfer)),
    ("IDa", Cell::Count(|m| m.num_ascend)),
    ("IDm", Cell::Count(|m| m.num_migrate)),
    ("NT", Cell::Count(|m| m.num_unique_tracks)),
    ("HOTA", Cell::Percent(|m| m.hota)),
    ("DetA", Cell::Percent(|m| m.deta)),
    ("AssA", Cell::Percent(|m| m.assa)),
];

impl Cell {
    fn show(&self, m: &Metrics) -> String {
        let finite = |x: f64, text: String| if x.is_finite() { text } else { "-".to_owned() };
        match self {
            Cell::Percent(f) => finite(f(m), format!("{:.1}%", 100.0 * f(m))),
            Cell::Decimal(f) => finite(f(m), format!("{:.3}", f(m))),
            Cell::Count(f) => f(m).to_string(),
        }
    }
}

/// One scored sequence in [`render_json`]'s output.
#[derive(Serialize)]
struct NamedMetrics<'a> {
    name: &'a str,
    #[serde(flatten)]
    metrics: &'a Metrics,
}

/// Machine-readable output: `{"sequences": [{"name": …, <metrics>}, …], "overall": <metrics>}`,
/// the metrics under the field names of [`Metrics`].
pub fn render_json(sequences: &[(String, Metrics)], overall: &Metrics) -> Result<String, serde_json::Error> {
    #[derive(Serialize)]
    struct Report<'a> {
        sequences: Vec<NamedMetrics<'a>>,
        overall: &'a Metrics,
    }
    let sequences = sequences.iter().map(|(name, metrics)| NamedMetrics { name, metrics }).collect();
    serde_json::to_string_pretty(&Report { sequences, overall })
}

/// A plain-text table, one row per `(name, metrics)`, in MOTChallenge's column abbreviations.
pub fn render_table(rows: &[(String, Metrics)]) -> String {
    let cells: Vec<Vec<String>> = rows
        .iter()
        .map(|(name, m)| std::iter::once(name.clone()).chain(COLUMNS.iter().map(|(_, c)| c.show(m))).collect())
        .collect();
    let header: Vec<String> =
        std::iter::once(String::new()).chain(COLUMNS.iter().map(|(h, _)| (*h).to_owned())).collect();
    let widths: Vec<usize> = (0..header.len())
        .map(|k| cells.iter().chain(std::iter::once(&header)).map(|r| r[k].chars().count()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for row in std::iter::once(&header).chain(&cells) {
        let line: Vec<String> = row
            .iter()
            .zip(&widths)
            .enumerate()
            .map(|(k, (cell, &w))| if k == 0 { format!("{cell:<w$}") } else { format!("{cell:>w$}") })
            .collect();
        out.push_str(line.join(" ").trim_end());
        out.push('\n');
    }
    out
}
