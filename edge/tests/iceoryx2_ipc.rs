//! iceoryx2: a fixed-capacity `#[repr(C)]` detection batch passes from one process to another
//! through shared memory. The publisher writes straight into a sample it loaned from the
//! service's shared memory; the subscriber reads that same memory.

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use vibe_edge::wire::{BatchHeader, DetectionBatch, DetectionMsg, MAX_DETECTIONS};
use vibe_shared::{BBox, RoadUserClass};

const CHILD_ENV: &str = "VIBE_IPC_TEST_SERVICE";
const BATCHES: u64 = 8;

/// The value the publisher writes at detection `i` of batch `frame`, so the reader can check it.
fn expected(frame: u64, i: usize) -> DetectionMsg {
    let class = RoadUserClass::ALL[i % RoadUserClass::ALL.len()];
    let mut det = DetectionMsg::new(
        BBox::new(frame as f64 * 10.0 + i as f64, i as f64 * 0.5, 3.0 + i as f64, 7.0),
        0.25 + i as f32 / 1024.0,
        Some(class),
    );
    det.ground = [frame as f32 * 0.5, -(i as f32)];
    det.embedding = i as u32;
    det
}

fn open_service(
    node: &Node<ipc::Service>,
    name: &str,
) -> iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, DetectionBatch, ()> {
    node.service_builder(&name.try_into().expect("valid service name"))
        .publish_subscribe::<DetectionBatch>()
        .subscriber_max_buffer_size(BATCHES as usize)
        .history_size(0)
        .open_or_create()
        .expect("open or create the service")
}

/// The publisher side; runs only when the parent test starts this binary as a child process.
#[test]
fn ipc_child_publisher() {
    let Ok(service_name) = std::env::var(CHILD_ENV) else { return };
    let node = NodeBuilder::new().create::<ipc::Service>().expect("child node");
    let service = open_service(&node, &service_name);
    let publisher = service.publisher_builder().create().expect("publisher");
    for frame in 0..BATCHES {
        let mut sample = publisher.loan_uninit().expect("loan").write_payload(DetectionBatch::default());
        let batch = sample.payload_mut();
        batch.clear(BatchHeader { frame, timestamp_ns: 1_000 + frame, ..Default::default() });
        let n = 3 + frame as usize * 31 % MAX_DETECTIONS;
        for i in 0..n {
            batch.push(expected(frame, i));
        }
        sample.send().expect("send");
    }
    // Keep the publisher (and its shared memory) alive until the parent has read everything.
    let mut sink = Vec::new();
    let _ = std::io::stdin().read_to_end(&mut sink);
}

#[test]
fn detection_batches_cross_processes_zero_copy() {
    if std::env::var(CHILD_ENV).is_ok() {
        return;
    }
    let service_name = format!("vibe/test/detections-{}", std::process::id());
    let node = NodeBuilder::new().create::<ipc::Service>().expect("node");
    let service = open_service(&node, &service_name);
    let subscriber = service.subscriber_builder().buffer_size(BATCHES as usize).create().expect("subscriber");

    let mut child = Command::new(std::env::current_exe().expect("test binary"))
        .args(["ipc_child_publisher", "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, &service_name)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn the publisher process");

    let mut received = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while received.len() < BATCHES as usize && Instant::now() < deadline {
        match subscriber.receive().expect("receive") {
            Some(sample) => {
                // The sample is a view of the publisher's shared memory; check it in place.
                let batch: &DetectionBatch = sample.payload();
                let n = 3 + batch.header.frame as usize * 31 % MAX_DETECTIONS;
                assert_eq!(batch.len as usize, n, "batch {} length", batch.header.frame);
                assert_eq!(batch.overflow, 0);
                assert_eq!(batch.header.timestamp_ns, 1_000 + batch.header.frame);
                for (i, det) in batch.as_slice().iter().enumerate() {
                    assert_eq!(*det, expected(batch.header.frame, i), "batch {} item {i}", batch.header.frame);
                }
                received.push(batch.header.frame);
            }
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    drop(child.stdin.take());
    let status = child.wait().expect("child exit");
    assert!(status.success(), "publisher process failed: {status}");
    assert_eq!(received, (0..BATCHES).collect::<Vec<_>>(), "every batch arrives once, in order");
}
