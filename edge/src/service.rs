//! Running under systemd (`Type=notify`, `WatchdogSec=`): the service manager's notify protocol,
//! spoken by `vibe-edge run` through the `sd-notify` crate when `NOTIFY_SOCKET` is set.
//!
//! - `READY=1` once, when the service is doing its job: in threads mode when every stage has
//!   handled its first item (a frame read, detected, tracked, exported); in process mode when all
//!   four stage processes run (the supervisor does not see their items).
//! - `WATCHDOG=1` every half of `WATCHDOG_USEC`, **only while `/healthz` would answer 200**
//!   ([`Metrics::health`]: no stage stalled with live input, none failed). A hung stage — a read
//!   that never returns, an inference or a write that blocks — stops the pings, and systemd
//!   restarts the service (`Restart=on-failure` covers the watchdog); a crash is not needed. In
//!   process mode each stage process knows its own stalls and serves them on its own `/healthz`
//!   (`metrics.port` + 1 + its index): before each ping the supervisor asks them
//!   ([`stage_healthy`]); a stage it cannot reach (restarting, or `metrics.port = 0`) is judged by
//!   the supervisor's own view (it restarts dead stages itself).
//! - `STATUS=` every [`STATUS_EVERY`] and whenever the state changes (starting, running,
//!   unhealthy): frames per second since the last status, confirmed tracks, rows acknowledged
//!   (shown by `systemctl status vibe-edge`).
//! - `STOPPING=1` when the run ends.
//!
//! [`Watch`] is the decision (pure, tested without a socket); [`Notifier`] sends what it decides.

use std::time::{Duration, Instant};

use crate::telemetry::Metrics;

/// How often the status line is sent.
pub const STATUS_EVERY: Duration = Duration::from_secs(5);

/// What the service looks like now.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct View {
    /// Every stage has handled its first item (or, in process mode, runs).
    pub started: bool,
    /// `/healthz` would answer 200.
    pub healthy: bool,
    /// Frames read so far.
    pub frames: u64,
    /// Confirmed tracks now.
    pub tracks: i64,
    /// Rows acknowledged so far.
    pub rows_acked: u64,
}

/// What to tell the service manager now.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Tell {
    /// `READY=1`.
    pub ready: bool,
    /// `WATCHDOG=1`.
    pub watchdog: bool,
    /// `STATUS=…`.
    pub status: Option<String>,
}

impl Tell {
    /// Whether there is nothing to send.
    pub fn is_empty(&self) -> bool {
        !self.ready && !self.watchdog && self.status.is_none()
    }
}

/// The notify protocol's decisions over time.
#[derive(Debug, Clone)]
pub struct Watch {
    ready_sent: bool,
    /// Ping interval (half the watchdog timeout), if the watchdog is on.
    ping_every: Option<Duration>,
    last_ping: Option<Instant>,
    last_status: Option<(Instant, u64)>,
    last_state: &'static str,
}

impl Watch {
    /// A watch for a service whose watchdog timeout is `watchdog` (`None`: no watchdog).
    pub fn new(watchdog: Option<Duration>) -> Self {
        Self {
            ready_sent: false,
            ping_every: watchdog.filter(|d| !d.is_zero()).map(|d| d / 2),
            last_ping: None,
            last_status: None,
            last_state: "",
        }
    }

    /// Whether a watchdog ping would be sent at `now` if the service were healthy.
    pub fn ping_due(&self, now: Instant) -> bool {
        self.ping_every.is_some_and(|every| self.last_ping.is_none_or(|t| now.duration_since(t) >= every))
    }

    /// What to send at `now` for the service as `view` shows it.
    pub fn poll(&mut self, now: Instant, view: &View) -> Tell {
        let mut tell = Tell::default();
        if view.started && !self.ready_sent {
            self.ready_sent = true;
            tell.ready = true;
        }
        if self.ping_due(now) && view.healthy {
            self.last_ping = Some(now);
            tell.watchdog = true;
        }
        let state = if !view.started {
            "starting"
        } else if view.healthy {
            "running"
        } else {
            "unhealthy (see /healthz)"
        };
        let due = self.last_status.is_none_or(|(t, _)| now.duration_since(t) >= STATUS_EVERY);
        if due || state != self.last_state {
            self.last_state = state;
            let fps = match self.last_status {
                Some((t, frames)) => {
                    view.frames.saturating_sub(frames) as f64 / now.duration_since(t).as_secs_f64().max(1e-9)
                }
                None => 0.0,
            };
            tell.status = Some(format!(
                "{state}: {fps:.1} frames/s, {} tracks, {} rows acknowledged",
                view.tracks, view.rows_acked
            ));
            self.last_status = Some((now, view.frames));
        }
        tell
    }
}

/// Asks the `/healthz` of a stage process on the loopback `port`: `Some(true)` for 200,
/// `Some(false)` for any other answer (503: stalled or failed), `None` when nothing answers
/// within half a second.
pub fn stage_healthy(port: u16) -> Option<bool> {
    use std::io::{Read, Write};
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let mut s = std::net::TcpStream::connect_timeout(&addr, Duration::from_millis(200)).ok()?;
    s.set_read_timeout(Some(Duration::from_millis(500))).ok()?;
    s.set_write_timeout(Some(Duration::from_millis(200))).ok()?;
    s.write_all(b"GET /healthz HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n").ok()?;
    let mut head = [0u8; 64];
    let mut n = 0;
    while n < head.len() {
        match s.read(&mut head[n..]) {
            Ok(0) | Err(_) => break,
            Ok(k) => n += k,
        }
    }
    let line = std::str::from_utf8(&head[..n]).ok()?.lines().next()?.to_string();
    let code = line.split_whitespace().nth(1)?;
    Some(code == "200")
}

/// Sends the [`Watch`]'s decisions to the service manager.
pub struct Notifier {
    watch: Watch,
    processes: bool,
    /// Process mode with `metrics.port` set: stage N answers `/healthz` on this + N.
    stage_ports: Option<u16>,
    last_tick: Option<Instant>,
}

/// [`Notifier::tick`] looks at the service at most this often, however often it is called (the
/// supervisor's loop turns every 20 ms).
pub const TICK_EVERY: Duration = Duration::from_millis(200);

impl Notifier {
    /// The notifier of a service manager that started this process (`NOTIFY_SOCKET` set), with
    /// its watchdog when `WATCHDOG_USEC` (and `WATCHDOG_PID`, if set, is this process) asks for
    /// one; `None` when no service manager is listening. `processes`: the stages run as processes;
    /// `metrics_port`: the configuration's `metrics.port` (0: off).
    pub fn from_env(processes: bool, metrics_port: u16) -> Option<Self> {
        std::env::var_os("NOTIFY_SOCKET")?;
        let mut usec = 0u64;
        let watchdog = sd_notify::watchdog_enabled(false, &mut usec).then(|| Duration::from_micros(usec));
        tracing::info!(watchdog_s = watchdog.map(|d| d.as_secs_f64()), "speaking the systemd notify protocol");
        let stage_ports = (processes && metrics_port != 0).then(|| metrics_port.saturating_add(1));
        Some(Self { watch: Watch::new(watchdog), processes, stage_ports, last_tick: None })
    }

    /// The service as `metrics` show it.
    pub fn view(&self, metrics: &Metrics) -> View {
        let started =
            if self.processes { metrics.all_running() } else { metrics.latency_log.iter().all(|log| log.count() > 0) };
        View {
            started,
            healthy: metrics.health().0,
            frames: metrics.frames_in.get(),
            tracks: metrics.tracks_confirmed.get(),
            rows_acked: metrics.rows_acked.get(),
        }
    }

    /// Send what is due now (call often; it looks at most every [`TICK_EVERY`]).
    pub fn tick(&mut self, metrics: &Metrics) {
        let now = Instant::now();
        if self.last_tick.is_some_and(|t| now.duration_since(t) < TICK_EVERY) {
            return;
        }
        self.last_tick = Some(now);
        let mut view = self.view(metrics);
        // process mode: the stages' own /healthz, asked only when a ping is due
        if let Some(base) = self.stage_ports.filter(|_| view.healthy && self.watch.ping_due(now)) {
            let stalled = (0..4u16).filter_map(|n| stage_healthy(base.saturating_add(n))).any(|ok| !ok);
            if stalled {
                tracing::warn!("a stage process reports itself unhealthy: the systemd watchdog is not fed");
                view.healthy = false;
            }
        }
        let tell = self.watch.poll(now, &view);
        if tell.is_empty() {
            return;
        }
        let mut states = Vec::with_capacity(3);
        if tell.ready {
            states.push(sd_notify::NotifyState::Ready);
        }
        if tell.watchdog {
            states.push(sd_notify::NotifyState::Watchdog);
        }
        if let Some(s) = tell.status.as_deref() {
            states.push(sd_notify::NotifyState::Status(s));
        }
        if let Err(e) = sd_notify::notify(false, &states) {
            tracing::warn!("systemd notify: {e}");
        }
    }

    /// Tell the service manager the run is ending.
    pub fn stopping(&self) {
        let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Stopping]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stage_process_health_is_read_from_its_healthz() {
        let m = Metrics::with_log_capacity(16);
        let e = crate::telemetry::Endpoint::start(0, std::sync::Arc::clone(&m)).unwrap();
        assert_eq!(stage_healthy(e.port), Some(true));
        m.set_state(2, crate::telemetry::StageState::Failed);
        assert_eq!(stage_healthy(e.port), Some(false), "503 is unhealthy");
        let port = e.port;
        drop(e);
        assert_eq!(stage_healthy(port), None, "nothing listens");
    }

    fn view(started: bool, healthy: bool, frames: u64) -> View {
        View { started, healthy, frames, tracks: 3, rows_acked: 10 }
    }

    #[test]
    fn ready_once_when_every_stage_has_started() {
        let t0 = Instant::now();
        let mut w = Watch::new(None);
        assert!(!w.poll(t0, &view(false, true, 0)).ready);
        assert!(w.poll(t0 + Duration::from_millis(250), &view(true, true, 5)).ready);
        assert!(!w.poll(t0 + Duration::from_millis(500), &view(true, true, 9)).ready, "READY=1 is sent once");
    }

    #[test]
    fn the_watchdog_is_fed_at_half_its_timeout_only_while_healthy() {
        let t0 = Instant::now();
        let mut w = Watch::new(Some(Duration::from_secs(2)));
        let ms = |n: u64| t0 + Duration::from_millis(n);
        assert!(w.poll(ms(0), &view(true, true, 0)).watchdog);
        assert!(!w.poll(ms(500), &view(true, true, 0)).watchdog, "not due before 1 s");
        assert!(w.poll(ms(1000), &view(true, true, 0)).watchdog);
        // a stalled stage: no ping however long, so systemd restarts the service
        for n in [2000, 3000, 4000, 9000] {
            assert!(!w.poll(ms(n), &view(true, false, 0)).watchdog, "{n} ms");
        }
        assert!(w.poll(ms(9250), &view(true, true, 0)).watchdog, "pings again once healthy");
        assert!(!Watch::new(None).poll(ms(0), &view(true, true, 0)).watchdog, "no watchdog asked for");
    }

    #[test]
    fn the_status_line_gives_the_frame_rate_since_the_last_one() {
        let t0 = Instant::now();
        let mut w = Watch::new(None);
        let first = w.poll(t0, &view(false, true, 0)).status.unwrap();
        assert!(first.starts_with("starting"), "{first}");
        assert!(w.poll(t0 + Duration::from_millis(500), &view(false, true, 0)).status.is_none(), "every 5 s");
        let s = w.poll(t0 + Duration::from_secs(1), &view(true, true, 15)).status.unwrap();
        assert!(s.starts_with("running: 15.0 frames/s"), "a new state is told at once: {s}");
        assert!(w.poll(t0 + Duration::from_secs(2), &view(true, true, 30)).status.is_none(), "every 5 s");
        let s = w.poll(t0 + Duration::from_secs(6), &view(true, true, 90)).status.unwrap();
        assert_eq!(s, "running: 15.0 frames/s, 3 tracks, 10 rows acknowledged");
        let s = w.poll(t0 + Duration::from_secs(7), &view(true, false, 90)).status.unwrap();
        assert!(s.starts_with("unhealthy") && s.contains(" 0.0 frames/s"), "{s}");
    }
}
