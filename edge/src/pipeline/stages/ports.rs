//! The iceoryx2 side of every stage: its node, the services by name, waiting for a peer,
//! lingering at the end, and counting what a publisher's sequence numbers say was lost.

use super::*;

pub(super) type Svc = ipc::Service;

/// An iceoryx2 call's error as one naming what failed: `publisher.send().ice("send tracks")?`.
/// `what` is formatted only on failure (a `&'static str` on the per-item paths: nothing is
/// allocated when the call succeeds).
pub(super) trait Ice<T> {
    fn ice(self, what: impl std::fmt::Display) -> anyhow::Result<T>;
}

impl<T, E: std::fmt::Debug> Ice<T> for Result<T, E> {
    fn ice(self, what: impl std::fmt::Display) -> anyhow::Result<T> {
        self.map_err(|e| anyhow::anyhow!("iceoryx2: {what}: {e:?}"))
    }
}

/// A node of this stage; dead nodes of earlier runs (a killed stage) are cleaned up first, so
/// a restarted stage can take their place.
pub fn node(stage: &str) -> anyhow::Result<Node<Svc>> {
    let name = NodeName::new(&format!("vibe-{stage}")).ice(format!("node name for {stage}"))?;
    let node = NodeBuilder::new().name(&name).create::<Svc>().ice(format!("node for {stage}"))?;
    let cleaned = node.try_cleanup_dead_nodes();
    if cleaned.cleanups > 0 || cleaned.failed_cleanups > 0 {
        tracing::info!(
            stage,
            cleaned = cleaned.cleanups,
            failed = cleaned.failed_cleanups,
            "cleaned up dead iceoryx2 nodes"
        );
    }
    Ok(node)
}

pub(super) fn service_name(name: &str) -> anyhow::Result<ServiceName> {
    ServiceName::new(name).ice(format!("service name {name}"))
}

/// The frames service: `[u8]` pixels with a [`FrameHeader`].
pub(super) fn frames_service(node: &Node<Svc>, ports: &Ports) -> anyhow::Result<PubSub<Svc, [u8], FrameHeader>> {
    let name = ports.service("frames");
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeader>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(ports.frame_buffer)
        // two: the detector swaps to a newer frame while it still holds the older one
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .max_publishers(2)
        .max_subscribers(4)
        .open_or_create()
        .ice(format!("service {name}"))
}

pub(super) fn batch_service<T: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    ports: &Ports,
    suffix: &str,
) -> anyhow::Result<PubSub<Svc, T, ()>> {
    let name = ports.service(suffix);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<T>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(ports.batch_buffer)
        .subscriber_max_borrowed_samples(1)
        .history_size(0)
        .max_publishers(2)
        .max_subscribers(4)
        .open_or_create()
        .ice(format!("service {name}"))
}

/// Identity of a source stream: for a file, a hash of its absolute path and size (the same
/// file gives the same stream, so an interrupted run resumes); for a live source, the start
/// time.
pub fn stream_id(spec: &SourceSpec) -> u64 {
    match spec {
        SourceSpec::File(p) => {
            let abs = std::path::absolute(p).unwrap_or_else(|_| p.clone());
            let len = std::fs::metadata(p).map_or(0, |m| m.len());
            let mut key = abs.to_string_lossy().into_owned().into_bytes();
            key.extend_from_slice(&len.to_le_bytes());
            crate::export::fnv1a64(&key).max(1)
        }
        _ => wall_ns().max(1),
    }
}

/// Waits until `ready` holds, the stop flag is set (false), or a termination signal arrives.
pub(super) fn wait_until(ctx: &StageContext, node: &Node<Svc>, what: &str, mut ready: impl FnMut() -> bool) -> bool {
    let started = Instant::now();
    let mut told = false;
    while !ready() {
        if ctx.stopped() || node.wait(Duration::from_millis(2)).is_err() {
            ctx.stop.store(true, Ordering::Relaxed);
            return false;
        }
        if !told && started.elapsed() > Duration::from_secs(5) {
            tracing::info!("still waiting for {what}");
            told = true;
        }
    }
    true
}

/// Waits (up to [`LINGER`]) until a service has no subscriber left: the consumer took the end
/// marker and closed.
pub(super) fn linger(ctx: &StageContext, node: &Node<Svc>, subscribers: impl Fn() -> usize) {
    let until = Instant::now() + LINGER;
    while subscribers() > 0 && Instant::now() < until && !ctx.stopped() {
        if node.wait(Duration::from_millis(2)).is_err() {
            break;
        }
    }
}

/// Counts the items lost between two sequence numbers of one publisher.
#[derive(Debug, Default)]
pub(super) struct Gaps {
    origin: u128,
    last: Option<u32>,
}

impl Gaps {
    pub(super) fn lost(&mut self, origin: u128, seq: u32) -> u64 {
        let lost = match self.last {
            Some(last) if origin == self.origin && seq > last => u64::from(seq - last - 1),
            _ => 0,
        };
        self.origin = origin;
        self.last = Some(seq);
        lost
    }
}
