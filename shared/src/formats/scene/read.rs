//! Reading a scene GeoJSON: every feature checked, errors naming the file, line and feature.

use super::*;

pub(super) type Seg = crate::formats::key_path::Seg<&'static str>;

/// A JSON path such as `features[3].geometry.coordinates[0]`.
#[derive(Debug, Clone, Default)]
pub(super) struct JPath(Vec<Seg>);

impl JPath {
    pub(super) fn key(&self, k: &'static str) -> JPath {
        let mut p = self.clone();
        p.0.push(Seg::Key(k));
        p
    }

    pub(super) fn index(&self, i: usize) -> JPath {
        let mut p = self.clone();
        p.0.push(Seg::Index(i));
        p
    }

    pub(super) fn render(&self) -> String {
        crate::formats::key_path::render(&self.0)
    }
}

/// Finds the line of a JSON path in text that is already known to be valid JSON.
pub(super) struct Scanner<'a> {
    pub(super) b: &'a [u8],
    pub(super) i: usize,
}

impl Scanner<'_> {
    pub(super) fn peek(&self) -> Option<u8> {
        self.b.get(self.i).copied()
    }

    pub(super) fn ws(&mut self) {
        while matches!(self.peek(), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            self.i += 1;
        }
    }

    /// At a `"`: skip the string, returning the raw bytes between the quotes.
    pub(super) fn string(&mut self) -> Option<&[u8]> {
        if self.peek()? != b'"' {
            return None;
        }
        let start = self.i + 1;
        self.i += 1;
        loop {
            match self.peek()? {
                b'\\' => self.i += 2,
                b'"' => {
                    let s = self.b.get(start..self.i)?;
                    self.i += 1;
                    return Some(s);
                }
                _ => self.i += 1,
            }
        }
    }

    /// Skip one value of any kind (iteratively, so nesting depth costs no stack).
    pub(super) fn skip_value(&mut self) -> Option<()> {
        let mut depth = 0usize;
        loop {
            self.ws();
            match self.peek()? {
                b'"' => {
                    self.string()?;
                }
                b'[' | b'{' => {
                    depth += 1;
                    self.i += 1;
                    continue;
                }
                b']' | b'}' => {
                    depth = depth.checked_sub(1)?;
                    self.i += 1;
                }
                b',' | b':' if depth > 0 => {
                    self.i += 1;
                    continue;
                }
                _ => {
                    while !matches!(self.peek(), None | Some(b',' | b']' | b'}' | b' ' | b'\t' | b'\n' | b'\r')) {
                        self.i += 1;
                    }
                }
            }
            if depth == 0 {
                return Some(());
            }
        }
    }

    /// Move to the start of the member/element `seg` of the container at the cursor.
    fn enter(&mut self, seg: &Seg) -> Option<()> {
        self.ws();
        match seg {
            Seg::Key(k) => {
                if self.peek()? != b'{' {
                    return None;
                }
                self.i += 1;
                loop {
                    self.ws();
                    let name = self.string()?;
                    let hit = name == k.as_bytes();
                    self.ws();
                    if self.peek()? != b':' {
                        return None;
                    }
                    self.i += 1;
                    self.ws();
                    if hit {
                        return Some(());
                    }
                    self.skip_value()?;
                    self.ws();
                    if self.peek()? != b',' {
                        return None;
                    }
                    self.i += 1;
                }
            }
            Seg::Index(n) => {
                if self.peek()? != b'[' {
                    return None;
                }
                self.i += 1;
                for _ in 0..*n {
                    self.skip_value()?;
                    self.ws();
                    if self.peek()? != b',' {
                        return None;
                    }
                    self.i += 1;
                }
                self.ws();
                if self.peek()? == b']' {
                    return None;
                }
                Some(())
            }
        }
    }
}

/// The 1-based line where the value at `path` starts, or where its deepest present part starts.
pub(super) fn locate(text: &str, path: &JPath) -> Option<usize> {
    let mut s = Scanner { b: text.as_bytes(), i: 0 };
    let mut best = None;
    for seg in &path.0 {
        if s.enter(seg).is_none() {
            break;
        }
        best = Some(line_at(text, s.i));
    }
    best
}

pub(super) struct Reader<'a> {
    pub(super) text: &'a str,
    pub(super) source: &'a Path,
}

impl Reader<'_> {
    pub(super) fn err(&self, path: &JPath, message: impl Into<String>) -> FormatError {
        let field = path.render();
        FormatError {
            location: Location {
                file: self.source.to_path_buf(),
                line: locate(self.text, path).or(Some(1)),
                field: if field.is_empty() { None } else { Some(field) },
            },
            message: message.into(),
        }
    }

    pub(super) fn object<'v>(&self, v: &'v Value, path: &JPath, what: &str) -> Result<&'v Map<String, Value>> {
        v.as_object().ok_or_else(|| self.err(path, format!("{what} must be a JSON object, got {}", type_name(v))))
    }

    pub(super) fn member<'v>(&self, obj: &'v Map<String, Value>, path: &JPath, key: &'static str) -> Result<&'v Value> {
        match obj.get(key) {
            Some(v) => Ok(v),
            None => Err(self.err(&path.key(key), format!("missing member `{key}`"))),
        }
    }

    pub(super) fn optional_string(
        &self,
        obj: &Map<String, Value>,
        path: &JPath,
        key: &'static str,
    ) -> Result<Option<String>> {
        match obj.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.clone())),
            Some(v) => Err(self.err(&path.key(key), format!("must be a string, got {}", type_name(v)))),
        }
    }

    pub(super) fn array<'v>(&self, v: &'v Value, path: &JPath, what: &str) -> Result<&'v Vec<Value>> {
        v.as_array().ok_or_else(|| self.err(path, format!("{what} must be an array, got {}", type_name(v))))
    }

    pub(super) fn position(&self, v: &Value, path: &JPath) -> Result<GroundPoint> {
        let a = self.array(v, path, "a position")?;
        if a.len() != 2 && a.len() != 3 {
            return Err(self.err(path, format!("a position must be [x, y] (or [x, y, z]), got {} numbers", a.len())));
        }
        let mut xy = [0.0; 2];
        for (k, slot) in xy.iter_mut().enumerate() {
            let p = path.index(k);
            let x = a.get(k).and_then(Value::as_f64).ok_or_else(|| self.err(&p, "not a number"))?;
            if !x.is_finite() {
                return Err(self.err(&p, format!("not finite: {x}")));
            }
            *slot = x;
        }
        if let Some(z) = a.get(2) {
            if !z.is_number() {
                return Err(self.err(&path.index(2), "not a number"));
            }
        }
        Ok(GroundPoint::new(xy[0], xy[1]))
    }

    pub(super) fn positions(&self, v: &Value, path: &JPath) -> Result<Vec<GroundPoint>> {
        let a = self.array(v, path, "coordinates")?;
        a.iter().enumerate().map(|(j, p)| self.position(p, &path.index(j))).collect()
    }

    /// A ring, normalised to open form and checked.
    pub(super) fn ring(&self, v: &Value, path: &JPath) -> Result<Vec<GroundPoint>> {
        let mut ring = self.positions(v, path)?;
        check_ring(&ring, "").map_err(|(_, m)| self.err(path, m))?;
        if ring.len() >= 2 && ring.first() == ring.last() {
            ring.pop();
        }
        Ok(ring)
    }

    /// Polygon coordinates: an array of rings, exterior first.
    pub(super) fn polygon(&self, v: &Value, path: &JPath) -> Result<Polygon> {
        let rings = self.array(v, path, "polygon coordinates")?;
        if rings.is_empty() {
            return Err(self.err(path, "a polygon needs an exterior ring"));
        }
        let mut out = Polygon::default();
        for (r, ring) in rings.iter().enumerate() {
            let ring = self.ring(ring, &path.index(r))?;
            if r == 0 {
                out.exterior = ring;
            } else {
                out.holes.push(ring);
            }
        }
        Ok(out)
    }

    /// The geometry type and coordinates of a feature.
    pub(super) fn geometry<'v>(
        &self,
        feature: &'v Map<String, Value>,
        path: &JPath,
    ) -> Result<(&'v str, &'v Value, JPath)> {
        let gpath = path.key("geometry");
        let g = match feature.get("geometry") {
            None | Some(Value::Null) => return Err(self.err(&gpath, "the feature has no geometry")),
            Some(g) => self.object(g, &gpath, "a geometry")?,
        };
        let tpath = gpath.key("type");
        let kind = match self.member(g, &gpath, "type")? {
            Value::String(s) => s.as_str(),
            v => return Err(self.err(&tpath, format!("must be a string, got {}", type_name(v)))),
        };
        let cpath = gpath.key("coordinates");
        let coords = self.member(g, &gpath, "coordinates").map_err(|e| {
            if kind == "GeometryCollection" {
                self.err(&tpath, "a GeometryCollection is not supported; use MultiPolygon or separate features")
            } else {
                e
            }
        })?;
        Ok((kind, coords, cpath))
    }

    /// The polygons of a road, crosswalk or obstacle feature.
    pub(super) fn areas(&self, feature: &Map<String, Value>, path: &JPath, kind: &str) -> Result<Vec<Polygon>> {
        let (gtype, coords, cpath) = self.geometry(feature, path)?;
        match gtype {
            "Polygon" => Ok(vec![self.polygon(coords, &cpath)?]),
            "MultiPolygon" => {
                let polys = self.array(coords, &cpath, "MultiPolygon coordinates")?;
                polys.iter().enumerate().map(|(k, p)| self.polygon(p, &cpath.index(k))).collect()
            }
            other => Err(self.err(
                &path.key("geometry").key("type"),
                format!("a {kind} must be a Polygon or MultiPolygon, got {other:?}"),
            )),
        }
    }

    pub(super) fn exit(&self, feature: &Map<String, Value>, props: &Map<String, Value>, path: &JPath) -> Result<Exit> {
        let ppath = path.key("properties");
        let idpath = ppath.key("id");
        let id = match props.get("id") {
            None | Some(Value::Null) => return Err(self.err(&idpath, "an exit needs an integer `id`")),
            Some(v) => v.as_u64().and_then(|i| u32::try_from(i).ok()).ok_or_else(|| {
                self.err(&idpath, format!("an exit id must be an integer in 0..=4294967295, got {v}"))
            })?,
        };
        let name = self.optional_string(props, &ppath, "name")?;
        let (gtype, coords, cpath) = self.geometry(feature, path)?;
        let geometry = match gtype {
            "LineString" => {
                let line = self.positions(coords, &cpath)?;
                check_line(&line, "").map_err(|(_, m)| self.err(&cpath, m))?;
                ExitGeometry::Line(line)
            }
            "Polygon" => ExitGeometry::Area(self.polygon(coords, &cpath)?),
            other => {
                return Err(self.err(
                    &path.key("geometry").key("type"),
                    format!("an exit must be a LineString or Polygon, got {other:?}"),
                ))
            }
        };
        Ok(Exit { id, name, geometry })
    }

    pub(super) fn scene(&self, root: &Value) -> Result<Scene> {
        let top = JPath::default();
        let obj = self.object(root, &top, "a GeoJSON file")?;
        match self.member(obj, &top, "type")? {
            Value::String(s) if s == "FeatureCollection" => {}
            v => return Err(self.err(&top.key("type"), format!("expected \"FeatureCollection\", got {v}"))),
        }
        let mut scene = Scene { name: self.optional_string(obj, &top, "name")?, ..Scene::default() };
        let fpath = top.key("features");
        let features = self.array(self.member(obj, &top, "features")?, &fpath, "`features`")?;
        let mut ids: HashMap<u32, usize> = HashMap::new();
        for (i, f) in features.iter().enumerate() {
            let path = fpath.index(i);
            let feature = self.object(f, &path, "a feature")?;
            match self.member(feature, &path, "type")? {
                Value::String(s) if s == "Feature" => {}
                v => return Err(self.err(&path.key("type"), format!("expected \"Feature\", got {v}"))),
            }
            let ppath = path.key("properties");
            let props = match feature.get("properties") {
                None | Some(Value::Null) => {
                    return Err(self.err(&ppath.key("kind"), "the feature has no `properties.kind`"))
                }
                Some(p) => self.object(p, &ppath, "`properties`")?,
            };
            let kpath = ppath.key("kind");
            let kind = match self.member(props, &ppath, "kind")? {
                Value::String(s) => s.as_str(),
                v => return Err(self.err(&kpath, format!("must be a string, got {}", type_name(v)))),
            };
            match kind {
                "road" | "crosswalk" | "obstacle" => {
                    self.optional_string(props, &ppath, "name")?;
                    let polys = self.areas(feature, &path, kind)?;
                    let dest = match kind {
                        "road" => &mut scene.road,
                        "crosswalk" => &mut scene.crosswalks,
                        _ => &mut scene.obstacles,
                    };
                    dest.extend(polys);
                }
                "exit" => {
                    let exit = self.exit(feature, props, &path)?;
                    if let Some(first) = ids.insert(exit.id, i) {
                        return Err(self.err(
                            &ppath.key("id"),
                            format!("exit id {} is already used by features[{first}]", exit.id),
                        ));
                    }
                    scene.exits.push(exit);
                }
                other => {
                    return Err(self.err(
                        &kpath,
                        format!("unknown kind {other:?} (expected one of road, crosswalk, exit, obstacle)"),
                    ))
                }
            }
        }
        if scene.road.is_empty() {
            return Err(self.err(&fpath, "the scene has no road feature (properties.kind = \"road\")"));
        }
        Ok(scene)
    }
}

pub(super) fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Parse scene GeoJSON text; errors name `source`, the line and the JSON path of the value.
pub fn parse_scene(text: &str, source: &Path) -> Result<Scene> {
    let text = strip_bom(text);
    let root: Value = serde_json::from_str(text).map_err(|e| {
        let msg = e.to_string();
        let msg = match msg.rfind(" at line ") {
            Some(k) => msg.get(..k).unwrap_or(&msg).to_string(),
            None => msg,
        };
        let message = format!("invalid JSON: {msg} (column {})", e.column());
        if e.line() == 0 {
            FormatError::file(source, message)
        } else {
            FormatError::line(source, e.line(), message)
        }
    })?;
    Reader { text, source }.scene(&root)
}

/// Read and validate a scene file.
pub fn read_scene(path: &Path) -> Result<Scene> {
    let text = read_text(path)?;
    parse_scene(&text, path)
}
