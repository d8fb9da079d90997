//! `vibe-train report`: one HTML page with PNG figures beside it, from training run folders and,
//! optionally, an evaluation folder, a scene map, the test data, a tracking table and a
//! calibration map.
//!
//! Figures (each with a short explanation above it on the page):
//! - training curves per algorithm over epochs, mean over seeds with a band from the smallest to
//!   the largest seed (the paper's stability figure): the evaluation's per-snapshot JSDs where
//!   it scored snapshots, and always the quantities of `metrics.jsonl`;
//! - top-down traces of one simulated test window per algorithm beside the data, on the map;
//! - metric bars per algorithm with error bars (the evaluation's metrics, mean ± std over
//!   windows and seeds, with the real-data floor; and the training runs' closed-loop check,
//!   mean and min–max over seeds);
//! - the evaluation table, the tracking table and the calibration error map where given.
//!
//! The page is self-contained apart from the PNGs beside it (relative links), needs no
//! JavaScript, and records the command line that produced it.

pub mod eval;
pub mod html;
pub mod plot;
pub mod runs;

use anyhow::{bail, Context, Result};
use eval::Eval;
use html::{escape, figure};
use plot::{Band, Bar, BarPanel, TracePanel};
use runs::Run;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use vibe_shared::formats::scene::read_scene;
use vibe_shared::formats::trajectory::read_trajectories;
use vibe_shared::TrajectoryPoint;

/// Build the HTML report of training runs (and, optionally, of their evaluation).
#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Training run folders (`vibe-train train --out`), or folders that hold run folders.
    #[arg(long, num_args = 1.., required = true)]
    pub runs: Vec<PathBuf>,
    /// An evaluation folder (`vibe-train eval --out`: eval.json, eval.md, rollout CSVs).
    #[arg(long)]
    pub eval: Option<PathBuf>,
    /// The scene map (GeoJSON) drawn under the traces (default: the one eval.json names).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// The test data (trajectory CSV) drawn beside the simulated traces (default: eval.json's).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// A tracking table (the Markdown `vibe-train score` prints) to include.
    #[arg(long)]
    pub tracking: Option<PathBuf>,
    /// A calibration error map PNG (`vibe-train calibrate --report-png`) to include.
    #[arg(long)]
    pub calibration_map: Option<PathBuf>,
    /// Output folder: report.html and the PNGs beside it (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Trailing moving average of the training curves, epochs (default: a fiftieth of the
    /// longest run, at least 1).
    #[arg(long)]
    pub smooth: Option<usize>,
    /// Which of the evaluation's test windows the trace figure shows (its index in eval.json).
    #[arg(long, default_value_t = 0)]
    pub trace_window: u64,
}

/// Everything the report is built from.
#[derive(Debug, Clone, Default)]
pub struct ReportRequest {
    /// Run folders, or folders of run folders.
    pub runs: Vec<PathBuf>,
    /// Evaluation folder.
    pub eval: Option<PathBuf>,
    /// Scene map.
    pub scene: Option<PathBuf>,
    /// Test data CSV.
    pub data: Option<PathBuf>,
    /// Tracking table (Markdown).
    pub tracking: Option<PathBuf>,
    /// Calibration error map (PNG).
    pub calibration_map: Option<PathBuf>,
    /// Output folder.
    pub out: PathBuf,
    /// Smoothing window of the curves, epochs (`None`: automatic).
    pub smooth: Option<usize>,
    /// Window index of the trace figure.
    pub trace_window: u64,
    /// The command line shown on the page.
    pub command: String,
}

impl ReportRequest {
    /// The request of the command-line arguments, with the command line to show.
    pub fn from_args(a: &ReportArgs, command: String) -> Self {
        Self {
            runs: a.runs.clone(),
            eval: a.eval.clone(),
            scene: a.scene.clone(),
            data: a.data.clone(),
            tracking: a.tracking.clone(),
            calibration_map: a.calibration_map.clone(),
            out: a.out.clone(),
            smooth: a.smooth,
            trace_window: a.trace_window,
            command,
        }
    }
}

/// What was written.
#[derive(Debug, Clone)]
pub struct ReportOutput {
    /// The page.
    pub html: PathBuf,
    /// The PNGs beside it, in page order (file names relative to the page's folder).
    pub images: Vec<String>,
    /// Things the report could not show, also printed on the page.
    pub notes: Vec<String>,
}

/// The training curves drawn from `metrics.jsonl`: field, title, unit, explanation.
pub const CURVES: [(&str, &str, &str, &str); 10] = [
    ("mean_reward", "mean reward −log D", "reward per step", "The GAIL variants' reward −log D(s, a), averaged over the epoch's rollout: it rises while the policy fools the discriminator and falls while the discriminator wins."),
    ("disc_acc_policy", "discriminator accuracy on policy pairs", "accuracy", "How often the discriminator recognises the policy's (observation, action) pairs as the policy's. Near 0.5 the policy is indistinguishable; near 1 the discriminator wins."),
    ("disc_acc_expert", "discriminator accuracy on expert pairs", "accuracy", "How often the discriminator recognises the expert's pairs as the expert's."),
    ("disc_loss", "discriminator loss", "binary cross-entropy", "The discriminator's loss on policy and expert pairs."),
    ("value_loss", "PPO value loss", "squared error", "The critic's regression loss in the PPO update; Horizon GAIL's n-step targets bootstrap from the critic at the horizon."),
    ("entropy", "policy entropy", "nats", "Entropy of the Gaussian policy over displacements; a collapse to very low values means the policy stopped exploring."),
    ("bc_mse", "BC mean squared error", "m²", "Behaviour cloning's regression error of the expert displacement per step; for the GAIL variants, of the behaviour-cloning term of their PPO loss (ppo.bc_coef)."),
    ("goals", "goals reached per epoch", "agents", "Controlled agents that reached their goal exit during the epoch's rollout."),
    ("collisions", "agent collisions per epoch", "agents", "Controlled agents whose episode ended in a collision with another agent during the epoch's rollout."),
    ("offroad", "off-road ends per epoch", "agents", "Controlled agents whose episode ended off the drivable surface during the epoch's rollout."),
];

/// The evaluation metrics of the paper's figures (the others go in a second bar figure).
pub const PAPER_METRICS: [&str; 6] =
    ["jsd_speed", "jsd_occupancy", "jsd_joint", "collision_rate", "offroad_rate", "goal_failure_rate"];

/// Expands the `--runs` arguments: a folder with `metrics.jsonl` is a run; a folder without one
/// whose sub-folders have one stands for those sub-folders (sorted by name).
pub fn expand_runs(dirs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for d in dirs {
        if d.join("metrics.jsonl").exists() || !d.is_dir() {
            out.push(d.clone());
            continue;
        }
        let mut subs: Vec<PathBuf> = std::fs::read_dir(d)
            .with_context(|| format!("reading folder {}", d.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join("metrics.jsonl").is_file())
            .collect();
        subs.sort();
        if subs.is_empty() {
            // Let the run reader say what is missing.
            out.push(d.clone());
        }
        out.extend(subs);
    }
    out.dedup();
    Ok(out)
}

fn push_png(images: &mut Vec<String>, name: &str) -> String {
    images.push(name.to_string());
    name.to_string()
}

fn curve_band(label: &str, pts: Vec<runs::CurvePoint>) -> Band {
    Band {
        label: label.to_string(),
        colour: plot::colour(label),
        points: pts.into_iter().map(|(x, s)| (x, s.mean, s.min, s.max)).collect(),
    }
}

fn seeds_text(rs: &[&Run]) -> String {
    rs.iter().map(|r| r.seed.to_string()).collect::<Vec<_>>().join(", ")
}

/// Builds the report: reads every input, draws the figures and writes `report.html`.
pub fn build(req: &ReportRequest) -> Result<ReportOutput> {
    let dirs = expand_runs(&req.runs)?;
    if dirs.is_empty() {
        bail!("no training run folders given (--runs)");
    }
    let runs: Vec<Run> = dirs.iter().map(|d| runs::read_run(d)).collect::<Result<_>>()?;
    let eval = req.eval.as_deref().map(eval::read_eval).transpose()?;
    let mut notes = Vec::new();

    // The scene and the data: given, else the ones the evaluation names (if they still exist).
    let from_eval = |f: fn(&eval::EvalFile) -> Option<&String>| -> Option<PathBuf> {
        // As written (relative to where `vibe-train eval` ran), else relative to the eval folder.
        let e = eval.as_ref()?;
        let written = f(&e.file)?;
        [PathBuf::from(written), e.resolve(written)].into_iter().find(|p| p.is_file())
    };
    let scene_path = req.scene.clone().or_else(|| from_eval(|f| f.scene.as_ref()));
    let data_path = req.data.clone().or_else(|| from_eval(|f| f.test.as_ref()));
    let scene = scene_path.as_deref().map(read_scene).transpose()?;
    let tracking = match &req.tracking {
        Some(p) => Some(std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?),
        None => None,
    };
    if let Some(p) = &req.calibration_map {
        let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
        if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
            bail!("{}: not a PNG file", p.display());
        }
    }

    std::fs::create_dir_all(&req.out).with_context(|| format!("creating {}", req.out.display()))?;
    let out = &req.out;
    let groups = runs::group(&runs);
    let longest = runs.iter().map(|r| r.epochs.len()).max().unwrap_or(1);
    let window = req.smooth.unwrap_or(longest / 50).max(1);
    let mut images = Vec::new();
    let mut body = String::new();

    header_section(req, &runs, &groups, eval.is_some(), &mut body);
    curves_section(&groups, eval.as_ref(), window, out, &mut images, &mut body)?;
    traces_section(req, eval.as_ref(), scene.as_ref(), data_path.as_deref(), &mut notes, out, &mut images, &mut body)?;
    metrics_section(&groups, eval.as_ref(), out, &mut images, &mut body)?;
    tracking_and_calibration(req, tracking.as_deref(), out, &mut images, &mut body)?;

    if !notes.is_empty() {
        body.push_str("<h2>Notes</h2>\n<ul>\n");
        for n in &notes {
            let _ = writeln!(body, "<li class=\"note\">{}</li>", escape(n));
        }
        body.push_str("</ul>\n");
    }
    let html_path = out.join("report.html");
    vibe_shared::output::write_atomic(&html_path, html::page("vibe report", &body).as_bytes())?;
    Ok(ReportOutput { html: html_path, images, notes })
}

/// The report's header: what it covers, the command, the runs table.
fn header_section(
    req: &ReportRequest,
    runs: &[Run],
    groups: &[(String, Vec<&Run>)],
    evaluated: bool,
    body: &mut String,
) {
    let _ = writeln!(body, "<h1>vibe report</h1>");
    let _ = writeln!(
        body,
        "<p>{} training runs of {} algorithms{}. Generated {} by:</p>\n<pre>{}</pre>",
        runs.len(),
        groups.len(),
        if evaluated { ", with their evaluation on held-out test windows" } else { "" },
        utc_now(),
        escape(&req.command)
    );
    body.push_str("<h2>Runs</h2>\n<table><thead><tr><th>algorithm</th><th>seeds</th><th>epochs</th><th>interactions (mean)</th><th>folders</th></tr></thead><tbody>\n");
    for (alg, rs) in groups {
        let epochs: Vec<String> = rs.iter().map(|r| r.epochs.len().to_string()).collect();
        let inter = rs.iter().map(|r| r.interactions as f64).sum::<f64>() / rs.len().max(1) as f64;
        let folders: Vec<String> = rs.iter().map(|r| escape(&r.dir.display().to_string())).collect();
        let _ = writeln!(
            body,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{inter:.0}</td><td>{}</td></tr>",
            escape(alg),
            seeds_text(rs),
            epochs.join(", "),
            folders.join("<br>")
        );
    }
    body.push_str("</tbody></table>\n");
}

/// Training curves (stability over seeds), with the evaluation's per-snapshot JSDs first.
fn curves_section(
    groups: &[(String, Vec<&Run>)],
    eval: Option<&Eval>,
    window: usize,
    out: &Path,
    images: &mut Vec<String>,
    body: &mut String,
) -> Result<()> {
    body.push_str("<h2>Training curves (stability over seeds)</h2>\n");
    let smoothing = if window == 1 {
        "Per-epoch values are drawn as logged (no smoothing).".to_string()
    } else {
        format!("Per-epoch values are smoothed with a trailing moving average over {window} epochs.")
    };
    let _ = writeln!(
        body,
        "<p>Each line is the mean over an algorithm's seeds at every epoch, the shaded band spans the smallest \
         to the largest seed. {smoothing} A quantity that is identically zero for an algorithm (it does not apply, \
         e.g. the reward of BC) is left out of its figure.</p>"
    );
    if let Some(ev) = eval {
        jsd_curves(ev, out, images, body)?;
    }
    body.push_str("<div class=\"grid\">\n");
    for (field, title, unit, text) in CURVES {
        let bands: Vec<Band> =
            groups.iter().filter_map(|(alg, rs)| runs::curve(rs, field, window).map(|c| curve_band(alg, c))).collect();
        if bands.is_empty() {
            continue;
        }
        let name = push_png(images, &format!("curve_{field}.png"));
        plot::draw_curves(&out.join(&name), title, "epoch", unit, &bands)?;
        let _ = write!(
            body,
            "{}",
            figure(&name, title, &format!("<b>{}</b> (<code>{field}</code>). {}", escape(title), escape(text)))
        );
    }
    body.push_str("</div>\n");

    Ok(())
}

/// Top-down traces of the simulated windows and/or the data, on the scene map.
#[allow(clippy::too_many_arguments)]
fn traces_section(
    req: &ReportRequest,
    eval: Option<&Eval>,
    scene: Option<&vibe_shared::formats::scene::Scene>,
    data_path: Option<&Path>,
    notes: &mut Vec<String>,
    out: &Path,
    images: &mut Vec<String>,
    body: &mut String,
) -> Result<()> {
    let traces = trace_panels(req, eval, data_path, notes)?;
    body.push_str("<h2>Top-down traces</h2>\n");
    if let Some((panels, what)) = traces {
        let name = push_png(images, "traces.png");
        plot::draw_traces(&out.join(&name), scene, &panels)?;
        let map = if scene.is_some() {
            "on the scene map (road grey, crosswalks yellow, obstacles dark grey, exits green)"
        } else {
            "(no scene map given, so no roads are drawn)"
        };
        let _ = write!(
            body,
            "{}",
            figure(
                &name,
                "top-down traces",
                &format!(
                    "{what}, {map}. Each vehicle track has its own colour; pedestrians and cyclists are thin dark lines. \
                     Policies that drive like the data keep to the lanes of the roundabout and leave by the exits."
                )
            )
        );
    } else {
        body.push_str(
            "<p>No traces: give <code>--eval</code> (simulated windows) and/or <code>--data</code> (test CSV).</p>\n",
        );
    }

    Ok(())
}

/// Metrics per algorithm: the evaluation's bars, the closed-loop check's, the eval table.
fn metrics_section(
    groups: &[(String, Vec<&Run>)],
    eval: Option<&Eval>,
    out: &Path,
    images: &mut Vec<String>,
    body: &mut String,
) -> Result<()> {
    body.push_str("<h2>Metrics per algorithm</h2>\n");
    if let Some(ev) = eval {
        eval_bars(ev, out, images, body)?;
    }
    closed_loop_bars(groups, out, images, body)?;
    if let Some(md) = eval.and_then(|e| e.markdown.as_ref()) {
        body.push_str("<h3>Evaluation table (eval.md)</h3>\n<p>Per run, then per algorithm (mean ± std over windows and seeds), then the real-data floor.</p>\n");
        body.push_str(&html::markdown_to_html(md));
    }

    Ok(())
}

/// The tracking table and the calibration map, when given.
fn tracking_and_calibration(
    req: &ReportRequest,
    tracking: Option<&str>,
    out: &Path,
    images: &mut Vec<String>,
    body: &mut String,
) -> Result<()> {
    if let Some(t) = tracking {
        body.push_str("<h2>Tracking</h2>\n<p>Tracks scored against ground truth by <code>vibe-train score</code>: CLEAR-MOT, IDF1 and HOTA, one row per sequence plus the overall row.</p>\n");
        body.push_str(&html::markdown_to_html(t));
    }
    if let Some(p) = &req.calibration_map {
        let name = push_png(images, "calibration_map.png");
        std::fs::copy(p, out.join(&name)).with_context(|| format!("copying {} into {}", p.display(), out.display()))?;
        body.push_str("<h2>Calibration</h2>\n");
        let _ = write!(
            body,
            "{}",
            figure(
                &name,
                "calibration error map",
                "The solved camera over the map frame: the heat map is the expected ground error of a detection with 1 px \
                 of image noise (where this calibration is weak), the dots are the landmarks' map positions and the crosses \
                 where their image points land on the ground; rejected landmarks are orange."
            )
        );
    }

    Ok(())
}

/// The evaluation's per-snapshot JSDs (model selection on the validation split) over epochs.
fn jsd_curves(ev: &Eval, out: &Path, images: &mut Vec<String>, body: &mut String) -> Result<()> {
    // Pseudo-runs whose "epochs" are the scored snapshots.
    let mut keys: Vec<String> = Vec::new();
    let mut pseudo = Vec::new();
    for r in &ev.file.runs {
        let Some(sel) = &r.selection else { continue };
        let epochs: Vec<_> = sel
            .candidates
            .iter()
            .map(|c| {
                let mut m = std::collections::BTreeMap::from([("epoch".to_string(), c.epoch as f64)]);
                for (k, v) in &c.values {
                    if k.starts_with("jsd_") {
                        if !keys.contains(k) {
                            keys.push(k.clone());
                        }
                        m.insert(k.clone(), v.as_f64().unwrap_or(f64::NAN));
                    }
                }
                m
            })
            .collect();
        if !epochs.is_empty() {
            pseudo.push(Run {
                dir: PathBuf::from(&r.run),
                algorithm: r.algorithm.clone(),
                seed: r.seed.unwrap_or(0),
                epochs,
                closed_loop: None,
                interactions: 0,
            });
        }
    }
    let order = ["jsd_speed", "jsd_occupancy", "jsd_joint"];
    keys.sort_by_key(|k| order.iter().position(|o| o == k).unwrap_or(order.len()));
    let groups = runs::group(&pseudo);
    let mut any = false;
    for key in keys {
        let bands: Vec<Band> =
            groups.iter().filter_map(|(alg, rs)| runs::curve(rs, &key, 1).map(|c| curve_band(alg, c))).collect();
        if bands.is_empty() {
            continue;
        }
        if !any {
            body.push_str("<div class=\"grid\">\n");
            any = true;
        }
        let label = ev.label(&key);
        let name = push_png(images, &format!("curve_eval_{key}.png"));
        plot::draw_curves(&out.join(&name), &format!("{label} of saved snapshots"), "epoch", "JSD (0..1)", &bands)?;
        let _ = write!(
            body,
            "{}",
            figure(
                &name,
                &label,
                &format!(
                    "<b>{}</b> (<code>{key}</code>) between the data and the simulation of each saved snapshot on the \
                     validation split (the evaluation's model selection), lower is better. A stable method keeps it low \
                     as training goes on.",
                    escape(&label)
                )
            )
        );
    }
    if any {
        body.push_str("</div>\n");
    } else {
        body.push_str("<p>The evaluation scored no snapshots (no model selection), so the JSD curves over epochs are not drawn; the curves below come from the training runs themselves.</p>\n");
    }
    Ok(())
}

/// The panels of the trace figure and a sentence saying what they show.
fn trace_panels(
    req: &ReportRequest,
    ev: Option<&Eval>,
    data: Option<&Path>,
    notes: &mut Vec<String>,
) -> Result<Option<(Vec<TracePanel>, String)>> {
    let mut panels = Vec::new();
    // The window: from eval.json, else the first 4000 frames of the data.
    let win = ev.and_then(|e| {
        e.file.windows.iter().find(|w| w.index == req.trace_window).copied().or_else(|| {
            let pw = e.file.runs.iter().flat_map(|r| &r.per_window).find(|p| p.window == req.trace_window)?;
            Some(eval::Window {
                index: pw.window,
                start_frame: pw.start_frame,
                steps: e.file.window_steps.unwrap_or(4000),
            })
        })
    });
    if let (Some(e), None) = (ev, win) {
        notes.push(format!("{}: no test window with index {}", e.dir.join("eval.json").display(), req.trace_window));
    }
    if let Some(path) = data {
        let table = read_trajectories(path)?;
        let pts: Vec<TrajectoryPoint> = table.points().copied().collect();
        let (lo, hi) = match win {
            Some(w) => (w.start_frame, w.start_frame + w.steps),
            None => {
                let f0 = pts.iter().map(|p| p.frame_id as u64).min().unwrap_or(0);
                (f0, f0 + ev.and_then(|e| e.file.window_steps).unwrap_or(4000))
            }
        };
        let pts: Vec<TrajectoryPoint> = pts.into_iter().filter(|p| (lo..hi).contains(&(p.frame_id as u64))).collect();
        panels.push(TracePanel { title: "data".into(), colour: plot::colour("data"), points: pts });
    }
    if let (Some(e), Some(w)) = (ev, win) {
        let mut algs: Vec<String> = e.file.runs.iter().map(|r| r.algorithm.clone()).collect();
        algs.sort();
        algs.dedup();
        runs::sort_algorithms(&mut algs);
        for alg in algs {
            let mut rs: Vec<_> = e.file.runs.iter().filter(|r| r.algorithm == alg).collect();
            rs.sort_by_key(|r| r.seed);
            let found = rs.iter().find_map(|r| {
                let pw = r.per_window.iter().find(|p| p.window == w.index && p.rollout_csv.is_some())?;
                Some((r, pw.rollout_csv.clone()?))
            });
            let Some((r, csv)) = found else {
                notes.push(format!("{alg}: eval.json has no simulated window {} to draw", w.index));
                continue;
            };
            let path = e.resolve(&csv);
            match read_trajectories(&path) {
                Ok(t) => {
                    let seed = r.seed.map(|s| format!(", seed {s}")).unwrap_or_default();
                    panels.push(TracePanel {
                        title: format!("{alg}{seed}"),
                        colour: plot::colour(&alg),
                        points: t.points().copied().collect(),
                    })
                }
                Err(err) => notes.push(format!("{alg}: the simulated window could not be read: {err:#}")),
            }
        }
    }
    if panels.is_empty() {
        return Ok(None);
    }
    let what = match win {
        Some(w) => format!(
            "Test window {} (frames {} to {}): the recorded traffic (\"data\") and, beside it, the same window \
             simulated with every car driven by each algorithm's policy (its lowest evaluated seed) and the other road \
             users played back",
            w.index,
            w.start_frame,
            w.start_frame + w.steps
        ),
        None => "The recorded test traffic of the first window (no simulated windows were given)".to_string(),
    };
    Ok(Some((panels, what)))
}

/// Bars of the evaluation's metrics per algorithm, mean ± std, with the real-data floor.
fn eval_bars(ev: &Eval, out: &Path, images: &mut Vec<String>, body: &mut String) -> Result<()> {
    let mut algs = ev.file.algorithms.clone();
    let mut names: Vec<String> = algs.iter().map(|a| a.algorithm.clone()).collect();
    runs::sort_algorithms(&mut names);
    algs.sort_by_key(|a| names.iter().position(|n| *n == a.algorithm));
    if algs.is_empty() {
        body.push_str("<p>The evaluation holds no per-algorithm results.</p>\n");
        return Ok(());
    }
    let mut keys: Vec<String> = ev.file.metrics.iter().map(|m| m.key.clone()).collect();
    for a in &algs {
        for k in a.metrics.keys() {
            if !keys.contains(k) {
                keys.push(k.clone());
            }
        }
    }
    let panel = |key: &str| -> BarPanel {
        let better = ev.file.metrics.iter().find(|m| m.key == key).map(|m| m.better.as_str()).unwrap_or("");
        let arrow = match better {
            "lower" => " (lower is better)",
            "higher" => " (higher is better)",
            _ => "",
        };
        BarPanel {
            title: format!("{}{arrow}", ev.label(key)),
            bars: algs
                .iter()
                .map(|a| {
                    let s = a.metrics.get(key);
                    let mean = s.and_then(|s| s.mean);
                    let err = match (mean, s.and_then(|s| s.std)) {
                        (Some(m), Some(d)) => Some((m - d, m + d)),
                        _ => None,
                    };
                    Bar { label: a.algorithm.clone(), colour: plot::colour(&a.algorithm), value: mean, err }
                })
                .collect(),
            reference: ev
                .file
                .floor
                .as_ref()
                .and_then(|f| f.metrics.get(key)?.mean)
                .map(|m| (m, "real-data floor".to_string())),
        }
    };
    let (paper, other): (Vec<String>, Vec<String>) =
        keys.into_iter().partition(|k| PAPER_METRICS.contains(&k.as_str()));
    for (set, name, text) in [
        (paper, "bars_eval.png", "The paper's metrics on the held-out test windows: Jensen–Shannon divergences (0 = same distribution as the data, 1 = disjoint) of speed, 2-D occupancy and joint velocity-occupancy, and the rates of collisions with other agents, of leaving the road and of goal failures. Bars are the mean over windows and seeds, error bars ± one standard deviation; the green line is the real-data floor (the same metric between two disjoint halves of the data), which no policy can be expected to beat."),
        (other, "bars_eval_realism.png", "Beyond the paper: WOSAC-style kinematic and interaction terms (JSD of acceleration, yaw rate, distance to the nearest object, time to collision, collision and off-road indicators) and the realism score that combines them with the evaluation's weights (higher is better). Bars and error bars as above."),
    ] {
        if set.is_empty() {
            continue;
        }
        let panels: Vec<BarPanel> = set.iter().map(|k| panel(k)).collect();
        let name = push_png(images, name);
        plot::draw_bars(&out.join(&name), &panels)?;
        let _ = write!(body, "{}", figure(&name, "evaluation metrics per algorithm", text));
    }
    Ok(())
}

/// Bars of the training runs' closed-loop check (summary.json), mean and min–max over seeds.
fn closed_loop_bars(
    groups: &[(String, Vec<&Run>)],
    out: &Path,
    images: &mut Vec<String>,
    body: &mut String,
) -> Result<()> {
    let with: Vec<(&String, Vec<&runs::ClosedLoopSummary>)> = groups
        .iter()
        .map(|(a, rs)| (a, rs.iter().filter_map(|r| r.closed_loop.as_ref()).collect::<Vec<_>>()))
        .filter(|(_, c)| !c.is_empty())
        .collect();
    if with.is_empty() {
        return Ok(());
    }
    let bar = |alg: &str, vals: Vec<f64>| -> Bar {
        let s = runs::stat(&vals);
        Bar {
            label: alg.to_string(),
            colour: plot::colour(alg),
            value: s.map(|s| s.mean),
            err: s.filter(|s| s.n > 1).map(|s| (s.min, s.max)),
        }
    };
    let mut panels = Vec::new();
    for (k, t) in runs::CHECK_TIMES_S.iter().enumerate() {
        panels.push(BarPanel {
            title: format!("distance to the expert after {t:.0} s (m)"),
            bars: with
                .iter()
                .map(|(a, cs)| bar(a, cs.iter().map(|c| c.at.get(k).and_then(|r| r.2).unwrap_or(f64::NAN)).collect()))
                .collect(),
            reference: None,
        });
    }
    let frac = |f: fn(&runs::ClosedLoopSummary) -> f64| -> Vec<Bar> {
        with.iter()
            .map(|(a, cs)| bar(a, cs.iter().map(|c| if c.tracks > 0.0 { f(c) / c.tracks } else { f64::NAN }).collect()))
            .collect()
    };
    panels.push(BarPanel {
        title: "fraction of tracks that collided".into(),
        bars: frac(|c| c.collisions),
        reference: None,
    });
    panels.push(BarPanel {
        title: "fraction of tracks that reached the goal".into(),
        bars: frac(|c| c.goals),
        reference: None,
    });
    let name = push_png(images, "bars_closed_loop.png");
    plot::draw_bars(&out.join(&name), &panels)?;
    let _ = write!(
        body,
        "{}",
        figure(
            &name,
            "closed-loop check per algorithm",
            "The training runs' own closed-loop check (<code>summary.json</code>): single vehicle tracks of the training \
             (or validation) data driven by the final policy with the rest of the scene played back; the mean distance \
             to the recorded position after 1, 5 and 20 s (among the tracks still driving then), and the fractions of \
             tracks that collided and that reached their goal. Bars are the mean over seeds, error bars the smallest \
             and largest seed; a missing bar means no track was left to measure."
        )
    );
    Ok(())
}

/// The current time in UTC, `YYYY-MM-DD HH:MM UTC`.
fn utc_now() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02} UTC", rem / 3600, rem % 3600 / 60)
}

/// The command line of this process, quoted for a POSIX shell where needed.
pub fn command_line() -> String {
    std::env::args_os()
        .map(|a| {
            let s = a.to_string_lossy().into_owned();
            if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c)) {
                s
            } else {
                format!("'{}'", s.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// Run `vibe-train report`.
pub fn run(a: &ReportArgs) -> Result<()> {
    let done = build(&ReportRequest::from_args(a, command_line()))?;
    for n in &done.notes {
        eprintln!("note: {n}");
    }
    vibe_shared::outln!("wrote {} ({} figures beside it)", done.html.display(), done.images.len())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_formats_as_a_utc_date() {
        let s = utc_now();
        assert_eq!(s.len(), "2026-01-01 00:00 UTC".len(), "{s}");
        assert!(s.starts_with("20") && s.ends_with(" UTC"), "{s}");
    }

    #[test]
    fn run_arguments_expand_to_run_folders() {
        let d = tempfile::tempdir().unwrap();
        for r in ["b", "a"] {
            std::fs::create_dir_all(d.path().join(r)).unwrap();
            std::fs::write(d.path().join(r).join("metrics.jsonl"), "{}").unwrap();
        }
        let got = expand_runs(&[d.path().to_path_buf()]).unwrap();
        assert_eq!(got, vec![d.path().join("a"), d.path().join("b")]);
        let got = expand_runs(&[d.path().join("a")]).unwrap();
        assert_eq!(got, vec![d.path().join("a")]);
        let e = build(&ReportRequest {
            runs: vec![d.path().join("nope")],
            out: d.path().join("out"),
            ..Default::default()
        })
        .unwrap_err();
        assert!(format!("{e:#}").contains("nope"), "{e:#}");
    }
}
