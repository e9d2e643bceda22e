//! Figures of the benchmark (PNG): the top-down picture of one episode and the summary of a
//! suite.
//!
//! **Episode** ([`top_down_png`]): the obstacles are drawn from the world's signed distance on
//! a horizontal slice at the altitude of the start (the plane the benchmark flies in), so the
//! picture shows exactly what the collision check sees: dark grey inside obstacles, light grey
//! within the drone radius of them (where the drone's centre must not go). The path is blue
//! when the episode arrived, orange when it timed out and red when it collided (a red ring
//! marks the collision); the start is a green dot, goals are magenta (the first goal of a
//! switching episode a hollow ring, the active one a filled dot). North (+y) is up, east (+x)
//! right. The title names maze, seed, speed, scenario, planner and outcome; the map has metre
//! axes, and a legend and a scale bar stand beside it.
//!
//! **Suite** ([`suite_summary_png`]): the success rate per maze type and speed (and over all
//! maze types), one bar per planner, with the 95 % Wilson interval as a whisker and the count
//! `arrived/episodes` above it.
//!
//! Text is the embedded bitmap font of [`crate::figure`] (the build has no font libraries).

use crate::figure::{self, Align, LegendItem, MapFrame, Swatch, INK, MUTED};
use crate::sim::metrics::{wilson, Outcome};
use crate::sim::suite::SuiteResult;
use crate::world::World;
use glam::Vec3;
use plotters::prelude::*;
use std::path::Path;
use yopo_core::plan::Manoeuvre;

/// What to draw.
pub struct Picture<'a> {
    /// World positions of the flown path (m).
    pub path: &'a [[f32; 3]],
    /// The recovery's manoeuvre at each point of `path` (empty: not drawn).
    pub manoeuvres: &'a [Manoeuvre],
    /// Start position (m).
    pub start: Vec3,
    /// Goals in the order they were active (m).
    pub goals: &'a [Vec3],
    /// How the episode ended.
    pub outcome: Outcome,
    /// Flight time to the end of the episode (s).
    pub flight_time: f32,
    /// Drone radius (m), for the inflated obstacle band.
    pub drone_radius: f32,
    /// Maze type name.
    pub maze: &'a str,
    /// World seed.
    pub seed: u64,
    /// Deploy speed (m/s).
    pub speed: f32,
    /// Obstacle density multiplier of the world (named in the title unless 1).
    pub density: f32,
    /// Goal scenario name.
    pub scenario: &'a str,
    /// Planner name.
    pub planner: &'a str,
}

/// Pixels per metre, reduced so that the map is at most `MAX_SIDE` pixels wide or high.
const PX_PER_M: f32 = 12.0;
const MAX_SIDE: f32 = 720.0;
/// Outer margin of the figures (px).
const PAD: i32 = 10;

const OBSTACLE: RGBColor = RGBColor(70, 70, 70);
const INFLATED: RGBColor = RGBColor(185, 185, 185);
const START: RGBColor = RGBColor(0, 160, 0);
const ARRIVED: RGBColor = RGBColor(20, 90, 220);
const TIMEOUT: RGBColor = RGBColor(240, 140, 0);
const COLLIDED: RGBColor = RGBColor(220, 20, 20);
const DETOUR: RGBColor = RGBColor(150, 50, 200);
const SCAN: RGBColor = RGBColor(0, 170, 170);
const GIVE_UP: RGBColor = RGBColor(0, 0, 0);

/// The runs of `manoeuvre` along the path: `(first point of the run, first point after it)`,
/// or the last point for a run that lasts to the end, so drawn runs join the path after them.
fn runs(pic: &Picture<'_>, manoeuvre: Manoeuvre) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, m) in pic.manoeuvres.iter().enumerate() {
        match (start, *m == manoeuvre) {
            (None, true) => start = Some(i),
            (Some(s), false) => {
                out.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, pic.manoeuvres.len() - 1));
    }
    out
}

fn outcome_colour(o: Outcome) -> RGBColor {
    match o {
        Outcome::Arrived => ARRIVED,
        Outcome::Timeout => TIMEOUT,
        Outcome::Collided => COLLIDED,
    }
}

/// Title and subtitle of an episode picture.
fn episode_title(pic: &Picture<'_>) -> (String, String) {
    let how = match pic.outcome {
        Outcome::Arrived => format!("arrived in {:.1} s", pic.flight_time),
        Outcome::Timeout => format!("timed out at {:.1} s", pic.flight_time),
        Outcome::Collided => format!("collided at {:.1} s", pic.flight_time),
    };
    (
        format!(
            "{}, seed {}, {}{} m/s, {}: {how}",
            pic.maze,
            pic.seed,
            if pic.density == 1.0 {
                String::new()
            } else {
                format!("density {}, ", pic.density)
            },
            pic.speed,
            pic.scenario
        ),
        format!(
            "planner {}; top view of the slice at z = {:.1} m, north (+y) up",
            pic.planner, pic.start.z
        ),
    )
}

/// The legend rows of an episode picture.
fn episode_legend(pic: &Picture<'_>) -> Vec<LegendItem> {
    let mut items = vec![
        LegendItem::new(Swatch::Dot(START), "start"),
        LegendItem::new(Swatch::Dot(MAGENTA), "goal"),
        LegendItem::new(Swatch::Ring(MAGENTA), "first goal of a switch"),
        LegendItem::new(Swatch::Line(ARRIVED), "path: arrived"),
        LegendItem::new(Swatch::Line(TIMEOUT), "path: timed out"),
        LegendItem::new(Swatch::Line(COLLIDED), "path: collided"),
        LegendItem::new(Swatch::Ring(RED), "collision"),
    ];
    let recovery = [
        (Manoeuvre::Detour, Swatch::Line(DETOUR), "recovery: detour"),
        (
            Manoeuvre::Scan,
            Swatch::Ring(SCAN),
            "recovery: scan in place",
        ),
        (
            Manoeuvre::GiveUp,
            Swatch::Ring(GIVE_UP),
            "recovery: gave up, hover",
        ),
    ];
    for (m, swatch, text) in recovery {
        if pic.manoeuvres.contains(&m) {
            items.push(LegendItem::new(swatch, text));
        }
    }
    items.extend([
        LegendItem::new(
            Swatch::Fill(OBSTACLE),
            format!("obstacle at z = {:.1} m", pic.start.z),
        ),
        LegendItem::new(
            Swatch::Fill(INFLATED),
            format!("within the {:.2} m drone radius", pic.drone_radius),
        ),
    ]);
    items
}

/// Writes the top-down picture of `pic` over `scene` to `file` (PNG).
pub fn top_down_png(file: &Path, scene: &World, pic: &Picture<'_>) -> anyhow::Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing {}: {e}", file.display());
    let (lo, hi) = extent(scene, pic);
    let ppm = PX_PER_M
        .min(MAX_SIDE / (hi.x - lo.x))
        .min(MAX_SIDE / (hi.y - lo.y));
    let w = ((hi.x - lo.x) * ppm).ceil().max(1.0) as i32;
    let h = ((hi.y - lo.y) * ppm).ceil().max(1.0) as i32;
    let (title, subtitle) = episode_title(pic);
    let (title_w, title_h) = figure::title_size(&title, Some(&subtitle));
    let items = episode_legend(pic);
    let (leg_w, leg_h) = figure::legend_size(Some("legend"), &items);
    let bar_max = leg_w.min(120);
    let (_, bar_h) = figure::scale_bar_size(ppm, bar_max);
    let frame = MapFrame {
        left: PAD + figure::AXIS_LEFT,
        top: PAD + title_h + 8 + figure::AXIS_TOP,
        width: w,
        height: h,
        x_min: lo.x,
        y_max: hi.y,
        px_per_m: ppm,
    };
    let side_x = frame.left + w + 16;
    let total_w = (side_x + leg_w + PAD).max(PAD + title_w + PAD);
    let total_h =
        (frame.top + h + figure::AXIS_BOTTOM + PAD).max(frame.top + leg_h + 14 + bar_h + PAD);
    figure::png_figure(file, total_w as u32, total_h as u32, |root| {
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let z = pic.start.z;
        for row in 0..h {
            for col in 0..w {
                let (x, y) = frame.to_world(col, row);
                let d = scene.sdf(Vec3::new(x, y, z));
                let c = if d < 0.0 {
                    OBSTACLE
                } else if d < pic.drone_radius {
                    INFLATED
                } else {
                    continue;
                };
                root.draw_pixel((frame.left + col, frame.top + row), &c)
                    .map_err(|e| err(&e))?;
            }
        }
        let px = |x: f32, y: f32| frame.to_px(x, y);
        let pts: Vec<(i32, i32)> = pic.path.iter().map(|p| px(p[0], p[1])).collect();
        root.draw(&PathElement::new(
            pts,
            outcome_colour(pic.outcome).stroke_width(2),
        ))
        .map_err(|e| err(&e))?;
        // The recovery over the path: detours as a second line, scans and give-ups as rings
        // where they started.
        for (a, b) in runs(pic, Manoeuvre::Detour) {
            let seg: Vec<(i32, i32)> = pic
                .path
                .get(a..=b.min(pic.path.len().saturating_sub(1)))
                .unwrap_or_default()
                .iter()
                .map(|p| px(p[0], p[1]))
                .collect();
            root.draw(&PathElement::new(seg, DETOUR.stroke_width(3)))
                .map_err(|e| err(&e))?;
        }
        for (m, colour) in [(Manoeuvre::Scan, SCAN), (Manoeuvre::GiveUp, GIVE_UP)] {
            for (a, _) in runs(pic, m) {
                if let Some(p) = pic.path.get(a) {
                    root.draw(&Circle::new(px(p[0], p[1]), 5, colour.stroke_width(2)))
                        .map_err(|e| err(&e))?;
                }
            }
        }
        let n = pic.goals.len();
        for (i, g) in pic.goals.iter().enumerate() {
            let style = if i + 1 == n {
                MAGENTA.filled()
            } else {
                MAGENTA.stroke_width(2)
            };
            root.draw(&Circle::new(px(g.x, g.y), 6, style))
                .map_err(|e| err(&e))?;
        }
        root.draw(&Circle::new(
            px(pic.start.x, pic.start.y),
            5,
            START.filled(),
        ))
        .map_err(|e| err(&e))?;
        if let (Outcome::Collided, Some(p)) = (pic.outcome, pic.path.last()) {
            root.draw(&Circle::new(px(p[0], p[1]), 8, RED.stroke_width(2)))
                .map_err(|e| err(&e))?;
        }
        figure::metre_axes(root, &frame)?;
        figure::title(root, PAD, PAD, &title, Some(&subtitle))?;
        figure::legend(root, side_x, frame.top, Some("legend"), &items)?;
        figure::scale_bar(root, side_x, frame.top + leg_h + 14, ppm, bar_max)?;
        Ok(())
    })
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

/// One colour per planner, in the order they flew.
const PLANNER_COLOURS: [RGBColor; 6] = [
    RGBColor(20, 90, 220),
    RGBColor(240, 140, 0),
    RGBColor(0, 150, 70),
    RGBColor(150, 60, 190),
    RGBColor(200, 40, 90),
    RGBColor(90, 90, 90),
];

/// `c` mixed with white (`t` = 0: `c`, 1: white).
fn lighten(c: RGBColor, t: f32) -> RGBColor {
    let m = |v: u8| (v as f32 + (255.0 - v as f32) * t).round() as u8;
    RGBColor(m(c.0), m(c.1), m(c.2))
}

/// `c` mixed with black (`t` = 0: `c`, 1: black).
fn darken(c: RGBColor, t: f32) -> RGBColor {
    let m = |v: u8| (v as f32 * (1.0 - t)).round() as u8;
    RGBColor(m(c.0), m(c.1), m(c.2))
}

/// One bar of the summary: `arrived` of `episodes`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Count {
    arrived: usize,
    episodes: usize,
}

/// Distinct values in first-seen order.
fn distinct<T: PartialEq + Clone>(it: impl Iterator<Item = T>) -> Vec<T> {
    let mut v: Vec<T> = Vec::new();
    for x in it {
        if !v.contains(&x) {
            v.push(x);
        }
    }
    v
}

const PLOT_H: i32 = 300;
/// Room above the 100 % line for the count labels (px).
const PLOT_HEAD: i32 = 14;

/// What the summary needs of one episode.
#[derive(Clone, Copy, Debug, PartialEq)]
struct SummaryRow<'a> {
    maze: &'a str,
    seed: u64,
    scenario: &'a str,
    speed: f32,
    density: f32,
    planner: &'a str,
    success: bool,
}

/// Writes the summary figure of the suites in `results` (one per planner, the same episodes)
/// to `file` (PNG): success rate per maze type and speed (and over all maze types when there
/// are several), one bar per planner, 95 % Wilson whiskers and `arrived/episodes` counts.
pub fn suite_summary_png(file: &Path, results: &[&SuiteResult]) -> anyhow::Result<()> {
    let rows: Vec<SummaryRow<'_>> = results
        .iter()
        .flat_map(|r| &r.episodes)
        .map(|e| SummaryRow {
            maze: &e.maze,
            seed: e.seed,
            scenario: e.scenario.name(),
            speed: e.speed,
            density: e.density,
            planner: &e.planner,
            success: e.metrics.success(),
        })
        .collect();
    let sim = results.first().map(|r| {
        format!(
            "timing {}, sensing {}, drone radius {:.2} m",
            r.sim.timing.name(),
            r.sim.sensing.name(),
            r.sim.drone_radius
        )
    });
    draw_summary(file, &rows, sim.as_deref())
}

/// [`suite_summary_png`] of `episodes`; `sim` describes the closed loop in the subtitle.
fn draw_summary(file: &Path, episodes: &[SummaryRow<'_>], sim: Option<&str>) -> anyhow::Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing {}: {e}", file.display());
    let planners = distinct(episodes.iter().map(|e| e.planner));
    let mut mazes = distinct(episodes.iter().map(|e| e.maze));
    let mut speeds = distinct(episodes.iter().map(|e| e.speed));
    speeds.sort_by(f32::total_cmp);
    let per_maze = mazes.len();
    if per_maze > 1 {
        mazes.push("all");
    }
    let count = |maze: &str, speed: f32, planner: &str| {
        let mut c = Count::default();
        for e in episodes
            .iter()
            .filter(|e| (maze == "all" || e.maze == maze) && e.speed == speed)
            .filter(|e| e.planner == planner)
        {
            c.episodes += 1;
            c.arrived += usize::from(e.success);
        }
        c
    };
    // Layout: groups (maze) of subgroups (speed) of bars (planner).
    let widest_count = episodes.len().max(1).to_string().len() * 2 + 1;
    let slot = (widest_count as i32 * figure::GLYPH + 8).max(26);
    let speed_label = |s: f32| format!("{s} m/s");
    let sub_w = |s: f32| {
        (planners.len().max(1) as i32 * slot).max(figure::text_width(&speed_label(s), 1) + 10)
    };
    let group_w: i32 = speeds.iter().map(|&s| sub_w(s)).sum();
    let group_w = group_w.max(figure::text_width("columns", 1) + 10);
    const GROUP_GAP: i32 = 18;
    let n_groups = mazes.len() as i32;
    let plot_w = (n_groups * group_w + (n_groups + 1) * GROUP_GAP).max(200);

    let plural = |n: usize, what: &str| format!("{n} {what}{}", if n == 1 { "" } else { "s" });
    let per_planner = planners
        .first()
        .map_or(0, |p| episodes.iter().filter(|e| e.planner == *p).count());
    let title = if planners.len() > 1 {
        format!(
            "Suite: {} x {}: success rate",
            plural(per_planner, "episode"),
            plural(planners.len(), "planner")
        )
    } else {
        format!("Suite: {}: success rate", plural(per_planner, "episode"))
    };
    let mut grid = vec![
        plural(per_maze, "maze type"),
        plural(distinct(episodes.iter().map(|e| e.seed)).len(), "seed"),
        plural(
            distinct(episodes.iter().map(|e| e.scenario)).len(),
            "scenario",
        ),
        plural(speeds.len(), "speed"),
    ];
    let densities = distinct(episodes.iter().map(|e| e.density)).len();
    if densities > 1 {
        grid.push(format!("{densities} densities"));
    }
    let subtitle = format!(
        "success = arrived without collision; {}{}",
        grid.join(" x "),
        sim.map_or(String::new(), |s| format!("\n{s}")),
    );
    let (title_w, title_h) = figure::title_size(&title, Some(&subtitle));
    let items: Vec<LegendItem> = planners
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let (k, n) = episodes
                .iter()
                .filter(|e| e.planner == *p)
                .fold((0, 0), |(k, n), e| (k + usize::from(e.success), n + 1));
            LegendItem::new(
                Swatch::Fill(lighten(PLANNER_COLOURS[i % PLANNER_COLOURS.len()], 0.35)),
                format!("{}: {k}/{n} arrived", figure::fit(p, 200, 1)),
            )
        })
        .chain(std::iter::once(LegendItem::new(
            Swatch::Whisker(INK),
            "95 % Wilson interval",
        )))
        .chain(std::iter::once(LegendItem::new(
            Swatch::Blank,
            "k/n: arrived/episodes",
        )))
        .collect();
    let (leg_w, leg_h) = figure::legend_size(Some("planner"), &items);

    let left = PAD + 48;
    let top = PAD + title_h + 14 + 14;
    let bottom = top + PLOT_HEAD + PLOT_H;
    let side_x = left + plot_w + 16;
    let total_w = (side_x + leg_w + PAD).max(PAD + title_w + PAD);
    let total_h = (bottom + 40 + PAD).max(top + leg_h + PAD);
    figure::png_figure(file, total_w as u32, total_h as u32, |root| {
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let y_of = |rate: f32| bottom - (rate.clamp(0.0, 1.0) * PLOT_H as f32).round() as i32;
        // Grid and y axis.
        for pct in (0..=100).step_by(20) {
            let y = y_of(pct as f32 / 100.0);
            let colour = if pct == 0 {
                figure::FRAME
            } else {
                figure::GRID
            };
            root.draw(&PathElement::new(
                vec![(left, y), (left + plot_w, y)],
                colour,
            ))
            .map_err(|e| err(&e))?;
            root.draw(&PathElement::new(
                vec![(left - 4, y), (left, y)],
                figure::FRAME,
            ))
            .map_err(|e| err(&e))?;
            figure::text_aligned(
                root,
                left - 7,
                y - figure::GLYPH / 2,
                &format!("{pct} %"),
                INK,
                1,
                Align::Right,
            )?;
        }
        root.draw(&PathElement::new(
            vec![(left, top), (left, bottom)],
            figure::FRAME,
        ))
        .map_err(|e| err(&e))?;
        figure::text(root, PAD, top - 14, "success", MUTED, 1)?;
        // Bars.
        let mut gx = left + GROUP_GAP;
        for maze in &mazes {
            let mut sx = gx;
            for &speed in &speeds {
                let sw = sub_w(speed);
                let bars_w = planners.len() as i32 * slot;
                let mut bx = sx + (sw - bars_w) / 2;
                for (i, planner) in planners.iter().enumerate() {
                    let c = count(maze, speed, planner);
                    if c.episodes > 0 {
                        let colour = PLANNER_COLOURS[i % PLANNER_COLOURS.len()];
                        let rate = c.arrived as f32 / c.episodes as f32;
                        let (x0, x1) = (bx + 4, bx + slot - 5);
                        // At least 3 px high, so that a 0 % bar still shows its planner.
                        let yr = y_of(rate).min(bottom - 3);
                        root.draw(&Rectangle::new(
                            [(x0, yr), (x1, bottom - 1)],
                            lighten(colour, 0.35).filled(),
                        ))
                        .map_err(|e| err(&e))?;
                        root.draw(&Rectangle::new([(x0, yr), (x1, bottom - 1)], colour))
                            .map_err(|e| err(&e))?;
                        let (lo, hi) = wilson(c.arrived, c.episodes);
                        let cx = bx + slot / 2;
                        let (ylo, yhi) = (y_of(lo), y_of(hi));
                        // With several planners the whisker is in the planner's colour, darkened.
                        let ink = if planners.len() > 1 {
                            darken(colour, 0.35)
                        } else {
                            INK
                        };
                        root.draw(&PathElement::new(vec![(cx, ylo), (cx, yhi)], ink))
                            .map_err(|e| err(&e))?;
                        for y in [ylo, yhi] {
                            root.draw(&PathElement::new(vec![(cx - 4, y), (cx + 4, y)], ink))
                                .map_err(|e| err(&e))?;
                        }
                        figure::text_aligned(
                            root,
                            cx,
                            yhi - 12,
                            &format!("{}/{}", c.arrived, c.episodes),
                            INK,
                            1,
                            Align::Centre,
                        )?;
                    }
                    bx += slot;
                }
                figure::text_aligned(
                    root,
                    sx + sw / 2,
                    bottom + 6,
                    &speed_label(speed),
                    INK,
                    1,
                    Align::Centre,
                )?;
                sx += sw;
            }
            let name = if *maze == "all" { "all mazes" } else { maze };
            figure::text_aligned(
                root,
                gx + group_w / 2,
                bottom + 22,
                &figure::fit(name, group_w + GROUP_GAP - 4, 1),
                INK,
                1,
                Align::Centre,
            )?;
            if maze != &mazes[0] {
                let x = gx - GROUP_GAP / 2;
                root.draw(&PathElement::new(
                    vec![(x, bottom), (x, bottom + 30)],
                    figure::GRID,
                ))
                .map_err(|e| err(&e))?;
            }
            gx += group_w + GROUP_GAP;
        }
        figure::title(root, PAD, PAD, &title, Some(&subtitle))?;
        figure::legend(root, side_x, top, Some("planner"), &items)?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows<'a>(planner: &'a str, fail_every: u64) -> Vec<SummaryRow<'a>> {
        let mut v = Vec::new();
        for maze in ["forest", "columns", "walls", "cave"] {
            for seed in 0..5 {
                for speed in [3.0f32, 6.0] {
                    v.push(SummaryRow {
                        maze,
                        seed,
                        scenario: "straight",
                        speed,
                        density: 1.0,
                        planner,
                        success: !(seed + speed as u64).is_multiple_of(fail_every),
                    });
                }
            }
        }
        v
    }

    #[test]
    fn suite_summary_writes_a_png_for_one_and_several_planners() {
        let dir = std::env::temp_dir().join(format!("yopo-summary-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let one = rows("baseline", 3);
        let two: Vec<_> = one.iter().copied().chain(rows("int8", 2)).collect();
        for (name, set) in [("one.png", &one), ("two.png", &two), ("empty.png", &vec![])] {
            let f = dir.join(name);
            draw_summary(&f, set, Some("drone radius 0.25 m")).unwrap();
            let bytes = std::fs::read(&f).unwrap();
            assert_eq!(&bytes[1..4], b"PNG");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn episode_titles_name_the_episode() {
        let pic = Picture {
            path: &[],
            manoeuvres: &[],
            start: Vec3::new(0.0, 0.0, 2.0),
            goals: &[],
            outcome: Outcome::Timeout,
            flight_time: 20.0,
            drone_radius: 0.25,
            maze: "walls",
            seed: 3,
            speed: 4.5,
            density: 1.0,
            scenario: "switching",
            planner: "int8",
        };
        let (t, s) = episode_title(&pic);
        assert_eq!(t, "walls, seed 3, 4.5 m/s, switching: timed out at 20.0 s");
        assert!(s.starts_with("planner int8;"), "{s}");
        let dense = Picture {
            density: 2.0,
            speed: 6.0,
            ..pic
        };
        assert!(episode_title(&dense)
            .0
            .starts_with("walls, seed 3, density 2, 6 m/s"));
        assert_eq!(episode_legend(&pic).len(), 9);
        // The recovery's manoeuvres get legend rows only when the episode has them.
        let path = [[0.0; 3]; 6];
        let m = [
            Manoeuvre::Track,
            Manoeuvre::Scan,
            Manoeuvre::Scan,
            Manoeuvre::Detour,
            Manoeuvre::Detour,
            Manoeuvre::Track,
        ];
        let recovering = Picture {
            path: &path,
            manoeuvres: &m,
            ..pic
        };
        assert_eq!(episode_legend(&recovering).len(), 11);
        assert_eq!(runs(&recovering, Manoeuvre::Scan), vec![(1, 3)]);
        assert_eq!(runs(&recovering, Manoeuvre::Detour), vec![(3, 5)]);
        assert!(runs(&recovering, Manoeuvre::GiveUp).is_empty());
    }
}
