//! Selection: which of the 15 candidates the drone flies.
//!
//! Upstream `select_action`, restated:
//!
//! 1. **Admission.** A candidate is admitted when its predicted corridor keeps the admission
//!    clearance everywhere: `min_i (mu_i - b_i) >= 1 - exp(-r / lambda)`, with `mu_i - b_i` a
//!    lower bound of the warped clearance `1 - exp(-d / lambda)` at ball `i`, `r` the
//!    admission radius (0.05 m) and `lambda` the warp length (2 m): threshold 0.02469.
//! 2. **Argmax.** Among admitted candidates the highest score wins (scores are trained with a
//!    cross-entropy ranking loss, so higher is better).
//! 3. **Braking fallback.** If none is admitted, the highest-scoring *valid* candidate is
//!    returned with `brake = true` (upstream then keeps the last command and yaws towards the
//!    goal). If no candidate is valid at all, there is nothing to return: `index = None`,
//!    `brake = true`, `all_invalid = true`, and [`crate::plan`] builds a trajectory that stops
//!    from the current state.
//! 4. **Tie-break.** Equal scores go to the lowest image index, so the result is
//!    deterministic.
//! 5. **Top-k continuity** (`config.topk > 1`, upstream default 1 = off): among the `k`
//!    best-scoring admitted candidates the one whose inner waypoint is closest to the previous
//!    plan's is chosen (ties again to the better rank), which suppresses flicker between
//!    near-equal homotopies.
//!
//! A candidate with any non-finite field counts as invalid here too, so hand-made candidates
//! cannot smuggle NaN into the choice.
use crate::config::{PlannerConfig, N_ANCHORS};
use crate::decode::Candidate;

/// The outcome of [`select`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Selection {
    /// Image index of the chosen candidate; `None` when no candidate is valid.
    pub index: Option<u8>,
    /// No candidate was admitted (the chosen one, if any, is the best valid one).
    pub brake: bool,
    /// No candidate was valid.
    pub all_invalid: bool,
    /// Top-k continuity chose another candidate than the best-scoring admitted one.
    pub continuity: bool,
    /// Bit `k` set when candidate `k` was admitted.
    pub admitted: u16,
}

/// Valid and every field finite (a hand-made candidate may carry NaN anywhere; the corridor
/// fold alone would skip a NaN ball).
fn usable(c: &Candidate) -> bool {
    let vectors = [c.inner, c.tail_pos, c.tail_vel, c.tail_acc];
    c.valid
        && c.score.is_finite()
        && vectors.iter().flatten().all(|x| x.is_finite())
        && c.durations.iter().all(|x| x.is_finite())
        && c.corridor_mu.iter().all(|x| x.is_finite())
        && c.corridor_b.iter().all(|x| x.is_finite())
}

/// Whether `c` is valid and its corridor passes admission under `config`.
pub fn is_admitted(config: &PlannerConfig, c: &Candidate) -> bool {
    usable(c) && c.corridor_lower_bound() >= config.admission_threshold()
}

fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// Chooses a candidate (see the module docs). `previous_inner` is the previous plan's inner
/// waypoint in the current body frame (m); it is used only when `config.topk > 1`.
pub fn select(
    config: &PlannerConfig,
    candidates: &[Candidate; N_ANCHORS],
    previous_inner: Option<[f32; 3]>,
) -> Selection {
    select_ranked(config, candidates, previous_inner).0
}

/// [`select`], with the admitted candidates' image indices ranked by score (descending, equal
/// scores in index order): the first `.1` entries of `.0`.
pub fn select_ranked(
    config: &PlannerConfig,
    candidates: &[Candidate; N_ANCHORS],
    previous_inner: Option<[f32; 3]>,
) -> (Selection, ([u8; N_ANCHORS], usize)) {
    let mut admitted = 0u16;
    // Admitted indices ranked by score, descending; insertion keeps equal scores in index
    // order (stable), which is the tie-break.
    let mut ranked = [0u8; N_ANCHORS];
    let mut n_ranked = 0usize;
    for (k, c) in candidates.iter().enumerate() {
        if !is_admitted(config, c) {
            continue;
        }
        admitted |= 1 << k;
        let mut pos = n_ranked;
        while pos > 0 {
            let better = ranked
                .get(pos - 1)
                .and_then(|&j| candidates.get(j as usize))
                .is_some_and(|p| p.score >= c.score);
            if better {
                break;
            }
            pos -= 1;
        }
        if let Some(slot) = ranked.get_mut(pos..=n_ranked) {
            slot.rotate_right(1);
            if let Some(first) = slot.first_mut() {
                *first = k as u8;
            }
        }
        n_ranked += 1;
    }

    if let Some(&best) = ranked.first().filter(|_| n_ranked > 0) {
        let mut chosen = best;
        let k = (config.topk as usize).clamp(1, n_ranked);
        if let Some(prev) = previous_inner.filter(|p| k > 1 && p.iter().all(|x| x.is_finite())) {
            let mut best_d = f32::INFINITY;
            for &j in ranked.iter().take(k) {
                if let Some(c) = candidates.get(j as usize) {
                    let d = dist2(c.inner, prev);
                    if d < best_d {
                        best_d = d;
                        chosen = j;
                    }
                }
            }
        }
        let selection = Selection {
            index: Some(chosen),
            brake: false,
            all_invalid: false,
            continuity: chosen != best,
            admitted,
        };
        return (selection, (ranked, n_ranked));
    }

    // Nothing admitted: best valid candidate, flagged.
    let mut best: Option<(u8, f32)> = None;
    for (k, c) in candidates.iter().enumerate() {
        if usable(c) && best.is_none_or(|(_, s)| c.score > s) {
            best = Some((k as u8, c.score));
        }
    }
    let selection = Selection {
        index: best.map(|(k, _)| k),
        brake: true,
        all_invalid: best.is_none(),
        continuity: false,
        admitted,
    };
    (selection, (ranked, 0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::CORRIDOR_BALLS;

    /// A valid candidate with score `score` and a flat corridor of lower bound `lb`.
    fn cand(score: f32, lb: f32, inner: [f32; 3]) -> Candidate {
        Candidate {
            valid: true,
            inner,
            tail_pos: [5.0, 0.0, 0.0],
            tail_vel: [0.0; 3],
            tail_acc: [0.0; 3],
            durations: [0.8, 0.8],
            score,
            corridor_mu: [lb + 0.1; CORRIDOR_BALLS],
            corridor_b: [0.1; CORRIDOR_BALLS],
        }
    }

    const SAFE: f32 = 0.5;
    const UNSAFE: f32 = 0.0;

    #[test]
    fn non_finite_fields_are_never_admitted() {
        let cfg = PlannerConfig::default();
        let good = cand(1.0, SAFE, [1.0, 0.0, 0.0]);
        assert!(is_admitted(&cfg, &good));
        let mut bad = [good; 8];
        bad[0].corridor_mu[3] = f32::NAN; // skipped by the f32::min fold before
        bad[1].corridor_b[0] = f32::NAN;
        bad[2].tail_pos[1] = f32::NAN;
        bad[3].tail_vel[2] = f32::INFINITY;
        bad[4].tail_acc[0] = f32::NEG_INFINITY;
        bad[5].durations[1] = f32::NAN;
        bad[6].corridor_b[9] = f32::NEG_INFINITY;
        bad[7].inner[0] = f32::NAN;
        for (i, c) in bad.iter().enumerate() {
            assert!(!is_admitted(&cfg, c), "{i}");
            if i < 2 {
                assert!(c.corridor_lower_bound().is_nan(), "{i}");
            }
        }
        let mut cs = all(1.0, SAFE);
        cs[0] = bad[0];
        cs[0].score = 100.0;
        assert_ne!(select(&cfg, &cs, None).index, Some(0));
    }

    fn all(score: f32, lb: f32) -> [Candidate; N_ANCHORS] {
        [cand(score, lb, [1.0, 0.0, 0.0]); N_ANCHORS]
    }

    #[test]
    fn admission_uses_the_worst_ball_against_the_threshold() {
        let cfg = PlannerConfig::UPSTREAM;
        let th = cfg.admission_threshold();
        let mut c = cand(1.0, SAFE, [1.0, 0.0, 0.0]);
        assert!(is_admitted(&cfg, &c));
        // One ball below the threshold rejects the candidate.
        c.corridor_mu[7] = c.corridor_b[7] + th * 0.99;
        assert!(!is_admitted(&cfg, &c));
        // Exactly at the threshold (computed the same way) is admitted.
        let mut c = cand(1.0, SAFE, [1.0, 0.0, 0.0]);
        c.corridor_b = [0.0; CORRIDOR_BALLS];
        c.corridor_mu = [th; CORRIDOR_BALLS];
        assert!(is_admitted(&cfg, &c));
        // Invalid never admitted.
        c.valid = false;
        assert!(!is_admitted(&cfg, &c));
    }

    #[test]
    fn argmax_among_admitted_only() {
        let cfg = PlannerConfig::UPSTREAM;
        let mut cs = all(1.0, SAFE);
        cs[3] = cand(9.0, UNSAFE, [1.0, 0.0, 0.0]); // best score, not admitted
        cs[11] = cand(5.0, SAFE, [1.0, 0.0, 0.0]); // best admitted
        let s = select(&cfg, &cs, None);
        assert_eq!(s.index, Some(11));
        assert!(!s.brake && !s.all_invalid && !s.continuity);
        assert_eq!(s.admitted, 0x7fff & !(1 << 3));
    }

    #[test]
    fn braking_fallback_when_none_admitted() {
        let cfg = PlannerConfig::UPSTREAM;
        let mut cs = all(1.0, UNSAFE);
        cs[6].score = 4.0;
        cs[2] = Candidate::INVALID;
        let s = select(&cfg, &cs, None);
        assert_eq!(s.index, Some(6));
        assert!(s.brake && !s.all_invalid);
        assert_eq!(s.admitted, 0);
        // An invalid candidate with a huge score never wins.
        let mut cs = all(1.0, UNSAFE);
        cs[0] = Candidate {
            score: 100.0,
            ..Candidate::INVALID
        };
        assert_eq!(select(&cfg, &cs, None).index, Some(1));
    }

    #[test]
    fn all_invalid_is_flagged() {
        let cfg = PlannerConfig::UPSTREAM;
        let mut cs = [Candidate::INVALID; N_ANCHORS];
        let s = select(&cfg, &cs, None);
        assert_eq!(s.index, None);
        assert!(s.brake && s.all_invalid);
        // Non-finite fields count as invalid.
        cs[4] = cand(f32::NAN, SAFE, [1.0, 0.0, 0.0]);
        cs[5] = cand(1.0, SAFE, [f32::INFINITY, 0.0, 0.0]);
        let s = select(&cfg, &cs, None);
        assert_eq!(s.index, None);
        assert!(s.all_invalid);
    }

    #[test]
    fn ties_go_to_the_lowest_image_index() {
        let cfg = PlannerConfig::UPSTREAM;
        let mut cs = all(1.0, UNSAFE);
        cs[9] = cand(3.0, SAFE, [1.0, 0.0, 0.0]);
        cs[4] = cand(3.0, SAFE, [1.0, 0.0, 0.0]);
        cs[12] = cand(3.0, SAFE, [1.0, 0.0, 0.0]);
        assert_eq!(select(&cfg, &cs, None).index, Some(4));
        // Braking path too.
        let mut cs = all(2.0, UNSAFE);
        cs[0] = Candidate::INVALID;
        assert_eq!(select(&cfg, &cs, None).index, Some(1));
        // All equal and admitted.
        assert_eq!(select(&cfg, &all(1.0, SAFE), None).index, Some(0));
    }

    #[test]
    fn topk_continuity_picks_the_closest_of_the_k_best() {
        let mut cfg = PlannerConfig::UPSTREAM;
        let mut cs = all(1.0, SAFE);
        cs[0] = cand(10.0, SAFE, [5.0, 3.0, 0.0]);
        cs[1] = cand(9.0, SAFE, [5.0, 0.0, 0.0]);
        cs[2] = cand(8.0, SAFE, [5.0, -3.0, 0.0]);
        cs[3] = cand(7.0, SAFE, [5.0, -6.0, 0.0]); // closest, but 4th best
        let prev = Some([5.0, -6.0, 0.0]);
        // Off (topk = 1): best score.
        assert_eq!(select(&cfg, &cs, prev).index, Some(0));
        cfg.topk = 3;
        let s = select(&cfg, &cs, prev);
        assert_eq!(s.index, Some(2));
        assert!(s.continuity);
        cfg.topk = 4;
        assert_eq!(select(&cfg, &cs, prev).index, Some(3));
        // No previous plan, or a non-finite one: best score.
        assert_eq!(select(&cfg, &cs, None).index, Some(0));
        assert_eq!(select(&cfg, &cs, Some([f32::NAN; 3])).index, Some(0));
        // Equidistant: the better-ranked one.
        let s = select(&cfg, &cs, Some([5.0, 1.5, 0.0]));
        assert_eq!(s.index, Some(0));
        // Only admitted candidates take part.
        cs[1].corridor_mu = [0.0; CORRIDOR_BALLS];
        cfg.topk = 2;
        assert_eq!(select(&cfg, &cs, Some([5.0, -1.0, 0.0])).index, Some(2));
    }
}
