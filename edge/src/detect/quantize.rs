//! int8 quantisation of a detector, calibrated on frames of the user's own video: frames are
//! read and preprocessed exactly as [`Detector`](super::Detector) does it ([`Preprocessor`]),
//! stacked into a NumPy `.npy` file, and handed to `scripts/python/quantize.py` (ONNX Runtime's
//! `onnxruntime.quantization`, in the project venv) with a named recipe.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use opencv::core::Mat;

use super::preprocess::Preprocessor;
use super::ModelKind;
use crate::source::{FrameSource, VideoSource};

/// Environment variable naming the Python interpreter (cargo sets it from .cargo/config.toml).
pub const PYTHON_ENV: &str = "VIBE_PYTHON";
/// Environment variable naming the quantisation script, overriding the checkout's.
pub const SCRIPT_ENV: &str = "VIBE_QUANTIZE_SCRIPT";
/// The recipe `vibe-edge quantize` uses by default (see `quantize.py --list-recipes`): the most
/// faithful int8 recipe found for YOLOX-nano (BENCHMARKS.md, Detector).
pub const DEFAULT_RECIPE: &str = "qdq-dark2-sensitive-fp32";

/// Which frames of a video to use: `count` frames from frame `start` on, one every `every`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameSelection {
    /// First frame (0-based).
    pub start: u64,
    /// How many frames at most.
    pub count: usize,
    /// Step between frames (0 and 1 both mean every frame).
    pub every: u64,
}

impl FrameSelection {
    /// Whether frame `index` is one of the selected (ignoring `count`).
    pub fn wants(&self, index: u64) -> bool {
        index >= self.start && (index - self.start) % self.every.max(1) == 0
    }

    /// The frame after the last one this selection can take (the start of a disjoint range).
    pub fn end(&self) -> u64 {
        self.start + self.count as u64 * self.every.max(1)
    }
}

/// Calls `f(index, frame)` on each selected frame of `source`, stopping after `sel.count`;
/// returns how many frames were given to `f`. A source that ends early just gives fewer.
pub fn for_each_frame(
    source: &mut impl FrameSource,
    sel: &FrameSelection,
    mut f: impl FnMut(u64, &Mat) -> anyhow::Result<()>,
) -> anyhow::Result<usize> {
    let mut frame = Mat::default();
    let mut taken = 0;
    while taken < sel.count {
        let Some(info) = source.next_frame(&mut frame)? else { break };
        if sel.wants(info.index) {
            f(info.index, &frame)?;
            taken += 1;
        }
    }
    Ok(taken)
}

/// The selected frames of `video`, each preprocessed for `kind` exactly as the detector does,
/// stacked on axis 0: (frames, values of shape `[frames, 3, side, side]`).
pub fn preprocessed_frames(video: &Path, kind: ModelKind, sel: &FrameSelection) -> anyhow::Result<(usize, Vec<f32>)> {
    let mut source = VideoSource::open(video)?;
    let mut pre = Preprocessor::new(kind.input_spec());
    let mut data = Vec::new();
    let n = for_each_frame(&mut source, sel, |_, frame| {
        pre.run(frame)?;
        data.extend_from_slice(pre.tensor());
        Ok(())
    })?;
    if n == 0 {
        anyhow::bail!(
            "video {}: no frame in the selection (from frame {}, every {}; the video has {} frames)",
            video.display(),
            sel.start,
            sel.every.max(1),
            source.declared_frames()
        );
    }
    Ok((n, data))
}

/// Writes a little-endian float32 array of `shape` as a NumPy `.npy` file (format 1.0).
pub fn write_npy(path: &Path, shape: &[usize], data: &[f32]) -> anyhow::Result<()> {
    let elements: usize = shape.iter().product();
    if elements != data.len() {
        anyhow::bail!("npy {}: shape {shape:?} holds {elements} values, got {}", path.display(), data.len());
    }
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let tuple = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {tuple}, }}");
    // Magic (6) + version (2) + header length (2) + header + '\n', padded to a multiple of 64.
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.div_ceil(64) * 64 - unpadded));
    header.push('\n');
    let fail = |e: std::io::Error| anyhow::anyhow!("npy {}: {e}", path.display());
    let mut w = vibe_shared::output::OutputFile::create(path)?;
    w.write_all(b"\x93NUMPY\x01\x00").map_err(fail)?;
    let len = u16::try_from(header.len()).map_err(|_| anyhow::anyhow!("npy {}: header too long", path.display()))?;
    w.write_all(&len.to_le_bytes()).map_err(fail)?;
    w.write_all(header.as_bytes()).map_err(fail)?;
    for v in data {
        w.write_all(&v.to_le_bytes()).map_err(fail)?;
    }
    Ok(w.commit()?)
}

/// The Python interpreter: `$VIBE_PYTHON`, else the one cargo named when this binary was built
/// (the checkout's `.deps/venv`), else `python3` from `PATH`.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os(PYTHON_ENV) {
        return PathBuf::from(p);
    }
    match option_env!("VIBE_PYTHON") {
        Some(p) if Path::new(p).is_file() => PathBuf::from(p),
        _ => PathBuf::from("python3"),
    }
}

/// The quantisation script: `$VIBE_QUANTIZE_SCRIPT`, else the checkout's
/// `scripts/python/quantize.py`, else `scripts/python/quantize.py` under the working directory.
pub fn script() -> PathBuf {
    if let Some(p) = std::env::var_os(SCRIPT_ENV) {
        return PathBuf::from(p);
    }
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/python/quantize.py");
    if built.is_file() {
        built
    } else {
        PathBuf::from("scripts/python/quantize.py")
    }
}

/// Runs `quantize.py fp32 int8 --recipe R --weights W --calib-npy npy` and returns its standard
/// output; a failure is one line naming the interpreter or the script's last error line.
pub fn run_script(fp32: &Path, int8: &Path, recipe: &str, weights: &str, npy: &Path) -> anyhow::Result<String> {
    let (py, script) = (python(), script());
    if !script.is_file() {
        anyhow::bail!("quantisation script {} not found (set {SCRIPT_ENV})", script.display());
    }
    let out = Command::new(&py)
        .arg(&script)
        .arg(fp32)
        .arg(int8)
        .args(["--recipe", recipe, "--weights", weights, "--calib-npy"])
        .arg(npy)
        .output()
        .map_err(|e| {
            anyhow::anyhow!(
                "Python {} could not be started: {e} (run scripts/setup, or set {PYTHON_ENV})",
                py.display()
            )
        })?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no message");
        anyhow::bail!("{} failed ({}): {}", script.display(), out.status, last.trim());
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_data_follows() {
        let dir = std::env::temp_dir().join(format!("vibe-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.npy");
        write_npy(&path, &[2, 3], &[0.0, 1.0, 2.0, 3.0, 4.0, 5.5]).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
        let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + hlen]).unwrap();
        assert!(header.contains("'shape': (2, 3)") && header.ends_with('\n'), "{header}");
        let last = f32::from_le_bytes(bytes[bytes.len() - 4..].try_into().unwrap());
        assert_eq!((bytes.len() - 10 - hlen, last), (24, 5.5));
        assert!(write_npy(&path, &[2, 2], &[0.0; 3]).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn frame_selection_steps_from_its_start() {
        let sel = FrameSelection { start: 10, count: 3, every: 5 };
        let wanted: Vec<u64> = (0..40).filter(|&i| sel.wants(i)).take(3).collect();
        assert_eq!(wanted, vec![10, 15, 20]);
        assert_eq!(sel.end(), 25);
        assert!(FrameSelection { start: 0, count: 1, every: 0 }.wants(7));
    }
}
