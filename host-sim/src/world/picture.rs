//! Pictures of a world: the top-down map (solids at the flight height, footprints, the camera
//! field of view from the start, start and goals) beside the depth frame seen from the start.
//!
//! The picture carries its own key: a title (maze type, seed, density, number of solids),
//! metre axes around the map, a legend of the map and of the depth colours, a depth colour bar
//! (near bright, far dark) and a metre scale bar; text is the bitmap font of
//! [`crate::figure`].

use std::path::Path;

use anyhow::Context;
use glam::Vec2;
use plotters::prelude::*;

use super::camera::RawDepth;
use super::{Primitive, World, FAR_GOAL, GOAL, START, SWITCH_GOAL};
use crate::figure::{self, LegendItem, MapFrame, Swatch};

/// RGB raster with simple fills.
pub struct Canvas {
    w: usize,
    h: usize,
    px: Vec<[u8; 3]>,
    /// The first error of [`Canvas::annotate`], reported by [`Canvas::save`].
    error: Option<String>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Self {
        Self {
            w,
            h,
            px: vec![[255, 255, 255]; w * h],
            error: None,
        }
    }

    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.px[y as usize * self.w + x as usize] = c;
        }
    }

    fn disc(&mut self, x: f32, y: f32, r: f32, c: [u8; 3]) {
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if (dx * dx + dy * dy) as f32 <= r * r {
                    self.set(x as i64 + dx, y as i64 + dy, c);
                }
            }
        }
    }

    /// A line from `a` to `b`, drawn only inside the map of `clip`.
    fn line(&mut self, a: Vec2, b: Vec2, c: [u8; 3], clip: &MapFrame) {
        let n = (b - a).abs().max_element().ceil().max(1.0) as usize;
        for i in 0..=n {
            let p = a + (b - a) * (i as f32 / n as f32);
            let (x, y) = (p.x as i64, p.y as i64);
            let inside = x >= clip.left as i64
                && y >= clip.top as i64
                && x < (clip.left + clip.width) as i64
                && y < (clip.top + clip.height) as i64;
            if inside {
                self.set(x, y, c);
            }
        }
    }

    /// Draws with plotters (text, axes, legends) over the raster; an error is kept for
    /// [`Canvas::save`].
    fn annotate(&mut self, f: impl FnOnce(&figure::Area<'_>) -> anyhow::Result<()>) {
        let mut buf: Vec<u8> = self.px.iter().flatten().copied().collect();
        match figure::draw_on(&mut buf, self.w as u32, self.h as u32, f) {
            Ok(()) => {
                for (p, c) in self.px.iter_mut().zip(buf.chunks_exact(3)) {
                    *p = [c[0], c[1], c[2]];
                }
            }
            Err(e) => {
                self.error.get_or_insert(e.to_string());
            }
        }
    }

    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        if let Some(e) = &self.error {
            anyhow::bail!("drawing {}: {e}", path.display());
        }
        let data: Vec<u8> = self.px.iter().flatten().copied().collect();
        figure::write_rgb_png(path, self.w as u32, self.h as u32, &data)
    }
}

const NO_RETURN: [u8; 3] = [20, 30, 70];
const INVALID: [u8; 3] = [200, 30, 30];
const SOLID: [u8; 3] = [30, 30, 30];
const IN_BAND: [u8; 3] = [150, 150, 150];
const OUT_OF_BAND: [u8; 3] = [200, 200, 200];
const CANOPY_OUT_OF_BAND: [u8; 3] = [170, 215, 170];
const START_C: [u8; 3] = [0, 170, 0];
const GOAL_C: [u8; 3] = [220, 0, 0];
const FOV_C: [u8; 3] = [60, 60, 220];

fn rgb(c: [u8; 3]) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// Grey level of a depth: near bright, far dark; no return dark blue, too close / NaN red.
fn depth_colour(d: f32, max: f32) -> [u8; 3] {
    if d == f32::INFINITY {
        NO_RETURN
    } else if !d.is_finite() {
        INVALID
    } else {
        let g = (255.0 * (1.0 - (d / max).clamp(0.0, 1.0))) as u8;
        [g, g, g]
    }
}

/// Outer margin (px).
const PAD: i32 = 10;
/// Depth frame magnification.
const DSCALE: usize = 3;

/// Draw the top-down map and the start frame.
pub fn picture(world: &World, frame: &RawDepth, max_depth: f32, hfov: f32) -> Canvas {
    let scale = 10.0; // pixels per metre
    let b = world.bounds();
    let p = world.params();
    let title = format!("{} world, seed {}, density {}", p.kind, p.seed, p.density);
    let subtitle = format!(
        "{} solids; left: top view, north (+y) up; right: depth frame from the start ({} x {} px, {} m range)",
        world.primitives().len(),
        frame.width,
        frame.height,
        max_depth
    );
    let (title_w, title_h) = figure::title_size(&title, Some(&subtitle));
    let map = MapFrame {
        left: PAD + figure::AXIS_LEFT,
        top: PAD + title_h + 8 + figure::AXIS_TOP,
        width: ((b.max.x - b.min.x) * scale).round() as i32,
        height: ((b.max.y - b.min.y) * scale).round() as i32,
        x_min: b.min.x,
        y_max: b.max.y,
        px_per_m: scale,
    };
    let map_items = vec![
        LegendItem::new(
            Swatch::Fill(rgb(SOLID)),
            format!("solid at z = {:.0} m", START.z),
        ),
        LegendItem::new(Swatch::Fill(rgb(IN_BAND)), "footprint in the 1-3 m band"),
        LegendItem::new(
            Swatch::Fill(rgb(OUT_OF_BAND)),
            "footprint above/below the band",
        ),
        LegendItem::new(
            Swatch::Fill(rgb(CANOPY_OUT_OF_BAND)),
            "canopy above/below the band",
        ),
        LegendItem::new(Swatch::Dot(rgb(START_C)), "start"),
        LegendItem::new(Swatch::Dot(rgb(GOAL_C)), "goals"),
        LegendItem::new(Swatch::Line(rgb(FOV_C)), "camera field of view"),
    ];
    let depth_items = vec![
        LegendItem::new(Swatch::Fill(rgb(NO_RETURN)), "no return"),
        LegendItem::new(Swatch::Fill(rgb(INVALID)), "invalid (NaN)"),
    ];
    let (mw, mh) = figure::legend_size(Some("map"), &map_items);
    let (dlw, dlh) = figure::legend_size(Some("depth"), &depth_items);
    let (dw, dh) = (
        (frame.width * DSCALE) as i32,
        (frame.height * DSCALE) as i32,
    );
    let ox = map.left + map.width + 24;
    let oy = map.top;
    let bar_y = oy + dh + 8;
    let (_, bar_h) = figure::colour_bar_size(dw, 10);
    let leg_y = bar_y + bar_h + 12;
    let side_w = dw.max(mw + 10 + dlw);
    let sb_y = leg_y + dlh + 12;
    let (_, sb_h) = figure::scale_bar_size(scale, 120);
    let w = (ox + side_w + PAD).max(PAD + title_w + PAD);
    let h = (map.top + map.height + figure::AXIS_BOTTOM + PAD)
        .max(leg_y + mh + PAD)
        .max(sb_y + sb_h + PAD);
    let mut cv = Canvas::new(w as usize, h as usize);
    let (map_w, map_h) = (map.width as usize, map.height as usize);
    let (mx, my) = (map.left as usize, map.top as usize);
    let to_px = |q: Vec2| {
        let (x, y) = map.to_px_f(q.x, q.y);
        Vec2::new(x, y)
    };
    let to_world = |x: usize, y: usize| {
        let (wx, wy) = map.to_world(x as i32, y as i32);
        Vec2::new(wx, wy)
    };
    // Footprints: light for solids entirely above or below the 1-3 m flight band.
    for (prim, ob) in world.primitives().iter().zip(world.obstacles()) {
        let in_band = ob.z_min < 3.0 && ob.z_max > 1.0;
        let colour = match prim {
            Primitive::Sphere { .. } if !in_band => CANOPY_OUT_OF_BAND,
            _ if !in_band => OUT_OF_BAND,
            _ => IN_BAND,
        };
        let bb = prim.aabb();
        let (p0, p1) = (to_px(bb.min.truncate()), to_px(bb.max.truncate()));
        let col = |px: f32| (px - map.left as f32).max(0.0) as usize;
        let row = |py: f32| (py - map.top as f32).max(0.0) as usize;
        let (x0, x1) = (col(p0.x.min(p1.x)), col(p0.x.max(p1.x)) + 1);
        let (y0, y1) = (row(p0.y.min(p1.y)), row(p0.y.max(p1.y)) + 1);
        for y in y0..y1.min(map_h) {
            for x in x0..x1.min(map_w) {
                if ob.footprint.contains(to_world(x, y)) {
                    cv.px[(my + y) * cv.w + mx + x] = colour;
                }
            }
        }
    }
    // The slice of the solids at the flight height z = 2 m, exactly from the signed distance.
    for y in 0..map_h {
        for x in 0..map_w {
            let q = to_world(x, y);
            if world.sdf(q.extend(START.z)) < 0.0 {
                cv.px[(my + y) * cv.w + mx + x] = SOLID;
            }
        }
    }
    // Camera field of view from the start, start and goals.
    let s = to_px(START.truncate());
    for a in [-0.5 * hfov, 0.5 * hfov] {
        let e = START.truncate() + Vec2::new(a.cos(), a.sin()) * max_depth;
        cv.line(s, to_px(e), FOV_C, &map);
    }
    cv.disc(s.x, s.y, 5.0, START_C);
    for g in [GOAL, FAR_GOAL, SWITCH_GOAL] {
        let p = to_px(g.truncate());
        cv.disc(p.x, p.y, 5.0, GOAL_C);
    }
    // Depth frame, scaled up, to the right.
    for v in 0..dh as usize {
        for u in 0..dw as usize {
            let c = depth_colour(frame.at(u / DSCALE, v / DSCALE), max_depth);
            cv.set(ox as i64 + u as i64, oy as i64 + v as i64, c);
        }
    }
    cv.annotate(|a| {
        figure::title(a, PAD, PAD, &title, Some(&subtitle))?;
        figure::metre_axes(a, &map)?;
        a.draw(&Rectangle::new(
            [(ox - 1, oy - 1), (ox + dw, oy + dh)],
            figure::FRAME,
        ))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        figure::text(
            a,
            ox,
            oy - 14,
            &format!("depth from the start, looking +x ({}x)", DSCALE),
            figure::MUTED,
            1,
        )?;
        let far = format!("{max_depth} m far");
        figure::colour_bar(
            a,
            ox,
            bar_y,
            (dw, 10),
            &|t| rgb(depth_colour(t * max_depth, max_depth)),
            ("0 m near", &far),
        )?;
        figure::legend(a, ox, leg_y, Some("map"), &map_items)?;
        figure::legend(a, ox + mw + 10, leg_y, Some("depth"), &depth_items)?;
        figure::scale_bar(a, ox + mw + 10, sb_y, scale, 120)?;
        Ok(())
    });
    cv
}

/// Writes the camera's 16UC1 buffer (millimetres, 0 = no return) as a 16-bit grey PNG.
pub fn write_mono16(path: &Path, frame: &RawDepth) -> anyhow::Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(
        std::io::BufWriter::new(file),
        frame.width as u32,
        frame.height as u32,
    );
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    let data: Vec<u8> = frame
        .millimetres
        .iter()
        .flat_map(|m| m.to_be_bytes())
        .collect();
    enc.write_header()?.write_image_data(&data)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::camera::DepthCamera;
    use crate::world::{MazeKind, WorldParams};
    use glam::Quat;

    #[test]
    fn picture_has_its_title_map_and_depth_frame() {
        let world = World::generate(&WorldParams::new(MazeKind::Walls, 1));
        let cam = DepthCamera::upstream();
        let frame = cam.render_frame(&world, START, Quat::IDENTITY, 0);
        let cv = picture(&world, &frame, cam.max_depth, cam.intrinsics().hfov());
        assert_eq!(cv.error, None);
        // 55 m x 40 m at 10 px/m, with margins, beside the 3x depth frame.
        assert!(cv.w > 550 + 480 && cv.h > 400, "{} x {}", cv.w, cv.h);
        // The title is drawn in ink in the top-left corner.
        let ink = (PAD as usize..PAD as usize + 16)
            .flat_map(|y| (PAD as usize..200).map(move |x| (x, y)))
            .filter(|&(x, y)| cv.px[y * cv.w + x] == [25, 25, 25])
            .count();
        assert!(ink > 100, "{ink}");
        let f = std::env::temp_dir().join(format!("yopo-world-{}.png", std::process::id()));
        cv.save(&f).unwrap();
        std::fs::remove_file(&f).unwrap();
    }
}
