//! Two people walking apart for 20 frames, as MOTChallenge detections: the smallest file every
//! tracker confirms two tracks in. Include with `#[path = "common/walkers.rs"] mod walkers;`.

use std::fmt::Write as _;

/// 40 detection rows, frames 1–20.
pub fn two_walkers() -> String {
    let mut text = String::new();
    for f in 1..=20 {
        let x = f64::from(f);
        writeln!(text, "{f},-1,{},100,40,100,0.9,-1,-1,-1", 100.0 + 3.0 * x).unwrap();
        writeln!(text, "{f},-1,{},120,40,100,0.8,-1,-1,-1", 400.0 - 3.0 * x).unwrap();
    }
    text
}
