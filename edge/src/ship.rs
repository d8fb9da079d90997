//! Shipping completed hour files to the trainer (`vibe-edge ship`, and `vibe-edge run` every
//! `[ship] interval_s` when `[ship] dest` is set).
//!
//! - What ships: the export folder's **completed** hour files ([`crate::export::budget::completed_files`],
//!   oldest first), never the open hour's `.partial` files, the journal or the locks, and none that
//!   carries a `.shipped` marker already.
//! - How: `rsync` (over `ssh` for a `user@host:/folder` destination), which writes into a temporary
//!   name and renames only a whole file, keeping an interrupted transfer's data in
//!   `.vibe-partial/` on the far side so that the next try resumes it. The host key is always
//!   checked and nothing is asked on a terminal (`BatchMode`); ssh's connect and keep-alive
//!   timeouts and rsync's I/O timeout give a stalled link up after `timeout_s`.
//! - Verified: after the copy, the far side's size and SHA-256 (`stat`, `sha256sum` over ssh) must
//!   equal the local file's; only then is the marker `<file>.shipped` written (the SHA-256, the size
//!   and the destination, fsynced), which the disk budget ([`crate::export::budget`]) reads.
//! - Retried: up to `attempts` tries per file and pass, waiting `backoff_s`, then twice that, … (at
//!   most 300 s); a file that still fails is left for the next pass and the pass goes on with the
//!   next file. A copy that arrived but whose marker was not written (a crash between the two) is
//!   found complete by rsync's size-and-time check next time, verified and marked: a file is never
//!   delivered under two names.
//! - One shipper per export folder (`flock` on `<dir>/.vibe-ship.lock`).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::config::{Loaded, ShipSection};
use crate::export::budget::{completed_files, marker};

/// The folder rsync keeps interrupted transfers in, inside the destination.
pub const PARTIAL_DIR: &str = ".vibe-partial";

/// How a failed verification reads (the next try then copies whatever rsync's quick check says).
const DIFFERS: &str = "the far copy differs";

/// The longest wait between two tries, seconds.
pub const MAX_BACKOFF_S: f64 = 300.0;

/// Where files go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Destination {
    /// `[user@]host:folder`, over ssh.
    Remote {
        /// `user@host` or `host`, as ssh takes it.
        login: String,
        /// The folder on the far side (created if missing).
        dir: String,
    },
    /// A folder on this machine (a mounted share).
    Local(PathBuf),
}

impl Destination {
    /// Parses `[ship] dest`: `Ok(None)` when empty (shipping off). As rsync reads it, a colon
    /// before the first slash makes it remote.
    pub fn parse(s: &str) -> Result<Option<Self>, String> {
        let s = s.trim();
        if s.is_empty() {
            return Ok(None);
        }
        if s.chars().any(|c| c.is_control() || c == '\'' || c == '"' || c == '\\') {
            return Err(format!("{s:?}: quotes, backslashes and control characters are not allowed"));
        }
        let colon = s.find(':');
        let slash = s.find('/');
        match colon {
            Some(c) if slash.is_none_or(|sl| c < sl) => {
                let (login, dir) = (&s[..c], &s[c + 1..]);
                let host = login.rsplit('@').next().unwrap_or_default();
                if host.is_empty() || login.starts_with('-') || login.contains(char::is_whitespace) {
                    return Err(format!("{s:?}: expected user@host:/folder"));
                }
                if dir.is_empty() {
                    return Err(format!("{s:?}: no folder after the colon (user@host:/folder)"));
                }
                Ok(Some(Self::Remote { login: login.into(), dir: dir.into() }))
            }
            _ => Ok(Some(Self::Local(PathBuf::from(s)))),
        }
    }

    /// As rsync takes it, ending in `/` (the folder, not a file of that name).
    fn rsync_target(&self) -> String {
        match self {
            Self::Remote { login, dir } => format!("{login}:{}/", dir.trim_end_matches('/')),
            Self::Local(p) => format!("{}/", p.display().to_string().trim_end_matches('/')),
        }
    }
}

impl std::fmt::Display for Destination {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Remote { login, dir } => write!(f, "{login}:{dir}"),
            Self::Local(p) => write!(f, "{}", p.display()),
        }
    }
}

/// What one pass did.
#[derive(Debug, Default)]
pub struct PassReport {
    /// Files shipped and marked now.
    pub shipped: Vec<PathBuf>,
    /// Bytes of those files.
    pub bytes: u64,
    /// Files that failed every try, with the last try's error.
    pub failed: Vec<(PathBuf, String)>,
    /// Completed files already marked shipped.
    pub already: usize,
    /// Whether the pass stopped early because it was asked to.
    pub stopped: bool,
}

/// The shipper of one export folder.
#[derive(Debug)]
pub struct Shipper {
    dir: PathBuf,
    dest: Destination,
    cfg: ShipSection,
    identity: Option<PathBuf>,
    known_hosts: Option<PathBuf>,
    _lock: crate::export::ExportLock,
}

impl Shipper {
    /// The shipper of a loaded configuration's export folder; `Ok(None)` when `[ship] dest` is
    /// empty. Fails when another shipper holds the folder.
    pub fn from_config(loaded: &Loaded) -> anyhow::Result<Option<Self>> {
        let cfg = loaded.config.ship.clone();
        let dest = match Destination::parse(&cfg.dest).map_err(|m| anyhow::anyhow!("ship.dest: {m}"))? {
            None => return Ok(None),
            Some(Destination::Local(p)) => Destination::Local(loaded.resolve(&p.display().to_string()).unwrap_or(p)),
            Some(d) => d,
        };
        let (identity, known_hosts) = loaded.ship_files();
        Self::new(&loaded.export_dir(), dest, cfg, identity, known_hosts).map(Some)
    }

    /// A shipper of `dir` to `dest`.
    pub fn new(
        dir: &Path,
        dest: Destination,
        cfg: ShipSection,
        identity: Option<PathBuf>,
        known_hosts: Option<PathBuf>,
    ) -> anyhow::Result<Self> {
        let lock = crate::export::ExportLock::acquire_named(dir, ".vibe-ship.lock", "vibe-edge shipper")?;
        Ok(Self { dir: dir.to_path_buf(), dest, cfg, identity, known_hosts, _lock: lock })
    }

    /// The destination.
    pub fn destination(&self) -> &Destination {
        &self.dest
    }

    /// Ships every completed, unshipped file once (with its tries), oldest first.
    pub fn pass(&self, stop: &AtomicBool) -> anyhow::Result<PassReport> {
        let files = completed_files(&self.dir)
            .map_err(|e| anyhow::anyhow!("export folder {}: cannot list it: {e}", self.dir.display()))?;
        let mut report = PassReport::default();
        for f in files {
            if f.shipped {
                report.already += 1;
                continue;
            }
            if stop.load(Ordering::Relaxed) {
                report.stopped = true;
                break;
            }
            match self.ship_file(&f.path, stop) {
                Ok(bytes) => {
                    report.bytes += bytes;
                    report.shipped.push(f.path);
                }
                Err(e) => report.failed.push((f.path, format!("{e:#}"))),
            }
        }
        report.stopped |= stop.load(Ordering::Relaxed);
        Ok(report)
    }

    /// Passes every `interval_s` until `stop` is set (a failed pass is logged and retried at the
    /// next interval).
    pub fn watch(&self, stop: &AtomicBool, mut on_pass: impl FnMut(&PassReport)) {
        while !stop.load(Ordering::Relaxed) {
            match self.pass(stop) {
                Ok(r) => on_pass(&r),
                Err(e) => tracing::warn!("ship: {e:#}"),
            }
            sleep_unless(stop, Duration::from_secs_f64(self.cfg.interval_s));
        }
    }

    /// Ships one file with its tries; its size on success.
    fn ship_file(&self, path: &Path, stop: &AtomicBool) -> anyhow::Result<u64> {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let (bytes, sha) = digest(path)?;
        let started = Instant::now();
        let mut wait = self.cfg.backoff_s;
        let mut last = String::new();
        // after a far copy that differs, rsync must not trust its size-and-time check
        let mut force = false;
        for attempt in 1..=self.cfg.attempts {
            if attempt > 1 {
                tracing::warn!(
                    "ship: {name}: try {} of {} failed ({last}); next try in {wait:.1} s",
                    attempt - 1,
                    self.cfg.attempts
                );
                if !sleep_unless(stop, Duration::from_secs_f64(wait)) {
                    anyhow::bail!("{name}: stopped before it was shipped ({last})");
                }
                wait = (wait * 2.0).min(MAX_BACKOFF_S);
            }
            let copied = self.copy(path, stop, force);
            match copied.and_then(|()| self.verify(&name, bytes, &sha, stop)) {
                Ok(()) => {
                    write_marker(path, &sha, bytes, &self.dest)?;
                    tracing::info!(
                        "ship: {name} ({bytes} bytes) to {} in {:.1} s, sha256 verified",
                        self.dest,
                        started.elapsed().as_secs_f64()
                    );
                    return Ok(bytes);
                }
                Err(e) => {
                    last = format!("{e:#}");
                    force |= last.contains(DIFFERS);
                }
            }
            if stop.load(Ordering::Relaxed) {
                anyhow::bail!("{name}: stopped before it was shipped ({last})");
            }
        }
        tracing::warn!("ship: {name}: not shipped after {} tries: {last}", self.cfg.attempts);
        anyhow::bail!("{name}: not shipped after {} tries: {last}", self.cfg.attempts)
    }

    /// ssh's options: batch mode, host keys checked, the timeouts.
    fn ssh_options(&self) -> Vec<String> {
        let t = self.cfg.timeout_s;
        let mut o = vec![
            "-p".to_string(),
            self.cfg.port.to_string(),
            "-o".into(),
            "BatchMode=yes".into(),
            "-o".into(),
            "StrictHostKeyChecking=yes".into(),
            "-o".into(),
            format!("ConnectTimeout={t}"),
            "-o".into(),
            format!("ServerAliveInterval={}", (t / 3).max(1)),
            "-o".into(),
            "ServerAliveCountMax=3".into(),
        ];
        if let Some(k) = &self.identity {
            o.extend(["-i".into(), k.display().to_string(), "-o".into(), "IdentitiesOnly=yes".into()]);
        }
        if let Some(k) = &self.known_hosts {
            o.extend(["-o".into(), format!("UserKnownHostsFile={}", k.display())]);
        }
        o
    }

    /// The rsync copy into the destination folder (`force`: whatever the far file's size and
    /// time say).
    fn copy(&self, path: &Path, stop: &AtomicBool, force: bool) -> anyhow::Result<()> {
        let mut c = Command::new("rsync");
        c.args(["--times", "--mkpath", &format!("--partial-dir={PARTIAL_DIR}")])
            .arg(format!("--timeout={}", self.cfg.timeout_s));
        if force {
            c.arg("--ignore-times");
        }
        if self.cfg.bwlimit_kbps > 0 {
            c.arg(format!("--bwlimit={}", self.cfg.bwlimit_kbps));
        }
        if matches!(self.dest, Destination::Remote { .. }) {
            c.arg("-e").arg(format!("ssh {}", self.ssh_options().join(" ")));
        }
        c.arg("--").arg(path).arg(self.dest.rsync_target());
        run(c, "rsync", stop, self.deadline()).map(|_| ())
    }

    /// The far copy's size and SHA-256 against the local file's.
    fn verify(&self, name: &str, bytes: u64, sha: &str, stop: &AtomicBool) -> anyhow::Result<()> {
        let (far_bytes, far_sha) = match &self.dest {
            Destination::Local(dir) => digest(&dir.join(name))?,
            Destination::Remote { login, dir } => {
                let far = shell_quote(&format!("{}/{name}", dir.trim_end_matches('/')));
                let mut c = Command::new("ssh");
                c.args(self.ssh_options())
                    .arg("--")
                    .arg(login)
                    .arg(format!("stat -c %s -- {far} && sha256sum -- {far}"));
                let out = run(c, "ssh", stop, self.deadline())?;
                parse_far_digest(&out).ok_or_else(|| {
                    anyhow::anyhow!("the far side's stat/sha256sum output is not `size` and `sha256  path`: {out:?}")
                })?
            }
        };
        anyhow::ensure!(
            far_bytes == bytes && far_sha == sha,
            "{DIFFERS}: {far_bytes} bytes, sha256 {far_sha} (here {bytes} bytes, sha256 {sha})"
        );
        Ok(())
    }

    /// The longest a copy or check may take, however slowly bytes trickle.
    fn deadline(&self) -> Duration {
        Duration::from_secs(u64::from(self.cfg.timeout_s) * 20)
    }
}

/// A shipper watching on its own thread (`vibe-edge run`): stopped and joined when dropped.
#[derive(Debug)]
pub struct ShipThread {
    stop: std::sync::Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl ShipThread {
    /// Starts `shipper` watching, counting into `metrics`.
    pub fn spawn(shipper: Shipper, metrics: std::sync::Arc<crate::telemetry::Metrics>) -> std::io::Result<Self> {
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let s = std::sync::Arc::clone(&stop);
        let handle = std::thread::Builder::new().name("ship".into()).spawn(move || {
            use crate::telemetry::Metrics;
            let (ok, failed) = (
                Metrics::counter(&metrics.ship_files, "result", "shipped"),
                Metrics::counter(&metrics.ship_files, "result", "failed"),
            );
            shipper.watch(&s, |r| {
                ok.inc_by(r.shipped.len() as u64);
                failed.inc_by(r.failed.len() as u64);
                metrics.ship_bytes.inc_by(r.bytes);
            });
        })?;
        Ok(Self { stop, handle: Some(handle) })
    }
}

impl Drop for ShipThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Sleeps `d` unless `stop` is set first; whether it slept the whole time.
fn sleep_unless(stop: &AtomicBool, d: Duration) -> bool {
    let end = Instant::now() + d;
    while Instant::now() < end {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        std::thread::sleep((end - Instant::now()).min(Duration::from_millis(100)));
    }
    !stop.load(Ordering::Relaxed)
}

/// Runs a command to its end (killing it when `stop` is set or after `deadline`); its standard
/// output on status 0, else an error with the status and the last line of standard error.
fn run(mut c: Command, what: &str, stop: &AtomicBool, deadline: Duration) -> anyhow::Result<String> {
    c.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = c.spawn().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            anyhow::anyhow!("{what} is not installed (Debian: apt-get install rsync openssh-client)")
        } else {
            anyhow::anyhow!("cannot start {what}: {e}")
        }
    })?;
    // drain both pipes on threads so that a chatty child never blocks on a full pipe
    let (out, err) = (drain(child.stdout.take()), drain(child.stderr.take()));
    let started = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break Some(s);
        }
        if stop.load(Ordering::Relaxed) || started.elapsed() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let (out, err) = (out.join().unwrap_or_default(), err.join().unwrap_or_default());
    // ssh's own complaint (refused, host key, permission) comes first, rsync's summary last
    let lines: Vec<&str> = err.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    let last = match (lines.first(), lines.last()) {
        (Some(a), Some(b)) if a != b => format!("{a} … {b}"),
        (Some(a), _) => (*a).to_string(),
        _ => String::new(),
    };
    match status {
        Some(s) if s.success() => Ok(out),
        Some(s) => {
            anyhow::bail!("{what} failed ({s}){}", if last.is_empty() { String::new() } else { format!(": {last}") })
        }
        None if stop.load(Ordering::Relaxed) => anyhow::bail!("{what} stopped: shutting down"),
        None => anyhow::bail!("{what} killed after {} s", deadline.as_secs()),
    }
}

/// Reads a child's pipe to its end on a thread of its own.
fn drain<R: std::io::Read + Send + 'static>(pipe: Option<R>) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(mut p) = pipe {
            let _ = p.read_to_string(&mut s);
        }
        s
    })
}

/// Size and SHA-256 (lower-case hex) of a file.
pub fn digest(path: &Path) -> anyhow::Result<(u64, String)> {
    vibe_shared::files::sha256_file(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// `stat -c %s` then `sha256sum` output: the size and the digest.
fn parse_far_digest(out: &str) -> Option<(u64, String)> {
    let mut lines = out.lines().map(str::trim).filter(|l| !l.is_empty());
    let bytes = lines.next()?.parse().ok()?;
    let sha = lines.next()?.split_whitespace().next()?.to_ascii_lowercase();
    (sha.len() == 64 && sha.bytes().all(|b| b.is_ascii_hexdigit())).then_some((bytes, sha))
}

/// A POSIX shell word that stands for exactly `s`.
fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// Writes `<file>.shipped` (through a temporary file, fsynced, then renamed, the folder fsynced).
fn write_marker(path: &Path, sha: &str, bytes: u64, dest: &Destination) -> anyhow::Result<()> {
    use std::io::Write as _;
    let m = marker(path);
    let mut tmp = m.as_os_str().to_os_string();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let text = format!("sha256 {sha}\nbytes {bytes}\ndest {dest}\nshipped_unix_s {stamp}\n");
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, &m)?;
        if let Some(dir) = m.parent() {
            std::fs::File::open(dir)?.sync_all()?;
        }
        Ok(())
    };
    write().map_err(|e| anyhow::anyhow!("{}: cannot write the shipped marker: {e}", m.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn destinations_parse_as_rsync_reads_them() {
        assert_eq!(Destination::parse("  ").unwrap(), None);
        assert_eq!(
            Destination::parse("vibe@trainer:/srv/vibe/box-1").unwrap(),
            Some(Destination::Remote { login: "vibe@trainer".into(), dir: "/srv/vibe/box-1".into() })
        );
        assert_eq!(
            Destination::parse("trainer:incoming").unwrap(),
            Some(Destination::Remote { login: "trainer".into(), dir: "incoming".into() })
        );
        assert_eq!(Destination::parse("/mnt/share/a:b").unwrap(), Some(Destination::Local("/mnt/share/a:b".into())));
        assert_eq!(Destination::parse("out/ship").unwrap(), Some(Destination::Local("out/ship".into())));
        for bad in ["trainer:", "@:/x", ":/x", "-oProxyCommand=x:/y", "a'b:/c", "h:/x\ny"] {
            assert!(Destination::parse(bad).is_err(), "{bad:?} was accepted");
        }
        let d = Destination::parse("u@h:/a/b/").unwrap().unwrap();
        assert_eq!(d.rsync_target(), "u@h:/a/b/");
    }

    #[test]
    fn the_far_digest_is_read_strictly() {
        let sha = "a".repeat(64);
        assert_eq!(parse_far_digest(&format!("12\n{sha}  /x/y\n")), Some((12, sha.clone())));
        assert_eq!(parse_far_digest(&format!("12\n{}  /x/y\n", "g".repeat(64))), None);
        assert_eq!(parse_far_digest("12\n"), None);
        assert_eq!(parse_far_digest(&format!("twelve\n{sha}  /x\n")), None);
        assert_eq!(shell_quote("/a b/it's"), r"'/a b/it'\''s'");
    }

    /// A local destination: every completed file once, byte-identical, marked; the open hour
    /// and the journal stay; a second pass ships nothing; a far copy that differs in content but
    /// not in size or time (which rsync's quick check trusts) is found by the check and copied
    /// again, and with one try only it is left unmarked.
    #[test]
    fn a_local_pass_ships_completed_files_once() {
        if std::process::Command::new("rsync").arg("--version").output().is_err() {
            let ci = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1");
            assert!(!ci, "rsync is missing (scripts/setup installs it)");
            eprintln!("skipped: rsync not installed");
            return;
        }
        let tmp = tempfile::tempdir().unwrap();
        let (src, far) = (tmp.path().join("export"), tmp.path().join("far"));
        std::fs::create_dir_all(&src).unwrap();
        for (name, body) in [
            ("trajectories-2026-12-24T01.csv", "a\n".repeat(1000)),
            ("trajectories-2026-12-24T02.csv", "b\n".repeat(10)),
            ("trajectories-2026-12-24T03.csv.partial", "open hour\n".into()),
            ("journal.json", "{}".into()),
        ] {
            std::fs::write(src.join(name), body).unwrap();
        }
        let cfg = ShipSection { backoff_s: 0.0, attempts: 2, ..ShipSection::default() };
        let s = Shipper::new(&src, Destination::Local(far.clone()), cfg, None, None).unwrap();
        let stop = AtomicBool::new(false);
        let r = s.pass(&stop).unwrap();
        assert_eq!((r.shipped.len(), r.failed.len(), r.already), (2, 0, 0), "{r:?}");
        let mut names: Vec<String> =
            std::fs::read_dir(&far).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        names.sort();
        assert_eq!(names, ["trajectories-2026-12-24T01.csv", "trajectories-2026-12-24T02.csv"]);
        for n in &names {
            assert_eq!(std::fs::read(src.join(n)).unwrap(), std::fs::read(far.join(n)).unwrap());
            let m = std::fs::read_to_string(marker(&src.join(n))).unwrap();
            assert!(m.starts_with(&format!("sha256 {}\n", digest(&src.join(n)).unwrap().1)), "{m}");
        }
        let r = s.pass(&stop).unwrap();
        assert_eq!((r.shipped.len(), r.already), (0, 2));
        // a far copy that differs in content but not in size or time is caught by the check
        let n = src.join("trajectories-2026-12-24T04.csv");
        std::fs::write(&n, "c\n".repeat(10)).unwrap();
        std::fs::write(far.join("trajectories-2026-12-24T04.csv"), "d\n".repeat(10)).unwrap();
        let t = std::fs::metadata(&n).unwrap().modified().unwrap();
        let far_n = far.join("trajectories-2026-12-24T04.csv");
        let set_time = || std::fs::File::options().write(true).open(&far_n).unwrap().set_modified(t).unwrap();
        set_time();
        let r = s.pass(&stop).unwrap();
        assert_eq!((r.shipped.len(), r.failed.len()), (1, 0), "{r:?}");
        assert_eq!(std::fs::read(&n).unwrap(), std::fs::read(&far_n).unwrap());
        drop(s);
        std::fs::remove_file(marker(&n)).unwrap();
        std::fs::write(&far_n, "d\n".repeat(10)).unwrap();
        set_time();
        let one = ShipSection { attempts: 1, ..ShipSection::default() };
        let s = Shipper::new(&src, Destination::Local(far.clone()), one, None, None).unwrap();
        let r = s.pass(&stop).unwrap();
        assert_eq!(r.failed.len(), 1, "{r:?}");
        assert!(r.failed[0].1.contains(DIFFERS), "{}", r.failed[0].1);
        assert!(!marker(&n).exists());
    }
}
