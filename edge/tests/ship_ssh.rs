//! `vibe-edge ship` against a real `sshd`: started by the test on a loopback port with a generated
//! host key and user key. Three completed hour files (3 MB each, shipped at 1 MB/s) go to the far
//! folder; mid-transfer the test kills the ssh connection and the server, then brings the server
//! back. The far folder must end with exactly the completed files, each once, byte-identical; the
//! open hour (`.partial`) and the journal are never shipped; every shipped file carries its marker;
//! a second run ships nothing.

use std::io::Write as _;
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

const SSHD: &str = "/usr/sbin/sshd";

fn tools_or_skip() -> bool {
    let have = |c: &str, a: &str| Command::new(c).arg(a).output().is_ok();
    let ok = Path::new(SSHD).is_file() && have("rsync", "--version") && have("ssh-keygen", "-?");
    if !ok {
        assert!(!ci(), "sshd, rsync or ssh-keygen missing under CI (scripts/setup installs openssh-server and rsync)");
        eprintln!("skipped: sshd, rsync or ssh-keygen not installed (scripts/setup installs them)");
    }
    ok
}

/// A running sshd, killed when dropped.
struct Sshd(Child);

impl Drop for Sshd {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_sshd(config: &Path, port: u16) -> Sshd {
    let child = Command::new(SSHD)
        .args(["-D", "-e", "-f"])
        .arg(config)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start sshd");
    let mut sshd = Sshd(child);
    let t = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        if let Ok(Some(s)) = sshd.0.try_wait() {
            panic!("sshd exited with {s} (run `{SSHD} -D -e -f {}` to see why)", config.display());
        }
        assert!(t.elapsed() < Duration::from_secs(10), "sshd did not listen on port {port} within 10 s");
        std::thread::sleep(Duration::from_millis(50));
    }
    sshd
}

fn keygen(path: &Path) {
    let o = Command::new("ssh-keygen").args(["-q", "-t", "ed25519", "-N", "", "-f"]).arg(path).output().unwrap();
    assert!(o.status.success(), "ssh-keygen: {}", String::from_utf8_lossy(&o.stderr));
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Seeded bytes (xorshift), so the files are not compressible and differ from each other.
fn bytes(seed: u64, n: usize) -> Vec<u8> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect()
}

/// Kills every process whose command line mentions `needle` (the ssh clients rsync started).
fn kill_matching(needle: &str) -> usize {
    let mut n = 0;
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else { continue };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else { continue };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if cmd.starts_with("ssh ") && cmd.contains(needle) && pid != std::process::id() as i32 {
            // SAFETY: kill(2) with a pid read from /proc; no memory is shared.
            unsafe { libc::kill(pid, libc::SIGKILL) };
            n += 1;
        }
    }
    n
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|r| r.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn ship_survives_a_broken_connection_and_delivers_each_completed_file_once() {
    if !tools_or_skip() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    // the server: its own host key, our user key, this user only, loopback only
    keygen(&t.join("host_key"));
    keygen(&t.join("user_key"));
    std::fs::copy(t.join("user_key.pub"), t.join("authorized_keys")).unwrap();
    let port = free_port();
    let sshd_config = t.join("sshd_config");
    std::fs::write(
        &sshd_config,
        format!(
            "Port {port}\nListenAddress 127.0.0.1\nHostKey {}\nAuthorizedKeysFile {}\nPidFile {}\n\
             PasswordAuthentication no\nKbdInteractiveAuthentication no\nUsePAM no\nStrictModes no\n\
             PermitRootLogin prohibit-password\nLogLevel ERROR\n",
            t.join("host_key").display(),
            t.join("authorized_keys").display(),
            t.join("sshd.pid").display()
        ),
    )
    .unwrap();
    // sshd as root wants its privilege separation folder
    let _ = std::fs::create_dir_all("/run/sshd");
    let host_pub = std::fs::read_to_string(t.join("host_key.pub")).unwrap();
    let known_hosts = t.join("known_hosts");
    std::fs::write(&known_hosts, format!("[127.0.0.1]:{port} {host_pub}")).unwrap();
    let user = String::from_utf8(Command::new("id").arg("-un").output().unwrap().stdout).unwrap().trim().to_string();

    // the box's export folder: three completed hours, the open one, the journal
    let export = t.join("export");
    std::fs::create_dir_all(&export).unwrap();
    let completed: Vec<String> = (1..=3).map(|h| format!("trajectories-2026-12-24T0{h}.csv")).collect();
    for (i, n) in completed.iter().enumerate() {
        std::fs::write(export.join(n), bytes(i as u64 + 1, 3_000_000)).unwrap();
    }
    std::fs::write(export.join("trajectories-2026-12-24T04.csv.partial"), b"the open hour\n").unwrap();
    std::fs::write(export.join("journal.json"), b"{}").unwrap();
    let far = t.join("trainer/incoming/box-1");
    let config = t.join("edge.toml");
    let mut f = std::fs::File::create(&config).unwrap();
    write!(
        f,
        "[source]\nvideo = \"unused.avi\"\n[export]\ndir = \"export\"\ntrajectories = false\nmot = true\n\
         [ship]\ndest = \"{user}@127.0.0.1:{}\"\nport = {port}\nidentity = \"user_key\"\nknown_hosts = \"known_hosts\"\n\
         attempts = 10\nbackoff_s = 0.5\ntimeout_s = 5\nbwlimit_kbps = 1000\n",
        far.display()
    )
    .unwrap();
    drop(f);

    let mut sshd = start_sshd(&sshd_config, port);
    let exe = env!("CARGO_BIN_EXE_vibe-edge");
    let ship = Command::new(exe)
        .args(["ship", "--config"])
        .arg(&config)
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // wait until the first file is on its way (rsync's temporary file in the far folder), then
    // break the link: the client's ssh killed, the server down for two seconds
    let t0 = Instant::now();
    let needle = format!("UserKnownHostsFile={}", known_hosts.display());
    loop {
        let partial = files_in(&far).iter().any(|n| n.starts_with('.') && n != ".vibe-partial");
        if partial {
            std::thread::sleep(Duration::from_millis(700));
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "no transfer started within 30 s: {:?}", files_in(&far));
        std::thread::sleep(Duration::from_millis(20));
    }
    let delivered_before_break = files_in(&far).iter().filter(|n| !n.starts_with('.')).count();
    drop(sshd);
    let killed = kill_matching(&needle);
    assert!(killed >= 1, "no ssh client of the shipper was running at the break");
    std::thread::sleep(Duration::from_secs(2));
    sshd = start_sshd(&sshd_config, port);

    let out = ship.wait_with_output().unwrap();
    let log = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    eprintln!("{log}");
    assert!(out.status.success(), "ship failed:\n{log}");
    assert!(log.contains("try 1 of 10 failed"), "the break did not cost a try:\n{log}");
    assert!(log.contains("shipped 3 files (9000000 bytes); 0 failed"), "{log}");
    assert!(delivered_before_break < 3, "everything was delivered before the break");

    // exactly the completed files, each once, byte-identical; nothing else left behind
    let mut far_files = files_in(&far);
    if far_files.last().is_some_and(|n| n == ".vibe-partial") {
        assert!(files_in(&far.join(".vibe-partial")).is_empty(), "partial data left behind");
        far_files.pop();
    }
    assert_eq!(far_files, completed, "the far folder holds other files than the completed hours");
    for n in &completed {
        assert!(std::fs::read(far.join(n)).unwrap() == std::fs::read(export.join(n)).unwrap(), "{n} differs");
        let marker = std::fs::read_to_string(export.join(format!("{n}.shipped"))).unwrap();
        assert!(marker.contains("bytes 3000000\n"), "{marker}");
    }
    assert!(!export.join("trajectories-2026-12-24T04.csv.partial.shipped").exists());

    // a second run finds nothing to do
    let again = Command::new(exe).args(["ship", "--config"]).arg(&config).output().unwrap();
    let log = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{log}");
    assert!(log.contains("shipped 0 files (0 bytes); 0 failed; 3 shipped before"), "{log}");
    drop(sshd);
}

#[path = "common/run.rs"]
#[allow(dead_code)]
mod run_common;

/// `vibe-edge run` with `[ship]` ships beside the pipeline: an hour completed by an earlier run is
/// delivered (to a local folder here) and marked while this run writes its own; nothing that is
/// being written (`.partial`) reaches the far side.
#[test]
fn a_run_ships_completed_hours_beside_the_pipeline() {
    let Some(video) = run_common::video() else { return };
    if Command::new("rsync").arg("--version").output().is_err() {
        assert!(!ci(), "rsync missing under CI (scripts/setup installs it)");
        eprintln!("skipped: rsync not installed");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    let old = "trajectories-earlier-h0000.csv";
    std::fs::write(out.join(old), bytes(7, 100_000)).unwrap();
    let config = run_common::write_config(
        tmp.path(),
        "ship",
        &video,
        120,
        "[ship]\ndest = \"far\"\ninterval_s = 0.2\nbackoff_s = 0.1\n",
    );
    let o = run_common::run_with(&config, &["--realtime"], &[]);
    let log = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{log}");
    let far = tmp.path().join("far");
    assert_eq!(std::fs::read(far.join(old)).unwrap(), std::fs::read(out.join(old)).unwrap(), "{log}");
    assert!(out.join(format!("{old}.shipped")).is_file(), "{log}");
    assert!(log.contains("shipping completed hours to"), "{log}");
    for n in files_in(&far) {
        assert!(!n.ends_with(".partial"), "{n} was shipped while being written");
    }
}
