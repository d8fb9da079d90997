//! A uniform grid over the scene's edges: ray casting (the pseudo-LiDAR's static channels) and
//! point-in-road tests without looking at every edge.
//!
//! Each layer is indexed as one region: the road as the scene's drivable surface (the union of
//! its road polygons minus the obstacles, [`Scene::drivable_surface`]), obstacles and crosswalks
//! as the unions of their polygons. So overlapping lanelets make one surface whose only edges
//! are its outer boundary and its holes, and the even–odd test of [`EdgeGrid::inside`] is exact.

use vibe_shared::formats::scene::{self, Polygon, Scene};
use vibe_shared::GroundPoint;

/// Which scene layer an edge bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EdgeKind {
    /// The boundary of the drivable surface (the union of the road polygons minus obstacles).
    Road,
    /// The boundary of a pedestrian crossing.
    Crosswalk,
    /// The boundary of an obstacle.
    Obstacle,
}

/// One straight edge of a scene polygon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// Start corner.
    pub a: GroundPoint,
    /// End corner.
    pub b: GroundPoint,
    /// The layer it bounds.
    pub kind: EdgeKind,
}

/// The scene's edges bucketed into square cells.
#[derive(Debug, Clone)]
pub struct EdgeGrid {
    edges: Vec<Edge>,
    /// Edge indices per cell, row-major (`cells[row * cols + col]`).
    cells: Vec<Vec<u32>>,
    origin: GroundPoint,
    cell: f64,
    cols: usize,
    rows: usize,
}

/// The edges of a polygon's rings (exterior and holes), each closed.
fn polygon_edges(p: &Polygon, kind: EdgeKind, out: &mut Vec<Edge>) {
    for ring in std::iter::once(&p.exterior).chain(&p.holes) {
        let n = ring.len();
        for i in 0..n {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            if a != b {
                out.push(Edge { a, b, kind });
            }
        }
    }
}

/// Ray parameter t ≥ 0 where `o + t d` meets segment `a b`, if it does.
fn ray_segment(o: GroundPoint, d: (f64, f64), a: GroundPoint, b: GroundPoint) -> Option<f64> {
    let e = (b.x - a.x, b.y - a.y);
    let denom = d.0 * e.1 - d.1 * e.0;
    if denom.abs() < 1e-15 {
        return None;
    }
    let w = (a.x - o.x, a.y - o.y);
    let t = (w.0 * e.1 - w.1 * e.0) / denom;
    let u = (w.0 * d.1 - w.1 * d.0) / denom;
    (t >= 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
}

impl EdgeGrid {
    /// The grid of a scene's road, crosswalk and obstacle edges with square cells of `cell`
    /// metres (clamped to at least 0.5 m and at most 1024 cells a side). `None` for a scene without
    /// finite bounds.
    pub fn new(scene: &Scene, cell: f64) -> Option<Self> {
        let mut edges = Vec::new();
        scene.drivable_surface().iter().for_each(|p| polygon_edges(p, EdgeKind::Road, &mut edges));
        scene::union(&scene.crosswalks).iter().for_each(|p| polygon_edges(p, EdgeKind::Crosswalk, &mut edges));
        scene::union(&scene.obstacles).iter().for_each(|p| polygon_edges(p, EdgeKind::Obstacle, &mut edges));
        let b = scene.bounds()?;
        let span = b.width().max(b.height());
        if !span.is_finite() || !b.min.x.is_finite() || !b.min.y.is_finite() {
            return None;
        }
        let cell = if cell.is_finite() { cell.max(0.5).max(span / 1024.0) } else { (span / 64.0).max(0.5) };
        let origin = GroundPoint::new(b.min.x - cell, b.min.y - cell);
        let cols = (b.width() / cell).ceil() as usize + 2;
        let rows = (b.height() / cell).ceil() as usize + 2;
        let mut grid = Self { edges, cells: vec![Vec::new(); cols * rows], origin, cell, cols, rows };
        for (i, e) in grid.edges.clone().iter().enumerate() {
            grid.insert(i as u32, e);
        }
        Some(grid)
    }

    /// Every edge, in insertion order.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    fn cell_of(&self, p: GroundPoint) -> (isize, isize) {
        (((p.x - self.origin.x) / self.cell).floor() as isize, ((p.y - self.origin.y) / self.cell).floor() as isize)
    }

    /// Adds an edge to every cell its bounding box touches (conservative and simple).
    fn insert(&mut self, i: u32, e: &Edge) {
        let (c0, r0) = self.cell_of(GroundPoint::new(e.a.x.min(e.b.x), e.a.y.min(e.b.y)));
        let (c1, r1) = self.cell_of(GroundPoint::new(e.a.x.max(e.b.x), e.a.y.max(e.b.y)));
        for r in r0.max(0)..=r1.min(self.rows as isize - 1) {
            for c in c0.max(0)..=c1.min(self.cols as isize - 1) {
                self.cells[r as usize * self.cols + c as usize].push(i);
            }
        }
    }

    /// Distance along the ray from `origin` with heading `angle` (radians) to the nearest edge of
    /// `kind`, if one is within `max_range` metres.
    pub fn cast(&self, origin: GroundPoint, angle: f64, max_range: f64, kind: EdgeKind) -> Option<f64> {
        let d = (angle.cos(), angle.sin());
        let (mut c, mut r) = self.cell_of(origin);
        let step_c: isize = if d.0 > 0.0 { 1 } else { -1 };
        let step_r: isize = if d.1 > 0.0 { 1 } else { -1 };
        let next = |idx: isize, o: f64, dir: f64| {
            if dir.abs() < 1e-15 {
                return (f64::INFINITY, f64::INFINITY);
            }
            let edge = if dir > 0.0 { (idx + 1) as f64 } else { idx as f64 };
            ((edge * self.cell - o) / dir, self.cell / dir.abs())
        };
        let (mut t_c, dt_c) = next(c, origin.x - self.origin.x, d.0);
        let (mut t_r, dt_r) = next(r, origin.y - self.origin.y, d.1);
        let mut best = f64::INFINITY;
        let mut t_enter = 0.0f64;
        loop {
            let inside = c >= 0 && r >= 0 && (c as usize) < self.cols && (r as usize) < self.rows;
            if inside {
                for &i in &self.cells[r as usize * self.cols + c as usize] {
                    let e = &self.edges[i as usize];
                    if e.kind == kind {
                        if let Some(t) = ray_segment(origin, d, e.a, e.b) {
                            best = best.min(t);
                        }
                    }
                }
            }
            let t_exit = t_c.min(t_r);
            if best <= t_exit || t_enter > max_range {
                break;
            }
            // stop once the ray has left the grid for good
            let leaving = (c < 0 && step_c < 0)
                || (r < 0 && step_r < 0)
                || (c >= self.cols as isize && step_c > 0)
                || (r >= self.rows as isize && step_r > 0);
            if leaving || !t_exit.is_finite() {
                break;
            }
            t_enter = t_exit;
            if t_c < t_r {
                c += step_c;
                t_c += dt_c;
            } else {
                r += step_r;
                t_r += dt_r;
            }
        }
        (best <= max_range).then_some(best)
    }

    /// The same as [`cast`](Self::cast) by testing every edge: the reference the grid is checked
    /// against.
    pub fn cast_brute_force(&self, origin: GroundPoint, angle: f64, max_range: f64, kind: EdgeKind) -> Option<f64> {
        let d = (angle.cos(), angle.sin());
        let best = self
            .edges
            .iter()
            .filter(|e| e.kind == kind)
            .filter_map(|e| ray_segment(origin, d, e.a, e.b))
            .fold(f64::INFINITY, f64::min);
        (best <= max_range).then_some(best)
    }

    /// Whether `p` lies inside the region bounded by the edges of `kind` (even–odd rule over the
    /// layer's union, which has no overlapping rings).
    pub fn inside(&self, p: GroundPoint, kind: EdgeKind) -> bool {
        let (c, r) = self.cell_of(p);
        if r < 0 || r >= self.rows as isize {
            return false;
        }
        let row = r as usize * self.cols;
        let mut crossings = 0usize;
        for cc in c.max(0)..self.cols as isize {
            let x0 = self.origin.x + cc as f64 * self.cell;
            let x1 = x0 + self.cell;
            for &i in &self.cells[row + cc as usize] {
                let e = &self.edges[i as usize];
                if e.kind != kind || ((e.a.y > p.y) == (e.b.y > p.y)) {
                    continue;
                }
                let x = e.a.x + (p.y - e.a.y) * (e.b.x - e.a.x) / (e.b.y - e.a.y);
                // count each crossing once: in the cell whose x range holds it
                let in_cell = (x >= x0 || cc == c.max(0)) && x < x1;
                if x > p.x && in_cell {
                    crossings += 1;
                }
            }
        }
        crossings % 2 == 1
    }

    /// Whether `p` is on the drivable surface: inside the union of the road polygons and outside
    /// every obstacle.
    pub fn on_road(&self, p: GroundPoint) -> bool {
        self.inside(p, EdgeKind::Road)
    }

    /// Whether some edge of `kind` passes within `radius` metres of `p`.
    pub fn near_edge(&self, p: GroundPoint, radius: f64, kind: EdgeKind) -> bool {
        if radius.is_nan() || radius < 0.0 {
            return false;
        }
        let radius = radius.min(self.cell * (self.cols.max(self.rows) as f64));
        let (c0, r0) = self.cell_of(GroundPoint::new(p.x - radius, p.y - radius));
        let (c1, r1) = self.cell_of(GroundPoint::new(p.x + radius, p.y + radius));
        for r in r0.max(0)..=r1.min(self.rows as isize - 1) {
            for c in c0.max(0)..=c1.min(self.cols as isize - 1) {
                let hit = self.cells[r as usize * self.cols + c as usize].iter().any(|&i| {
                    let e = &self.edges[i as usize];
                    e.kind == kind && super::lidar::nearest_on_segment(p, e.a, e.b).distance(p) <= radius
                });
                if hit {
                    return true;
                }
            }
        }
        false
    }

    /// Whether `p` is off the drivable surface by more than `tolerance_m` metres: outside the
    /// surface (or inside an obstacle) and farther than that from its boundary. This is the one
    /// off-road rule of the simulator, the metrics and `prepare`.
    pub fn off_road(&self, p: GroundPoint, tolerance_m: f64) -> bool {
        !self.on_road(p) && !self.near_edge(p, tolerance_m, EdgeKind::Road)
    }
}
