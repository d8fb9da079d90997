//! One drivable surface from overlapping road polygons (issue 22, failure 1): for random sets of
//! overlapping polygons with holes and obstacles, the grid's point-in-road test is "inside at
//! least one road polygon (outside its holes) and in no obstacle", and a road-edge ray from a
//! point on the road stops where the union ends, never at an edge inside it.

use proptest::prelude::*;
use vibe_shared::formats::scene::{Polygon, Scene};
use vibe_shared::GroundPoint;
use vibe_trainer::sim::grid::{EdgeGrid, EdgeKind};

/// A star-shaped ring about `(cx, cy)` (radii `r × scale[k]`), counter-clockwise or not.
fn ring(cx: f64, cy: f64, r: f64, scale: &[f64], ccw: bool) -> Vec<GroundPoint> {
    let n = scale.len();
    let mut pts: Vec<GroundPoint> = (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            GroundPoint::new(cx + r * scale[k] * a.cos(), cy + r * scale[k] * a.sin())
        })
        .collect();
    if !ccw {
        pts.reverse();
    }
    pts
}

fn polygon() -> impl Strategy<Value = Polygon> {
    (
        -20.0f64..20.0,
        -20.0f64..20.0,
        5.0f64..20.0,
        prop::collection::vec(0.6f64..1.0, 3..9),
        any::<bool>(),
        prop::option::of((0.1f64..0.4, prop::collection::vec(0.7f64..1.0, 3..7))),
    )
        .prop_map(|(cx, cy, r, scale, ccw, hole)| Polygon {
            exterior: ring(cx, cy, r, &scale, ccw),
            // a hole well inside the exterior (radius under 0.4 r < 0.6 r)
            holes: hole.map(|(f, s)| vec![ring(cx, cy, f * r, &s, !ccw)]).unwrap_or_default(),
        })
}

fn near_any_edge(p: GroundPoint, polys: &[Polygon], eps: f64) -> bool {
    polys.iter().flat_map(|q| std::iter::once(&q.exterior).chain(&q.holes)).any(|r| {
        (0..r.len()).any(|i| {
            let (a, b) = (r[i], r[(i + 1) % r.len()]);
            let (ex, ey) = (b.x - a.x, b.y - a.y);
            let t = (((p.x - a.x) * ex + (p.y - a.y) * ey) / (ex * ex + ey * ey)).clamp(0.0, 1.0);
            GroundPoint::new(a.x + t * ex, a.y + t * ey).distance(p) < eps
        })
    })
}

fn reference(p: GroundPoint, road: &[Polygon], obstacles: &[Polygon]) -> bool {
    road.iter().any(|q| q.contains(p)) && !obstacles.iter().any(|q| q.contains(p))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, rng_seed: proptest::test_runner::RngSeed::Fixed(22), ..ProptestConfig::default() })]

    #[test]
    fn inside_is_the_union_and_rays_stop_at_its_boundary(
        road in prop::collection::vec(polygon(), 1..5),
        obstacles in prop::collection::vec(polygon(), 0..2),
        probes in prop::collection::vec((-45.0f64..45.0, -45.0f64..45.0, 0.0f64..6.3), 64),
    ) {
        let obstacles: Vec<Polygon> = obstacles.into_iter().map(|mut o| {
            // smaller obstacles, so some road is left
            for q in o.exterior.iter_mut().chain(o.holes.iter_mut().flatten()) { q.x *= 0.3; q.y *= 0.3; }
            o
        }).collect();
        let scene = Scene { road: road.clone(), obstacles: obstacles.clone(), ..Scene::default() };
        let grid = EdgeGrid::new(&scene, 2.0).unwrap();
        let all: Vec<Polygon> = road.iter().chain(&obstacles).cloned().collect();
        const EPS: f64 = 1e-3;
        for &(x, y, angle) in &probes {
            let p = GroundPoint::new(x, y);
            if near_any_edge(p, &all, EPS) {
                continue;
            }
            let want = reference(p, &road, &obstacles);
            prop_assert_eq!(grid.on_road(p), want, "at {:?}", p);
            if !want {
                continue;
            }
            // the first road edge along the ray: inside the union just before it, outside just
            // after (an edge between two overlapping polygons would be inside on both sides)
            let Some(d) = grid.cast(p, angle, 200.0, EdgeKind::Road) else {
                return Err(TestCaseError::fail(format!("no road edge from {p:?}")));
            };
            let at = |t: f64| GroundPoint::new(x + t * angle.cos(), y + t * angle.sin());
            let (before, after) = (at(d - 2.0 * EPS), at(d + 2.0 * EPS));
            if near_any_edge(before, &all, EPS) || near_any_edge(after, &all, EPS) {
                continue;
            }
            prop_assert!(reference(before, &road, &obstacles), "{:?} before the hit at {} is off the union", p, d);
            prop_assert!(!reference(after, &road, &obstacles), "{:?}: the hit at {} is inside the union", p, d);
        }
    }
}
