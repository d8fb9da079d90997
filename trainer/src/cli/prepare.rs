//! The command-line arguments of `vibe-train prepare` and `vibe-train scene import-lanelet2`,
//! and what each runs.

use crate::prepare::{parse_fractions, ClassLimits, CollisionScope, PrepareConfig, Smoothing};
use anyhow::{bail, Context as _, Result};
use std::path::PathBuf;
use vibe_shared::formats::lanelet2::{self, GeoOrigin, ImportOptions, Projection};
use vibe_shared::RoadUserClass;

/// Arguments of `vibe-train prepare`.
#[derive(clap::Args, Debug)]
pub struct PrepareArgs {
    /// Trajectory CSV files (INTERACTION columns), one recording each (`--tracks a.csv b.csv` or
    /// the flag repeated).
    #[arg(long = "tracks", required = true, num_args = 1..)]
    pub tracks: Vec<PathBuf>,
    /// Scene GeoJSON: turns on the off-road check for vehicles.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Output folder: train.csv, validation.csv, test.csv, prepare_report.md, prepare_summary.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Frame rate of the inputs, Hz (default: inferred from the timestamps).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Fractions of each recording's time for train, validation and test.
    #[arg(long, default_value = "0.7,0.15,0.15")]
    pub split: String,
    /// Smoothing of the kept tracks: none, ma:N (centred moving average over N rows) or sg:N
    /// (Savitzky–Golay quadratic over N rows); N odd.
    #[arg(long, default_value = "none")]
    pub smooth: String,
    /// Resample the kept tracks to this rate, Hz.
    #[arg(long)]
    pub resample: Option<f64>,
    /// Which agents the collision check compares: off, vehicles or all.
    #[arg(long, default_value = "vehicles")]
    pub collisions: String,
    /// Shrink boxes by this much on every side before the collision test, metres.
    #[arg(long, default_value_t = 0.0)]
    pub collision_shrink: f64,
    /// Longest gap between consecutive rows of a track, seconds.
    #[arg(long, default_value_t = 0.5)]
    pub max_gap: f64,
    /// How long a vehicle may be off-road (with --scene), seconds.
    #[arg(long, default_value_t = 1.0)]
    pub off_road: f64,
    /// A vehicle's centre is off-road only this far beyond the drivable surface, metres (the
    /// simulator's tolerance; train's `[sim] offroad_tolerance_m`).
    #[arg(long, default_value_t = crate::sim::world::DEFAULT_OFFROAD_TOLERANCE_M)]
    pub offroad_tolerance: f64,
    /// Cut out rows whose position 1-σ (the edge's `pos_sigma_m` column) is above this many
    /// metres: the track goes on under a new id after each cut stretch, a piece of one row is
    /// dropped (`uncertain` in the report). Every input must carry the column.
    #[arg(long, value_name = "M")]
    pub max_sigma: Option<f64>,
    /// Override a class's limits: CLASS:SPEED,ACCEL,JERK (m/s, m/s², m/s³), e.g. car:40,8,40;
    /// repeatable.
    #[arg(long = "limit")]
    pub limits: Vec<String>,
}

impl PrepareArgs {
    /// The configuration these arguments describe.
    pub fn config(&self) -> Result<PrepareConfig> {
        let mut cfg = PrepareConfig {
            fps: self.fps,
            fractions: parse_fractions(&self.split)?,
            smoothing: Smoothing::parse(&self.smooth).map_err(|e| anyhow::anyhow!("--smooth: {e}"))?,
            resample_hz: self.resample,
            collisions: match self.collisions.as_str() {
                "off" => CollisionScope::Off,
                "vehicles" => CollisionScope::Vehicles,
                "all" => CollisionScope::All,
                other => bail!("--collisions: expected off, vehicles or all, got {other:?}"),
            },
            collision_shrink_m: self.collision_shrink,
            off_road_s: self.off_road,
            offroad_tolerance_m: self.offroad_tolerance,
            max_sigma_m: self.max_sigma,
            ..PrepareConfig::default()
        };
        cfg.kinematics.max_gap_s = self.max_gap;
        for l in &self.limits {
            let (class, values) =
                l.split_once(':').with_context(|| format!("--limit: expected CLASS:S,A,J, got {l:?}"))?;
            let class: RoadUserClass = class.parse().map_err(|e| anyhow::anyhow!("--limit: {e}"))?;
            let v: Vec<f64> = values
                .split(',')
                .map(|s| s.trim().parse::<f64>().ok().filter(|v| v.is_finite() && *v > 0.0))
                .collect::<Option<_>>()
                .with_context(|| format!("--limit {l}: limits must be positive numbers"))?;
            let [max_speed, max_accel, max_jerk] = v.as_slice() else {
                bail!("--limit {l}: expected three numbers: speed, acceleration, jerk")
            };
            cfg.kinematics
                .limits
                .insert(class, ClassLimits { max_speed: *max_speed, max_accel: *max_accel, max_jerk: *max_jerk });
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Run `vibe-train prepare` and print its summary lines.
pub fn run_prepare(args: &PrepareArgs) -> Result<()> {
    let cfg = args.config()?;
    let inputs: Vec<&std::path::Path> = args.tracks.iter().map(PathBuf::as_path).collect();
    vibe_shared::output::refuse_duplicate_inputs(&inputs)?;
    let s = crate::prepare::run(&args.tracks, args.scene.as_deref(), &args.out, &cfg)?;
    vibe_shared::outln!(
        "dropped {} of {} tracks ({:.2} %), {:.2} % of the rows; {} tracks cut at split boundaries",
        s.tracks_dropped,
        s.tracks_in,
        100.0 * s.fraction_dropped,
        100.0 * s.fraction_rows_dropped,
        s.tracks_cut
    )?;
    for (reason, n) in &s.by_reason {
        vibe_shared::outln!("  {reason}: {n}")?;
    }
    for sp in &s.splits {
        vibe_shared::outln!(
            "wrote {} ({} tracks, {} rows, frames {}–{})",
            sp.file,
            sp.tracks,
            sp.rows,
            sp.frames.0,
            sp.frames.1
        )?;
    }
    vibe_shared::outln!("wrote {}", args.out.join("prepare_report.md").display())?;
    vibe_shared::outln!("wrote {}", args.out.join("prepare_summary.json").display())?;
    Ok(())
}

/// Arguments of `vibe-train scene import-lanelet2`.
#[derive(clap::Args, Debug)]
pub struct ImportLanelet2Args {
    /// The Lanelet2 map (OSM XML), e.g. an INTERACTION, inD or rounD map.
    #[arg(long)]
    pub map: PathBuf,
    /// Where to write the scene GeoJSON.
    #[arg(long)]
    pub out: PathBuf,
    /// Origin of the UTM projection, LAT,LON degrees (INTERACTION: 0,0 for every map).
    #[arg(long, default_value = "0,0")]
    pub origin: String,
    /// Instead of --origin: subtract this UTM position, ZONE,EASTING,NORTHING (inD / rounD / exiD:
    /// 32 and the recording's xUtmOrigin, yUtmOrigin).
    #[arg(long, conflicts_with = "local_xy")]
    pub utm_offset: Option<String>,
    /// Use the nodes' local_x / local_y tags (by default they are used when every node has them).
    #[arg(long)]
    pub local_xy: bool,
    /// Use lat/lon even when every node has local_x / local_y tags.
    #[arg(long, conflicts_with_all = ["local_xy", "utm_offset"])]
    pub lat_lon: bool,
    /// A lanelet without successor is an exit when going on this far in its final direction
    /// leaves the road's bounding box, metres (the default "inf": every lanelet without successor,
    /// wherever it ends).
    #[arg(long, default_value_t = f64::INFINITY)]
    pub exit_margin: f64,
}

impl ImportLanelet2Args {
    /// The importer's options.
    pub fn options(&self) -> Result<ImportOptions> {
        let origin = GeoOrigin::parse(&self.origin).map_err(|e| anyhow::anyhow!("--origin: {e}"))?;
        let projection = if self.local_xy {
            Projection::LocalXy
        } else if let Some(u) = &self.utm_offset {
            let parts: Vec<&str> = u.split(',').map(str::trim).collect();
            let [zone, e, n] = parts.as_slice() else { bail!("--utm-offset: expected ZONE,EASTING,NORTHING") };
            let zone: u8 = zone.parse().ok().filter(|z| (1..=60).contains(z)).context("--utm-offset: zone 1–60")?;
            let num = |s: &str| s.parse::<f64>().ok().filter(|v| v.is_finite());
            let (Some(easting), Some(northing)) = (num(e), num(n)) else {
                bail!("--utm-offset: easting and northing must be numbers")
            };
            Projection::UtmOffset { zone, easting, northing }
        } else if self.lat_lon {
            Projection::Utm(origin)
        } else {
            Projection::Auto(origin)
        };
        if self.exit_margin.is_nan() {
            bail!("--exit-margin: not a number");
        }
        Ok(ImportOptions { projection, exit_margin_m: self.exit_margin })
    }
}

/// Run `vibe-train scene import-lanelet2`: write the scene and print the import report.
pub fn run_import_lanelet2(args: &ImportLanelet2Args) -> Result<()> {
    let imported = lanelet2::read_lanelet2(&args.map, &args.options()?)?;
    vibe_shared::formats::scene::write_scene(&args.out, &imported.scene)?;
    vibe_shared::out!("{}", imported.report.summary())?;
    vibe_shared::outln!("wrote {}", args.out.display())?;
    Ok(())
}
