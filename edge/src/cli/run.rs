//! `vibe-edge run` (the pipeline, as threads or supervised stage processes) and `vibe-edge
//! stage` (one stage process, started by `run --processes`).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use crate::config::{self, StageMode};
use crate::pipeline::stages::{run_stage, Stage, StageContext};
use crate::telemetry::{Endpoint, Metrics};

/// Arguments of `vibe-edge run`.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The configuration file (`vibe-edge config --example` prints a commented one).
    #[arg(long, value_name = "edge.toml")]
    pub config: PathBuf,
    /// Pace a file at its own frame rate, like a camera: slow stages then drop the oldest
    /// frames (counted) instead of slowing the source. Without it a file is processed as fast
    /// as the stages allow, losslessly.
    #[arg(long)]
    pub realtime: bool,
    /// Run each stage as its own process under a supervisor that restarts a stage that died
    /// (same as `pipeline.mode = "processes"`).
    #[arg(long)]
    pub processes: bool,
}

/// The stages `vibe-edge stage` runs.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum StageArg {
    /// Reads the video and publishes frames into shared memory.
    Source,
    /// Runs the ONNX detector on the frames, in place.
    Detector,
    /// Runs the ViBe tracker on the detections.
    Tracker,
    /// Writes confirmed tracks to disk, crash-safe.
    Exporter,
}

/// Arguments of `vibe-edge stage`.
#[derive(clap::Args, Debug)]
pub struct StageArgs {
    /// Which stage.
    #[arg(value_enum)]
    pub name: StageArg,
    /// The configuration file.
    #[arg(long, value_name = "edge.toml")]
    pub config: PathBuf,
    /// Real-time mode (as for `run`).
    #[arg(long)]
    pub realtime: bool,
    /// Set by the supervisor when it restarts a stage whose upstream already finished: the
    /// stage passes the end of the stream on at once.
    #[arg(long, hide = true)]
    pub upstream_done: bool,
}

/// `vibe-edge run`.
pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let loaded = Arc::new(config::load(&args.config)?);
    // One run per export folder: a second one would interleave and duplicate rows.
    let _lock = crate::export::ExportLock::acquire(&loaded.export_dir())?;
    let metrics = Metrics::new();
    let port = loaded.config.metrics.port;
    let _endpoint = if port != 0 { Some(Endpoint::start(port, Arc::clone(&metrics))?) } else { None };
    // [ship]: completed hours to the trainer beside the pipeline (stopped when this returns)
    let _ship = match crate::ship::Shipper::from_config(&loaded)? {
        Some(s) => {
            tracing::info!("shipping completed hours to {} every {} s", s.destination(), loaded.config.ship.interval_s);
            Some(crate::ship::ShipThread::spawn(s, Arc::clone(&metrics))?)
        }
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let processes = args.processes || loaded.config.pipeline.mode == StageMode::Processes;
    let mut notifier = crate::service::Notifier::from_env(processes, port);
    if processes {
        let (report, restarts) =
            crate::supervisor::run_processes(&loaded, args.realtime, metrics, stop, notifier.as_mut())?;
        if let Some(n) = &notifier {
            n.stopping();
        }
        eprintln!(
            "ran 4 stage processes for {:.1} s; restarts: source {}, detector {}, tracker {}, exporter {}",
            report.elapsed.as_secs_f64(),
            restarts[0],
            restarts[1],
            restarts[2],
            restarts[3]
        );
        return Ok(());
    }
    let terminal = std::io::stderr().is_terminal();
    let bar = crate::cli::progress_bar(terminal);
    let (cfg, m, s, b) = (Arc::clone(&loaded), Arc::clone(&metrics), Arc::clone(&stop), bar.clone());
    let realtime = args.realtime;
    let handle = std::thread::spawn(move || crate::pipeline::run_threads(cfg, realtime, m, s, b));
    let dropped = |m: &Metrics| {
        ["queue_full", "no_consumer"]
            .iter()
            .map(|r| Metrics::counter(&m.frames_dropped, "reason", r).get())
            .sum::<u64>()
    };
    while !handle.is_finished() {
        std::thread::sleep(Duration::from_millis(250));
        if let Some(n) = notifier.as_mut() {
            n.tick(&metrics);
        }
        bar.set_message(format!(
            "dropped {} | tracks {} | rows acked {}",
            dropped(&metrics),
            metrics.tracks_confirmed.get(),
            metrics.rows_acked.get()
        ));
    }
    if let Some(n) = &notifier {
        n.stopping();
    }
    let report = handle.join().map_err(|_| anyhow::anyhow!("the pipeline thread panicked"))??;
    let secs = report.elapsed.as_secs_f64();
    eprintln!(
        "processed {} frames in {secs:.1} s ({:.1} frames/s); dropped {}; skipped by source.rate_hz {}; {} rows acknowledged in {}",
        report.frames,
        report.frames as f64 / secs.max(1e-9),
        dropped(&metrics),
        Metrics::counter(&metrics.frames_dropped, "reason", "rate").get(),
        metrics.rows_acked.get(),
        loaded.export_dir().display()
    );
    eprint!("{}", report.summary);
    match report.ended_early {
        // As `detect` does: every good frame was processed and its rows exported; exit 1.
        Some(why) => Err(anyhow::anyhow!("{why}")),
        None => Ok(()),
    }
}

extern "C" fn on_upstream_finished(_: libc::c_int) {
    crate::pipeline::stages::UPSTREAM_FINISHED.store(true, std::sync::atomic::Ordering::Relaxed);
}

/// `vibe-edge stage NAME`.
pub fn stage(args: &StageArgs) -> anyhow::Result<()> {
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        libc::signal(libc::SIGUSR1, on_upstream_finished as extern "C" fn(libc::c_int) as libc::sighandler_t);
    }
    let loaded = Arc::new(config::load(&args.config)?);
    let stage = match args.name {
        StageArg::Source => Stage::Source,
        StageArg::Detector => Stage::Detector,
        StageArg::Tracker => Stage::Tracker,
        StageArg::Exporter => Stage::Exporter,
    };
    let metrics = Metrics::new();
    let port = loaded.config.metrics.port;
    let _endpoint = if port != 0 {
        let p = port.saturating_add(1 + stage as u16);
        match Endpoint::start(p, Arc::clone(&metrics)) {
            Ok(e) => Some(e),
            Err(e) => {
                // a restarted stage may find its port still held for a moment: keep running
                tracing::warn!("{e:#}");
                None
            }
        }
    } else {
        None
    };
    let ctx = StageContext {
        config: loaded,
        realtime: args.realtime,
        metrics: Arc::clone(&metrics),
        stop: Arc::new(AtomicBool::new(false)),
        progress: indicatif::ProgressBar::hidden(),
        upstream_done: args.upstream_done,
        item_probe: None,
        ended_early: Default::default(),
    };
    run_stage(stage, &ctx)?;
    let s = metrics.summary();
    if !s.is_empty() {
        tracing::info!("{}", s.trim_end());
    }
    Ok(())
}
