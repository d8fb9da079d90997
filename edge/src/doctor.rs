//! `vibe-edge doctor`: proves on this host that each native part of the edge works, with numbers
//! a person can compare — before the box is left on a pole for months.

use std::time::{Duration, Instant};

use anyhow::{ensure, Context, Result};
use iceoryx2::prelude::*;
use opencv::core::{self, Mat, Scalar, Size};
use opencv::prelude::*;
use opencv::videoio;
pub use vibe_shared::doctor::Check;
use vibe_shared::onnx::{Dim, ElemType, GraphBuilder, Model};
use vibe_shared::{BBox, RoadUserClass};

use crate::runtime;
use crate::wire::{DetectionBatch, DetectionMsg};

/// Runs every check; never panics, each failure becomes a failed line.
pub fn run_checks() -> Vec<Check> {
    vec![
        Check::run("onnxruntime", || Ok(onnx_runtime()?)),
        Check::run("opencv", || Ok(opencv_video()?)),
        Check::run("iceoryx2", || Ok(iceoryx2_round_trip()?)),
    ]
}

/// The model the check runs: `y = relu(W x + b)`, W 3×4, b 3, written by vibe's ONNX writer.
/// For x = (1, 2, 3, 4): W x = (6, 5, −3), + b = (6.1, 4.8, −2.7), relu → (6.1, 4.8, 0).
pub fn reference_model() -> Result<Model> {
    let mut g = GraphBuilder::new("vibe_doctor");
    let x = g.input("x", ElemType::F32, &[Dim::Fixed(1), Dim::Fixed(4)]);
    let w = g.initializer_f32("W", &[3, 4], &[1.0, 0.0, -1.0, 2.0, 0.5, 0.5, 0.5, 0.5, -1.0, -1.0, 0.0, 0.0]);
    let b = g.initializer_f32("b", &[3], &[0.1, -0.2, 0.3]);
    let h = g.gemm(&x, &w, Some(&b), true);
    let y = g.relu(&h);
    g.rename(&y, "y");
    g.output("y", ElemType::F32, &[Dim::Fixed(1), Dim::Fixed(3)]);
    Ok(g.build(17, "vibe-edge doctor", &[])?)
}

fn onnx_runtime() -> Result<String> {
    let path = runtime::library_path()?;
    let mut session = runtime::session_from_bytes(&reference_model()?.to_bytes(), 1)?;
    let start = Instant::now();
    let (_, y) = runtime::run_single_f32(&mut session, &[1, 4], &[1.0, 2.0, 3.0, 4.0])?;
    let took = start.elapsed();
    let want = [6.1f32, 4.8, 0.0];
    ensure!(
        y.len() == 3 && y.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-5),
        "reference model gave {y:?}, want {want:?}"
    );
    let cpu = runtime::CpuInt8::detect();
    Ok(format!(
        "{} ran a writer-made model, output {y:?} as computed by hand ({:.2} ms); int8 kernels: {} ({})",
        path.display(),
        took.as_secs_f64() * 1e3,
        cpu.describe(),
        if cpu.vnni { "s8 weights (VNNI)" } else { "u8 weights (no VNNI: s8 would saturate)" }
    ))
}

fn opencv_video() -> Result<String> {
    let path = std::env::temp_dir().join(format!("vibe-doctor-{}.avi", std::process::id()));
    let path_str = path.to_str().context("temporary path is not UTF-8")?;
    let result = (|| -> Result<String> {
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G')?;
        let mut writer = videoio::VideoWriter::new(path_str, fourcc, 15.0, Size::new(64, 48), true)?;
        ensure!(writer.is_opened()?, "cannot write an MJPEG video to {path_str}");
        for i in 0..5 {
            let v = 40.0 * i as f64;
            writer.write(&Mat::new_rows_cols_with_default(48, 64, core::CV_8UC3, Scalar::new(v, v, v, 0.0))?)?;
        }
        writer.release()?;
        let mut cap = videoio::VideoCapture::from_file(path_str, videoio::CAP_FFMPEG)?;
        ensure!(cap.is_opened()?, "the FFmpeg backend cannot open {path_str}");
        let mut frame = Mat::default();
        let mut n = 0;
        while cap.read(&mut frame)? && !frame.empty() {
            let mean = core::mean(&frame, &core::no_array())?[0];
            ensure!((mean - 40.0 * n as f64).abs() < 4.0, "frame {n} read back with mean {mean:.1}");
            n += 1;
        }
        ensure!(n == 5, "wrote 5 frames, read {n}");
        Ok(format!("OpenCV {}: wrote and re-read 5 frames through FFmpeg", core::get_version_string()?))
    })();
    let _ = std::fs::remove_file(&path);
    result
}

fn iceoryx2_round_trip() -> Result<String> {
    let node = NodeBuilder::new().create::<ipc::Service>().context("iceoryx2 node")?;
    let name = format!("vibe/doctor/{}", std::process::id());
    let service = node
        .service_builder(&name.as_str().try_into().context("service name")?)
        .publish_subscribe::<DetectionBatch>()
        .open_or_create()
        .context("iceoryx2 service (needs /dev/shm)")?;
    let publisher = service.publisher_builder().create()?;
    let subscriber = service.subscriber_builder().create()?;
    let rounds = 1000;
    let mut latencies = Vec::with_capacity(rounds);
    for i in 0..rounds {
        let start = Instant::now();
        let mut sample = publisher.loan_uninit()?.write_payload(DetectionBatch::default());
        let batch = sample.payload_mut();
        batch.clear(crate::wire::BatchHeader { frame: i as u64, ..Default::default() });
        batch.push(DetectionMsg::new(BBox::new(i as f64, 0.0, 10.0, 20.0), 0.9, Some(RoadUserClass::Car)));
        sample.send()?;
        let deadline = Instant::now() + Duration::from_secs(1);
        loop {
            if let Some(s) = subscriber.receive()? {
                ensure!(
                    s.payload().header.frame == i as u64 && s.payload().as_slice()[0].bbox[0] == i as f32,
                    "message {i} arrived changed"
                );
                break;
            }
            ensure!(Instant::now() < deadline, "message {i} did not arrive within 1 s");
        }
        latencies.push(start.elapsed());
    }
    latencies.sort();
    let p = |q: f64| latencies[((rounds - 1) as f64 * q) as usize].as_secs_f64() * 1e6;
    Ok(format!(
        "{rounds} detection batches ({} bytes) through shared memory, round trip p50 {:.1} µs, p99 {:.1} µs",
        std::mem::size_of::<DetectionBatch>(),
        p(0.5),
        p(0.99)
    ))
}
