//! The roadside box's Debian package (`scripts/package`, which `scripts/test` runs first where
//! dpkg is): its contents and conffile, then — as root, as on CI — a real `dpkg -i` into this
//! machine, `vibe-edge doctor` from `/usr/bin` loading the packaged ONNX Runtime, the service
//! user and state folder, `systemd-analyze verify` of the installed unit, and `dpkg --purge`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[path = "common/run.rs"]
#[allow(dead_code)]
mod run_common;
use run_common::CAMERA;

fn ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

/// The newest package `scripts/package` built, if any.
fn package() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/debian");
    let mut debs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("vibe-edge_")))
        .filter(|p| p.extension().is_some_and(|e| e == "deb"))
        .collect();
    debs.sort_by_key(|p| std::fs::metadata(p).and_then(|m| m.modified()).ok());
    debs.pop()
}

fn run(cmd: &str, args: &[&str]) -> Output {
    Command::new(cmd).args(args).output().unwrap_or_else(|e| panic!("{cmd}: {e}"))
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn deb_or_skip() -> Option<PathBuf> {
    match package() {
        Some(p) => Some(p),
        None => {
            assert!(!ci(), "no target/debian/vibe-edge_*.deb under CI: scripts/test runs scripts/package first");
            eprintln!("skipped: no package built (run scripts/package)");
            None
        }
    }
}

#[test]
fn the_package_holds_the_runtime_its_library_models_config_and_unit() {
    let Some(deb) = deb_or_skip() else { return };
    let deb = deb.to_str().unwrap();
    let list = run("dpkg-deb", &["--contents", deb]);
    assert!(list.status.success(), "{}", text(&list));
    let list = text(&list);
    for f in [
        "./usr/bin/vibe-edge",
        "./usr/lib/vibe/libonnxruntime.so.1.31.1",
        "./usr/share/vibe/models/yolox_nano.onnx",
        "./usr/share/vibe/models/LICENSE.yolox-onnx-sample.txt",
        "./etc/vibe/edge.toml",
        "/systemd/system/vibe-edge.service",
    ] {
        assert!(list.contains(f), "{f} is not in the package:\n{list}");
    }
    let conffiles = run("dpkg-deb", &["--info", deb, "conffiles"]);
    assert!(text(&conffiles).contains("/etc/vibe/edge.toml"), "{}", text(&conffiles));
    let control = text(&run("dpkg-deb", &["--field", deb, "Depends"]));
    assert!(control.contains("adduser"), "Depends: {control}");
}

/// Removes the package whatever happens to the test.
struct Purge;

impl Drop for Purge {
    fn drop(&mut self) {
        let _ = run("dpkg", &["--purge", "vibe-edge"]);
    }
}

#[test]
fn the_package_installs_runs_its_doctor_and_purges() {
    let Some(deb) = deb_or_skip() else { return };
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        assert!(!ci(), "CI runs as root: the package must be installed for real there");
        eprintln!("skipped: dpkg -i needs root");
        return;
    }
    let status = text(&run("dpkg-query", &["-W", "-f=${Status}", "vibe-edge"]));
    if status.contains("install ok installed") && !ci() {
        eprintln!("skipped: vibe-edge is installed on this machine already; not replacing it");
        return;
    }
    let _purge = Purge;
    let install = run("dpkg", &["-i", deb.to_str().unwrap()]);
    assert!(install.status.success(), "dpkg -i: {}", text(&install));
    for f in ["/usr/bin/vibe-edge", "/usr/lib/vibe/libonnxruntime.so.1.31.1", "/etc/vibe/edge.toml"] {
        assert!(Path::new(f).is_file(), "{f} was not installed");
    }
    // the installed binary finds the packaged library by itself
    let doctor = Command::new("/usr/bin/vibe-edge").arg("doctor").env_remove("ORT_DYLIB_PATH").output().unwrap();
    assert!(doctor.status.success(), "vibe-edge doctor: {}", text(&doctor));
    assert!(text(&doctor).contains("/usr/lib/vibe/libonnxruntime.so.1.31.1"), "{}", text(&doctor));
    // the shipped configuration wants the box's calibration, and says so; with one it is valid
    let check = run("/usr/bin/vibe-edge", &["config", "--check", "/etc/vibe/edge.toml"]);
    assert!(!check.status.success() && text(&check).contains("/etc/vibe/camera.toml"), "{}", text(&check));
    std::fs::write("/etc/vibe/camera.toml", CAMERA).unwrap();
    let check = run("/usr/bin/vibe-edge", &["config", "--check", "/etc/vibe/edge.toml"]);
    std::fs::remove_file("/etc/vibe/camera.toml").unwrap();
    assert!(check.status.success(), "config --check: {}", text(&check));
    // the service's user owns its state folder
    assert!(run("getent", &["passwd", "vibe"]).status.success(), "no vibe user");
    let owner = text(&run("stat", &["-c", "%U", "/var/lib/vibe"]));
    assert_eq!(owner.trim(), "vibe");
    let unit = ["/lib/systemd/system/vibe-edge.service", "/usr/lib/systemd/system/vibe-edge.service"]
        .into_iter()
        .find(|p| Path::new(p).is_file())
        .expect("the unit is installed");
    if Command::new("systemd-analyze").arg("--version").output().is_ok() {
        let verify = run("systemd-analyze", &["verify", unit]);
        assert!(verify.status.success() && !text(&verify).contains(unit), "{}", text(&verify));
    }
    let purge = run("dpkg", &["--purge", "vibe-edge"]);
    assert!(purge.status.success(), "dpkg --purge: {}", text(&purge));
    for f in ["/usr/bin/vibe-edge", "/usr/lib/vibe/libonnxruntime.so.1.31.1", "/etc/vibe/edge.toml", unit] {
        assert!(!Path::new(f).exists(), "{f} is left after purge");
    }
    assert!(!run("getent", &["passwd", "vibe"]).status.success(), "the vibe user is left after purge");
}
