//! The solve's tests: synthetic cameras with known truth, bad input, the uncertainty model.

use super::*;

use crate::synthetic::{scene, score, SceneSpec};
use vibe_shared::ImagePoint;

fn spec(seed: u64) -> SceneSpec {
    SceneSpec {
        height_m: 10.0,
        tilt_deg: 35.0,
        focal_px: 1000.0,
        k1: -0.25,
        image: ImageSize { width: 1920, height: 1080 },
        landmarks: 12,
        noise_px: 1.0,
        wrong_fraction: 0.0,
        seed,
    }
}

#[test]
fn exact_landmarks_give_the_true_camera() {
    let s = scene(&SceneSpec { noise_px: 0.0, landmarks: 16, ..spec(3) });
    let cal = solve(&s.landmarks, s.truth.image, &SolveOptions::default()).unwrap();
    let sc = score(&s, &cal.camera);
    assert!(cal.rms_px < 1e-3, "{}", cal.rms_px);
    assert!(sc.p95_m < 0.01, "{sc:?}");
    assert!(cal.rejected().is_empty());
}

/// The targets on the benchmark's seeded scenes (10 scenes, drawn from its ranges):
/// 12 landmarks, 1 px noise: p95 ground error ≤ 0.15 m and reprojection RMS ≤ 1.2 px;
/// with 25 % wrong landmarks: p95 ≤ 0.3 m.
#[test]
fn targets_on_synthetic_cameras() {
    let default = SolveOptions::default();
    let m = crate::bench::Method { name: "default", options: default };
    let conds = crate::bench::conditions();
    let clean = crate::bench::run(&conds[0], &m, 10, 7);
    assert_eq!((conds[0].landmarks, conds[0].noise_px, conds[0].wrong_fraction), (12, 1.0, 0.0));
    assert_eq!(clean.failures, 0);
    assert!(clean.p95_m <= 0.15, "p95 ground error {:.3} m > 0.15 m", clean.p95_m);
    assert!(clean.rms_px <= 1.2, "reprojection RMS {:.3} px > 1.2 px", clean.rms_px);
    let wrong = crate::bench::run(&conds[1], &m, 10, 7);
    assert_eq!(conds[1].wrong_fraction, 0.25);
    assert!(wrong.p95_m <= 0.3, "p95 ground error with 25 % wrong landmarks {:.3} m > 0.3 m", wrong.p95_m);
    assert_eq!(wrong.missed_wrong, 0);
}

#[test]
fn bad_input_names_the_landmark() {
    let s = scene(&spec(5));
    let mut l = s.landmarks.clone();
    l[3].ground.x = f64::NAN;
    assert_eq!(solve(&l, s.truth.image, &SolveOptions::default()), Err(SolveError::NonFinite { name: "L04".into() }));
    assert!(matches!(
        solve(&s.landmarks[..3], s.truth.image, &SolveOptions::default()),
        Err(SolveError::TooFew { got: 3, .. })
    ));
    let mut l = s.landmarks.clone();
    l[5].image = l[2].image;
    assert!(
        matches!(solve(&l, s.truth.image, &SolveOptions::default()), Err(SolveError::Duplicate { ref name, ref other, .. }) if name == "L06" && other == "L03")
    );
    let mut l = s.landmarks.clone();
    l[7].ground = l[1].ground;
    assert!(matches!(
        solve(&l, s.truth.image, &SolveOptions::default()),
        Err(SolveError::Duplicate { place: "on the map", .. })
    ));
    let line: Vec<Landmark> = (0..6)
        .map(|i| Landmark {
            name: format!("P{i}"),
            image: ImagePoint::new(100.0 + 50.0 * i as f64, 300.0 + 7.0 * i as f64),
            ground: GroundPoint::new(i as f64, 2.0 * i as f64),
        })
        .collect();
    assert!(matches!(
        solve(&line, s.truth.image, &SolveOptions::default()),
        Err(SolveError::Collinear { place: "in the image", .. })
    ));
    let mut l = line.clone();
    for (i, x) in l.iter_mut().enumerate() {
        x.image.v += (i * i) as f64 * 13.0;
    }
    assert!(matches!(
        solve(&l, s.truth.image, &SolveOptions::default()),
        Err(SolveError::Collinear { place: "on the map", .. })
    ));
}

#[test]
fn landmark_behind_the_camera_is_named() {
    let s = scene(&spec(8));
    let mut l = s.landmarks.clone();
    // 10 m behind the camera's foot, opposite its viewing direction.
    let c = s.truth.centre();
    let back = s.truth.rotation.inverse() * Vector3::new(0.0, 0.0, 1.0);
    let b = Vector2::new(back.x, back.y).normalize() * -10.0;
    l[4].ground = GroundPoint::new(c.x + b.x, c.y + b.y);
    assert_eq!(
        solve(&l, s.truth.image, &SolveOptions::default()),
        Err(SolveError::BehindCamera { name: "L05".into() })
    );
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
    /// Arbitrary landmarks never panic the solve: an answer or an error.
    #[test]
    fn arbitrary_landmarks_never_panic(
        pts in proptest::collection::vec((-1e4f64..1e4, -1e4f64..1e4, -1e3f64..1e3, -1e3f64..1e3), 0..9),
    ) {
        let l: Vec<Landmark> = pts
            .iter()
            .enumerate()
            .map(|(i, &(u, v, x, y))| Landmark { name: format!("P{i}"), image: ImagePoint::new(u, v), ground: GroundPoint::new(x, y) })
            .collect();
        let _ = solve(&l, ImageSize { width: 1280, height: 720 }, &SolveOptions::default());
    }
}

#[test]
fn mirrored_map_is_an_error() {
    let s = scene(&spec(6));
    let l: Vec<Landmark> = s
        .landmarks
        .iter()
        .map(|l| Landmark { ground: GroundPoint::new(l.ground.x, -l.ground.y), ..l.clone() })
        .collect();
    assert!(matches!(solve(&l, s.truth.image, &SolveOptions::default()), Err(SolveError::Mirrored { .. })));
}

#[test]
fn wrong_landmarks_are_named() {
    let s = scene(&SceneSpec { wrong_fraction: 0.25, landmarks: 16, ..spec(11) });
    let cal = solve(&s.landmarks, s.truth.image, &SolveOptions::default()).unwrap();
    let mut rej: Vec<String> = cal.rejected().iter().map(|s| s.to_string()).collect();
    rej.sort();
    assert_eq!(rej, s.wrong);
    assert!(score(&s, &cal.camera).p95_m < 0.3);
    let report = cal.report();
    assert_eq!(report.landmarks.iter().filter(|l| !l.inlier).count(), s.wrong.len());
    let loo = leave_one_out(&s.landmarks, &cal, &SolveOptions::default());
    assert_eq!(loo.len(), 12);
    assert!(loo.iter().all(|(_, e)| e.is_some_and(|e| e < 1.0)), "{loo:?}");
    assert!(cal.expected_ground_error(s.test_points[0].1, 1.0).is_some_and(|e| e > 0.0 && e < 1.0));
}

mod uncertainty_tests {
    use super::*;
    use crate::synthetic::{random_spec, scene};

    /// The heat map's expected ground error (calibration part, pixel σ 0) is the right size: over
    /// 12 seeded scenes the RMS of the true ground error is within a factor 3 of the RMS
    /// predicted. Measured: ratio 0.49 pooled, 0.36–1.21 per scene (the map is conservative).
    #[test]
    fn expected_ground_error_matches_actual() {
        let mut rng = vibe_shared::rng::SplitMix64::new(99);
        let (mut actual, mut predicted, mut n) = (0.0, 0.0, 0usize);
        let mut per_scene = Vec::new();
        for _ in 0..12 {
            let s = scene(&random_spec(&mut rng, 12, 1.0, 0.0));
            let opts = SolveOptions::default();
            let Ok(cal) = solve(&s.landmarks, s.truth.image, &opts) else { continue };
            let (mut a1, mut p1) = (0.0, 0.0);
            for (p, g) in s.test_points.iter().step_by(7) {
                let (Ok(e), Some(x)) = (cal.camera.pixel_to_ground(*p, 0.0), cal.expected_ground_error(*g, 0.0)) else {
                    continue;
                };
                actual += e.distance(*g).powi(2);
                predicted += x * x;
                a1 += e.distance(*g).powi(2);
                p1 += x * x;
                n += 1;
            }
            per_scene.push((a1 / p1).sqrt());
        }
        let ratio = (actual / predicted).sqrt();
        eprintln!("actual / predicted ground error RMS over {n} points: {ratio:.3}; per scene {per_scene:.2?}");
        assert!(n > 500 && (1.0 / 3.0..=3.0).contains(&ratio), "ratio {ratio:.3} over {n} points");
    }
}
