//! The training log: one row per step (and per validation), as CSV beside the checkpoint.

use std::path::Path;

use anyhow::{Context, Result};

/// One row of the loss log.
#[derive(Clone, Debug, PartialEq)]
pub struct LogRow {
    /// Step after which the row was taken.
    pub step: u64,
    /// Epoch.
    pub epoch: usize,
    /// Training samples consumed.
    pub samples: u64,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// `train` or `val`.
    pub split: String,
    /// Total loss.
    pub loss: f32,
    /// Named parts.
    pub parts: Vec<(String, f32)>,
}

/// Writes the log as CSV.
pub fn write_log(path: &Path, rows: &[LogRow]) -> Result<()> {
    let mut names: Vec<String> = Vec::new();
    for r in rows {
        for (k, _) in &r.parts {
            if !names.contains(k) {
                names.push(k.clone());
            }
        }
    }
    let mut w = csv::Writer::from_path(path).with_context(|| format!("{}", path.display()))?;
    let mut header = vec![
        "step".to_string(),
        "epoch".into(),
        "samples".into(),
        "wall_s".into(),
        "split".into(),
        "loss".into(),
    ];
    header.extend(names.iter().cloned());
    w.write_record(&header)?;
    for r in rows {
        let mut rec = vec![
            r.step.to_string(),
            r.epoch.to_string(),
            r.samples.to_string(),
            format!("{:.2}", r.wall_s),
            r.split.clone(),
            format!("{}", r.loss),
        ];
        for n in &names {
            rec.push(
                r.parts
                    .iter()
                    .find(|(k, _)| k == n)
                    .map(|(_, v)| format!("{v}"))
                    .unwrap_or_default(),
            );
        }
        w.write_record(&rec)?;
    }
    w.flush()?;
    Ok(())
}

/// Reads a log written by [`write_log`].
pub fn read_log(path: &Path) -> Result<Vec<LogRow>> {
    let mut r = csv::Reader::from_path(path).with_context(|| format!("{}", path.display()))?;
    let header: Vec<String> = r.headers()?.iter().map(str::to_string).collect();
    let mut rows = Vec::new();
    for rec in r.records() {
        let rec = rec?;
        let f = |i: usize| rec.get(i).unwrap_or("");
        let mut parts = Vec::new();
        for (i, name) in header.iter().enumerate().skip(6) {
            if let Ok(v) = f(i).parse::<f32>() {
                parts.push((name.clone(), v));
            }
        }
        rows.push(LogRow {
            step: f(0).parse()?,
            epoch: f(1).parse()?,
            samples: f(2).parse()?,
            wall_s: f(3).parse()?,
            split: f(4).to_string(),
            loss: f(5).parse()?,
            parts,
        });
    }
    Ok(rows)
}
