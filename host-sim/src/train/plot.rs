//! Loss curves as a PNG, labelled with the bitmap font of [`crate::figure`].
//!
//! Layout: a title (steps, checkpoints) with the legend beside it; the top panel (twice as
//! tall) is the total loss against the step, the panels below are the loss parts in the column
//! order of `loss.csv`, one each, named in their top-left corner. In every panel: light blue =
//! the per-step training value, dark blue = its moving average over 50 steps, red dots = the
//! validation value at each checkpoint. The y range of a panel spans the 1st to 99th percentile
//! of its values (so a few wild early steps do not flatten the curve), labelled at its ends,
//! with a grey zero line when zero is inside it; the x axis spans step 0 to the last step, grey
//! ticks every tenth, labelled with the step below the last panel.

use std::path::Path;

use anyhow::Result;
use plotters::prelude::*;

use crate::figure::{self, Align, LegendItem, Swatch, INK, MUTED};
use crate::train::log::LogRow;

const W: u32 = 900;
const PANEL_H: u32 = 120;
const PAD: i32 = 6;
/// Room left of the panels for the y labels (px).
const LEFT: i32 = 64;
/// Room right of the panels (px).
const RIGHT: i32 = 12;
/// Room above the panels for the title and legend (px).
const HEAD: i32 = 64;
/// Room below the panels for the step labels (px).
const FOOT: i32 = 32;
const TRAIN: RGBColor = RGBColor(170, 200, 240);
const AVERAGE: RGBColor = RGBColor(20, 60, 170);
const VAL: RGBColor = RGBColor(210, 30, 30);

/// A loss value in at most 7 characters.
fn value_label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".to_string()
    } else if !(0.001..10_000.0).contains(&a) {
        format!("{v:.1e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// The values of column `name` (`None`: the total loss) over the rows of `split`.
fn series(rows: &[LogRow], split: &str, name: Option<&str>) -> Vec<(f64, f64)> {
    rows.iter()
        .filter(|r| r.split == split)
        .filter_map(|r| {
            let v = match name {
                None => Some(r.loss),
                Some(n) => r.parts.iter().find(|(k, _)| k == n).map(|(_, v)| *v),
            }?;
            v.is_finite().then_some((r.step as f64, v as f64))
        })
        .collect()
}

fn moving_average(s: &[(f64, f64)], n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(s.len());
    let mut sum = 0.0;
    for (i, &(x, y)) in s.iter().enumerate() {
        sum += y;
        if i >= n {
            sum -= s[i - n].1;
        }
        out.push((x, sum / (i + 1).min(n) as f64));
    }
    out
}

fn robust_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (0.0, 1.0);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    let (lo, hi) = (at(0.01), at(0.99));
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

/// Writes the curves of `rows` to `file`.
pub fn loss_png(file: &Path, rows: &[LogRow]) -> Result<()> {
    let mut names: Vec<String> = Vec::new();
    for r in rows {
        for (k, _) in &r.parts {
            if !names.contains(k) {
                names.push(k.clone());
            }
        }
    }
    let panels: Vec<Option<&str>> = std::iter::once(None)
        .chain(names.iter().map(|n| Some(n.as_str())))
        .collect();
    let heights: Vec<u32> = panels
        .iter()
        .map(|p| if p.is_none() { 2 * PANEL_H } else { PANEL_H })
        .collect();
    let total_h: u32 = heights.iter().sum::<u32>() + (HEAD + FOOT) as u32;
    figure::png_figure(file, W, total_h, |root| {
        let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing {}: {e}", file.display());
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let last_step = rows.iter().map(|r| r.step).max().unwrap_or(1).max(1) as f64;
        let steps = rows.iter().filter(|r| r.split == "train").count();
        let checkpoints = rows.iter().filter(|r| r.split == "val").count();
        let items = [
            LegendItem::new(Swatch::Line(TRAIN), "training loss per step"),
            LegendItem::new(Swatch::Line(AVERAGE), "50-step moving average"),
            LegendItem::new(Swatch::Dot(VAL), "validation (checkpoints)"),
        ];
        let (lw, _) = figure::legend_size(None, &items);
        figure::legend(root, W as i32 - RIGHT - lw, PAD, None, &items)?;
        figure::title(
            root,
            10,
            PAD + 4,
            &format!("Training loss: {} steps", last_step as u64),
            Some(&format!(
            "{steps} training rows, {checkpoints} validation checkpoints; y: 1st-99th percentile"
        )),
        )?;
        let pw = W as i32 - LEFT - RIGHT - 2 * PAD;
        let mut y0 = HEAD;
        for (panel, h) in panels.iter().zip(&heights) {
            let area = root
                .clone()
                .shrink((LEFT, y0), (W - (LEFT + RIGHT) as u32, *h));
            let train = series(rows, "train", *panel);
            let val = series(rows, "val", *panel);
            let avg = moving_average(&train, 50);
            let (lo, hi) = robust_range(train.iter().chain(&val).map(|p| p.1));
            let ph = *h as i32 - 2 * PAD;
            let to_px = |x: f64, y: f64| -> (i32, i32) {
                let px = PAD + (x / last_step * pw as f64).round() as i32;
                let yy = ((y - lo) / (hi - lo)).clamp(0.0, 1.0);
                let py = PAD + ((1.0 - yy) * ph as f64).round() as i32;
                (px, py)
            };
            area.draw(&Rectangle::new(
                [(PAD, PAD), (PAD + pw, PAD + ph)],
                RGBColor(160, 160, 160),
            ))
            .map_err(|e| err(&e))?;
            for i in 1..10 {
                let x = PAD + pw * i / 10;
                area.draw(&PathElement::new(
                    vec![(x, PAD), (x, PAD + ph)],
                    RGBColor(230, 230, 230),
                ))
                .map_err(|e| err(&e))?;
            }
            // y labels at the ends of the range (and zero), left of the panel.
            let ylabel = |y: i32, v: f64| {
                figure::text_aligned(
                    root,
                    LEFT + PAD - 5,
                    y0 + y - figure::GLYPH / 2,
                    &value_label(v),
                    INK,
                    1,
                    Align::Right,
                )
            };
            ylabel(PAD + 4, hi)?;
            ylabel(PAD + ph - 4, lo)?;
            if lo < 0.0 && hi > 0.0 {
                let (_, zy) = to_px(0.0, 0.0);
                area.draw(&PathElement::new(
                    vec![(PAD, zy), (PAD + pw, zy)],
                    RGBColor(150, 150, 150),
                ))
                .map_err(|e| err(&e))?;
                if zy > PAD + 16 && zy < PAD + ph - 16 {
                    ylabel(zy, 0.0)?;
                }
            }
            let line = |s: &[(f64, f64)], c: RGBColor| {
                PathElement::new(
                    s.iter().map(|&(x, y)| to_px(x, y)).collect::<Vec<_>>(),
                    c.stroke_width(1),
                )
            };
            area.draw(&line(&train, TRAIN)).map_err(|e| err(&e))?;
            area.draw(&line(&avg, AVERAGE)).map_err(|e| err(&e))?;
            for &(x, y) in &val {
                area.draw(&Circle::new(to_px(x, y), 3, VAL.filled()))
                    .map_err(|e| err(&e))?;
            }
            let name = panel.unwrap_or("total loss");
            figure::label(&area, PAD + 3, PAD + 3, name, INK, 1, WHITE)?;
            y0 += *h as i32;
        }
        // Step labels below the last panel.
        for i in 0..=10 {
            let x = LEFT + PAD + pw * i / 10;
            let step = (last_step * i as f64 / 10.0).round() as u64;
            figure::text_aligned(root, x, y0, &step.to_string(), INK, 1, Align::Centre)?;
        }
        figure::text_aligned(
            root,
            LEFT + PAD + pw / 2,
            y0 + 14,
            "step",
            MUTED,
            1,
            Align::Centre,
        )?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_of_the_curves() {
        let rows: Vec<LogRow> = (1..=200u64)
            .map(|s| LogRow {
                step: s,
                epoch: 0,
                samples: s * 16,
                wall_s: s as f64,
                split: if s % 50 == 0 { "val" } else { "train" }.into(),
                loss: 1.0 / s as f32,
                parts: vec![("a".into(), -(s as f32).ln())],
            })
            .collect();
        let f = std::env::temp_dir().join(format!("yopo-loss-{}.png", std::process::id()));
        loss_png(&f, &rows).unwrap();
        let bytes = std::fs::read(&f).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        std::fs::remove_file(&f).unwrap();
        assert_eq!(moving_average(&[(0.0, 1.0), (1.0, 3.0)], 50)[1].1, 2.0);
        assert_eq!(value_label(0.0123), "0.012");
        assert_eq!(value_label(-12.34), "-12.3");
        assert_eq!(value_label(123456.0), "1.2e5");
    }
}
