//! `vibe-train calibrate`: landmarks → camera TOML, residual table, map PNG.

/// Arguments of `vibe-train calibrate`.
#[derive(clap::Args, Debug)]
pub struct CalibrateArgs {
    /// Landmarks CSV: `name,u,v,x,y` (map metres) or `name,u,v,px,py` (satellite pixels, needs
    /// --satellite-mpp).
    #[arg(long)]
    pub landmarks: std::path::PathBuf,
    /// Metres per satellite pixel (for the `px,py` form).
    #[arg(long)]
    pub satellite_mpp: Option<f64>,
    /// Satellite pixel of the map origin, `px,py`.
    #[arg(long, default_value = "0,0")]
    pub satellite_origin: String,
    /// Angle from the satellite image's +px axis to the map's +x axis, counter-clockwise, degrees.
    #[arg(long, default_value_t = 0.0)]
    pub satellite_rotation_deg: f64,
    /// Size of the camera's frames, `WxH` (e.g. 1920x1080).
    #[arg(long)]
    pub image_size: String,
    /// Where to write the camera TOML.
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Also name the image regions where N more landmarks would reduce the predicted ground
    /// error most (printed, and drawn on the --report-png map as green stars).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub suggest: usize,
    /// Where to draw the map PNG (landmarks, reprojections, expected ground error heat map).
    #[arg(long)]
    pub report_png: Option<std::path::PathBuf>,
    /// Seed of the RANSAC sampler.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Run `vibe-train calibrate`.
pub fn run(a: CalibrateArgs) -> anyhow::Result<()> {
    use crate::calibrate::{parse_image_size, run, CalibrateRequest};
    use anyhow::Context as _;
    let satellite = match a.satellite_mpp {
        None => None,
        Some(mpp) => {
            let (px, py) = a.satellite_origin.split_once(',').context("--satellite-origin: expected px,py")?;
            let origin = (
                px.trim().parse::<f64>().context("--satellite-origin px")?,
                py.trim().parse::<f64>().context("--satellite-origin py")?,
            );
            Some(vibe_shared::formats::landmarks::SatelliteFrame {
                metres_per_pixel: mpp,
                origin_px: origin,
                rotation_rad: a.satellite_rotation_deg.to_radians(),
            })
        }
    };
    let req = CalibrateRequest {
        landmarks: a.landmarks,
        satellite,
        image: parse_image_size(&a.image_size)?,
        out: a.out,
        report_png: a.report_png,
        options: vibe_calib::SolveOptions { seed: a.seed, ..vibe_calib::SolveOptions::default() },
        suggest: a.suggest,
    };
    let out = run(&req)?;
    vibe_shared::out!("{}", out.table)?;
    vibe_shared::outln!("wrote {}", req.out.display())?;
    if let Some(p) = &req.report_png {
        vibe_shared::outln!("wrote {}", p.display())?;
    }
    Ok(())
}
