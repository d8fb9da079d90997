//! `vibe-train scene builtin` as a user meets it.

use std::process::Command;

#[test]
fn scene_builtin_writes_its_files_and_prints_the_realism_table() {
    let bin = env!("CARGO_BIN_EXE_vibe-train");
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("builtin");
    let png = dir.path().join("realism.png");
    let out = Command::new(bin)
        .args(["scene", "builtin", "--out"])
        .arg(&out_dir)
        .args(["--minutes", "2", "--seed", "4", "--plot"])
        .arg(&png)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    for f in ["scene.geojson", "camera.toml", "landmarks.csv", "trajectories.csv"] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
        assert!(text.contains(f), "{text}");
    }
    assert!(text.contains("| car speed (m/s) |"), "{text}");
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);

    let out = Command::new(bin).args(["scene", "builtin", "--out"]).arg(&out_dir).arg("--minutes=-1").output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("duration_s"), "{err}");
}
