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
//! - the command: [`crate::cli::appearance`].
//! The network, its cost, and how pairs are made and scored are `docs/appearance-model.md`,
//! included below.
#![doc = include_str!("../../../docs/appearance-model.md")]

pub mod baseline;
pub mod data;
pub mod export;
pub mod net;
pub mod pairs;
pub mod synthetic;
pub mod train;
pub mod verification;
