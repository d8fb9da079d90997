//! Issue 17 experiment: the plane (the homography as a camera) with one radial term k1 under a
//! Gaussian prior, fitted to the ground error, against the plain homography on seeded PETS09-S2L1
//! landmark subsets; and the gates that would let the model choice take it. Not the default
//! solve: the numbers in BENCHMARKS.md ("Few landmarks … a lens under a prior") say why.
//!
//! `cargo run --release -p vibe-calib --example lens_prior -- GT.txt FIRST_SEED LAST_SEED`
//!
//! Prints one row per (landmarks, spread) cell and rule: the median over subsets of the p95
//! ground error (the homography's in brackets), the worst ratio to the homography, and in how
//! many subsets the rule ended above it. With `CSV=1` in the environment: one CSV row per subset
//! instead (n, window, seed, homography p95, lens p95, LOO beats, predicted view RMS plane / lens,
//! spread u / v, LOO MSE plane / lens).
use nalgebra::DVector;
use vibe_calib::bench::{box_errors, parse_ground_truth, random_subset, GroundTruthBox};
use vibe_calib::lm::{jacobian, minimise, LmOptions};
use vibe_calib::solve::{camera_of, params_of};
use vibe_calib::{solve, Camera, LensModel, Refinement, SolveOptions};
use vibe_shared::formats::camera::ImageSize;
use vibe_shared::formats::landmarks::Landmark;

const IMAGE: ImageSize = ImageSize { width: 768, height: 576 };
/// Prior σ of k1 (normalised radius), and of the principal point (pixels, 20 % of the width).
const SIGMA_K1: f64 = 0.1;
const SIGMA_PP: f64 = 0.2 * 768.0;

/// The project's nearest-rank quantile (as `vibe-train bench` and the subsets table use it), on
/// an owned vector; NaN when empty.
fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    vibe_calib::synthetic::quantile(&mut v, q)
}

/// The parameters free in the fit (pose, f, aspect, principal point, and k1 if `lens`), and the
/// finite-difference steps.
fn setup(x0: &DVector<f64>, lens: bool) -> ([bool; 15], DVector<f64>) {
    let mut free = [false; 15];
    free[..10].fill(true);
    free[10] = lens;
    let mut steps = DVector::from_element(15, 1e-7);
    for i in 3..6 {
        steps[i] = 1e-6 * (1.0 + x0[i].abs());
    }
    steps[6] = 1e-6 * x0[6].abs().max(1.0);
    steps[8] = 1e-4;
    steps[9] = 1e-4;
    (free, steps)
}

/// The prior σ of parameter `i` (∞: none): aspect 1 ± 0.003, principal point at the centre
/// ± [`SIGMA_PP`], k1 0 ± [`SIGMA_K1`].
fn prior_sigma(i: usize) -> f64 {
    match i {
        7 => 0.003,
        8 | 9 => SIGMA_PP,
        10 => SIGMA_K1,
        _ => f64::INFINITY,
    }
}

fn prior_mean(i: usize) -> f64 {
    match i {
        7 => 1.0,
        8 => 0.5 * IMAGE.width as f64 - 0.5,
        9 => 0.5 * IMAGE.height as f64 - 0.5,
        _ => 0.0,
    }
}

fn ground_residuals(cam: &Camera, lms: &[Landmark]) -> Option<DVector<f64>> {
    let mut r = DVector::zeros(2 * lms.len());
    for (k, l) in lms.iter().enumerate() {
        let g = cam.pixel_to_ground(l.image, 0.0).ok()?;
        r[2 * k] = g.x - l.ground.x;
        r[2 * k + 1] = g.y - l.ground.y;
    }
    Some(r)
}

/// The ground noise σ (metres) from the plane's own fit, corrected for its 8 degrees of freedom.
fn ground_sigma(plane: &Camera, lms: &[Landmark]) -> Option<f64> {
    let r = ground_residuals(plane, lms)?;
    Some((r.norm_squared() / (2 * lms.len()).saturating_sub(8).max(1) as f64).sqrt().max(0.01))
}

/// MAP fit of the plane + k1 from the plane's camera: ground residuals / σ plus the priors.
fn lens_fit(lms: &[Landmark], plane: &Camera) -> Option<Camera> {
    let sigma = ground_sigma(plane, lms)?;
    let r0 = plane.rotation;
    let x0 = params_of(plane);
    let (free, steps) = setup(&x0, true);
    let f = |x: &DVector<f64>| {
        let r = ground_residuals(&camera_of(x, &r0, IMAGE), lms)? / sigma;
        let pri = (7..=10).map(|i| (x[i] - prior_mean(i)) / prior_sigma(i));
        Some(DVector::from_iterator(r.len() + 4, r.iter().copied().chain(pri)))
    };
    let res = minimise(f, &x0, &free, &steps, &LmOptions::default())?;
    Some(camera_of(&res.x, &r0, IMAGE))
}

/// Predicted out-of-sample RMS ground error over the view (a 16 × 12 grid of pixels within 80 m):
/// the fit's own noise plus the parameters' variance mapped to the ground (metres).
fn predicted_view_rms(lms: &[Landmark], cam: &Camera, lens: bool) -> f64 {
    let r0 = cam.rotation;
    let x0 = params_of(cam);
    let (free, steps) = setup(&x0, lens);
    let mut fres = |x: &DVector<f64>| ground_residuals(&camera_of(x, &r0, IMAGE), lms);
    let Some(r) = fres(&x0) else { return f64::INFINITY };
    let idx: Vec<usize> = (0..15).filter(|&i| free[i]).collect();
    // the plane's 10 parameters carry 8 degrees of freedom
    let dof = (2 * lms.len()).saturating_sub(idx.len() - 2).max(1) as f64;
    let s2 = (r.norm_squared() / dof).max(1e-4);
    let Some(j) = jacobian(&mut fres, &x0, &free, &steps) else { return f64::INFINITY };
    let js = j.select_columns(&idx);
    let mut info = js.transpose() * &js / s2;
    for (a, &i) in idx.iter().enumerate() {
        if prior_sigma(i).is_finite() {
            info[(a, a)] += prior_sigma(i).powi(-2);
        }
    }
    let eps = 1e-12 * info.norm();
    let Ok(cov) = info.pseudo_inverse(eps) else { return f64::INFINITY };
    let (w, h) = (IMAGE.width as f64, IMAGE.height as f64);
    let (mut total, mut count) = (0.0, 0usize);
    for k in 0..16 * 12 {
        let p = vibe_shared::ImagePoint::new(((k % 16) as f64 + 0.5) * w / 16.0, ((k / 16) as f64 + 0.5) * h / 12.0);
        let mut g = |x: &DVector<f64>| {
            camera_of(x, &r0, IMAGE).pixel_to_ground(p, 0.0).ok().map(|g| DVector::from_vec(vec![g.x, g.y]))
        };
        let Some(g0) = g(&x0) else { continue };
        let c = cam.centre();
        if (g0[0] - c.x).hypot(g0[1] - c.y) > 80.0 {
            continue;
        }
        let Some(jg) = jacobian(&mut g, &x0, &free, &steps) else { continue };
        let jg = jg.select_columns(&idx);
        total += s2 + (&jg * &cov * jg.transpose()).trace();
        count += 1;
    }
    (total / count.max(1) as f64).sqrt()
}

/// One subset: the homography's and the lens's p95 over every other box, what the gates see.
struct Subset {
    /// Leave-one-out mean squared errors, plane and lens, m².
    loo_mse: (f64, f64),
    /// Fraction of the image height the landmarks span.
    coverage_v: f64,
    plane: f64,
    lens: f64,
    /// Leave-one-out: the lens beats the plane by one SE on the squared errors or the log ratio.
    loo_beats: bool,
    /// Predicted view RMS, plane and lens.
    view: (f64, f64),
    /// Width of the landmarks' spread in the image, as a fraction of the width.
    coverage_u: f64,
}

fn subset(boxes: &[GroundTruthBox], n: usize, seed: u64, window: f64) -> Option<Subset> {
    let plane_opts = SolveOptions {
        model: LensModel::Plane,
        refinement: Refinement::None,
        select_model: false,
        robust: false,
        ..SolveOptions::default()
    };
    let chosen = random_subset(boxes, IMAGE, n, seed, window);
    let lms: Vec<Landmark> = chosen
        .iter()
        .map(|&i| Landmark { name: format!("b{i}"), image: boxes[i].bbox.bottom_centre(), ground: boxes[i].ground })
        .collect();
    let plane = solve(&lms, IMAGE, &plane_opts).ok()?.camera;
    let lens = lens_fit(&lms, &plane)?;
    let p95 = |c: &Camera| quantile(box_errors(boxes, &chosen, |p| c.pixel_to_ground(p, 0.0).ok()), 0.95);
    let (mut d_sq, mut d_log) = (Vec::new(), Vec::new());
    let (mut sq_p, mut sq_l) = (Vec::new(), Vec::new());
    for out in 0..lms.len() {
        let rest: Vec<Landmark> = lms.iter().enumerate().filter(|(i, _)| *i != out).map(|(_, l)| l.clone()).collect();
        let err = |c: Option<Camera>| {
            c.and_then(|c| c.pixel_to_ground(lms[out].image, 0.0).ok())
                .map_or(f64::INFINITY, |g| g.distance(lms[out].ground))
        };
        let p = solve(&rest, IMAGE, &plane_opts).ok().map(|c| c.camera);
        let l = p.as_ref().and_then(|p| lens_fit(&rest, p));
        let (ep, el) = (err(p).powi(2), err(l).powi(2));
        d_sq.push(el - ep);
        sq_p.push(ep);
        sq_l.push(el);
        d_log.push(0.5 * (el.max(1e-12) / ep.max(1e-12)).ln());
    }
    let beats = |d: &[f64]| {
        let k = d.len() as f64;
        let m = d.iter().sum::<f64>() / k;
        let se = (d.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (k - 1.0) / k).sqrt();
        m.is_finite() && m + se < 0.0
    };
    let (vlo, vhi) =
        lms.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, l| (a.0.min(l.image.v), a.1.max(l.image.v)));
    let (lo, hi) = lms.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, l| (a.0.min(l.image.u), a.1.max(l.image.u)));
    Some(Subset {
        plane: p95(&plane),
        lens: p95(&lens),
        loo_beats: beats(&d_sq) || beats(&d_log),
        view: (predicted_view_rms(&lms, &plane, false), predicted_view_rms(&lms, &lens, true)),
        coverage_u: (hi - lo) / IMAGE.width as f64,
        coverage_v: (vhi - vlo) / IMAGE.height as f64,
        loo_mse: (sq_p.iter().sum::<f64>() / sq_p.len() as f64, sq_l.iter().sum::<f64>() / sq_l.len() as f64),
    })
}

type Rule = (&'static str, fn(&Subset) -> bool);

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (Some(path), Some(s0), Some(s1)) =
        (args.get(1), args.get(2).and_then(|s| s.parse::<u64>().ok()), args.get(3).and_then(|s| s.parse::<u64>().ok()))
    else {
        eprintln!("usage: lens_prior GT.txt FIRST_SEED LAST_SEED");
        std::process::exit(2);
    };
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| {
        eprintln!("{path}: {e}");
        std::process::exit(1)
    });
    let boxes = parse_ground_truth(&text).unwrap_or_else(|e| {
        eprintln!("{path}: {e}");
        std::process::exit(1)
    });
    if std::env::var("CSV").is_ok() {
        for window in [1.0, 0.45] {
            for n in [8, 11, 15, 20] {
                for seed in s0..=s1 {
                    if let Some(s) = subset(&boxes, n, seed, window) {
                        println!(
                            "{n},{window},{seed},{},{},{},{},{},{},{},{},{}",
                            s.plane,
                            s.lens,
                            s.loo_beats as u8,
                            s.view.0,
                            s.view.1,
                            s.coverage_u,
                            s.coverage_v,
                            s.loo_mse.0,
                            s.loo_mse.1
                        );
                    }
                }
            }
        }
        return;
    }
    let rules: [Rule; 5] = [
        ("homography", |_| false),
        ("lens always", |_| true),
        ("leave-one-out (1 SE)", |s| s.loo_beats),
        ("LOO + predicted view", |s| s.loo_beats && s.view.1 <= s.view.0),
        ("LOO + spread ≥ 60 % of width and height", |s| s.loo_beats && s.coverage_u >= 0.6 && s.coverage_v >= 0.6),
    ];
    println!("| landmarks | spread | rule | median p95 m (homography) | worst ratio | subsets above the homography |");
    println!("|---|---|---|---|---|---|");
    for window in [1.0, 0.45] {
        for n in [8, 11, 15, 20] {
            let subsets: Vec<Subset> = (s0..=s1).filter_map(|seed| subset(&boxes, n, seed, window)).collect();
            let plane: Vec<f64> = subsets.iter().map(|s| s.plane).collect();
            for (name, take) in &rules {
                let chosen: Vec<f64> = subsets.iter().map(|s| if take(s) { s.lens } else { s.plane }).collect();
                let worst = chosen.iter().zip(&plane).map(|(c, p)| c / p).fold(0.0, f64::max);
                let above = chosen.iter().zip(&plane).filter(|(c, p)| *c > *p).count();
                let spread = if window >= 1.0 { "whole frame".to_string() } else { format!("window ≥ {window}") };
                println!(
                    "| {n} | {spread} | {name} | {:.3} ({:.3}) | {worst:.2} | {above} of {} |",
                    quantile(chosen, 0.5),
                    quantile(plane.clone(), 0.5),
                    subsets.len()
                );
            }
        }
    }
}
