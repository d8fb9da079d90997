//! The report's PNG figures, drawn with plotters' bitmap backend: curves over epochs with a band,
//! bar panels with error bars, and top-down traces on the scene map.
//!
//! Text needs the system font (Debian's `fonts-dejavu-core`, see [`crate::calibrate::map`]);
//! without it the figures are drawn without text, as the other PNGs of the trainer are.

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;
use vibe_shared::formats::scene::{ExitGeometry, Polygon as ScenePolygon, Scene};
use vibe_shared::{RoadUserClass, TrajectoryPoint};

/// The colour of an algorithm in every figure (BC grey, GAIL blue, PS-GAIL orange, Horizon GAIL
/// red, the data black; others from a fixed palette by name).
pub fn colour(algorithm: &str) -> RGBColor {
    match algorithm {
        "bc" => RGBColor(110, 110, 110),
        "gail" => RGBColor(31, 119, 180),
        "ps-gail" => RGBColor(255, 127, 14),
        "horizon-gail" => RGBColor(214, 39, 40),
        "data" | "expert" => RGBColor(0, 0, 0),
        other => {
            const PALETTE: [RGBColor; 4] =
                [RGBColor(44, 160, 44), RGBColor(148, 103, 189), RGBColor(140, 86, 75), RGBColor(23, 190, 207)];
            let h = other.bytes().fold(7u32, |h, b| h.wrapping_mul(31).wrapping_add(b as u32));
            PALETTE[h as usize % PALETTE.len()]
        }
    }
}

fn err(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> anyhow::Error + '_ {
    move |e| anyhow!("drawing {}: {e}", path.display())
}

/// One line with its band: (x, mean, band low, band high) per point.
#[derive(Debug, Clone)]
pub struct Band {
    /// Legend label.
    pub label: String,
    /// Line and band colour.
    pub colour: RGBColor,
    /// (x, mean, low, high), x increasing.
    pub points: Vec<(f64, f64, f64, f64)>,
}

fn range(lo: f64, hi: f64) -> (f64, f64) {
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        let pad = lo.abs().max(1.0) * 0.05;
        return (lo - pad, hi + pad);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Draws curves with bands (one per [`Band`]) into a PNG of 640 × 400 pixels.
pub fn draw_curves(path: &Path, title: &str, x_desc: &str, y_desc: &str, bands: &[Band]) -> Result<()> {
    let e = err(path);
    let text = crate::calibrate::map::font_available();
    let pts = bands.iter().flat_map(|b| b.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, m, lo, hi) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(lo).min(m);
        y1 = y1.max(hi).max(m);
    }
    let (x0, x1) = if x1 > x0 { (x0, x1) } else { (x0 - 0.5, x0 + 0.5) };
    let (x0, x1) = if x0.is_finite() { (x0, x1) } else { (0.0, 1.0) };
    let (y0, y1) = range(y0, y1);
    let root = BitMapBackend::new(path, (640, 400)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let mut b = ChartBuilder::on(&root);
    b.margin(12);
    if text {
        b.caption(title, ("sans-serif", 18)).x_label_area_size(35).y_label_area_size(60);
    }
    let mut chart = b.build_cartesian_2d(x0..x1, y0..y1).map_err(|x| e(&x))?;
    if text {
        chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw().map_err(|x| e(&x))?;
    }
    for band in bands {
        if band.points.len() > 1 {
            let mut poly: Vec<(f64, f64)> = band.points.iter().map(|p| (p.0, p.3)).collect();
            poly.extend(band.points.iter().rev().map(|p| (p.0, p.2)));
            chart
                .draw_series(std::iter::once(Polygon::new(poly, band.colour.mix(0.18).filled())))
                .map_err(|x| e(&x))?;
        } else {
            for p in &band.points {
                chart
                    .draw_series(std::iter::once(PathElement::new(vec![(p.0, p.2), (p.0, p.3)], band.colour.mix(0.4))))
                    .map_err(|x| e(&x))?;
            }
        }
    }
    for band in bands {
        let c = band.colour;
        if band.points.len() == 1 {
            chart.draw_series(band.points.iter().map(|p| Circle::new((p.0, p.1), 3, c.filled()))).map_err(|x| e(&x))?;
        }
        chart
            .draw_series(LineSeries::new(band.points.iter().map(|p| (p.0, p.1)), c.stroke_width(2)))
            .map_err(|x| e(&x))?
            .label(band.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    if text && !bands.is_empty() {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// One bar: a value with an error bar from `lo` to `hi`.
#[derive(Debug, Clone)]
pub struct Bar {
    /// Label under the bar (the algorithm).
    pub label: String,
    /// Colour.
    pub colour: RGBColor,
    /// Height; `None` draws no bar (the value is undefined), the label stays.
    pub value: Option<f64>,
    /// Error bar, low and high end.
    pub err: Option<(f64, f64)>,
}

/// A panel of bars with an optional reference line (e.g. the real-data floor).
#[derive(Debug, Clone)]
pub struct BarPanel {
    /// Title of the panel.
    pub title: String,
    /// The bars, left to right.
    pub bars: Vec<Bar>,
    /// A horizontal reference line and its label.
    pub reference: Option<(f64, String)>,
}

/// Draws bar panels in a grid (up to 4 columns, 340 × 300 pixels each) into one PNG.
pub fn draw_bars(path: &Path, panels: &[BarPanel]) -> Result<()> {
    let e = err(path);
    let text = crate::calibrate::map::font_available();
    let cols = panels.len().clamp(1, 4);
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (340 * cols as u32, 300 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    for (area, p) in root.split_evenly((rows, cols)).iter().zip(panels) {
        bar_panel(area, p, text).map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

fn bar_panel(area: &DrawingArea<BitMapBackend<'_>, Shift>, p: &BarPanel, text: bool) -> Result<()> {
    let n = p.bars.len().max(1) as i32;
    let mut lo = 0.0f64;
    let mut hi = 0.0f64;
    for b in &p.bars {
        for v in b.value.into_iter().chain(b.err.into_iter().flat_map(|(a, c)| [a, c])) {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if let Some((r, _)) = p.reference {
        if r.is_finite() {
            lo = lo.min(r);
            hi = hi.max(r);
        }
    }
    let (lo, hi) = if hi - lo < 1e-12 { (lo, lo + 1.0) } else { (lo, hi + 0.2 * (hi - lo)) };
    let e = |x: &dyn std::fmt::Display| anyhow!("{x}");
    let mut b = ChartBuilder::on(area);
    b.margin(10);
    if text {
        b.caption(&p.title, ("sans-serif", 15)).x_label_area_size(28).y_label_area_size(50);
    }
    let mut chart = b.build_cartesian_2d((0..n - 1).into_segmented(), lo..hi).map_err(|x| e(&x))?;
    if text {
        let labels: Vec<String> = p.bars.iter().map(|b| b.label.clone()).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(labels.len().max(1))
            .x_label_formatter(&|v| match v {
                SegmentValue::CenterOf(i) => labels.get(*i as usize).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .x_label_style(("sans-serif", 12))
            .draw()
            .map_err(|x| e(&x))?;
    }
    for (i, bar) in p.bars.iter().enumerate() {
        let i = i as i32;
        if let Some(v) = bar.value.filter(|v| v.is_finite()) {
            let right = if i + 1 < n { SegmentValue::Exact(i + 1) } else { SegmentValue::Last };
            let mut r = Rectangle::new([(SegmentValue::Exact(i), 0.0), (right, v)], bar.colour.mix(0.75).filled());
            r.set_margin(0, 0, 8, 8);
            chart.draw_series(std::iter::once(r)).map_err(|x| e(&x))?;
        }
        if let Some((a, c)) = bar.err.filter(|(a, c)| a.is_finite() && c.is_finite()) {
            let x = SegmentValue::CenterOf(i);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x.clone(), a), (x.clone(), c)],
                    BLACK.stroke_width(2),
                )))
                .map_err(|x| e(&x))?;
            for y in [a, c] {
                let cap =
                    EmptyElement::at((x.clone(), y)) + PathElement::new(vec![(-6, 0), (6, 0)], BLACK.stroke_width(2));
                chart.draw_series(std::iter::once(cap)).map_err(|x| e(&x))?;
            }
        }
    }
    if let Some((r, label)) = &p.reference {
        if r.is_finite() {
            let line = vec![(SegmentValue::Exact(0), *r), (SegmentValue::Last, *r)];
            chart
                .draw_series(std::iter::once(PathElement::new(line, RGBColor(0, 150, 0).stroke_width(2))))
                .map_err(|x| e(&x))?;
            if text {
                // In the headroom above the bars, at the right.
                let (w, _) = area.dim_in_pixel();
                let font = ("sans-serif", 12).into_font().color(&RGBColor(0, 120, 0));
                area.draw(&Text::new(format!("— {label} {r:.3}"), (w as i32 - 175, 42), font)).map_err(|x| e(&x))?;
            }
        }
    }
    if text && !p.bars.iter().any(|b| b.value.is_some_and(f64::is_finite)) {
        let (w, h) = area.dim_in_pixel();
        let font = ("sans-serif", 14).into_font().color(&RGBColor(120, 120, 120));
        area.draw(&Text::new("no defined values", (w as i32 / 2 - 60, h as i32 / 2), font)).map_err(|x| e(&x))?;
    }
    Ok(())
}

/// One panel of the trace figure: a title and the trajectories drawn in it.
#[derive(Debug, Clone)]
pub struct TracePanel {
    /// Title (e.g. "data" or the algorithm).
    pub title: String,
    /// Colour of the title's marker (the algorithm's colour).
    pub colour: RGBColor,
    /// The points (any order; grouped by track and sorted by frame when drawn).
    pub points: Vec<TrajectoryPoint>,
}

fn track_colour(id: u32) -> RGBColor {
    // A spread of hues so neighbouring tracks differ.
    let h = (id.wrapping_mul(2_654_435_761) >> 8) as f64 / (1u32 << 24) as f64;
    let (r, g, b) = hsv(h, 0.75, 0.8);
    RGBColor((r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8)
}

fn hsv(h: f64, s: f64, v: f64) -> (f64, f64, f64) {
    let i = (h * 6.0).floor();
    let f = h * 6.0 - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - f * s), v * (1.0 - (1.0 - f) * s));
    match (i as i64).rem_euclid(6) {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    }
}

fn ring(points: &[vibe_shared::GroundPoint]) -> Vec<(f64, f64)> {
    points.iter().map(|p| (p.x, p.y)).collect()
}

/// The square extent the traces are drawn in: the scene's bounds (else the points'), 5 % margin.
fn extent(scene: Option<&Scene>, panels: &[TracePanel]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    if let Some(b) = scene.and_then(Scene::bounds) {
        (x0, x1, y0, y1) = (b.min.x, b.max.x, b.min.y, b.max.y);
    } else {
        for p in panels.iter().flat_map(|p| &p.points).filter(|p| p.x.is_finite() && p.y.is_finite()) {
            x0 = x0.min(p.x);
            x1 = x1.max(p.x);
            y0 = y0.min(p.y);
            y1 = y1.max(p.y);
        }
    }
    if !x0.is_finite() {
        return (-1.0, 1.0, -1.0, 1.0);
    }
    let half = 0.525 * (x1 - x0).max(y1 - y0).max(1.0);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    (cx - half, cx + half, cy - half, cy + half)
}

/// Draws the trace figure: one square panel (480 × 480 pixels) per [`TracePanel`], up to three
/// per row, each with the scene's road (grey), crosswalks (yellow), obstacles (dark grey) and
/// exits (green) under the tracks: vehicles in a colour per track, pedestrians and cyclists thin
/// and dark.
pub fn draw_traces(path: &Path, scene: Option<&Scene>, panels: &[TracePanel]) -> Result<()> {
    let e = err(path);
    let text = crate::calibrate::map::font_available();
    let cols = panels.len().clamp(1, 3);
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (480 * cols as u32, 480 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (x0, x1, y0, y1) = extent(scene, panels);
    for (area, panel) in root.split_evenly((rows, cols)).iter().zip(panels) {
        trace_panel(area, scene, panel, (x0, x1, y0, y1), text).map_err(|x| e(&x))?;
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

fn trace_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    scene: Option<&Scene>,
    panel: &TracePanel,
    (x0, x1, y0, y1): (f64, f64, f64, f64),
    text: bool,
) -> Result<()> {
    let e = |x: &dyn std::fmt::Display| anyhow!("{x}");
    let mut tracks: BTreeMap<u32, Vec<&TrajectoryPoint>> = BTreeMap::new();
    for p in panel.points.iter().filter(|p| p.x.is_finite() && p.y.is_finite()) {
        tracks.entry(p.track_id).or_default().push(p);
    }
    let vehicles = tracks.values().filter(|t| is_vehicle(t[0].agent_type)).count();
    let mut b = ChartBuilder::on(area);
    b.margin(8);
    if text {
        b.caption(
            format!("{} ({} vehicles, {} others)", panel.title, vehicles, tracks.len() - vehicles),
            ("sans-serif", 16).into_font().color(&panel.colour),
        )
        .x_label_area_size(35)
        .y_label_area_size(35);
    }
    let mut chart = b.build_cartesian_2d(x0..x1, y0..y1).map_err(|x| e(&x))?;
    if let Some(s) = scene {
        let fill = |poly: &ScenePolygon, c: RGBColor| -> Vec<Polygon<(f64, f64)>> {
            let mut v = vec![Polygon::new(ring(&poly.exterior), c.filled())];
            v.extend(poly.holes.iter().map(|h| Polygon::new(ring(h), WHITE.filled())));
            v
        };
        for p in &s.road {
            chart.draw_series(fill(p, RGBColor(215, 215, 215))).map_err(|x| e(&x))?;
        }
        for p in &s.crosswalks {
            chart.draw_series(fill(p, RGBColor(245, 225, 150))).map_err(|x| e(&x))?;
        }
        for p in &s.obstacles {
            chart.draw_series(fill(p, RGBColor(160, 160, 160))).map_err(|x| e(&x))?;
        }
        for x in &s.exits {
            let line = match &x.geometry {
                ExitGeometry::Line(l) => ring(l),
                ExitGeometry::Area(a) => {
                    let mut r = ring(&a.exterior);
                    r.extend(r.first().copied());
                    r
                }
            };
            chart
                .draw_series(std::iter::once(PathElement::new(line, RGBColor(0, 140, 0).stroke_width(2))))
                .map_err(|x| e(&x))?;
        }
    }
    if text {
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .light_line_style(TRANSPARENT)
            .bold_line_style(BLACK.mix(0.08))
            .draw()
            .map_err(|x| e(&x))?;
    }
    for (id, mut t) in tracks {
        t.sort_by_key(|p| p.frame_id);
        let vehicle = is_vehicle(t[0].agent_type);
        let style = if vehicle {
            track_colour(id).mix(0.85).stroke_width(2)
        } else {
            RGBColor(60, 60, 60).mix(0.5).stroke_width(1)
        };
        // A gap of more than a second of frames starts a new segment.
        let mut seg: Vec<(f64, f64)> = Vec::new();
        let mut last: Option<u32> = None;
        for p in t {
            if last.is_some_and(|f| p.frame_id > f + 15) && seg.len() > 1 {
                chart
                    .draw_series(std::iter::once(PathElement::new(std::mem::take(&mut seg), style)))
                    .map_err(|x| e(&x))?;
            }
            if last.is_some_and(|f| p.frame_id > f + 15) {
                seg.clear();
            }
            seg.push((p.x, p.y));
            last = Some(p.frame_id);
        }
        if seg.len() > 1 {
            chart.draw_series(std::iter::once(PathElement::new(seg, style))).map_err(|x| e(&x))?;
        }
    }
    Ok(())
}

fn is_vehicle(c: RoadUserClass) -> bool {
    matches!(c, RoadUserClass::Car | RoadUserClass::Bus | RoadUserClass::Truck)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_are_fixed_for_the_paper_algorithms_and_stable_for_others() {
        assert_eq!(colour("horizon-gail"), RGBColor(214, 39, 40));
        assert_eq!(colour("zero"), colour("zero"));
        assert_ne!(track_colour(1), track_colour(2));
        let (a, b, c, d) = extent(None, &[]);
        assert!(a < b && c < d);
    }
}
