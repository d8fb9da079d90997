//! `vibe-edge`: what runs on the roadside box. Library first, so every stage is testable without
//! the binary.
//!
//! - [`runtime`]: loading ONNX Runtime (dynamically, from the library `scripts/setup` installs)
//!   with one clear line when it is missing.
//! - [`wire`]: the fixed-capacity `#[repr(C)]` messages the stages exchange over iceoryx2 (the
//!   bottom floor: the exporter and the tracker read them, the pipeline carries them).
//! - [`pipeline`]: the stage loops and the iceoryx2 services that join them.
//! - [`doctor`]: a self-check of the native stack on this host.
//! - [`track`]: the ViBe tracker and its SORT, Deep SORT and IOU-tracker baselines.
//! - [`appearance`]: the appearance model's crops (one cutting function for training data and
//!   runtime) and the per-family ONNX embedder; `vibe-edge crops` and `bench embed`.
//! - [`source`]: frames from a video file with their index and timestamp.
//! - [`detect`]: the ONNX detector (YOLOX, FastestDet), its decoders and NMS.
//! - [`config`]: the runtime's TOML configuration; [`export`]: the crash-safe exporter;
//!   [`telemetry`]: the Prometheus endpoint; [`supervisor`]: stage processes and restarts;
//!   [`service`]: systemd's notify protocol (readiness, watchdog, status); [`logging`]: events
//!   to standard error or the journal; [`ship`]: completed hour files to the trainer (rsync over
//!   ssh, verified, marked).
//! - [`cli`]: the binary's commands, one file each (arguments and what they run).

pub mod appearance;
pub mod cli;
pub mod config;
pub mod detect;
pub mod doctor;
pub mod export;
pub mod logging;
pub mod pipeline;
pub mod runtime;
pub mod service;
pub mod ship;
pub mod source;
pub mod supervisor;
pub mod telemetry;
pub mod track;
pub mod wire;
