//! Observations: what a controlled agent sees, written in the layout of [`crate::obs`].

use super::{Env, Goal, Slot};
use crate::ahead;
use crate::obs::SCALARS;
use vibe_shared::GroundPoint;

impl Env {
    /// Write the observation of slot `k` into `out` (`layout().len()` values). An empty slot
    /// gives zeros.
    pub fn observe(&self, k: usize, out: &mut [f32]) {
        let layout = &self.layout;
        debug_assert_eq!(out.len(), layout.len());
        let Some(s) = self.slots.get(k).filter(|s| s.active) else {
            out.iter_mut().for_each(|v| *v = 0.0);
            return;
        };
        let scan_len = layout.scan_len();
        let stack = self.cfg.stack;
        for h in 0..stack {
            let src = (s.head + h) % stack;
            out[h * scan_len..(h + 1) * scan_len].copy_from_slice(&s.history[src * scan_len..(src + 1) * scan_len]);
        }
        let tail = &mut out[layout.lidar_len()..];
        let st = &s.state;
        let p = st.position();
        let g = self.scene.goal_nearest(s.goal, p);
        let (gx, gy) = (g.x - p.x, g.y - p.y);
        let dist = gx.hypot(gy);
        let (sn, cs) = st.psi.sin_cos();
        let (bx, by) = (cs * gx + sn * gy, -sn * gx + cs * gy);
        let (bc, bs) = if dist > 1e-9 { (bx / dist, by / dist) } else { (1.0, 0.0) };
        let scalars = [cs, sn, st.speed(), dist, bc, bs];
        for (o, v) in tail.iter_mut().zip(scalars) {
            *o = v as f32;
        }
        let hot = &mut tail[SCALARS.len()..SCALARS.len() + layout.exit_ids.len()];
        hot.iter_mut().for_each(|v| *v = 0.0);
        if let Goal::Exit(e) = s.goal {
            hot[e] = 1.0;
        }
        let along = self.ahead_of(s);
        let route = &mut out[layout.route_offset()..];
        for (i, &d) in layout.route_ahead_m.iter().enumerate() {
            let w = along(d);
            let (wx, wy) = (w.x - p.x, w.y - p.y);
            route[2 * i] = (cs * wx + sn * wy) as f32;
            route[2 * i + 1] = (-sn * wx + cs * wy) as f32;
        }
        if let Some(i) = layout.pace_offset() {
            out[i] = s.pace as f32;
        }
        if let Some(i) = layout.path_offset() {
            out[i..i + ahead::LEN].copy_from_slice(&self.path_ahead(s, &along));
        }
    }

    /// Where slot `s`'s path goes: the point `d` metres ahead along its route to the goal;
    /// without a route, along the straight line to its goal region (straight on when it is there).
    fn ahead_of(&self, s: &Slot) -> impl Fn(f64) -> GroundPoint + '_ {
        let (p, route) = (s.state.position(), s.route);
        let (ux, uy) = match route {
            Some(_) => (0.0, 0.0),
            None => {
                let g = self.scene.goal_nearest(s.goal, p);
                let (gx, gy) = (g.x - p.x, g.y - p.y);
                let dist = gx.hypot(gy);
                if dist > 1e-9 {
                    (gx / dist, gy / dist)
                } else {
                    let (sn, cs) = s.state.psi.sin_cos();
                    (cs, sn)
                }
            }
        };
        move |d| match route {
            Some(r) => self.routes.ahead(r, d),
            None => GroundPoint::new(p.x + ux * d, p.y + uy * d),
        }
    }

    /// The path-ahead block of slot `s` ([`crate::ahead`]) along `along` (its
    /// [`Self::ahead_of`]); allocates nothing.
    fn path_ahead(&self, s: &Slot, along: impl Fn(f64) -> GroundPoint) -> [f32; ahead::LEN] {
        let range = self.layout.lidar.range;
        let mut path = [GroundPoint::new(0.0, 0.0); ahead::SAMPLES];
        for (j, q) in path.iter_mut().enumerate() {
            *q = along(range * j as f64 / (ahead::SAMPLES - 1) as f64);
        }
        let others = (self.present.iter().enumerate()).filter(|&(j, _)| j != s.at).map(|(j, &(t, _))| ahead::Other {
            footprint: self.boxes[j],
            vx: self.shapes[j].vx,
            vy: self.shapes[j].vy,
            vulnerable: !self.rec.tracks[t].class.is_vehicle(),
        });
        let t = &self.rec.tracks[s.track];
        let me = ahead::Me { half_length: 0.5 * t.length, half_width: 0.5 * t.width, vx: s.state.vx, vy: s.state.vy };
        ahead::features(&me, &path, others, range)
    }
}
