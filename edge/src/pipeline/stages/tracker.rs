//! The tracker stage: detection batches through the ground-plane tracker into track batches.

use super::*;

/// The source's frame rate when a batch does not carry it (the source stage sends the rate its
/// video declares, 0 when it declares none): the pacer's default. The stage no longer reopens
/// the video to ask it again (it would answer the same).
const FALLBACK_RATE_HZ: f64 = crate::source::pace::DEFAULT_RATE_HZ;

/// The ViBe tracker's settings from the configuration's `[tracker]` section (the rest default).
pub(super) fn vibe_config(t: &crate::config::TrackerSection) -> ViBeConfig {
    ViBeConfig {
        confirm_s: t.confirm_s,
        max_lost_s: t.max_lost_s,
        low_score: t.low_score,
        backfill: t.backfill,
        border: t.border,
        ..ViBeConfig::default()
    }
}

pub(super) fn tracker(ctx: &StageContext, ports: &Ports, s: &TrackerSettings) -> anyhow::Result<()> {
    // one tracker per stream, at the stream's tracker rate
    let at = |rate: f64| ViBeConfig { frame_rate: rate, ..s.vibe };
    match load_camera(s.camera.as_deref())? {
        Some(camera) => track_loop(ctx, ports, s.rate_hz, |rate| {
            ViBeTracker::new(at(rate), crate::track::run::camera_ground(&camera))
        }),
        None => track_loop(ctx, ports, s.rate_hz, |rate| ViBeTracker::new(at(rate), ImageSpace)),
    }
}

/// The tracker's clock for a source of `source_fps` frames a second paced to `rate_hz` (0: not
/// paced): its rate (Hz: one `update` a tick) and the source frames a tick spans. Paced, the
/// tracker ticks at the paced rate, so the frames pacing skips on purpose are inside a tick
/// (the filters predict over them in one step, and a tentative track is not deleted for a frame
/// nobody looked at); otherwise a tick is one source frame.
pub fn tracker_clock(source_fps: f64, rate_hz: f64) -> (f64, f64) {
    if rate_hz > 0.0 && rate_hz < source_fps {
        (rate_hz, source_fps / rate_hz)
    } else {
        (source_fps, 1.0)
    }
}

/// The tracker stage's loop; `make(rate)` makes the tracker of a stream at `rate` updates a
/// second, for a source paced to `rate_hz` (0: not paced).
pub(super) fn track_loop<P: Projector>(
    ctx: &StageContext,
    ports: &Ports,
    rate_hz: f64,
    make: impl Fn(f64) -> ViBeTracker<P>,
) -> anyhow::Result<()> {
    let node = node("tracker")?;
    let dets = batch_service::<DetectionBatch>(&node, ports, "detections")?;
    let tracks = batch_service::<TrackBatch>(&node, ports, "tracks")?;
    let publisher = tracks.publisher_builder().create().ice("tracks publisher")?;
    if !wait_until(ctx, &node, "the exporter to connect", || tracks.dynamic_config().number_of_subscribers() > 0) {
        return Ok(());
    }
    let subscriber = dets.subscriber_builder().buffer_size(ports.batch_buffer).create().ice("detections subscriber")?;
    let m = &ctx.metrics;
    let dropped = Metrics::counter(&m.batches_dropped, "stage", "tracker");
    let stage_time = Metrics::histogram(&m.stage_latency, "tracker");
    let since_source = Metrics::histogram(&m.pipeline_latency, "tracker");
    let (rate, mut tick) = tracker_clock(FALLBACK_RATE_HZ, rate_hz);
    let mut tracker = make(rate);
    // past this many empty frames every track is deleted: more steps change nothing
    let mut max_gap_steps = u64::from(tracker.config().max_missed()) + 1;
    let mut gaps = Gaps::default();
    let matches = crate::telemetry::MATCH_STAGES.map(|s| Metrics::counter(&m.tracker_matches, "stage", s));
    let mut counted = [0u64; 3];
    let mut told_mismatch = false;
    let mut detections: Vec<vibe_shared::Detection> = Vec::with_capacity(crate::wire::MAX_DETECTIONS);
    // capture times of recent frames, for the rows a track had before its confirmation
    let mut times = [(u64::MAX, 0u64); 128];
    let mut stream = 0u64;
    let mut last_frame: Option<u64> = None;
    let mut seq: u32 = 0;
    // the header of the end marker: the upstream's, or one made here when it never came
    let mut end = BatchHeader::default();
    loop {
        let Some(sample) = subscriber.receive().ice("receive detections")? else {
            match idle(ctx, &node) {
                Idle::Again => continue,
                Idle::UpstreamDone => {
                    end = BatchHeader::end(last_frame.unwrap_or(0), stream, 0, 0);
                    break;
                }
                Idle::Stop => return Ok(()),
            }
        };
        let flow = item(ctx, Stage::Tracker, || -> anyhow::Result<Flow> {
            let t0 = Instant::now();
            m.begin(Stage::Tracker as usize);
            let batch: &DetectionBatch = sample.payload();
            let head = batch.header;
            let sent_ns = head.sent_ns;
            dropped.inc_by(gaps.lost(sample.header().publisher_id().value(), head.seq));
            if head.is_end() {
                end = head;
                return Ok(Flow::End);
            }
            if head.stream != stream {
                // a new stream (the first, or a new source): a fresh tracker on its clock
                let fps = FrameHeader::rate_hz(batch.frame_rate_mhz).unwrap_or(FALLBACK_RATE_HZ);
                let (rate, t) = tracker_clock(fps, rate_hz);
                tick = t;
                tracker = make(rate);
                max_gap_steps = u64::from(tracker.config().max_missed()) + 1;
                counted = [0; 3];
                stream = head.stream;
                last_frame = None;
            }
            if last_frame.is_some_and(|l| head.frame <= l) {
                // a restarted source re-sends frames this tracker has seen
                m.idle(Stage::Tracker as usize);
                return Ok(Flow::Next);
            }
            if let Some(l) = last_frame {
                m.tracker_gap_frames.inc_by(step_over_gap(&mut tracker, l, head.frame, tick, max_gap_steps));
            }
            last_frame = Some(head.frame);
            times[(head.frame % times.len() as u64) as usize] = (head.frame, head.timestamp_ns);
            let mot_frame = u32::try_from(head.frame + 1).unwrap_or(u32::MAX);
            detections.clear();
            detections.extend(batch.as_slice().iter().map(|d| d.detection(mot_frame)));
            let dim = tracker.config().feature_dim;
            let features = batch.features().filter(|_| dim > 0);
            if features.is_some() && batch.embedding_dim as usize != dim && !told_mismatch {
                tracing::warn!(
                    batch = batch.embedding_dim,
                    tracker = dim,
                    "the detector's embeddings have another length than the tracker's: tracking without them"
                );
                told_mismatch = true;
            }
            let rows = match features {
                Some(f) => tracker.update_with_features(mot_frame, &detections, f),
                None => tracker.update(mot_frame, &detections),
            };
            let mut out = publisher.loan_uninit().ice("loan a track batch")?.write_payload(TrackBatch::default());
            let tb = out.payload_mut();
            tb.header = head.relay(seq);
            let mut confirmed = 0i64;
            for r in rows.iter().take(MAX_TRACKS + 1) {
                let frame = u64::from(r.frame.saturating_sub(1));
                let (f, ts) = times[(frame % times.len() as u64) as usize];
                confirmed += i64::from(frame == head.frame);
                let g = r.ground.map_or([f32::NAN; 2], |g| [g.x as f32, g.y as f32]);
                let v = r.velocity.map_or([f32::NAN; 2], |(x, y)| [x as f32, y as f32]);
                tb.push(TrackMsg {
                    id: r.id,
                    class: r.class.map_or(crate::wire::NO_CLASS, |c| c.code()),
                    filled: u8::from(!r.observed),
                    bbox: [r.bbox.x as f32, r.bbox.y as f32, r.bbox.w as f32, r.bbox.h as f32],
                    ground: g,
                    velocity: v,
                    sigma_m: r.sigma_m.map_or(f32::NAN, |s| s as f32),
                    frame,
                    timestamp_ns: if f == frame { ts } else { head.timestamp_ns },
                    ..TrackMsg::default()
                });
            }
            m.tracks_confirmed.set(confirmed);
            m.track_rows.inc_by(u64::from(tb.len));
            let now = tracker.stage_counts();
            for ((c, n), was) in matches.iter().zip(now).zip(&mut counted) {
                c.inc_by(n.saturating_sub(*was));
                *was = n;
            }
            drop(sample);
            out.send().ice("send tracks")?;
            m.handed_on(Stage::Tracker as usize);
            seq = seq.wrapping_add(1);
            let dt = t0.elapsed().as_secs_f64();
            stage_time.observe(dt);
            m.latency_log[Stage::Tracker as usize].record(dt);
            since_source.observe(wall_ns().saturating_sub(sent_ns) as f64 * 1e-9);

            Ok(Flow::Next)
        })?;
        if flow == Flow::End {
            break;
        }
    }
    drop(subscriber);
    let end = TrackBatch { header: BatchHeader::end(end.frame, end.stream, end.flags, seq), ..TrackBatch::default() };
    publisher.send_copy(end).ice("send the end marker")?;
    linger(ctx, &node, || tracks.dynamic_config().number_of_subscribers());
    Ok(())
}

/// Advances `tracker` over the ticks (of `tick` source frames, see [`tracker_clock`]) between
/// the frames `last` and `next` (0-based source frames) that never reached it — dropped on the
/// way, or the whole tick skipped — as [`FrameTracker::skip`]s, so its predictions move on and
/// its confirmed tracks count the misses as a tracker that saw every tick would (a tentative
/// track is not deleted for a frame nobody saw). At most `max_steps`
/// ticks are stepped (beyond the tracker's longest miss, more change nothing). What those steps
/// report is dropped: a row of a frame nobody saw is a prediction, not an observation. Returns
/// the ticks missed.
pub fn step_over_gap(tracker: &mut impl FrameTracker, last: u64, next: u64, tick: f64, max_steps: u64) -> u64 {
    let span = next.saturating_sub(last);
    let tick = if tick.is_finite() && tick >= 1.0 { tick } else { 1.0 };
    let missed = ((span as f64 / tick).round() as u64).saturating_sub(1);
    for i in 1..=missed.min(max_steps) {
        // the missed ticks' frames, evenly between the two seen ones
        let frame = last + (i as f64 * span as f64 / (missed + 1) as f64).round() as u64;
        tracker.skip(u32::try_from(frame + 1).unwrap_or(u32::MAX));
    }
    missed
}
