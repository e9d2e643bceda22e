//! Watchdogs of the link: states that stop, go backwards or jump; a peer whose heartbeats stop.
//!
//! Time is passed in, as microseconds of the caller's monotonic clock (`now_us`: a timer on the
//! co-processor, a fake clock in tests), never read here, so every decision is deterministic.
//! The states carry the flight controller's clock (`StateMsg::timestamp_us`); the two clocks
//! are never compared directly, only their advance since the last accepted state.
//!
//! Planner side, [`StateWatch`]:
//!
//! | event | what the watch does | what the planner sends |
//! |---|---|---|
//! | a state, fresh and consistent | accepts it | plans from it |
//! | a state not finite | refuses it ([`StateRefusal::NotFinite`]) | a `StateInvalid` fault |
//! | a stamp at or before the last accepted one | refuses it ([`StateRefusal::Backwards`]) | nothing (a duplicate or a reordered frame) |
//! | a stamp further ahead than the local clock advanced, plus the tolerance | refuses it ([`StateRefusal::Jump`]) | nothing |
//! | no accepted state for `state_timeout_us` | [`StateWatch::poll`] raises an [`Alarm`] (`StateTimeout`, age in ms), repeated every `alarm_repeat_us` | the fault, and [`StateWatch::braking_plan`]: a stop from the last state, flagged `braking` |
//! | the first state after a timeout | accepts it whatever its stamp (the flight controller may have restarted its clock) | plans again |
//!
//! The planner's own inference time, [`InferenceWatch`]: an inference longer than
//! `inference_budget_us` raises [`FaultCode::InferenceOverrun`] with its length.
//!
//! Flight-controller side, [`PeerWatch`]: the planner is lost when its last heartbeat is more
//! than `missed_heartbeats` periods old (3 x 100 ms by default, as `Heartbeat` documents); and
//! a plan is flown only while [`crate::link::PlanMsg::is_current`].

use super::message::{FaultCode, PlanMsg, StateMsg};
use crate::config::PlannerConfig;
use crate::minco::Pva;
use crate::plan::{Plan, PlanFlags};

/// Timeouts and tolerances of the watches (µs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WatchConfig {
    /// No accepted state for longer than this: the state is stale (50 ms: five 100 Hz states).
    pub state_timeout_us: u64,
    /// How much further a state's stamp may advance than the local clock did since the last
    /// accepted state (clock drift, transmission jitter).
    pub clock_tolerance_us: u64,
    /// A stale state raises its alarm again after this long.
    pub alarm_repeat_us: u64,
    /// The peer's heartbeat period (100 ms: 10 Hz).
    pub heartbeat_period_us: u64,
    /// Missed heartbeats after which the peer is lost.
    pub missed_heartbeats: u32,
    /// Longest inference the planner accepts of itself (µs); a longer one is reported
    /// ([`InferenceWatch`]). 150 ms: the compact model's worst case on a 480 MHz Cortex-M7 is
    /// 91.5 ms, a plan every third frame of a 30 Hz camera (100 ms), with margin for slower
    /// memory than the budget table's one cycle per instruction.
    pub inference_budget_us: u64,
}

impl WatchConfig {
    /// The protocol's figures: states at 100 Hz timed out after 50 ms, heartbeats at 10 Hz and
    /// a peer lost after 3 missed ones.
    pub const DEFAULT: WatchConfig = WatchConfig {
        state_timeout_us: 50_000,
        clock_tolerance_us: 50_000,
        alarm_repeat_us: 500_000,
        heartbeat_period_us: 100_000,
        missed_heartbeats: 3,
        inference_budget_us: 150_000,
    };
}

impl Default for WatchConfig {
    fn default() -> Self {
        WatchConfig::DEFAULT
    }
}

/// Why a state was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StateRefusal {
    /// Velocity, acceleration, goal or pose not finite.
    NotFinite,
    /// Its stamp is not after the last accepted state's (µs, flight-controller clock).
    Backwards {
        /// The last accepted stamp.
        last_us: u64,
        /// This state's stamp.
        got_us: u64,
    },
    /// Its stamp is further ahead than the local clock advanced, plus the tolerance.
    Jump {
        /// The latest stamp the watch expected (last stamp + local advance + tolerance).
        latest_us: u64,
        /// This state's stamp.
        got_us: u64,
    },
}

impl core::fmt::Display for StateRefusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            StateRefusal::NotFinite => write!(f, "the state is not finite"),
            StateRefusal::Backwards { last_us, got_us } => write!(
                f,
                "the state's timestamp {got_us} us is not after the last accepted one, {last_us} us"
            ),
            StateRefusal::Jump { latest_us, got_us } => write!(
                f,
                "the state's timestamp {got_us} us jumps past the latest expected, {latest_us} us"
            ),
        }
    }
}

impl core::error::Error for StateRefusal {}

impl Default for PeerWatch {
    fn default() -> Self {
        PeerWatch::new(WatchConfig::DEFAULT)
    }
}

/// A condition to report as a [`crate::link::Fault`] (the caller numbers and stamps it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Alarm {
    /// What happened.
    pub code: FaultCode,
    /// Code-specific detail ([`FaultCode::StateTimeout`]: age of the last state, ms;
    /// [`FaultCode::InferenceOverrun`]: the inference's length, µs).
    pub detail: u32,
}

/// The last accepted state and when it arrived.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Accepted {
    state: StateMsg,
    at_us: u64,
}

/// The planner's watch over the flight controller's states (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateWatch {
    config: WatchConfig,
    last: Option<Accepted>,
    last_alarm_us: Option<u64>,
    refused: u32,
}

impl StateWatch {
    /// A watch that has seen no state yet.
    pub const fn new(config: WatchConfig) -> Self {
        StateWatch {
            config,
            last: None,
            last_alarm_us: None,
            refused: 0,
        }
    }

    /// Checks `state`, received at `now_us`, and keeps it when it is accepted.
    pub fn accept(&mut self, state: &StateMsg, now_us: u64) -> Result<(), StateRefusal> {
        let verdict = if !state.is_finite() {
            Err(StateRefusal::NotFinite)
        } else {
            match self.last.filter(|_| !self.stale(now_us)) {
                Some(last) if state.timestamp_us <= last.state.timestamp_us => {
                    Err(StateRefusal::Backwards {
                        last_us: last.state.timestamp_us,
                        got_us: state.timestamp_us,
                    })
                }
                Some(last) => {
                    let latest = last
                        .state
                        .timestamp_us
                        .saturating_add(now_us.saturating_sub(last.at_us))
                        .saturating_add(self.config.clock_tolerance_us);
                    if state.timestamp_us > latest {
                        Err(StateRefusal::Jump {
                            latest_us: latest,
                            got_us: state.timestamp_us,
                        })
                    } else {
                        Ok(())
                    }
                }
                // No state yet, or the last one is stale: a fresh start.
                None => Ok(()),
            }
        };
        match verdict {
            Ok(()) => {
                self.last = Some(Accepted {
                    state: *state,
                    at_us: now_us,
                });
                self.last_alarm_us = None;
            }
            Err(_) => self.refused = self.refused.wrapping_add(1),
        }
        verdict
    }

    /// Whether there is no accepted state younger than the timeout at `now_us`.
    pub fn stale(&self, now_us: u64) -> bool {
        self.last
            .is_none_or(|l| now_us.saturating_sub(l.at_us) > self.config.state_timeout_us)
    }

    /// The last accepted state, if it is not stale at `now_us`.
    pub fn current(&self, now_us: u64) -> Option<&StateMsg> {
        self.last
            .as_ref()
            .filter(|_| !self.stale(now_us))
            .map(|l| &l.state)
    }

    /// States refused since the watch was made (wrapping).
    pub fn refused(&self) -> u32 {
        self.refused
    }

    /// The alarm due at `now_us`: [`FaultCode::StateTimeout`] when the state has gone stale
    /// (once states have started), then again every `alarm_repeat_us` while it stays stale.
    pub fn poll(&mut self, now_us: u64) -> Option<Alarm> {
        let last = self.last?;
        if !self.stale(now_us) {
            return None;
        }
        let due = self
            .last_alarm_us
            .is_none_or(|t| now_us.saturating_sub(t) >= self.config.alarm_repeat_us);
        if !due {
            return None;
        }
        self.last_alarm_us = Some(now_us);
        let age_ms = now_us.saturating_sub(last.at_us) / 1000;
        Some(Alarm {
            code: FaultCode::StateTimeout,
            detail: age_ms.min(u64::from(u32::MAX)) as u32,
        })
    }

    /// For a stale state: a plan that stops from the last accepted state's velocity and
    /// acceleration (obstacle-blind, flagged `braking`), with its `t = 0` at the flight
    /// controller's time now as this watch estimates it (the last stamp plus the local time
    /// since). `None` before any state.
    pub fn braking_plan(&self, seq: u32, config: &PlannerConfig, now_us: u64) -> Option<PlanMsg> {
        let last = self.last?;
        let head = Pva {
            p: [0.0; 3],
            v: last.state.vel,
            a: last.state.acc,
        };
        let plan = Plan::stop(config, &head, PlanFlags::BRAKING);
        let stamped = StateMsg {
            timestamp_us: last
                .state
                .timestamp_us
                .saturating_add(now_us.saturating_sub(last.at_us)),
            ..last.state
        };
        Some(PlanMsg::from_plan(seq, &stamped, &plan))
    }
}

/// The planner's watch over its own inference time: [`InferenceWatch::start`] when the
/// inference begins, [`InferenceWatch::finish`] when the plan is ready. An inference longer than
/// `inference_budget_us` raises [`FaultCode::InferenceOverrun`] (detail: its length, µs); the
/// plan is still sent (its `t = 0` is its state's stamp, so the flight controller samples it
/// where it is now and drops it once it is no longer current), and the planner's heartbeat
/// says `Degraded` while the last inference overran.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InferenceWatch {
    budget_us: u64,
    started_us: Option<u64>,
    last_us: Option<u64>,
    overruns: u32,
}

impl InferenceWatch {
    /// A watch with `config.inference_budget_us`.
    pub const fn new(config: WatchConfig) -> Self {
        InferenceWatch {
            budget_us: config.inference_budget_us,
            started_us: None,
            last_us: None,
            overruns: 0,
        }
    }

    /// An inference begins at `now_us`.
    pub fn start(&mut self, now_us: u64) {
        self.started_us = Some(now_us);
    }

    /// The inference started last ends at `now_us`: the alarm when it overran (`None` also
    /// when no inference was started).
    pub fn finish(&mut self, now_us: u64) -> Option<Alarm> {
        let took = now_us.saturating_sub(self.started_us.take()?);
        self.last_us = Some(took);
        if took <= self.budget_us {
            return None;
        }
        self.overruns = self.overruns.wrapping_add(1);
        Some(Alarm {
            code: FaultCode::InferenceOverrun,
            detail: took.min(u64::from(u32::MAX)) as u32,
        })
    }

    /// Length of the last finished inference (µs).
    pub fn last_us(&self) -> Option<u64> {
        self.last_us
    }

    /// Whether the last finished inference overran.
    pub fn overran(&self) -> bool {
        self.last_us.is_some_and(|t| t > self.budget_us)
    }

    /// Inferences that overran since the watch was made (wrapping).
    pub fn overruns(&self) -> u32 {
        self.overruns
    }
}

/// The flight controller's watch over the planner's heartbeats (see the module documentation).
/// `Default` is [`WatchConfig::DEFAULT`] with no heartbeat seen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PeerWatch {
    config: WatchConfig,
    last_us: Option<u64>,
}

impl PeerWatch {
    /// A watch that has seen no heartbeat yet (the peer counts as lost until one comes).
    pub const fn new(config: WatchConfig) -> Self {
        PeerWatch {
            config,
            last_us: None,
        }
    }

    /// A heartbeat arrived at `now_us` (µs).
    pub fn heartbeat(&mut self, now_us: u64) {
        self.last_us = Some(now_us);
    }

    /// Whether the peer is lost at `now_us`: no heartbeat yet, or the last one more than
    /// `missed_heartbeats` periods ago.
    pub fn lost(&self, now_us: u64) -> bool {
        let limit = self
            .config
            .heartbeat_period_us
            .saturating_mul(u64::from(self.config.missed_heartbeats));
        self.last_us
            .is_none_or(|t| now_us.saturating_sub(t) > limit)
    }
}

#[cfg(test)]
mod tests {
    use super::super::message::PoseMsg;
    use super::*;

    fn state(seq: u32, timestamp_us: u64) -> StateMsg {
        StateMsg {
            seq,
            timestamp_us,
            vel: [2.0, 0.5, 0.0],
            acc: [0.5, 0.0, 0.0],
            goal: [10.0, 0.0, 0.0],
            pose: None,
        }
    }

    /// A flight controller whose clock runs 1 s ahead of the planner's, at 100 Hz.
    #[test]
    fn consistent_states_are_accepted_and_duplicates_backwards_and_jumps_refused() {
        let mut w = StateWatch::new(WatchConfig::DEFAULT);
        let mut now = 5_000_000;
        for i in 0..10u32 {
            assert_eq!(w.accept(&state(i, now + 1_000_000), now), Ok(()));
            now += 10_000;
        }
        let last = now - 10_000 + 1_000_000;
        assert_eq!(
            w.accept(&state(10, last), now),
            Err(StateRefusal::Backwards {
                last_us: last,
                got_us: last
            })
        );
        assert_eq!(
            w.accept(&state(10, last - 5_000), now),
            Err(StateRefusal::Backwards {
                last_us: last,
                got_us: last - 5_000
            })
        );
        // 10 ms of local time passed: up to 10 ms + 50 ms ahead is fine, more is a jump.
        let latest = last + 10_000 + 50_000;
        assert_eq!(
            w.accept(&state(10, latest + 1), now),
            Err(StateRefusal::Jump {
                latest_us: latest,
                got_us: latest + 1
            })
        );
        assert_eq!(w.accept(&state(10, latest), now), Ok(()));
        assert_eq!(w.refused(), 3);
        let bad = StateMsg {
            vel: [f32::NAN, 0.0, 0.0],
            ..state(11, latest + 10_000)
        };
        assert_eq!(w.accept(&bad, now + 10_000), Err(StateRefusal::NotFinite));
        let bad_pose = StateMsg {
            pose: Some(PoseMsg {
                position: [0.0, f32::INFINITY, 0.0],
                attitude: [1.0, 0.0, 0.0, 0.0],
            }),
            ..state(11, latest + 10_000)
        };
        assert_eq!(
            w.accept(&bad_pose, now + 10_000),
            Err(StateRefusal::NotFinite)
        );
        assert_eq!(w.current(now + 10_000).map(|s| s.seq), Some(10));
    }

    #[test]
    fn a_stale_state_raises_its_alarm_repeats_it_and_a_new_state_clears_it() {
        let mut w = StateWatch::new(WatchConfig::DEFAULT);
        assert_eq!(w.poll(0), None, "no alarm before the first state");
        assert!(w.stale(0));
        w.accept(&state(0, 100), 1_000).unwrap();
        assert_eq!(w.poll(51_000), None, "exactly the timeout is still fresh");
        assert!(!w.stale(51_000));
        let alarm = Alarm {
            code: FaultCode::StateTimeout,
            detail: 50,
        };
        assert_eq!(w.poll(51_001), Some(alarm));
        assert_eq!(w.current(51_001), None);
        assert_eq!(w.poll(100_000), None, "not repeated within 500 ms");
        assert_eq!(w.poll(551_000), None);
        assert_eq!(
            w.poll(551_001),
            Some(Alarm {
                detail: 550,
                ..alarm
            })
        );
        w.accept(&state(1, 200), 600_000).unwrap();
        assert_eq!(w.poll(600_000), None);
        assert_eq!(
            w.poll(650_001),
            Some(Alarm {
                detail: 50,
                ..alarm
            }),
            "a new episode alarms at once"
        );
    }

    /// After a timeout the next state is a fresh start, whatever its stamp: a flight
    /// controller that restarted (its clock from 0) is accepted again.
    #[test]
    fn the_first_state_after_a_timeout_resynchronises_the_clock() {
        let mut w = StateWatch::new(WatchConfig::DEFAULT);
        w.accept(&state(0, 9_000_000), 0).unwrap();
        assert!(
            w.accept(&state(1, 1_000), 20_000).is_err(),
            "backwards while fresh"
        );
        assert_eq!(w.accept(&state(1, 1_000), 50_001), Ok(()));
        assert_eq!(w.accept(&state(2, 11_000), 60_001), Ok(()));
    }

    #[test]
    fn the_braking_plan_stops_from_the_last_state_at_the_estimated_flight_controller_time() {
        let mut w = StateWatch::new(WatchConfig::DEFAULT);
        let config = PlannerConfig::UPSTREAM;
        assert_eq!(w.braking_plan(0, &config, 0), None);
        w.accept(&state(4, 2_000_000), 1_000_000).unwrap();
        let msg = w.braking_plan(9, &config, 1_080_000).unwrap();
        assert_eq!((msg.seq, msg.state_seq), (9, 4));
        assert_eq!(msg.state_timestamp_us, 2_080_000);
        let plan = msg.plan();
        assert!(plan.flags.braking);
        // Starts from the last state (f32 coefficients: within 1e-5) and comes to rest.
        let (start, _) = plan.sample(0.0);
        let near = |a: [f32; 3], b: [f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5);
        assert!(
            near(start.v, state(4, 0).vel) && near(start.a, state(4, 0).acc),
            "{start:?}"
        );
        let (end, _) = plan.sample(plan.duration());
        assert!(
            end.v.iter().all(|v| v.abs() < 1e-4),
            "rests at the end: {:?}",
            end.v
        );
    }

    #[test]
    fn an_inference_over_its_budget_is_reported_once_and_clears_with_the_next() {
        let mut w = InferenceWatch::new(WatchConfig::DEFAULT);
        assert_eq!(w.finish(10), None, "nothing started");
        w.start(1_000);
        assert_eq!(w.finish(151_000), None, "exactly the budget is in time");
        assert_eq!((w.last_us(), w.overran()), (Some(150_000), false));
        w.start(200_000);
        let alarm = w.finish(350_001).unwrap();
        assert_eq!(
            alarm,
            Alarm {
                code: FaultCode::InferenceOverrun,
                detail: 150_001
            }
        );
        assert!(w.overran());
        assert_eq!(w.finish(400_000), None, "one alarm per inference");
        w.start(400_000);
        assert_eq!(w.finish(480_000), None);
        assert_eq!((w.overran(), w.overruns()), (false, 1));
    }

    #[test]
    fn a_peer_is_lost_after_three_missed_heartbeats() {
        let mut p = PeerWatch::new(WatchConfig::DEFAULT);
        assert!(p.lost(0), "lost until the first heartbeat");
        p.heartbeat(1_000);
        assert!(!p.lost(301_000));
        assert!(p.lost(301_001));
        p.heartbeat(301_001);
        assert!(!p.lost(400_000));
    }
}
