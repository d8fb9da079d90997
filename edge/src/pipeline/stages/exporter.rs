//! The exporter stage: track batches to crash-safe trajectory files.

use super::*;
use crate::export::budget::Reason;
use prometheus_client::metrics::counter::Counter;

pub(super) fn exporter(ctx: &StageContext, ports: &Ports, s: &ExporterSettings) -> anyhow::Result<()> {
    let (options, dir) = (s.options, &s.dir);
    let mut exporter = crate::export::Exporter::open(dir, options)?;
    if let Some(c) = exporter.committed() {
        tracing::info!(dir = %dir.display(), frame = c.frame, rows = c.rows, "exporter recovered its journal");
    }
    let node = node("exporter")?;
    let tracks = batch_service::<TrackBatch>(&node, ports, "tracks")?;
    let exported_service = batch_service::<u64>(&node, ports, "exported")?;
    let exported = exported_service.publisher_builder().create().ice("exported publisher")?;
    // the detections of each frame, for the optional detections file: subscribed before the
    // tracks (the detector waits for this subscriber too), kept until their frame's tracks come
    let det_subscriber = if options.mot_detections {
        let dets = batch_service::<DetectionBatch>(&node, ports, "detections")?;
        Some(dets.subscriber_builder().buffer_size(ports.batch_buffer).create().ice("detections subscriber")?)
    } else {
        None
    };
    let mut pending = DetectionRing::new(if options.mot_detections { ports.batch_buffer } else { 0 });
    let subscriber = tracks.subscriber_builder().buffer_size(ports.batch_buffer).create().ice("tracks subscriber")?;
    let m = &ctx.metrics;
    let dropped = Metrics::counter(&m.batches_dropped, "stage", "exporter");
    let stage_time = Metrics::histogram(&m.stage_latency, "exporter");
    let since_source = Metrics::histogram(&m.pipeline_latency, "exporter");
    let mut gaps = Gaps::default();
    let mut acked = 0u64;
    let deleted: [Counter; 3] = [Reason::Budget, Reason::LowSpaceShipped, Reason::LowSpaceUnshipped]
        .map(|r| Metrics::counter(&m.export_deleted, "reason", r.label()));
    let mut seen = [0u64; 3];
    let mut count_deleted = |now: [u64; 3]| {
        for k in 0..3 {
            deleted[k].inc_by(now[k] - seen[k]);
        }
        seen = now;
    };
    loop {
        let Some(sample) = subscriber.receive().ice("receive tracks")? else {
            exporter.tick()?;
            count_deleted(exporter.stats().deleted);
            match idle(ctx, &node) {
                Idle::Again => continue,
                Idle::UpstreamDone => {
                    tracing::info!("the tracker finished and the queue is empty: completing the files");
                    return exporter.finish();
                }
                Idle::Stop => {
                    exporter.commit()?;
                    return Ok(());
                }
            }
        };
        let flow = item(ctx, Stage::Exporter, || -> anyhow::Result<Flow> {
            let t0 = Instant::now();
            m.begin(Stage::Exporter as usize);
            let origin = sample.header().publisher_id().value();
            let batch: &TrackBatch = sample.payload();
            let head = batch.header;
            dropped.inc_by(gaps.lost(origin, head.seq));
            if let Some(d) = det_subscriber.as_ref() {
                while let Some(s) = d.receive().ice("receive detections")? {
                    pending.insert(s.payload());
                }
            }
            exporter.push_with_detections(batch, pending.take(head.stream, head.frame), origin)?;
            let _ = exported.send_copy(head.frame);
            m.handed_on(Stage::Exporter as usize);
            let s = exporter.stats();
            m.rows_acked.inc_by(s.acked_rows - acked);
            acked = s.acked_rows;
            count_deleted(s.deleted);
            m.rows_pending.set(s.pending_rows as i64);
            m.exporter_lag.set(exporter.lag_seconds());
            if head.is_end() {
                let s = exporter.stats();
                tracing::info!(
                    rows = s.acked_rows,
                    skipped_batches = s.skipped_batches,
                    files = s.files_completed,
                    no_ground = s.no_ground,
                    "exporter finished"
                );
                return Ok(Flow::End);
            }
            let dt = t0.elapsed().as_secs_f64();
            stage_time.observe(dt);
            m.latency_log[Stage::Exporter as usize].record(dt);
            let e2e = wall_ns().saturating_sub(head.sent_ns) as f64 * 1e-9;
            since_source.observe(e2e);
            m.e2e_log.record(e2e);

            Ok(Flow::Next)
        })?;
        if flow == Flow::End {
            return Ok(());
        }
    }
}

/// Detection batches waiting for their frame's track batch (the exporter's detections file):
/// a fixed ring indexed by frame, allocated once.
pub(super) struct DetectionRing {
    slots: Vec<DetectionBatch>,
}

impl DetectionRing {
    pub(super) fn new(capacity: usize) -> Self {
        let empty = BatchHeader { frame: u64::MAX, ..BatchHeader::default() };
        Self { slots: vec![DetectionBatch { header: empty, ..DetectionBatch::default() }; capacity] }
    }

    pub(super) fn insert(&mut self, batch: &DetectionBatch) {
        if batch.header.is_end() || self.slots.is_empty() {
            return;
        }
        let n = self.slots.len() as u64;
        self.slots[(batch.header.frame % n) as usize] = *batch;
    }

    /// The batch of `frame` of `stream`, if it is here.
    pub(super) fn take(&self, stream: u64, frame: u64) -> Option<&DetectionBatch> {
        if self.slots.is_empty() {
            return None;
        }
        let n = self.slots.len() as u64;
        Some(&self.slots[(frame % n) as usize]).filter(|b| b.header.frame == frame && b.header.stream == stream)
    }
}
