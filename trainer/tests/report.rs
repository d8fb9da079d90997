//! `vibe-train report` from real (tiny) training runs of every algorithm and seed: the figures
//! are drawn from them, the page links exactly the files beside it, headless Chromium loads
//! every image, and broken run folders give errors that name the file and the line.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};
use vibe_shared::formats::scene::write_scene;
use vibe_shared::formats::trajectory::{write_trajectories, TrajectoryTable};
use vibe_shared::TrajectoryPoint;
use vibe_trainer::learn::config::Algorithm;
use vibe_trainer::report::{build, ReportRequest};
use vibe_trainer::synth::builtin;
use vibe_trainer::synth::expert::{simulate, ExpertConfig};

/// Tiny training runs (every algorithm, seeds 1 and 2), the scene, the data, a synthetic
/// evaluation folder in eval.json's schema, a tracking table and a calibration map PNG.
struct Fixture {
    root: PathBuf,
    runs: PathBuf,
    eval: PathBuf,
    scene: PathBuf,
    data: PathBuf,
    tracking: PathBuf,
    map: PathBuf,
}

/// A tiny training budget (as trainer/tests/learn_train.rs uses), as a configuration file.
const SMALL: &str = "[run]\nepochs = 4\ncheckpoint_every = 2\ninteractions_per_epoch = 128\nenvs = 4\n\
max_expert_pairs = 2000\n[ppo]\nminibatch = 64\n[ps_gail]\nagents_every = 2\nagents_max = 3\n\
[horizon_gail]\nhorizon_every = 1\n";

/// `vibe-train train` through its library entry point, so the folder is exactly the command's
/// (metrics.jsonl, summary.json with the closed-loop check, config.toml, …).
fn train_run(args: &[&str]) {
    #[derive(clap::Parser)]
    struct W {
        #[command(flatten)]
        a: vibe_trainer::cli::train::TrainArgs,
    }
    let w = <W as clap::Parser>::try_parse_from(std::iter::once("train").chain(args.iter().copied())).unwrap();
    vibe_trainer::cli::train::run_train(&w.a).unwrap();
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
        // Leftovers of earlier runs (an hour old) go; this run's folder is named by its process.
        for e in std::fs::read_dir(tmp).into_iter().flatten().flatten() {
            let old = e.metadata().and_then(|m| m.modified()).ok().and_then(|t| t.elapsed().ok());
            if e.file_name().to_string_lossy().starts_with("report-test-") && old > Some(Duration::from_secs(3600)) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
        let root = tmp.join(format!("report-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let points = simulate(ExpertConfig { seed: 2, duration_s: 90.0, ..ExpertConfig::default() }).unwrap();
        let scene_map = builtin::scene();
        let scene = root.join("scene.geojson");
        write_scene(&scene, &scene_map).unwrap();
        let data = root.join("test.csv");
        write_trajectories(&data, &TrajectoryTable::from_points(points.clone())).unwrap();
        let config = root.join("small.toml");
        std::fs::write(&config, SMALL).unwrap();
        let runs = root.join("runs");
        let text = |p: &Path| p.display().to_string();
        for alg in Algorithm::ALL {
            for seed in ["1", "2"] {
                let out = text(&runs.join(format!("{}_s{seed}", alg.name())));
                train_run(&[
                    "--algo",
                    alg.name(),
                    "--seed",
                    seed,
                    "--scene",
                    &text(&scene),
                    "--train",
                    &text(&data),
                    "--config",
                    &text(&config),
                    "--out",
                    &out,
                ]);
            }
        }
        let eval = root.join("eval");
        write_eval(&eval, &points);
        let tracking = root.join("tracking.md");
        std::fs::write(
            &tracking,
            "| sequence | MOTA | IDF1 | HOTA |\n|---|---:|---:|---:|\n| PETS09-S2L1 | 0.812 | 0.701 | 0.55 |\n| overall | 0.812 | 0.701 | 0.55 |\n",
        )
        .unwrap();
        let map = root.join("calibration_map.png");
        let vals = [1.0, 2.0, 2.5];
        vibe_trainer::synth::realism::draw_histograms(
            &map,
            &[vibe_trainer::synth::realism::Panel { title: "error (m)", values: &vals, lo: 0.0, hi: 3.0, bins: 6 }],
        )
        .unwrap();
        Fixture { root, runs, eval, scene, data, tracking, map }
    })
}

/// An evaluation folder in the schema of eval.json version 1, with rollout CSVs that move the
/// data's window a little (so the panels differ).
fn write_eval(dir: &Path, points: &[TrajectoryPoint]) {
    std::fs::create_dir_all(dir.join("rollouts")).unwrap();
    let (start, steps) = (0u32, 600u32);
    let mut runs = Vec::new();
    for (k, alg) in ["bc", "gail", "ps-gail", "horizon-gail"].iter().enumerate() {
        for seed in [1u64, 2] {
            let name = format!("{alg}_s{seed}_w0.csv");
            let shifted: Vec<TrajectoryPoint> = points
                .iter()
                .filter(|p| p.frame_id >= start && p.frame_id < start + steps)
                .map(|p| TrajectoryPoint { x: p.x + 0.5 * k as f64, y: p.y - 0.3 * seed as f64, ..*p })
                .collect();
            write_trajectories(&dir.join("rollouts").join(&name), &TrajectoryTable::from_points(shifted)).unwrap();
            let j = 0.5 - 0.08 * k as f64 - 0.01 * seed as f64;
            runs.push(serde_json::json!({
                "run": format!("runs/{alg}_s{seed}"), "algorithm": alg, "seed": seed, "policy": "policy.ot",
                "selected_epoch": 3,
                "selection": {"split": "validation", "metric": "jsd_joint", "candidates": [
                    {"epoch": 1, "path": "a", "jsd_joint": j + 0.2},
                    {"epoch": 3, "path": "b", "jsd_joint": j}]},
                "metrics": {"jsd_joint": {"mean": j, "std": 0.0, "n": 1}},
                "per_window": [{"window": 0, "start_frame": start, "eval_seed": null, "controlled_cars": 5,
                                "rollout_csv": format!("rollouts/{name}"), "metrics": {"jsd_joint": j}}]
            }));
        }
    }
    let stat = |m: f64| serde_json::json!({"mean": m, "std": 0.02, "n": 2});
    let algorithms: Vec<_> = ["bc", "gail", "ps-gail", "horizon-gail"]
        .iter()
        .enumerate()
        .map(|(k, a)| {
            let j = 0.5 - 0.08 * k as f64;
            serde_json::json!({"algorithm": a, "runs": 2, "seeds": [1, 2], "metrics": {
                "jsd_speed": stat(j), "jsd_occupancy": stat(j * 0.8), "jsd_joint": stat(j * 1.1),
                "jsd_accel": stat(j * 0.5), "realism": stat(1.0 - j),
                "collision_rate": stat(0.3 - 0.05 * k as f64), "goal_failure_rate": {"mean": null, "std": null, "n": 0}}})
        })
        .collect();
    let metrics: Vec<_> = [
        ("jsd_speed", "JSD speed", "lower"),
        ("jsd_occupancy", "JSD occupancy", "lower"),
        ("jsd_joint", "JSD vel-occ", "lower"),
        ("jsd_accel", "JSD accel", "lower"),
        ("realism", "realism", "higher"),
        ("collision_rate", "coll. agents", "lower"),
        ("goal_failure_rate", "goal fail", "lower"),
    ]
    .iter()
    .map(|(k, l, b)| serde_json::json!({"key": k, "label": l, "better": b, "weight": 0.0}))
    .collect();
    let eval = serde_json::json!({
        "version": 1, "scene": "../scene.geojson", "test": "../test.csv", "validation": "../test.csv",
        "window_steps": steps, "dt_s": 1.0 / 15.0, "eval_seeds": [],
        "windows": [{"index": 0, "start_frame": start, "steps": steps}],
        "metrics": metrics,
        "floor": {"method": "window-halves", "pairs": 1, "metrics": {"jsd_speed": stat(0.05), "jsd_joint": stat(0.08)}},
        "runs": runs,
        "algorithms": algorithms,
    });
    std::fs::write(dir.join("eval.json"), serde_json::to_string_pretty(&eval).unwrap()).unwrap();
    std::fs::write(dir.join("eval.md"), "| run | JSD speed |\n|---|---|\n| gail | 0.42 ± 0.02 |\n").unwrap();
}

/// Every `src="…"` of the page's `<img>` elements.
fn image_sources(html: &str) -> Vec<String> {
    html.split("<img ")
        .skip(1)
        .filter_map(|s| {
            let rest = &s[s.find("src=\"")? + 5..];
            Some(rest[..rest.find('"')?].to_string())
        })
        .collect()
}

/// Width and height of a PNG from its IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert!(b.starts_with(b"\x89PNG\r\n\x1a\n"), "{} is not a PNG", path.display());
    let be = |o: usize| u32::from_be_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
    (be(16), be(20))
}

fn full_request(f: &Fixture, out: &Path) -> ReportRequest {
    ReportRequest {
        runs: vec![f.runs.clone()],
        eval: Some(f.eval.clone()),
        scene: Some(f.scene.clone()),
        data: Some(f.data.clone()),
        tracking: Some(f.tracking.clone()),
        calibration_map: Some(f.map.clone()),
        out: out.to_path_buf(),
        command: "vibe-train report --runs runs --eval eval".into(),
        ..Default::default()
    }
}

#[test]
fn the_report_draws_every_figure_from_real_runs() {
    let f = fixture();
    let out = f.root.join("report_full");
    let done = build(&full_request(f, &out)).unwrap();
    assert!(done.notes.is_empty(), "{:?}", done.notes);
    let html = std::fs::read_to_string(&done.html).unwrap();
    let srcs = image_sources(&html);
    assert_eq!(srcs, done.images, "the page links exactly the figures written");
    for name in [
        "curve_eval_jsd_joint.png",
        "curve_mean_reward.png",
        "curve_disc_acc_policy.png",
        "curve_value_loss.png",
        "curve_bc_mse.png",
        "traces.png",
        "bars_eval.png",
        "bars_eval_realism.png",
        "bars_closed_loop.png",
        "calibration_map.png",
    ] {
        assert!(srcs.iter().any(|s| s == name), "{name} missing from {srcs:?}");
    }
    for s in &srcs {
        assert!(!s.contains('/') && !s.contains(':'), "links are relative file names beside the page: {s}");
        let (w, h) = png_size(&out.join(s));
        assert!(w >= 300 && h >= 300, "{s}: {w}x{h}");
        assert!(std::fs::metadata(out.join(s)).unwrap().len() > 2000, "{s} is nearly empty");
    }
    // Five trace panels (data + four algorithms) in a 3-column grid.
    assert_eq!(png_size(&out.join("traces.png")), (1440, 960));
    for text in ["PETS09-S2L1", "vibe-train report --runs runs --eval eval", "horizon-gail", "JSD speed", "0.42 ± 0.02"]
    {
        assert!(html.contains(text), "{text} missing from the page");
    }
    assert!(!html.contains("<script src"), "no external scripts");
    assert!(!html.contains("http://") && !html.contains("https://"), "no external links");
    // Each algorithm seeds 1 and 2, four epochs.
    assert!(html.contains("<td>horizon-gail</td><td>1, 2</td><td>4, 4</td>"), "{html}");
}

#[test]
fn figures_follow_the_runs_given() {
    let f = fixture();
    // GAIL alone: no eval or traces or calibration, but the closed-loop bars; its BC curve is
    // the behaviour-cloning term of its PPO loss (`ppo.bc_coef`, on by default).
    let out = f.root.join("report_gail");
    let done = build(&ReportRequest {
        runs: vec![f.runs.join("gail_s1"), f.runs.join("gail_s2")],
        out: out.clone(),
        ..Default::default()
    })
    .unwrap();
    assert!(done.images.iter().any(|s| s == "curve_bc_mse.png"), "{:?}", done.images);
    assert!(done.images.iter().any(|s| s == "curve_mean_reward.png"));
    assert!(done.images.iter().any(|s| s == "bars_closed_loop.png"));
    assert!(!done.images.iter().any(|s| s.starts_with("curve_eval") || s == "traces.png"));
    // BC alone: its regression error, but no reward or discriminator curves.
    let done =
        build(&ReportRequest { runs: vec![f.runs.join("bc_s1")], out: f.root.join("report_bc"), ..Default::default() })
            .unwrap();
    assert!(done.images.iter().any(|s| s == "curve_bc_mse.png"), "{:?}", done.images);
    assert!(!done.images.iter().any(|s| s == "curve_mean_reward.png" || s == "curve_disc_acc_policy.png"));
}

#[test]
fn broken_run_folders_are_named_with_the_line() {
    let f = fixture();
    let broken = f.root.join("broken");
    let _ = std::fs::remove_dir_all(&broken);
    std::fs::create_dir_all(&broken).unwrap();
    let good = std::fs::read_to_string(f.runs.join("gail_s1").join("metrics.jsonl")).unwrap();
    let mut lines: Vec<&str> = good.lines().collect();
    lines[2] = "{\"epoch\": 2, \"algorithm\": \"gail\", \"mean_reward\": ";
    std::fs::write(broken.join("metrics.jsonl"), lines.join("\n")).unwrap();
    let req = |dir: &Path| ReportRequest {
        runs: vec![dir.to_path_buf()],
        out: f.root.join("report_broken"),
        ..Default::default()
    };
    let e = format!("{:#}", build(&req(&broken)).unwrap_err());
    assert!(e.contains(&format!("{}:3:", broken.join("metrics.jsonl").display())), "{e}");
    assert_eq!(e.lines().count(), 1, "{e}");

    std::fs::write(broken.join("metrics.jsonl"), "{\"algorithm\": \"gail\"}\n").unwrap();
    let e = format!("{:#}", build(&req(&broken)).unwrap_err());
    assert!(e.contains("metrics.jsonl:1:") && e.contains("epoch"), "{e}");

    let empty = f.root.join("empty_run");
    std::fs::create_dir_all(&empty).unwrap();
    let e = format!("{:#}", build(&req(&empty)).unwrap_err());
    assert!(e.contains(&empty.join("metrics.jsonl").display().to_string()), "{e}");

    let bad_eval = f.root.join("bad_eval");
    std::fs::create_dir_all(&bad_eval).unwrap();
    std::fs::write(bad_eval.join("eval.json"), "{\"version\": 1, \"runs\": {}}").unwrap();
    let e = format!(
        "{:#}",
        build(&ReportRequest { eval: Some(bad_eval.clone()), ..req(&f.runs.join("gail_s1")) }).unwrap_err()
    );
    assert!(e.contains(&bad_eval.join("eval.json").display().to_string()), "{e}");

    let not_png = f.root.join("not_a.png");
    std::fs::write(&not_png, "hello").unwrap();
    let e = format!(
        "{:#}",
        build(&ReportRequest { calibration_map: Some(not_png.clone()), ..req(&f.runs.join("gail_s1")) }).unwrap_err()
    );
    assert!(e.contains("not a PNG") && e.contains("not_a.png"), "{e}");
}

/// The Chromium binary: `$CHROMIUM`, else `chromium` or `chromium-browser` on the PATH.
fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).flat_map(|d| ["chromium", "chromium-browser"].map(|n| d.join(n))).find(|p| p.is_file())
}

/// The DOM of `page` after its load event, as headless Chromium dumps it.
fn dump_dom(bin: &Path, page: &Path, scratch: &Path) -> String {
    std::fs::create_dir_all(scratch).unwrap();
    let profile = scratch.join("chromium-profile");
    let dom = scratch.join("dom.html");
    let mut child = Command::new(bin)
        .args(["--headless", "--disable-gpu", "--no-sandbox", "--no-first-run", "--virtual-time-budget=10000"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("--dump-dom")
        .arg(format!("file://{}", page.canonicalize().unwrap().display()))
        .stdout(Stdio::from(std::fs::File::create(&dom).unwrap()))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            assert!(status.success(), "chromium exited with {status}");
            break;
        }
        if started.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("chromium did not finish within 120 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    std::fs::read_to_string(&dom).unwrap()
}

/// The `data-*` attribute of the `#image-check` node in a dumped DOM.
fn check_attr(dom: &str, attr: &str) -> String {
    let node = &dom[dom.find("id=\"image-check\"").expect("no #image-check node in the DOM")..];
    let node = &node[..node.find('>').unwrap()];
    let key = format!("{attr}=\"");
    let v = &node[node.find(&key).unwrap_or_else(|| panic!("{attr} missing in {node}")) + key.len()..];
    v[..v.find('"').unwrap()].to_string()
}

#[test]
fn headless_chromium_loads_every_image() {
    let Some(bin) = chromium() else {
        if vibe_shared::testdata::in_ci() {
            panic!("chromium is not installed (CI=true requires it; scripts/setup installs Debian's chromium)");
        }
        eprintln!("skipped headless_chromium_loads_every_image: chromium not installed (scripts/setup installs it)");
        return;
    };
    let f = fixture();
    let out = f.root.join("report_chromium");
    let done = build(&full_request(f, &out)).unwrap();
    let total = done.images.len();
    assert!(total >= 10, "{:?}", done.images);
    let srcs = image_sources(&std::fs::read_to_string(&done.html).unwrap());
    assert_eq!(srcs.len(), total);
    for s in &srcs {
        assert!(out.join(s).is_file(), "{s} is linked but not beside the page");
    }
    let dom = dump_dom(&bin, &done.html, &f.root.join("chromium_ok"));
    assert_eq!(check_attr(&dom, "data-status"), "ok", "{dom}");
    assert_eq!(check_attr(&dom, "data-loaded"), total.to_string());
    assert_eq!(check_attr(&dom, "data-total"), total.to_string());
    assert!(dom.contains(&format!("[images {total}/{total}]")), "the title carries the count");

    // The check can fail: a page whose figure is gone reports it.
    std::fs::remove_file(out.join("traces.png")).unwrap();
    let dom = dump_dom(&bin, &done.html, &f.root.join("chromium_missing"));
    assert_eq!(check_attr(&dom, "data-status"), "failed", "{dom}");
    assert_eq!(check_attr(&dom, "data-loaded"), (total - 1).to_string());
    assert!(dom.contains("not loaded: traces.png"), "{dom}");
}
