//! PETS09-S2L1 real-footage calibration: `cargo run --release -p vibe-calib --example pets -- GT.txt [landmarks-out.csv]`.
use vibe_calib::bench::{parse_ground_truth, real_footage};
use vibe_shared::formats::camera::ImageSize;

fn main() {
    let path = std::env::args().nth(1).unwrap_or_default();
    let text = std::fs::read_to_string(&path).unwrap_or_default();
    let boxes = parse_ground_truth(&text).unwrap_or_default();
    let image = ImageSize { width: 768, height: 576 };
    if let (Some(out), Ok(r)) =
        (std::env::args().nth(2), real_footage(&boxes, &[1, 200, 400, 600], image, 12, &Default::default()))
    {
        let _ = vibe_shared::formats::landmarks::write_landmarks(std::path::Path::new(&out), &r.landmarks);
    }
    for m in vibe_calib::bench::methods() {
        match real_footage(&boxes, &[1, 200, 400, 600], image, 12, &m.options) {
            Ok(r) => println!(
                "{:40} scored {} bottom-centre med {:.3} p95 {:.3} mean {:.3} | centre@0.85 med {:.3} p95 {:.3} | rms {:.2}px rej {:?} k1 {:.3} f {:.1}",
                m.name, r.scored, r.bottom_centre_m.0, r.bottom_centre_m.1, r.bottom_centre_m.2, r.centre_half_height_m.0, r.centre_half_height_m.1,
                r.calibration.rms_px, r.calibration.rejected(), r.calibration.camera.distortion.k1, r.calibration.camera.intrinsics.fx
            ),
            Err(e) => println!("{:40} error {e}", m.name),
        }
    }
}
