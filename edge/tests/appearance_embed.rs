//! The appearance contract on the edge: crops cut as issue 10 fixes them (aspect widening about
//! the centre, grey outside the image, bilinear resampling), and the ONNX embedder run through
//! ort on a model written by vibe's ONNX writer, checked against a hand computation.

use opencv::core::{Mat, Scalar, CV_8UC3};
use opencv::prelude::*;

use vibe_edge::appearance::{check_model, crop_rect, cut_crop, test_model, Embedder, INPUT, OUTPUT};
use vibe_shared::formats::crops::CropFamily;
use vibe_shared::onnx::{Attr, Dim, ElemType, GraphBuilder};
use vibe_shared::{BBox, Detection, RoadUserClass};

const W: i32 = 320;
const H: i32 = 240;

fn pixel(r: i32, c: i32, ch: i32) -> u8 {
    ((r * 7 + c * 13 + ch * 50 + (r * c) % 17) % 256) as u8
}

/// A 320×240 BGR frame with a deterministic pattern.
fn frame() -> Mat {
    let mut m = Mat::new_rows_cols_with_default(H, W, CV_8UC3, Scalar::all(0.0)).unwrap();
    let bytes = m.data_bytes_mut().unwrap();
    for r in 0..H {
        for c in 0..W {
            for ch in 0..3 {
                bytes[((r * W + c) * 3 + ch) as usize] = pixel(r, c, ch);
            }
        }
    }
    m
}

fn crop(f: &Mat, b: BBox, family: CropFamily) -> Vec<u8> {
    let mut out = vec![0u8; family.crop_bytes()];
    cut_crop(f, &b, family, &mut out).unwrap();
    out
}

fn at(crop: &[u8], family: CropFamily, r: usize, c: usize, ch: usize) -> u8 {
    crop[(r * family.width() + c) * 3 + ch]
}

#[test]
fn a_box_of_the_crop_size_is_copied_exactly() {
    let f = frame();
    let p = CropFamily::Person;
    let c = crop(&f, BBox::new(10.0, 20.0, 64.0, 128.0), p);
    for r in 0..128 {
        for col in 0..64 {
            for ch in 0..3 {
                assert_eq!(at(&c, p, r, col, ch), pixel(20 + r as i32, 10 + col as i32, ch as i32), "({r},{col},{ch})");
            }
        }
    }
    // a narrower box is widened about its centre to the same rectangle
    assert_eq!(crop(&f, BBox::new(32.0, 20.0, 20.0, 128.0), p), c);
    // a vehicle box of 128×64 too
    let v = CropFamily::Vehicle;
    let cv = crop(&f, BBox::new(100.0, 50.0, 128.0, 64.0), v);
    assert_eq!(at(&cv, v, 10, 100, 1), pixel(60, 200, 1));
    // a flat vehicle box is heightened about its centre: 128×32 at y=66 → 128×64 at y=50
    assert_eq!(crop(&f, BBox::new(100.0, 66.0, 128.0, 32.0), v), cv);
}

#[test]
fn outside_the_image_is_grey() {
    let f = frame();
    let p = CropFamily::Person;
    let c = crop(&f, BBox::new(-32.0, 200.0, 64.0, 128.0), p);
    for r in 0..128 {
        for col in 0..64 {
            let inside = col >= 32 && r < 40;
            for ch in 0..3 {
                let want = if inside { pixel(200 + r as i32, col as i32 - 32, ch as i32) } else { 114 };
                assert_eq!(at(&c, p, r, col, ch), want, "({r},{col},{ch})");
            }
        }
    }
    // wholly outside: all grey
    assert!(crop(&f, BBox::new(1000.0, 1000.0, 30.0, 60.0), p).iter().all(|&b| b == 114));
}

#[test]
fn a_box_twice_the_crop_size_is_averaged_bilinearly() {
    let f = frame();
    let p = CropFamily::Person;
    let c = crop(&f, BBox::new(40.0, 0.0, 128.0, 236.0), p); // heightened to 128×256 from y = −10
    let r0 = crop_rect(&BBox::new(40.0, 0.0, 128.0, 236.0), p);
    assert_eq!((r0.x, r0.y, r0.w, r0.h), (40.0, -10.0, 128.0, 256.0));
    // output (i, j) samples (40 + 2j + ½, −10 + 2i + ½): the mean of a 2×2 block
    for i in [10usize, 40, 100, 124] {
        for j in [0usize, 17, 63] {
            for ch in 0..3 {
                let (y, x) = (-10 + 2 * i as i32, 40 + 2 * j as i32);
                let sum: u32 = [(0, 0), (0, 1), (1, 0), (1, 1)]
                    .iter()
                    .map(|(dy, dx)| u32::from(pixel(y + dy, x + dx, ch as i32)))
                    .sum();
                let want = sum as f64 / 4.0;
                let got = f64::from(at(&c, p, i, j, ch));
                assert!((got - want).abs() <= 1.0, "({i},{j},{ch}): {got} vs {want}");
            }
        }
    }
}

fn det(x: f64, y: f64, w: f64, h: f64, class: Option<RoadUserClass>) -> Detection {
    Detection { frame: 1, bbox: BBox::new(x, y, w, h), score: 0.9, class, ground: None }
}

/// The test model's embedding of a crop, by hand: channel means of (x/255 − 0.5)/0.25, times the
/// 3 × dim matrix, unit length.
fn by_hand(crop: &[u8], dim: usize, weights: &[f32]) -> Vec<f32> {
    let n = (crop.len() / 3) as f64;
    let mean: Vec<f64> = (0..3)
        .map(|ch| crop.iter().skip(ch).step_by(3).map(|&v| (f64::from(v) / 255.0 - 0.5) / 0.25).sum::<f64>() / n)
        .collect();
    let y: Vec<f64> = (0..dim).map(|k| (0..3).map(|ch| mean[ch] * f64::from(weights[ch * dim + k])).sum()).collect();
    let norm = y.iter().map(|v| v * v).sum::<f64>().sqrt();
    y.iter().map(|v| (v / norm) as f32).collect()
}

fn weights(dim: usize, seed: f32) -> Vec<f32> {
    (0..3 * dim).map(|i| ((i as f32 + 1.0) * seed).sin()).collect()
}

#[test]
fn the_embedder_matches_a_hand_computation_in_one_batch() {
    let dir = tempfile::tempdir().unwrap();
    let dim = 4;
    let (wp, wv) = (weights(dim, 0.7), weights(dim, 1.9));
    std::fs::write(dir.path().join("person.onnx"), test_model(CropFamily::Person, dim, &wp).unwrap()).unwrap();
    std::fs::write(dir.path().join("vehicle.onnx"), test_model(CropFamily::Vehicle, dim, &wv).unwrap()).unwrap();
    let f = frame();
    let dets = [
        det(10.0, 20.0, 30.0, 90.0, None),
        det(150.0, 100.0, 120.0, 50.0, Some(RoadUserClass::Car)),
        det(-20.0, 150.0, 40.0, 100.0, Some(RoadUserClass::Pedestrian)),
        det(200.0, 10.0, 30.0, 60.0, Some(RoadUserClass::Bicycle)),
        det(250.0, 200.0, 100.0, 80.0, Some(RoadUserClass::Truck)),
    ];
    let mut e = Embedder::load(dir.path(), 1, 4).unwrap();
    assert_eq!(e.dim(), dim);
    assert!(e.has(CropFamily::Person) && e.has(CropFamily::Vehicle));
    let got = e.embed(&f, &dets).unwrap().to_vec();
    assert_eq!(got.len(), dets.len() * dim);
    for (i, d) in dets.iter().enumerate() {
        let family = CropFamily::of(d.class);
        let w = if family == CropFamily::Person { &wp } else { &wv };
        let want = by_hand(&crop(&f, d.bbox, family), dim, w);
        for (g, h) in got[i * dim..(i + 1) * dim].iter().zip(&want) {
            assert!((g - h).abs() < 1e-4, "detection {i}: {:?} vs {want:?}", &got[i * dim..(i + 1) * dim]);
        }
    }
    // one detection alone gives the same as inside the batch; an empty frame gives nothing
    let alone = e.embed(&f, &dets[2..3]).unwrap().to_vec();
    for (a, b) in alone.iter().zip(&got[2 * dim..3 * dim]) {
        assert!((a - b).abs() < 1e-6);
    }
    assert!(e.embed(&f, &[]).unwrap().is_empty());

    // with the person model only, vehicles get zeros: "no feature"
    let mut p = Embedder::load(&dir.path().join("person.onnx"), 1, 4).unwrap();
    assert!(!p.has(CropFamily::Vehicle));
    let only = p.embed(&f, &dets).unwrap().to_vec();
    assert_eq!(&only[dim..2 * dim], &[0.0; 4]);
    assert_eq!(&only[..dim], &got[..dim]);
}

/// The test model's graph with metadata `meta` (key, value) and input height `h`.
fn model_with(meta: &[(&str, &str)], h: i64, input_name: &str) -> Vec<u8> {
    let mut g = GraphBuilder::new("m");
    let x = g.input(input_name, ElemType::U8, &[Dim::param("batch"), Dim::Fixed(h), Dim::Fixed(64), Dim::Fixed(3)]);
    let xf = g.fresh_name("xf");
    g.node("Cast", &[&x], &[&xf], [Attr::int("to", 1)]);
    let t = g.transpose(&xf, &[0, 3, 1, 2]);
    let p = g.global_average_pool(&t);
    let fl = g.flatten(&p, 1);
    let e = g.lp_normalization(&fl, 1, 2);
    g.rename(&e, OUTPUT);
    g.output(OUTPUT, ElemType::F32, &[Dim::param("batch"), Dim::Fixed(3)]);
    g.build(17, "t", meta).unwrap().to_bytes()
}

#[test]
fn models_that_break_the_contract_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let good: Vec<(&str, &str)> = vec![
        ("vibe.kind", "appearance"),
        ("vibe.family", "person"),
        ("vibe.input_height", "128"),
        ("vibe.input_width", "64"),
        ("vibe.embedding_dim", "3"),
        ("vibe.format_version", "1"),
    ];
    let path = dir.path().join("m.onnx");
    let load = |bytes: Vec<u8>| {
        std::fs::write(&path, bytes).unwrap();
        let session = vibe_edge::runtime::session_from_file(&path, 1).unwrap();
        check_model(&path, &session).map(|i| i.dim).map_err(|e| e.to_string())
    };
    assert_eq!(load(model_with(&good, 128, INPUT)), Ok(3));
    let edit = |key: &str, value: &'static str| {
        good.iter().map(|&(k, v)| if k == key { (k, value) } else { (k, v) }).collect::<Vec<_>>()
    };
    for (meta, needle) in [
        (edit("vibe.kind", "policy"), "vibe.kind"),
        (edit("vibe.family", "bus"), "vibe.family"),
        (edit("vibe.input_height", "64"), "crops are 128×64"),
        (edit("vibe.embedding_dim", "8"), "expected float32 [batch, 8]"),
        (edit("vibe.format_version", "2"), "vibe.format_version"),
        (good[1..].to_vec(), "`vibe.kind` missing"),
    ] {
        let e = load(model_with(&meta, 128, INPUT)).unwrap_err();
        assert!(e.contains(&path.display().to_string()) && e.contains(needle), "{e}");
    }
    let e = load(model_with(&good, 120, INPUT)).unwrap_err();
    assert!(e.contains("uint8 [batch, 128, 64, 3]"), "{e}");
    let e = load(model_with(&good, 128, "images")).unwrap_err();
    assert!(e.contains("`images`"), "{e}");
    // two models of one family in a directory
    std::fs::write(&path, model_with(&good, 128, INPUT)).unwrap();
    std::fs::write(dir.path().join("a.onnx"), model_with(&good, 128, INPUT)).unwrap();
    let e = Embedder::load(dir.path(), 1, 1).err().unwrap().to_string();
    assert!(e.contains("both for the person family"), "{e}");
    let empty = tempfile::tempdir().unwrap();
    assert!(Embedder::load(empty.path(), 1, 1).err().unwrap().to_string().contains("no .onnx file"));
}
