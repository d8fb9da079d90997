//! `vibe-train batch status` (every step's state) and the summary page `index.html` (one row per
//! scene: its exported policy, its report, the winner on the validation windows, what it was
//! trained on).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;

use super::graph::{Graph, Kind};
use super::store::{self, Ingested, Running, State};
use crate::report::html::escape as esc;

/// Every step's state, as rows `(id, state, seconds, detail)`.
pub fn states(graph: &Graph, alive: &dyn Fn(&Running) -> bool) -> Vec<(String, State)> {
    graph.steps.iter().map(|s| (s.id.clone(), store::state(s, alive))).collect()
}

/// The status table (Markdown) of `graph`.
pub fn status_table(graph: &Graph, alive: &dyn Fn(&Running) -> bool) -> String {
    let mut t = String::new();
    let _ = writeln!(t, "| step | state | time | where |\n|---|---|---|---|");
    for (step, (_, st)) in graph.steps.iter().zip(states(graph, alive)) {
        let (time, place) = match &st {
            State::Done(d) => (
                format!(
                    "{:.1} s{}",
                    d.seconds,
                    d.resumed_from_epoch.map_or(String::new(), |e| format!(" (resumed at epoch {e})"))
                ),
                d.job.as_ref().map_or(d.host.clone(), |j| format!("{} job {j}", d.host)),
            ),
            State::Running(r) | State::Interrupted(r) => (
                format!("since {} s", store::now().saturating_sub(r.started)),
                r.job.as_ref().map_or(format!("{} pid {}", r.host, r.pid), |j| format!("{} job {j}", r.host)),
            ),
            State::Failed(f) => ("–".into(), f.error.lines().next().unwrap_or("").to_owned()),
            State::Pending => ("–".into(), String::new()),
        };
        let _ = writeln!(t, "| {} | {} | {time} | {place} |", step.id, st.word());
    }
    for s in &graph.skipped {
        let _ = writeln!(t, "| {}/* | skipped | – | {} |", s.scene, s.reason);
    }
    t
}

fn rel(out: &Path, p: &Path) -> String {
    p.strip_prefix(out).map_or_else(|_| p.to_string_lossy().into_owned(), |r| r.to_string_lossy().into_owned())
}

/// Write `out/index.html` for `graph` and return its path.
pub fn write_index(graph: &Graph, alive: &dyn Fn(&Running) -> bool) -> Result<PathBuf> {
    let out = &graph.out;
    let mut h = String::from(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>vibe nightly batch</title><style>\
         body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}td,th{border:1px solid #ccc;\
         padding:4px 8px;text-align:left}.done{color:#070}.failed,.interrupted{color:#b00}.pending,.running{color:#888}\
         </style></head><body><h1>vibe nightly batch</h1>",
    );
    let _ = write!(
        h,
        "<p>plan <code>{}</code>, written {} (Unix time)</p>",
        esc(&graph.plan.to_string_lossy()),
        store::now()
    );
    h.push_str("<h2>Scenes</h2><table><tr><th>scene</th><th>state</th><th>policy</th><th>report</th><th>winner on validation</th><th>trained on</th></tr>");
    let mut scenes: Vec<&str> = graph.steps.iter().map(|s| s.scene.as_str()).collect();
    scenes.dedup();
    let all = states(graph, alive);
    for scene in &scenes {
        let mine: Vec<_> = graph.steps.iter().zip(&all).filter(|(s, _)| s.scene == *scene).collect();
        let publish = mine.iter().find(|(s, _)| s.kind == Kind::Publish);
        let bad = mine.iter().filter(|(_, (_, st))| matches!(st, State::Failed(_) | State::Interrupted(_))).count();
        let done = mine.iter().filter(|(_, (_, st))| matches!(st, State::Done(_))).count();
        let word = if publish.is_some_and(|(_, (_, st))| matches!(st, State::Done(_))) {
            "done"
        } else if bad > 0 {
            "failed"
        } else {
            "pending"
        };
        let state = format!(
            "<span class=\"{word}\">{word}</span> ({done}/{} steps{})",
            mine.len(),
            if bad > 0 { format!(", {bad} failed") } else { String::new() }
        );
        let (mut policy, mut report, mut winner) = ("–".to_owned(), "–".to_owned(), "–".to_owned());
        if let Some((p, (_, State::Done(_)))) = publish {
            policy = format!("<a href=\"{0}\">{0}</a>", esc(&rel(out, &p.dir.join("policy.onnx"))));
            if let Ok(side) = std::fs::read_to_string(p.dir.join("policy.json")) {
                if let Ok(v) = serde_json::from_str::<serde_json::Value>(&side) {
                    let t = &v["training"];
                    winner = format!(
                        "{} seed {} (epoch {})",
                        t["algorithm"].as_str().unwrap_or("?"),
                        t["seed"],
                        t["epochs"]
                    );
                }
            }
        }
        if let Some((r, (_, State::Done(_)))) = mine.iter().find(|(s, _)| s.kind == Kind::Report) {
            report = format!("<a href=\"{}\">report</a>", esc(&rel(out, &r.dir.join("report.html"))));
        }
        let files = graph.inputs.get(*scene).map_or(0, |f| f.len());
        let _ = write!(
            h,
            "<tr><td>{}</td><td>{state}</td><td>{policy}</td><td>{report}</td><td>{}</td><td>{files} files</td></tr>",
            esc(scene),
            esc(&winner)
        );
    }
    for s in &graph.skipped {
        let prior = Ingested::read(&out.join("scenes").join(&s.scene)).map(|i| i.files.len()).unwrap_or(0);
        let link = if out.join("scenes").join(&s.scene).join("policy.onnx").exists() {
            format!("<a href=\"scenes/{0}/policy.onnx\">scenes/{0}/policy.onnx</a> (earlier run)", esc(&s.scene))
        } else {
            "–".into()
        };
        let _ = write!(
            h,
            "<tr><td>{}</td><td>skipped: {}</td><td>{link}</td><td>–</td><td>–</td><td>{prior} files earlier</td></tr>",
            esc(&s.scene),
            esc(&s.reason)
        );
    }
    h.push_str(
        "</table><h2>Steps</h2><table><tr><th>step</th><th>state</th><th>time</th><th>log</th><th>output</th></tr>",
    );
    for (step, (_, st)) in graph.steps.iter().zip(&all) {
        let time = match st {
            State::Done(d) => format!("{:.1} s", d.seconds),
            _ => "–".into(),
        };
        let log = super::local::log_path(out, &step.id);
        let log = if log.exists() { format!("<a href=\"{0}\">log</a>", esc(&rel(out, &log))) } else { "–".into() };
        let _ = write!(
            h,
            "<tr><td>{}</td><td class=\"{1}\">{1}</td><td>{time}</td><td>{log}</td><td><a href=\"{2}\">{2}</a></td></tr>",
            esc(&step.id),
            st.word(),
            esc(&rel(out, &step.dir))
        );
    }
    h.push_str("</table></body></html>\n");
    let path = out.join("index.html");
    vibe_shared::output::write_atomic(&path, h.as_bytes())?;
    Ok(path)
}
