//! End to end, in metres: the built-in roundabout's expert traffic → the virtual camera (its true
//! camera, default faults) → the edge's ViBe tracker on the ground plane through the same camera
//! → trajectories in metres, scored against the expert's ground truth (every agent in view,
//! occluded ones included, at its footprint centre) with CLEAR-MOT, IDF1 and HOTA matched within
//! 2 m on the ground. Besides the tracker as shipped it measures the paper's box anchor (centre at
//! half the class height), a wider measurement noise, one fault at a time, and the anchors' own
//! ground error without a tracker.
//!
//! Run with `cargo test -p vibe-tests --test vcam_tracking -- --nocapture` to see the numbers
//! (BENCHMARKS.md quotes them).

use vibe_calib::{BoxAnchor, Camera};
use vibe_edge::track::run::{camera_ground, detections_by_frame, track_detections, RunOptions};
use vibe_edge::track::vibe::GroundPlane;
use vibe_edge::track::{Projector, ViBeConfig};
use vibe_shared::formats::mot::MotRow;
use vibe_shared::mot_metrics::{self, GroundMatcher, IouMatcher, Metrics, Observation};
use vibe_shared::{BBox, GroundPoint, RoadUserClass, Track, TrajectoryPoint};
use vibe_trainer::synth::builtin;
use vibe_trainer::synth::expert::{simulate, ExpertConfig};
use vibe_trainer::synth::vcam::{self, Faults, VcamConfig, VcamOutput};

/// Minutes of traffic.
const MINUTES: f64 = 3.0;
/// Ground-plane match threshold, metres.
const MATCH_M: f64 = 2.0;

fn traffic(cars_per_hour: f64) -> Vec<TrajectoryPoint> {
    simulate(ExpertConfig { seed: 1, duration_s: MINUTES * 60.0, cars_per_hour, ..ExpertConfig::default() }).unwrap()
}

/// The ground truth the camera could see: every agent in view in every frame (occluded ones
/// included), at its true footprint centre.
fn seen_truth(out: &VcamOutput) -> Vec<Observation<GroundPoint>> {
    out.frames
        .iter()
        .flat_map(|f| {
            f.truth.iter().map(|s| Observation { frame: f.frame, id: i64::from(s.track_id), object: s.ground })
        })
        .collect()
}

/// The tracker's confirmed rows.
fn track(out: &VcamOutput, options: &RunOptions, projector: impl Projector) -> Vec<Track> {
    track_detections(&detections_by_frame(&out.detection_rows()), options, projector, |_, _| {})
}

/// The tracker's confirmed rows on the ground.
fn track_on_ground(out: &VcamOutput, options: &RunOptions, projector: impl Projector) -> Vec<Observation<GroundPoint>> {
    on_ground(&track(out, options, projector))
}

fn on_ground(tracks: &[Track]) -> Vec<Observation<GroundPoint>> {
    tracks
        .iter()
        .filter_map(|t| t.ground.map(|g| Observation { frame: t.frame, id: i64::from(t.id), object: g }))
        .collect()
}

fn score(gt: &[Observation<GroundPoint>], hyp: &[Observation<GroundPoint>]) -> Metrics {
    let counts = mot_metrics::evaluate(&GroundMatcher::new(MATCH_M).unwrap(), gt, hyp).unwrap();
    Metrics::from_counts(&counts)
}

fn print_row(name: &str, m: &Metrics) {
    println!(
        "| {name} | {:.3} | {:.3} | {:.3} | {:.2} | {:.3} | {:.3} | {} | {} | {} | {} / {} |",
        m.mota,
        m.idf1,
        m.hota,
        m.motp,
        m.recall,
        m.precision,
        m.num_false_positives,
        m.num_misses,
        m.num_switches,
        m.num_unique_tracks,
        m.num_unique_objects
    );
}

/// A ground plane that maps a box's centre at half the class height (the paper's anchor).
fn centre_anchor(camera: &Camera) -> impl Projector + '_ {
    GroundPlane {
        to_ground: move |b: &BBox, class: Option<RoadUserClass>| {
            camera.box_to_ground(b, class.unwrap_or(RoadUserClass::Pedestrian), BoxAnchor::CentreAtHalfHeight).ok()
        },
        to_image: move |g: GroundPoint| camera.project_ground(g, 0.0).ok(),
    }
}

/// The tracker's configuration for the ground plane with a measurement noise of `std` object
/// heights (the shipped default is 1/20).
fn with_measurement_noise(std: f64) -> RunOptions {
    RunOptions { vibe: ViBeConfig { std_measurement: std, ..ViBeConfig::default() }, ..RunOptions::default() }
}

/// The shipped options without [`ViBeConfig::border`] (the baseline of that rule).
fn without_border() -> RunOptions {
    RunOptions { vibe: ViBeConfig { border: false, ..ViBeConfig::default() }, ..RunOptions::default() }
}

#[test]
fn vibe_tracker_on_the_virtual_camera_tracks_in_metres() {
    let camera = builtin::camera();
    let points = traffic(ExpertConfig::default().cars_per_hour);
    let faulty = vcam::run(&camera, &points, &VcamConfig { seed: 1, ..VcamConfig::default() }).unwrap();
    let clean =
        vcam::run(&camera, &points, &VcamConfig { seed: 1, faults: Faults::NONE, ..VcamConfig::default() }).unwrap();
    print!("{}", vcam::summary(&faulty.stats));
    let gt = seen_truth(&faulty);
    assert_eq!(gt, seen_truth(&clean), "the faults do not change what the camera could see");
    let shipped = RunOptions::default();
    let tuned = with_measurement_noise(0.3);

    let shipped_tracks = track(&faulty, &shipped, camera_ground(&camera));
    let m = score(&gt, &on_ground(&shipped_tracks));
    // the same run in image space, against the virtual camera's MOTChallenge ground truth
    let hyp_boxes: Vec<MotRow> = shipped_tracks.iter().map(MotRow::from_track).collect();
    let image_m = Metrics::from_counts(
        &mot_metrics::evaluate(
            &IouMatcher::MOTCHALLENGE,
            &mot_metrics::boxes(&faulty.gt_rows(), None),
            &mot_metrics::boxes(&hyp_boxes, None),
        )
        .unwrap(),
    );
    let clean_m = score(&gt, &track_on_ground(&clean, &shipped, camera_ground(&camera)));
    let centre_m = score(&gt, &track_on_ground(&faulty, &shipped, centre_anchor(&camera)));
    let tuned_m = score(&gt, &track_on_ground(&faulty, &tuned, centre_anchor(&camera)));
    let borderless_m = score(&gt, &track_on_ground(&faulty, &without_border(), camera_ground(&camera)));

    println!("\n{MINUTES} min of built-in traffic (seed 1), ViBe tracker on the ground, matched within {MATCH_M} m:");
    println!("| run | MOTA | IDF1 | HOTA | MOTP (m) | recall | precision | FP | FN | IDsw | tracks / agents |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    print_row("as shipped (per-class anchor, camera-propagated noise), default faults", &m);
    print_row("as shipped without the border rule (boxes cut by the image edge taken as they are)", &borderless_m);
    print_row("as shipped, no faults", &clean_m);
    print_row("as shipped, default faults, scored in image space (IoU ≥ 0.5; MOTP = 1 − IoU)", &image_m);
    print_row("centre-at-half-height anchor, default faults", &centre_m);
    print_row("centre anchor + std_measurement 0.3, default faults", &tuned_m);

    // which fault costs what: one at a time, centre anchor, shipped noise
    println!("\nOne fault at a time (its default; centre anchor, shipped tracker settings):");
    println!("| fault | MOTA | IDF1 | HOTA | MOTP (m) | recall | precision | FP | FN | IDsw | tracks / agents |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    let d = Faults::default();
    let one = [
        ("jitter", Faults { jitter: d.jitter, ..Faults::NONE }),
        ("occlusion", Faults { occlusion: d.occlusion, ..Faults::NONE }),
        ("random misses", Faults { miss_rate: d.miss_rate, ..Faults::NONE }),
        ("false positives", Faults { false_positives: d.false_positives, ..Faults::NONE }),
        ("class confusion", Faults { confusion: d.confusion, ..Faults::NONE }),
    ];
    for (name, faults) in one {
        let out = vcam::run(&camera, &points, &VcamConfig { seed: 1, faults, ..VcamConfig::default() }).unwrap();
        print_row(name, &score(&gt, &track_on_ground(&out, &shipped, centre_anchor(&camera))));
    }

    // the anchors' own error, without a tracker: every exact, unoccluded box mapped back
    println!("\nGround error of the box anchor alone (exact boxes, no tracker), metres:");
    println!("| class | anchor | mean | median | p90 | n |");
    println!("|---|---|---|---|---|---|");
    let mut anchor_mean = std::collections::BTreeMap::new();
    for class in [RoadUserClass::Car, RoadUserClass::Pedestrian] {
        for anchor in [BoxAnchor::BottomCentre, BoxAnchor::CentreAtHalfHeight] {
            let mut e: Vec<f64> = clean
                .frames
                .iter()
                .flat_map(|f| f.truth.iter())
                .filter(|s| s.class == class && s.covered == 0.0)
                .filter_map(|s| {
                    let g = camera.box_to_ground(&s.bbox, class, anchor).ok()?;
                    Some(((g.x - s.ground.x).powi(2) + (g.y - s.ground.y).powi(2)).sqrt())
                })
                .collect();
            assert!(e.len() > 500, "{class}: only {} boxes", e.len());
            e.sort_by(f64::total_cmp);
            let mean = e.iter().sum::<f64>() / e.len() as f64;
            let (median, p90) = (e[e.len() / 2], e[e.len() * 9 / 10]);
            println!("| {class} | {anchor:?} | {mean:.2} | {median:.2} | {p90:.2} | {} |", e.len());
            anchor_mean.insert((class, format!("{anchor:?}")), median);
        }
    }

    // Bounds sit somewhat below what was measured (seed 1, 3 min; BENCHMARKS.md has the numbers).
    // As shipped: vehicles anchored at the box centre at half height, pedestrians at the foot
    // point, and the tracker's scale from the camera-propagated pixel noise (MOTA 0.88, IDF1 0.91
    // measured; before that change, with the bottom-centre anchor for every class and a scale of
    // the class height: MOTA -0.10, IDF1 0.31).
    assert!(m.idf1 > 0.85 && m.hota > 0.75 && m.mota > 0.84, "as shipped: {m:?}");
    // in image space the boxes are right and the identities hold
    assert!(image_m.mota > 0.9 && image_m.idf1 > 0.88, "image space: {image_m:?}");
    // without faults the tracker keeps every identity it starts (a few short-lived agents at the
    // image's edges are never confirmed)
    assert_eq!(clean_m.num_switches, 0);
    assert!(clean_m.num_unique_tracks <= clean_m.num_unique_objects);
    assert!(clean_m.num_unique_tracks as f64 >= 0.9 * clean_m.num_unique_objects as f64);
    assert!(clean_m.idf1 > 0.88);
    // with the paper's anchor the positions are right; identities suffer from the tight noise
    assert!(centre_m.mota > 0.83 && centre_m.idf1 > 0.52 && centre_m.motp < 0.35, "centre anchor: {centre_m:?}");
    // and with a measurement noise that matches the detections' ground noise they hold
    assert!(tuned_m.mota > 0.86 && tuned_m.idf1 > 0.88 && tuned_m.num_switches <= 10, "tuned: {tuned_m:?}");
    let car = |a: &str| anchor_mean[&(RoadUserClass::Car, a.to_string())];
    assert!(car("BottomCentre") > 1.5 && car("CentreAtHalfHeight") < 0.6);
}

/// Dense traffic (600 cars an hour per arm instead of 240): more occlusion (about 5 % of the
/// seen agents covered more than the threshold), the same pipeline.
#[test]
fn dense_traffic_occludes_more_and_the_tracker_still_holds() {
    let camera = builtin::camera();
    let points = traffic(600.0);
    let out = vcam::run(&camera, &points, &VcamConfig { seed: 1, ..VcamConfig::default() }).unwrap();
    print!("{}", vcam::summary(&out.stats));
    let gt = seen_truth(&out);
    let shipped = score(&gt, &track_on_ground(&out, &RunOptions::default(), camera_ground(&camera)));
    let tuned = score(&gt, &track_on_ground(&out, &with_measurement_noise(0.3), centre_anchor(&camera)));
    let borderless = score(&gt, &track_on_ground(&out, &without_border(), camera_ground(&camera)));
    println!("\n{MINUTES} min of dense built-in traffic (600 cars/h/arm, seed 1), matched within {MATCH_M} m:");
    println!("| run | MOTA | IDF1 | HOTA | MOTP (m) | recall | precision | FP | FN | IDsw | tracks / agents |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    print_row("as shipped, default faults", &shipped);
    print_row("as shipped without the border rule", &borderless);
    print_row("centre anchor + std_measurement 0.3, default faults", &tuned);
    let occluded = out.stats.occluded as f64 / out.stats.seen as f64;
    assert!(occluded > 0.03, "occluded {occluded:.3}");
    assert!(shipped.idf1 > 0.75 && shipped.hota > 0.68 && shipped.mota > 0.78, "as shipped: {shipped:?}");
    assert!(tuned.mota > 0.75 && tuned.idf1 > 0.75 && tuned.num_switches <= 40, "tuned: {tuned:?}");
}

/// The uncertainty the edge exports with every trajectory row: the ViBe tracker's position σ
/// (per axis, from its ground-plane Kalman covariance) must be calibrated against the real ground
/// error — for a 2-D Gaussian error of that σ per axis, 1 − e⁻² = 86.5 % of rows fall within
/// 2σ; the test asks for 75–99 % — and the rows interpolation fills in are exactly the ones
/// marked not observed. (Whether σ also *ranks* the rows' errors is printed, not asserted: on
/// this camera it barely does, see BENCHMARKS.md.)
#[test]
fn the_exported_sigma_is_calibrated_and_filled_rows_are_marked() {
    use vibe_edge::track::run::tracks_to_table;
    use vibe_shared::formats::trajectory::UNCERTAINTY_COLUMNS;
    let camera = builtin::camera();
    let points = traffic(ExpertConfig::default().cars_per_hour);
    let out = vcam::run(&camera, &points, &VcamConfig { seed: 1, ..VcamConfig::default() }).unwrap();
    let plain = track(&out, &RunOptions::default(), camera_ground(&camera));
    let filled = track(&out, &RunOptions { interpolate_s: 0.67, ..RunOptions::default() }, camera_ground(&camera));
    // every row is matched; every ground point has its σ (a box cut by the image border more
    // than CLIPPED_REACH_M along its path from its nearest whole one has neither: ViBeConfig::border)
    assert!(plain
        .iter()
        .all(|t| t.observed && (t.ground.is_none() || t.sigma_m.is_some_and(|s| s.is_finite() && s > 0.0))));
    let groundless = plain.iter().filter(|t| t.ground.is_none()).count();
    assert!(groundless * 20 < plain.len(), "{groundless} of {} rows without a ground point", plain.len());
    let not_observed = filled.iter().filter(|t| !t.observed).count();
    assert!(not_observed > 0, "interpolation filled nothing");
    assert_eq!(filled.len() - not_observed, plain.len(), "the observed rows are the plain run's");

    // each observed row's ground error against the nearest seen agent of its frame (within 2 m)
    let truth: std::collections::HashMap<u32, Vec<GroundPoint>> =
        out.frames.iter().map(|f| (f.frame, f.truth.iter().map(|s| s.ground).collect())).collect();
    let mut rows: Vec<(f64, f64)> = plain
        .iter()
        .filter_map(|t| {
            let g = t.ground?;
            let e = truth.get(&t.frame)?.iter().map(|p| p.distance(g)).fold(f64::INFINITY, f64::min);
            (e <= MATCH_M).then_some((t.sigma_m?, e))
        })
        .collect();
    assert!(rows.len() > 1000, "{} matched rows", rows.len());
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let q = rows.len() / 4;
    let low = median(&mut rows[..q].iter().map(|r| r.1).collect());
    let high = median(&mut rows[rows.len() - q..].iter().map(|r| r.1).collect());
    let sigma = median(&mut rows.iter().map(|r| r.0).collect());
    let err = median(&mut rows.iter().map(|r| r.1).collect());
    let within = rows.iter().filter(|r| r.1 <= 2.0 * r.0).count() as f64 / rows.len() as f64;
    let (s_low, s_high) = (rows[q / 2].0, rows[rows.len() - q / 2].0);
    println!(
        "σ against the ground error over {} rows: median σ {sigma:.3} m, median error {err:.3} m, \
         error ≤ 2σ for {:.1} % (a calibrated σ: 86.5 %); lowest-σ quarter (median σ {s_low:.3} m): \
         median error {low:.4} m; highest (median σ {s_high:.3} m): {high:.4} m",
        rows.len(),
        100.0 * within
    );
    assert!((0.75..=0.99).contains(&within), "σ is not calibrated: error ≤ 2σ for {:.1} % of rows", 100.0 * within);

    // the exported table carries both columns, as the exporter writes them
    let table = tracks_to_table(&filled, 15.0);
    assert_eq!(table.extra_columns, UNCERTAINTY_COLUMNS);
    // (the table holds the rows with a ground point)
    let filled_on_ground = filled.iter().filter(|t| !t.observed && t.ground.is_some()).count();
    assert_eq!(table.rows.iter().filter(|r| r.extra[1] == "0").count(), filled_on_ground);
    assert!(table.rows.iter().all(|r| r.extra[0].parse::<f64>().is_ok_and(|s| s > 0.0)));
}
