//! `vibe-edge bench ipc`: the cost of handing one frame to the next stage, iceoryx2 zero-copy
//! against copying it through a Unix socket, measured in one run on the same frame size.
//!
//! - zero-copy: loan a frame sample from the publisher's shared memory, write its header, send;
//!   receive it on a subscriber of the same service and read the header (a second row also
//!   writes and reads one byte per 4 KiB page, so every page is really touched on both sides;
//!   the decoder writes the pixels in place in the pipeline, so this is not part of a hand-off). The
//!   publisher and subscriber are separate iceoryx2 ports on shared memory (one thread: the
//!   path through shared memory is the same as between processes).
//! - socket: a writer thread writes the whole frame from its buffer into a Unix stream socket;
//!   the reader reads it into its own buffer (`read_exact`), one go-byte per frame back.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::time::Instant;

use iceoryx2::prelude::*;

use crate::wire::FrameHeader;

/// Arguments of `vibe-edge bench ipc`.
#[derive(clap::Args, Debug, Clone)]
pub struct IpcArgs {
    /// Frames per method (after 10 warm-up frames).
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Frame width in pixels.
    #[arg(long, default_value_t = 1280)]
    pub width: usize,
    /// Frame height in pixels.
    #[arg(long, default_value_t = 720)]
    pub height: usize,
}

/// (mean, p50, p99) in microseconds.
fn stats(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (v.iter().sum::<f64>() / v.len() as f64, q(0.5), q(0.99))
}

/// Per-frame hand-off times of iceoryx2 zero-copy, in microseconds.
/// With `touch`, one byte per 4 KiB page is written before the send and read after the
/// receive (so the pages are really shared and mapped on both sides).
pub fn zero_copy_times(frames: usize, bytes: usize, touch: bool) -> anyhow::Result<Vec<f64>> {
    let e = |what: &'static str| move |err: String| anyhow::anyhow!("iceoryx2 {what}: {err}");
    let node = NodeBuilder::new().create::<ipc::Service>().map_err(|x| e("node")(format!("{x:?}")))?;
    let name = format!("vibe/bench/frames-{}-{}", std::process::id(), u8::from(touch));
    let service = node
        .service_builder(&ServiceName::new(&name).map_err(|x| e("name")(format!("{x:?}")))?)
        .publish_subscribe::<[u8]>()
        .user_header::<FrameHeader>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(2)
        .max_publishers(1)
        .max_subscribers(1)
        .history_size(0)
        .create()
        .map_err(|x| e("service")(format!("{x:?}")))?;
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(bytes)
        .allocation_strategy(AllocationStrategy::Static)
        .create()
        .map_err(|x| e("publisher")(format!("{x:?}")))?;
    let subscriber = service.subscriber_builder().create().map_err(|x| e("subscriber")(format!("{x:?}")))?;
    let mut times = Vec::with_capacity(frames);
    let mut check = 0u64;
    for i in 0..frames + 10 {
        let t0 = Instant::now();
        let mut sample = publisher.loan_slice_uninit(bytes).map_err(|x| e("loan")(format!("{x:?}")))?;
        *sample.user_header_mut() = FrameHeader { frame: i as u64, width: 1, height: 1, ..Default::default() };
        if touch {
            for px in sample.payload_mut().iter_mut().step_by(4096) {
                px.write(i as u8);
            }
        }
        // SAFETY: the bench reads only the bytes written above.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|x| e("send")(format!("{x:?}")))?;
        let got = subscriber.receive().map_err(|x| e("receive")(format!("{x:?}")))?;
        let got = got.ok_or_else(|| anyhow::anyhow!("iceoryx2: the frame did not arrive"))?;
        check += got.user_header().frame;
        if touch {
            check += got.payload().iter().step_by(4096).map(|&b| u64::from(b)).sum::<u64>();
        }
        drop(got);
        if i >= 10 {
            times.push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    std::hint::black_box(check);
    Ok(times)
}

/// Per-frame hand-off times through a Unix stream socket, in microseconds.
pub fn socket_times(frames: usize, bytes: usize) -> anyhow::Result<Vec<f64>> {
    let (mut reader, mut writer) = UnixStream::pair()?;
    let total = frames + 10;
    let writer_thread = std::thread::spawn(move || -> std::io::Result<()> {
        let frame = vec![7u8; bytes];
        let mut go = [0u8; 1];
        for _ in 0..total {
            writer.read_exact(&mut go)?;
            writer.write_all(&frame)?;
        }
        Ok(())
    });
    let mut buf = vec![0u8; bytes];
    let mut times = Vec::with_capacity(frames);
    for i in 0..total {
        let t0 = Instant::now();
        reader.write_all(&[1])?;
        reader.read_exact(&mut buf)?;
        if i >= 10 {
            times.push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    std::hint::black_box(&buf);
    writer_thread.join().map_err(|_| anyhow::anyhow!("socket writer panicked"))??;
    Ok(times)
}

/// `vibe-edge bench ipc`: prints a Markdown table.
pub fn ipc(args: &IpcArgs) -> anyhow::Result<()> {
    let bytes = args.width * args.height * 3;
    if bytes == 0 || args.frames == 0 {
        anyhow::bail!("--width, --height and --frames must be positive");
    }
    let zc = stats(zero_copy_times(args.frames, bytes, false)?);
    let zt = stats(zero_copy_times(args.frames, bytes, true)?);
    let us = stats(socket_times(args.frames, bytes)?);
    vibe_shared::outln!(
        "frame {}×{}×3 = {:.2} MB, {} frames each",
        args.width,
        args.height,
        bytes as f64 / 1e6,
        args.frames
    )?;
    vibe_shared::outln!()?;
    vibe_shared::outln!("| hand-off | mean µs | p50 µs | p99 µs |")?;
    vibe_shared::outln!("|---|---:|---:|---:|")?;
    vibe_shared::outln!(
        "| iceoryx2 zero-copy: loan, header, send, receive | {:.1} | {:.1} | {:.1} |",
        zc.0,
        zc.1,
        zc.2
    )?;
    vibe_shared::outln!(
        "| iceoryx2 zero-copy + 1 byte per 4 KiB page written and read | {:.1} | {:.1} | {:.1} |",
        zt.0,
        zt.1,
        zt.2
    )?;
    vibe_shared::outln!("| Unix socket copy (write_all, read_exact) | {:.1} | {:.1} | {:.1} |", us.0, us.1, us.2)?;
    vibe_shared::outln!()?;
    vibe_shared::outln!(
        "zero-copy hand-off is {:.0}× faster than the socket (p50), {:.0}× (mean); with the page touches {:.0}× (p50), {:.0}× (mean)",
        us.1 / zc.1.max(1e-9),
        us.0 / zc.0.max(1e-9),
        us.1 / zt.1.max(1e-9),
        us.0 / zt.0.max(1e-9)
    )?;
    Ok(())
}
