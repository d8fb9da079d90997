//! Batched stepping: many environments, each with a fixed number of controlled slots, stepped
//! and observed in one call, in parallel over environments (rayon).
//!
//! Buffers are flat and slot-major: slot `k` of environment `e` is row `e * slots + k` of the
//! actions (`[forward, left]`), the step infos and the observations (`layout.len()` values per
//! row). Nothing is allocated per step beyond what rayon's scheduler does.

use super::obs::ObsLayout;
use super::world::{Env, SimError, StepInfo};
use rayon::prelude::*;

/// A batch of environments with the same slot count and observation layout.
#[derive(Debug, Clone)]
pub struct Batch {
    envs: Vec<Env>,
    slots: usize,
    layout: ObsLayout,
}

impl Batch {
    /// A batch of `envs` (at least one; all with the same slot count and layout).
    ///
    /// # Panics
    /// When `envs` is empty or their slot counts or layouts differ (a programming error).
    pub fn new(envs: Vec<Env>) -> Self {
        let first = envs.first().expect("a batch needs an environment");
        let (slots, layout) = (first.slots(), first.layout().clone());
        assert!(envs.iter().all(|e| e.slots() == slots && *e.layout() == layout), "environments differ");
        Self { envs, slots, layout }
    }

    /// The environments.
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// The environments, mutably (to reset them).
    pub fn envs_mut(&mut self) -> &mut [Env] {
        &mut self.envs
    }

    /// Slots per environment.
    pub fn slots(&self) -> usize {
        self.slots
    }

    /// Rows of the flat buffers (`envs × slots`).
    pub fn rows(&self) -> usize {
        self.envs.len() * self.slots
    }

    /// The observation layout.
    pub fn layout(&self) -> &ObsLayout {
        &self.layout
    }

    /// Step every environment with its rows of `actions`, writing `info` and the observations
    /// after the step into `obs`. The first error (in environment order) is returned.
    pub fn step(&mut self, actions: &[[f64; 2]], info: &mut [StepInfo], obs: &mut [f32]) -> Result<(), SimError> {
        let (slots, len) = (self.slots, self.layout.len());
        assert!(actions.len() == self.rows() && info.len() == self.rows() && obs.len() == self.rows() * len);
        self.envs
            .par_iter_mut()
            .zip(actions.par_chunks(slots))
            .zip(info.par_chunks_mut(slots))
            .zip(obs.par_chunks_mut(slots * len))
            .try_for_each(|(((env, a), i), o)| {
                env.step(a, i)?;
                for (k, row) in o.chunks_mut(len).enumerate() {
                    env.observe(k, row);
                }
                Ok(())
            })
    }

    /// Write every slot's observation into `obs` (after resets).
    pub fn observe(&self, obs: &mut [f32]) {
        let (slots, len) = (self.slots, self.layout.len());
        assert_eq!(obs.len(), self.rows() * len);
        self.envs.par_iter().zip(obs.par_chunks_mut(slots * len)).for_each(|(env, o)| {
            for (k, row) in o.chunks_mut(len).enumerate() {
                env.observe(k, row);
            }
        });
    }

    /// The expert's action for every row (zeros for empty slots or at a recording's end).
    pub fn expert_actions(&self, out: &mut [[f64; 2]]) {
        assert_eq!(out.len(), self.rows());
        for (e, env) in self.envs.iter().enumerate() {
            for k in 0..self.slots {
                out[e * self.slots + k] = env.expert_action(k).unwrap_or([0.0; 2]);
            }
        }
    }
}
