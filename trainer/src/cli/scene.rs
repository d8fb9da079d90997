//! `vibe-train scene`: a Lanelet2 import, or the built-in roundabout's files.

use crate::synth::expert::ExpertConfig;
use crate::synth::files;
use clap::Subcommand;

/// `vibe-train scene`'s subcommands.
#[derive(Subcommand, Debug)]
pub enum SceneCommand {
    /// Import a Lanelet2 map (OSM XML: INTERACTION, inD, rounD) as a scene GeoJSON: road lanelets
    /// and areas become road, crosswalk lanelets and pedestrian-marking pairs crosswalks, islands
    /// and keepout areas obstacles, lanelets that leave the map numbered exits.
    ImportLanelet2(crate::cli::prepare::ImportLanelet2Args),
    /// The built-in four-arm roundabout: writes scene.geojson, camera.toml (the true camera),
    /// landmarks.csv (true positions) and trajectories.csv (rule-based expert traffic at 15 Hz),
    /// then prints the traffic's speed and time-gap distributions.
    Builtin(BuiltinArgs),
}

/// Arguments of `vibe-train scene builtin`.
#[derive(clap::Args, Debug)]
pub struct BuiltinArgs {
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Minutes of traffic.
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Seed of the traffic (arrivals, drivers, exits, pedestrians).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Mean car arrivals per hour on each arm.
    #[arg(long, default_value_t = 240.0)]
    pub cars_per_hour: f64,
    /// Mean pedestrian arrivals per hour at each crosswalk.
    #[arg(long, default_value_t = 60.0)]
    pub pedestrians_per_hour: f64,
    /// Where to draw the speed and time-gap histograms (PNG).
    #[arg(long)]
    pub plot: Option<std::path::PathBuf>,
    /// Pixel noise (standard deviation, seeded by --seed) added to the landmarks' image
    /// positions, as a person clicking them would make (0: exact).
    #[arg(long, default_value_t = 0.0)]
    pub landmark_noise_px: f64,
}

/// Run `vibe-train scene …`.
pub fn run(c: SceneCommand) -> anyhow::Result<()> {
    match c {
        SceneCommand::ImportLanelet2(a) => crate::cli::prepare::run_import_lanelet2(&a),
        SceneCommand::Builtin(a) => {
            let traffic = ExpertConfig {
                seed: a.seed,
                duration_s: a.minutes * 60.0,
                cars_per_hour: a.cars_per_hour,
                pedestrians_per_hour: a.pedestrians_per_hour,
            };
            builtin(&a.out, traffic, a.plot.as_deref(), a.landmark_noise_px)
        }
    }
}

fn builtin(
    out: &std::path::Path,
    traffic: ExpertConfig,
    plot: Option<&std::path::Path>,
    landmark_noise_px: f64,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        landmark_noise_px.is_finite() && landmark_noise_px >= 0.0,
        "--landmark-noise-px {landmark_noise_px}: must be a finite number >= 0"
    );
    let minutes = traffic.duration_s / 60.0;
    let started = std::time::Instant::now();
    let w = files::write_builtin(out, traffic)?;
    if landmark_noise_px > 0.0 {
        let path = out.join(files::LANDMARKS_FILE);
        let exact = vibe_shared::formats::landmarks::read_landmarks(&path)?;
        let mut rng = vibe_shared::rng::SplitMix64::new(traffic.seed ^ 0x1A2D_3A4C);
        let noisy: Vec<_> = exact
            .into_iter()
            .map(|mut l| {
                l.image.u += landmark_noise_px * rng.normal();
                l.image.v += landmark_noise_px * rng.normal();
                l
            })
            .collect();
        vibe_shared::formats::landmarks::write_landmarks(&path, &noisy)?;
        vibe_shared::outln!("landmarks given {landmark_noise_px} px of noise")?;
    }
    for p in &w.paths {
        vibe_shared::outln!("wrote {}", p.display())?;
    }
    let tracks: std::collections::BTreeSet<u32> = w.points.iter().map(|p| p.track_id).collect();
    vibe_shared::outln!(
        "{} landmarks; {minutes} min of traffic: {} tracks, {} rows, in {:.2} s",
        w.landmarks,
        tracks.len(),
        w.points.len(),
        started.elapsed().as_secs_f64()
    )?;
    vibe_shared::out!("{}", files::realism_table(&w.points))?;
    if let Some(p) = plot {
        vibe_shared::output::write_via_path(p, |tmp| files::realism_png(tmp, &w.points))?;
        vibe_shared::outln!("wrote {}", p.display())?;
    }
    Ok(())
}
