//! The detector stage: frames from shared memory through the ONNX detector (and the appearance
//! embedder) into detection batches placed on the ground.

use super::*;

/// The ground point (m) of a detection as the tracker places it: [`anchor_for`] its class (a
/// pedestrian's when unknown) through the camera; NaN when the box does not reach the ground
/// (above the horizon, behind the camera, a non-finite box).
///
/// [`anchor_for`]: crate::track::run::anchor_for
pub fn ground_point(camera: &vibe_calib::Camera, bbox: &vibe_shared::BBox, class: Option<RoadUserClass>) -> [f32; 2] {
    let class = class.unwrap_or(RoadUserClass::Pedestrian);
    match camera.box_to_ground(bbox, class, crate::track::run::anchor_for(class)) {
        Ok(g) if g.x.is_finite() && g.y.is_finite() => [g.x as f32, g.y as f32],
        _ => [f32::NAN; 2],
    }
}

/// The camera of a camera file, if one is configured.
pub(super) fn load_camera(path: Option<&std::path::Path>) -> anyhow::Result<Option<vibe_calib::Camera>> {
    match path {
        Some(path) => Ok(Some(vibe_calib::Camera::from_file(&vibe_shared::formats::camera::read_camera(path)?))),
        None => Ok(None),
    }
}

pub(super) fn detector(ctx: &StageContext, ports: &Ports, s: &DetectorSettings) -> anyhow::Result<()> {
    let mut det = crate::detect::Detector::new(&s.detector)?;
    let camera = load_camera(s.camera.as_deref())?;
    // the appearance embedder: crops of the frame in shared memory, one batch per family
    let mut embedder = match &s.embedder {
        Some(EmbedderSettings { model: path, threads }) => {
            let threads = *threads;
            let e = crate::appearance::Embedder::load(path, threads, crate::wire::MAX_DETECTIONS)
                .map_err(|e| vibe_shared::FormatError::key(&s.config_path, "appearance.model", format!("{e:#}")))?;
            if e.dim() > crate::wire::MAX_EMBEDDING_DIM {
                anyhow::bail!(
                    "{}: appearance.model gives {}-float embeddings, a batch carries at most {}",
                    s.config_path.display(),
                    e.dim(),
                    crate::wire::MAX_EMBEDDING_DIM
                );
            }
            let families: Vec<&str> = e.models().map(|m| m.family.name()).collect();
            tracing::info!(model = %path.display(), dim = e.dim(), threads, ?families, "appearance embedder loaded");
            Some(e)
        }
        None => None,
    };
    let mut to_embed: Vec<vibe_shared::Detection> = Vec::with_capacity(crate::wire::MAX_DETECTIONS);
    let mut embed_times = crate::appearance::EmbedTimes::default();
    let mut embed_failed = false;
    let node = node("detector")?;
    let frames = frames_service(&node, ports)?;
    let dets = batch_service::<DetectionBatch>(&node, ports, "detections")?;
    let progress_service = batch_service::<u64>(&node, ports, "progress")?;
    let progress = progress_service.publisher_builder().create().ice("progress publisher")?;
    let publisher = dets.publisher_builder().create().ice("detections publisher")?;
    let consumers = s.consumers;
    if !wait_until(ctx, &node, "the tracker to connect", || dets.dynamic_config().number_of_subscribers() >= consumers)
    {
        return Ok(());
    }
    let subscriber: Subscriber<Svc, [u8], FrameHeader> =
        frames.subscriber_builder().buffer_size(ports.frame_buffer).create().ice("frames subscriber")?;
    let m = &ctx.metrics;
    let dropped = Metrics::counter(&m.frames_dropped, "reason", "queue_full");
    let stage_time = Metrics::histogram(&m.stage_latency, "detector");
    let since_source = Metrics::histogram(&m.pipeline_latency, "detector");
    let mut gaps = Gaps::default();
    let mut times = crate::detect::StageTimes::default();
    let mut seq: u32 = 0;
    let mut last = FrameHeader::default();
    loop {
        let Some(sample) = subscriber.receive().ice("receive a frame")? else {
            match idle(ctx, &node) {
                Idle::Again => continue,
                Idle::UpstreamDone => break,
                Idle::Stop => return Ok(()),
            }
        };
        let flow = item(ctx, Stage::Detector, || -> anyhow::Result<Flow> {
            let t0 = Instant::now();
            m.begin(Stage::Detector as usize);
            let header = *sample.user_header();
            let origin = sample.header().publisher_id().value();
            dropped.inc_by(gaps.lost(origin, header.seq));
            last = header;
            if header.flags & FLAG_END != 0 {
                return Ok(Flow::End);
            }
            let payload = sample.payload();
            if payload.len() < header.pixel_bytes() || header.width == 0 {
                tracing::warn!(frame = header.frame, "frame sample smaller than its header says; skipped");
                m.idle(Stage::Detector as usize);
                return Ok(Flow::Next);
            }
            // SAFETY: the payload holds height × width × 3 bytes and lives until `sample` drops;
            // OpenCV only reads through this header (the preprocessor resizes from it).
            let mat = unsafe { mat_over(header.height as i32, header.width as i32, payload.as_ptr() as *mut c_void)? };
            let before = times;
            let boxes = det.detect_timed(&mat, &mut times)?;
            let spent = (times.preprocess + times.inference + times.postprocess)
                - (before.preprocess + before.inference + before.postprocess);
            m.detector_seconds.observe(spent.as_secs_f64());
            let mut out = publisher.loan_uninit().ice("loan a detection batch")?;
            DetectionBatch::init_zeroed(out.payload_mut());
            // SAFETY: initialised (to the default batch) just above.
            let mut out = unsafe { out.assume_init() };
            let batch = out.payload_mut();
            batch.clear(BatchHeader::of_frame(&header, seq));
            batch.frame_rate_mhz = header.frame_rate_mhz;
            for b in boxes {
                let mut msg = DetectionMsg::new(b.bbox, b.score, Some(b.class));
                if let Some(camera) = camera.as_ref() {
                    msg.ground = ground_point(camera, &b.bbox, Some(b.class));
                }
                batch.push(msg);
            }
            if let Some(e) = embedder.as_mut() {
                let t = Instant::now();
                to_embed.clear();
                to_embed.extend(batch.as_slice().iter().map(|d| d.detection(0)));
                let dim = e.dim();
                match e.embed_timed(&mat, &to_embed, &mut embed_times) {
                    Ok(features) => {
                        batch.set_embeddings(dim, features);
                    }
                    // this frame goes on without appearance (the tracker then uses IOU and
                    // distance only); said once, not every frame
                    Err(err) if !embed_failed => {
                        tracing::warn!(frame = header.frame, "appearance embedder failed: {err:#}");
                        embed_failed = true;
                    }
                    Err(_) => {}
                }
                let dt = t.elapsed().as_secs_f64();
                m.embedder_seconds.observe(dt);
                m.embedder_log.record(dt);
            }
            drop(mat);
            drop(sample);
            out.send().ice("send detections")?;
            let _ = progress.send_copy(header.frame);
            m.handed_on(Stage::Detector as usize);
            seq = seq.wrapping_add(1);
            let dt = t0.elapsed().as_secs_f64();
            stage_time.observe(dt);
            m.latency_log[Stage::Detector as usize].record(dt);
            since_source.observe(wall_ns().saturating_sub(header.sent_ns) as f64 * 1e-9);

            Ok(Flow::Next)
        })?;
        if flow == Flow::End {
            break;
        }
    }
    drop(subscriber);
    if embedder.is_some() {
        let (n, _, _) = m.embedder_log.summary();
        let per = |d: Duration| if n == 0 { 0.0 } else { d.as_secs_f64() * 1e3 / n as f64 };
        tracing::info!(
            frames = n,
            cut_ms = per(embed_times.cut),
            run_ms = per(embed_times.run),
            "appearance embedder per frame: cutting the crops, ONNX Runtime"
        );
    }
    let mut out = publisher.loan_uninit().ice("loan the end marker")?;
    DetectionBatch::init_zeroed(out.payload_mut());
    // SAFETY: initialised just above.
    let mut out = unsafe { out.assume_init() };
    out.payload_mut().header = BatchHeader::end(last.frame, last.stream, last.flags, seq);
    out.send().ice("send the end marker")?;
    linger(ctx, &node, || dets.dynamic_config().number_of_subscribers());
    Ok(())
}
