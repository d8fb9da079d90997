//! The simulator's hot loop allocates nothing: after a reset, stepping and observing every slot
//! (vehicles entering and leaving control included) makes no heap allocation.

use std::sync::Arc;
use vibe_shared::alloc_count::{allocations_in, CountingAllocator};
use vibe_trainer::sim::lidar::LidarConfig;
use vibe_trainer::sim::record::Recording;
use vibe_trainer::sim::world::{Control, Env, SceneIndex, SimConfig, StepInfo};
use vibe_trainer::synth::builtin;
use vibe_trainer::synth::expert::{simulate, ExpertConfig};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn stepping_and_observing_allocate_nothing() {
    let points = simulate(ExpertConfig { seed: 5, duration_s: 120.0, ..ExpertConfig::default() }).unwrap();
    let scene = Arc::new(SceneIndex::new(builtin::scene(), LidarConfig::default()).unwrap());
    let rec = Arc::new(Recording::new(&points).unwrap());
    let slots = 32;
    let mut env = Env::new(scene, rec.clone(), SimConfig::default(), slots);
    env.reset(rec.first_frame + 300, &Control::Vehicles).unwrap();
    let mut info = vec![StepInfo::default(); slots];
    let mut actions = vec![[0.0; 2]; slots];
    let mut obs = vec![0.0f32; env.layout().len()];
    let (mut entered, mut left) = (0, 0);
    let n = allocations_in(|| {
        for _ in 0..600 {
            for (k, a) in actions.iter_mut().enumerate() {
                *a = env.expert_action(k).unwrap_or([0.0; 2]);
            }
            env.step(&actions, &mut info).unwrap();
            for k in 0..slots {
                env.observe(k, &mut obs);
            }
            entered += info.iter().filter(|i| i.entered).count();
            left += info.iter().filter(|i| i.done).count();
        }
    });
    assert!(entered > 5 && left > 5, "the loop should see agents enter ({entered}) and leave ({left})");
    assert_eq!(n, 0, "{n} allocations in 600 steps");
}
