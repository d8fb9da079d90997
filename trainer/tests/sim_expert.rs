//! The rule-based expert: same seed same traffic, no two cars overlap, plausible speeds.

use vibe_shared::RoadUserClass;
use vibe_trainer::sim::collision::overlapping_pairs;
use vibe_trainer::synth::expert::{simulate, ExpertConfig};

#[test]
fn same_seed_same_traffic_other_seed_other_traffic() {
    let cfg = ExpertConfig { seed: 5, duration_s: 120.0, ..ExpertConfig::default() };
    let a = simulate(cfg).unwrap();
    let b = simulate(cfg).unwrap();
    assert!(!a.is_empty());
    assert_eq!(a, b);
    let c = simulate(ExpertConfig { seed: 6, ..cfg }).unwrap();
    assert_ne!(a, c);
}

#[test]
fn an_hour_of_traffic_has_no_overlapping_cars_and_plausible_speeds() {
    let cfg = ExpertConfig { seed: 11, duration_s: 3600.0, ..ExpertConfig::default() };
    let pts = simulate(cfg).unwrap();
    let pairs = overlapping_pairs(&pts, true);
    assert!(pairs.is_empty(), "{} overlapping pairs, first {:?}", pairs.len(), &pairs[..pairs.len().min(5)]);
    // nor does a car touch a pedestrian (pedestrians may pass each other)
    let class: std::collections::HashMap<u32, RoadUserClass> = pts.iter().map(|p| (p.track_id, p.agent_type)).collect();
    let mixed: Vec<_> = overlapping_pairs(&pts, false).into_iter().filter(|(_, a, b)| class[a] != class[b]).collect();
    assert!(mixed.is_empty(), "{} car-pedestrian overlaps, first {:?}", mixed.len(), mixed.first());
    let mut cars = std::collections::BTreeSet::new();
    for p in &pts {
        let v = p.vx.hypot(p.vy);
        match p.agent_type {
            RoadUserClass::Car => {
                assert!(v <= 17.0, "car {} at {v} m/s in frame {}", p.track_id, p.frame_id);
                cars.insert(p.track_id);
            }
            RoadUserClass::Pedestrian => assert!(v <= 2.0),
            other => panic!("unexpected class {other}"),
        }
    }
    // 4 arms × 240 cars an hour, less those still queued or in the scene at the end
    assert!(cars.len() > 850, "{} cars in an hour", cars.len());
}

#[test]
fn saturated_traffic_with_many_pedestrians_has_no_overlapping_cars() {
    for seed in [12, 13] {
        let cfg = ExpertConfig { seed, duration_s: 3600.0, cars_per_hour: 400.0, pedestrians_per_hour: 120.0 };
        let pairs = overlapping_pairs(&simulate(cfg).unwrap(), true);
        assert!(pairs.is_empty(), "seed {seed}: {} overlapping pairs, first {:?}", pairs.len(), pairs.first());
    }
}

#[test]
fn tracks_are_smooth_15_hz_trajectories() {
    let pts = simulate(ExpertConfig { seed: 21, duration_s: 900.0, ..ExpertConfig::default() }).unwrap();
    let dt = 1.0 / 15.0;
    let mut tracks = 0;
    for w in pts.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        assert_eq!(a.timestamp_ms, (a.frame_id as f64 * 1000.0 / 15.0).round() as i64);
        if a.track_id != b.track_id {
            tracks += 1;
            continue;
        }
        assert_eq!(b.frame_id, a.frame_id + 1, "track {} has a gap after frame {}", a.track_id, a.frame_id);
        // displacement agrees with the speeds, heading with the velocity
        let moved = (b.x - a.x).hypot(b.y - a.y);
        let (va, vb) = (a.vx.hypot(a.vy), b.vx.hypot(b.vy));
        // (cars integrate the mean speed over the step; a pedestrian walks at its new speed)
        let expected = if a.agent_type == RoadUserClass::Car { 0.5 * (va + vb) * dt } else { vb * dt };
        assert!((moved - expected).abs() < 0.02, "track {} frame {}: moved {moved}", a.track_id, a.frame_id);
        if va > 0.1 {
            assert!((a.vy.atan2(a.vx) - a.psi_rad).sin().abs() < 1e-2, "track {} frame {}", a.track_id, a.frame_id);
        }
        if a.agent_type == RoadUserClass::Car {
            let accel = (vb - va) / dt;
            assert!((-9.05..=2.25).contains(&accel), "track {} frame {}: {accel} m/s²", a.track_id, a.frame_id);
        }
    }
    assert!(tracks > 200, "{tracks} tracks");
}

#[test]
fn bad_settings_are_errors() {
    for cfg in [
        ExpertConfig { duration_s: f64::NAN, ..ExpertConfig::default() },
        ExpertConfig { duration_s: -1.0, ..ExpertConfig::default() },
        ExpertConfig { cars_per_hour: 1e9, ..ExpertConfig::default() },
    ] {
        assert!(simulate(cfg).is_err());
    }
}
