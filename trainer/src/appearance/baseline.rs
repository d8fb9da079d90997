//! The trivial baseline the learnt model must beat: a colour histogram per crop.
//!
//! Each crop is split into an upper and a lower half (torso and legs of a person; roof and body
//! of a vehicle), each half gets a joint BGR histogram of 8 × 8 × 8 bins, the fill grey of the
//! parts outside the image is left out, and the square roots of the bin shares (the Hellinger
//! embedding, so that cosine similarity is the Bhattacharyya coefficient) are L2-normalised:
//! 1024 values per crop, compared by cosine distance like the learnt embedding.

use vibe_shared::formats::crops::FILL_BGR;

/// Bins per channel.
pub const BINS: usize = 8;
/// Length of a histogram embedding.
pub const DIM: usize = 2 * BINS * BINS * BINS;

/// The histogram embedding of one `height × width × 3` BGR crop (all zeros for an all-fill crop).
pub fn histogram(crop: &[u8], height: usize, width: usize) -> Vec<f32> {
    let mut h = vec![0f32; DIM];
    let shift = 8 - BINS.trailing_zeros();
    for y in 0..height {
        let half = usize::from(2 * y >= height);
        for x in 0..width {
            let p = &crop[(y * width + x) * 3..(y * width + x) * 3 + 3];
            if p == FILL_BGR {
                continue;
            }
            let bin = ((p[0] >> shift) as usize * BINS + (p[1] >> shift) as usize) * BINS + (p[2] >> shift) as usize;
            h[half * BINS * BINS * BINS + bin] += 1.0;
        }
    }
    let total: f32 = h.iter().sum();
    if total > 0.0 {
        h.iter_mut().for_each(|v| *v = (*v / total).sqrt());
        let norm = h.iter().map(|v| v * v).sum::<f32>().sqrt();
        h.iter_mut().for_each(|v| *v /= norm);
    }
    h
}

/// Histogram embeddings of `n` crops held as HWC bytes, row-major `[n, DIM]`.
pub fn embed_bytes(bytes: &[u8], height: usize, width: usize) -> Vec<f32> {
    bytes.chunks_exact(height * width * 3).flat_map(|c| histogram(c, height, width)).collect()
}
