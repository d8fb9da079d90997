//! The source stage: frames from a file, a stream or a camera into shared memory.

use super::*;

pub(super) fn source(ctx: &StageContext, ports: &Ports, s: &SourceSettings) -> anyhow::Result<()> {
    let spec = &s.spec;
    let live = spec.is_live();
    let realtime = ctx.realtime || s.realtime || live;
    let mut video = VideoSource::open_spec(spec)?;
    let (sw, sh) = video.size();
    let (w, h) = s.size.unwrap_or((sw, sh));
    let bytes = w as usize * h as usize * 3;
    let stream = stream_id(spec);
    let fps = video.fps();
    let declared = video.declared_frames();
    let node = node("source")?;
    let frames = frames_service(&node, ports)?;
    let publisher = frames
        .publisher_builder()
        .initial_max_slice_len(bytes)
        .allocation_strategy(AllocationStrategy::Static)
        .create()
        .ice("frames publisher")?;
    let progress_service = batch_service::<u64>(&node, ports, "progress")?;
    let progress = progress_service.subscriber_builder().create().ice("progress subscriber")?;
    let exported_service = batch_service::<u64>(&node, ports, "exported")?;
    let exported = exported_service.subscriber_builder().create().ice("exported subscriber")?;
    // Resume an interrupted run of the same file after the exporter's watermark.
    let resume_after = match (live, crate::export::read_watermark(&s.export_dir)) {
        (false, Some(c)) if c.stream == stream => Some(c.frame),
        _ => None,
    };
    if let Some(f) = resume_after {
        tracing::info!(frame = f, "resuming after the exporter's last durable frame");
    }
    let mut pacer = if s.rate_hz > 0.0 { RatePacer::new(s.rate_hz) } else { None };
    let m = &ctx.metrics;
    let dropped_rate = Metrics::counter(&m.frames_dropped, "reason", "rate");
    let no_consumer = Metrics::counter(&m.frames_dropped, "reason", "no_consumer");
    let stage_time = Metrics::histogram(&m.stage_latency, "source");
    ctx.progress.set_length(declared);
    tracing::info!(source = %spec.name().display(), width = w, height = h, fps, declared, realtime, "source open");

    if !wait_until(ctx, &node, "the detector to connect", || frames.dynamic_config().number_of_subscribers() > 0) {
        return Ok(());
    }
    let (window, export_window, stall) = (s.window, s.export_window, s.stall);
    let mut done: Option<u64> = None; // newest frame the detector finished
    let mut written: Option<u64> = None; // newest frame the exporter wrote
    let mut last_progress = Instant::now();
    let mut private = Mat::default();
    let mut seq: u32 = 0;
    let mut sent: u64 = 0;
    let mut last_sent: Option<u64> = None;
    let mut last_read: Option<u64> = None;
    let (mut index_offset, mut ts_offset_ms, mut last_ts_ms) = (0u64, 0.0f64, 0.0f64);
    let started = Instant::now();
    let mut first_ts: Option<f64> = None;
    let flags = if live { FLAG_LIVE } else { 0 };
    let base_ns = if live { wall_ns() } else { 0 };
    loop {
        if ctx.stopped() || (s.max_frames > 0 && last_read.is_some_and(|l| l + 1 >= s.max_frames)) {
            break;
        }
        // batch mode: stay at most `window` frames ahead of the detector
        if !realtime {
            loop {
                while let Ok(Some(s)) = progress.receive() {
                    done = Some(done.map_or(*s.payload(), |d| d.max(*s.payload())));
                    last_progress = Instant::now();
                }
                while let Ok(Some(s)) = exported.receive() {
                    written = Some(written.map_or(*s.payload(), |d| d.max(*s.payload())));
                    last_progress = Instant::now();
                }
                let behind = |by: Option<u64>| match (last_sent, by) {
                    (None, _) => 0,
                    (Some(_), None) => sent,
                    (Some(l), Some(d)) => l.saturating_sub(d),
                };
                let (ahead, unexported) = (behind(done), behind(written));
                if (ahead < window && unexported < export_window) || ctx.stopped() {
                    break;
                }
                if last_progress.elapsed() > stall {
                    tracing::warn!(ahead, unexported, "the detector or the exporter made no progress; sending on");
                    last_progress = Instant::now();
                    break;
                }
                if node.wait(IDLE).is_err() {
                    ctx.stop.store(true, Ordering::Relaxed);
                    break;
                }
            }
        }
        let t0 = Instant::now();
        let mut sample = publisher.loan_slice_uninit(bytes).ice("loan a frame")?;
        let ptr = sample.payload_mut().as_mut_ptr() as *mut c_void;
        // SAFETY: the sample holds `bytes` = h × w × 3 bytes and outlives `shm`.
        let mut shm = unsafe { mat_over(h, w, ptr)? };
        let direct = (sw, sh) == (w, h);
        m.begin(Stage::Source as usize);
        let read = if direct { video.read_into(&mut shm) } else { video.read_into(&mut private) };
        m.idle(Stage::Source as usize);
        let mut info = match read {
            Ok(Some(info)) => info,
            Ok(None) if s.loop_file && !live && last_read.is_some() => {
                // play the file again, continuing its frame numbers and clock
                let period = if fps > 0.0 { 1000.0 / fps } else { 0.0 };
                index_offset = last_read.map_or(0, |l| l + 1);
                ts_offset_ms = last_ts_ms + period;
                video = VideoSource::open_spec(spec)?;
                continue;
            }
            Ok(None) => break,
            Err(e @ SourceError::Truncated { .. }) => {
                eprintln!("warning: {e}");
                if let Ok(mut slot) = ctx.ended_early.lock() {
                    *slot = Some(e.to_string());
                }
                break;
            }
            Err(e) => return Err(e.into()),
        };
        if !direct || !std::ptr::eq(shm.data() as *const c_void, ptr) {
            // another size (configured, or the stream changed): resize into the sample
            let from = if direct { &shm } else { &private };
            // SAFETY: as above.
            let mut dst = unsafe { mat_over(h, w, ptr)? };
            opencv::imgproc::resize(from, &mut dst, Size::new(w, h), 0.0, 0.0, opencv::imgproc::INTER_LINEAR)?;
        }
        info.index += index_offset;
        info.timestamp_ms += ts_offset_ms;
        last_ts_ms = info.timestamp_ms;
        ctx.progress.inc(1);
        last_read = Some(info.index);
        if resume_after.is_some_and(|r| info.index <= r) {
            continue;
        }
        if let Some(p) = pacer.as_mut() {
            if !p.admit(info.timestamp_ms) {
                dropped_rate.inc();
                continue;
            }
        }
        let decoded = t0.elapsed();
        if realtime && !live {
            // pace a file like a camera
            let first = *first_ts.get_or_insert(info.timestamp_ms);
            let due = Duration::from_secs_f64(((info.timestamp_ms - first) / 1e3).max(0.0));
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        let t1 = Instant::now();
        let header = sample.user_header_mut();
        *header = FrameHeader {
            frame: info.index,
            timestamp_ns: if live {
                base_ns + (info.timestamp_ms * 1e6) as u64
            } else {
                (info.timestamp_ms * 1e6) as u64
            },
            sent_ns: wall_ns(),
            stream,
            declared_frames: declared,
            width: w as u32,
            height: h as u32,
            flags,
            seq,
            frame_rate_mhz: FrameHeader::rate_mhz(fps),
            _reserved: 0,
        };
        drop(shm);
        // SAFETY: every byte was written by the decoder or the resize above.
        let sample = unsafe { sample.assume_init() };
        let receivers = sample.send().ice("send a frame")?;
        if receivers == 0 {
            no_consumer.inc();
        }
        m.handed_on(Stage::Source as usize);
        seq = seq.wrapping_add(1);
        sent += 1;
        last_sent = Some(info.index);
        m.frames_in.inc();
        // decode (into shared memory) and hand-off; not the real-time wait
        let dt = (decoded + t1.elapsed()).as_secs_f64();
        stage_time.observe(dt);
        m.latency_log[Stage::Source as usize].record(dt);
    }
    drop(progress);
    drop(exported);
    // the end marker
    let mut sample = publisher.loan_slice_uninit(0).ice("loan the end marker")?;
    *sample.user_header_mut() =
        FrameHeader { stream, flags: flags | FLAG_END, seq, sent_ns: wall_ns(), ..Default::default() };
    // SAFETY: an empty slice has nothing to initialise.
    unsafe { sample.assume_init() }.send().ice("send the end marker")?;
    ctx.progress.finish_and_clear();
    tracing::info!(frames = sent, "source finished");
    linger(ctx, &node, || frames.dynamic_config().number_of_subscribers());
    Ok(())
}
