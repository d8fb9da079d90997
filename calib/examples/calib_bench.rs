//! Runs the synthetic calibration benchmark: `cargo run --release -p vibe-calib --example calib_bench -- [scenes] [only-first-n-conditions]`.

fn main() {
    let mut args = std::env::args().skip(1);
    let scenes: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(20);
    let limit: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(usize::MAX);
    let mut rows = Vec::new();
    for c in vibe_calib::bench::conditions().iter().take(limit) {
        for m in vibe_calib::bench::methods() {
            rows.push(vibe_calib::bench::run(c, &m, scenes, 7));
            eprint!(".");
        }
    }
    eprintln!();
    print!("{}", vibe_calib::bench::markdown(&rows, scenes));
}
