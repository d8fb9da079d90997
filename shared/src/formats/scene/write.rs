//! Writing a scene GeoJSON (atomically), in the form `read` accepts.

use super::*;

/// A JSON string literal.
pub(super) fn json_str(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into())
}

/// A JSON number (the writer validates first, so it is finite; shortest round-trip digits).
pub(super) fn json_num(v: f64) -> String {
    serde_json::to_string(&v).unwrap_or_else(|_| "null".into())
}

/// Positions one per line at `indent`, closing the ring when `close` and it is not closed.
pub(super) fn write_positions(out: &mut String, points: &[GroundPoint], close: bool, indent: &str) {
    let mut all: Vec<GroundPoint> = points.to_vec();
    if close {
        if let (Some(&first), Some(last)) = (points.first(), points.last()) {
            if first != *last {
                all.push(first);
            }
        }
    }
    out.push_str("[\n");
    for (k, p) in all.iter().enumerate() {
        let sep = if k + 1 < all.len() { "," } else { "" };
        let _ = writeln!(out, "{indent}  [{}, {}]{sep}", json_num(p.x), json_num(p.y));
    }
    out.push_str(indent);
    out.push(']');
}

pub(super) fn write_polygon(out: &mut String, p: &Polygon, indent: &str) {
    out.push_str("[\n");
    let inner = format!("{indent}  ");
    let rings: Vec<&Vec<GroundPoint>> = std::iter::once(&p.exterior).chain(&p.holes).collect();
    for (r, ring) in rings.iter().enumerate() {
        out.push_str(&inner);
        write_positions(out, ring, true, &inner);
        out.push_str(if r + 1 < rings.len() { ",\n" } else { "\n" });
    }
    out.push_str(indent);
    out.push(']');
}

/// One feature, without a trailing comma or newline.
pub(super) fn write_feature(out: &mut String, props: &str, geometry: &str, coordinates: &dyn Fn(&mut String, &str)) {
    let _ = write!(
        out,
        "    {{\n      \"type\": \"Feature\",\n      \"properties\": {props},\n      \"geometry\": {{\n        \"type\": \"{geometry}\",\n        \"coordinates\": "
    );
    coordinates(out, "        ");
    out.push_str("\n      }\n    }");
}

fn render(scene: &Scene) -> String {
    let mut out = String::from("{\n  \"type\": \"FeatureCollection\",\n");
    if let Some(name) = &scene.name {
        let _ = writeln!(out, "  \"name\": {},", json_str(name));
    }
    out.push_str("  \"features\": [");
    let mut first = true;
    let mut sep = |out: &mut String| {
        out.push_str(if first { "\n" } else { ",\n" });
        first = false;
    };
    let groups = [("road", &scene.road), ("crosswalk", &scene.crosswalks), ("obstacle", &scene.obstacles)];
    for (kind, polys) in groups {
        for p in polys {
            sep(&mut out);
            write_feature(&mut out, &format!("{{ \"kind\": \"{kind}\" }}"), "Polygon", &|o, i| write_polygon(o, p, i));
        }
    }
    for e in &scene.exits {
        sep(&mut out);
        let mut props = format!("{{ \"kind\": \"exit\", \"id\": {}", e.id);
        if let Some(name) = &e.name {
            let _ = write!(props, ", \"name\": {}", json_str(name));
        }
        props.push_str(" }");
        match &e.geometry {
            ExitGeometry::Line(l) => {
                write_feature(&mut out, &props, "LineString", &|o, i| write_positions(o, l, false, i))
            }
            ExitGeometry::Area(p) => write_feature(&mut out, &props, "Polygon", &|o, i| write_polygon(o, p, i)),
        }
    }
    out.push_str(if first { "]\n}\n" } else { "\n  ]\n}\n" });
    out
}

/// Validate and render a scene as pretty-printed GeoJSON with closed rings (errors are reported
/// against [`MEMORY`]).
pub fn format_scene(scene: &Scene) -> Result<String> {
    scene.validate(Path::new(MEMORY))?;
    Ok(render(scene))
}

/// Validate and write a scene file (through a temporary file renamed into place).
pub fn write_scene(path: &Path, scene: &Scene) -> Result<()> {
    scene.validate(path)?;
    write_text(path, &render(scene))
}
