//! Building the scene from the lanelets: road surface, kerbs, obstacles, crosswalks, exits.

use super::*;

/// Positions closer than this are the same point (maps that duplicate nodes), metres.
pub(super) const SAME_POINT_M: f64 = 0.01;
/// Pedestrian markings further apart than this are not one crosswalk, metres.
pub(super) const MARKING_MAX_GAP_M: f64 = 10.0;
/// Pedestrian markings closer than this are not one crosswalk, metres.
pub(super) const MARKING_MIN_GAP_M: f64 = 0.5;
/// Pedestrian markings must be this parallel (cosine of the angle between them).
pub(super) const MARKING_MIN_COS: f64 = 0.94; // about 20°

pub(super) const ROAD_SUBTYPES: [&str; 6] =
    ["road", "highway", "play_street", "emergency_lane", "bus_lane", "bicycle_lane"];
pub(super) const ROAD_AREAS: [&str; 2] = ["parking", "freespace"];
pub(super) const OBSTACLE_AREAS: [&str; 4] = ["building", "keepout", "vegetation", "traffic_island"];
pub(super) const KERB_TYPES: [&str; 5] = ["curbstone", "road_border", "guard_rail", "fence", "wall"];

/// A point of a way: its node id and position.
#[derive(Debug, Clone, Copy)]
pub(super) struct Pt {
    pub(super) id: i64,
    pub(super) p: GroundPoint,
}

pub(super) fn same(a: Pt, b: Pt) -> bool {
    a.id == b.id || a.p.distance(b.p) <= SAME_POINT_M
}

/// A lanelet with its bounds oriented along the driving direction.
pub(super) struct Lanelet {
    pub(super) id: i64,
    pub(super) left: Vec<Pt>,
    pub(super) right: Vec<Pt>,
}

impl Lanelet {
    pub(super) fn end_mid(&self) -> Option<GroundPoint> {
        let (l, r) = (self.left.last()?, self.right.last()?);
        Some(GroundPoint::new(0.5 * (l.p.x + r.p.x), 0.5 * (l.p.y + r.p.y)))
    }

    /// The unit direction at the end: the mean of the bounds' last segments.
    pub(super) fn end_direction(&self) -> Option<GroundPoint> {
        let last = |b: &[Pt]| -> Option<(f64, f64)> {
            let (p, q) = (b.get(b.len().checked_sub(2)?)?.p, b.last()?.p);
            let d = p.distance(q);
            (d > 0.0).then(|| ((q.x - p.x) / d, (q.y - p.y) / d))
        };
        let (l, r) = (last(&self.left)?, last(&self.right)?);
        let (x, y) = (l.0 + r.0, l.1 + r.1);
        let n = x.hypot(y);
        (n > 1e-9).then(|| GroundPoint::new(x / n, y / n))
    }

    pub(super) fn centre(&self) -> Option<GroundPoint> {
        let (l, r) = (self.left.get(self.left.len() / 2)?, self.right.get(self.right.len() / 2)?);
        Some(GroundPoint::new(0.5 * (l.p.x + r.p.x), 0.5 * (l.p.y + r.p.y)))
    }

    pub(super) fn polygon(&self) -> Option<Polygon> {
        ring(self.left.iter().chain(self.right.iter().rev()).map(|q| q.p).collect())
    }
}

/// An open ring without repeated consecutive corners, if it has an area.
pub(super) fn ring(mut pts: Vec<GroundPoint>) -> Option<Polygon> {
    pts.dedup_by(|a, b| a.distance(*b) <= SAME_POINT_M);
    while pts.len() > 1 && pts.first().zip(pts.last()).is_some_and(|(a, b)| a.distance(*b) <= SAME_POINT_M) {
        pts.pop();
    }
    let poly = Polygon::new(pts);
    let area = poly.area();
    (poly.exterior.len() >= 3 && area.is_finite() && area > 1e-6).then_some(poly)
}

pub(super) struct Builder<'a> {
    pub(super) map: &'a OsmMap,
    pub(super) source: &'a Path,
    pub(super) proj: Resolved,
    pub(super) notes: Vec<String>,
}

impl Builder<'_> {
    pub(super) fn position(&self, id: i64) -> Result<GroundPoint> {
        let Some(node) = self.map.nodes.get(&id) else {
            return Err(FormatError::key(self.source, format!("node {id}"), "does not exist"));
        };
        match self.proj {
            Resolved::LocalXy => {
                let (x, y) = node.local.ok_or_else(|| {
                    FormatError::field(
                        self.source,
                        node.line,
                        format!("node {id} local_x"),
                        "missing local_x / local_y tags",
                    )
                })?;
                Ok(GroundPoint::new(x, y))
            }
            Resolved::Utm { zone, east, north } => {
                let (lat, lon) = node.lat.zip(node.lon).ok_or_else(|| {
                    FormatError::field(self.source, node.line, format!("node {id} lat"), "missing lat / lon")
                })?;
                let (e, n) = utm_forward(lat, lon, zone);
                Ok(GroundPoint::new(e - east, n - north))
            }
        }
    }

    pub(super) fn way_points(&self, way: &OsmWay) -> Result<Vec<Pt>> {
        way.nodes.iter().map(|&id| Ok(Pt { id, p: self.position(id)? })).collect()
    }

    /// The one way of `role` of relation `rid` (a lanelet's bound).
    pub(super) fn bound(&self, rid: i64, rel: &OsmRelation, role: &str) -> Result<(i64, Vec<Pt>)> {
        let field = format!("relation {rid} {role}");
        let mut found = rel.members.iter().filter(|m| m.role == role);
        let m = found.next().ok_or_else(|| {
            FormatError::field(self.source, rel.line, field.clone(), format!("lanelet has no `{role}` member"))
        })?;
        if let Some(second) = found.next() {
            return Err(FormatError::field(
                self.source,
                second.line,
                field,
                format!("lanelet has more than one `{role}` member"),
            ));
        }
        if m.kind != "way" {
            return Err(FormatError::field(
                self.source,
                m.line,
                field,
                format!("the `{role}` member is a {:?}, expected a way", m.kind),
            ));
        }
        let way = self.map.ways.get(&m.id).ok_or_else(|| {
            FormatError::field(self.source, m.line, field.clone(), format!("way {} does not exist", m.id))
        })?;
        let pts = self.way_points(way)?;
        if pts.len() < 2 {
            return Err(FormatError::field(
                self.source,
                m.line,
                field,
                format!("way {} has {} node(s); a bound needs at least 2", m.id, pts.len()),
            ));
        }
        Ok((m.id, pts))
    }

    pub(super) fn lanelet(&self, rid: i64, rel: &OsmRelation) -> Result<(Lanelet, [i64; 2])> {
        let (lw, mut left) = self.bound(rid, rel, "left")?;
        let (rw, right) = self.bound(rid, rel, "right")?;
        // both checked non-empty by `bound`
        let (l0, ln, r0, rn) = (left[0].p, left[left.len() - 1].p, right[0].p, right[right.len() - 1].p);
        if l0.distance(r0) + ln.distance(rn) > l0.distance(rn) + ln.distance(r0) {
            left.reverse();
        }
        Ok((Lanelet { id: rid, left, right }, [lw, rw]))
    }

    /// Rings of a multipolygon's members of `role`, joined end to end.
    pub(super) fn area_rings(&self, rid: i64, rel: &OsmRelation, role: &str) -> Result<Vec<Vec<GroundPoint>>> {
        let mut pieces: Vec<Vec<Pt>> = Vec::new();
        for m in rel.members.iter().filter(|m| m.role == role && m.kind == "way") {
            let way = self.map.ways.get(&m.id).ok_or_else(|| {
                FormatError::field(
                    self.source,
                    m.line,
                    format!("relation {rid} {role}"),
                    format!("way {} does not exist", m.id),
                )
            })?;
            let pts = self.way_points(way)?;
            if !pts.is_empty() {
                pieces.push(pts);
            }
        }
        let mut rings = Vec::new();
        while let Some(mut cur) = pieces.pop() {
            while let (Some(&first), Some(&last)) = (cur.first(), cur.last()) {
                if cur.len() > 2 && same(first, last) {
                    break;
                }
                let next = pieces.iter().position(|p| {
                    p.first().is_some_and(|&a| same(a, last)) || p.last().is_some_and(|&b| same(b, last))
                });
                let Some(i) = next else {
                    return Err(FormatError::field(
                        self.source,
                        rel.line,
                        format!("relation {rid} {role}"),
                        format!("the `{role}` ways do not close into a ring (open at node {})", last.id),
                    ));
                };
                let mut p = pieces.swap_remove(i);
                if !p.first().is_some_and(|&a| same(a, last)) {
                    p.reverse();
                }
                cur.extend(p.into_iter().skip(1));
            }
            rings.push(cur.into_iter().map(|q| q.p).collect());
        }
        Ok(rings)
    }

    pub(super) fn area(&mut self, rid: i64, rel: &OsmRelation) -> Result<Vec<Polygon>> {
        let outers = self.area_rings(rid, rel, "outer")?;
        let inners = self.area_rings(rid, rel, "inner")?;
        let mut polys: Vec<Polygon> = outers.into_iter().filter_map(ring).collect();
        for hole in inners.into_iter().filter_map(ring) {
            if let Some(p) = polys.iter_mut().find(|p| p.contains(hole.exterior[0])) {
                p.holes.push(hole.exterior);
            }
        }
        if polys.is_empty() {
            self.notes.push(format!("area {rid}: no outer ring with an area, left out"));
        }
        Ok(polys)
    }
}

pub(super) fn build(map: &OsmMap, source: &Path, options: &ImportOptions) -> Result<Imported> {
    let proj = resolve(&options.projection, map, source)?;
    let mut report = ImportReport {
        projection: proj.describe(&options.projection),
        counts: (map.nodes.len(), map.ways.len(), map.relations.len()),
        ..ImportReport::default()
    };
    let mut b = Builder { map, source, proj, notes: Vec::new() };
    let mut scene = Scene { name: source.file_stem().map(|s| s.to_string_lossy().into_owned()), ..Scene::default() };
    let mut road_lanelets: Vec<Lanelet> = Vec::new();
    let mut bound_ways: BTreeSet<i64> = BTreeSet::new();
    let mut crosswalk_bounds: BTreeSet<i64> = BTreeSet::new();
    let mut regulatory = 0usize;

    for (&rid, rel) in &map.relations {
        let ty = rel.tags.get("type").map(String::as_str).unwrap_or("");
        let subtype = rel.tags.get("subtype").map(String::as_str);
        match ty {
            "lanelet" => {
                let (ll, ways) = b.lanelet(rid, rel)?;
                bound_ways.extend(ways);
                let sub = subtype.unwrap_or("road");
                if ROAD_SUBTYPES.contains(&sub) {
                    match ll.polygon() {
                        Some(p) => {
                            scene.road.push(p);
                            road_lanelets.push(ll);
                        }
                        None => b.notes.push(format!("lanelet {rid}: bounds enclose no area, left out")),
                    }
                } else if sub == "crosswalk" {
                    crosswalk_bounds.extend(ways);
                    match ll.polygon() {
                        Some(p) => scene.crosswalks.push(p),
                        None => b.notes.push(format!("lanelet {rid}: crosswalk bounds enclose no area, left out")),
                    }
                } else {
                    b.notes.push(format!("lanelet {rid}: subtype {sub}, left out"));
                }
            }
            "multipolygon" => {
                let sub = subtype.unwrap_or("");
                let target = if ROAD_AREAS.contains(&sub) {
                    Some(&mut scene.road)
                } else if OBSTACLE_AREAS.contains(&sub) {
                    Some(&mut scene.obstacles)
                } else if sub == "crosswalk" {
                    Some(&mut scene.crosswalks)
                } else {
                    None
                };
                match target {
                    Some(t) => t.extend(b.area(rid, rel)?),
                    None => b.notes.push(format!("area {rid}: subtype {sub:?}, left out")),
                }
            }
            "regulatory_element" => regulatory += 1,
            _ => {}
        }
    }
    if regulatory > 0 {
        b.notes.push(format!("{regulatory} regulatory element(s) (traffic rules), not part of a scene"));
    }
    report.road = scene.road.len();

    // crosswalks from pedestrian markings
    let mut markings: Vec<(i64, Vec<Pt>)> = Vec::new();
    for (&wid, way) in &map.ways {
        if way.tags.get("type").map(String::as_str) != Some("pedestrian_marking") || crosswalk_bounds.contains(&wid) {
            continue;
        }
        let pts = b.way_points(way)?;
        if pts.len() >= 4 && same(pts[0], pts[pts.len() - 1]) {
            if let Some(p) = ring(pts.iter().map(|q| q.p).collect()) {
                scene.crosswalks.push(p);
                continue;
            }
        }
        if pts.len() >= 2 {
            markings.push((wid, pts));
        }
    }
    let (pairs, unpaired) = pair_markings(&markings);
    for (i, j) in pairs {
        let a = &markings[i].1;
        let mut other: Vec<GroundPoint> = markings[j].1.iter().map(|q| q.p).collect();
        let (a0, an) = (a[0].p, a[a.len() - 1].p);
        if other.first().is_some_and(|&o| o.distance(a0) < o.distance(an)) {
            other.reverse();
        }
        // ring: a forwards, then the other from a's end back to a's start
        if let Some(p) = ring(a.iter().map(|q| q.p).chain(other).collect()) {
            scene.crosswalks.push(p);
        }
    }
    for i in unpaired {
        b.notes.push(format!("way {}: pedestrian_marking without a partner, left out", markings[i].0));
    }
    report.crosswalks = scene.crosswalks.len();

    // obstacles from closed kerb ways that enclose no road
    let centres: Vec<GroundPoint> = road_lanelets.iter().filter_map(Lanelet::centre).collect();
    for (&wid, way) in &map.ways {
        let ty = way.tags.get("type").map(String::as_str).unwrap_or("");
        if !KERB_TYPES.contains(&ty) || bound_ways.contains(&wid) || way.nodes.len() < 4 {
            continue;
        }
        let pts = b.way_points(way)?;
        if !same(pts[0], pts[pts.len() - 1]) {
            continue;
        }
        let Some(poly) = ring(pts.iter().map(|q| q.p).collect()) else { continue };
        if centres.iter().any(|&c| poly.contains(c)) {
            b.notes.push(format!("way {wid}: closed {ty} around road (the outer kerb), not an obstacle"));
        } else {
            scene.obstacles.push(poly);
        }
    }
    report.obstacles = scene.obstacles.len();

    let (exits, exit_report, dead_ends) = exits(&road_lanelets, options.exit_margin_m);
    for id in dead_ends {
        b.notes.push(format!(
            "lanelet {id}: no successor, but does not point out of the map within {} m, not an exit",
            options.exit_margin_m
        ));
    }
    scene.exits = exits;
    report.exits = exit_report;
    report.notes = b.notes;

    if scene.road.is_empty() {
        return Err(FormatError::file(source, "the map has no road lanelet or road area (a scene needs a road)"));
    }
    // one drivable surface: overlapping and merging lanelets become one polygon, obstacles holes
    scene.road = scene.drivable_surface();
    report.surface = scene.road.len();
    if scene.road.is_empty() {
        return Err(FormatError::file(
            source,
            "the obstacles cover every road lanelet and area (a scene needs a road)",
        ));
    }
    scene.validate(source)?;
    Ok(Imported { scene, report })
}

/// Pairs of pedestrian markings that bound one crosswalk (indices into `markings`), and the
/// markings left without a partner. Greedy by distance: the closest admissible pair first.
pub(super) fn pair_markings(markings: &[(i64, Vec<Pt>)]) -> (Vec<(usize, usize)>, Vec<usize>) {
    let dir = |pts: &[Pt]| -> Option<(GroundPoint, GroundPoint, f64, f64)> {
        let (a, b) = (pts.first()?.p, pts.last()?.p);
        let len = a.distance(b);
        (len > 1e-6).then(|| (a, b, (b.x - a.x) / len, (b.y - a.y) / len))
    };
    let mut candidates: Vec<(f64, usize, usize)> = Vec::new();
    for i in 0..markings.len() {
        let Some((a0, a1, ux, uy)) = dir(&markings[i].1) else { continue };
        let len_a = a0.distance(a1);
        for (j, (_, b)) in markings.iter().enumerate().skip(i + 1) {
            let Some((b0, b1, vx, vy)) = dir(b) else { continue };
            if (ux * vx + uy * vy).abs() < MARKING_MIN_COS {
                continue;
            }
            // offsets across a, and extents along a
            let across = |p: GroundPoint| ((p.x - a0.x) * -uy + (p.y - a0.y) * ux).abs();
            let along = |p: GroundPoint| (p.x - a0.x) * ux + (p.y - a0.y) * uy;
            let gap = 0.5 * (across(b0) + across(b1));
            if !(MARKING_MIN_GAP_M..=MARKING_MAX_GAP_M).contains(&gap) {
                continue;
            }
            let (s0, s1) = (along(b0).min(along(b1)), along(b0).max(along(b1)));
            let overlap = s1.min(len_a) - s0.max(0.0);
            if overlap < 0.5 * len_a.min(s1 - s0) {
                continue;
            }
            candidates.push((gap, i, j));
        }
    }
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut used = vec![false; markings.len()];
    let mut pairs = Vec::new();
    for (_, i, j) in candidates {
        if !used[i] && !used[j] {
            used[i] = true;
            used[j] = true;
            pairs.push((i, j));
        }
    }
    let unpaired = (0..markings.len()).filter(|&i| !used[i]).collect();
    (pairs, unpaired)
}

/// The exits, for each exit id the lanelets it was made from, and the lanelets without
/// successor that end inside the map.
pub(super) type ExitsFound = (Vec<Exit>, Vec<(u32, Vec<i64>)>, Vec<i64>);

/// The exits of the road lanelets (see the module notes).
pub(super) fn exits(lanelets: &[Lanelet], margin: f64) -> ExitsFound {
    let follows = |a: &Lanelet, b: &Lanelet| match (a.left.last(), a.right.last(), b.left.first(), b.right.first()) {
        (Some(&al), Some(&ar), Some(&bl), Some(&br)) => same(al, bl) && same(ar, br),
        _ => false,
    };
    let mut lo = GroundPoint::new(f64::INFINITY, f64::INFINITY);
    let mut hi = GroundPoint::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
    for q in lanelets.iter().flat_map(|l| l.left.iter().chain(&l.right)) {
        lo = GroundPoint::new(lo.x.min(q.p.x), lo.y.min(q.p.y));
        hi = GroundPoint::new(hi.x.max(q.p.x), hi.y.max(q.p.y));
    }
    let mut ends: Vec<&Lanelet> = Vec::new();
    let mut dead_ends = Vec::new();
    for a in lanelets {
        if lanelets.iter().any(|b| b.id != a.id && follows(a, b)) {
            continue;
        }
        let Some((m, dir)) = a.end_mid().zip(a.end_direction()) else { continue };
        let ahead = GroundPoint::new(m.x + margin * dir.x, m.y + margin * dir.y);
        let leaves = |p: GroundPoint| p.x <= lo.x || p.x >= hi.x || p.y <= lo.y || p.y >= hi.y;
        if margin == f64::INFINITY || (margin >= 0.0 && leaves(ahead)) {
            ends.push(a);
        } else {
            dead_ends.push(a.id);
        }
    }
    // group exit lanelets whose end lines share a point (lanes of one road), union–find
    let mut parent: Vec<usize> = (0..ends.len()).collect();
    pub(super) fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    let end_pts = |l: &Lanelet| [l.left.last().copied(), l.right.last().copied()];
    for i in 0..ends.len() {
        for j in i + 1..ends.len() {
            let shares =
                end_pts(ends[i]).iter().flatten().any(|&p| end_pts(ends[j]).iter().flatten().any(|&q| same(p, q)));
            if shares {
                let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                parent[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for i in 0..ends.len() {
        let r = root(&mut parent, i);
        groups.entry(r).or_default().push(i);
    }
    let mut grouped: Vec<(Vec<i64>, Vec<GroundPoint>)> = groups
        .values()
        .map(|members| {
            let mut ids: Vec<i64> = members.iter().map(|&i| ends[i].id).collect();
            ids.sort_unstable();
            let mut pts: Vec<GroundPoint> =
                members.iter().flat_map(|&i| end_pts(ends[i])).flatten().map(|q| q.p).collect();
            // order the end points along the line they lie on (the first lanelet's end line)
            let first = ends[members[0]];
            let (a, b) = match (first.left.last(), first.right.last()) {
                (Some(l), Some(r)) => (l.p, r.p),
                _ => (GroundPoint::new(0.0, 0.0), GroundPoint::new(1.0, 0.0)),
            };
            let key = |p: &GroundPoint| (p.x - a.x) * (b.x - a.x) + (p.y - a.y) * (b.y - a.y);
            pts.sort_by(|p, q| key(p).total_cmp(&key(q)));
            pts.dedup_by(|p, q| p.distance(*q) <= SAME_POINT_M);
            (ids, pts)
        })
        .collect();
    grouped.sort_by_key(|g| g.0.first().copied());
    let mut out = Vec::new();
    let mut report = Vec::new();
    for (k, (ids, pts)) in grouped.into_iter().enumerate() {
        if pts.len() < 2 {
            continue;
        }
        let id = k as u32 + 1;
        let names: Vec<String> = ids.iter().map(i64::to_string).collect();
        let plural = if ids.len() == 1 { "lanelet" } else { "lanelets" };
        out.push(Exit { id, name: Some(format!("{plural} {}", names.join(","))), geometry: ExitGeometry::Line(pts) });
        report.push((id, ids));
    }
    (out, report, dead_ends)
}
