//! The systemd unit the box runs (`edge/packaging/vibe-edge.service`): `systemd-analyze verify`
//! accepts it (with ExecStart pointed at this build's binary, since /usr/bin/vibe-edge exists only
//! once the package is installed), and it keeps the properties the box depends on.

use std::process::Command;

const UNIT: &str = include_str!("../packaging/vibe-edge.service");

fn keys(unit: &str) -> Vec<(&str, &str)> {
    unit.lines()
        .map(str::trim)
        .filter(|l| !l.starts_with('#') && !l.starts_with('['))
        .filter_map(|l| l.split_once('='))
        .collect()
}

#[test]
fn the_unit_restarts_a_hung_or_dead_runtime_and_is_hardened() {
    let k = keys(UNIT);
    let has = |key: &str, value: &str| k.iter().any(|&(a, b)| a == key && b == value);
    for (key, value) in [
        ("Type", "notify"),
        ("WatchdogSec", "30s"),
        ("Restart", "on-failure"),
        ("ProtectSystem", "strict"),
        ("ReadWritePaths", "/var/lib/vibe"),
        ("NoNewPrivileges", "yes"),
        ("PrivateTmp", "yes"),
        ("DevicePolicy", "closed"),
        ("DeviceAllow", "char-video4linux rw"),
        ("User", "vibe"),
        ("ExecStart", "/usr/bin/vibe-edge run --config /etc/vibe/edge.toml"),
    ] {
        assert!(has(key, value), "{key}={value} missing from the unit");
    }
}

#[test]
fn systemd_analyze_verifies_the_unit() {
    let Ok(out) = Command::new("systemd-analyze").arg("--version").output() else {
        assert!(std::env::var("CI").is_err(), "systemd-analyze is missing under CI (scripts/setup installs systemd)");
        eprintln!("skipped: systemd-analyze not found (scripts/setup installs Debian's systemd)");
        return;
    };
    assert!(out.status.success());
    let dir = tempfile::tempdir().unwrap();
    let unit = dir.path().join("vibe-edge.service");
    std::fs::write(&unit, UNIT.replace("/usr/bin/vibe-edge", env!("CARGO_BIN_EXE_vibe-edge"))).unwrap();
    let out = Command::new("systemd-analyze").arg("verify").arg(&unit).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "systemd-analyze verify: {text}");
    assert!(!text.contains(unit.to_str().unwrap()), "no warning about the unit: {text}");
}
