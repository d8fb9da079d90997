//! `vibe-train prepare` as a user meets it.

use std::process::Command;

/// Three minutes of the built-in roundabout's traffic in `dir/builtin`.
fn builtin_scene(dir: &std::path::Path) -> std::path::PathBuf {
    let builtin = dir.join("builtin");
    let out = Command::new(env!("CARGO_BIN_EXE_vibe-train"))
        .args(["scene", "builtin", "--minutes", "3", "--out"])
        .arg(&builtin)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    builtin
}

#[test]
fn prepare_writes_three_splits_and_the_reports() {
    let bin = env!("CARGO_BIN_EXE_vibe-train");
    let dir = tempfile::tempdir().unwrap();
    let builtin = builtin_scene(dir.path());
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

/// The edge's uncertainty columns pass through `prepare` onto every kept row, and
/// `--max-sigma` cuts the rows above it out: the track goes on under a new id after the cut.
#[test]
fn prepare_keeps_the_uncertainty_columns_and_cuts_above_max_sigma() {
    use vibe_shared::formats::trajectory::{read_trajectories, write_trajectories, TrajectoryTable};
    let bin = env!("CARGO_BIN_EXE_vibe-train");
    let dir = tempfile::tempdir().unwrap();
    let builtin = builtin_scene(dir.path());
    let mut t = read_trajectories(&builtin.join("trajectories.csv")).unwrap();
    // the longest car track gets σ 0.9 m over 20 frames in its middle; every other row 0.1 m,
    // every 7th row marked filled in
    let (long, first, n) = {
        let mut count = std::collections::BTreeMap::<u32, (u32, usize)>::new();
        for r in &t.rows {
            let e = count.entry(r.point.track_id).or_insert((u32::MAX, 0));
            *e = (e.0.min(r.point.frame_id), e.1 + 1);
        }
        let (id, (first, n)) = count.into_iter().max_by_key(|(_, (_, n))| *n).unwrap();
        (id, first, n as u32)
    };
    let bad = first + n / 2..first + n / 2 + 20;
    t.extra_columns = vec!["pos_sigma_m".into(), "observed".into()];
    for r in &mut t.rows {
        let p = r.point;
        let sigma = if p.track_id == long && bad.contains(&p.frame_id) { "0.9" } else { "0.1" };
        r.extra = vec![sigma.into(), if p.frame_id % 7 == 0 { "0" } else { "1" }.into()];
    }
    let input = dir.path().join("edge.csv");
    write_trajectories(&input, &t).unwrap();
    let run = |extra: &[&str], out: &str| {
        let o = Command::new(bin)
            .args(["prepare", "--tracks"])
            .arg(&input)
            .args(["--split", "1,0,0", "--collisions", "off", "--out"])
            .arg(dir.path().join(out))
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        read_trajectories(&dir.path().join(out).join("train.csv")).unwrap()
    };
    let kept = run(&[], "plain");
    assert_eq!(kept.extra_columns, ["pos_sigma_m", "observed"]);
    let filled = |r: &vibe_shared::formats::trajectory::TrajectoryRow| r.point.frame_id % 7 == 0;
    assert!(kept.rows.iter().all(|r| r.extra[1] == if filled(r) { "0" } else { "1" }));
    assert_eq!(kept.rows.iter().filter(|r| r.extra[0] == "0.900").count(), 20);
    let cut = run(&["--max-sigma", "0.5"], "cut");
    assert_eq!(cut.rows.len(), kept.rows.len() - 20);
    assert!(cut.rows.iter().all(|r| r.extra[0] == "0.100"));
    let ids = |t: &TrajectoryTable| t.rows.iter().map(|r| r.point.track_id).collect::<std::collections::BTreeSet<_>>();
    assert_eq!(ids(&cut).len(), ids(&kept).len() + 1, "the long track goes on under a new id after the cut");
    // --max-sigma on a file without the columns is one line naming the file
    let o = Command::new(bin)
        .args(["prepare", "--tracks"])
        .arg(builtin.join("trajectories.csv"))
        .args(["--max-sigma", "0.5", "--out"])
        .arg(dir.path().join("none"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("trajectories.csv has no pos_sigma_m and observed columns"), "{err}");
}
