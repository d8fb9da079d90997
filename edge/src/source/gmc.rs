//! Global motion between consecutive frames from the pixels (BoT-SORT's sparse optical flow):
//! corners of the previous frame (`goodFeaturesToTrack`), followed into the next frame by
//! pyramidal Lucas–Kanade, and a similarity (shift, rotation, zoom) fitted to the pairs with
//! RANSAC (`estimateAffinePartial2D`), so the people and cars that move on their own are outliers.
//! Frames wider than 640 pixels are halved first (as BoT-SORT does), the motion given in full
//! pixels.

use std::path::Path;

use opencv::core::{no_array, Mat, Point2f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgproc, video};

use super::{SourceError, VideoSource};
use crate::track::cmc::ImageMotion;

/// Fewest corner pairs that make an estimate.
const MIN_PAIRS: usize = 10;

/// The motion from each frame to the next of one video.
#[derive(Default)]
pub struct GlobalMotion {
    prev: Mat,
    gray: Mat,
    small: Mat,
}

impl GlobalMotion {
    /// An estimator that has seen no frame.
    pub fn new() -> Self {
        Self::default()
    }

    /// How the image moved from the previous frame given to `bgr`: `None` for the first frame
    /// and where too few corners could be followed (a blank or cut frame) or the fit is
    /// implausible; an OpenCV failure is an error.
    pub fn next(&mut self, bgr: &Mat) -> opencv::Result<Option<ImageMotion>> {
        imgproc::cvt_color_def(bgr, &mut self.gray, imgproc::COLOR_BGR2GRAY)?;
        let down = if self.gray.cols() > 640 { 2.0 } else { 1.0 };
        if down > 1.0 {
            let size = Size::new(self.gray.cols() / 2, self.gray.rows() / 2);
            imgproc::resize(&self.gray, &mut self.small, size, 0.0, 0.0, imgproc::INTER_AREA)?;
        } else {
            self.gray.copy_to(&mut self.small)?;
        }
        let first = self.prev.empty() || self.prev.size()? != self.small.size()?;
        let motion = if first { None } else { self.estimate(down)? };
        std::mem::swap(&mut self.prev, &mut self.small);
        Ok(motion)
    }

    fn estimate(&self, down: f64) -> opencv::Result<Option<ImageMotion>> {
        let mut corners: Vector<Point2f> = Vector::new();
        imgproc::good_features_to_track(&self.prev, &mut corners, 1000, 0.01, 1.0, &no_array(), 3, false, 0.04)?;
        if corners.len() < MIN_PAIRS {
            return Ok(None);
        }
        let (mut next, mut status, mut err) = (Vector::<Point2f>::new(), Vector::<u8>::new(), Vector::<f32>::new());
        let criteria = TermCriteria::new(TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32, 30, 0.01)?;
        video::calc_optical_flow_pyr_lk(
            &self.prev,
            &self.small,
            &corners,
            &mut next,
            &mut status,
            &mut err,
            Size::new(21, 21),
            3,
            criteria,
            0,
            1e-4,
        )?;
        let (mut from, mut to) = (Vector::<Point2f>::new(), Vector::<Point2f>::new());
        for i in 0..corners.len() {
            if status.get(i)? != 0 {
                from.push(corners.get(i)?);
                to.push(next.get(i)?);
            }
        }
        if from.len() < MIN_PAIRS {
            return Ok(None);
        }
        let mut inliers = Mat::default();
        let m = calib3d::estimate_affine_partial_2d(&from, &to, &mut inliers, calib3d::RANSAC, 3.0, 2000, 0.99, 10)?;
        if m.empty() || m.rows() != 2 || m.cols() != 3 {
            return Ok(None);
        }
        let at = |r: i32, c: i32| m.at_2d::<f64>(r, c).copied();
        let motion = ImageMotion {
            a: [[at(0, 0)?, at(0, 1)?], [at(1, 0)?, at(1, 1)?]],
            t: [at(0, 2)? * down, at(1, 2)? * down],
        };
        Ok(motion.is_plausible().then_some(motion))
    }
}

/// The motion into every MOT frame of `path` (video frame n is MOT frame n + 1), indexed by MOT
/// frame: `[f]` is how the image moved from frame `f − 1` to `f` (`None` at 0 and 1 and wherever
/// no estimate was made), for at most `last` MOT frames; `progress(frame)` after each. A video
/// that ends early (or is cut short by damage: said on stderr) gives the motions up to there.
pub fn video_motions(
    path: &Path,
    last: u32,
    mut progress: impl FnMut(u32),
) -> anyhow::Result<Vec<Option<ImageMotion>>> {
    let mut source = VideoSource::open(path)?;
    let mut gmc = GlobalMotion::new();
    let mut frame = Mat::default();
    let mut out = vec![None];
    while out.len() <= last as usize {
        match source.read_into(&mut frame) {
            Ok(Some(_)) => {}
            Ok(None) => break,
            Err(e @ SourceError::Truncated { .. }) => {
                eprintln!("warning: {e}; camera motion known up to frame {}", out.len() - 1);
                break;
            }
            Err(e) => return Err(e.into()),
        }
        let m = gmc.next(&frame).map_err(|e| anyhow::anyhow!("video {}: camera motion: {e}", path.display()))?;
        out.push(m);
        progress(out.len() as u32 - 1);
    }
    Ok(out)
}
