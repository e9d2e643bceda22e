//! Episode metrics and their aggregation per maze type and speed.
//!
//! Definitions (all from the flown trace, world frame):
//!
//! | metric | definition |
//! |---|---|
//! | success | arrived within the arrival radius of the (final) goal, no collision, before the timeout |
//! | mean speed | flown path length / flight time (m/s) |
//! | path efficiency | ideal length / flown length, on arrival only; ideal = straight line start -> goal, or for a switching goal start -> position at the switch -> new goal |
//! | jerk p95 | 95th percentile (nearest rank) of the command jerk, the finite difference of the commanded reference acceleration at the 50 Hz control rate (m/s^3) |
//! | min clearance | minimum over the flight of the signed distance of the drone centre to the nearest obstacle (m); a collision is clearance < drone radius |
//! | planner time | wall-clock time per `Planner::plan` call (us); the only non-deterministic metric |

use serde::Serialize;

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Reached the goal without collision.
    Arrived,
    /// The signed distance fell below the drone radius.
    Collided,
    /// Neither arrived nor collided before the timeout.
    Timeout,
}

impl Outcome {
    /// Lower-case name, as in the CSV.
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Arrived => "arrived",
            Outcome::Collided => "collided",
            Outcome::Timeout => "timeout",
        }
    }
}

/// Metrics of one episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeMetrics {
    /// How the episode ended.
    pub outcome: Outcome,
    /// Flight time (s).
    pub flight_time: f32,
    /// Flown path length (m).
    pub path_length: f32,
    /// Mean speed (m/s).
    pub mean_speed: f32,
    /// Path efficiency (ideal / flown), on arrival only.
    pub path_efficiency: Option<f32>,
    /// 95th percentile of the command jerk (m/s^3).
    pub jerk_p95: f32,
    /// Minimum clearance of the drone centre (m).
    pub min_clearance: f32,
    /// Mean planner time per frame (us).
    pub planner_us_mean: f32,
    /// Maximum planner time per frame (us).
    pub planner_us_max: f32,
    /// Frames planned.
    pub frames: u32,
    /// Frames whose plan carried the braking flag.
    pub braking_frames: u32,
    /// Frames whose plan was a recovery scan, detour or give-up
    /// ([`yopo_core::plan::Manoeuvre`]).
    pub scan_frames: u32,
    /// See `scan_frames`.
    pub detour_frames: u32,
    /// See `scan_frames`.
    pub give_up_frames: u32,
    /// Distance from the final position to the final goal (m).
    pub final_goal_distance: f32,
    /// Camera frames during the flight.
    pub camera_frames: u32,
    /// Camera frames dropped because the planner was busy.
    pub dropped_frames: u32,
    /// Mean time between plans (s), 0 with fewer than two plans.
    pub plan_period_s: f32,
    /// Mean time from the state a plan was made from to the plan being active (s).
    pub latency_s: f32,
    /// Final position (m, world).
    pub final_position: [f32; 3],
}

impl EpisodeMetrics {
    /// Arrival without collision.
    pub fn success(&self) -> bool {
        self.outcome == Outcome::Arrived
    }
}

/// Length of a polyline (m).
pub fn path_length(points: &[[f32; 3]]) -> f32 {
    points
        .windows(2)
        .map(|w| {
            let d = [w[1][0] - w[0][0], w[1][1] - w[0][1], w[1][2] - w[0][2]];
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
        })
        .sum()
}

/// Nearest-rank percentile `q` in `[0, 1]` of `values` (NaN-free); 0 for an empty slice.
pub fn percentile(values: &[f32], q: f32) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    let mut v = values.to_vec();
    v.sort_by(f32::total_cmp);
    let rank = (q * v.len() as f32).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

/// The 95 % Wilson score interval `(low, high)` of a success rate of `successes` in `n`
/// episodes (z = 1.96); `(0, 1)` for no episodes. Unlike the normal approximation it stays
/// inside [0, 1] and is not empty at 0 or n successes, which small suites hit often.
pub fn wilson(successes: usize, n: usize) -> (f32, f32) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (successes.min(n) as f64, n as f64);
    let z = 1.96f64;
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let centre = p + z * z / (2.0 * n);
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    (
        ((centre - half) / denom).max(0.0) as f32,
        ((centre + half) / denom).min(1.0) as f32,
    )
}

/// Command jerk magnitudes from reference accelerations sampled every `dt` seconds.
pub fn command_jerk(acc: &[[f32; 3]], dt: f32) -> Vec<f32> {
    acc.windows(2)
        .map(|w| {
            let d = [w[1][0] - w[0][0], w[1][1] - w[0][1], w[1][2] - w[0][2]];
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() / dt
        })
        .collect()
}

/// Aggregate of the episodes of one group (maze type and speed, or everything).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Aggregate {
    /// Group label, e.g. `forest`.
    pub maze: String,
    /// Deploy speed (m/s); 0 for an all-speeds group.
    pub speed: f32,
    /// Episodes.
    pub episodes: usize,
    /// Fraction of episodes that arrived without collision.
    pub success_rate: f32,
    /// 95 % Wilson interval of the success rate, `[low, high]`.
    pub ci95: [f32; 2],
    /// Episodes that arrived.
    pub arrived: usize,
    /// Episodes that collided.
    pub collisions: usize,
    /// Episodes that timed out.
    pub timeouts: usize,
    /// Mean of the episodes' mean speeds (m/s).
    pub mean_speed: f32,
    /// Mean path efficiency over arrived episodes (`None` if none arrived).
    pub path_efficiency: Option<f32>,
    /// Mean of the episodes' jerk p95 (m/s^3).
    pub jerk_p95: f32,
    /// Minimum clearance over all episodes (m).
    pub min_clearance: f32,
    /// Mean planner time per frame (us), weighted by frames.
    pub planner_us_mean: f32,
    /// Mean time between plans (s).
    pub plan_period_s: f32,
    /// Mean time from a plan's state to the plan being active (s).
    pub latency_s: f32,
    /// Fraction of camera frames dropped because the planner was busy.
    pub dropped_fraction: f32,
}

/// Aggregates `episodes` under the label `maze` and `speed`.
pub fn aggregate<'a>(
    maze: &str,
    speed: f32,
    episodes: impl IntoIterator<Item = &'a EpisodeMetrics>,
) -> Aggregate {
    let eps: Vec<&EpisodeMetrics> = episodes.into_iter().collect();
    let n = eps.len();
    let mean = |f: &dyn Fn(&EpisodeMetrics) -> f32| {
        if n == 0 {
            0.0
        } else {
            eps.iter().map(|e| f(e)).sum::<f32>() / n as f32
        }
    };
    let effs: Vec<f32> = eps.iter().filter_map(|e| e.path_efficiency).collect();
    let frames: u32 = eps.iter().map(|e| e.frames).sum();
    let camera: u32 = eps.iter().map(|e| e.camera_frames).sum();
    let arrived = eps.iter().filter(|e| e.success()).count();
    let (lo, hi) = wilson(arrived, n);
    Aggregate {
        maze: maze.to_string(),
        speed,
        episodes: n,
        success_rate: mean(&|e| if e.success() { 1.0 } else { 0.0 }),
        ci95: [lo, hi],
        arrived,
        collisions: eps
            .iter()
            .filter(|e| e.outcome == Outcome::Collided)
            .count(),
        timeouts: eps.iter().filter(|e| e.outcome == Outcome::Timeout).count(),
        mean_speed: mean(&|e| e.mean_speed),
        path_efficiency: if effs.is_empty() {
            None
        } else {
            Some(effs.iter().sum::<f32>() / effs.len() as f32)
        },
        jerk_p95: mean(&|e| e.jerk_p95),
        min_clearance: eps
            .iter()
            .map(|e| e.min_clearance)
            .fold(f32::INFINITY, f32::min),
        planner_us_mean: if frames == 0 {
            0.0
        } else {
            eps.iter()
                .map(|e| e.planner_us_mean * e.frames as f32)
                .sum::<f32>()
                / frames as f32
        },
        plan_period_s: mean(&|e| e.plan_period_s),
        latency_s: mean(&|e| e.latency_s),
        dropped_fraction: if camera == 0 {
            0.0
        } else {
            eps.iter().map(|e| e.dropped_frames).sum::<u32>() as f32 / camera as f32
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_known_values() {
        let (lo, hi) = wilson(8, 10);
        assert!(
            (lo - 0.490).abs() < 5e-4 && (hi - 0.943).abs() < 5e-4,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson(0, 10);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.278).abs() < 5e-4, "{hi}");
        let (lo, hi) = wilson(10, 10);
        assert!((lo - 0.722).abs() < 5e-4 && hi == 1.0, "{lo}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
    }

    fn ep(outcome: Outcome, eff: Option<f32>, speed: f32, clearance: f32) -> EpisodeMetrics {
        EpisodeMetrics {
            outcome,
            flight_time: 10.0,
            path_length: 10.0 * speed,
            mean_speed: speed,
            path_efficiency: eff,
            jerk_p95: 2.0,
            min_clearance: clearance,
            planner_us_mean: 100.0,
            planner_us_max: 200.0,
            frames: 300,
            braking_frames: 0,
            scan_frames: 0,
            detour_frames: 0,
            give_up_frames: 0,
            camera_frames: 300,
            dropped_frames: 0,
            plan_period_s: 1.0 / 30.0,
            latency_s: 0.02,
            final_goal_distance: 0.5,
            final_position: [20.0, 0.0, 2.0],
        }
    }

    #[test]
    fn path_length_of_a_right_angle() {
        let pts = [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 4.0, 0.0]];
        assert!((path_length(&pts) - 7.0).abs() < 1e-6);
        assert_eq!(path_length(&pts[..1]), 0.0);
    }

    #[test]
    fn percentile_is_nearest_rank() {
        let v: Vec<f32> = (1..=100).rev().map(|i| i as f32).collect();
        assert_eq!(percentile(&v, 0.95), 95.0);
        assert_eq!(percentile(&v, 1.0), 100.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&[7.0], 0.95), 7.0);
        assert_eq!(percentile(&[], 0.95), 0.0);
    }

    #[test]
    fn command_jerk_of_a_ramp() {
        // Acceleration rising 1 m/s^2 per 0.02 s step along x: jerk 50 m/s^3.
        let acc: Vec<[f32; 3]> = (0..5).map(|i| [i as f32, 0.0, 0.0]).collect();
        let j = command_jerk(&acc, 0.02);
        assert_eq!(j.len(), 4);
        assert!(j.iter().all(|&x| (x - 50.0).abs() < 1e-3));
    }

    #[test]
    fn aggregate_counts_and_means() {
        let eps = [
            ep(Outcome::Arrived, Some(0.9), 4.0, 0.8),
            ep(Outcome::Arrived, Some(0.7), 5.0, 0.6),
            ep(Outcome::Collided, None, 3.0, 0.1),
            ep(Outcome::Timeout, None, 0.0, 1.5),
        ];
        let a = aggregate("forest", 6.0, &eps);
        assert_eq!(a.episodes, 4);
        assert!((a.success_rate - 0.5).abs() < 1e-6);
        assert_eq!((a.collisions, a.timeouts), (1, 1));
        assert!((a.path_efficiency.unwrap() - 0.8).abs() < 1e-6);
        assert!((a.mean_speed - 3.0).abs() < 1e-6);
        assert!((a.min_clearance - 0.1).abs() < 1e-6);
        assert!((a.planner_us_mean - 100.0).abs() < 1e-3);
        let none = aggregate("walls", 3.0, &eps[2..]);
        assert_eq!(none.path_efficiency, None);
        assert_eq!(none.success_rate, 0.0);
    }
}
