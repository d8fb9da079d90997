//! The calibration's map-frame PNG: a heat map of the expected ground error (where is this
//! calibration weak?), the landmarks at their map positions, and where their image points land
//! under the solved camera (a line from one to the other; rejected landmarks in orange).
//!
//! Text is drawn with plotters' `ab_glyph` backend from a TrueType file of the system (Debian's
//! `fonts-dejavu-core`); without one the picture is drawn without text.

use super::landed;
use anyhow::{anyhow, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;
use vibe_calib::{Calibration, Suggestion};
use vibe_shared::formats::landmarks::Landmark;
use vibe_shared::GroundPoint;

/// Where the font is looked for, in order.
pub const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Pixel noise assumed for a detection when drawing the expected ground error, pixels (1σ).
pub const HEAT_PIXEL_SIGMA: f64 = 1.0;

/// Registers the system font with plotters once; whether text can be drawn.
pub fn font_available() -> bool {
    static FONT: OnceLock<bool> = OnceLock::new();
    *FONT.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                // plotters keeps the font for the life of the process.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// Colour of an expected error `e` on a scale up to `max` (green → yellow → red).
fn ramp(e: f64, max: f64) -> RGBColor {
    let t = (e / max).clamp(0.0, 1.0);
    let (r, g) = if t < 0.5 { (2.0 * t, 1.0) } else { (1.0, 2.0 - 2.0 * t) };
    RGBColor((255.0 * r) as u8, (200.0 * g) as u8, 60)
}

/// Draws the map PNG of a calibration to `path` (900×700 pixels), with the advisor's suggested
/// landmarks (if any) as numbered green stars.
pub fn draw(path: &Path, lms: &[Landmark], cal: &Calibration, suggested: &[Suggestion]) -> Result<()> {
    let text = font_available();
    let err = |e: &dyn std::fmt::Display| anyhow!("{e}");
    // Extent: map positions and landed points, 25 % margin.
    let mut pts: Vec<GroundPoint> = lms.iter().map(|l| l.ground).collect();
    pts.extend(lms.iter().filter_map(|l| landed(cal, l)).filter(|g| lms.iter().any(|l| l.ground.distance(*g) < 50.0)));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in &pts {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    }
    let span = (x1 - x0).max(y1 - y0).max(1.0);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let half = 0.625 * span;
    let (x0, x1, y0, y1) = (cx - half, cx + half, cy - half, cy + half);

    let root = BitMapBackend::new(path, (900, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (main, legend) = root.split_horizontally(720);
    let mut b = ChartBuilder::on(&main);
    b.margin(12);
    if text {
        b.caption("calibration: map frame (m)", ("sans-serif", 20)).x_label_area_size(30).y_label_area_size(40);
    }
    let mut chart = b.build_cartesian_2d(x0..x1, y0..y1).map_err(|e| err(&e))?;

    // Heat map of the expected ground error, cells that the camera sees.
    let n = 70;
    let d = (x1 - x0) / n as f64;
    let mut cells = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let g = GroundPoint::new(x0 + (i as f64 + 0.5) * d, y0 + (j as f64 + 0.5) * d);
            let visible = cal.camera.project_ground(g, 0.0).ok().filter(|p| {
                p.u >= 0.0
                    && p.v >= 0.0
                    && p.u <= cal.camera.image.width as f64
                    && p.v <= cal.camera.image.height as f64
            });
            let e = visible.and_then(|_| cal.expected_ground_error(g, HEAT_PIXEL_SIGMA));
            cells.push((x0 + i as f64 * d, y0 + j as f64 * d, e));
        }
    }
    let mut seen: Vec<f64> = cells.iter().filter_map(|c| c.2).collect();
    seen.sort_by(|a, b| a.total_cmp(b));
    let max = seen.get(seen.len().saturating_sub(1) * 9 / 10).copied().unwrap_or(1.0).max(0.05);
    chart
        .draw_series(cells.iter().map(|&(x, y, e)| {
            let colour = match e {
                Some(e) => ramp(e, max).filled(),
                None => RGBColor(225, 225, 225).filled(),
            };
            Rectangle::new([(x, y), (x + d, y + d)], colour)
        }))
        .map_err(|e| err(&e))?;
    if text {
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .light_line_style(TRANSPARENT)
            .draw()
            .map_err(|e| err(&e))?;
    }

    // Landmarks, and where their image points land (line from map position to landed point).
    for (l, r) in lms.iter().zip(&cal.residuals) {
        let colour = if r.inlier { BLUE } else { RGBColor(255, 140, 0) };
        if let Some(g) = landed(cal, l) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(l.ground.x, l.ground.y), (g.x, g.y)],
                    colour.stroke_width(2),
                )))
                .map_err(|e| err(&e))?;
            chart.draw_series(std::iter::once(Cross::new((g.x, g.y), 5, RED.stroke_width(2)))).map_err(|e| err(&e))?;
        }
        chart
            .draw_series(std::iter::once(Circle::new((l.ground.x, l.ground.y), 5, colour.filled())))
            .map_err(|e| err(&e))?;
        if text {
            chart
                .draw_series(std::iter::once(Text::new(
                    l.name.clone(),
                    (l.ground.x + 0.01 * span, l.ground.y + 0.01 * span),
                    ("sans-serif", 12),
                )))
                .map_err(|e| err(&e))?;
        }
    }
    for (k, g) in suggested.iter().enumerate() {
        let (x, y) = (g.ground.x, g.ground.y);
        if !(x > x0 && x < x1 && y > y0 && y < y1) {
            continue;
        }
        chart
            .draw_series(std::iter::once(Circle::new((x, y), 7, RGBColor(0, 150, 60).stroke_width(3))))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(std::iter::once(Cross::new((x, y), 4, RGBColor(0, 150, 60).stroke_width(2))))
            .map_err(|e| err(&e))?;
        if text {
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("+{}", k + 1),
                    (x + 0.012 * span, y - 0.012 * span),
                    ("sans-serif", 14),
                )))
                .map_err(|e| err(&e))?;
        }
    }
    let foot = cal.camera.centre();
    if foot.x > x0 && foot.x < x1 && foot.y > y0 && foot.y < y1 {
        chart
            .draw_series(std::iter::once(TriangleMarker::new((foot.x, foot.y), 8, BLACK.filled())))
            .map_err(|e| err(&e))?;
    }

    // Legend: the colour scale.
    let steps = 10;
    for k in 0..steps {
        let e = max * k as f64 / (steps - 1) as f64;
        let top = 80 + (steps - 1 - k) * 40;
        legend.draw(&Rectangle::new([(20, top), (50, top + 40)], ramp(e, max).filled())).map_err(|e| err(&e))?;
        if text {
            let label = if k == steps - 1 { format!("≥ {e:.2} m") } else { format!("{e:.2} m") };
            legend.draw(&Text::new(label, (56, top + 14), ("sans-serif", 14))).map_err(|e| err(&e))?;
        }
    }
    if text {
        let lines = [
            "expected ground",
            "error (1σ, 1 px)",
            "",
            "● landmark (map)",
            "✕ its image point",
            "   on the ground",
            "orange: rejected",
            "▲ camera",
            "green +k: suggested",
        ];
        for (i, s) in lines.iter().enumerate() {
            let y = if i < 2 { 30 + 18 * i as i32 } else { 500 + 18 * i as i32 };
            legend.draw(&Text::new(s.to_string(), (8, y), ("sans-serif", 14))).map_err(|e| err(&e))?;
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
