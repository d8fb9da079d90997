//! `vibe-train calibrate`: solve a camera from a landmarks file, write the camera TOML with its
//! residual report, print the per-landmark table and the leave-one-out ground error, and draw the
//! map-frame PNG (landmarks, where their image points land, expected ground error heat map).

use anyhow::{bail, Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use vibe_calib::{leave_one_out, solve, Calibration, SolveOptions, Suggestion};
use vibe_shared::formats::camera::{write_camera, ImageSize};
use vibe_shared::formats::landmarks::{read_landmarks, read_landmarks_satellite, Landmark, SatelliteFrame};
use vibe_shared::GroundPoint;

pub mod bench;
pub mod map;

/// What `vibe-train calibrate` was asked to do.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateRequest {
    /// The landmarks CSV (`name,u,v,x,y`, or `name,u,v,px,py` with a satellite frame).
    pub landmarks: PathBuf,
    /// The satellite frame, for the `px,py` form.
    pub satellite: Option<SatelliteFrame>,
    /// Size of the camera's frames.
    pub image: ImageSize,
    /// Where to write the camera TOML.
    pub out: PathBuf,
    /// Where to draw the map PNG, if anywhere.
    pub report_png: Option<PathBuf>,
    /// The solve's settings (seed included).
    pub options: SolveOptions,
    /// How many more landmarks to suggest (0: none).
    pub suggest: usize,
}

/// What the command produced.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateOutcome {
    /// The solve.
    pub calibration: Calibration,
    /// Leave-one-out ground error per inlier landmark, metres.
    pub leave_one_out: Vec<(String, Option<f64>)>,
    /// The table printed to the user.
    pub table: String,
    /// Where more landmarks would help most, best first ([`vibe_calib::Calibration::suggest`]),
    /// and the predicted RMS ground error over the view before them.
    pub suggestions: (Vec<Suggestion>, f64),
}

/// The advisor's grid over the image (columns, rows): its cells are both the candidate places
/// and the view over which the predicted error is averaged.
pub const SUGGEST_GRID: (usize, usize) = (16, 12);

/// The advisor's view ends this far from the camera's foot, metres (beyond, the ground is too
/// foreshortened for tracking and would dominate the average).
pub const SUGGEST_RANGE_M: f64 = 80.0;

/// The largest image side `calibrate` accepts, pixels (beyond any camera's sensor).
pub const MAX_IMAGE_SIDE: u32 = 16_384;

/// How far outside the image a landmark may be clicked, as a fraction of the image's side.
pub const LANDMARK_MARGIN: f64 = 0.02;

/// Parses `WxH` (e.g. `1920x1080`), each side 16 to [`MAX_IMAGE_SIDE`] pixels.
pub fn parse_image_size(s: &str) -> Result<ImageSize> {
    use vibe_shared::geom::SizeError;
    let (width, height) = vibe_shared::geom::parse_wxh_parts(s, 16..=MAX_IMAGE_SIDE).map_err(|e| match e {
        SizeError::NotWxH => anyhow::anyhow!("image size {s:?}: expected WxH, e.g. 1920x1080"),
        SizeError::BadWidth(why) => anyhow::anyhow!("image size {s:?}: bad width: {why}"),
        SizeError::BadHeight(why) => anyhow::anyhow!("image size {s:?}: bad height: {why}"),
        SizeError::OutOfRange => {
            anyhow::anyhow!("image size {s:?}: width and height must be between 16 and {MAX_IMAGE_SIDE} pixels")
        }
    })?;
    Ok(ImageSize { width, height })
}

/// Refuses landmarks whose pixel lies outside the image (beyond [`LANDMARK_MARGIN`]): the image
/// size is wrong, or the landmark was clicked on another image.
pub fn check_landmarks_in_image(path: &Path, lms: &[Landmark], image: ImageSize) -> Result<()> {
    let (w, h) = (f64::from(image.width), f64::from(image.height));
    let (mu, mv) = (LANDMARK_MARGIN * w, LANDMARK_MARGIN * h);
    for (i, l) in lms.iter().enumerate() {
        let (u, v) = (l.image.u, l.image.v);
        if !(-mu..=w + mu).contains(&u) || !(-mv..=h + mv).contains(&v) {
            bail!(
                "{}: landmark `{}` (row {}): pixel ({u}, {v}) is outside the {}x{} image (margin {:.0} %): is --image-size right, or was it clicked on another image?",
                path.display(),
                l.name,
                i + 1,
                image.width,
                image.height,
                LANDMARK_MARGIN * 100.0
            );
        }
    }
    Ok(())
}

/// Refuses a solved camera that no real installation has: below 0.3 m or above 1 km over the
/// ground, more than 5 km from its landmarks, or a focal length outside 0.05–50 image widths.
pub fn check_plausible(path: &Path, lms: &[Landmark], cal: &Calibration) -> Result<()> {
    let c = &cal.camera;
    let centre = c.centre();
    let width = f64::from(c.image.width);
    let fx = c.intrinsics.fx;
    let n = lms.len().max(1) as f64;
    let (mx, my) = lms.iter().fold((0.0, 0.0), |(x, y), l| (x + l.ground.x / n, y + l.ground.y / n));
    let distance = ((centre.x - mx).powi(2) + (centre.y - my).powi(2)).sqrt();
    let why = if !(centre.iter().all(|v| v.is_finite()) && fx.is_finite()) {
        Some("the solve did not converge to finite numbers".to_string())
    } else if !(0.3..=1000.0).contains(&centre.z) {
        Some(format!("the camera would be {:.2} m above the ground (plausible: 0.3 to 1000 m)", centre.z))
    } else if distance > 5000.0 {
        Some(format!("the camera would be {:.0} m from its landmarks (plausible: within 5 km)", distance))
    } else if !(0.05 * width..=50.0 * width).contains(&fx) {
        Some(format!(
            "the focal length would be {fx:.1} px for a {width}-px-wide image (plausible: 0.05 to 50 image widths)"
        ))
    } else {
        None
    };
    match why {
        Some(why) => bail!(
            "{}: no plausible camera from these landmarks: {why}; check --image-size and the landmarks' pixels and metres",
            path.display()
        ),
        None => Ok(()),
    }
}

/// Reads the landmarks of a request (either form).
pub fn load_landmarks(path: &Path, satellite: Option<&SatelliteFrame>) -> Result<Vec<Landmark>> {
    Ok(match satellite {
        Some(f) => read_landmarks_satellite(path, f)?,
        None => read_landmarks(path)?,
    })
}

/// Runs the command: solve, write, draw; returns the outcome (the caller prints the table).
pub fn run(req: &CalibrateRequest) -> Result<CalibrateOutcome> {
    vibe_shared::output::check_output(&req.out, &[&req.landmarks])?;
    if let Some(png) = &req.report_png {
        vibe_shared::output::check_output(png, &[&req.landmarks, &req.out])?;
    }
    let lms = load_landmarks(&req.landmarks, req.satellite.as_ref())?;
    check_landmarks_in_image(&req.landmarks, &lms, req.image)?;
    let cal = solve(&lms, req.image, &req.options)
        .with_context(|| format!("calibrating from {}", req.landmarks.display()))?;
    check_plausible(&req.landmarks, &lms, &cal)?;
    let loo = leave_one_out(&lms, &cal, &req.options);
    let mut file = cal.camera.to_file();
    let mut report = cal.report();
    let loo_rms = rms(loo.iter().filter_map(|(_, e)| *e));
    if let Some(note) = report.note.as_mut() {
        let _ = write!(note, "; leave-one-out ground RMS {loo_rms:.3} m");
    }
    file.report = Some(report);
    write_camera(&req.out, &file)?;
    let suggestions =
        if req.suggest > 0 { cal.suggest(req.suggest, SUGGEST_GRID, SUGGEST_RANGE_M) } else { (Vec::new(), f64::NAN) };
    if let Some(png) = &req.report_png {
        vibe_shared::output::write_via_path(png, |tmp| map::draw(tmp, &lms, &cal, &suggestions.0))?;
    }
    let mut table = table(&lms, &cal, &loo);
    if req.suggest > 0 {
        table.push_str(&suggestion_table(&suggestions));
    }
    Ok(CalibrateOutcome { calibration: cal, leave_one_out: loo, table, suggestions })
}

/// The advisor's answer as text: one line per suggested landmark.
pub fn suggestion_table((list, before): &(Vec<Suggestion>, f64)) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "where {} more landmark{} would help most (predicted RMS ground error over the view within {SUGGEST_RANGE_M:.0} m, parameters' part, now {before:.3} m):",
        list.len(),
        if list.len() == 1 { "" } else { "s" }
    );
    if list.is_empty() {
        let _ = writeln!(s, "  none: the view has no cell the solved camera maps to the ground");
    }
    for (k, g) in list.iter().enumerate() {
        let _ = writeln!(
            s,
            "  {}. near pixel ({:.0}, {:.0}), on the ground near ({:.1}, {:.1}) m: predicted {:.3} m after it",
            k + 1,
            g.image.u,
            g.image.v,
            g.ground.x,
            g.ground.y,
            g.rms_after_m
        );
    }
    s
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), e| (s + e * e, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// The per-landmark residual table (pixels and metres, leave-one-out metres, inlier or not).
pub fn table(lms: &[Landmark], cal: &Calibration, loo: &[(String, Option<f64>)]) -> String {
    let mut s = String::new();
    let width = lms.iter().map(|l| l.name.chars().count()).max().unwrap_or(4).max(8);
    let _ = writeln!(s, "{:<width$}  {:>9}  {:>9}  {:>11}  kept", "landmark", "resid px", "resid m", "leave-1 m");
    let fmt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
    for r in &cal.residuals {
        let l1 = loo.iter().find(|(n, _)| n == &r.name).and_then(|(_, e)| *e);
        let _ = writeln!(
            s,
            "{:<width$}  {:>9.2}  {:>9}  {:>11}  {}",
            r.name,
            r.px,
            fmt(r.m),
            fmt(l1),
            if r.inlier { "yes" } else { "REJECTED" }
        );
    }
    let c = &cal.camera;
    let centre = c.centre();
    let _ = writeln!(
        s,
        "inlier RMS {:.2} px, {:.3} m; leave-one-out ground RMS {:.3} m over {} landmarks",
        cal.rms_px,
        cal.rms_ground_m,
        rms(loo.iter().filter_map(|(_, e)| *e)),
        loo.len()
    );
    let rejected = cal.rejected();
    if !rejected.is_empty() {
        let _ = writeln!(s, "rejected as wrong: {}", rejected.join(", "));
    }
    let _ = writeln!(
        s,
        "camera at ({:.2}, {:.2}, {:.2}) m; fx {:.1} fy {:.1} cx {:.1} cy {:.1}; k1 {:.4} k2 {:.4} p1 {:.5} p2 {:.5} k3 {:.4}",
        centre.x,
        centre.y,
        centre.z,
        c.intrinsics.fx,
        c.intrinsics.fy,
        c.intrinsics.cx,
        c.intrinsics.cy,
        c.distortion.k1,
        c.distortion.k2,
        c.distortion.p1,
        c.distortion.p2,
        c.distortion.k3
    );
    let _ = writeln!(s, "method: {}", cal.note);
    s
}

/// The ground point where a landmark's image point lands under the solved camera.
pub fn landed(cal: &Calibration, l: &Landmark) -> Option<GroundPoint> {
    cal.camera.pixel_to_ground(l.image, 0.0).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use vibe_calib::synthetic::{scene, SceneSpec};
    use vibe_shared::formats::camera::read_camera;
    use vibe_shared::formats::landmarks::write_landmarks;

    #[test]
    fn image_size_parses() {
        assert_eq!(parse_image_size("1920x1080").unwrap(), ImageSize { width: 1920, height: 1080 });
        assert!(parse_image_size("1920").is_err());
        assert!(parse_image_size("0x10").is_err());
        assert!(parse_image_size("ax10").is_err());
    }

    fn synthetic(dir: &Path) -> (PathBuf, ImageSize) {
        let s = scene(&SceneSpec {
            height_m: 9.0,
            tilt_deg: 30.0,
            focal_px: 1100.0,
            k1: 0.0,
            image: ImageSize { width: 1280, height: 720 },
            landmarks: 12,
            noise_px: 0.5,
            wrong_fraction: 0.0,
            seed: 4,
        });
        let lm = dir.join("l.csv");
        write_landmarks(&lm, &s.landmarks).unwrap();
        (lm, s.truth.image)
    }

    fn request(lm: &Path, image: ImageSize, out: PathBuf) -> CalibrateRequest {
        CalibrateRequest {
            landmarks: lm.to_path_buf(),
            satellite: None,
            image,
            out,
            report_png: None,
            options: SolveOptions::default(),
            suggest: 0,
        }
    }

    #[test]
    fn image_sizes_no_camera_has_are_refused() {
        for bad in ["1x1", "4294967295x4294967295", "16385x720", "1280x15"] {
            let e = parse_image_size(bad).unwrap_err().to_string();
            assert!(e.contains("between 16 and 16384 pixels"), "{bad}: {e}");
        }
        assert!(parse_image_size("16384x16").is_ok());
    }

    #[test]
    fn landmarks_outside_the_image_are_named_and_nothing_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let (lm, _) = synthetic(dir.path());
        let out = dir.path().join("camera.toml");
        // the probe's case: 1280×720 landmarks with --image-size 64x64 (1x1 is refused earlier)
        let e = run(&request(&lm, ImageSize { width: 64, height: 64 }, out.clone())).unwrap_err().to_string();
        assert!(e.contains("l.csv: landmark") && e.contains("is outside the 64x64 image"), "{e}");
        assert!(!out.exists());
        // every landmark 3000 px outside a right-sized image
        let mut far = vibe_shared::formats::landmarks::read_landmarks(&lm).unwrap();
        for l in &mut far {
            l.image.u += 3000.0;
        }
        write_landmarks(&lm, &far).unwrap();
        let e = run(&request(&lm, ImageSize { width: 1280, height: 720 }, out.clone())).unwrap_err().to_string();
        assert!(e.contains("is outside the 1280x720 image"), "{e}");
        assert!(!out.exists());
    }

    #[test]
    fn an_implausible_camera_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (lm, image) = synthetic(dir.path());
        let ok = run(&request(&lm, image, dir.path().join("camera.toml"))).unwrap();
        assert!(check_plausible(&lm, &vibe_shared::formats::landmarks::read_landmarks(&lm).unwrap(), &ok.calibration)
            .is_ok());
        let mut low = ok.calibration.clone();
        low.camera.translation = -(low.camera.rotation * nalgebra::Vector3::new(0.0, 0.0, 0.03));
        let lms = vibe_shared::formats::landmarks::read_landmarks(&lm).unwrap();
        let e = check_plausible(&lm, &lms, &low).unwrap_err().to_string();
        assert!(e.contains("0.03 m above the ground"), "{e}");
        let mut far = ok.calibration.clone();
        far.camera.translation = -(far.camera.rotation * nalgebra::Vector3::new(2.5e7, 0.0, 10.0));
        let e = check_plausible(&lm, &lms, &far).unwrap_err().to_string();
        assert!(e.contains("m from its landmarks"), "{e}");
    }

    #[test]
    fn devices_fifos_and_inputs_are_never_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let (lm, image) = synthetic(dir.path());
        // --out /dev/null is refused before the solve (the check writes nothing)
        let e = run(&request(&lm, image, PathBuf::from("/dev/null"))).unwrap_err().to_string();
        assert!(e.contains("/dev/null: is a character device, not a regular file"), "{e}");
        use std::os::unix::fs::FileTypeExt as _;
        assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());
        let e = run(&request(&lm, image, lm.clone())).unwrap_err().to_string();
        assert!(e.contains("is also an input"), "{e}");
        let sub = dir.path().join("sub");
        std::fs::create_dir(&sub).unwrap();
        let e = run(&request(&lm, image, sub.clone())).unwrap_err().to_string();
        assert!(e.contains("is a directory"), "{e}");
        assert!(sub.is_dir());
    }

    #[test]
    fn calibrates_writes_and_draws() {
        let s = scene(&SceneSpec {
            height_m: 9.0,
            tilt_deg: 30.0,
            focal_px: 1100.0,
            k1: -0.2,
            image: ImageSize { width: 1280, height: 720 },
            landmarks: 14,
            noise_px: 1.0,
            wrong_fraction: 0.15,
            seed: 9,
        });
        let dir = tempfile::tempdir().unwrap();
        let lm = dir.path().join("l.csv");
        write_landmarks(&lm, &s.landmarks).unwrap();
        let req = CalibrateRequest {
            landmarks: lm,
            satellite: None,
            image: s.truth.image,
            out: dir.path().join("camera.toml"),
            report_png: Some(dir.path().join("map.png")),
            options: SolveOptions::default(),
            suggest: 3,
        };
        let out = run(&req).unwrap();
        let cam = read_camera(&req.out).unwrap();
        let rep = cam.report.unwrap();
        assert_eq!(rep.landmarks.len(), 14);
        let rejected: Vec<_> = rep.landmarks.iter().filter(|l| !l.inlier).map(|l| l.name.clone()).collect();
        assert_eq!(rejected, s.wrong);
        assert!(out.table.contains("REJECTED"));
        assert_eq!(out.suggestions.0.len(), 3);
        assert!(out.table.contains("where 3 more landmarks would help most"), "{}", out.table);
        assert!(std::fs::metadata(dir.path().join("map.png")).unwrap().len() > 1000);
        // the satellite form: pixels of a 0.05 m/px image (y down), converted on load
        let sat = dir.path().join("sat.csv");
        let mut text = String::from("name,u,v,px,py\n");
        for l in &s.landmarks {
            text.push_str(&format!(
                "{},{},{},{},{}\n",
                l.name,
                l.image.u,
                l.image.v,
                l.ground.x / 0.05,
                -l.ground.y / 0.05
            ));
        }
        std::fs::write(&sat, text).unwrap();
        let frame = SatelliteFrame { metres_per_pixel: 0.05, origin_px: (0.0, 0.0), rotation_rad: 0.0 };
        let sreq = CalibrateRequest { landmarks: sat, satellite: Some(frame), report_png: None, ..req.clone() };
        let sout = run(&sreq).unwrap();
        assert!((sout.calibration.rms_px - out.calibration.rms_px).abs() < 1e-6);
        // a bad file is an error naming it, not a panic
        let bad = CalibrateRequest { landmarks: dir.path().join("missing.csv"), ..req };
        assert!(run(&bad).is_err());
    }
}
