//! The simulator core is the `vibe-sim` crate (shared with the policy runtime), re-exported here
//! so that the trainer's code names it `crate::sim`; [`bench`](mod@bench) is `vibe-train bench sim`.

pub use vibe_sim::*;

pub mod bench;
