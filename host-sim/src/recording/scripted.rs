//! A scripted flight through a world for `yopo record`: no planner, just a reactive rule that
//! is enough to move a camera through the obstacles like a vehicle would.
//!
//! Every control step (`dt`) the vehicle looks at headings fanned around the goal direction
//! (all round in 7.5° steps, nearest to the goal first) and takes the first one whose ray stays at
//! least `margin` from every obstacle for `lookahead` metres (signed distance sampled every
//! 0.5 m); if none is free, the one that stays clear longest. Yaw turns towards it at a
//! limited rate, the speed follows `speed * cos(heading error)`, scaled down by how short the
//! free way ahead is (down to hovering while turning), with limited acceleration, altitude is held, and the vehicle flies along its body x axis (the camera
//! looks where it goes). The flight ends on arrival (within 1 m of the goal), collision
//! (signed distance below `radius`) or timeout.

use glam::{Quat, Vec3};

use crate::world::World;

/// Parameters of the scripted flight (world frame, metres, seconds).
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptParams {
    pub start: Vec3,
    pub goal: Vec3,
    /// Cruise speed, m/s.
    pub speed: f32,
    /// Control step, s.
    pub dt: f32,
    /// Longest flight, s.
    pub max_time: f32,
    /// Distance a heading must stay free, m.
    pub lookahead: f32,
    /// Clearance a free heading keeps, m.
    pub margin: f32,
    /// Collision radius of the vehicle, m.
    pub radius: f32,
    /// Yaw-rate limit, rad/s.
    pub max_yaw_rate: f32,
    /// Acceleration limit along the path, m/s^2.
    pub max_acc: f32,
}

impl ScriptParams {
    /// Defaults for a flight from `start` to `goal` at `speed`.
    pub fn new(start: Vec3, goal: Vec3, speed: f32) -> Self {
        ScriptParams {
            start,
            goal,
            speed,
            dt: 0.01,
            max_time: 60.0,
            lookahead: 4.0,
            margin: 0.7,
            radius: 0.25,
            max_yaw_rate: 1.5,
            max_acc: 3.0,
        }
    }
}

/// State of the vehicle at one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightSample {
    /// Time since the start, s.
    pub t: f32,
    /// Position, world, m.
    pub position: Vec3,
    /// Heading (rotation about world z), rad.
    pub yaw: f32,
    /// Velocity, world, m/s.
    pub velocity: Vec3,
    /// Acceleration, world, m/s^2.
    pub acceleration: Vec3,
    /// Yaw rate, rad/s.
    pub yaw_rate: f32,
}

impl FlightSample {
    /// Attitude world <- body (yaw only; FLU body).
    pub fn attitude(&self) -> Quat {
        Quat::from_rotation_z(self.yaw)
    }

    /// Velocity in the body frame (FLU), m/s.
    pub fn velocity_body(&self) -> Vec3 {
        self.attitude().inverse() * self.velocity
    }
}

/// How a scripted flight ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightEnd {
    Arrived,
    Collided,
    TimedOut,
}

/// A flown script: samples every `dt`, and how it ended.
#[derive(Debug, Clone)]
pub struct Flight {
    pub samples: Vec<FlightSample>,
    pub end: FlightEnd,
    /// Smallest signed distance met along the path, m.
    pub min_clearance: f32,
}

fn wrap(a: f32) -> f32 {
    let two_pi = std::f32::consts::TAU;
    (a + std::f32::consts::PI).rem_euclid(two_pi) - std::f32::consts::PI
}

/// How far along heading `yaw` from `p` the signed distance stays above `margin` (sampled
/// every 0.5 m up to `lookahead`).
fn free_length(world: &World, p: Vec3, yaw: f32, lookahead: f32, margin: f32) -> f32 {
    let dir = Vec3::new(yaw.cos(), yaw.sin(), 0.0);
    let mut s = 0.5;
    while s <= lookahead + 1e-3 {
        if world.sdf(p + dir * s) < margin {
            return s - 0.5;
        }
        s += 0.5;
    }
    lookahead
}

/// Flies the script through `world`.
pub fn fly(world: &World, sp: &ScriptParams) -> Flight {
    let mut p = sp.start;
    let to_goal = sp.goal - p;
    let mut yaw = to_goal.y.atan2(to_goal.x);
    let mut v = 0.0f32;
    let mut prev_vel = Vec3::ZERO;
    let mut t = 0.0f32;
    let mut samples = Vec::new();
    let mut min_clearance = world.sdf(p);
    let step = 7.5f32.to_radians();
    let end = loop {
        let to_goal = sp.goal - p;
        if to_goal.truncate().length() < 1.0 {
            break FlightEnd::Arrived;
        }
        if t > sp.max_time {
            break FlightEnd::TimedOut;
        }
        let goal_yaw = to_goal.y.atan2(to_goal.x);
        let mut best = (f32::NEG_INFINITY, goal_yaw);
        let mut chosen = None;
        for k in 0..=48i32 {
            // 0, +1, -1, +2, -2, ...
            let off = if k % 2 == 1 { (k + 1) / 2 } else { -(k / 2) };
            let cand = wrap(goal_yaw + off as f32 * step);
            let free = free_length(world, p, cand, sp.lookahead, sp.margin);
            if free >= sp.lookahead {
                chosen = Some(cand);
                break;
            }
            if free > best.0 {
                best = (free, cand);
            }
        }
        let target = chosen.unwrap_or(best.1);
        let err = wrap(target - yaw);
        let max_turn = sp.max_yaw_rate * sp.dt;
        let turn = err.clamp(-max_turn, max_turn);
        // Slow down when the way ahead is short or the heading is off; turn on the spot if
        // need be.
        let ahead = free_length(world, p, yaw, sp.lookahead, sp.margin) / sp.lookahead;
        let v_target = sp.speed * err.cos().max(0.0) * ahead.clamp(0.0, 1.0);
        let dv = (v_target - v).clamp(-sp.max_acc * sp.dt, sp.max_acc * sp.dt);
        v += dv;
        let vel = Vec3::new(yaw.cos(), yaw.sin(), 0.0) * v;
        samples.push(FlightSample {
            t,
            position: p,
            yaw,
            velocity: vel,
            acceleration: (vel - prev_vel) / sp.dt,
            yaw_rate: turn / sp.dt,
        });
        prev_vel = vel;
        yaw = wrap(yaw + turn);
        p += vel * sp.dt;
        t += sp.dt;
        let d = world.sdf(p);
        min_clearance = min_clearance.min(d);
        if d < sp.radius {
            break FlightEnd::Collided;
        }
    };
    Flight {
        samples,
        end,
        min_clearance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{MazeKind, WorldParams, GOAL, START};

    #[test]
    fn flies_through_a_forest_without_collision() {
        let world = World::generate(&WorldParams::new(MazeKind::Forest, 1));
        let f = fly(&world, &ScriptParams::new(START, GOAL, 2.0));
        assert_eq!(
            f.end,
            FlightEnd::Arrived,
            "min clearance {}",
            f.min_clearance
        );
        assert!(f.min_clearance > 0.25);
        let last = f.samples.last().unwrap();
        assert!((last.position - GOAL).length() < 1.1);
        // Speed and yaw rate respect the limits.
        assert!(f.samples.iter().all(|s| s.velocity.length() <= 2.0 + 1e-4));
        assert!(f.samples.iter().all(|s| s.yaw_rate.abs() <= 1.5 + 1e-3));
        // Body-frame velocity is along +x (the vehicle flies where it looks).
        let s = f.samples[f.samples.len() / 2];
        let vb = s.velocity_body();
        assert!(vb.y.abs() < 1e-4 && vb.x > 0.0, "{vb:?}");
    }

    #[test]
    fn empty_world_is_a_straight_line() {
        let world = World::from_primitives(WorldParams::new(MazeKind::Forest, 3), Vec::new());
        let f = fly(&world, &ScriptParams::new(START, GOAL, 3.0));
        assert_eq!(f.end, FlightEnd::Arrived);
        assert!(f.samples.iter().all(|s| s.position.y.abs() < 1e-5));
        // 19 m at 3 m/s after a 1 s ramp: about 6.8 s.
        let t = f.samples.last().unwrap().t;
        assert!((6.3..7.3).contains(&t), "{t}");
    }
}
