//! The suite's report (`results.json`): the timing and sensing actually flown, and per planner
//! the success rate with its 95 % Wilson interval and episode count, plus paired comparisons
//! of planners over the same episodes (where one arrived and the other did not).

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::metrics::{aggregate, Aggregate};
use super::suite::SuiteResult;
use super::timing::Timing;

/// One planner's suite run.
pub struct Run<'a> {
    /// Planner name (`int8`, `float`, `baseline`).
    pub planner: &'a str,
    /// Its episodes.
    pub result: &'a SuiteResult,
}

/// The timing actually flown.
#[derive(Clone, Debug, Serialize)]
pub struct TimingReport {
    /// `m7-480`, `custom` or `host`.
    pub model: String,
    /// Mean time between plans over all episodes (s).
    pub plan_period_s: f32,
    /// Mean time from a plan's state to the plan being active (s).
    pub latency_s: f32,
    /// Fraction of camera frames dropped because the planner was busy.
    pub dropped_fraction: f32,
    /// The model's parameters.
    pub parameters: Timing,
}

/// The sensing actually flown.
#[derive(Clone, Debug, Serialize)]
pub struct SensingReport {
    /// `realistic` or `ideal`.
    pub model: String,
}

/// One planner's figures.
#[derive(Clone, Debug, Serialize)]
pub struct PlannerReport {
    /// Planner and the weights it flew.
    pub planner: String,
    /// Fraction of episodes arrived without collision.
    pub success_rate: f32,
    /// 95 % Wilson interval `[low, high]`.
    pub ci95: [f32; 2],
    /// Episodes flown.
    pub episodes: usize,
    /// Everything else of the overall aggregate.
    pub overall: Aggregate,
    /// Per maze type and speed.
    pub per_maze_speed: Vec<Aggregate>,
    /// Per density, when the suite has several.
    pub per_density: Vec<Aggregate>,
}

/// Two planners over the same episodes.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Paired {
    /// First planner.
    pub a: String,
    /// Second planner.
    pub b: String,
    /// Episodes both flew.
    pub episodes: usize,
    /// Both arrived.
    pub both: usize,
    /// Only `a` arrived.
    pub only_a: usize,
    /// Only `b` arrived.
    pub only_b: usize,
    /// Neither arrived.
    pub neither: usize,
    /// Exact two-sided McNemar (sign) test p-value of `only_a` against `only_b`.
    pub p_value: f64,
}

/// Everything `results.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Suite preset.
    pub suite: String,
    /// Whether the run flew tuning seeds (not a report).
    pub tuning: bool,
    /// World seeds flown.
    pub seeds: Vec<u64>,
    /// Obstacle densities flown.
    pub densities: Vec<f32>,
    /// Timing.
    pub timing: TimingReport,
    /// Sensing.
    pub sensing: SensingReport,
    /// Per planner, in flying order.
    pub planners: Vec<PlannerReport>,
    /// Every pair of planners.
    pub paired: Vec<Paired>,
}

/// Exact two-sided sign-test p-value of `k` successes of one side among `n` discordant pairs.
pub fn sign_test_p(k: usize, n: usize) -> f64 {
    if n == 0 {
        return 1.0;
    }
    let k = k.min(n - k);
    // 2 * P(X <= k), X ~ Binomial(n, 1/2), capped at 1.
    let mut term = 0.5f64.powi(n as i32);
    let mut cdf = term;
    for i in 0..k {
        term *= (n - i) as f64 / (i + 1) as f64;
        cdf += term;
    }
    (2.0 * cdf).min(1.0)
}

impl Report {
    /// The report of `runs` (all over the same episode grid).
    pub fn new(suite: &str, tuning: bool, runs: &[Run<'_>]) -> Report {
        let all = runs
            .iter()
            .flat_map(|r| r.result.episodes.iter().map(|e| &e.metrics));
        let everything = aggregate("all", 0.0, all);
        let first = runs.first().map(|r| r.result);
        let sim = first.map(|r| r.sim).unwrap_or_default();
        let mut seeds: Vec<u64> = first
            .map(|r| r.episodes.iter().map(|e| e.seed).collect())
            .unwrap_or_default();
        seeds.sort_unstable();
        seeds.dedup();
        let mut densities: Vec<f32> = first
            .map(|r| r.episodes.iter().map(|e| e.density).collect())
            .unwrap_or_default();
        densities.sort_by(f32::total_cmp);
        densities.dedup();
        let planners = runs
            .iter()
            .map(|r| PlannerReport {
                planner: r.result.planner.clone(),
                success_rate: r.result.overall.success_rate,
                ci95: r.result.overall.ci95,
                episodes: r.result.overall.episodes,
                overall: r.result.overall.clone(),
                per_maze_speed: r.result.per_maze_speed.clone(),
                per_density: r.result.per_density.clone(),
            })
            .collect();
        let mut paired = Vec::new();
        for (i, a) in runs.iter().enumerate() {
            for b in &runs[i + 1..] {
                paired.push(pair(a, b));
            }
        }
        Report {
            suite: suite.to_string(),
            tuning,
            seeds,
            densities,
            timing: TimingReport {
                model: sim.timing.name().to_string(),
                plan_period_s: everything.plan_period_s,
                latency_s: everything.latency_s,
                dropped_fraction: everything.dropped_fraction,
                parameters: sim.timing,
            },
            sensing: SensingReport {
                model: sim.sensing.name().to_string(),
            },
            planners,
            paired,
        }
    }

    /// Writes `results.json` in `dir`.
    pub fn save(&self, dir: &Path) -> anyhow::Result<PathBuf> {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("creating {}: {e}", dir.display()))?;
        let path = dir.join("results.json");
        std::fs::write(&path, serde_json::to_string_pretty(self)?)
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
        Ok(path)
    }

    /// The headline for a person: per planner, success with interval and count, then pairs.
    pub fn text(&self) -> String {
        let mut s = format!(
            "\n{} suite{}: timing {} (plan every {:.0} ms, {:.0} ms state-to-active, {:.0} % of frames dropped), sensing {}\n",
            self.suite,
            if self.tuning { " (TUNING RUN, not a report)" } else { "" },
            self.timing.model,
            self.timing.plan_period_s * 1e3,
            self.timing.latency_s * 1e3,
            self.timing.dropped_fraction * 100.0,
            self.sensing.model
        );
        for p in &self.planners {
            s.push_str(&format!(
                "  {:<40} {:>5.1} % arrived (95 % CI {:.1}-{:.1} %, {} of {} episodes)\n",
                p.planner,
                100.0 * p.success_rate,
                100.0 * p.ci95[0],
                100.0 * p.ci95[1],
                p.overall.arrived,
                p.episodes
            ));
        }
        for q in &self.paired {
            s.push_str(&format!(
                "  paired {} vs {}: both {}, only {} {}, only {} {}, neither {} (sign test p = {:.2})\n",
                q.a, q.b, q.both, q.a, q.only_a, q.b, q.only_b, q.neither, q.p_value
            ));
        }
        s
    }
}

fn pair(a: &Run<'_>, b: &Run<'_>) -> Paired {
    let (mut both, mut only_a, mut only_b, mut neither, mut n) = (0, 0, 0, 0, 0);
    for x in &a.result.episodes {
        let Some(y) = b.result.episodes.iter().find(|y| {
            y.maze == x.maze
                && y.seed == x.seed
                && y.scenario == x.scenario
                && y.speed == x.speed
                && y.density == x.density
        }) else {
            continue;
        };
        n += 1;
        match (x.metrics.success(), y.metrics.success()) {
            (true, true) => both += 1,
            (true, false) => only_a += 1,
            (false, true) => only_b += 1,
            (false, false) => neither += 1,
        }
    }
    Paired {
        a: a.planner.to_string(),
        b: b.planner.to_string(),
        episodes: n,
        both,
        only_a,
        only_b,
        neither,
        p_value: sign_test_p(only_a, only_a + only_b),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_test_matches_the_binomial() {
        assert_eq!(sign_test_p(0, 0), 1.0);
        // 0 of 5 discordant pairs for one side: 2 * 0.5^5.
        assert!((sign_test_p(0, 5) - 0.0625).abs() < 1e-12);
        assert!((sign_test_p(5, 5) - 0.0625).abs() < 1e-12);
        // 3 of 6: the whole distribution, capped at 1.
        assert_eq!(sign_test_p(3, 6), 1.0);
        // 1 of 10: 2 * (1 + 10) / 1024.
        assert!((sign_test_p(1, 10) - 22.0 / 1024.0).abs() < 1e-12);
    }
}
