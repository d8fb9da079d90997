//! The nightly batch (`vibe-train batch`): a plan file ([`plan`]) names scenes, algorithms,
//! seeds and budget; [`graph`] turns it into steps with content-addressed outputs; the steps run
//! on this machine ([`local`]) or as Slurm jobs ([`slurm`]), each through [`step`]; [`summary`]
//! writes the status table and the HTML index; [`store`] keeps the records on disk.
//!
//! Nothing here schedules beyond one machine: on a cluster that is Slurm's work.

pub mod bench;
pub mod graph;
pub mod local;
pub mod plan;
pub mod slurm;
pub mod step;
pub mod store;
pub mod summary;
