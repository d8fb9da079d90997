//! Model outputs → boxes in frame pixels (YOLOX, FastestDet), and class-aware NMS. Plain Rust
//! over slices, so every formula is tested on hand-made tensors.

use vibe_shared::{BBox, RoadUserClass};

use super::preprocess::Mapping;

/// Strides of YOLOX's three output grids, in the order of the output rows.
pub const YOLOX_STRIDES: [usize; 3] = [8, 16, 32];
/// Number of COCO classes both models score.
pub const COCO_CLASSES: usize = 80;
/// Values per YOLOX row: dx, dy, log w, log h, objectness, 80 class scores.
pub const YOLOX_ROW: usize = 5 + COCO_CLASSES;
/// Side of FastestDet's single output grid (352 / 16).
pub const FASTESTDET_GRID: usize = 22;

/// One detected box in frame pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Box in frame pixels, clipped to the frame.
    pub bbox: BBox,
    /// Detector score in [0, 1].
    pub score: f32,
    /// Our road-user class.
    pub class: RoadUserClass,
    /// The model's COCO class index.
    pub coco: usize,
}

/// Minimum score per road-user class, indexed by [`RoadUserClass::code`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreThresholds(pub [f32; 5]);

impl Default for ScoreThresholds {
    /// 0.3 for every class: the setting of the PETS09-S2L1 reference measurement
    /// (../shared/models/README.md); raise one class to trade its recall for precision.
    fn default() -> Self {
        Self([0.3; 5])
    }
}

impl ScoreThresholds {
    /// The same threshold for every class.
    pub fn uniform(t: f32) -> Self {
        Self([t; 5])
    }

    /// The threshold of one class.
    pub fn of(&self, class: RoadUserClass) -> f32 {
        self.0[usize::from(class.code())]
    }

    /// The smallest threshold (a box below it cannot be kept for any class).
    pub fn min(&self) -> f32 {
        self.0.iter().copied().fold(f32::INFINITY, f32::min)
    }
}

/// Whether a score reaches a threshold (a NaN score from a broken model never does).
fn passes(score: f32, threshold: f32) -> bool {
    score >= threshold
}

/// Index and value of the largest score.
fn argmax(scores: &[f32]) -> (usize, f32) {
    scores.iter().enumerate().fold((0, f32::NEG_INFINITY), |best, (i, &s)| if s > best.1 { (i, s) } else { best })
}

/// Keeps a box if its best class is a road user over its threshold; clips it to the frame.
fn push(
    out: &mut Vec<Candidate>,
    coco: usize,
    score: f32,
    corners: [f64; 4],
    map: &Mapping,
    thresholds: &ScoreThresholds,
) {
    let Some(class) = RoadUserClass::from_coco(coco) else { return };
    if !passes(score, thresholds.of(class)) {
        return;
    }
    let x1 = (corners[0] / map.sx).clamp(0.0, map.width);
    let y1 = (corners[1] / map.sy).clamp(0.0, map.height);
    let x2 = (corners[2] / map.sx).clamp(0.0, map.width);
    let y2 = (corners[3] / map.sy).clamp(0.0, map.height);
    if x2 > x1 && y2 > y1 {
        out.push(Candidate { bbox: BBox::from_corners(x1, y1, x2, y2), score, class, coco });
    }
}

fn check_shape(shape: &[i64], want: &[i64], len: usize, model: &str) -> anyhow::Result<()> {
    let elements: i64 = want.iter().product();
    if shape != want || len as i64 != elements {
        anyhow::bail!("{model} output has shape {shape:?}, expected {want:?} (is this the right model kind?)");
    }
    Ok(())
}

/// Decodes YOLOX's `[1, N, 85]` output for a `side`-pixel input into `out` (cleared first).
///
/// Rows run over the grids of strides 8, 16, 32, row-major; cx = (dx + gx)·s,
/// cy = (dy + gy)·s, w = exp(lw)·s, h = exp(lh)·s, score = objectness · best class score.
pub fn decode_yolox(
    output: &[f32],
    shape: &[i64],
    side: usize,
    map: &Mapping,
    thresholds: &ScoreThresholds,
    out: &mut Vec<Candidate>,
) -> anyhow::Result<()> {
    out.clear();
    let rows: usize = YOLOX_STRIDES.iter().map(|s| (side / s) * (side / s)).sum();
    check_shape(shape, &[1, rows as i64, YOLOX_ROW as i64], output.len(), "YOLOX")?;
    let floor = thresholds.min();
    let mut row = 0;
    for stride in YOLOX_STRIDES {
        let n = side / stride;
        let s = stride as f32;
        for gy in 0..n {
            for gx in 0..n {
                let v = &output[row * YOLOX_ROW..(row + 1) * YOLOX_ROW];
                row += 1;
                let obj = v[4];
                if !passes(obj, floor) {
                    continue; // score = obj · cls ≤ obj
                }
                let (coco, cls) = argmax(&v[5..]);
                let score = obj * cls;
                if !passes(score, floor) {
                    continue;
                }
                let cx = (v[0] + gx as f32) * s;
                let cy = (v[1] + gy as f32) * s;
                let w = v[2].exp() * s;
                let h = v[3].exp() * s;
                let c = [cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h].map(f64::from);
                push(out, coco, score, c, map, thresholds);
            }
        }
    }
    Ok(())
}

/// Decodes FastestDet's `[1, 85, 22, 22]` output for a stretched input into `out` (cleared
/// first).
///
/// Channel 0 objectness, 1–2 dx, dy (tanh), 3–4 w, h as fractions of the image (sigmoid),
/// 5–84 class scores; score = obj^0.6 · cls^0.4; cx = (gx + tanh(dx)) / 22 of the width.
pub fn decode_fastestdet(
    output: &[f32],
    shape: &[i64],
    side: usize,
    map: &Mapping,
    thresholds: &ScoreThresholds,
    out: &mut Vec<Candidate>,
) -> anyhow::Result<()> {
    out.clear();
    let g = FASTESTDET_GRID;
    check_shape(shape, &[1, YOLOX_ROW as i64, g as i64, g as i64], output.len(), "FastestDet")?;
    let floor = thresholds.min();
    let plane = g * g;
    let sigmoid = |x: f32| 1.0 / (1.0 + (-x).exp());
    let mut scores = [0f32; COCO_CLASSES];
    let side = side as f64;
    for gy in 0..g {
        for gx in 0..g {
            let at = |c: usize| output[c * plane + gy * g + gx];
            let obj = at(0);
            // score ≤ obj^0.6 (cls ≤ 1): skip cells that cannot pass.
            if !passes(obj.max(0.0).powf(0.6), floor) {
                continue;
            }
            for (c, s) in scores.iter_mut().enumerate() {
                *s = at(5 + c);
            }
            let (coco, cls) = argmax(&scores);
            let score = obj.max(0.0).powf(0.6) * cls.max(0.0).powf(0.4);
            if !passes(score, floor) {
                continue;
            }
            let cx = (gx as f64 + f64::from(at(1).tanh())) / g as f64 * side;
            let cy = (gy as f64 + f64::from(at(2).tanh())) / g as f64 * side;
            let w = f64::from(sigmoid(at(3))) * side;
            let h = f64::from(sigmoid(at(4))) * side;
            push(out, coco, score, [cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h], map, thresholds);
        }
    }
    Ok(())
}

/// Class-aware non-maximum suppression in place: within each road-user class, a box is dropped
/// when it overlaps a higher-scoring kept box by IoU > `iou`. Survivors are sorted by score.
pub fn nms(boxes: &mut Vec<Candidate>, iou: f64) {
    boxes.sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept = 0;
    for i in 0..boxes.len() {
        let c = boxes[i];
        if boxes[..kept].iter().all(|k| k.class != c.class || k.bbox.iou(&c.bbox) <= iou) {
            boxes[kept] = c;
            kept += 1;
        }
    }
    boxes.truncate(kept);
}

/// Class-agnostic non-maximum suppression in place: a box is dropped when it overlaps any
/// higher-scoring kept box by IoU > `iou`, whatever the classes. Survivors are sorted by score.
pub fn nms_agnostic(boxes: &mut Vec<Candidate>, iou: f64) {
    boxes.sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept = 0;
    for i in 0..boxes.len() {
        let c = boxes[i];
        if boxes[..kept].iter().all(|k| k.bbox.iou(&c.bbox) <= iou) {
            boxes[kept] = c;
            kept += 1;
        }
    }
    boxes.truncate(kept);
}

/// Cross-class suppression among vehicles, after [`nms`]: a car, bus or truck box is dropped when
/// a higher-scoring box of another vehicle class overlaps it by IoU > `iou`. COCO detectors
/// often call one vehicle both "car" and "truck"; class-aware NMS keeps both, a tracker wants one.
/// Pedestrians and two-wheelers are never merged. Keeps the score order of its input.
pub fn merge_vehicle_classes(boxes: &mut Vec<Candidate>, iou: f64) {
    let mut kept = 0;
    for i in 0..boxes.len() {
        let c = boxes[i];
        let covered = c.class.is_vehicle()
            && boxes[..kept].iter().any(|k| k.class.is_vehicle() && k.class != c.class && k.bbox.iou(&c.bbox) > iou);
        if !covered {
            boxes[kept] = c;
            kept += 1;
        }
    }
    boxes.truncate(kept);
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDENTITY: Mapping = Mapping { sx: 1.0, sy: 1.0, width: 416.0, height: 416.0 };

    fn close(a: &BBox, b: &BBox) -> bool {
        (a.x - b.x).abs() < 1e-3 && (a.y - b.y).abs() < 1e-3 && (a.w - b.w).abs() < 1e-3 && (a.h - b.h).abs() < 1e-3
    }

    fn yolox_blank() -> Vec<f32> {
        vec![0.0; 3549 * YOLOX_ROW]
    }

    fn set_yolox(t: &mut [f32], row: usize, dxywh: [f32; 4], obj: f32, coco: usize, cls: f32) {
        let v = &mut t[row * YOLOX_ROW..(row + 1) * YOLOX_ROW];
        v[..4].copy_from_slice(&dxywh);
        v[4] = obj;
        v[5 + coco] = cls;
    }

    #[test]
    fn yolox_decodes_known_boxes_on_each_stride() {
        let mut t = yolox_blank();
        // Stride 8, cell (gx 3, gy 2) = row 2·52 + 3: centre (3.5·8, 2.5·8) = (28, 20), size 8·e^1.
        set_yolox(&mut t, 2 * 52 + 3, [0.5, 0.5, 1.0, 1.0], 0.9, 0, 0.8);
        // Stride 32, cell (gx 1, gy 4): row 52² + 26² + 4·13 + 1, centre (32 + 16, 128), 64×32 car.
        set_yolox(&mut t, 2704 + 676 + 4 * 13 + 1, [0.5, 0.0, 2f32.ln(), 0.0], 0.5, 2, 0.9);
        // An airplane (COCO 4) is not a road user; a weak person is under the threshold.
        set_yolox(&mut t, 10, [0.0, 0.0, 0.0, 0.0], 0.99, 4, 0.99);
        set_yolox(&mut t, 11, [0.0, 0.0, 0.0, 0.0], 0.5, 0, 0.5);
        // Letterbox scale 0.5: frame coordinates are twice the tensor's.
        let map = Mapping { sx: 0.5, sy: 0.5, width: 832.0, height: 832.0 };
        let mut out = Vec::new();
        decode_yolox(&t, &[1, 3549, 85], 416, &map, &ScoreThresholds::default(), &mut out).unwrap();
        assert_eq!(out.len(), 2, "{out:?}");
        let w = 8.0 * 1f64.exp();
        assert!(close(&out[0].bbox, &BBox::new(2.0 * (28.0 - w / 2.0), 2.0 * (20.0 - w / 2.0), 2.0 * w, 2.0 * w)));
        assert_eq!(out[0].class, RoadUserClass::Pedestrian);
        assert!((out[0].score - 0.72).abs() < 1e-6);
        assert!(close(&out[1].bbox, &BBox::new(2.0 * 16.0, 2.0 * 112.0, 128.0, 64.0)), "{:?}", out[1].bbox);
        assert_eq!((out[1].class, out[1].coco), (RoadUserClass::Car, 2));
    }

    #[test]
    fn yolox_clips_to_the_frame_and_rejects_wrong_shapes() {
        let mut t = yolox_blank();
        set_yolox(&mut t, 0, [0.0, 0.0, 3.0, 3.0], 1.0, 7, 1.0); // 160 px box at (0, 0)
        let map = Mapping { sx: 1.0, sy: 1.0, width: 416.0, height: 234.0 };
        let mut out = Vec::new();
        decode_yolox(&t, &[1, 3549, 85], 416, &map, &ScoreThresholds::default(), &mut out).unwrap();
        assert_eq!(out.len(), 1);
        assert_eq!((out[0].bbox.x, out[0].bbox.y), (0.0, 0.0));
        assert_eq!(out[0].class, RoadUserClass::Truck);
        let err = decode_yolox(&t, &[1, 85, 22, 22], 416, &map, &ScoreThresholds::default(), &mut out).unwrap_err();
        assert!(err.to_string().contains("expected [1, 3549, 85]"), "{err}");
    }

    #[test]
    fn per_class_thresholds_apply_by_road_user_class() {
        let mut t = yolox_blank();
        set_yolox(&mut t, 0, [0.0; 4], 0.6, 0, 1.0); // pedestrian 0.6
        set_yolox(&mut t, 1, [0.0; 4], 0.6, 2, 1.0); // car 0.6
        let mut th = ScoreThresholds::uniform(0.3);
        th.0[usize::from(RoadUserClass::Car.code())] = 0.7;
        let mut out = Vec::new();
        decode_yolox(&t, &[1, 3549, 85], 416, &IDENTITY, &th, &mut out).unwrap();
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].class, RoadUserClass::Pedestrian);
    }

    #[test]
    fn fastestdet_decodes_a_known_box() {
        let g = FASTESTDET_GRID;
        let plane = g * g;
        let mut t = vec![0.0f32; 85 * plane];
        let logit = |p: f32| (p / (1.0 - p)).ln();
        let (gx, gy) = (5, 10);
        let at = gy * g + gx;
        t[at] = 0.8; // objectness
        t[plane + at] = 0.5f32.atanh(); // dx → 0.5
        t[2 * plane + at] = (-0.25f32).atanh(); // dy → −0.25
        t[3 * plane + at] = logit(0.25); // w = ¼ of the width
        t[4 * plane + at] = logit(0.5); // h = ½ of the height
        t[(5 + 1) * plane + at] = 0.9; // bicycle
                                       // Frame 704×352 stretched to 352: the box is in frame pixels of each axis.
        let map = Mapping { sx: 0.5, sy: 1.0, width: 704.0, height: 352.0 };
        let mut out = Vec::new();
        decode_fastestdet(&t, &[1, 85, 22, 22], 352, &map, &ScoreThresholds::default(), &mut out).unwrap();
        assert_eq!(out.len(), 1, "{out:?}");
        let (cx, cy) = ((5.5 / 22.0) * 704.0, (9.75 / 22.0) * 352.0);
        let (w, h) = (0.25 * 704.0, 0.5 * 352.0);
        assert!(close(&out[0].bbox, &BBox::new(cx - w / 2.0, cy - h / 2.0, w, h)), "{:?}", out[0].bbox);
        assert_eq!(out[0].class, RoadUserClass::Bicycle);
        assert!((out[0].score - 0.8f32.powf(0.6) * 0.9f32.powf(0.4)).abs() < 1e-6);
        assert!(decode_fastestdet(&t, &[1, 3549, 85], 352, &map, &ScoreThresholds::default(), &mut out).is_err());
    }

    fn cand(x: f64, score: f32, class: RoadUserClass) -> Candidate {
        Candidate { bbox: BBox::new(x, 0.0, 10.0, 10.0), score, class, coco: 0 }
    }

    #[test]
    fn nms_suppresses_overlaps_within_a_class_only() {
        use RoadUserClass::*;
        let mut boxes = vec![
            cand(1.0, 0.8, Car), // IoU with the 0.9 car = 9/11 = 0.82: dropped
            cand(0.0, 0.9, Car),
            cand(0.5, 0.7, Pedestrian), // other class: kept
            cand(7.0, 0.6, Car),        // IoU 3/17 = 0.18 with the 0.9 car: kept
            cand(5.0, 0.5, Car),        // IoU 5/15 = 0.33 with the best, 0.67 with x = 7: dropped
        ];
        nms(&mut boxes, 0.45);
        let got: Vec<(f64, f32)> = boxes.iter().map(|b| (b.bbox.x, b.score)).collect();
        assert_eq!(got, vec![(0.0, 0.9), (0.5, 0.7), (7.0, 0.6)]);
    }

    #[test]
    fn agnostic_nms_suppresses_across_classes() {
        use RoadUserClass::*;
        let mut boxes = vec![cand(1.0, 0.8, Pedestrian), cand(0.0, 0.9, Car), cand(7.0, 0.6, Truck)];
        nms_agnostic(&mut boxes, 0.45);
        let got: Vec<(f64, RoadUserClass)> = boxes.iter().map(|b| (b.bbox.x, b.class)).collect();
        assert_eq!(got, vec![(0.0, Car), (7.0, Truck)]);
    }

    #[test]
    fn vehicle_merge_keeps_the_best_class_of_one_vehicle() {
        use RoadUserClass::*;
        let mut boxes =
            vec![cand(0.0, 0.9, Truck), cand(0.5, 0.6, Car), cand(0.5, 0.5, Pedestrian), cand(8.0, 0.4, Car)];
        merge_vehicle_classes(&mut boxes, 0.7);
        let got: Vec<(f64, RoadUserClass)> = boxes.iter().map(|b| (b.bbox.x, b.class)).collect();
        assert_eq!(got, vec![(0.0, Truck), (0.5, Pedestrian), (8.0, Car)]);
    }

    #[test]
    fn nms_keeps_boxes_at_the_threshold_and_handles_empty_input() {
        let mut empty: Vec<Candidate> = Vec::new();
        nms(&mut empty, 0.45);
        assert!(empty.is_empty());
        // Two 10×10 boxes offset so IoU is exactly 1/3: kept at 0.45, dropped at 0.3.
        let mut boxes = vec![cand(0.0, 0.9, RoadUserClass::Car), cand(5.0, 0.8, RoadUserClass::Car)];
        nms(&mut boxes, 0.45);
        assert_eq!(boxes.len(), 2);
        nms(&mut boxes, 0.3);
        assert_eq!(boxes.len(), 1);
    }
}
