//! `vibe-train prepare` as a user meets it.

use std::process::Command;

#[test]
fn prepare_writes_three_splits_and_the_reports() {
    let bin = env!("CARGO_BIN_EXE_vibe-train");
    let dir = tempfile::tempdir().unwrap();
    let builtin = dir.path().join("builtin");
    let out = Command::new(bin).args(["scene", "builtin", "--minutes", "3", "--out"]).arg(&builtin).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let prepared = dir.path().join("prepared");
    let out = Command::new(bin)
        .args(["prepare", "--tracks"])
        .arg(builtin.join("trajectories.csv"))
        .arg("--scene")
        .arg(builtin.join("scene.geojson"))
        .args(["--smooth", "sg:7", "--split", "0.6,0.2,0.2", "--out"])
        .arg(&prepared)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("dropped 0 of "), "{text}");
    for f in ["train.csv", "validation.csv", "test.csv", "prepare_report.md", "prepare_summary.json"] {
        assert!(prepared.join(f).is_file(), "{f} missing");
        assert!(text.contains(f), "{text}");
    }
    let report = std::fs::read_to_string(prepared.join("prepare_report.md")).unwrap();
    assert!(report.contains("| car |"), "{report}");

    // bad settings and bad input: one line on stderr, exit 1
    let bad = [
        vec!["--split", "0.5,0.5,0.5"],
        vec!["--smooth", "sg:4"],
        vec!["--collisions", "some"],
        vec!["--limit", "car:40,8"],
    ];
    for extra in bad {
        let out = Command::new(bin)
            .args(["prepare", "--tracks"])
            .arg(builtin.join("trajectories.csv"))
            .args(&extra)
            .arg("--out")
            .arg(&prepared)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{extra:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.lines().count(), 1, "{extra:?}: {err}");
    }
    let broken = dir.path().join("broken.csv");
    std::fs::write(
        &broken,
        "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n1,1,100,car,0,0,0,0,0,4.5,1.8\n1,2,200,car,x,0,0,0,0,4.5,1.8\n",
    )
    .unwrap();
    let out =
        Command::new(bin).args(["prepare", "--tracks"]).arg(&broken).arg("--out").arg(&prepared).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.csv:3: field `x`"), "{err}");
}
