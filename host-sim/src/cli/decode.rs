//! `yopo decode`: decode one raw head output and print the 15 candidates and the plan.
//!
//! It exercises the whole decoding half of the core (`decode` -> `select` -> `minco` -> `plan`) on a recorded or generated head output.
//!
//! ## Raw head-output file format
//!
//! Exactly `15 * 35 = 525` little-endian IEEE-754 `f32` values (2100 bytes), no header, in
//! **HWC** order: value `k * 35 + ch` is channel `ch` of anchor cell `k`, with `k = r * 5 + c`
//! in image order (row `r` from the top, column `c` from the left). Channels as in
//! `docs/DECODE.md`: 0-13 trajectory (tanh), 14 score (softplus), 15-24 corridor mu
//! (sigmoid), 25-34 corridor scale b (sigmoid). `yopo decode --generate SEED --write FILE`
//! writes such a file.
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use yopo_core::anchor::{anchors, lattice_id};
use yopo_core::config::{PlannerConfig, HEAD_CHANNELS, N_ANCHORS};
use yopo_core::decode::{decode_all, RawHead, RAW_LEN};
use yopo_core::observe::State;
use yopo_core::plan::{plan_from_selection, PlanFlags, NO_ANCHOR};
use yopo_core::select::{is_admitted, select};

/// Arguments of `yopo decode`.
#[derive(Args, Debug)]
pub struct DecodeArgs {
    /// Raw head-output file: 525 little-endian f32, HWC (k*35 + ch). Without FILE (and without
    /// --generate) a head output generated from seed 0 is decoded.
    pub file: Option<PathBuf>,
    /// Generate a plausible random head output from this seed instead of reading FILE.
    #[arg(long, value_name = "SEED", conflicts_with = "file")]
    pub generate: Option<u64>,
    /// Also write the decoded head output to this file (same format).
    #[arg(long, value_name = "PATH")]
    pub write: Option<PathBuf>,
    /// Deploy speed (m/s).
    #[arg(long, default_value_t = 6.0)]
    pub speed: f32,
    /// Top-k continuity (1 = off).
    #[arg(long, default_value_t = 1)]
    pub topk: u8,
    /// Body-frame velocity at plan time, m/s: x,y,z.
    #[arg(long, value_delimiter = ',', default_values_t = [4.0, 0.0, 0.0], allow_negative_numbers = true)]
    pub vel: Vec<f32>,
    /// Body-frame acceleration at plan time, m/s^2: x,y,z.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.0, 0.0], allow_negative_numbers = true)]
    pub acc: Vec<f32>,
    /// Goal relative to the drone, body frame, m: x,y,z.
    #[arg(long, value_delimiter = ',', default_values_t = [20.0, 0.0, 0.0], allow_negative_numbers = true)]
    pub goal: Vec<f32>,
}

/// Parses a raw head-output file's bytes (see the module docs).
pub fn parse_raw(bytes: &[u8]) -> Result<RawHead> {
    if bytes.len() != RAW_LEN * 4 {
        bail!(
            "raw head output must be {} bytes ({} little-endian f32), got {}",
            RAW_LEN * 4,
            RAW_LEN,
            bytes.len()
        );
    }
    let mut raw = [0.0f32; RAW_LEN];
    for (v, b) in raw.iter_mut().zip(bytes.chunks_exact(4)) {
        *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
    Ok(raw)
}

/// Serialises a raw head output (see the module docs).
pub fn raw_to_bytes(raw: &RawHead) -> Vec<u8> {
    raw.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// A plausible head output: trajectory channels spread over the tanh range, scores with a
/// clear winner now and then, corridors of which some pass admission. Seeded (ChaCha8).
pub fn generate(seed: u64) -> RawHead {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut raw = [0.0f32; RAW_LEN];
    for cell in raw.chunks_exact_mut(HEAD_CHANNELS) {
        let clear: f32 = rng.random_range(-1.0..3.0);
        for (ch, v) in cell.iter_mut().enumerate() {
            *v = match ch {
                0..=11 => rng.random_range(-1.0..1.0),
                12..=13 => rng.random_range(-0.2..0.8),
                14 => rng.random_range(-2.0..3.0),
                15..=24 => clear + rng.random_range(-1.0..1.0),
                _ => rng.random_range(-2.0..2.0),
            };
        }
    }
    raw
}

fn vec3(v: &[f32], name: &str) -> Result<[f32; 3]> {
    match v {
        [x, y, z] => Ok([*x, *y, *z]),
        _ => bail!("--{name} needs three comma-separated values"),
    }
}

/// Upstream lattice id of image index `k` for display (`?` out of range).
fn lattice_label(k: usize) -> String {
    lattice_id(k).map_or_else(|| "?".to_string(), |id| id.to_string())
}

fn fmt3(v: [f32; 3]) -> String {
    format!("{:6.2} {:6.2} {:6.2}", v[0], v[1], v[2])
}

/// Runs `yopo decode`.
pub fn run(args: DecodeArgs) -> Result<()> {
    let mut config = PlannerConfig::at_speed(args.speed);
    config.topk = args.topk;
    config
        .validate()
        .map_err(|e| anyhow::anyhow!("invalid configuration: {e}"))?;
    let state = State {
        vel: vec3(&args.vel, "vel")?,
        acc: vec3(&args.acc, "acc")?,
        goal: vec3(&args.goal, "goal")?,
    };
    let (raw, source) = match (&args.file, args.generate) {
        (Some(path), _) => {
            let bytes =
                std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            let raw = parse_raw(&bytes).with_context(|| format!("parsing {}", path.display()))?;
            (raw, format!("file {}", path.display()))
        }
        (None, seed) => {
            let seed = seed.unwrap_or(0);
            (generate(seed), format!("generated, seed {seed}"))
        }
    };
    if let Some(path) = &args.write {
        std::fs::write(path, raw_to_bytes(&raw))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    print!("{}", report(&config, &state, &raw, &source));
    Ok(())
}

/// The printed report (candidate table and plan), as a string.
pub fn report(config: &PlannerConfig, state: &State, raw: &RawHead, source: &str) -> String {
    let mut out = String::new();
    let candidates = decode_all(config, raw);
    let selection = select(config, &candidates, None);
    let plan = plan_from_selection(config, state, &candidates, &selection, PlanFlags::default());
    let an = anchors(config);
    let th = config.admission_threshold();
    let _ = writeln!(
        out,
        "head output: {source}; deploy speed {:.2} m/s (time scale {:.3}); admission: min(mu-b) >= {th:.5}",
        config.deploy_speed,
        config.time_scale()
    );
    let _ = writeln!(
        out,
        "state (body FLU): vel [{}] m/s  acc [{}] m/s^2  goal [{}] m\n",
        fmt3(state.vel),
        fmt3(state.acc),
        fmt3(state.goal)
    );
    let _ = writeln!(
        out,
        "  k lat  yaw  pit  inner x/y/z (m)       |in|  tail x/y/z (m)         T0    T1    score  min(mu-b) adm"
    );
    for (k, c) in candidates.iter().enumerate() {
        let mark = if selection.index == Some(k as u8) {
            '>'
        } else {
            ' '
        };
        let (yaw, pitch) = (an[k].yaw.to_degrees(), an[k].pitch.to_degrees());
        if !c.valid {
            let _ = writeln!(
                out,
                "{mark}{k:2} {:>3} {yaw:4.0} {pitch:4.0}  invalid (non-finite raw values)",
                lattice_label(k)
            );
            continue;
        }
        let r = c.inner.iter().map(|x| x * x).sum::<f32>().sqrt();
        let _ = writeln!(
            out,
            "{mark}{k:2} {:>3} {yaw:4.0} {pitch:4.0}  {}  {r:5.2}  {}  {:5.2} {:5.2}  {:6.3}  {:8.4}  {}",
            lattice_label(k),
            fmt3(c.inner),
            fmt3(c.tail_pos),
            c.durations[0],
            c.durations[1],
            c.score,
            c.corridor_lower_bound(),
            if is_admitted(config, c) { "yes" } else { "no" }
        );
    }
    let flags: Vec<&str> = plan.flags.iter_names().collect();
    let anchor = if plan.anchor == NO_ANCHOR {
        "none (stop from the current state)".to_string()
    } else {
        format!(
            "{} (lattice id {})",
            plan.anchor,
            lattice_label(plan.anchor as usize)
        )
    };
    let tr = &plan.trajectory;
    let _ = writeln!(
        out,
        "\nplan: anchor {anchor}; score {:.3}; flags [{}]",
        plan.score,
        flags.join(", ")
    );
    let _ = writeln!(
        out,
        "      T0 {:.3} s, T1 {:.3} s, total {:.3} s; max speed {:.2} m/s (limit {:.2}); max acc {:.2} m/s^2 (limit {:.2}); jerk energy {:.1} m^2/s^5",
        tr.durations[0],
        tr.durations[1],
        tr.duration(),
        tr.max_speed(),
        config.vel_max(),
        tr.max_acceleration(),
        config.acc_max(),
        tr.jerk_energy()
    );
    let _ = writeln!(
        out,
        "\n     t (s)  position x/y/z (m)    velocity x/y/z (m/s)"
    );
    let n = 8;
    for i in 0..=n {
        let t = tr.duration() * i as f32 / n as f32;
        let (pva, _) = plan.sample(t);
        let _ = writeln!(out, "  {t:8.3}  {}  {}", fmt3(pva.p), fmt3(pva.v));
    }
    debug_assert_eq!(candidates.len(), N_ANCHORS);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_format_round_trips_and_rejects_wrong_sizes() {
        let raw = generate(7);
        let bytes = raw_to_bytes(&raw);
        assert_eq!(bytes.len(), 2100);
        let back = parse_raw(&bytes).unwrap();
        assert_eq!(back.map(f32::to_bits), raw.map(f32::to_bits));
        assert!(parse_raw(&bytes[..2096]).is_err());
        // Little-endian, HWC: value 36 is channel 1 of cell 1.
        let f = f32::from_le_bytes(bytes[36 * 4..37 * 4].try_into().unwrap());
        assert_eq!(f, raw[HEAD_CHANNELS + 1]);
    }

    #[test]
    fn generation_is_seeded_and_report_names_the_choice() {
        assert_eq!(generate(3).map(f32::to_bits), generate(3).map(f32::to_bits));
        assert_ne!(generate(3).map(f32::to_bits), generate(4).map(f32::to_bits));
        let cfg = PlannerConfig::UPSTREAM;
        let state = State {
            vel: [4.0, 0.0, 0.0],
            acc: [0.0; 3],
            goal: [20.0, 0.0, 0.0],
        };
        let text = report(&cfg, &state, &generate(0), "test");
        assert!(text.contains("plan: anchor"));
        assert_eq!(text.lines().filter(|l| l.starts_with('>')).count(), 1);
        let mut raw = generate(0);
        raw.iter_mut().for_each(|v| *v = f32::NAN);
        let text = report(&cfg, &state, &raw, "nan");
        assert!(text.contains("all_invalid"));
        assert!(text.contains("none (stop from the current state)"));
    }
}
