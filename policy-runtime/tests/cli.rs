//! `vibe-policy` from the command line: a recorded window driven and written in rollout's
//! columns, followed against itself (every step lands exactly), the benchmark table, and bad
//! input as one line naming the file.

mod common;

use common::{window_csv, write_policy};
use std::process::Command;

fn vibe_policy(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vibe-policy")).args(args).output().unwrap()
}

#[test]
fn rollout_bench_and_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let (onnx, scene) = write_policy(dir.path());
    let window = dir.path().join("window.csv");
    std::fs::write(&window, window_csv()).unwrap();
    let out = dir.path().join("rollout.csv");
    let io = |p: &std::path::Path| p.as_os_str().to_owned();
    let args = |extra: &[&std::ffi::OsStr]| {
        let mut a: Vec<std::ffi::OsString> =
            vec!["rollout".into(), "--policy".into(), io(&onnx), "--scene".into(), io(&scene)];
        a.extend(["--window".into(), io(&window)]);
        a.extend(extra.iter().map(|s| s.to_os_string()));
        a
    };
    let run = |a: Vec<std::ffi::OsString>| vibe_policy(&a.iter().map(|s| s.as_os_str()).collect::<Vec<_>>());
    let o = run(args(&["--out".as_ref(), out.as_os_str()]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("2 vehicles driven"), "{text}");
    let csv = std::fs::read_to_string(&out).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.ends_with(",controlled,window_start,policy"), "{header}");
    // 60 + 50 car rows (while they last) and 60 pedestrian rows, the pedestrian replayed
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert!(rows.iter().filter(|r| r.starts_with("100,")).all(|r| r.contains(",0,0,vibe-policy:linear test")));
    assert!(rows.iter().filter(|r| r.starts_with("1,")).all(|r| r.contains(",1,0,")));
    // following its own output, every step lands where it did
    let again = dir.path().join("again.csv");
    let o = run(args(&["--follow".as_ref(), out.as_os_str(), "--out".as_ref(), again.as_os_str()]));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && text.contains("max 0.0e0 m; 0 steps above 1e-4 m"), "{text}");
    // the benchmark prints both worlds
    let mut bench = args(&["--repeat".as_ref(), "1".as_ref()]);
    bench[0] = "bench".into();
    let o = run(bench);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && text.contains("| vibe-policy runtime (OpenWorld) |") && text.contains("trainer core"),
        "{text}"
    );
    // bad input: one line naming the file
    let missing = dir.path().join("nope.onnx");
    let mut a = args(&["--out".as_ref(), out.as_os_str()]);
    a[2] = missing.as_os_str().to_owned();
    let o = run(a);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.trim().lines().count() == 1 && err.contains("nope.onnx: not found"), "{err}");
    std::fs::write(&window, "track_id,frame_id\n1,x\n").unwrap();
    let o = run(args(&["--out".as_ref(), out.as_os_str()]));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("window.csv"), "{err}");
}
