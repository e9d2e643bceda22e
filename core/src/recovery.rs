//! Dead-end recovery: look for the way on when the field of view shows none.
//!
//! YOPO is memoryless and plans only inside the camera's 90-degree field of view. In front of
//! a long wall whose gap lies outside it, no candidate is admitted, the drone brakes, and the
//! upstream rule (keep the previous command, yaw towards the goal) keeps it hovering there
//! with the camera on the wall. [`Recovery`] runs around the planner and turns that into a
//! search:
//!
//! ```text
//! State --steer--> State' --Planner::plan--> PlanReport --update--> Plan (+ Guidance) --> link
//! ```
//!
//! 1. **Track.** Plans pass through unchanged ([`Manoeuvre::Track`]). When no candidate has
//!    been admitted for [`RecoveryConfig::stall_s`], the recovery starts.
//! 2. **Scan.** The drone stops where it is and turns the camera to
//!    `+`[`RecoveryConfig::scan_deg`] and then `-scan_deg` from the goal bearing
//!    ([`Manoeuvre::Scan`]: a stop in place with a heading). Every plan on the way marks
//!    which bearings it saw free (some admitted candidate in that anchor column) or blocked.
//! 3. **Detour.** The side whose nearest free bearing is closest to the goal wins (the left
//!    on a tie). While detouring, the goal the network sees is turned to the free bearing
//!    closest to the goal on that side ([`Recovery::steer`]), and the camera leans
//!    [`RecoveryConfig::lean_deg`] from it towards the goal ([`Manoeuvre::Detour`]), so the
//!    flight direction stays inside the field of view and the wall beside it stays in sight.
//!    Observations older than [`RecoveryConfig::memory_s`] are forgotten, so the bearing
//!    closes towards the goal as soon as a gap shows.
//! 4. **Back to track** as soon as a bearing within [`RecoveryConfig::direct_deg`] of the goal
//!    is seen free while the goal is [`RecoveryConfig::progress_m`] nearer than where the
//!    search began: a bug algorithm's leave rule. Without it, a detour that has climbed past
//!    a wall's end sees the goal bearing free along the wall it came up, and the network flies
//!    it back down that side into the same dead end. A side that shows nothing free for
//!    [`RecoveryConfig::side_stall_s`], or is flown for longer than its leg time, is given up
//!    for the other one. The first leg may last [`RecoveryConfig::side_s`], each later one
//!    [`RecoveryConfig::side_growth`] times the one before, so that a search that turns back
//!    (over ground already seen) reaches farther along the obstacle every time; a stall soon
//!    after a detour goes back to the same side without a scan.
//! 5. **Give up.** When [`RecoveryConfig::side_legs`] sides have failed, or the scan saw
//!    nothing free, the plan is a stop in place ([`Manoeuvre::GiveUp`]) until the goal
//!    changes; the caller reports [`crate::link::FaultCode::NoWayOn`].
//!
//! The stall that starts the search is short (0.3 s): until then the flight controller keeps
//! flying the last admitted plan (upstream's rule for a braking plan), towards what the
//! camera now shows blocked, and the scan's first act is a stop.
//!
//! **Arrival.** The network's pieces are seconds long, and a network can circle a goal a metre
//! or two away without ever coming within reach of it. While tracking within
//! [`RecoveryConfig::arrive_m`] of the goal, once a plan has some candidate admitted, the plan
//! becomes a minimum-jerk stop *at* the goal ([`crate::minco::Trajectory::to_rest_at`], at
//! most half the deployed speed limit, [`Recovery::arriving`]) and stays so until the goal is
//! `arrive_m + 1` m away or changes. It keeps [`Guidance::TRACK`] and has no anchor. The last
//! `arrive_m` metres are flown on that straight-line quintic, obstacle-blind: a goal is a place
//! the drone can be.
//!
//! Short of the arrival's last metres, the recovery never flies where the camera has not
//! looked: a scan turns in place, and a detour flies only the network's candidates, inside the
//! field of view that the lean keeps around the flight direction.
//!
//! ## Bearings and memory
//!
//! Bearings are measured about body z from the goal direction (rad, positive left), so the
//! memory needs no world frame: the body goal vector of every state is the reference. The
//! memory is [`BEARING_BINS`] fixed sectors of 15 degrees, each holding its last sighting
//! (free or blocked) and when it was made; the whole [`Recovery`] is a fixed-size value
//! ([`RECOVERY_BYTES`] at most), no allocation.
//!
//! A goal whose distance jumps by more than [`RecoveryConfig::new_goal_m`] beyond what the
//! drone could have flown counts as a new goal and resets the recovery; callers that know
//! better call [`Recovery::reset`].
//!
//! Time is the caller's clock in microseconds (the state's timestamp); everything is
//! deterministic in it.
use crate::anchor::column_yaw;
use crate::config::{PlannerConfig, GRID_COLS, GRID_ROWS};
use crate::minco::Pva;
use crate::observe::State;
use crate::plan::{Guidance, Manoeuvre, Plan, PlanFlags};
use core::f32::consts::PI;

/// Sectors of the bearing memory (15 degrees each, all round).
pub const BEARING_BINS: usize = 24;

/// Upper bound of `size_of::<Recovery>()` (bytes), checked by a test; the firmware's budget
/// table reports the actual size.
pub const RECOVERY_BYTES: usize = 512;

const BIN_RAD: f32 = 2.0 * PI / BEARING_BINS as f32;

/// Thresholds and timings of the recovery (seconds, degrees, metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecoveryConfig {
    /// No admitted candidate for this long starts the recovery (s).
    pub stall_s: f32,
    /// A detour side that shows nothing free for this long is given up (s).
    pub side_stall_s: f32,
    /// The scan looks this far to each side of the goal bearing (deg).
    pub scan_deg: f32,
    /// Scan both sides before choosing one; otherwise the first side is taken when the scan
    /// sees it free.
    pub scan_both: bool,
    /// A scan heading is left after this long even if the camera has not reached it (s).
    pub scan_step_s: f32,
    /// The camera has reached a scan heading when within this of it (deg).
    pub aligned_deg: f32,
    /// Sightings older than this are forgotten (s).
    pub memory_s: f32,
    /// A free bearing within this of the goal ends the recovery (deg).
    pub direct_deg: f32,
    /// While detouring, the camera leans this far from the flight bearing towards the goal
    /// (deg); less than half the field of view minus half an anchor column.
    pub lean_deg: f32,
    /// While detouring, the camera stays within this of the horizontal motion (deg), so that
    /// where the drone is going stays in view.
    pub view_deg: f32,
    /// Speed from which the motion's heading counts (m/s).
    pub moving_mps: f32,
    /// The first detour side is given up after this long (s); each later one after
    /// [`RecoveryConfig::side_growth`] times as long as the one before.
    pub side_s: f32,
    /// How much longer each detour side may be flown than the one before.
    pub side_growth: f32,
    /// Detour sides flown, alternating, before the search gives up.
    pub side_legs: u8,
    /// A stall within this long after a detour goes back to its side without a scan (s).
    pub side_memory_s: f32,
    /// No recovery nearer to the goal than this (m).
    pub near_goal_m: f32,
    /// A goal distance jump beyond the flown distance by more than this is a new goal (m).
    pub new_goal_m: f32,
    /// Within this of the goal the plan becomes a stop at the goal (m; 0: never).
    pub arrive_m: f32,
    /// A detour ends only once the goal is this much nearer than where its search began (m;
    /// negative: on the first free bearing near the goal, whatever the distance).
    pub progress_m: f32,
}

impl RecoveryConfig {
    /// The shipped defaults.
    pub const DEFAULT: RecoveryConfig = RecoveryConfig {
        stall_s: 0.3,
        side_stall_s: 1.0,
        scan_deg: 85.0,
        scan_both: false,
        scan_step_s: 2.5,
        aligned_deg: 10.0,
        memory_s: 2.0,
        direct_deg: 20.0,
        lean_deg: 15.0,
        view_deg: 35.0,
        moving_mps: 0.5,
        side_s: 20.0,
        side_growth: 2.0,
        side_legs: 4,
        side_memory_s: 5.0,
        near_goal_m: 1.5,
        new_goal_m: 2.0,
        arrive_m: 2.5,
        progress_m: 1.0,
    };

    /// Checks every field (finite, positive, and the lean inside the field of view of
    /// `planner`).
    pub fn validate(&self, planner: &PlannerConfig) -> Result<(), RecoveryError> {
        let fields = [
            (self.stall_s, "stall_s"),
            (self.side_stall_s, "side_stall_s"),
            (self.scan_deg, "scan_deg"),
            (self.scan_step_s, "scan_step_s"),
            (self.aligned_deg, "aligned_deg"),
            (self.memory_s, "memory_s"),
            (self.direct_deg, "direct_deg"),
            (self.lean_deg, "lean_deg"),
            (self.view_deg, "view_deg"),
            (self.moving_mps, "moving_mps"),
            (self.side_s, "side_s"),
            (self.side_growth, "side_growth"),
            (self.side_memory_s, "side_memory_s"),
            (self.near_goal_m, "near_goal_m"),
            (self.new_goal_m, "new_goal_m"),
            (self.arrive_m, "arrive_m"),
        ];
        for (v, name) in fields {
            // Also bounds the conversions to microseconds (an hour at most).
            if !(0.0..=3600.0).contains(&v) {
                return Err(RecoveryError::OutOfRange(name));
            }
        }
        let angles = [
            (self.scan_deg, "scan_deg"),
            (self.direct_deg, "direct_deg"),
            (self.aligned_deg, "aligned_deg"),
            (self.view_deg, "view_deg"),
        ];
        for (v, name) in angles {
            if v > 180.0 {
                return Err(RecoveryError::OutOfRange(name));
            }
        }
        if self.side_legs == 0 {
            return Err(RecoveryError::OutOfRange("side_legs"));
        }
        if !(-3600.0..=3600.0).contains(&self.progress_m) {
            return Err(RecoveryError::OutOfRange("progress_m"));
        }
        let half_column = 0.5 * planner.camera_hfov_deg / GRID_COLS as f32;
        if self.lean_deg >= 0.5 * planner.camera_hfov_deg - half_column {
            return Err(RecoveryError::LeanOutsideView);
        }
        Ok(())
    }
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        RecoveryConfig::DEFAULT
    }
}

/// Why a [`RecoveryConfig`] was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecoveryError {
    /// The named field is not finite, negative or too large.
    OutOfRange(&'static str),
    /// `lean_deg` would put the flight bearing outside the camera's anchor columns.
    LeanOutsideView,
}

impl core::fmt::Display for RecoveryError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            RecoveryError::OutOfRange(name) => {
                write!(f, "recovery configuration: {name} is out of range")
            }
            RecoveryError::LeanOutsideView => f.write_str(
                "recovery configuration: lean_deg must be less than half the field of view \
                 minus half an anchor column",
            ),
        }
    }
}

impl core::error::Error for RecoveryError {}

/// Where the recovery is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Plans pass through.
    Track,
    /// Turning in place: `step` 0 looks to side `first` (+1 left, -1 right of the goal),
    /// step 1 to the other side.
    Scan {
        /// The side looked at first.
        first: i8,
        /// Scan heading index.
        step: u8,
        /// When this heading was started (µs).
        since_us: u64,
    },
    /// Flying along an obstacle on `side` (+1 left, -1 right of the goal).
    Detour {
        /// +1 left, -1 right.
        side: i8,
        /// When this side was started (µs).
        since_us: u64,
    },
    /// No way on was found: stop and hover.
    GiveUp,
}

/// The sightings of one bearing sector (clock in wrapping milliseconds).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sighting {
    /// When it was last in view (ms); meaningless unless `seen`.
    pub seen_ms: u32,
    /// When it was last seen free, some admitted candidate pointing into it (ms); meaningless
    /// unless `free`.
    pub free_ms: u32,
    /// In view since the last reset.
    pub seen: bool,
    /// Seen free since the last reset.
    pub free: bool,
}

/// The dead-end recovery (see the module docs). A fixed-size value; one per planner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Recovery {
    config: RecoveryConfig,
    phase: Phase,
    bins: [Sighting; BEARING_BINS],
    /// Last time the tracked plan had an admitted candidate.
    last_free_us: Option<u64>,
    /// When the current search started.
    search_since_us: u64,
    /// The goal distance when it started (m).
    search_dist: f32,
    /// Detour: the flight bearing from the goal (rad) and when a free one was last seen.
    flight: f32,
    flight_seen_us: u64,
    /// Detour sides started in this search.
    legs: u8,
    /// How long the current side may be flown (s).
    leg_s: f32,
    /// The last detour's side and when it ended (a stall soon after goes back to it).
    last_side: Option<(i8, u64)>,
    /// The last state's goal distance and time, for new-goal detection.
    last_goal: Option<(f32, u64)>,
    /// Stopping at the goal (see the module docs, "Arrival").
    arriving: bool,
}

/// `a` wrapped into `[-pi, pi]` (rad).
fn wrap(a: f32) -> f32 {
    libm::remainderf(a, 2.0 * PI)
}

/// The wrapping millisecond clock of [`Sighting`].
fn ms(us: u64) -> u32 {
    (us / 1000) as u32
}

fn us(s: f32) -> u64 {
    // Validated configurations keep `s` in [0, 3600]: exact enough and never saturating.
    (s * 1e6) as u64
}

/// The centre bearing of sector `i` (rad).
pub fn bin_centre(i: usize) -> f32 {
    -PI + BIN_RAD * (i as f32 + 0.5)
}

impl Recovery {
    /// A recovery with `config`, validated against the planner's configuration.
    pub fn new(config: RecoveryConfig, planner: &PlannerConfig) -> Result<Self, RecoveryError> {
        config.validate(planner)?;
        Ok(Recovery::blank(config))
    }

    const fn blank(config: RecoveryConfig) -> Recovery {
        Recovery {
            config,
            phase: Phase::Track,
            bins: [Sighting {
                seen_ms: 0,
                free_ms: 0,
                seen: false,
                free: false,
            }; BEARING_BINS],
            last_free_us: None,
            search_since_us: 0,
            search_dist: 0.0,
            flight: 0.0,
            flight_seen_us: 0,
            legs: 0,
            leg_s: 0.0,
            last_side: None,
            last_goal: None,
            arriving: false,
        }
    }

    /// Forgets everything (a new goal, a new flight).
    pub fn reset(&mut self) {
        *self = Recovery::blank(self.config);
    }

    /// The configuration.
    pub fn config(&self) -> &RecoveryConfig {
        &self.config
    }

    /// Where the recovery is.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Whether the plans are the stop at the goal (module docs, "Arrival").
    pub fn arriving(&self) -> bool {
        self.arriving
    }

    /// The memory: sector `i` covers bearings from `-pi + i * 2 pi / BEARING_BINS` (rad from
    /// the goal direction, positive left).
    pub fn sightings(&self) -> &[Sighting; BEARING_BINS] {
        &self.bins
    }

    /// How long the current search has run at `now_us` (ms; 0 while tracking).
    pub fn searched_ms(&self, now_us: u64) -> u32 {
        match self.phase {
            Phase::Track => 0,
            _ => u32::try_from(now_us.saturating_sub(self.search_since_us) / 1000)
                .unwrap_or(u32::MAX),
        }
    }

    /// The state the network should plan from: `state` itself, or while detouring its goal
    /// turned about body z to the flight bearing (same distance and height).
    pub fn steer(&self, state: &State) -> State {
        if !matches!(self.phase, Phase::Detour { .. }) {
            return *state;
        }
        let [x, y, z] = state.goal;
        let (s, c) = libm::sincosf(self.flight);
        State {
            goal: [c * x - s * y, s * x + c * y, z],
            ..*state
        }
    }

    /// Whether `s` was seen free within the memory (`latest`: and free the last time it was
    /// in view).
    fn free(&self, now_us: u64, s: &Sighting, latest: bool) -> bool {
        s.free
            && ms(now_us).wrapping_sub(s.free_ms) <= ms(us(self.config.memory_s))
            && (!latest || s.free_ms == s.seen_ms)
    }

    /// Marks the sectors the anchor columns cover: free when some candidate of the column was
    /// admitted. `psi_g` is the goal's azimuth in the body frame (rad).
    fn observe(&mut self, now_us: u64, planner: &PlannerConfig, psi_g: f32, admitted: u16) {
        let half = 0.5 * crate::anchor::rad(planner.camera_hfov_deg) / GRID_COLS as f32;
        for c in 0..GRID_COLS {
            let free = (0..GRID_ROWS).any(|r| admitted & (1 << (r * GRID_COLS + c)) != 0);
            let b = wrap(column_yaw(planner, c) - psi_g);
            for (i, s) in self.bins.iter_mut().enumerate() {
                let d = wrap(bin_centre(i) - b);
                if (-half..half).contains(&d) {
                    s.seen = true;
                    s.seen_ms = ms(now_us);
                    if free {
                        s.free = true;
                        s.free_ms = ms(now_us);
                    }
                }
            }
        }
    }

    /// The free sector nearest the goal on `side` (bearing in `(0, pi)` times the side), as
    /// its centre bearing; `latest`: free the last time it was in view.
    fn nearest_free(&self, now_us: u64, side: i8, latest: bool) -> Option<f32> {
        let mut best: Option<f32> = None;
        for (i, s) in self.bins.iter().enumerate() {
            let b = bin_centre(i);
            let on_side = if side > 0 { b > 0.0 } else { b < 0.0 };
            if on_side && self.free(now_us, s, latest) && best.is_none_or(|x| b.abs() < x.abs()) {
                best = Some(b);
            }
        }
        best
    }

    /// Whether a fresh free sector lies within `direct_deg` of the goal.
    fn direct_free(&self, now_us: u64) -> bool {
        let direct = crate::anchor::rad(self.config.direct_deg);
        self.bins
            .iter()
            .enumerate()
            .any(|(i, s)| bin_centre(i).abs() <= direct && self.free(now_us, s, true))
    }

    fn back_to_track(&mut self, now_us: u64) {
        if let Phase::Detour { side, .. } = self.phase {
            self.last_side = Some((side, now_us));
        }
        self.phase = Phase::Track;
        self.last_free_us = Some(now_us);
        self.legs = 0;
    }

    /// Starts the next detour leg, on `side`.
    fn start_side(&mut self, now_us: u64, side: i8) {
        // The first leg flies `side_s`, each later one `side_growth` times the one before
        // (at most an hour, so the products stay finite).
        self.leg_s = if self.legs == 0 {
            self.config.side_s
        } else {
            (self.leg_s * self.config.side_growth).min(3600.0)
        };
        self.legs = self.legs.saturating_add(1);
        self.phase = Phase::Detour {
            side,
            since_us: now_us,
        };
        self.flight = self
            .nearest_free(now_us, side, false)
            .unwrap_or(f32::from(side) * crate::anchor::rad(self.config.scan_deg));
        self.flight_seen_us = now_us;
    }

    /// Gives up `side` for the other one, or the search when `side_legs` sides have been flown.
    fn next_side(&mut self, now_us: u64, side: i8) {
        if self.legs < self.config.side_legs {
            self.start_side(now_us, -side);
        } else {
            self.phase = Phase::GiveUp;
        }
    }

    /// The stop at the goal, `goal` (body frame) `dist` metres from `head` moving at `speed`
    /// (module docs, "Arrival"): at rest on the goal after
    /// `T = max(1.875 dist / (vel_max / 2), 2 |v| / acc_max, 2 x the shortest piece)`, so the
    /// quintic's peak speed from rest is half the deployed limit.
    fn arrival(
        planner: &PlannerConfig,
        head: &Pva,
        speed: f32,
        goal: [f32; 3],
        dist: f32,
        plan: &Plan,
    ) -> Option<Plan> {
        let t = (1.875 * dist / (0.5 * planner.vel_max()))
            .max(2.0 * speed / planner.acc_max())
            .max(2.0 * planner.min_piece_duration_deployed());
        let trajectory = crate::minco::Trajectory::to_rest_at(head, goal, t).ok()?;
        Some(Plan {
            anchor: crate::plan::NO_ANCHOR,
            trajectory,
            score: 0.0,
            guidance: Guidance::TRACK,
            ..*plan
        })
    }

    /// Takes the plan made from [`Recovery::steer`]`(state)` and the report's admission mask
    /// at `now_us` (the state's time): updates the memory and the phase, and returns the plan
    /// to send. `state` is the unsteered state (body goal).
    pub fn update(
        &mut self,
        now_us: u64,
        planner: &PlannerConfig,
        state: &State,
        plan: &Plan,
        admitted: u16,
    ) -> Plan {
        let [gx, gy, gz] = state.goal;
        let dist = libm::sqrtf(gx * gx + gy * gy + gz * gz);
        let horizontal = libm::sqrtf(gx * gx + gy * gy);
        let speed = libm::sqrtf(state.vel.iter().map(|v| v * v).sum());
        if !(dist.is_finite() && speed.is_finite()) || horizontal < 1e-3 {
            return *plan;
        }
        if let Some((last, at)) = self.last_goal {
            let dt = now_us.saturating_sub(at) as f32 * 1e-6;
            if libm::fabsf(dist - last) > self.config.new_goal_m + 1.5 * speed * dt {
                self.reset();
            }
        }
        self.last_goal = Some((dist, now_us));
        let psi_g = libm::atan2f(gy, gx);
        self.observe(now_us, planner, psi_g, admitted);
        let head = Pva {
            p: [0.0; 3],
            v: state.vel,
            a: state.acc,
        };
        let near = dist < self.config.near_goal_m;
        if near {
            self.back_to_track(now_us);
        }
        if dist >= self.config.arrive_m + 1.0 {
            self.arriving = false;
        } else if dist < self.config.arrive_m
            && self.phase == Phase::Track
            && (admitted != 0 || self.arriving)
        {
            if let Some(p) = Recovery::arrival(planner, &head, speed, state.goal, dist, plan) {
                self.arriving = true;
                return p;
            }
        }
        if near {
            return *plan;
        }
        // The camera's bearing from the goal, and the body heading of the horizontal motion.
        let camera = wrap(-psi_g);
        let [vx, vy, _] = state.vel;
        let motion = (libm::sqrtf(vx * vx + vy * vy) >= self.config.moving_mps)
            .then(|| libm::atan2f(vy, vx));
        let scan = crate::anchor::rad(self.config.scan_deg);
        match self.phase {
            Phase::Track => {
                let last = *self.last_free_us.get_or_insert(now_us);
                if admitted != 0 {
                    self.last_free_us = Some(now_us);
                } else if now_us.saturating_sub(last) >= us(self.config.stall_s) {
                    self.search_since_us = now_us;
                    self.search_dist = dist;
                    self.legs = 0;
                    match self.last_side {
                        Some((side, at))
                            if now_us.saturating_sub(at) <= us(self.config.side_memory_s) =>
                        {
                            self.start_side(now_us, side)
                        }
                        _ => {
                            // Look first where the memory last saw free (the left without).
                            let left = self.nearest_free(now_us, 1, false);
                            let right = self.nearest_free(now_us, -1, false);
                            let first = match (left, right) {
                                (Some(l), Some(r)) if libm::fabsf(r) < libm::fabsf(l) => -1,
                                (None, Some(_)) => -1,
                                _ => 1,
                            };
                            self.phase = Phase::Scan {
                                first,
                                step: 0,
                                since_us: now_us,
                            }
                        }
                    }
                }
            }
            Phase::Scan {
                first,
                step,
                since_us,
            } => {
                if self.direct_free(now_us) {
                    self.back_to_track(now_us);
                } else {
                    let side = if step == 0 { first } else { -first };
                    let target = f32::from(side) * scan;
                    let aligned = libm::fabsf(wrap(camera - target))
                        <= crate::anchor::rad(self.config.aligned_deg);
                    let late = now_us.saturating_sub(since_us) >= us(self.config.scan_step_s);
                    if aligned || late {
                        let left = self.nearest_free(now_us, 1, false);
                        let right = self.nearest_free(now_us, -1, false);
                        let found = if first > 0 { left } else { right };
                        if step == 0 && (self.config.scan_both || found.is_none()) {
                            self.phase = Phase::Scan {
                                first,
                                step: 1,
                                since_us: now_us,
                            };
                        } else {
                            match (left, right) {
                                (None, None) => self.phase = Phase::GiveUp,
                                (Some(l), Some(r)) => {
                                    let side = if libm::fabsf(r) < libm::fabsf(l) {
                                        -1
                                    } else if libm::fabsf(l) < libm::fabsf(r) {
                                        1
                                    } else {
                                        first
                                    };
                                    self.start_side(now_us, side)
                                }
                                (Some(_), None) => self.start_side(now_us, 1),
                                (None, Some(_)) => self.start_side(now_us, -1),
                            }
                        }
                    }
                }
            }
            Phase::Detour { side, since_us } => {
                let progressed = self.config.progress_m < 0.0
                    || dist <= self.search_dist - self.config.progress_m;
                if progressed && self.direct_free(now_us) {
                    self.back_to_track(now_us);
                } else if now_us.saturating_sub(since_us) >= us(self.leg_s) {
                    self.next_side(now_us, side);
                } else if let Some(b) = self.nearest_free(now_us, side, true) {
                    self.flight = b;
                    self.flight_seen_us = now_us;
                } else if now_us.saturating_sub(self.flight_seen_us) >= us(self.config.side_stall_s)
                {
                    self.next_side(now_us, side);
                }
            }
            Phase::GiveUp => {}
        }
        // A stop in place is a deliberate one: `braking` (and the caller's `degraded_input`)
        // only, so that no flight controller takes it for a planner failure.
        let stop_flags = PlanFlags {
            degraded_input: plan.flags.degraded_input,
            ..PlanFlags::BRAKING
        };
        match self.phase {
            Phase::Track => *plan,
            Phase::Scan { first, step, .. } => {
                let side = if step == 0 { first } else { -first };
                let target = f32::from(side) * scan;
                Plan {
                    guidance: Guidance {
                        manoeuvre: Manoeuvre::Scan,
                        yaw: wrap(target + psi_g),
                    },
                    ..Plan::stop(planner, &head, stop_flags)
                }
            }
            Phase::Detour { side, .. } => {
                let lean = f32::from(side) * crate::anchor::rad(self.config.lean_deg);
                let mut yaw = wrap(self.flight - lean + psi_g);
                // Never look more than `view_deg` away from where the drone is moving.
                if let Some(h) = motion {
                    let view = crate::anchor::rad(self.config.view_deg);
                    yaw = wrap(h + wrap(yaw - h).clamp(-view, view));
                }
                Plan {
                    guidance: Guidance {
                        manoeuvre: Manoeuvre::Detour,
                        yaw,
                    },
                    ..*plan
                }
            }
            Phase::GiveUp => Plan {
                guidance: Guidance {
                    manoeuvre: Manoeuvre::GiveUp,
                    yaw: 0.0,
                },
                ..Plan::stop(planner, &head, stop_flags)
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::NO_ANCHOR;

    const CFG: PlannerConfig = PlannerConfig::UPSTREAM;
    /// Every candidate admitted.
    const ALL: u16 = (1 << 15) - 1;

    /// A drone at rest whose camera heads `heading` (rad from the goal direction, positive
    /// left) with the goal `dist` metres away: the body-frame state.
    fn state(heading: f32, dist: f32) -> State {
        let (s, c) = libm::sincosf(-heading);
        State {
            vel: [0.0; 3],
            acc: [0.0; 3],
            goal: [c * dist, s * dist, 0.0],
        }
    }

    /// The admission mask a camera heading `heading` sees when bearings (from the goal) in
    /// `free` are open: column `c` is free when its centre bearing is in the range.
    fn mask(heading: f32, free: &[(f32, f32)]) -> u16 {
        let mut m = 0u16;
        for c in 0..GRID_COLS {
            let b = wrap(heading + column_yaw(&CFG, c));
            if free.iter().any(|&(lo, hi)| (lo..=hi).contains(&b)) {
                for r in 0..GRID_ROWS {
                    m |= 1 << (r * GRID_COLS + c);
                }
            }
        }
        m
    }

    fn network_plan(admitted: u16) -> Plan {
        let head = Pva::default();
        if admitted == 0 {
            return Plan::stop(&CFG, &head, PlanFlags::NONE);
        }
        Plan {
            anchor: 7,
            ..Plan::stop(&CFG, &head, PlanFlags::NONE)
        }
    }

    fn deg(d: f32) -> f32 {
        crate::anchor::rad(d)
    }

    /// Flies the recovery against a flight controller that turns the camera to the yaw
    /// target at 90 deg/s, planning every 100 ms for `seconds`, in a world whose open
    /// bearings are `free`. Returns every (time, heading, plan) and the recovery.
    fn fly(free: &[(f32, f32)], seconds: f32) -> (Vec<(u64, f32, Plan)>, Recovery) {
        let mut rec = Recovery::new(RecoveryConfig::DEFAULT, &CFG).unwrap();
        let mut heading = 0.0f32;
        let mut log = Vec::new();
        for i in 0..(seconds / 0.1) as u64 {
            let now = i * 100_000;
            let admitted = mask(heading, free);
            let plan = step(&mut rec, now, &mut heading, admitted);
            log.push((now, heading, plan));
        }
        (log, rec)
    }

    /// One plan at `now` with the goal 20 m away and `admitted`, the camera then turning
    /// `heading` towards the plan's yaw target at 90 deg/s (a plan every 100 ms).
    fn step(rec: &mut Recovery, now: u64, heading: &mut f32, admitted: u16) -> Plan {
        let st = state(*heading, 20.0);
        let plan = rec.update(now, &CFG, &st, &network_plan(admitted), admitted);
        if let Some(y) = plan.guidance.yaw_target() {
            *heading = wrap(*heading + y.clamp(-deg(9.0), deg(9.0)));
        }
        plan
    }

    extern crate std;
    use std::vec::Vec;

    #[test]
    fn its_memory_is_bounded() {
        assert!(core::mem::size_of::<Recovery>() <= RECOVERY_BYTES);
        assert_eq!(
            Recovery::new(RecoveryConfig::DEFAULT, &CFG)
                .unwrap()
                .sightings()
                .len(),
            BEARING_BINS
        );
    }

    #[test]
    fn configuration_is_validated() {
        assert!(RecoveryConfig::DEFAULT.validate(&CFG).is_ok());
        let bad = |f: fn(&mut RecoveryConfig)| {
            let mut c = RecoveryConfig::DEFAULT;
            f(&mut c);
            Recovery::new(c, &CFG).err()
        };
        assert_eq!(
            bad(|c| c.stall_s = f32::NAN),
            Some(RecoveryError::OutOfRange("stall_s"))
        );
        assert_eq!(
            bad(|c| c.memory_s = -1.0),
            Some(RecoveryError::OutOfRange("memory_s"))
        );
        assert_eq!(
            bad(|c| c.side_s = 1e9),
            Some(RecoveryError::OutOfRange("side_s"))
        );
        assert_eq!(
            bad(|c| c.side_stall_s = -0.1),
            Some(RecoveryError::OutOfRange("side_stall_s"))
        );
        assert_eq!(
            bad(|c| c.side_growth = f32::INFINITY),
            Some(RecoveryError::OutOfRange("side_growth"))
        );
        assert_eq!(
            bad(|c| c.side_legs = 0),
            Some(RecoveryError::OutOfRange("side_legs"))
        );
        assert_eq!(
            bad(|c| c.progress_m = f32::NAN),
            Some(RecoveryError::OutOfRange("progress_m"))
        );
        // A negative progress turns the leave rule off.
        assert_eq!(bad(|c| c.progress_m = -1.0), None);
        // Half the 90-degree view minus half an 18-degree column: 36 degrees.
        assert_eq!(
            bad(|c| c.lean_deg = 36.0),
            Some(RecoveryError::LeanOutsideView)
        );
        assert_eq!(bad(|c| c.lean_deg = 35.9), None);
    }

    #[test]
    fn plans_pass_through_while_candidates_are_admitted() {
        let (log, rec) = fly(&[(-PI, PI)], 10.0);
        assert!(log
            .iter()
            .all(|(_, _, p)| p.guidance == Guidance::TRACK && p.anchor == 7));
        assert_eq!(rec.phase(), Phase::Track);
    }

    #[test]
    fn a_stall_starts_a_scan_in_place_after_stall_s() {
        // Nothing free anywhere.
        let (log, _) = fly(&[], 3.0);
        let first_scan = log
            .iter()
            .position(|(_, _, p)| p.guidance.manoeuvre == Manoeuvre::Scan)
            .unwrap();
        // Plans before `stall_s` (0.3 s) track; the one at 0.3 s scans.
        assert_eq!(log[first_scan].0, 300_000);
        assert!(log[..first_scan]
            .iter()
            .all(|(_, _, p)| p.guidance == Guidance::TRACK));
        let (_, _, scan) = log[first_scan];
        // A stop in place: the drone was at rest, it stays at the origin, braking.
        assert!(scan.flags.braking && scan.anchor == NO_ANCHOR);
        assert_eq!(scan.sample(scan.duration()).0.p, [0.0; 3]);
        // Looking left first (no memory of a free side): +85 deg from the goal.
        assert!((scan.guidance.yaw - deg(85.0)).abs() < 1e-5);
    }

    #[test]
    fn a_scan_that_finds_a_free_side_detours_along_it_and_steers_the_goal() {
        // A wall across the goal direction, open along it to the right (-120..-60 deg).
        let (log, rec) = fly(&[(deg(-120.0), deg(-60.0))], 8.0);
        let detour = log
            .iter()
            .find(|(_, _, p)| p.guidance.manoeuvre == Manoeuvre::Detour)
            .unwrap();
        // Left first, nothing there, then right.
        assert!(log
            .iter()
            .any(|(_, _, p)| p.guidance.manoeuvre == Manoeuvre::Scan && p.guidance.yaw < 0.0));
        let Phase::Detour { side, .. } = rec.phase() else {
            panic!("{:?}", rec.phase())
        };
        assert_eq!(side, -1);
        // The detour flies the network's plan, with the camera leaning towards the goal.
        assert_eq!(detour.2.anchor, 7);
        // The goal the network sees is turned to the flight bearing, same distance.
        let st = state(log.last().unwrap().1, 20.0);
        let steered = rec.steer(&st);
        let az = |g: [f32; 3]| libm::atan2f(g[1], g[0]);
        let turned = wrap(az(steered.goal) - az(st.goal));
        assert!((deg(-120.0)..=deg(-60.0)).contains(&turned), "{turned}");
        let len = |g: [f32; 3]| libm::sqrtf(g[0] * g[0] + g[1] * g[1]);
        assert!((len(steered.goal) - 20.0).abs() < 1e-3);
    }

    /// A recovery with `config` flown (goal 20 m away, free only 60-120 deg to its right) until
    /// it detours; returns it and the time of the next plan.
    fn detouring_right(config: RecoveryConfig) -> (Recovery, u64) {
        let mut rec = Recovery::new(config, &CFG).unwrap();
        let right = &[(deg(-120.0), deg(-60.0))];
        let mut heading = 0.0;
        let mut now = 0;
        while !matches!(rec.phase(), Phase::Detour { .. }) {
            let m = mask(heading, right);
            let p = rec.update(now, &CFG, &state(heading, 20.0), &network_plan(m), m);
            heading = wrap(heading + p.guidance.yaw.clamp(-deg(9.0), deg(9.0)));
            now += 100_000;
            assert!(now < 20_000_000);
        }
        (rec, now)
    }

    #[test]
    fn a_detour_ends_when_a_bearing_near_the_goal_is_seen_free() {
        let (mut rec, mut now) = detouring_right(RecoveryConfig::DEFAULT);
        // The gap opens straight at the goal: the camera leaning to it sees it. While the goal
        // is no nearer than where the search began, the detour goes on (the leave rule)...
        let gap = mask(deg(-30.0), &[(deg(-15.0), deg(15.0))]);
        let p = rec.update(now, &CFG, &state(deg(-30.0), 20.0), &network_plan(gap), gap);
        assert!(matches!(rec.phase(), Phase::Detour { side: -1, .. }));
        assert_eq!(p.guidance.manoeuvre, Manoeuvre::Detour);
        // ... and ends once it is `progress_m` nearer.
        now += 100_000;
        let near = 20.0 - 1.5 * RecoveryConfig::DEFAULT.progress_m;
        let st = state(deg(-30.0), near);
        let p = rec.update(now, &CFG, &st, &network_plan(gap), gap);
        assert_eq!(rec.phase(), Phase::Track);
        assert_eq!(p.guidance, Guidance::TRACK);
        // And the goal is no longer steered.
        assert_eq!(rec.steer(&st), st);
    }

    #[test]
    fn without_the_leave_rule_a_detour_ends_on_the_first_free_bearing_near_the_goal() {
        let config = RecoveryConfig {
            progress_m: -1.0,
            ..RecoveryConfig::DEFAULT
        };
        let (mut rec, now) = detouring_right(config);
        let gap = mask(deg(-30.0), &[(deg(-15.0), deg(15.0))]);
        rec.update(now, &CFG, &state(deg(-30.0), 20.0), &network_plan(gap), gap);
        assert_eq!(rec.phase(), Phase::Track);
    }

    /// The (start time, side) of every detour leg in `log`.
    fn legs(log: &[(u64, f32, Plan)], rec_log: &[Phase]) -> Vec<(u64, i8)> {
        let mut out: Vec<(u64, i8)> = Vec::new();
        for ((now, _, _), phase) in log.iter().zip(rec_log) {
            if let Phase::Detour { side, since_us } = *phase {
                if out.last().is_none_or(|&(at, _)| at != since_us) {
                    assert_eq!(since_us, *now);
                    out.push((since_us, side));
                }
            }
        }
        out
    }

    #[test]
    fn detour_legs_alternate_and_grow_until_side_legs_then_it_gives_up() {
        // A wall across the goal direction, open along it on both sides, no gap.
        let along = [(deg(60.0), deg(120.0)), (deg(-120.0), deg(-60.0))];
        let config = RecoveryConfig {
            side_s: 2.0,
            side_growth: 1.5,
            side_legs: 3,
            ..RecoveryConfig::DEFAULT
        };
        let mut rec = Recovery::new(config, &CFG).unwrap();
        let (mut heading, mut log, mut phases) = (0.0f32, Vec::new(), Vec::new());
        for i in 0..200u64 {
            let now = i * 100_000;
            let admitted = mask(heading, &along);
            let plan = step(&mut rec, now, &mut heading, admitted);
            log.push((now, heading, plan));
            phases.push(rec.phase());
        }
        let legs = legs(&log, &phases);
        // Left first (no memory), then right, then left: 2 s, 3 s, 4.5 s.
        assert_eq!(legs.iter().map(|l| l.1).collect::<Vec<_>>(), [1, -1, 1]);
        assert_eq!(legs[1].0 - legs[0].0, 2_000_000);
        assert_eq!(legs[2].0 - legs[1].0, 3_000_000);
        let gave_up = phases.iter().position(|p| *p == Phase::GiveUp).unwrap();
        assert_eq!(log[gave_up].0 - legs[2].0, 4_500_000);
        assert!(phases[gave_up..].iter().all(|p| *p == Phase::GiveUp));
        // The default: four legs, each twice the one before.
        let d = RecoveryConfig::DEFAULT;
        assert_eq!((d.side_legs, d.side_growth), (4, 2.0));
    }

    #[test]
    fn a_side_that_shows_nothing_free_for_side_stall_s_is_given_up() {
        // Open only along the wall to the left, and only until the camera first looks
        // there: the left leg sees nothing free after that.
        let config = RecoveryConfig {
            side_stall_s: 0.6,
            ..RecoveryConfig::DEFAULT
        };
        let mut rec = Recovery::new(config, &CFG).unwrap();
        let mut heading = 0.0f32;
        let (mut left_at, mut right_at) = (None, None);
        for i in 0..100u64 {
            let now = i * 100_000;
            let open: &[(f32, f32)] = if left_at.is_none() {
                &[(deg(60.0), deg(120.0))]
            } else {
                &[]
            };
            let admitted = mask(heading, open);
            step(&mut rec, now, &mut heading, admitted);
            match rec.phase() {
                Phase::Detour { side: 1, since_us } => left_at = left_at.or(Some(since_us)),
                Phase::Detour { side: -1, since_us } => right_at = right_at.or(Some(since_us)),
                _ => {}
            }
        }
        let (left, right) = (left_at.unwrap(), right_at.unwrap());
        // The leg's flight bearing was last seen free at its start: given up 0.6 s later.
        assert_eq!(right - left, 600_000);
    }

    #[test]
    fn nothing_free_gives_up_with_a_hover_until_the_goal_changes() {
        let (log, mut rec) = fly(&[], 12.0);
        assert_eq!(rec.phase(), Phase::GiveUp);
        let (now, heading, last) = log.last().copied().unwrap();
        assert_eq!(last.guidance.manoeuvre, Manoeuvre::GiveUp);
        assert!(last.flags.braking && last.guidance.yaw_target().is_none());
        assert!(rec.searched_ms(now) > 3_000);
        // The same goal: still giving up, even if the view opens.
        let st = state(heading, 20.0);
        rec.update(now + 100_000, &CFG, &st, &network_plan(ALL), ALL);
        assert_eq!(rec.phase(), Phase::GiveUp);
        // A new goal 10 m farther: tracking again.
        let st = state(heading, 30.0);
        let p = rec.update(now + 200_000, &CFG, &st, &network_plan(ALL), ALL);
        assert_eq!(rec.phase(), Phase::Track);
        assert_eq!(p.anchor, 7);
    }

    #[test]
    fn near_the_goal_it_never_recovers() {
        let mut rec = Recovery::new(RecoveryConfig::DEFAULT, &CFG).unwrap();
        for i in 0..100 {
            let p = rec.update(i * 100_000, &CFG, &state(0.0, 1.0), &network_plan(0), 0);
            assert_eq!(p.guidance, Guidance::TRACK);
        }
    }

    #[test]
    fn near_the_goal_it_stops_on_the_goal_once_a_candidate_is_admitted() {
        let mut rec = Recovery::new(RecoveryConfig::DEFAULT, &CFG).unwrap();
        let moving = |dist: f32| State {
            vel: [0.5, 1.5, 0.0],
            ..state(0.3, dist)
        };
        // Nothing admitted yet: the network's plan passes through.
        let p = rec.update(0, &CFG, &moving(2.0), &network_plan(0), 0);
        assert_eq!(p, network_plan(0));
        assert!(!rec.arriving());
        // A candidate admitted: the plan is a stop at the goal, tracked, without an anchor.
        let st = moving(2.0);
        let p = rec.update(100_000, &CFG, &st, &network_plan(ALL), ALL);
        assert!(rec.arriving());
        assert_eq!(p.guidance, Guidance::TRACK);
        assert_eq!(p.anchor, NO_ANCHOR);
        assert_eq!(p.flags, network_plan(ALL).flags);
        let (start, _) = p.sample(0.0);
        let (end, _) = p.sample(p.duration());
        assert_eq!(start.v, st.vel);
        for i in 0..3 {
            assert!((end.p[i] - st.goal[i]).abs() < 1e-4, "{:?}", end.p);
            assert!(end.v[i].abs() < 1e-4 && end.a[i].abs() < 1e-3, "{end:?}");
        }
        // Once arriving, a plan with nothing admitted is still the stop at the goal ...
        let p = rec.update(200_000, &CFG, &moving(1.8), &network_plan(0), 0);
        assert!(rec.arriving() && p.anchor == NO_ANCHOR && p.duration() > 0.0);
        // ... beyond `arrive_m` the network flies again, and `arrive_m + 1` m away it ends.
        let p = rec.update(300_000, &CFG, &moving(3.0), &network_plan(ALL), ALL);
        assert_eq!(p, network_plan(ALL));
        assert!(rec.arriving());
        rec.update(400_000, &CFG, &moving(3.6), &network_plan(ALL), ALL);
        assert!(!rec.arriving());
        // From rest, the stop peaks at half the deployed speed limit.
        let mut rec = Recovery::new(RecoveryConfig::DEFAULT, &CFG).unwrap();
        let p = rec.update(0, &CFG, &state(0.0, 2.4), &network_plan(ALL), ALL);
        let peak = p.trajectory.max_speed();
        assert!(peak <= 0.5 * CFG.vel_max() * 1.01, "{peak}");
        assert!(peak >= 0.5 * CFG.vel_max() * 0.9, "{peak}");
        // `arrive_m = 0` never arrives.
        let never = RecoveryConfig {
            arrive_m: 0.0,
            ..RecoveryConfig::DEFAULT
        };
        let mut rec = Recovery::new(never, &CFG).unwrap();
        let p = rec.update(0, &CFG, &state(0.0, 2.0), &network_plan(ALL), ALL);
        assert_eq!(p, network_plan(ALL));
        assert!(!rec.arriving());
    }

    /// Random views, goals, clocks (backwards too) and states: never a panic, the memory
    /// stays the same size, every detour keeps its flight bearing in the field of view,
    /// and every scan or give-up is a stop.
    #[test]
    fn random_sequences_keep_the_invariants() {
        let mut rng = fastrand::Rng::with_seed(20);
        for _ in 0..200 {
            let mut rec = Recovery::new(RecoveryConfig::DEFAULT, &CFG).unwrap();
            let mut now = 0u64;
            for _ in 0..300 {
                now = if rng.u8(..) == 0 {
                    now.saturating_sub(rng.u64(..1_000_000))
                } else {
                    now + rng.u64(..400_000)
                };
                let st = match rng.u8(..20) {
                    0 => State {
                        goal: [f32::NAN, 1.0, 0.0],
                        ..state(0.0, 5.0)
                    },
                    1 => state(0.0, 0.0),
                    _ => state(rng.f32() * 7.0 - 3.5, rng.f32() * 40.0),
                };
                let m = rng.u16(..) & ALL;
                let p = rec.update(now, &CFG, &st, &network_plan(m), m);
                match p.guidance.manoeuvre {
                    Manoeuvre::Detour => {
                        // The camera turns to within `lean_deg` of the bearing the next plan
                        // is steered to (the drone is at rest here).
                        let steered = rec.steer(&st);
                        let az = libm::atan2f(steered.goal[1], steered.goal[0]);
                        let off = wrap(az - p.guidance.yaw).abs();
                        assert!(off <= deg(15.0) + 1e-4, "{off}");
                    }
                    Manoeuvre::Scan | Manoeuvre::GiveUp => {
                        assert!(p.flags.braking);
                        assert_eq!(p.anchor, NO_ANCHOR);
                    }
                    Manoeuvre::Track if p != network_plan(m) => {
                        // Only the stop at the goal changes a tracked plan.
                        assert!(rec.arriving());
                        let (end, _) = p.sample(p.duration());
                        for i in 0..3 {
                            assert!((end.p[i] - st.goal[i]).abs() < 1e-3, "{end:?}");
                        }
                    }
                    Manoeuvre::Track => {}
                }
                assert!(p.guidance.yaw.is_finite());
            }
        }
    }
}
