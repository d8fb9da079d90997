//! Appearance features kept per track, shared by the ViBe tracker and Deep SORT: each track owns
//! a ring of its last `budget` features (stored at unit length) in one flat buffer, and the
//! appearance cost of a detection is the smallest cosine distance to them (Deep SORT's
//! `nn_matching._nn_cosine_distance`). Slots are reused as tracks die, so after warm-up nothing
//! is allocated per frame; the buffer grows by one slot only when more tracks are alive than
//! ever before.

/// A track's place in the [`Gallery`]: its slot and how much of its ring is filled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Ring {
    slot: usize,
    count: usize,
    next: usize,
}

/// Every track's stored features, plus the lengths of the current frame's detection features.
#[derive(Debug, Clone)]
pub(crate) struct Gallery {
    dim: usize,
    budget: usize,
    /// `budget × dim` floats per slot, unit length.
    data: Vec<f32>,
    free: Vec<usize>,
    /// The length of each of this frame's detection features ([`Gallery::set_frame`]).
    det_norm: Vec<f32>,
}

impl Gallery {
    /// A gallery of features of length `dim`, `budget` per track, sized for `slots` tracks.
    pub(crate) fn new(dim: usize, budget: usize, slots: usize) -> Self {
        Self {
            dim,
            budget,
            data: vec![0.0; slots * budget * dim],
            free: (0..slots).rev().collect(),
            det_norm: Vec::with_capacity(slots),
        }
    }

    /// An empty ring for a new track; `alive` tracks exist now (a fresh slot is added past them
    /// when every slot is taken).
    pub(crate) fn open(&mut self, alive: usize) -> Ring {
        let slot = self.free.pop().unwrap_or_else(|| {
            let s = alive.max(self.data.len() / (self.budget * self.dim).max(1));
            self.data.resize((s + 1) * self.budget * self.dim, 0.0);
            s
        });
        Ring { slot, count: 0, next: 0 }
    }

    /// The track of `ring` has ended: its slot is free again.
    pub(crate) fn close(&mut self, ring: &Ring) {
        self.free.push(ring.slot);
    }

    /// Take the lengths of this frame's detection features (`dim` numbers per detection).
    pub(crate) fn set_frame(&mut self, features: &[f32]) {
        self.det_norm.clear();
        if self.dim > 0 {
            self.det_norm.extend(features.chunks_exact(self.dim).map(|f| f.iter().map(|x| x * x).sum::<f32>().sqrt()));
        }
    }

    /// The smallest cosine distance between detection `d`'s feature in `features` (this frame's,
    /// as given to [`Gallery::set_frame`]) and the features in `ring`; `None` when there is
    /// nothing to compare: the ring is empty, or the feature is missing, zero (the embedder's
    /// "no feature") or not finite.
    pub(crate) fn distance(&self, ring: &Ring, features: &[f32], d: usize) -> Option<f32> {
        let dim = self.dim;
        let norm = self.det_norm.get(d).copied().unwrap_or(0.0);
        let feature = features.get(d * dim..(d + 1) * dim)?;
        if !(norm > 0.0 && norm.is_finite()) || dim == 0 || ring.count == 0 {
            return None;
        }
        let start = ring.slot * self.budget * dim;
        (0..ring.count)
            .filter_map(|k| self.data.get(start + k * dim..start + (k + 1) * dim))
            .map(|g| 1.0 - g.iter().zip(feature).map(|(a, b)| a * b).sum::<f32>() / norm)
            .reduce(f32::min)
    }

    /// Store detection `index`'s feature (normalised) in `ring`, over its oldest when full
    /// (Deep SORT's `partial_fit` keeps the last `budget`). A zero or non-finite feature, or
    /// none for `index`, is not stored.
    pub(crate) fn store(&mut self, ring: &mut Ring, features: &[f32], index: usize) {
        let dim = self.dim;
        if dim == 0 || self.budget == 0 {
            return;
        }
        let Some(f) = features.get(index * dim..(index + 1) * dim) else { return };
        let norm = f.iter().map(|x| x * x).sum::<f32>().sqrt();
        if !(norm > 0.0 && norm.is_finite()) {
            return;
        }
        let start = (ring.slot * self.budget + ring.next) * dim;
        if let Some(slot) = self.data.get_mut(start..start + dim) {
            slot.iter_mut().zip(f).for_each(|(g, x)| *g = x / norm);
            ring.next = (ring.next + 1) % self.budget;
            ring.count = (ring.count + 1).min(self.budget);
        }
    }
}

/// `features` when it holds `dim` numbers for each of `detections` detections, else none (the
/// frame then runs without appearance).
pub(crate) fn frame_features(features: &[f32], dim: usize, detections: usize) -> &[f32] {
    if dim > 0 && detections > 0 && features.len() == detections * dim {
        features
    } else {
        &[]
    }
}

/// Record the pairs of one association step: `pairs` index `rows` (tracks) and `cols`
/// (detections); track `t` gets `tag(d)` and detection `d` is no longer free.
pub(crate) fn mark<A>(
    pairs: &[(usize, usize)],
    rows: &[usize],
    cols: &[usize],
    assigned: &mut [Option<A>],
    det_free: &mut [bool],
    tag: impl Fn(usize) -> A,
) {
    for &(r, k) in pairs {
        let (t, d) = (rows[r], cols[k]);
        assigned[t] = Some(tag(d));
        det_free[d] = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_stored_feature_decides_and_the_ring_keeps_the_last_budget() {
        let mut g = Gallery::new(2, 2, 1);
        let mut r = g.open(0);
        let frame = [1.0, 0.0, 0.0, 3.0, -2.0, 0.0];
        g.set_frame(&frame);
        assert_eq!(g.distance(&r, &frame, 0), None, "an empty ring has nothing to compare");
        g.store(&mut r, &frame, 0); // (1, 0)
        g.store(&mut r, &frame, 1); // (0, 1) after normalising (0, 3)
        assert!(g.distance(&r, &frame, 1).unwrap().abs() < 1e-6);
        assert!((g.distance(&r, &frame, 2).unwrap() - 1.0).abs() < 1e-6, "(-1, 0) is 1 from (0, 1), 2 from (1, 0)");
        g.store(&mut r, &frame, 2); // replaces (1, 0), the oldest
        assert!(g.distance(&r, &frame, 0).unwrap() > 0.99, "(1, 0) was overwritten: nearest is (0, 1)");
        // a zero feature ("no feature") is never stored and compares with nothing
        let zero = [0.0, 0.0];
        g.set_frame(&zero);
        g.store(&mut r, &zero, 0);
        assert_eq!(g.distance(&r, &zero, 0), None);
    }

    #[test]
    fn slots_are_reused_and_grow_past_the_capacity() {
        let mut g = Gallery::new(1, 1, 1);
        let a = g.open(0);
        let b = g.open(1); // past the capacity: a new slot
        assert_ne!(a.slot, b.slot);
        g.close(&a);
        assert_eq!(g.open(1).slot, a.slot);
        let mut c = g.open(2);
        assert!(c.slot != a.slot && c.slot != b.slot);
        g.set_frame(&[2.0]);
        g.store(&mut c, &[2.0], 0);
        assert!(g.distance(&c, &[2.0], 0).unwrap().abs() < 1e-6);
    }
}
