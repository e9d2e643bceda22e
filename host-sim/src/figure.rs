//! Figure basics for the PNG pictures: text, titles, metre axes, scale bars, legends and colour
//! bars, drawn onto a plotters bitmap area.
//!
//! The build has no font libraries (plotters without `ttf`), so text is drawn pixel by pixel
//! from the public-domain 8x8 bitmap font of the `font8x8` crate (ASCII and Latin-1), scaled by
//! an integer factor: one character is a `GLYPH * scale` pixel square, so the width of a string
//! is known exactly and layouts can be computed before anything is drawn. Conventions: every
//! position is the top-left pixel of what is drawn, every function that draws a block returns
//! its size `(width, height)` in pixels, and the `*_size` twin returns the same without drawing.
//!
//! Top-down maps use a [`MapFrame`] (metres to pixels, x east to the right, y north up); its
//! [`metre_axes`] need [`AXIS_LEFT`], [`AXIS_TOP`] and [`AXIS_BOTTOM`] pixels of margin around
//! the map. [`png_figure`] draws a whole figure and writes it with the `png` crate (plotters
//! only rasterises into an RGB buffer; its own image encoder is not built).

use std::path::Path;

use anyhow::Context;
use plotters::coord::Shift;
use plotters::prelude::*;

/// The drawing area every function here draws on: a whole bitmap, pixel coordinates.
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draws a `width` x `height` figure with `draw` on a white RGB raster and writes it to `file`.
pub fn png_figure(
    file: &Path,
    width: u32,
    height: u32,
    draw: impl FnOnce(&Area<'_>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    draw_on(&mut rgb, width, height, draw)
        .with_context(|| format!("drawing {}", file.display()))?;
    write_rgb_png(file, width, height, &rgb)
}

/// Draws with `draw` over an existing 8-bit RGB raster (`width * height * 3` bytes).
pub fn draw_on(
    rgb: &mut [u8],
    width: u32,
    height: u32,
    draw: impl FnOnce(&Area<'_>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let area = BitMapBackend::with_buffer(rgb, (width, height)).into_drawing_area();
    draw(&area)?;
    area.present().map_err(|e| anyhow::anyhow!("{e}"))
}

/// Writes an 8-bit RGB raster (`width * height * 3` bytes, rows top to bottom) as a PNG file.
pub fn write_rgb_png(file: &Path, width: u32, height: u32, rgb: &[u8]) -> anyhow::Result<()> {
    let out =
        std::fs::File::create(file).with_context(|| format!("creating {}", file.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(out), width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()
        .and_then(|mut w| w.write_image_data(rgb))
        .with_context(|| format!("writing {}", file.display()))
}

/// Side of one character cell at scale 1 (px).
pub const GLYPH: i32 = 8;
/// Scale of titles.
pub const TITLE_SCALE: u32 = 2;
/// Height of one legend row (px).
pub const LEGEND_ROW: i32 = 14;
/// Margin [`metre_axes`] needs left of the map: tick labels and the `y (m)` label (px).
pub const AXIS_LEFT: i32 = 48;
/// Margin [`metre_axes`] needs above the map: the `y (m)` label (px).
pub const AXIS_TOP: i32 = 16;
/// Margin [`metre_axes`] needs below the map: tick labels and the `x (m)` label (px).
pub const AXIS_BOTTOM: i32 = 30;

/// Text colour.
pub const INK: RGBColor = RGBColor(25, 25, 25);
/// Secondary text colour (subtitles, axis names).
pub const MUTED: RGBColor = RGBColor(90, 90, 90);
/// Frame and tick colour.
pub const FRAME: RGBColor = RGBColor(110, 110, 110);
/// Light grid colour.
pub const GRID: RGBColor = RGBColor(225, 225, 225);

fn de(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("drawing a figure: {e}")
}

/// The 8 rows of `c` (bit 0 = leftmost pixel); `?` for characters outside ASCII and Latin-1.
fn glyph(c: char) -> [u8; 8] {
    let u = c as usize;
    match u {
        0x20..=0x7e => font8x8::legacy::BASIC_LEGACY[u],
        0xa0..=0xff => font8x8::legacy::LATIN_LEGACY[u - 0xa0],
        _ => font8x8::legacy::BASIC_LEGACY[b'?' as usize],
    }
}

/// Width of `s` at `scale` (px).
pub fn text_width(s: &str, scale: u32) -> i32 {
    s.chars().count() as i32 * GLYPH * scale as i32
}

/// Height of one line of text at `scale` (px).
pub fn text_height(scale: u32) -> i32 {
    GLYPH * scale as i32
}

/// `s` cut to at most `max_px` wide at `scale`, ending in `...` when cut.
pub fn fit(s: &str, max_px: i32, scale: u32) -> String {
    let max = (max_px / (GLYPH * scale as i32)).max(0) as usize;
    if s.chars().count() <= max {
        s.to_string()
    } else if max <= 3 {
        s.chars().take(max).collect()
    } else {
        let mut t: String = s.chars().take(max - 3).collect();
        t.push_str("...");
        t
    }
}

/// Draws `s` with its top-left corner at `(x, y)`, each font pixel a `scale` x `scale` square.
pub fn text(
    area: &Area<'_>,
    x: i32,
    y: i32,
    s: &str,
    colour: RGBColor,
    scale: u32,
) -> anyhow::Result<()> {
    let k = scale.max(1) as i32;
    for (i, c) in s.chars().enumerate() {
        let x0 = x + i as i32 * GLYPH * k;
        for (row, bits) in glyph(c).iter().enumerate() {
            for col in 0..8 {
                if bits >> col & 1 == 0 {
                    continue;
                }
                let (px, py) = (x0 + col * k, y + row as i32 * k);
                for dy in 0..k {
                    for dx in 0..k {
                        area.draw_pixel((px + dx, py + dy), &colour).map_err(de)?;
                    }
                }
            }
        }
    }
    Ok(())
}

/// Horizontal placement of a text relative to its anchor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Align {
    /// The anchor is the left edge.
    Left,
    /// The anchor is the centre.
    Centre,
    /// The anchor is the right edge.
    Right,
}

/// Draws `s` with its top edge at `y`, placed around `x` by `align`.
pub fn text_aligned(
    area: &Area<'_>,
    x: i32,
    y: i32,
    s: &str,
    colour: RGBColor,
    scale: u32,
    align: Align,
) -> anyhow::Result<()> {
    let w = text_width(s, scale);
    let x = match align {
        Align::Left => x,
        Align::Centre => x - w / 2,
        Align::Right => x - w,
    };
    text(area, x, y, s, colour, scale)
}

/// Draws `s` at `(x, y)` on a filled `background` box 2 px larger on every side (for text over
/// a picture); returns the box size.
pub fn label(
    area: &Area<'_>,
    x: i32,
    y: i32,
    s: &str,
    colour: RGBColor,
    scale: u32,
    background: RGBColor,
) -> anyhow::Result<(i32, i32)> {
    let (w, h) = (text_width(s, scale) + 4, text_height(scale) + 4);
    area.draw(&Rectangle::new(
        [(x, y), (x + w - 1, y + h - 1)],
        background.filled(),
    ))
    .map_err(de)?;
    text(area, x + 2, y + 2, s, colour, scale)?;
    Ok((w, h))
}

/// Gap between subtitle lines (px).
const LINE_GAP: i32 = 3;

/// Size of [`title`] (px).
pub fn title_size(title: &str, subtitle: Option<&str>) -> (i32, i32) {
    let mut w = text_width(title, TITLE_SCALE);
    let mut h = text_height(TITLE_SCALE);
    if let Some(s) = subtitle {
        let lines = s.lines().count().max(1) as i32;
        w = w.max(s.lines().map(|l| text_width(l, 1)).max().unwrap_or(0));
        h += 5 + lines * text_height(1) + (lines - 1) * LINE_GAP;
    }
    (w, h)
}

/// Draws a title line (scale [`TITLE_SCALE`]) and an optional subtitle below it (one line per
/// `\n`-separated line, scale 1).
pub fn title(
    area: &Area<'_>,
    x: i32,
    y: i32,
    title: &str,
    subtitle: Option<&str>,
) -> anyhow::Result<(i32, i32)> {
    text(area, x, y, title, INK, TITLE_SCALE)?;
    if let Some(s) = subtitle {
        let mut ly = y + text_height(TITLE_SCALE) + 5;
        for line in s.lines() {
            text(area, x, ly, line, MUTED, 1)?;
            ly += text_height(1) + LINE_GAP;
        }
    }
    Ok(title_size(title, subtitle))
}

/// The tick step for `span` with at most `max_ticks` steps: 1, 2 or 5 times a power of ten.
pub fn nice_step(span: f32, max_ticks: usize) -> f32 {
    let raw = (span / max_ticks.max(1) as f32).max(f32::MIN_POSITIVE);
    let mag = 10f32.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|&s| s >= raw * 0.9999)
        .unwrap_or(10.0 * mag)
}

/// `v` with as many decimals as `step` needs (no `-0`).
pub fn tick_label(v: f32, step: f32) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// Where a top-down map lies in the picture: metres to pixels, x (east) right, y (north) up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapFrame {
    /// Pixel column of the map's left edge.
    pub left: i32,
    /// Pixel row of the map's top edge.
    pub top: i32,
    /// Map width (px).
    pub width: i32,
    /// Map height (px).
    pub height: i32,
    /// World x at the left edge (m).
    pub x_min: f32,
    /// World y at the top edge (m).
    pub y_max: f32,
    /// Pixels per metre.
    pub px_per_m: f32,
}

impl MapFrame {
    /// World x at the right edge (m).
    pub fn x_max(&self) -> f32 {
        self.x_min + self.width as f32 / self.px_per_m
    }

    /// World y at the bottom edge (m).
    pub fn y_min(&self) -> f32 {
        self.y_max - self.height as f32 / self.px_per_m
    }

    /// The pixel of world point `(x, y)` (m), as a float.
    pub fn to_px_f(&self, x: f32, y: f32) -> (f32, f32) {
        (
            self.left as f32 + (x - self.x_min) * self.px_per_m,
            self.top as f32 + (self.y_max - y) * self.px_per_m,
        )
    }

    /// The pixel of world point `(x, y)` (m).
    pub fn to_px(&self, x: f32, y: f32) -> (i32, i32) {
        let (px, py) = self.to_px_f(x, y);
        (px.floor() as i32, py.floor() as i32)
    }

    /// The world point (m) at the centre of map pixel `(col, row)`, counted from the map's
    /// top-left corner.
    pub fn to_world(&self, col: i32, row: i32) -> (f32, f32) {
        (
            self.x_min + (col as f32 + 0.5) / self.px_per_m,
            self.y_max - (row as f32 + 0.5) / self.px_per_m,
        )
    }
}

/// Ticks of `lo..=hi` at multiples of `step`.
fn ticks(lo: f32, hi: f32, step: f32) -> impl Iterator<Item = f32> {
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(move |k| k as f32 * step)
}

/// Draws a frame around the map of `frame`, ticks with metre labels on its bottom and left
/// edges (at least ~50 px apart, at a [`nice_step`]) and the axis names `x (m)` below and
/// `y (m)` above the tick labels. Needs [`AXIS_LEFT`], [`AXIS_TOP`], [`AXIS_BOTTOM`] of margin.
pub fn metre_axes(area: &Area<'_>, frame: &MapFrame) -> anyhow::Result<()> {
    let (l, t) = (frame.left, frame.top);
    let (r, b) = (l + frame.width, t + frame.height);
    area.draw(&Rectangle::new([(l - 1, t - 1), (r, b)], FRAME))
        .map_err(de)?;
    let span = (frame.x_max() - frame.x_min).max(frame.y_max - frame.y_min());
    let max_px = frame.width.max(frame.height);
    let step = nice_step(span, (max_px / 50).max(1) as usize);
    for x in ticks(frame.x_min, frame.x_max(), step) {
        let (px, _) = frame.to_px(x, 0.0);
        area.draw(&PathElement::new(vec![(px, b), (px, b + 4)], FRAME))
            .map_err(de)?;
        text_aligned(area, px, b + 7, &tick_label(x, step), INK, 1, Align::Centre)?;
    }
    for y in ticks(frame.y_min(), frame.y_max, step) {
        let (_, py) = frame.to_px(0.0, y);
        area.draw(&PathElement::new(vec![(l - 5, py), (l - 1, py)], FRAME))
            .map_err(de)?;
        text_aligned(
            area,
            l - 7,
            py - GLYPH / 2,
            &tick_label(y, step),
            INK,
            1,
            Align::Right,
        )?;
    }
    text_aligned(area, (l + r) / 2, b + 19, "x (m)", MUTED, 1, Align::Centre)?;
    text_aligned(area, l - 7, t - 15, "y (m)", MUTED, 1, Align::Right)?;
    Ok(())
}

/// The length of a scale bar (m): the longest 1, 2 or 5 times a power of ten that is at most
/// `max_px` long at `px_per_m`.
pub fn scale_length(px_per_m: f32, max_px: i32) -> f32 {
    let max_m = max_px as f32 / px_per_m;
    let mag = 10f32.powf(max_m.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|&l| l <= max_m * 1.0001)
        .unwrap_or(mag)
}

/// Size of [`scale_bar`] (px).
pub fn scale_bar_size(px_per_m: f32, max_px: i32) -> (i32, i32) {
    let len = scale_length(px_per_m, max_px);
    let w = (len * px_per_m).round() as i32;
    let lbl = text_width(&format!("{} m", tick_label(len, len)), 1);
    (w.max(lbl) + 1, GLYPH + 10)
}

/// Draws a metre scale bar at most `max_px` long: its length label above, a black and white
/// bar with end ticks below.
pub fn scale_bar(
    area: &Area<'_>,
    x: i32,
    y: i32,
    px_per_m: f32,
    max_px: i32,
) -> anyhow::Result<(i32, i32)> {
    let len = scale_length(px_per_m, max_px);
    let w = (len * px_per_m).round() as i32;
    text(area, x, y, &format!("{} m", tick_label(len, len)), INK, 1)?;
    let (y0, y1) = (y + GLYPH + 4, y + GLYPH + 9);
    area.draw(&Rectangle::new([(x, y0), (x + w / 2, y1)], INK.filled()))
        .map_err(de)?;
    area.draw(&Rectangle::new(
        [(x + w / 2, y0), (x + w, y1)],
        WHITE.filled(),
    ))
    .map_err(de)?;
    area.draw(&Rectangle::new([(x, y0), (x + w, y1)], INK))
        .map_err(de)?;
    for px in [x, x + w] {
        area.draw(&PathElement::new(vec![(px, y0 - 3), (px, y1)], INK))
            .map_err(de)?;
    }
    Ok(scale_bar_size(px_per_m, max_px))
}

/// How a legend row shows its item.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Swatch {
    /// A filled square (areas), with a grey border so that light colours show.
    Fill(RGBColor),
    /// A short thick line (paths).
    Line(RGBColor),
    /// A filled dot.
    Dot(RGBColor),
    /// A hollow ring.
    Ring(RGBColor),
    /// A vertical whisker with end caps (intervals).
    Whisker(RGBColor),
    /// Nothing: a row of text only.
    Blank,
}

/// One legend row.
#[derive(Clone, Debug, PartialEq)]
pub struct LegendItem {
    /// The swatch.
    pub swatch: Swatch,
    /// The label.
    pub label: String,
}

impl LegendItem {
    /// A row.
    pub fn new(swatch: Swatch, label: impl Into<String>) -> Self {
        Self {
            swatch,
            label: label.into(),
        }
    }
}

const LEGEND_PAD: i32 = 6;
const SWATCH: i32 = 16;

/// Size of [`legend`] (px).
pub fn legend_size(heading: Option<&str>, items: &[LegendItem]) -> (i32, i32) {
    let rows = items
        .iter()
        .map(|i| SWATCH + 6 + text_width(&i.label, 1))
        .max()
        .unwrap_or(0);
    let head = heading.map_or(0, |h| text_width(h, 1));
    let w = 2 * LEGEND_PAD + rows.max(head);
    let h = 2 * LEGEND_PAD - 4
        + heading.map_or(0, |_| LEGEND_ROW + 2)
        + items.len() as i32 * LEGEND_ROW;
    (w, h)
}

/// Draws a legend box at `(x, y)`: an optional heading, then one row per item (swatch and label).
pub fn legend(
    area: &Area<'_>,
    x: i32,
    y: i32,
    heading: Option<&str>,
    items: &[LegendItem],
) -> anyhow::Result<(i32, i32)> {
    let (w, h) = legend_size(heading, items);
    area.draw(&Rectangle::new(
        [(x, y), (x + w - 1, y + h - 1)],
        WHITE.filled(),
    ))
    .map_err(de)?;
    area.draw(&Rectangle::new(
        [(x, y), (x + w - 1, y + h - 1)],
        RGBColor(170, 170, 170),
    ))
    .map_err(de)?;
    let mut ry = y + LEGEND_PAD;
    if let Some(hd) = heading {
        text(area, x + LEGEND_PAD, ry, hd, INK, 1)?;
        ry += LEGEND_ROW + 2;
    }
    for item in items {
        let (sx, cy) = (x + LEGEND_PAD, ry + GLYPH / 2 - 1);
        let cx = sx + SWATCH / 2;
        match item.swatch {
            Swatch::Fill(c) => {
                let r = [(sx + 2, cy - 5), (sx + SWATCH - 3, cy + 5)];
                area.draw(&Rectangle::new(r, c.filled())).map_err(de)?;
                area.draw(&Rectangle::new(r, RGBColor(140, 140, 140)))
                    .map_err(de)?;
            }
            Swatch::Line(c) => {
                area.draw(&Rectangle::new(
                    [(sx, cy - 1), (sx + SWATCH - 1, cy + 1)],
                    c.filled(),
                ))
                .map_err(de)?;
            }
            Swatch::Dot(c) => {
                area.draw(&Circle::new((cx, cy), 5, c.filled()))
                    .map_err(de)?;
            }
            Swatch::Ring(c) => {
                area.draw(&Circle::new((cx, cy), 5, c.stroke_width(2)))
                    .map_err(de)?;
            }
            Swatch::Whisker(c) => {
                area.draw(&PathElement::new(vec![(cx, cy - 5), (cx, cy + 5)], c))
                    .map_err(de)?;
                for yy in [cy - 5, cy + 5] {
                    area.draw(&PathElement::new(vec![(cx - 3, yy), (cx + 3, yy)], c))
                        .map_err(de)?;
                }
            }
            Swatch::Blank => {}
        }
        text(area, sx + SWATCH + 6, ry, &item.label, INK, 1)?;
        ry += LEGEND_ROW;
    }
    Ok((w, h))
}

/// Size of [`colour_bar`] with a bar `height` px high (px).
pub fn colour_bar_size(width: i32, height: i32) -> (i32, i32) {
    (width, height + 4 + GLYPH)
}

/// Draws a horizontal colour bar `width` x `height` px: `colour(t)` for t from 0 (left) to 1
/// (right), framed, with `labels` (left end, right end) below it.
pub fn colour_bar(
    area: &Area<'_>,
    x: i32,
    y: i32,
    (width, height): (i32, i32),
    colour: &dyn Fn(f32) -> RGBColor,
    labels: (&str, &str),
) -> anyhow::Result<(i32, i32)> {
    for i in 0..width {
        let t = i as f32 / (width - 1).max(1) as f32;
        area.draw(&PathElement::new(
            vec![(x + i, y), (x + i, y + height - 1)],
            colour(t),
        ))
        .map_err(de)?;
    }
    area.draw(&Rectangle::new(
        [(x - 1, y - 1), (x + width, y + height)],
        FRAME,
    ))
    .map_err(de)?;
    text(area, x, y + height + 4, labels.0, INK, 1)?;
    text_aligned(
        area,
        x + width,
        y + height + 4,
        labels.1,
        INK,
        1,
        Align::Right,
    )?;
    Ok(colour_bar_size(width, height))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Draws on a white `w` x `h` RGB buffer and returns it.
    fn render(w: u32, h: u32, f: impl FnOnce(&Area<'_>)) -> Vec<u8> {
        let mut buf = vec![255u8; (w * h * 3) as usize];
        draw_on(&mut buf, w, h, |area| {
            f(area);
            Ok(())
        })
        .unwrap();
        buf
    }

    /// The bounding box `(x0, y0, x1, y1)` (inclusive) of the non-white pixels.
    fn ink_box(buf: &[u8], w: u32) -> Option<(i32, i32, i32, i32)> {
        let mut b: Option<(i32, i32, i32, i32)> = None;
        for (i, px) in buf.chunks(3).enumerate() {
            if px != [255, 255, 255] {
                let (x, y) = ((i as u32 % w) as i32, (i as u32 / w) as i32);
                b = Some(match b {
                    None => (x, y, x, y),
                    Some((a, c, d, e)) => (a.min(x), c.min(y), d.max(x), e.max(y)),
                });
            }
        }
        b
    }

    #[test]
    fn text_width_is_eight_pixels_a_character_times_the_scale() {
        assert_eq!(text_width("abc", 1), 24);
        assert_eq!(text_width("abc", 2), 48);
        assert_eq!(text_width("1.5 m/s °", 1), 72);
        assert_eq!(text_height(3), 24);
        assert_eq!(fit("forest, seed 1", 80, 1), "forest,...");
        assert_eq!(fit("forest", 80, 1), "forest");
    }

    #[test]
    fn text_writes_pixels_only_in_its_box() {
        let buf = render(64, 32, |a| text(a, 4, 6, "Hi", BLACK, 2).unwrap());
        let (x0, y0, x1, y1) = ink_box(&buf, 64).expect("some ink");
        assert!(x0 >= 4 && y0 >= 6, "{x0} {y0}");
        assert!(x1 < 4 + text_width("Hi", 2) && y1 < 6 + text_height(2));
        // Scaled pixels are 2x2 blocks: 'H' has a full-height left stem.
        assert!(x1 - x0 > 16 && y1 - y0 >= 10);
        let dark = buf.chunks(3).filter(|p| p[0] == 0).count();
        assert_eq!(dark % 4, 0);
        // Unknown characters draw as '?'.
        assert_eq!(glyph('€'), glyph('?'));
        assert_ne!(glyph('°'), glyph('?'));
    }

    #[test]
    fn aligned_text_ends_at_the_anchor() {
        let buf = render(100, 20, |a| {
            text_aligned(a, 90, 2, "10", BLACK, 1, Align::Right).unwrap()
        });
        let (x0, _, x1, _) = ink_box(&buf, 100).unwrap();
        assert!(x0 >= 90 - 16 && x1 < 90);
    }

    #[test]
    fn nice_steps_and_labels() {
        assert_eq!(nice_step(55.0, 5), 20.0);
        assert_eq!(nice_step(40.0, 8), 5.0);
        assert_eq!(nice_step(1.0, 10), 0.1);
        assert_eq!(tick_label(-0.0, 5.0), "0");
        assert_eq!(tick_label(-20.0, 10.0), "-20");
        assert_eq!(tick_label(0.5, 0.5), "0.5");
        assert_eq!(scale_length(12.0, 100), 5.0);
        assert_eq!(scale_length(12.0, 130), 10.0);
        assert_eq!(scale_length(10.0, 25), 2.0);
    }

    #[test]
    fn map_frame_round_trips() {
        let f = MapFrame {
            left: 50,
            top: 40,
            width: 660,
            height: 480,
            x_min: -5.0,
            y_max: 20.0,
            px_per_m: 12.0,
        };
        assert_eq!(f.to_px(-5.0, 20.0), (50, 40));
        assert_eq!(f.x_max(), 50.0);
        assert_eq!(f.y_min(), -20.0);
        let (x, y) = f.to_world(120, 240);
        assert_eq!(f.to_px(x, y), (50 + 120, 40 + 240));
    }

    #[test]
    fn blocks_stay_in_their_reported_size() {
        let items = [
            LegendItem::new(Swatch::Fill(RGBColor(70, 70, 70)), "obstacle"),
            LegendItem::new(Swatch::Line(BLUE), "path: arrived"),
            LegendItem::new(Swatch::Dot(GREEN), "start"),
            LegendItem::new(Swatch::Ring(MAGENTA), "first goal"),
            LegendItem::new(Swatch::Whisker(BLACK), "95 % interval"),
        ];
        let (w, h) = legend_size(Some("legend"), &items);
        let buf = render(300, 200, |a| {
            assert_eq!(legend(a, 10, 20, Some("legend"), &items).unwrap(), (w, h));
        });
        let (x0, y0, x1, y1) = ink_box(&buf, 300).unwrap();
        assert_eq!((x0, y0, x1, y1), (10, 20, 10 + w - 1, 20 + h - 1));

        let (w, h) = scale_bar_size(12.0, 100);
        let buf = render(200, 60, |a| {
            scale_bar(a, 5, 5, 12.0, 100).unwrap();
        });
        let (x0, y0, x1, y1) = ink_box(&buf, 200).unwrap();
        assert!(x0 >= 5 && y0 >= 5 && x1 < 5 + w && y1 < 5 + h, "{x1} {y1}");
        assert_eq!(x1 - x0, 60, "a 5 m bar at 12 px/m");

        let sub = Some("planner baseline\nsecond line");
        let (w, h) = title_size("forest, seed 1", sub);
        assert_eq!(h, 16 + 5 + 8 + 3 + 8);
        let buf = render(400, 60, |a| {
            title(a, 3, 3, "forest, seed 1", sub).unwrap();
        });
        let (x0, y0, x1, y1) = ink_box(&buf, 400).unwrap();
        assert!(x0 >= 3 && y0 >= 3 && x1 < 3 + w && y1 < 3 + h);

        let (w, h) = colour_bar_size(120, 10);
        let buf = render(200, 60, |a| {
            colour_bar(
                a,
                20,
                5,
                (120, 10),
                &|t| RGBColor((255.0 * t) as u8, 0, 0),
                ("near", "far"),
            )
            .unwrap();
        });
        let (x0, y0, x1, y1) = ink_box(&buf, 200).unwrap();
        assert!(x0 >= 19 && y0 >= 4 && x1 <= 20 + w && y1 < 5 + h);
    }

    #[test]
    fn axes_label_the_map_in_metres_within_the_margins() {
        let f = MapFrame {
            left: AXIS_LEFT,
            top: AXIS_TOP,
            width: 240,
            height: 120,
            x_min: -5.0,
            y_max: 5.0,
            px_per_m: 12.0,
        };
        let (w, h) = (
            (AXIS_LEFT + 240 + 10) as u32,
            (AXIS_TOP + 120 + AXIS_BOTTOM) as u32,
        );
        let buf = render(w, h, |a| metre_axes(a, &f).unwrap());
        let (x0, y0, x1, y1) = ink_box(&buf, w).unwrap();
        assert!(x0 >= 0 && y0 >= 0 && x1 < w as i32 && y1 < h as i32);
        // Nothing drawn inside the map but the frame.
        let inner = buf
            .chunks(3)
            .enumerate()
            .filter(|(i, p)| {
                let (x, y) = ((*i as u32 % w) as i32, (*i as u32 / w) as i32);
                x > f.left && x < f.left + 239 && y > f.top && y < f.top + 119 && *p != [255; 3]
            })
            .count();
        assert_eq!(inner, 0);
    }
}
