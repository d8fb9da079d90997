//! The calibration benchmark on synthetic cameras with known truth: ground error within 50 m of
//! the camera and reprojection RMS per method, over scenes drawn from the ranges.

use crate::solve::{solve, LensModel, RefineParams, Refinement, SolveOptions};
use crate::synthetic::{quantile, random_spec, rejection_counts, scene, score, SceneSpec};
use std::time::Instant;
use vibe_shared::rng::SplitMix64;

/// One way of solving, compared in the benchmark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Method {
    /// Short name for the table.
    pub name: &'static str,
    /// The solve's options.
    pub options: SolveOptions,
}

/// The methods the benchmark compares: the homography-only pinhole, LM with radial distortion,
/// LM over all 15 parameters unconstrained, and the default (LM radial + clarabel refinement).
pub fn methods() -> Vec<Method> {
    let d = SolveOptions::default();
    vec![
        Method {
            name: "pinhole (homography, no lens)",
            options: SolveOptions { model: LensModel::Pinhole, refinement: Refinement::None, ..d },
        },
        Method { name: "LM pose+f+k1", options: SolveOptions { refinement: Refinement::None, ..d } },
        Method {
            name: "LM all 15, unconstrained",
            options: SolveOptions { model: LensModel::Full, refinement: Refinement::None, ..d },
        },
        Method {
            name: "LM + clarabel, same params",
            options: SolveOptions { refine_params: RefineParams::SameAsLm, ..d },
        },
        Method {
            name: "LM + clarabel, all params bounded",
            options: SolveOptions { refine_params: RefineParams::AllBounded, ..d },
        },
        Method {
            name: "LM + clarabel, all params, priors",
            options: SolveOptions { refine_params: RefineParams::AllWithPriors, ..d },
        },
        Method {
            name: "LM + clarabel, chosen by leave-one-out, no model choice",
            options: SolveOptions { select_model: false, ..d },
        },
        Method {
            name: "plane (the plain homography as a camera)",
            options: SolveOptions { model: LensModel::Plane, refinement: Refinement::None, ..d },
        },
        Method { name: "model chosen against the plane (default)", options: d },
    ]
}

/// A benchmark condition: landmarks, noise, wrong fraction, and an optional spec override.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Condition {
    /// Landmarks per scene.
    pub landmarks: usize,
    /// Pixel noise σ per axis.
    pub noise_px: f64,
    /// Fraction of wrong landmarks.
    pub wrong_fraction: f64,
    /// Only strong lenses (k1 drawn in −0.4..−0.3, focal 1100–1500 px so that it is not clamped away).
    pub strong_lens: bool,
}

/// The default conditions: the two targets first, then sweeps around them.
pub fn conditions() -> Vec<Condition> {
    let c = |landmarks, noise_px, wrong_fraction, strong_lens| Condition {
        landmarks,
        noise_px,
        wrong_fraction,
        strong_lens,
    };
    vec![
        c(12, 1.0, 0.0, false),
        c(12, 1.0, 0.25, false),
        c(8, 1.0, 0.0, false),
        c(20, 1.0, 0.0, false),
        c(12, 0.5, 0.0, false),
        c(12, 2.0, 0.0, false),
        c(12, 1.0, 0.1, false),
        c(8, 1.0, 0.25, false),
        c(20, 2.0, 0.25, false),
        c(12, 1.0, 0.0, true),
        c(8, 1.0, 0.0, true),
    ]
}

/// One row of the result.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The condition.
    pub condition: Condition,
    /// The method's name.
    pub method: &'static str,
    /// Median ground error over all test points of all scenes, metres.
    pub median_m: f64,
    /// 95th percentile of the same, metres.
    pub p95_m: f64,
    /// RMS over scenes of the fit's reprojection RMS on its inliers, pixels.
    pub rms_px: f64,
    /// RMS over scenes of true vs estimated projection of the test points, pixels.
    pub truth_rms_px: f64,
    /// Scenes where the solve failed.
    pub failures: usize,
    /// Correct landmarks rejected, summed over scenes.
    pub false_rejections: usize,
    /// Wrong landmarks kept, summed over scenes.
    pub missed_wrong: usize,
    /// Mean solve time, milliseconds.
    pub ms_per_solve: f64,
}

/// The scene specs of a condition (seeded).
pub fn specs(c: &Condition, scenes: usize, seed: u64) -> Vec<SceneSpec> {
    let mut rng = SplitMix64::new(seed);
    (0..scenes)
        .map(|_| {
            let mut s = random_spec(&mut rng, c.landmarks, c.noise_px, c.wrong_fraction);
            if c.strong_lens {
                s.k1 = rng.range(-0.4, -0.3);
                s.focal_px = rng.range(1100.0, 1500.0);
            }
            s
        })
        .collect()
}

/// Runs a method on a condition over `scenes` scenes.
pub fn run(c: &Condition, m: &Method, scenes: usize, seed: u64) -> Row {
    let mut errs = Vec::new();
    let (mut rms2, mut truth2, mut ok) = (0.0, 0.0, 0usize);
    let (mut failures, mut false_rejections, mut missed_wrong) = (0, 0, 0);
    let mut time = 0.0;
    for spec in specs(c, scenes, seed) {
        let sc = scene(&spec);
        let t0 = Instant::now();
        let res = solve(&sc.landmarks, sc.truth.image, &m.options);
        time += t0.elapsed().as_secs_f64();
        match res {
            Ok(cal) => {
                let s = score(&sc, &cal.camera);
                for (p, g) in &sc.test_points {
                    errs.push(cal.camera.pixel_to_ground(*p, 0.0).map(|e| e.distance(*g)).unwrap_or(f64::INFINITY));
                }
                rms2 += cal.rms_px.powi(2);
                truth2 += s.truth_rms_px.powi(2);
                ok += 1;
                let (f, mw) = rejection_counts(&sc, &cal);
                false_rejections += f;
                missed_wrong += mw;
            }
            Err(_) => failures += 1,
        }
    }
    let okf = ok.max(1) as f64;
    Row {
        condition: *c,
        method: m.name,
        median_m: quantile(&mut errs.clone(), 0.5),
        p95_m: quantile(&mut errs, 0.95),
        rms_px: (rms2 / okf).sqrt(),
        truth_rms_px: (truth2 / okf).sqrt(),
        failures,
        false_rejections,
        missed_wrong,
        ms_per_solve: 1e3 * time / scenes.max(1) as f64,
    }
}

/// The benchmark table as Markdown.
pub fn markdown(rows: &[Row], scenes: usize) -> String {
    let mut s = format!(
        "| landmarks | noise σ px | wrong | lens | method | median m | p95 m | fit RMS px | truth RMS px | failed / {scenes} | false rej. | wrong kept | ms/solve |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        let c = &r.condition;
        s.push_str(&format!(
            "| {} | {} | {:.0} % | {} | {} | {:.3} | {:.3} | {:.2} | {:.2} | {} | {} | {} | {:.1} |\n",
            c.landmarks,
            c.noise_px,
            100.0 * c.wrong_fraction,
            if c.strong_lens { "k1 −0.3..−0.4" } else { "any" },
            r.method,
            r.median_m,
            r.p95_m,
            r.rms_px,
            r.truth_rms_px,
            r.failures,
            r.false_rejections,
            r.missed_wrong,
            r.ms_per_solve
        ));
    }
    s
}

/// One annotated box of a MOTChallenge ground truth that carries ground positions (PETS09-S2L1:
/// columns 8–9 are the person's position on the ground, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruthBox {
    /// 1-based frame.
    pub frame: u32,
    /// Track id.
    pub id: u32,
    /// The box, pixels.
    pub bbox: vibe_shared::BBox,
    /// Ground position, metres.
    pub ground: vibe_shared::GroundPoint,
}

/// Parses the rows of a MOT15 `gt.txt` with world coordinates, keeping rows with conf ≥ 1;
/// errors name the line.
pub fn parse_ground_truth(text: &str) -> Result<Vec<GroundTruthBox>, String> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<f64> = line
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("line {}: {e}", i + 1))?;
        if f.len() < 9 || f.iter().take(9).any(|v| !v.is_finite()) {
            return Err(format!("line {}: expected 9 or more finite numbers", i + 1));
        }
        if f[6] < 1.0 {
            continue;
        }
        out.push(GroundTruthBox {
            frame: f[0] as u32,
            id: f[1] as u32,
            bbox: vibe_shared::BBox::new(f[2], f[3], f[4], f[5]),
            ground: vibe_shared::GroundPoint::new(f[7], f[8]),
        });
    }
    Ok(out)
}

/// Picks `count` boxes of the given frames, fully inside the image, spread over the image by
/// farthest-point sampling of their bottom centres (starting nearest the image centre).
pub fn spread_boxes(
    boxes: &[GroundTruthBox],
    frames: &[u32],
    image: vibe_shared::formats::camera::ImageSize,
    count: usize,
) -> Vec<usize> {
    let (w, h) = (image.width as f64, image.height as f64);
    let cand: Vec<usize> = (0..boxes.len())
        .filter(|&i| {
            let b = &boxes[i].bbox;
            frames.contains(&boxes[i].frame) && b.x >= 0.0 && b.y >= 0.0 && b.x + b.w <= w && b.y + b.h <= h
        })
        .collect();
    let foot = |i: usize| boxes[i].bbox.bottom_centre();
    let dist = |a: usize, b: usize| (foot(a).u - foot(b).u).hypot(foot(a).v - foot(b).v);
    let mut chosen: Vec<usize> = Vec::new();
    if let Some(&first) = cand.iter().min_by(|&&a, &&b| {
        let d = |i: usize| (foot(i).u - w / 2.0).hypot(foot(i).v - h / 2.0);
        d(a).total_cmp(&d(b))
    }) {
        chosen.push(first);
    }
    while chosen.len() < count.min(cand.len()) {
        let next = cand.iter().copied().filter(|i| !chosen.contains(i)).max_by(|&a, &b| {
            let d = |i: usize| chosen.iter().map(|&c| dist(i, c)).fold(f64::INFINITY, f64::min);
            d(a).total_cmp(&d(b))
        });
        match next {
            Some(n) => chosen.push(n),
            None => break,
        }
    }
    chosen
}

/// Ground errors (metres) of every box not in `skip`, its bottom centre mapped to the ground by
/// `map`; a box whose pixel does not reach the ground counts as an infinite error.
pub fn box_errors(
    boxes: &[GroundTruthBox],
    skip: &[usize],
    map: impl Fn(vibe_shared::ImagePoint) -> Option<vibe_shared::GroundPoint>,
) -> Vec<f64> {
    (0..boxes.len())
        .filter(|i| !skip.contains(i))
        .map(|i| map(boxes[i].bbox.bottom_centre()).map_or(f64::INFINITY, |g| g.distance(boxes[i].ground)))
        .collect()
}

/// A seeded landmark subset of `count` boxes with a spread of its own: a random window of the
/// image (each side a random `min_window`–100 % of the image's; 1.0: the whole frame), boxes
/// fully inside the image whose feet fall in it, drawn at random with feet at least 20 px apart
/// (closer allowed only when the window runs out).
pub fn random_subset(
    boxes: &[GroundTruthBox],
    image: vibe_shared::formats::camera::ImageSize,
    count: usize,
    seed: u64,
    min_window: f64,
) -> Vec<usize> {
    let (w, h) = (image.width as f64, image.height as f64);
    let mut rng = SplitMix64::new(seed);
    let lo = min_window.clamp(0.05, 1.0);
    let (fw, fh) = (rng.range(lo, 1.0), rng.range(lo, 1.0));
    let (u0, v0) = (rng.range(0.0, 1.0 - fw) * w, rng.range(0.0, 1.0 - fh) * h);
    let inside = |i: usize| {
        let b = &boxes[i].bbox;
        let f = b.bottom_centre();
        b.x >= 0.0
            && b.y >= 0.0
            && b.x + b.w <= w
            && b.y + b.h <= h
            && (u0..=u0 + fw * w).contains(&f.u)
            && (v0..=v0 + fh * h).contains(&f.v)
    };
    let cand: Vec<usize> = (0..boxes.len()).filter(|&i| inside(i)).collect();
    let foot = |i: usize| boxes[i].bbox.bottom_centre();
    let mut chosen: Vec<usize> = Vec::new();
    for min_px in [20.0f64, 10.0, 0.0] {
        for _ in 0..20 * count {
            if chosen.len() >= count || cand.is_empty() {
                break;
            }
            let c = cand[rng.below(cand.len())];
            let far = chosen.iter().all(|&o| (foot(c).u - foot(o).u).hypot(foot(c).v - foot(o).v) > min_px.max(1e-6));
            if far {
                chosen.push(c);
            }
        }
    }
    chosen
}

/// One landmark subset of a ground truth, solved every way and scored on every other box.
#[derive(Debug, Clone, PartialEq)]
pub struct SubsetResult {
    /// Landmarks asked for.
    pub count: usize,
    /// Seed of the subset.
    pub seed: u64,
    /// The plain image → ground homography from the same landmarks (median, p95), metres.
    pub homography: (f64, f64),
    /// The default solve (median, p95), metres, and the model it chose.
    pub chosen: (f64, f64),
    /// The model the default solve chose.
    pub chosen_model: String,
    /// The lens model alone, without the model choice (median, p95), metres.
    pub lens: (f64, f64),
    /// The plane model as a camera (median, p95), metres.
    pub plane: (f64, f64),
    /// The default solve's predicted p95 over the scored boxes (from its covariance at its own
    /// residual σ), metres.
    pub predicted_p95: f64,
}

/// The landmark advisor checked on a ground truth: a seeded subset of `count` boxes, then `add`
/// more chosen three ways, each solved with the default options and scored (p95 ground error)
/// on the same boxes (every box in none of the sets).
#[derive(Debug, Clone, PartialEq)]
pub struct AdvisorResult {
    /// p95 from the `count` landmarks alone, metres.
    pub base: f64,
    /// With the boxes whose feet are nearest the advisor's `add` suggestions (the landmark a
    /// user would click there), metres.
    pub advised: f64,
    /// With `add` boxes drawn at random from the rest (no advice), metres.
    pub random: f64,
    /// With `add` boxes by farthest-point sampling in the image from the landmarks (fill the
    /// biggest gap: the rule of thumb), metres.
    pub farthest: f64,
    /// Mean distance from a suggestion to the box foot used for it, pixels.
    pub advice_px: f64,
    /// The advisor's predicted RMS ground error over the view before and after, metres.
    pub predicted_rms: (f64, f64),
}

/// [`AdvisorResult`] for one subset (`random_subset(count, seed, min_window)`) and `add` more
/// landmarks (advisor grid 16 × 12, view within 80 m, as `vibe-train calibrate --suggest`).
pub fn advisor_result(
    boxes: &[GroundTruthBox],
    image: vibe_shared::formats::camera::ImageSize,
    count: usize,
    add: usize,
    seed: u64,
    min_window: f64,
) -> Result<AdvisorResult, crate::solve::SolveError> {
    let base_set = random_subset(boxes, image, count, seed, min_window);
    let d = SolveOptions::default();
    let cal = solve(&feet_landmarks(boxes, &base_set), image, &d)?;
    let (sugs, before) = cal.suggest(add, (16, 12), 80.0);
    let (w, h) = (image.width as f64, image.height as f64);
    // a box fully in the image, not at a landmark's place on the map (a person standing still
    // over frames is one place, which the solve refuses twice)
    let usable = |i: usize, taken: &[usize]| {
        let b = &boxes[i].bbox;
        let apart = taken.iter().all(|&o| boxes[o].ground.distance(boxes[i].ground) > 0.05);
        apart && b.x >= 0.0 && b.y >= 0.0 && b.x + b.w <= w && b.y + b.h <= h
    };
    let foot = |i: usize| boxes[i].bbox.bottom_centre();
    let px = |a: vibe_shared::ImagePoint, b: vibe_shared::ImagePoint| (a.u - b.u).hypot(a.v - b.v);
    // advised: the usable box whose foot is nearest each suggestion
    let mut advised = base_set.clone();
    let mut dist = 0.0;
    for sg in &sugs {
        let best = (0..boxes.len())
            .filter(|&i| usable(i, &advised))
            .min_by(|&a, &b| px(foot(a), sg.image).total_cmp(&px(foot(b), sg.image)));
        if let Some(i) = best {
            dist += px(foot(i), sg.image);
            advised.push(i);
        }
    }
    // random: drawn from the usable rest
    let mut rng = SplitMix64::new(seed ^ 0xADD5);
    let mut random = base_set.clone();
    let pool: Vec<usize> = (0..boxes.len()).filter(|&i| usable(i, &base_set)).collect();
    for _ in 0..100 * add {
        if random.len() >= base_set.len() + add || pool.is_empty() {
            break;
        }
        let c = pool[rng.below(pool.len())];
        if usable(c, &random) {
            random.push(c);
        }
    }
    // farthest: the usable box whose foot is farthest from every landmark's, one at a time
    let mut farthest = base_set.clone();
    for _ in 0..add {
        let next = (0..boxes.len()).filter(|&i| usable(i, &farthest)).max_by(|&a, &b| {
            let gap = |i: usize| farthest.iter().map(|&o| px(foot(i), foot(o))).fold(f64::INFINITY, f64::min);
            gap(a).total_cmp(&gap(b))
        });
        farthest.extend(next);
    }
    let mut skip: Vec<usize> = advised.iter().chain(&random).chain(&farthest).copied().collect();
    skip.sort_unstable();
    skip.dedup();
    let p95 = |set: &[usize]| -> Result<f64, crate::solve::SolveError> {
        let cal = solve(&feet_landmarks(boxes, set), image, &d)?;
        Ok(median_p95(box_errors(boxes, &skip, |p| cal.camera.pixel_to_ground(p, 0.0).ok())).1)
    };
    Ok(AdvisorResult {
        base: p95(&base_set)?,
        advised: p95(&advised)?,
        random: p95(&random)?,
        farthest: p95(&farthest)?,
        advice_px: dist / sugs.len().max(1) as f64,
        predicted_rms: (before, sugs.last().map_or(before, |s| s.rms_after_m)),
    })
}

fn median_p95(mut v: Vec<f64>) -> (f64, f64) {
    (quantile(&mut v.clone(), 0.5), quantile(&mut v, 0.95))
}

/// Solves subset `seed` of `count` landmarks of `boxes` (see [`random_subset`], `min_window`)
/// with the homography, the default solve, the lens model alone and the plane, and scores each
/// on every other box by its bottom centre on the ground.
pub fn subset_result(
    boxes: &[GroundTruthBox],
    image: vibe_shared::formats::camera::ImageSize,
    count: usize,
    seed: u64,
    min_window: f64,
) -> Result<SubsetResult, crate::solve::SolveError> {
    use nalgebra::Vector2;
    let chosen = random_subset(boxes, image, count, seed, min_window);
    let landmarks = feet_landmarks(boxes, &chosen);
    let px: Vec<Vector2<f64>> = landmarks.iter().map(|l| Vector2::new(l.image.u, l.image.v)).collect();
    let gr: Vec<Vector2<f64>> = landmarks.iter().map(|l| Vector2::new(l.ground.x, l.ground.y)).collect();
    let h = crate::homography::fit_transfer(&px, &gr)
        .ok_or_else(|| crate::solve::SolveError::NoSolution("no homography from these landmarks".into()))?;
    let homography = median_p95(box_errors(boxes, &chosen, |p| {
        crate::homography::transfer(&h, &Vector2::new(p.u, p.v)).map(|g| vibe_shared::GroundPoint::new(g.x, g.y))
    }));
    let d = SolveOptions::default();
    let by_camera = |opts: &SolveOptions| -> Result<(f64, f64, crate::solve::Calibration), crate::solve::SolveError> {
        let cal = solve(&landmarks, image, opts)?;
        let (m, p) = median_p95(box_errors(boxes, &chosen, |p| cal.camera.pixel_to_ground(p, 0.0).ok()));
        Ok((m, p, cal))
    };
    let (cm, cp, cal) = by_camera(&d)?;
    let (lm, lp, _) = by_camera(&SolveOptions { select_model: false, ..d })?;
    let (pm, pp, _) =
        by_camera(&SolveOptions { model: LensModel::Plane, refinement: Refinement::None, select_model: false, ..d })?;
    let scored: Vec<vibe_shared::GroundPoint> =
        (0..boxes.len()).filter(|i| !chosen.contains(i)).map(|i| boxes[i].ground).collect();
    let predicted_p95 = cal.predicted_quantile(&scored, cal.sigma_px(), 0.95).unwrap_or(f64::NAN);
    Ok(SubsetResult {
        count,
        seed,
        homography,
        chosen: (cm, cp),
        chosen_model: cal.model.name(),
        lens: (lm, lp),
        plane: (pm, pp),
        predicted_p95,
    })
}

/// The feet (bottom centre, on the ground) of the boxes `chosen` as landmarks named
/// `f<frame>-id<id>`.
fn feet_landmarks(boxes: &[GroundTruthBox], chosen: &[usize]) -> Vec<vibe_shared::formats::landmarks::Landmark> {
    chosen
        .iter()
        .map(|&i| vibe_shared::formats::landmarks::Landmark {
            name: format!("f{}-id{}", boxes[i].frame, boxes[i].id),
            image: boxes[i].bbox.bottom_centre(),
            ground: boxes[i].ground,
        })
        .collect()
}

/// The real-footage result: calibrate from chosen boxes' feet, score every other box.
#[derive(Debug, Clone, PartialEq)]
pub struct RealResult {
    /// The calibration.
    pub calibration: crate::solve::Calibration,
    /// Landmarks used (names `f<frame>-id<id>`).
    pub landmarks: Vec<vibe_shared::formats::landmarks::Landmark>,
    /// Boxes scored.
    pub scored: usize,
    /// Ground errors of the other boxes by bottom-centre at h = 0 (median, p95, mean), metres.
    pub bottom_centre_m: (f64, f64, f64),
    /// The same with the box centre at half the pedestrian height.
    pub centre_half_height_m: (f64, f64, f64),
    /// Boxes whose pixel did not reach the ground.
    pub unmapped: usize,
}

/// Calibrates from `count` people's feet in `frames` and scores all other boxes.
pub fn real_footage(
    boxes: &[GroundTruthBox],
    frames: &[u32],
    image: vibe_shared::formats::camera::ImageSize,
    count: usize,
    opts: &SolveOptions,
) -> Result<RealResult, crate::solve::SolveError> {
    use crate::camera::BoxAnchor;
    use vibe_shared::RoadUserClass;
    let chosen = spread_boxes(boxes, frames, image, count);
    let landmarks = feet_landmarks(boxes, &chosen);
    let calibration = solve(&landmarks, image, opts)?;
    let (mut a, mut b, mut unmapped) = (Vec::new(), Vec::new(), 0);
    for (i, bx) in boxes.iter().enumerate() {
        if chosen.contains(&i) {
            continue;
        }
        let cam = &calibration.camera;
        match (
            cam.box_to_ground(&bx.bbox, RoadUserClass::Pedestrian, BoxAnchor::BottomCentre),
            cam.box_to_ground(&bx.bbox, RoadUserClass::Pedestrian, BoxAnchor::CentreAtHalfHeight),
        ) {
            (Ok(g1), Ok(g2)) => {
                a.push(g1.distance(bx.ground));
                b.push(g2.distance(bx.ground));
            }
            _ => unmapped += 1,
        }
    }
    let stats = |v: &mut Vec<f64>| {
        let mean = v.iter().sum::<f64>() / v.len().max(1) as f64;
        (quantile(&mut v.clone(), 0.5), quantile(v, 0.95), mean)
    };
    Ok(RealResult {
        scored: a.len(),
        bottom_centre_m: stats(&mut a),
        centre_half_height_m: stats(&mut b),
        unmapped,
        calibration,
        landmarks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibe_shared::formats::camera::ImageSize;

    #[test]
    fn ground_truth_parser_names_the_line() {
        let ok = parse_ground_truth("1,9,499,158,31.03,75.17,1,-4.1554,-7.3591,0\n1,2,1,1,1,1,0,0,0,0\n").unwrap();
        assert_eq!(ok.len(), 1);
        assert_eq!(ok[0].ground, vibe_shared::GroundPoint::new(-4.1554, -7.3591));
        assert!(parse_ground_truth("1,2,x\n").unwrap_err().contains("line 1"));
        assert!(parse_ground_truth("1,9,499,158\n").unwrap_err().contains("line 1"));
    }

    /// PETS09-S2L1: calibrate from 12 people's feet, score the other 4464 boxes. Measured:
    /// median 0.022 m, p95 0.061 m (BENCHMARKS.md); the guard is p95 ≤ 0.1 m. Also the anchor
    /// choice: the bottom centre at h = 0 beats the box centre at half the class height.
    #[test]
    fn pets09_real_footage() {
        let Some(gt) = vibe_shared::testdata::require("data/mot15/train/PETS09-S2L1/gt/gt.txt", "pets09_real_footage")
        else {
            return;
        };
        let text = std::fs::read_to_string(gt).unwrap();
        let boxes = parse_ground_truth(&text).unwrap();
        let r = real_footage(
            &boxes,
            &[1, 200, 400, 600],
            ImageSize { width: 768, height: 576 },
            12,
            &SolveOptions::default(),
        )
        .unwrap();
        assert_eq!(r.landmarks.len(), 12);
        assert!(r.scored > 4000, "{}", r.scored);
        assert!(r.bottom_centre_m.1 <= 0.1, "p95 ground error {:.3} m", r.bottom_centre_m.1);
        assert!(r.bottom_centre_m.0 < r.centre_half_height_m.0);
    }
}
