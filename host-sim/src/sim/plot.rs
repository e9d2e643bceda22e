//! Top-down pictures of an episode (PNG): obstacles at flight altitude and the flown path.
//!
//! The obstacles are drawn from the world's signed distance on a horizontal slice at the
//! altitude of the start (the plane the benchmark flies in), so the picture shows exactly what
//! the collision check sees: dark grey inside obstacles, light grey within the drone radius of
//! them (where the drone's centre must not go). The path is blue when the episode arrived,
//! orange when it timed out and red when it collided (a red ring marks the collision); the start
//! is a green dot, goals are magenta rings (the first goal of a switching episode is hollow, the
//! active one filled). North (+y) is up, east (+x) right; no text is drawn (no font libraries).

use crate::sim::metrics::Outcome;
use crate::world::World;
use glam::Vec3;
use plotters::coord::types::RangedCoordf32;
use plotters::prelude::*;
use std::path::Path;

/// What to draw.
pub struct Picture<'a> {
    /// World positions of the flown path (m).
    pub path: &'a [[f32; 3]],
    /// Start position (m).
    pub start: Vec3,
    /// Goals in the order they were active (m).
    pub goals: &'a [Vec3],
    /// How the episode ended.
    pub outcome: Outcome,
    /// Drone radius (m), for the inflated obstacle band.
    pub drone_radius: f32,
}

/// Pixels per metre, reduced so that the picture is at most `MAX_SIDE` pixels wide or high.
const PX_PER_M: f32 = 12.0;
const MAX_SIDE: f32 = 720.0;

/// Writes the top-down picture of `pic` over `scene` to `file` (PNG).
pub fn top_down_png(file: &Path, scene: &World, pic: &Picture<'_>) -> anyhow::Result<()> {
    let (lo, hi) = extent(scene, pic);
    let ppm = PX_PER_M
        .min(MAX_SIDE / (hi.x - lo.x))
        .min(MAX_SIDE / (hi.y - lo.y));
    let w = ((hi.x - lo.x) * ppm).ceil().max(1.0) as u32;
    let h = ((hi.y - lo.y) * ppm).ceil().max(1.0) as u32;
    let root = BitMapBackend::new(file, (w, h)).into_drawing_area();
    root.fill(&WHITE)
        .map_err(|e| anyhow::anyhow!("drawing {}: {e}", file.display()))?;
    let z = pic.start.z;
    for py in 0..h {
        for px in 0..w {
            let x = lo.x + (px as f32 + 0.5) / ppm;
            let y = hi.y - (py as f32 + 0.5) / ppm;
            let d = scene.sdf(Vec3::new(x, y, z));
            let c = if d < 0.0 {
                RGBColor(70, 70, 70)
            } else if d < pic.drone_radius {
                RGBColor(185, 185, 185)
            } else {
                continue;
            };
            root.draw_pixel((px as i32, py as i32), &c)
                .map_err(|e| anyhow::anyhow!("drawing {}: {e}", file.display()))?;
        }
    }
    let area = root.apply_coord_spec(Cartesian2d::<RangedCoordf32, RangedCoordf32>::new(
        lo.x..hi.x,
        // Pixel rows grow downward; north (+y) is up.
        hi.y..lo.y,
        (0..w as i32, 0..h as i32),
    ));
    let err = |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("drawing {}: {e}", file.display());
    let color = match pic.outcome {
        Outcome::Arrived => RGBColor(20, 90, 220),
        Outcome::Timeout => RGBColor(240, 140, 0),
        Outcome::Collided => RGBColor(220, 20, 20),
    };
    let pts: Vec<(f32, f32)> = pic.path.iter().map(|p| (p[0], p[1])).collect();
    area.draw(&PathElement::new(pts, color.stroke_width(2)))
        .map_err(err)?;
    let n = pic.goals.len();
    for (i, g) in pic.goals.iter().enumerate() {
        let style = if i + 1 == n {
            MAGENTA.filled()
        } else {
            MAGENTA.stroke_width(2)
        };
        area.draw(&Circle::new((g.x, g.y), 6, style)).map_err(err)?;
    }
    area.draw(&Circle::new(
        (pic.start.x, pic.start.y),
        5,
        RGBColor(0, 160, 0).filled(),
    ))
    .map_err(err)?;
    if let (Outcome::Collided, Some(p)) = (pic.outcome, pic.path.last()) {
        area.draw(&Circle::new((p[0], p[1]), 8, RED.stroke_width(2)))
            .map_err(err)?;
    }
    root.present()
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", file.display()))?;
    Ok(())
}

/// The horizontal extent to draw: the world bounds, grown to hold the path and goals.
fn extent(scene: &World, pic: &Picture<'_>) -> (Vec3, Vec3) {
    let b = scene.bounds();
    let (mut lo, mut hi) = (b.min, b.max);
    let mut grow = |p: Vec3| {
        lo = lo.min(p - Vec3::splat(1.0));
        hi = hi.max(p + Vec3::splat(1.0));
    };
    grow(pic.start);
    pic.goals.iter().for_each(|&g| grow(g));
    pic.path.iter().for_each(|p| grow(Vec3::from_array(*p)));
    (lo, hi)
}
