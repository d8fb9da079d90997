//! `vibe-train appearance`: a per-scene Siamese appearance model for the tracker's appearance
//! stage, learnt from the IOU tracker's tracklets (no identity labels needed) and run on the
//! edge through ONNX Runtime.
//!
//! - [`data`]: the crops of one family from one sequence (read from a `vibe-edge crops`
//!   directory through [`vibe_shared::formats::crops`]), and the split by time.
//! - [`pairs`]: positives (two crops of one tracklet), negatives (tracklets seen at the same time,
//!   or far apart in time), balanced seeded batches, the augmentation.
//! - [`net`]: the embedding network (tch); [`export`]: the same network as ONNX.
//! - [`train`]: the contrastive loss, Adam, and verification on held-out or other sequences.
//! - [`verification`]: ROC AUC by the rank statistic, the ROC curve, the threshold at 1 % false matches.
//! - [`baseline`]: a colour histogram, the trivial embedding to beat.
//! - [`synthetic`]: seeded synthetic identities for tests.
//! - [`cli`]: the command.
//!
//! # The network
//!
//! Input `u8 [N, H, W, 3]` BGR (person crops 128 × 64, vehicle crops 64 × 128), cast to float,
//! NCHW, `(x / 255 − 0.5) / 0.25`. Then four stages, each a 3×3 convolution with stride 2 and a
//! 3×3 convolution with stride 1 (padding 1, bias, ReLU after each), with 16, 32, 64 and 128
//! channels; global average pooling; a linear layer to `D = 128`; L2 normalisation. No batch
//! normalisation, so training and export compute the same function with no running statistics.
//! 310 k parameters. `--widths` and `--extra-convs` choose other sizes.
//!
//! Cost per 128 × 64 crop (the vehicle crop has the same number of pixels, so the same cost):
//!
//! | stage | output | stride-2 conv | stride-1 conv |
//! |---|---|---|---|
//! | 1 | 16 × 64 × 32 | 0.88 M | 4.72 M |
//! | 2 | 32 × 32 × 16 | 2.36 M | 4.72 M |
//! | 3 | 64 × 16 × 8 | 2.36 M | 4.72 M |
//! | 4 | 128 × 8 × 4 | 2.36 M | 4.72 M |
//! | fc | 128 | 0.016 M | |
//!
//! 26.85 M multiply-accumulates (53.7 MFLOP counting the multiply and the add apart;
//! [`net::EmbedConfig::macs`] computes it for any size). Through ONNX Runtime 1.31 on one core of
//! the 2-core development container (shared with builds, so an upper bound), 30 person crops took
//! 12.2 ms at best (median 13.0 ms) with the model trained on PETS; `--extra-convs 0` (7.96 M MAC)
//! took 4.3 ms and `--widths 8,16,32,64` (6.7 M MAC) 6.2 ms.
//!
//! # Pairs, loss, evaluation
//!
//! See [`pairs`] for which pairs are positive and negative (and why negatives skip tracklets a
//! short gap apart) and [`train`] for the contrastive loss on the cosine distance and its margin.
//! Each crops set is split by time: its last 20 % of frames are held out (a tracklet crossing the
//! boundary is cut). Held-out verification pairs every two held-out crops and labels them by the
//! `gt_id` column when the set has one (honest identities), else by tracklets; the model is
//! compared with the same network untrained and with the colour histogram.

pub mod baseline;
pub mod cli;
pub mod data;
pub mod export;
pub mod net;
pub mod pairs;
pub mod synthetic;
pub mod train;
pub mod verification;
