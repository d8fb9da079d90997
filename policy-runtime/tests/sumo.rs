//! SUMO as the proof (issue 19): `scripts/sumo/drive.py` drives a recorded window inside Eclipse
//! SUMO (headless, over TraCI) with the policy runtime, and what SUMO reports back equals
//! `vibe-policy rollout`'s trajectories within 1e-4 m at every row; with `--sumo-authority` (the
//! runtime takes SUMO's states back every step) too. Without SUMO installed (scripts/setup puts
//! it into .deps/venv): skipped, except under `CI=true`.

mod common;

use common::{python_with, window_csv, write_policy, CRATE};
use std::path::Path;
use std::process::Command;

#[test]
fn sumo_drives_the_window_as_the_runtime_does() {
    let Some(python) = python_with("sumo, traci, vibe_policy", "sumo_drives_the_window_as_the_runtime_does") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (onnx, scene) = write_policy(dir.path());
    let window = dir.path().join("window.csv");
    std::fs::write(&window, window_csv()).unwrap();
    let reference = dir.path().join("runtime.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_vibe-policy"))
        .arg("rollout")
        .args(["--policy".as_ref(), onnx.as_os_str(), "--scene".as_ref(), scene.as_os_str()])
        .args(["--window".as_ref(), window.as_os_str(), "--out".as_ref(), reference.as_os_str()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for authority in [false, true] {
        let out = dir.path().join(format!("sumo-{authority}.csv"));
        let mut cmd = Command::new(&python);
        cmd.arg(Path::new(CRATE).join("../scripts/sumo/drive.py"))
            .args(["--policy".as_ref(), onnx.as_os_str(), "--scene".as_ref(), scene.as_os_str()])
            .args(["--window".as_ref(), window.as_os_str(), "--out".as_ref(), out.as_os_str()])
            .args(["--check".as_ref(), reference.as_os_str(), "--tolerance".as_ref(), "1e-4".as_ref()])
            .args(["--net-dir".as_ref(), dir.path().join("net").as_os_str()]);
        if authority {
            cmd.arg("--sumo-authority");
        }
        let o = cmd.output().unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "drive.py: {}\n{stdout}", String::from_utf8_lossy(&o.stderr));
        assert!(stdout.contains("2 vehicles driven") && stdout.contains("0 in one only"), "{stdout}");
        let rows = std::fs::read_to_string(&out).unwrap();
        let header = rows.lines().next().unwrap();
        assert!(header.ends_with(",controlled,window_start,policy"), "{header}");
        assert!(rows.lines().filter(|l| l.starts_with("1,")).count() > 30, "car 1 was driven in SUMO");
    }
    // the network SUMO ran is in the scene's frame (no offset)
    let net = std::fs::read_to_string(dir.path().join("net/vibe.net.xml")).unwrap();
    assert!(net.contains("netOffset=\"0.00,0.00\""), "netconvert moved the network");
}
