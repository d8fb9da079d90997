//! `vibe-train average`: one policy from the mean of a run's snapshots ([`crate::learn::average`]).

use anyhow::Result;
use std::path::PathBuf;

/// Arguments of `vibe-train average`.
#[derive(clap::Args, Debug)]
pub struct AverageArgs {
    /// The training output folder whose `snapshots/policy_eNNNNN.ot` are averaged.
    #[arg(long, value_name = "RUN")]
    pub run: PathBuf,
    /// First epoch averaged (snapshots from this epoch on).
    #[arg(long, value_name = "E", default_value_t = 0)]
    pub from_epoch: usize,
    /// Last epoch averaged (default: the last snapshot).
    #[arg(long, value_name = "E")]
    pub to_epoch: Option<usize>,
    /// The weights file to write (default: RUN/average.ot); `vibe-train eval --run` and
    /// `vibe-train export --weights` take it like any snapshot of the run.
    #[arg(long, value_name = "FILE.ot")]
    pub out: Option<PathBuf>,
}

/// `vibe-train average`.
pub fn run(a: &AverageArgs) -> Result<()> {
    let out = a.out.clone().unwrap_or_else(|| a.run.join("average.ot"));
    let epochs = crate::learn::average::write_average(&a.run, a.from_epoch, a.to_epoch.unwrap_or(usize::MAX), &out)?;
    let (first, last) = (epochs[0], epochs[epochs.len() - 1]);
    vibe_shared::outln!("{}: the mean of {} snapshots (epochs {first}..{last})", out.display(), epochs.len())?;
    Ok(())
}
