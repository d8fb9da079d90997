//! `vibe-edge ship`: the export folder's completed hour files to the trainer, once or on watch.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::Args;

use crate::ship::Shipper;

/// Arguments of `vibe-edge ship`.
#[derive(Args, Debug)]
pub struct ShipArgs {
    /// The runtime's configuration file: `[export] dir` is what ships, `[ship]` where and how.
    #[arg(long, default_value = "/etc/vibe/edge.toml")]
    pub config: PathBuf,
    /// Keep shipping every `[ship] interval_s` until SIGINT or SIGTERM (what `vibe-edge run` does
    /// beside the pipeline); without it, one pass and exit (status 1 if a file failed).
    #[arg(long)]
    pub watch: bool,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

/// `vibe-edge ship`.
pub fn run(args: &ShipArgs) -> anyhow::Result<()> {
    let loaded = crate::config::load(&args.config)?;
    let Some(shipper) = Shipper::from_config(&loaded)? else {
        anyhow::bail!("{}: [ship] dest is empty: nothing to ship to (user@host:/folder)", args.config.display());
    };
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        libc::signal(libc::SIGINT, on_stop as extern "C" fn(libc::c_int) as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_stop as extern "C" fn(libc::c_int) as libc::sighandler_t);
    }
    let dir = loaded.export_dir();
    if args.watch {
        eprintln!(
            "shipping {} to {} every {} s until stopped",
            dir.display(),
            shipper.destination(),
            loaded.config.ship.interval_s
        );
        shipper.watch(&STOP, |r| {
            if !r.shipped.is_empty() || !r.failed.is_empty() {
                eprintln!("{}", summary(r));
            }
        });
        return Ok(());
    }
    let r = shipper.pass(&STOP)?;
    eprintln!("{} ({} to {})", summary(&r), dir.display(), shipper.destination());
    for (_, e) in &r.failed {
        eprintln!("  {e}");
    }
    anyhow::ensure!(r.failed.is_empty(), "{} of the completed files were not shipped", r.failed.len());
    anyhow::ensure!(!r.stopped, "stopped before every file was shipped");
    Ok(())
}

fn summary(r: &crate::ship::PassReport) -> String {
    format!(
        "shipped {} files ({} bytes); {} failed; {} shipped before",
        r.shipped.len(),
        r.bytes,
        r.failed.len(),
        r.already
    )
}
