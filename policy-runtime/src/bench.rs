//! `vibe-policy bench`: agent-steps per second of the runtime (observations, batched ONNX
//! inference, motion) on a recorded window, beside the trainer's simulator core (the recording
//! world `Env`, driven by the same network) in the same run, on one thread.

use crate::{window, Error, Runtime};
use std::fmt::Write as _;
use std::sync::Arc;
use std::time::{Duration, Instant};
use vibe_sim::record::Recording;
use vibe_sim::world::{Control, Env, SimConfig, StepInfo};

/// One row of the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Agent-steps driven.
    pub agent_steps: u64,
    /// Wall time.
    pub elapsed: Duration,
    /// Of which in ONNX Runtime.
    pub inference: Duration,
}

impl Timing {
    /// Agent-steps per second.
    pub fn rate(&self) -> f64 {
        self.agent_steps as f64 / self.elapsed.as_secs_f64().max(1e-12)
    }
}

/// The runtime on `rec`, `repeat` times.
pub fn runtime(rt: &mut Runtime, rec: &Recording, repeat: usize) -> Result<Timing, Error> {
    rt.network.spent = Duration::ZERO;
    let started = Instant::now();
    let mut agent_steps = 0;
    for _ in 0..repeat.max(1) {
        rt.clear();
        agent_steps += window::drive(rt, rec, true)?.agent_steps;
    }
    Ok(Timing { agent_steps, elapsed: started.elapsed(), inference: rt.network.spent })
}

/// The trainer's recording world on `rec`, the runtime's network choosing the actions, `repeat`
/// times (the same scene index, routes and network as the runtime's).
pub fn recording_world(rt: &mut Runtime, rec: &Arc<Recording>, repeat: usize) -> Result<Timing, Error> {
    let Runtime { world, network: net, sidecar, .. } = rt;
    let cfg = SimConfig::of_policy(&sidecar.layout, &sidecar.rules);
    let most = (rec.first_frame..=rec.last_frame()).map(|f| rec.active(f).len()).max().unwrap_or(0);
    let slots = 2 * most + 1;
    let mut env = Env::new(Arc::clone(world.scene()), Arc::clone(rec), cfg, slots);
    env.set_routes(Arc::clone(world.routes()));
    let len = env.layout().len();
    let (mut obs, mut occupied) = (Vec::new(), Vec::new());
    let mut actions = vec![[0.0; 2]; slots];
    let mut info = vec![StepInfo::default(); slots];
    let started = Instant::now();
    net.spent = Duration::ZERO;
    let mut agent_steps = 0;
    for _ in 0..repeat.max(1) {
        env.reset(rec.first_frame, &Control::Vehicles)?;
        while env.frame() < rec.last_frame() {
            occupied.clear();
            occupied.extend((0..slots).filter(|&k| env.slot_track(k).is_some()));
            obs.resize(occupied.len() * len, 0.0);
            for (i, &k) in occupied.iter().enumerate() {
                env.observe(k, &mut obs[i * len..(i + 1) * len]);
            }
            let acts = net.act(&obs, occupied.len())?;
            actions.iter_mut().for_each(|a| *a = [0.0; 2]);
            for (&k, a) in occupied.iter().zip(acts.chunks_exact(2)) {
                actions[k] = [f64::from(a[0]), f64::from(a[1])];
            }
            agent_steps += occupied.len() as u64;
            env.step(&actions, &mut info)?;
        }
    }
    Ok(Timing { agent_steps, elapsed: started.elapsed(), inference: net.spent })
}

/// The table of both.
pub fn table(runtime: &Timing, env: &Timing) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "| world | agent-steps | seconds | agent-steps/s | of which inference |");
    let _ = writeln!(s, "|---|---|---|---|---|");
    for (name, t) in [("vibe-policy runtime (OpenWorld)", runtime), ("trainer simulator core (Env), same network", env)]
    {
        let share = t.inference.as_secs_f64() / t.elapsed.as_secs_f64().max(1e-12);
        let _ = writeln!(
            s,
            "| {name} | {} | {:.3} | {:.0} | {:.0} % |",
            t.agent_steps,
            t.elapsed.as_secs_f64(),
            t.rate(),
            100.0 * share
        );
    }
    let _ = writeln!(s, "\nruntime / trainer core: {:.2} x", runtime.rate() / env.rate().max(1e-12));
    s
}
