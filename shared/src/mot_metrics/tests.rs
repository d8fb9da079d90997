//! The metrics against py-motmetrics' own reference values, hand-made cases with known answers,
//! and the ground-plane mode.

use super::*;
use crate::formats::mot::{read_mot, MotKind};
use crate::testdata::require;
use proptest::prelude::*;
use std::path::Path;

const A: BBox = BBox::new(0.0, 0.0, 10.0, 20.0);
const FAR: BBox = BBox::new(500.0, 500.0, 10.0, 20.0);

fn obs<T>(frame: u32, id: i64, object: T) -> Observation<T> {
    Observation { frame, id, object }
}

fn score(gt: &[Observation<BBox>], hyp: &[Observation<BBox>]) -> Metrics {
    Metrics::from_counts(&evaluate(&IouMatcher::MOTCHALLENGE, gt, hyp).unwrap())
}

fn close(got: f64, want: f64) -> bool {
    (got - want).abs() <= 1e-9
}

/// A metric by its py-motmetrics name (the `Metrics` field names are those names).
fn named(m: &Metrics, name: &str) -> f64 {
    let value = serde_json::to_value(m).unwrap();
    match value.get(name) {
        Some(v) => v.as_f64().unwrap_or_else(|| panic!("{name} = {v} is not a number")),
        None => panic!("expected_metrics.csv lists `{name}`, which Metrics does not have"),
    }
}

fn tud_counts(dir: &Path, seq: &str) -> Counts {
    let gt = read_mot(&dir.join(seq).join("gt.txt"), MotKind::Tracks).unwrap();
    let test = read_mot(&dir.join(seq).join("test.txt"), MotKind::Tracks).unwrap();
    // as py-motmetrics' expected values: no confidence filter, IoU ≥ 0.5
    evaluate(&IouMatcher::MOTCHALLENGE, &boxes(&gt, None), &boxes(&test, None)).unwrap()
}

#[test]
fn reproduces_py_motmetrics_on_tud() {
    let Some(dir) = require("data/motmetrics-tud", "reproduces_py_motmetrics_on_tud") else { return };
    let campus = tud_counts(&dir, "TUD-Campus");
    let stadtmitte = tud_counts(&dir, "TUD-Stadtmitte");
    let overall = Counts::merge([&campus, &stadtmitte]);
    let text = std::fs::read_to_string(dir.join("expected_metrics.csv")).unwrap();
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut checked = 0;
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        assert_eq!(fields.len(), header.len(), "{line}");
        let metrics = Metrics::from_counts(match fields[0] {
            "TUD-Campus" => &campus,
            "TUD-Stadtmitte" => &stadtmitte,
            "OVERALL" => &overall,
            other => panic!("unexpected row {other}"),
        });
        for (name, want) in header.iter().zip(&fields).skip(1) {
            let want: f64 = want.parse().unwrap();
            let got = named(&metrics, name);
            assert!((got - want).abs() <= 1e-6, "{} {name}: got {got}, py-motmetrics {want}", fields[0]);
            checked += 1;
        }
    }
    // 3 rows × 18 metrics
    assert_eq!(checked, 54);
}

#[test]
fn hota_matches_trackeval_on_tud() {
    // TrackEval 1.3.0's HOTA class on the same files (ids and similarities fed to
    // `HOTA().eval_sequence` / `combine_sequences`, no preprocessing): HOTA, DetA, AssA, LocA
    let Some(dir) = require("data/motmetrics-tud", "hota_matches_trackeval_on_tud") else { return };
    let campus = tud_counts(&dir, "TUD-Campus");
    let stadtmitte = tud_counts(&dir, "TUD-Stadtmitte");
    let overall = Counts::merge([&campus, &stadtmitte]);
    for (counts, want) in
        [(&campus, TRACKEVAL_CAMPUS), (&stadtmitte, TRACKEVAL_STADTMITTE), (&overall, TRACKEVAL_OVERALL)]
    {
        let m = Metrics::from_counts(counts);
        let got = [m.hota, m.deta, m.assa, m.loca];
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() <= 1e-9, "got {got:?}, TrackEval {want:?}");
        }
    }
}

const TRACKEVAL_CAMPUS: [f64; 4] = [0.3913974378451139, 0.418047030142763, 0.36912068120832836, 0.770052227022172];
const TRACKEVAL_STADTMITTE: [f64; 4] = [0.3978490169927877, 0.3922675723693166, 0.4088407518112996, 0.737521177178062];
const TRACKEVAL_OVERALL: [f64; 4] = [0.3999570912884786, 0.3976832912424188, 0.4124495298453543, 0.7324802580659768];

#[test]
fn ground_truth_against_itself_is_perfect() {
    let Some(data) = require("data/mot15/train", "ground_truth_against_itself_is_perfect") else { return };
    for seq in ["TUD-Campus", "PETS09-S2L1"] {
        let gt = boxes(&read_mot(&data.join(seq).join("gt/gt.txt"), MotKind::Tracks).unwrap(), Some(1.0));
        let m = score(&gt, &gt);
        assert_eq!((m.idf1, m.mota, m.hota, m.deta, m.assa), (1.0, 1.0, 1.0, 1.0, 1.0), "{seq}");
        // 1 − IoU of a box with itself is 0 up to rounding
        assert!(m.motp.abs() < 1e-12, "{seq}: {}", m.motp);
        assert_eq!((m.num_switches, m.num_fragmentations, m.num_false_positives, m.num_misses), (0, 0, 0, 0));
        assert_eq!(
            (m.mostly_tracked, m.num_unique_tracks, m.num_objects),
            (m.num_unique_objects, m.num_unique_objects, gt.len())
        );
    }
    // the same on the ground plane (PETS09-S2L1's columns 8–9 are metres)
    let rows = read_mot(&data.join("PETS09-S2L1/gt/gt.txt"), MotKind::Tracks).unwrap();
    let ground = ground_points(&rows, Some(1.0));
    let m = Metrics::from_counts(&evaluate(&GroundMatcher::new(1.0).unwrap(), &ground, &ground).unwrap());
    assert_eq!((m.idf1, m.mota, m.motp, m.hota, m.num_objects), (1.0, 1.0, 0.0, 1.0, 4476));
}

#[test]
fn an_id_switch() {
    // one object in 4 frames; the tracker follows it as 10, then as 11
    let gt: Vec<_> = (1..=4).map(|f| obs(f, 1, A)).collect();
    let hyp = [obs(1, 10, A), obs(2, 10, A), obs(3, 11, A), obs(4, 11, A)];
    let m = score(&gt, &hyp);
    assert_eq!((m.num_switches, m.num_ascend, m.num_transfer, m.num_matches), (1, 1, 0, 3));
    assert_eq!((m.num_false_positives, m.num_misses, m.num_fragmentations, m.num_unique_tracks), (0, 0, 0, 2));
    assert!(close(m.mota, 0.75) && close(m.motp, 0.0));
    // the best id pairing covers 2 of 4 frames
    assert_eq!((m.idtp, m.idfp, m.idfn), (2, 2, 2));
    assert!(close(m.idf1, 0.5) && close(m.idp, 0.5) && close(m.idr, 0.5));
    // every frame detected (DetA 1); each id pair aligns 2/(4+2−2): AssA 0.5
    assert!(close(m.deta, 1.0) && close(m.assa, 0.5) && close(m.hota, 0.5f64.sqrt()), "{m:?}");
}

#[test]
fn a_fragmentation() {
    // one object in 5 frames, lost in frame 3 and found again by the same track
    let gt: Vec<_> = (1..=5).map(|f| obs(f, 1, A)).collect();
    let hyp: Vec<_> = [1, 2, 4, 5].into_iter().map(|f| obs(f, 10, A)).collect();
    let m = score(&gt, &hyp);
    assert_eq!((m.num_fragmentations, m.num_switches, m.num_misses, m.num_false_positives), (1, 0, 1, 0));
    assert!(close(m.mota, 0.8) && close(m.recall, 0.8) && close(m.idf1, 8.0 / 9.0));
    // tracked 4/5 = 80 %: mostly tracked
    assert_eq!((m.mostly_tracked, m.partially_tracked, m.mostly_lost), (1, 0, 0));
}

#[test]
fn a_false_positive() {
    let gt = [obs(1, 1, A), obs(2, 1, A)];
    let hyp = [obs(1, 10, A), obs(2, 10, A), obs(2, 20, FAR)];
    let m = score(&gt, &hyp);
    assert_eq!((m.num_false_positives, m.num_misses, m.num_switches, m.num_unique_tracks), (1, 0, 0, 2));
    assert!(close(m.mota, 0.5) && close(m.precision, 2.0 / 3.0) && close(m.idf1, 0.8) && close(m.idp, 2.0 / 3.0));
    assert!(close(m.detpr, 2.0 / 3.0) && close(m.detre, 1.0));
}

#[test]
fn last_frames_pair_is_kept_while_it_is_close_enough() {
    // frame 2: track 11 fits better (distance 0), but 10 still has IoU 0.6 and keeps the object
    let shifted = BBox::new(2.5, 0.0, 10.0, 20.0);
    assert!(close(A.iou(&shifted), 0.6));
    let gt = [obs(1, 1, A), obs(2, 1, A)];
    let hyp = [obs(1, 10, A), obs(2, 10, shifted), obs(2, 11, A)];
    let m = score(&gt, &hyp);
    assert_eq!((m.num_switches, m.num_false_positives, m.num_matches), (0, 1, 2));
    assert!(close(m.motp, (1.0 - A.iou(&shifted)) / 2.0));
    // below the threshold the pair is dropped: a switch to 11
    let gone = BBox::new(8.0, 0.0, 10.0, 20.0);
    let m = score(&gt, &[obs(1, 10, A), obs(2, 10, gone), obs(2, 11, A)]);
    assert_eq!((m.num_switches, m.num_false_positives), (1, 1));
}

#[test]
fn iou_threshold_is_inclusive() {
    // IoU exactly 0.5 matches (distance 0.5 ≤ 0.5), just below does not
    let half = BBox::new(0.0, 0.0, 10.0, 10.0);
    let other = BBox::new(0.0, 0.0, 10.0, 5.0);
    assert_eq!(half.iou(&other), 0.5);
    assert_eq!(score(&[obs(1, 1, half)], &[obs(1, 2, other)]).num_matches, 1);
    let m = Metrics::from_counts(
        &evaluate(&IouMatcher::new(0.51).unwrap(), &[obs(1, 1, half)], &[obs(1, 2, other)]).unwrap(),
    );
    assert_eq!((m.num_matches, m.num_misses, m.num_false_positives), (0, 1, 1));
}

#[test]
fn minimum_cost_assignment_in_a_frame() {
    // two objects, two hypotheses: the total distance decides, not the first row's best
    let b = BBox::new(1.0, 0.0, 10.0, 20.0);
    let gt = [obs(1, 1, A), obs(1, 2, b)];
    let hyp = [obs(1, 10, b), obs(1, 11, A)];
    let m = score(&gt, &hyp);
    assert_eq!(m.num_matches, 2);
    assert!(close(m.motp, 0.0));
}

#[test]
fn min_conf_drops_ground_truth_rows() {
    let rows = crate::formats::mot::parse_mot(
        "1,1,0,0,10,20,1\n1,2,50,0,10,20,0\n2,1,0,0,10,20,1\n",
        Path::new("gt.txt"),
        MotKind::Tracks,
    )
    .unwrap();
    assert_eq!(boxes(&rows, None).len(), 3);
    let kept = boxes(&rows, Some(1.0));
    assert_eq!(kept.iter().map(|o| (o.frame, o.id)).collect::<Vec<_>>(), [(1, 1), (2, 1)]);
}

#[test]
fn ground_plane_mode() {
    let at = GroundPoint::new;
    let gt: Vec<_> = (1..=3).map(|f| obs(f, 1, at(0.0, 0.0))).collect();
    // 0.5 m away in frames 1–2, 1.5 m away (beyond 1 m) in frame 3
    let hyp = [obs(1, 7, at(0.3, 0.4)), obs(2, 7, at(0.3, 0.4)), obs(3, 7, at(1.2, 0.9))];
    let matcher = GroundMatcher::new(1.0).unwrap();
    let m = Metrics::from_counts(&evaluate(&matcher, &gt, &hyp).unwrap());
    assert_eq!((m.num_matches, m.num_misses, m.num_false_positives, m.num_switches), (2, 1, 1, 0));
    assert!(close(m.motp, 0.5), "MOTP is in metres: {}", m.motp);
    assert!(close(m.mota, 1.0 / 3.0));
    // HOTA similarity 1 − 0.5 / 2 = 0.75: matched for α ≤ 0.75, and LocA 0.75 where matched
    assert!(close(matcher.similarity(&at(0.0, 0.0), &at(0.3, 0.4)), 0.75));
    let h = &evaluate(&matcher, &gt, &hyp).unwrap().hota;
    assert_eq!(h.tp.map(|t| t > 0), std::array::from_fn(|a| alpha(a) <= 0.75 + 1e-12));
    // a wider threshold matches frame 3 too
    let m = Metrics::from_counts(&evaluate(&GroundMatcher::new(2.0).unwrap(), &gt, &hyp).unwrap());
    assert_eq!((m.num_matches, m.num_misses), (3, 0));
    assert!(close(m.motp, (0.5 + 0.5 + 1.5) / 3.0));
}

#[test]
fn ground_points_from_mot_columns_and_trajectories() {
    let rows =
        crate::formats::mot::parse_mot("1,9,499,158,31,75,1,-4.1554,-7.3591,0\n", Path::new("gt.txt"), MotKind::Tracks)
            .unwrap();
    assert_eq!(ground_points(&rows, Some(1.0)), [obs(1, 9, GroundPoint::new(-4.1554, -7.3591))]);
    let table = crate::formats::trajectory::parse_trajectories(
        "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n3,5,100,car,1.5,2.5,0,0,0,4,1.8\n",
        Path::new("t.csv"),
    )
    .unwrap();
    assert_eq!(trajectory_points(&table), [obs(5, 3, GroundPoint::new(1.5, 2.5))]);
}

#[test]
fn sequences_merge_by_summing() {
    let gt: Vec<_> = (1..=4).map(|f| obs(f, 1, A)).collect();
    let one = evaluate(&IouMatcher::MOTCHALLENGE, &gt, &gt[..2]).unwrap();
    let two = evaluate(&IouMatcher::MOTCHALLENGE, &gt, &gt).unwrap();
    let m = Metrics::from_counts(&Counts::merge([&one, &two]));
    assert_eq!((m.num_objects, m.num_misses, m.num_unique_objects), (8, 2, 2));
    assert!(close(m.mota, 0.75) && close(m.idf1, 2.0 * 6.0 / 14.0));
}

#[test]
fn empty_sides_and_bad_input() {
    let gt = [obs(1, 1, A)];
    let m = score(&gt, &[]);
    assert_eq!((m.num_misses, m.mota, m.idf1, m.hota, m.loca), (1, 0.0, 0.0, 0.0, 1.0));
    let m = score(&[], &gt);
    assert_eq!(m.num_false_positives, 1);
    assert!(m.mota.is_infinite() && m.recall.is_nan());
    let empty = score(&[], &[]);
    assert_eq!(empty.num_frames, 0);
    assert!(render_table(&[("x".into(), empty)]).contains(" - "));

    let dup = [obs(1, 1, A), obs(1, 1, FAR)];
    assert_eq!(
        evaluate(&IouMatcher::MOTCHALLENGE, &dup, &gt).unwrap_err(),
        MetricsError::DuplicateId { side: "ground truth", frame: 1, id: 1 }
    );
    assert!(matches!(
        evaluate(&IouMatcher::MOTCHALLENGE, &gt, &dup),
        Err(MetricsError::DuplicateId { side: "tracks", .. })
    ));
    let nan = [obs(1, 2, BBox::new(f64::NAN, 0.0, 1.0, 1.0))];
    assert_eq!(
        evaluate(&IouMatcher::MOTCHALLENGE, &gt, &nan).unwrap_err(),
        MetricsError::NonFinite { side: "tracks", frame: 1, id: 2 }
    );
    let far = [obs(1, 2, GroundPoint::new(0.0, f64::INFINITY))];
    assert!(evaluate(&GroundMatcher::new(1.0).unwrap(), &far, &[]).is_err());
    for bad in [0.0, -1.0, 1.5, f64::NAN] {
        assert!(IouMatcher::new(bad).is_err(), "{bad}");
    }
    for bad in [0.0, -1.0, f64::INFINITY, f64::NAN] {
        assert!(GroundMatcher::new(bad).is_err(), "{bad}");
    }
}

#[test]
fn table_has_one_row_per_sequence() {
    let gt = [obs(1, 1, A), obs(2, 1, A)];
    let m = score(&gt, &gt);
    let text = render_table(&[("seq-a".into(), m.clone()), ("OVERALL".into(), m)]);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    assert!(lines[0].split_whitespace().eq([
        "IDF1", "IDP", "IDR", "Rcll", "Prcn", "GT", "MT", "PT", "ML", "FP", "FN", "IDs", "FM", "MOTA", "MOTP", "IDt",
        "IDa", "IDm", "NT", "HOTA", "DetA", "AssA"
    ]));
    assert!(lines[1].starts_with("seq-a") && lines[1].contains("100.0%") && lines[1].contains("0.000"));
}

#[test]
fn json_names_every_sequence_and_the_overall_row() {
    let gt = [obs(1, 1, A)];
    let m = score(&gt, &[]);
    let text = render_json(&[("a".into(), m.clone())], &m).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["sequences"][0]["name"], "a");
    assert_eq!(v["sequences"][0]["num_misses"], 1);
    assert_eq!(v["overall"]["mota"], 0.0);
    // NaN (no detections: MOTP undefined) is null
    assert!(v["overall"]["motp"].is_null());
}

fn small_sequence() -> impl Strategy<Value = Vec<Observation<BBox>>> {
    prop::collection::btree_map((1u32..6, 0i64..5), (0.0..40.0f64, 0.0..40.0f64, 1.0..20.0f64, 1.0..20.0f64), 0..25)
        .prop_map(|m| m.into_iter().map(|((f, id), (x, y, w, h))| obs(f, id, BBox::new(x, y, w, h))).collect())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn counts_are_consistent(gt in small_sequence(), hyp in small_sequence()) {
        let c = evaluate(&IouMatcher::MOTCHALLENGE, &gt, &hyp).unwrap();
        let m = Metrics::from_counts(&c);
        prop_assert_eq!(m.num_matches + m.num_switches + m.num_misses, gt.len());
        prop_assert_eq!(m.num_detections + m.num_false_positives, hyp.len());
        prop_assert_eq!(m.mostly_tracked + m.partially_tracked + m.mostly_lost, m.num_unique_objects);
        prop_assert!(m.idtp <= gt.len().min(hyp.len()));
        for a in 0..ALPHAS {
            prop_assert_eq!(c.hota.tp[a] + c.hota.fn_[a], gt.len() as u64);
            prop_assert_eq!(c.hota.tp[a] + c.hota.fp[a], hyp.len() as u64);
        }
        for x in [m.hota, m.deta, m.assa] {
            prop_assert!((0.0..=1.0 + 1e-12).contains(&x), "{:?}", m);
        }
    }
}
