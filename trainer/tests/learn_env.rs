//! The learners' environment on the built-in roundabout: how episodes end for the learner.
//! Reaching the goal is a truncation that bootstraps from the observation before the goal step
//! (no survival bias under GAIL's positive reward); leaving the road is terminal.

use std::sync::Arc;
use vibe_trainer::learn::env::{Episodes, Penalties, SimVecEnv};
use vibe_trainer::learn::ppo::{Outcome, VecEnv};
use vibe_trainer::sim::lidar::LidarConfig;
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::world::{SceneIndex, SimConfig};
use vibe_trainer::synth::builtin;
use vibe_trainer::synth::expert::{simulate, ExpertConfig};

fn env(envs: usize) -> SimVecEnv {
    let points = simulate(ExpertConfig { seed: 4, duration_s: 60.0, ..ExpertConfig::default() }).unwrap();
    let scene = Arc::new(SceneIndex::new(builtin::scene(), LidarConfig::default()).unwrap());
    let rec = Arc::new(
        Recording::with_checks(&points, Default::default(), Some((&scene.grid, scene.offroad_tolerance_m))).unwrap(),
    );
    SimVecEnv::new(scene, rec, SimConfig::default(), envs, 1, Episodes::Full, 9).unwrap()
}

/// Drive `env` by the expert's own actions for `steps` steps; after each, `check(obs, outcome,
/// boot, counts)` with the observations before the step. Returns the goals counted.
fn drive_expert(env: &mut SimVecEnv, steps: usize, mut check: impl FnMut(&[f32], &[Outcome], &[f32], [u64; 4])) -> u64 {
    let (rows, len) = (env.rows(), env.obs_len());
    let (mut obs, mut active) = (vec![0.0f32; rows * len], vec![false; rows]);
    let mut actions = vec![[0.0f64; 2]; rows];
    let (mut outcome, mut reward, mut boot) = (vec![Outcome::Idle; rows], vec![0.0f32; rows], vec![0.0f32; rows * len]);
    let mut goals = 0;
    for _ in 0..steps {
        env.observe(&mut obs, &mut active);
        env.batch().expert_actions(&mut actions);
        env.step(&actions, &mut outcome, &mut reward, &mut boot).unwrap();
        let counts = env.take_counts();
        goals += counts[0];
        check(&obs, &outcome, &boot, counts);
    }
    goals
}

#[test]
fn reaching_the_goal_bootstraps_from_the_observation_before_it() {
    let mut env = env(4);
    let len = env.obs_len();
    let goals = drive_expert(&mut env, 3000, |obs, outcome, boot, counts| {
        for (r, o) in outcome.iter().enumerate() {
            if *o == Outcome::Truncated {
                // Episodes::Full is never cut: a truncation here is a goal
                assert_eq!(&boot[r * len..(r + 1) * len], &obs[r * len..(r + 1) * len], "row {r}");
                assert!(obs[r * len..(r + 1) * len].iter().any(|&v| v != 0.0));
            }
        }
        let truncated = outcome.iter().filter(|&&o| o == Outcome::Truncated).count() as u64;
        assert_eq!(truncated, counts[0], "every goal is a truncation and every truncation a goal");
    });
    assert!(goals >= 5, "the expert's actions reach goals ({goals})");
}

#[test]
fn leaving_the_road_is_terminal() {
    let mut env = env(2);
    let (rows, len) = (env.rows(), env.obs_len());
    let (mut obs, mut active) = (vec![0.0f32; rows * len], vec![false; rows]);
    // straight ahead at 3 m a step (45 m/s), whatever the road does: off it within a few steps
    // (a constant sideways action would turn the heading with it and circle in place)
    let actions = vec![[3.0f64, 0.0]; rows];
    let (mut outcome, mut reward, mut boot) = (vec![Outcome::Idle; rows], vec![0.0f32; rows], vec![0.0f32; rows * len]);
    let mut ends = Vec::new();
    for _ in 0..40 {
        env.observe(&mut obs, &mut active);
        env.step(&actions, &mut outcome, &mut reward, &mut boot).unwrap();
        let counts = env.take_counts();
        if counts[2] > 0 {
            ends.extend(outcome.iter().copied().filter(|o| *o != Outcome::Continue && *o != Outcome::Idle));
        }
    }
    assert!(!ends.is_empty(), "driving straight on leaves the road");
    assert!(ends.iter().all(|&o| o == Outcome::Terminal), "{ends:?}");
}

#[test]
fn the_ablation_switch_makes_the_goal_terminal_again() {
    let mut env = env(4);
    env.set_goal_terminal(true);
    let goals = drive_expert(&mut env, 3000, |_, outcome, _, _| {
        assert!(outcome.iter().all(|&o| o != Outcome::Truncated), "Episodes::Full and terminal goals: no truncation");
    });
    assert!(goals >= 5, "the expert's actions reach goals ({goals})");
}

#[test]
fn reward_augmentation_costs_exactly_the_steps_that_collide_or_leave_the_road() {
    for (collision, offroad) in [(0.0f32, 0.0f32), (100.0, 7.5)] {
        let mut env = env(2);
        env.set_penalties(Penalties { collision, offroad });
        let (rows, len) = (env.rows(), env.obs_len());
        let (mut obs, mut active) = (vec![0.0f32; rows * len], vec![false; rows]);
        // straight ahead at 45 m/s: off the road, and into other cars, within a few steps
        let actions = vec![[3.0f64, 0.0]; rows];
        let (mut outcome, mut reward, mut boot) =
            (vec![Outcome::Idle; rows], vec![0.0f32; rows], vec![0.0f32; rows * len]);
        let mut offroad_steps = 0;
        for _ in 0..40 {
            env.observe(&mut obs, &mut active);
            env.step(&actions, &mut outcome, &mut reward, &mut boot).unwrap();
            let counts = env.take_counts();
            offroad_steps += counts[2];
            let want = -(collision * counts[1] as f32 + offroad * counts[2] as f32);
            assert_eq!(reward.iter().sum::<f32>(), want, "counts {counts:?}");
            for (r, o) in outcome.iter().enumerate() {
                assert!(*o == Outcome::Terminal || reward[r] == 0.0, "row {r}: {o:?} is not penalised");
            }
        }
        assert!(offroad_steps > 0, "driving straight on leaves the road");
    }
}
