//! Turning a BGR frame into a model's NCHW float input, once per frame, into buffers sized at
//! start-up: OpenCV resizes into a kept `Mat`, then one pass fills a kept `Vec<f32>`.

use opencv::core::{Mat, Size};
use opencv::imgproc;
use opencv::prelude::*;

/// How a frame is fitted into the model's square input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fit {
    /// Keep the aspect ratio: scale by min(side/w, side/h), image at the top-left, the rest
    /// filled with `pad` (YOLOX).
    Letterbox {
        /// Value of the padding pixels, in the model's scale (YOLOX: 114).
        pad: f32,
    },
    /// Stretch to the input size (FastestDet).
    Stretch,
}

/// How the frame is resampled to the input size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resample {
    /// Bilinear (`INTER_LINEAR`; YOLOX's own preprocessing).
    Linear,
    /// Pixel-area averaging (`INTER_AREA`; FastestDet's own ONNX Runtime demo): no aliasing when
    /// shrinking a large frame.
    Area,
}

/// A model's input layout: square side, fit, resampling, and the factor applied to raw 0–255
/// BGR values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputSpec {
    /// Side of the square input in pixels.
    pub side: usize,
    /// How the frame is fitted.
    pub fit: Fit,
    /// How the frame is resampled.
    pub resample: Resample,
    /// Multiplier for the raw BGR bytes (1 for YOLOX, 1/255 for FastestDet).
    pub value_scale: f32,
}

/// How input-tensor coordinates map back to the frame: frame = tensor / (sx, sy).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mapping {
    /// Horizontal scale from the frame to the tensor.
    pub sx: f64,
    /// Vertical scale from the frame to the tensor.
    pub sy: f64,
    /// Frame width in pixels.
    pub width: f64,
    /// Frame height in pixels.
    pub height: f64,
}

/// The reusable buffers of one model's preprocessing.
pub struct Preprocessor {
    spec: InputSpec,
    resized: Mat,
    tensor: Vec<f32>,
}

impl Preprocessor {
    /// Buffers for `spec`; the tensor is allocated here, once.
    pub fn new(spec: InputSpec) -> Self {
        Self { spec, resized: Mat::default(), tensor: vec![0.0; 3 * spec.side * spec.side] }
    }

    /// The input layout.
    pub fn spec(&self) -> InputSpec {
        self.spec
    }

    /// The NCHW tensor filled by the last [`run`](Self::run).
    pub fn tensor(&self) -> &[f32] {
        &self.tensor
    }

    /// The tensor's shape `[1, 3, side, side]`.
    pub fn shape(&self) -> [usize; 4] {
        [1, 3, self.spec.side, self.spec.side]
    }

    /// Fills the tensor from a BGR 8-bit frame and returns the mapping back to the frame.
    pub fn run(&mut self, frame: &Mat) -> anyhow::Result<Mapping> {
        let (w, h) = (frame.cols(), frame.rows());
        if w <= 0 || h <= 0 || frame.typ() != opencv::core::CV_8UC3 {
            anyhow::bail!("frame is not a non-empty 8-bit BGR image ({}x{}, type {})", w, h, frame.typ());
        }
        let side = self.spec.side;
        let (rw, rh, sx, sy) = match self.spec.fit {
            Fit::Letterbox { .. } => {
                let r = (side as f64 / w as f64).min(side as f64 / h as f64);
                // Truncation as in YOLOX's own preprocessing (`int(w * r)`).
                let (rw, rh) = (((w as f64 * r) as usize).max(1), ((h as f64 * r) as usize).max(1));
                (rw, rh, r, r)
            }
            Fit::Stretch => (side, side, side as f64 / w as f64, side as f64 / h as f64),
        };
        let interpolation = match self.spec.resample {
            Resample::Linear => imgproc::INTER_LINEAR,
            Resample::Area => imgproc::INTER_AREA,
        };
        imgproc::resize(frame, &mut self.resized, Size::new(rw as i32, rh as i32), 0.0, 0.0, interpolation)?;
        let bytes = self.resized.data_bytes()?;
        if let Fit::Letterbox { pad } = self.spec.fit {
            if rw < side || rh < side {
                self.tensor.fill(pad);
            }
        }
        let plane = side * side;
        let k = self.spec.value_scale;
        let (c0, rest) = self.tensor.split_at_mut(plane);
        let (c1, c2) = rest.split_at_mut(plane);
        for y in 0..rh {
            let src = &bytes[y * rw * 3..(y + 1) * rw * 3];
            let row = y * side;
            for (x, px) in src.chunks_exact(3).enumerate() {
                c0[row + x] = f32::from(px[0]) * k;
                c1[row + x] = f32::from(px[1]) * k;
                c2[row + x] = f32::from(px[2]) * k;
            }
        }
        Ok(Mapping { sx, sy, width: w as f64, height: h as f64 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Scalar, CV_8UC3};

    #[test]
    fn letterbox_puts_the_image_top_left_and_pads_the_rest() {
        // 80×40 flat BGR (10, 20, 30) into 16: scale 0.2 → 16×8, rows 8.. padded.
        let frame = Mat::new_rows_cols_with_default(40, 80, CV_8UC3, Scalar::new(10.0, 20.0, 30.0, 0.0)).unwrap();
        let mut p = Preprocessor::new(InputSpec {
            side: 16,
            fit: Fit::Letterbox { pad: 114.0 },
            resample: Resample::Linear,
            value_scale: 1.0,
        });
        let m = p.run(&frame).unwrap();
        assert_eq!((m.sx, m.sy), (0.2, 0.2));
        let t = p.tensor();
        assert_eq!((t[0], t[256], t[512]), (10.0, 20.0, 30.0), "channel order stays B, G, R");
        assert_eq!(t[7 * 16 + 15], 10.0);
        assert_eq!(t[8 * 16], 114.0);
        assert_eq!(t[512 + 15 * 16 + 15], 114.0);
    }

    #[test]
    fn stretch_scales_values_and_reuses_the_tensor() {
        let frame = Mat::new_rows_cols_with_default(30, 50, CV_8UC3, Scalar::new(255.0, 0.0, 51.0, 0.0)).unwrap();
        let mut p = Preprocessor::new(InputSpec {
            side: 8,
            fit: Fit::Stretch,
            resample: Resample::Area,
            value_scale: 1.0 / 255.0,
        });
        let before = p.tensor().as_ptr();
        let m = p.run(&frame).unwrap();
        p.run(&frame).unwrap();
        assert_eq!(before, p.tensor().as_ptr(), "no new tensor per frame");
        assert!((m.sx - 8.0 / 50.0).abs() < 1e-12 && (m.sy - 8.0 / 30.0).abs() < 1e-12);
        let t = p.tensor();
        assert!(t[..64].iter().all(|&v| (v - 1.0).abs() < 1e-6));
        assert!(t[64..128].iter().all(|&v| v == 0.0));
        assert!(t[128..].iter().all(|&v| (v - 0.2).abs() < 1e-6));
    }

    #[test]
    fn a_wrong_frame_is_an_error() {
        let mut p =
            Preprocessor::new(InputSpec { side: 8, fit: Fit::Stretch, resample: Resample::Linear, value_scale: 1.0 });
        assert!(p.run(&Mat::default()).is_err());
    }
}
