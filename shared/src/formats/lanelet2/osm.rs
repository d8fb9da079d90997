//! The OSM XML document: nodes, ways and relations with their tags and source lines.

use super::*;

#[derive(Debug)]
pub(super) struct OsmNode {
    pub(super) line: usize,
    pub(super) lat: Option<f64>,
    pub(super) lon: Option<f64>,
    pub(super) local: Option<(f64, f64)>,
}

#[derive(Debug)]
pub(super) struct OsmWay {
    pub(super) line: usize,
    pub(super) nodes: Vec<i64>,
    /// The line of each `nd`.
    pub(super) nd_lines: Vec<usize>,
    pub(super) tags: BTreeMap<String, String>,
}

#[derive(Debug)]
pub(super) struct OsmMember {
    pub(super) line: usize,
    pub(super) kind: String,
    pub(super) id: i64,
    pub(super) role: String,
}

#[derive(Debug)]
pub(super) struct OsmRelation {
    pub(super) line: usize,
    pub(super) members: Vec<OsmMember>,
    pub(super) tags: BTreeMap<String, String>,
}

#[derive(Debug, Default)]
pub(super) struct OsmMap {
    pub(super) nodes: BTreeMap<i64, OsmNode>,
    pub(super) ways: BTreeMap<i64, OsmWay>,
    pub(super) relations: BTreeMap<i64, OsmRelation>,
}

pub(super) fn line_of(doc: &roxmltree::Document<'_>, node: roxmltree::Node<'_, '_>) -> usize {
    doc.text_pos_at(node.range().start).row as usize
}

pub(super) fn tags_of(el: roxmltree::Node<'_, '_>) -> BTreeMap<String, String> {
    let mut tags = BTreeMap::new();
    for t in el.children().filter(|c| c.has_tag_name("tag")) {
        if let (Some(k), Some(v)) = (t.attribute("k"), t.attribute("v")) {
            tags.insert(k.to_string(), v.to_string());
        }
    }
    tags
}

pub(super) fn parse_id(source: &Path, line: usize, what: &str, text: Option<&str>) -> Result<i64> {
    let t = text.ok_or_else(|| FormatError::field(source, line, format!("{what} id"), "missing attribute `id`"))?;
    t.trim()
        .parse::<i64>()
        .map_err(|_| FormatError::field(source, line, format!("{what} id"), format!("not an integer id: {t:?}")))
}

pub(super) fn parse_number(source: &Path, line: usize, field: String, text: &str) -> Result<f64> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(FormatError::field(source, line, field, format!("not a finite number: {text:?}"))),
    }
}

impl OsmMap {
    pub(super) fn parse(text: &str, source: &Path) -> Result<Self> {
        let text = crate::formats::text::strip_bom(text);
        let doc = roxmltree::Document::parse(text)
            .map_err(|e| FormatError::line(source, e.pos().row as usize, format!("invalid XML: {e}")))?;
        let root = doc.root_element();
        if !root.has_tag_name("osm") {
            return Err(FormatError::line(
                source,
                line_of(&doc, root),
                format!("root element is <{}>, expected <osm>", root.tag_name().name()),
            ));
        }
        let mut map = OsmMap::default();
        for el in root.children().filter(roxmltree::Node::is_element) {
            let line = line_of(&doc, el);
            match el.tag_name().name() {
                "node" => {
                    let id = parse_id(source, line, "node", el.attribute("id"))?;
                    let coord = |name: &str, range: f64| -> Result<Option<f64>> {
                        let Some(t) = el.attribute(name) else { return Ok(None) };
                        let v = parse_number(source, line, format!("node {id} {name}"), t)?;
                        if v.abs() > range {
                            return Err(FormatError::field(
                                source,
                                line,
                                format!("node {id} {name}"),
                                format!("{v} is outside -{range}..{range}"),
                            ));
                        }
                        Ok(Some(v))
                    };
                    let (lat, lon) = (coord("lat", 90.0)?, coord("lon", 180.0)?);
                    let tags = tags_of(el);
                    let local = match (tags.get("local_x"), tags.get("local_y")) {
                        (Some(x), Some(y)) => Some((
                            parse_number(source, line, format!("node {id} local_x"), x)?,
                            parse_number(source, line, format!("node {id} local_y"), y)?,
                        )),
                        _ => None,
                    };
                    let node = OsmNode { line, lat, lon, local };
                    if let Some(first) = map.nodes.insert(id, node) {
                        return Err(duplicate(source, line, "node", id, first.line));
                    }
                }
                "way" => {
                    let id = parse_id(source, line, "way", el.attribute("id"))?;
                    let mut nodes = Vec::new();
                    for nd in el.children().filter(|c| c.has_tag_name("nd")) {
                        let l = line_of(&doc, nd);
                        let r = nd.attribute("ref").ok_or_else(|| {
                            FormatError::field(source, l, format!("way {id} nd"), "missing attribute `ref`")
                        })?;
                        let r = r.trim().parse::<i64>().map_err(|_| {
                            FormatError::field(source, l, format!("way {id} nd"), format!("not an integer ref: {r:?}"))
                        })?;
                        nodes.push((r, l));
                    }
                    let (nodes, nd_lines) = nodes.into_iter().unzip();
                    let way = OsmWay { line, nodes, nd_lines, tags: tags_of(el) };
                    if let Some(first) = map.ways.insert(id, way) {
                        return Err(duplicate(source, line, "way", id, first.line));
                    }
                }
                "relation" => {
                    let id = parse_id(source, line, "relation", el.attribute("id"))?;
                    let mut members = Vec::new();
                    for m in el.children().filter(|c| c.has_tag_name("member")) {
                        let l = line_of(&doc, m);
                        let field = || format!("relation {id} member");
                        let r = m
                            .attribute("ref")
                            .ok_or_else(|| FormatError::field(source, l, field(), "missing attribute `ref`"))?;
                        let r = r.trim().parse::<i64>().map_err(|_| {
                            FormatError::field(source, l, field(), format!("not an integer ref: {r:?}"))
                        })?;
                        members.push(OsmMember {
                            line: l,
                            kind: m.attribute("type").unwrap_or("").to_string(),
                            id: r,
                            role: m.attribute("role").unwrap_or("").to_string(),
                        });
                    }
                    let rel = OsmRelation { line, members, tags: tags_of(el) };
                    if let Some(first) = map.relations.insert(id, rel) {
                        return Err(duplicate(source, line, "relation", id, first.line));
                    }
                }
                _ => {} // bounds, meta and other elements carry nothing for the scene
            }
        }
        map.check_refs(source)?;
        Ok(map)
    }

    /// Every way's node references must exist (checked once every node is read: OSM puts the
    /// nodes first, but does not have to).
    pub(super) fn check_refs(&self, source: &Path) -> Result<()> {
        for (way_id, way) in &self.ways {
            for (r, line) in way.nodes.iter().zip(&way.nd_lines) {
                if !self.nodes.contains_key(r) {
                    let field = format!("way {way_id} nd");
                    return Err(FormatError::field(source, *line, field, format!("node {r} does not exist")));
                }
            }
        }
        Ok(())
    }
}

pub(super) fn duplicate(source: &Path, line: usize, kind: &str, id: i64, first: usize) -> FormatError {
    FormatError::field(
        source,
        line,
        format!("{kind} {id} id"),
        format!("duplicate {kind} id {id}: also on line {first}"),
    )
}
